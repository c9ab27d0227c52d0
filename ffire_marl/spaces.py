"""The observation and state spaces of every adapter, and the centralised state, built
in one place from a config and a core (``docs/environment.md``, "Multi-agent API").

* :func:`observation_space` -- ``Box(0, high, (C, N, N), int8)`` over
  ``config.plane_names``: high is 1 on a binary plane, 100 on the ``fuel`` percent.
* :func:`state_space`, :func:`global_state` and :func:`global_states` -- the centralised
  state over ``config.state_plane_names``: one plane per bulldozer (its cell; zero once it is
  dead), burning, dug (encoded as in the observations), the extra observation planes,
  then the continuous ``state_planes`` (temperature, fuel left). It is int8 unless
  continuous planes are asked for, float32 then. The bulldozers' planes show where they
  are, whether or not the observations hide them: a centralised critic sees the truth.
"""

from __future__ import annotations

import numpy as np
from gymnasium.spaces import Box

from ffire_marl.config import FireConfig
from ffire_marl.core import FireCore


def _box(config: FireConfig, names: tuple[str, ...], dtype) -> Box:
    N = config.grid_size
    high = np.stack([np.full((N, N), config.plane_high(n), dtype) for n in names])
    return Box(np.zeros_like(high), high, dtype=dtype)


def observation_space(config: FireConfig) -> Box:
    """One bulldozer's observation space."""
    return _box(config, config.plane_names, np.int8)


def state_dtype(config: FireConfig) -> type:
    return np.float32 if config.state_planes else np.int8


def state_space(config: FireConfig) -> Box:
    """The centralised state's space."""
    return _box(config, config.state_plane_names, state_dtype(config))


def global_states(core: FireCore, planes: np.ndarray | None = None) -> np.ndarray:
    """The centralised state of every env of ``core``, ``(B, S, N, N)``: a fresh array.
    ``planes``: ``core.observe()`` if the caller has it already."""
    cfg = core.config
    K, maps = core.n_bulldozers, cfg.map_plane_names
    n_extra = len(maps)
    obs = (core.observe() if planes is None else planes)[:, 0]  # the map is in every view
    st = np.zeros((core.num_envs,) + state_space(cfg).shape, state_dtype(cfg))
    b, k = np.nonzero(core.alive)  # a bulldozer's true cell, hidden or not
    st[b, k, core.pos[b, k, 1], core.pos[b, k, 0]] = 1
    st[:, K:K + 2] = obs[:, 1:3]
    names = cfg.plane_names
    for i, name in enumerate(maps):  # the agent-id planes are the observer's, not the map's
        st[:, K + 2 + i] = obs[:, names.index(name)]
    arrays = {"temperature": core.temperature, "fuel_left": core.fuel}
    for i, name in enumerate(cfg.state_planes):
        st[:, K + 2 + n_extra + i] = arrays[name]
    return st


def global_state(core: FireCore, b: int = 0) -> np.ndarray:
    """The centralised state of env ``b`` of ``core``: a fresh array."""
    return global_states(core)[b]
