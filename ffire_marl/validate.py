"""What the adapters accept from their users, checked once: every bad value raises an
error that names the argument and the value.

Shared by :mod:`ffire_marl.forest_fire_v0` and :mod:`ffire_marl.gym_env`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from ffire_marl.config import FireConfig
from ffire_marl.rules import N_ACTIONS

CONFIG_FIELDS = frozenset(f.name for f in dataclasses.fields(FireConfig))


def build_config(config: FireConfig | None = None, scenario: str | None = None,
                 **kwargs: Any) -> FireConfig:
    """A :class:`FireConfig` from either ``config`` or FireConfig field keywords, the
    latter on top of a named ``scenario`` when one is given.

    Unknown keywords raise ``TypeError`` naming them; giving both ``config`` and field
    keywords (or a scenario) raises ``ValueError``; impossible values raise FireConfig's
    ``ValueError``.
    """
    unknown = sorted(set(kwargs) - CONFIG_FIELDS)
    if unknown:
        raise TypeError(
            f"unknown keyword argument(s) {unknown}; expected FireConfig fields "
            f"{sorted(CONFIG_FIELDS)}, scenario=, config=FireConfig(...) or render_mode"
        )
    if config is not None:
        if not isinstance(config, FireConfig):
            raise TypeError(f"config must be a FireConfig, got {type(config).__name__}")
        if kwargs or scenario is not None:
            raise ValueError(
                f"pass either config=FireConfig(...) or FireConfig field keywords and "
                f"scenario=, not both (got config and {sorted(kwargs) or ['scenario']})"
            )
        return config
    if isinstance(kwargs.get("start_radii"), (list, np.ndarray)):
        kwargs["start_radii"] = tuple(
            int(r) if isinstance(r, np.integer) else r for r in kwargs["start_radii"]
        )
    if scenario is not None:
        return FireConfig.from_scenario(scenario, **kwargs)
    return FireConfig(**kwargs)


def as_action(a: Any, who: str) -> int:
    """``a`` as an int in 0..3, or ``ValueError`` naming ``who`` and the value.

    Accepts Python ints, NumPy integer scalars and 0-d integer arrays; rejects bools,
    floats (even integral ones) and everything else.
    """
    if type(a) is not int:
        if isinstance(a, (int, np.integer)) and not isinstance(a, bool):
            a = int(a)  # NumPy integer scalars, int subclasses such as IntEnum
        elif isinstance(a, np.ndarray) and a.shape == () and a.dtype.kind in "iu":
            a = int(a)
        else:
            raise ValueError(
                f"action for {who} must be an integer in 0..3 (N, S, E, W), got {a!r} "
                f"({type(a).__name__})"
            )
    if a < 0 or a >= N_ACTIONS:
        raise ValueError(f"action for {who} must be in 0..3 (N, S, E, W), got {a}")
    return a


def as_seed(seed: Any) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be None or a non-negative integer, got {seed!r}")
    return int(seed)


def as_cell(value: Any, who: str, grid_size: int) -> tuple[int, int]:
    """``value`` as an on-grid ``(x, y)``, or ``ValueError`` naming ``who``."""
    arr = np.asarray(value)
    if arr.shape != (2,) or arr.dtype.kind not in "iu":
        raise ValueError(f"start for {who} must be an (x, y) pair of integers, got {value!r}")
    x, y = int(arr[0]), int(arr[1])
    if not (0 <= x < grid_size and 0 <= y < grid_size):
        raise ValueError(
            f"start for {who} must lie on the {grid_size}x{grid_size} grid "
            f"(0..{grid_size - 1}), got {(x, y)}"
        )
    return x, y


DEAD_AGENTS = ("remove", "stay")


def check_dead_agents(mode: Any) -> str:
    """``dead_agents`` of the PettingZoo envs: ``"remove"`` or ``"stay"``."""
    if mode not in DEAD_AGENTS:
        raise ValueError(f"dead_agents must be one of {DEAD_AGENTS}, got {mode!r}")
    return mode


def check_render_mode(render_mode: str | None, modes) -> str | None:
    if render_mode is not None and render_mode not in modes:
        raise ValueError(f"render_mode must be None or one of {list(modes)}, got {render_mode!r}")
    return render_mode


def check_options(options: Any) -> Mapping:
    """``options`` of a ``reset`` as a mapping (None = no options)."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
    return options
