"""Gymnasium views of the forest-fire simulator: one bulldozer, single env and native vector env.

## Description

The single-bulldozer forest-fire-control task of Hammond et al. (the paper's setting):
an N x N forest with a fire at ``(N//2, N//2)`` and one bulldozer that digs a fire line.
Both classes are thin views of :class:`ffire_marl.core.FireCore`, which implements every
rule; see ``docs/environment.md`` and :mod:`ffire_marl.forest_fire_v0` for the rules.

* :class:`ForestFireEnv` -- a ``gymnasium.Env`` over ``FireCore(config, num_envs=1)``,
  registered as ``"ffire_marl/ForestFire-v0"`` (``gym.make("ffire_marl/ForestFire-v0")``).
* :class:`ForestFireVectorEnv` -- a ``gymnasium.vector.VectorEnv`` over ONE
  ``FireCore(config, num_envs=B)``: all B environments advance in one compiled kernel call
  (``gym.make_vec("ffire_marl/ForestFire-v0", num_envs=B, vectorization_mode="vector_entry_point")``).

## Action Space

``Discrete(4)``: 0 = N (y - 1), 1 = S (y + 1), 2 = E (x + 1), 3 = W (x - 1). Integers only
(Python ``int``, NumPy integer scalars, 0-d integer arrays); anything else raises ``ValueError``.

## Observation Space

``Box(0, 1, (3, N, N), int8)``: planes (bulldozer, burning, dug), indexed ``[plane, y, x]``,
then one per name of ``observation_planes`` (the ``fuel`` plane is 0..100);
``env.plane_names`` lists them.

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

``info`` has ``"action_mask"`` (int8 (4,): moves that stay on the grid and avoid fire),
``"contained"`` (bool), ``"n_burning"`` (int), ``"undamaged_fraction"`` (float),
``"houses_burnt"`` (int) and ``"died"`` (bool). The vector env gives the same keys as arrays over the batch, each with
its Gymnasium ``"_key"`` mask.

## Arguments

The same keywords as :func:`ffire_marl.forest_fire_v0.parallel_env` (every ``FireConfig``
field, ``scenario=NAME`` with overrides, or ``config=FireConfig(...)``, plus
``render_mode``); ``n_bulldozers`` must be 1.
The vector env also takes ``num_envs`` and ``autoreset_mode``.

## Seeding

``reset(seed=s)`` seeds the core's start-cell stream with ``s`` itself, so a seed means the
same episode sequence in every adapter: ``ForestFireEnv`` seeded ``s + i`` behaves exactly as
env ``i`` of a ``ForestFireVectorEnv`` reset with ``seed=s`` (and as the PettingZoo env and
``FireCore`` seeded ``s + i``). ``super().reset(seed=seed)`` seeds ``self.np_random`` as
Gymnasium expects; when the first reset has no seed the core seed is drawn from
``self.np_random``. A reset without a seed continues the stream.

## Vector env autoreset

``metadata["autoreset_mode"]`` is ``AutoresetMode.NEXT_STEP`` by default (as Gymnasium's
``CartPoleVectorEnv``): the step that ends sub-env i returns its final observation; the
*next* step resets it, ignores its action and returns its first observation with reward 0
and ``terminated = truncated = False``. ``autoreset_mode="SameStep"`` instead resets in the
same step and puts the final observation in ``info["final_obs"]`` (object array) and the
final info in ``info["final_info"]``; ``"Disabled"`` leaves finished sub-envs finished
until ``reset(options={"reset_mask": mask})``.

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
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ffire_marl import render as _render
from ffire_marl.config import FireConfig
from ffire_marl.core import N_ACTIONS, FireCore
from ffire_marl.info import batch_info, bulldozer_info, vector_info
from ffire_marl.spaces import observation_space
from ffire_marl.validate import (as_action, as_cell, as_seed, build_config, check_options,
                                 check_render_mode)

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
        N = cfg.grid_size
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


class ForestFireVectorEnv(VectorEnv):
    """B single-bulldozer forest fires stepped together in one ``FireCore(config, num_envs=B)``.

    ``reset(seed=s)`` gives sub-env i the stream of seed ``s + i``; ``seed=[s0, s1, ...]``
    (length B, ``None`` entries draw fresh entropy) seeds each sub-env. Options:
    ``"reset_mask"`` (B,) bool -- reset only those sub-envs (seeds apply to them only);
    ``"starts"`` (B, 2) ints -- the (x, y) start cell of every (reset) sub-env.
    See the module docstring for the autoreset modes.
    """

    metadata = {
        "render_modes": ["rgb_array", "ansi"],
        "render_fps": 10,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(self, num_envs: int = 1, config: FireConfig | None = None,
                 render_mode: str | None = None,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP, **kwargs: Any):
        cfg = _single_bulldozer(build_config(config, **kwargs), "ForestFireVectorEnv")
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, got {autoreset_mode!r}"
            ) from None
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.autoreset_mode = mode
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.config = cfg
        self.num_envs = B = int(num_envs)
        self._core = FireCore(cfg, num_envs=B)
        N = cfg.grid_size
        self.single_observation_space = observation_space(cfg)
        self.plane_names = list(cfg.plane_names)
        self.single_action_space = Discrete(N_ACTIONS)
        self.observation_space = batch_space(self.single_observation_space, B)
        self.action_space = batch_space(self.single_action_space, B)
        self._obs_shape = (B, cfg.n_planes, N, N)
        self._autoreset = np.zeros(B, np.bool_)
        self._has_reset = False

    @property
    def core(self) -> FireCore:
        """The underlying batched :class:`FireCore` (read it, do not step it)."""
        return self._core

    # -- reset ----------------------------------------------------------------------------
    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        core = self._core
        options = check_options(options)
        mask = self._reset_mask(options.get("reset_mask"))
        starts = self._starts(options.get("starts"), mask)
        if seed is not None:
            self._seed(seed, mask)
        elif not self._has_reset:
            core.seed(int(self.np_random.integers(2**63)))
        core.reset(mask=mask, starts=starts)
        if mask is None:
            self._autoreset[:] = False
        else:
            self._autoreset[mask] = False
        self._has_reset = True
        obs = core.observe().reshape(self._obs_shape)
        return obs, self._infos(None)

    def _reset_mask(self, value: Any) -> np.ndarray | None:
        if value is None:
            return None
        mask = np.asarray(value)
        if mask.shape != (self.num_envs,) or mask.dtype != np.bool_:
            raise ValueError(f"options['reset_mask'] must be a bool array of shape "
                             f"({self.num_envs},), got {mask.dtype} {mask.shape}")
        return mask

    def _starts(self, value: Any, mask: np.ndarray | None) -> np.ndarray | None:
        if value is None:
            return None
        B = self.num_envs
        starts = np.asarray(value)
        if starts.shape == (B, 1, 2):
            starts = starts.reshape(B, 2)
        if starts.shape != (B, 2) or starts.dtype.kind not in "iu":
            raise ValueError(f"options['starts'] must be integers of shape ({B}, 2) "
                             f"(x, y per sub-env), got {starts.dtype} {starts.shape}")
        sel = starts if mask is None else starts[mask]
        for i, xy in enumerate(sel):
            as_cell(xy, f"sub-env {i}", self.config.grid_size)
        return starts.astype(np.int64).reshape(B, 1, 2)

    def _seed(self, seed: Any, mask: np.ndarray | None) -> None:
        core, B = self._core, self.num_envs
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            s = as_seed(seed)
            self._np_random, self._np_random_seed = seeding.np_random(s)
            core.seed(s, mask=mask)
            return
        seeds = list(seed)
        if len(seeds) != B:
            raise ValueError(f"seed: expected an int or a list of {B} seeds, got {len(seeds)}")
        idx = range(B) if mask is None else np.flatnonzero(mask)
        one = np.zeros(B, np.bool_)
        for b in idx:
            s = seeds[b]
            s = int(np.random.SeedSequence().entropy % (2**63)) if s is None else as_seed(s)
            one[:] = False
            one[b] = True
            core.seed(s, mask=one)

    # -- step -----------------------------------------------------------------------------
    def step(self, actions: Any):
        if not self._has_reset:
            raise RuntimeError("call reset() before step()")
        core = self._core
        a = np.asarray(actions)
        if a.shape != (self.num_envs,):
            raise ValueError(f"actions: expected shape ({self.num_envs},), got {a.shape}")
        res = core.step(a)  # validates dtype and range; skips finished sub-envs
        mode = self.autoreset_mode
        rewards = res.rewards[:, 0].copy()
        terminated = res.terminated.copy()
        truncated = res.truncated.copy()
        died = res.died.copy()  # (B, 1)
        if mode is AutoresetMode.NEXT_STEP:
            # sub-envs that ended on the previous step: reset now (the core skipped them, so
            # their reward is 0 and terminated/truncated are False)
            if self._autoreset.any():
                core.reset(mask=self._autoreset)
            self._autoreset = terminated | truncated
            obs = core.observe().reshape(self._obs_shape)
            infos = self._infos(died)
        elif mode is AutoresetMode.SAME_STEP:
            done = terminated | truncated
            if done.any():
                final_obs_all = core.observe().reshape(self._obs_shape)
                final_info = self._infos(died, mask=done)
                core.reset(mask=done)
                obs = core.observe().reshape(self._obs_shape)
                infos = self._infos(np.zeros_like(died))
                final_obs = np.full(self.num_envs, None, dtype=object)
                for b in np.flatnonzero(done):
                    final_obs[b] = final_obs_all[b]
                infos["final_obs"] = final_obs
                infos["_final_obs"] = done
                infos["final_info"] = final_info
                infos["_final_info"] = done.copy()
            else:
                obs = core.observe().reshape(self._obs_shape)
                infos = self._infos(died)
        else:  # DISABLED: finished sub-envs stay finished until reset(options={"reset_mask": ...})
            obs = core.observe().reshape(self._obs_shape)
            infos = self._infos(died)
        return obs, rewards, terminated, truncated, infos

    def _infos(self, died: np.ndarray | None, mask: np.ndarray | None = None) -> dict[str, Any]:
        """``died``: (B, 1) or None."""
        return vector_info(batch_info(self._core, died), mask)

    # -- render ---------------------------------------------------------------------------
    def render(self):
        mode = self.render_mode
        if mode is None:
            gymnasium.logger.warn("You are calling render method without specifying any render mode.")
            return None
        if mode == "rgb_array":
            return tuple(_render.rgb_array(self._core, b) for b in range(self.num_envs))
        return tuple(_render.ansi(self._core, b) for b in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        pass
