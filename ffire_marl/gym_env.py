"""Gymnasium views of the forest-fire simulator: one bulldozer, single env and native vector env.

## Description

The single-bulldozer forest-fire-control task of Hammond et al. (the paper's setting):
an N x N forest with a fire at ``(N//2, N//2)`` and one bulldozer that digs a fire line.
Both classes are thin views of :class:`ffire_marl.core.FireCore`, which implements every
rule; see ``docs/environment.md`` and :mod:`ffire_marl.forest_fire_v0` for the rules.

* :class:`ForestFireEnv` -- a ``gymnasium.Env`` over ``FireCore(config, num_envs=1)``,
  registered as ``"ffire_marl/ForestFire-v0"`` (``gym.make("ffire_marl/ForestFire-v0")``).
* :class:`ForestFireVectorEnv` (:mod:`ffire_marl.vector_env`, re-exported here) -- the
  native ``gymnasium.vector.VectorEnv``: B grids in one ``FireCore``, each bulldozer a
  sub-env (``gym.make_vec("ffire_marl/ForestFire-v0", num_envs=B,
  vectorization_mode="vector_entry_point")``; the counts are named in its module doc).

## Action Space

``Discrete(4)``: 0 = N (y - 1), 1 = S (y + 1), 2 = E (x + 1), 3 = W (x - 1). Integers only
(Python ``int``, NumPy integer scalars, 0-d integer arrays); anything else raises ``ValueError``.

## Observation Space

``Box(0, 1, (3, N, N), int8)``: planes (bulldozer, burning, dug), indexed ``[plane, y, x]``,
then one per name of ``observation_planes`` (the ``fuel`` plane is 0..100);
``env.plane_names`` lists them. With ``observation_view="egocentric"`` the planes are
re-centred on the bulldozer, with an ``outside`` plane last
(``config.observation_shape``; ``docs/environment.md``, "Observation view").

## Rewards

As in the paper preset (``reward_mode="priority"``): +1000 the first time the fire is
contained, else -1000 on death, else +1000 p when the fire has burnt out (p = undamaged
fraction), else -1 per step. ``reward_mode="sum"`` adds simultaneous rewards.
``house_reward`` is added for each house that catches fire.

## Episode End

Terminated when the bulldozer dies or the fire has burnt out; truncated after
``max_cycles`` steps when that is set (default ``None``: no limit). Stepping a finished
:class:`ForestFireEnv` raises ``RuntimeError``.

## Info

``info`` has ``"action_mask"`` (int8 (4,): ``docs/environment.md``, "Action mask"),
``"contained"`` (bool), ``"n_burning"`` (int), ``"undamaged_fraction"`` (float),
``"houses_burnt"`` (int) and ``"died"`` (bool). The vector env gives the same keys as arrays over the batch, each with
its Gymnasium ``"_key"`` mask.

## Arguments

The same keywords as :func:`ffire_marl.forest_fire_v0.parallel_env` (every ``FireConfig``
field, ``scenario=NAME`` with overrides, or ``config=FireConfig(...)``, plus
``render_mode``); ``n_bulldozers`` must be 1.

## Seeding

``reset(seed=s)`` seeds the core's start-cell stream with ``s`` itself, so a seed means the
same episode sequence in every adapter: ``ForestFireEnv`` seeded ``s + i`` behaves exactly as
env ``i`` of a ``ForestFireVectorEnv`` reset with ``seed=s`` (and as the PettingZoo env and
``FireCore`` seeded ``s + i``). ``super().reset(seed=seed)`` seeds ``self.np_random`` as
Gymnasium expects; when the first reset has no seed the core seed is drawn from
``self.np_random``. A reset without a seed continues the stream.

## Vector env

:mod:`ffire_marl.vector_env` documents the vector env: its sub-envs (one per bulldozer),
seeding per grid and the autoreset modes.

## Version History

* v0: Initial release (ffire_marl 0.1.0)
* v0, ffire_marl 0.2.0: the ``paper`` and ``implementation`` presets, the
  ``ignition_temperature`` and ``hide_after_offgrid_move`` fields; every default gives the
  same episodes bit for bit.
* v0, ffire_marl 0.3.0: richer fires (``docs/environment.md``), ``scenario=``,
  ``plane_names``, ``info["houses_burnt"]``; every default gives the same episodes bit
  for bit.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium.spaces import Discrete

from ffire_marl import render as _render
from ffire_marl.config import FireConfig
from ffire_marl.core import N_ACTIONS, FireCore
from ffire_marl.info import batch_info, bulldozer_info
from ffire_marl.spaces import observation_space
from ffire_marl.validate import as_action, as_cell, as_seed, build_config, check_options, check_render_mode
from ffire_marl.vector_env import ForestFireVectorEnv  # noqa: F401  (its home before 0.4.0)

__all__ = ["ENV_ID", "ForestFireEnv", "ForestFireVectorEnv"]

ENV_ID = "ffire_marl/ForestFire-v0"


def _single_bulldozer(cfg: FireConfig, cls: str) -> FireConfig:
    if cfg.n_bulldozers != 1:
        raise ValueError(
            f"n_bulldozers must be 1 for {cls} (got {cfg.n_bulldozers}); "
            "use ffire_marl.forest_fire_v0.parallel_env for several bulldozers"
        )
    return cfg


class ForestFireEnv(gymnasium.Env):
    """Single-bulldozer forest fire as a ``gymnasium.Env`` (see the module docstring)."""

    metadata = {"render_modes": ["human", "rgb_array", "ansi"], "render_fps": 10}

    def __init__(self, config: FireConfig | None = None, render_mode: str | None = None,
                 **kwargs: Any):
        cfg = _single_bulldozer(build_config(config, **kwargs), "ForestFireEnv")
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.config = cfg
        self._core = FireCore(cfg, num_envs=1)
        self.observation_space = observation_space(cfg)
        self.plane_names = list(cfg.plane_names)
        self.action_space = Discrete(N_ACTIONS)
        self._action = np.zeros((1, 1), np.int64)
        self._core_seeded = False
        self._has_reset = False
        self._renderer = _render.ModeRenderer(self.render_mode, fps=self.metadata["render_fps"],
                                              caption="ForestFire-v0",
                                              hint="gym.make('ffire_marl/ForestFire-v0', render_mode='rgb_array')")

    @property
    def core(self) -> FireCore:
        """The underlying one-environment :class:`FireCore` (read it, do not step it)."""
        return self._core

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        core = self._core
        options = check_options(options)
        starts = None
        if options.get("start") is not None:
            starts = np.array([[as_cell(options["start"], "the bulldozer", self.config.grid_size)]],
                              np.int64)
        if seed is not None:
            core.seed(as_seed(seed))
        elif not self._core_seeded:
            core.seed(int(self.np_random.integers(2**63)))
        self._core_seeded = True
        core.reset(starts=starts)
        self._has_reset = True
        obs, info = self._observe(None)
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action: Any):
        core = self._core
        if core.done[0]:
            raise RuntimeError(
                "call reset() before step()" if not self._has_reset
                else "the episode is over (terminated or truncated); call reset()"
            )
        if type(action) is not int or action < 0 or action >= N_ACTIONS:
            action = as_action(action, "the bulldozer")
        buf = self._action
        buf[0, 0] = action
        res = core.step(buf)
        reward = float(res.rewards[0, 0])
        terminated = bool(res.terminated[0])
        truncated = bool(res.truncated[0])
        obs, info = self._observe(res.died)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def _observe(self, died: np.ndarray | None):
        obs = self._core.observe()[0, 0]  # a new array every call
        return obs, bulldozer_info(batch_info(self._core, died), 0, 0)

    def render(self):
        return self._renderer(self._core, 0)

    def close(self) -> None:
        self._renderer.close()
