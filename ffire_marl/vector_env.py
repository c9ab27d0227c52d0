"""The native Gymnasium vector env: B grids x k bulldozers as B·k single-agent sub-envs.

## Description

:class:`ForestFireVectorEnv` is a ``gymnasium.vector.VectorEnv`` over ONE
``FireCore(config, num_envs=B)``: all B grids advance in one compiled kernel call. Each
bulldozer is a sub-env of its own, and sub-env ``b * k + i`` is bulldozer ``i`` of grid
``b``. A learner with one shared network sees k·B single-agent streams (the role
SuperSuit's ``pettingzoo_env_to_vec_env`` plays for one PettingZoo env).

The counts, one name each:

* ``num_grids`` = B: the simulated grids, each a whole ``FireCore`` env (its map, its
  ``config.n_fires`` fires, its k bulldozers). ``num_fires`` is its old name; it does not
  count ``config.n_fires``.
* ``n_agents`` = k: bulldozers per grid (``config.n_bulldozers``).
* ``num_envs`` = B·k: the sub-envs, as Gymnasium defines ``num_envs``;
  ``x.reshape(num_grids, n_agents, ...)`` gives the team axis back.

The constructor's first argument is B (``num_grids``); ``num_envs=B`` is accepted for it,
because ``gym.make_vec("ffire_marl/ForestFire-v0", num_envs=B,
vectorization_mode="vector_entry_point")`` passes that name: it gives B·k sub-envs (B at
k = 1).

## Spaces

``single_action_space`` is ``Discrete(4)`` (0 = N, 1 = S, 2 = E, 3 = W);
``single_observation_space`` one bulldozer's ``Box(0, high, config.observation_shape,
int8)`` (``plane_names``; (C, N, N) in the global view), as in
:mod:`ffire_marl.forest_fire_v0`.

## Rewards, deaths and episode end

Each sub-env gets its bulldozer's reward (``docs/environment.md``, "Rewards" and
"Multi-agent API"). The sub-envs of a grid end together: ``terminated`` when no cell
burns or every bulldozer is dead, ``truncated`` after ``max_cycles``. A bulldozer that dies
before its grid ends stays, inert, as with ``dead_agents="stay"``: ``info["died"]`` on the
step it died, then ``info["alive"]`` False, reward 0, an all-ones action mask (k > 1) and
its actions ignored. A learner stores its transitions while ``alive`` and treats the
death step as terminal.

## Info

The keys of ``docs/environment.md``, "Info", as arrays over the B·k sub-envs (a grid's
values repeated for each of its bulldozers), each with its Gymnasium ``_key`` mask.

## Autoreset

Per grid. ``AutoresetMode.NEXT_STEP`` (default, as Gymnasium's ``CartPoleVectorEnv``): the
step that ends grid b returns its final observations; the *next* step resets it, ignores
its bulldozers' actions and returns their first observations with reward 0 and
``terminated = truncated = False``. ``"SameStep"`` resets in the same step and puts the
final observation in ``info["final_obs"]`` (object array) and the final info in
``info["final_info"]``; ``"Disabled"`` leaves a finished grid finished until
``reset(options={"reset_mask": mask})``.

## Arguments

``num_grids`` (or ``num_envs``): B, see above; ``autoreset_mode``; ``render_mode``
(``"rgb_array"``, ``"ansi"``: one frame per grid); and the keywords of
:func:`ffire_marl.forest_fire_v0.parallel_env` (``FireConfig`` fields, ``scenario``,
``config``).

``reset(seed=s)`` gives grid b the stream of seed ``s + b`` (so it equals ``ForestFireEnv``
or ``parallel_env`` seeded ``s + b``); ``seed=[s0, s1, ...]`` (length B, ``None`` entries
draw fresh entropy) seeds each grid. Options: ``"reset_mask"`` (B,) bool -- reset only
those grids (seeds apply to them only); ``"starts"`` (B, k, 2) ints -- every bulldozer's
(x, y) start cell ((B, 2) when k = 1).

## Version History

* v0: Initial release (ffire_marl 0.1.0), k = 1 only.
* v0, ffire_marl 0.4.0: k bulldozers as B·k sub-envs; k = 1 unchanged bit for bit.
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
from ffire_marl.info import batch_info, make_dead_inert, vector_info
from ffire_marl.spaces import observation_space
from ffire_marl.validate import as_cell, as_seed, build_config, check_options, check_render_mode

__all__ = ["ForestFireVectorEnv"]


class ForestFireVectorEnv(VectorEnv):
    """B grids x k bulldozers as B·k sub-envs in one ``FireCore``; see the module docstring."""

    metadata = {
        "render_modes": ["rgb_array", "ansi"],
        "render_fps": 10,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(self, num_grids: int | None = None, config: FireConfig | None = None,
                 render_mode: str | None = None,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP, *,
                 num_envs: int | None = None, **kwargs: Any):
        cfg = build_config(config, **kwargs)
        B = _grid_count(num_grids, num_envs)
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
        self.num_grids = B
        self.n_agents = k = cfg.n_bulldozers
        self.num_envs = B * k
        self._core = FireCore(cfg, num_envs=B)
        self.single_observation_space = observation_space(cfg)
        self.plane_names = list(cfg.plane_names)
        self.single_action_space = Discrete(N_ACTIONS)
        self.observation_space = batch_space(self.single_observation_space, B * k)
        self.action_space = batch_space(self.single_action_space, B * k)
        self._obs_shape = (B * k,) + cfg.observation_shape
        self._autoreset = np.zeros(B, np.bool_)  # grids to reset on the next step
        self._has_reset = False

    @property
    def num_fires(self) -> int:
        """The old name of ``num_grids`` (B; not ``config.n_fires``)."""
        return self.num_grids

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
        return self._observe(), self._infos(None)

    def _reset_mask(self, value: Any) -> np.ndarray | None:
        if value is None:
            return None
        mask = np.asarray(value)
        if mask.shape != (self.num_grids,) or mask.dtype != np.bool_:
            raise ValueError(f"options['reset_mask'] must be a bool array of shape "
                             f"({self.num_grids},) (one per grid), got {mask.dtype} {mask.shape}")
        return mask

    def _starts(self, value: Any, mask: np.ndarray | None) -> np.ndarray | None:
        if value is None:
            return None
        B, k = self.num_grids, self.n_agents
        starts = np.asarray(value)
        if k == 1 and starts.shape == (B, 2):
            starts = starts.reshape(B, 1, 2)
        if starts.shape != (B, k, 2) or starts.dtype.kind not in "iu":
            raise ValueError(f"options['starts'] must be integers of shape ({B}, {k}, 2) "
                             f"(x, y per bulldozer of every grid), got {starts.dtype} {starts.shape}")
        for b in range(B) if mask is None else np.flatnonzero(mask):
            for i in range(k):
                as_cell(starts[b, i], f"grid {b}, bulldozer {i}", self.config.grid_size)
        return starts.astype(np.int64)

    def _seed(self, seed: Any, mask: np.ndarray | None) -> None:
        core, B = self._core, self.num_grids
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            s = as_seed(seed)
            self._np_random, self._np_random_seed = seeding.np_random(s)
            core.seed(s, mask=mask)
            return
        seeds = list(seed)
        if len(seeds) != B:
            raise ValueError(f"seed: expected an int or a list of {B} seeds (one per grid), "
                             f"got {len(seeds)}")
        one = np.zeros(B, np.bool_)
        for b in range(B) if mask is None else np.flatnonzero(mask):
            s = seeds[b]
            s = int(np.random.SeedSequence().entropy % (2**63)) if s is None else as_seed(s)
            one[:] = False
            one[b] = True
            core.seed(s, mask=one)

    # -- step -----------------------------------------------------------------------------
    def step(self, actions: Any):
        if not self._has_reset:
            raise RuntimeError("call reset() before step()")
        core, k = self._core, self.n_agents
        a = np.asarray(actions)
        if a.shape != (self.num_envs,):
            raise ValueError(f"actions: expected shape ({self.num_envs},) (one per bulldozer "
                             f"of every grid), got {a.shape}")
        res = core.step(a.reshape(self.num_grids, k))  # validates; skips finished grids
        rewards = res.rewards.reshape(self.num_envs).copy()
        terminated = np.repeat(res.terminated, k)
        truncated = np.repeat(res.truncated, k)
        died = res.died.copy()  # (B, k)
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            # grids that ended on the previous step: reset now (the core skipped them, so
            # their reward is 0 and terminated/truncated are False)
            if self._autoreset.any():
                core.reset(mask=self._autoreset)
            self._autoreset = res.terminated | res.truncated
        elif self.autoreset_mode is AutoresetMode.SAME_STEP:
            done = res.terminated | res.truncated
            if done.any():
                return self._same_step_reset(done, died, rewards, terminated, truncated)
        return self._observe(), rewards, terminated, truncated, self._infos(died)

    def _same_step_reset(self, done, died, rewards, terminated, truncated):
        streams = np.repeat(done, self.n_agents)
        final_obs_all = self._observe()
        final_info = self._infos(died, mask=done)
        self._core.reset(mask=done)
        # the grids just reset start afresh; those that play on keep this step's deaths
        infos = self._infos(died & ~done[:, None])
        final_obs = np.full(self.num_envs, None, dtype=object)
        for j in np.flatnonzero(streams):
            final_obs[j] = final_obs_all[j]
        infos["final_obs"], infos["_final_obs"] = final_obs, streams
        infos["final_info"], infos["_final_info"] = final_info, streams.copy()
        return self._observe(), rewards, terminated, truncated, infos

    def _observe(self) -> np.ndarray:
        return self._core.observe().reshape(self._obs_shape)  # a new array every call

    def _infos(self, died: np.ndarray | None, mask: np.ndarray | None = None) -> dict[str, Any]:
        """``died``: (B, k) or None; ``mask``: (B,) grids, or None for all."""
        batch = batch_info(self._core, died)
        if self.n_agents > 1:
            make_dead_inert(batch)
        return vector_info(batch, mask)

    # -- state --------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything a checkpoint needs to continue exactly: the core and the grids
        waiting for their autoreset."""
        return {"core": self._core.state_dict(), "autoreset": self._autoreset.copy()}

    def load_state_dict(self, d: dict) -> None:
        """Restore :meth:`state_dict` (``ValueError`` naming what does not fit)."""
        self._core.load_state_dict(d["core"])
        self._autoreset[:] = d.get("autoreset", False)
        self._has_reset = True

    # -- render ---------------------------------------------------------------------------
    def render(self):
        mode = self.render_mode
        if mode is None:
            gymnasium.logger.warn("You are calling render method without specifying any render mode.")
            return None
        frame = _render.rgb_array if mode == "rgb_array" else _render.ansi
        return tuple(frame(self._core, b) for b in range(self.num_grids))

    def close_extras(self, **kwargs: Any) -> None:
        pass


def _grid_count(num_grids: Any, num_envs: Any) -> int:
    """B from the constructor's ``num_grids`` or its other name ``num_envs`` (default 1)."""
    if num_grids is not None and num_envs is not None:
        raise ValueError(f"give B once: num_grids={num_grids!r} or num_envs={num_envs!r} "
                         f"(the same count under the name gym.make_vec passes), not both")
    name, B = ("num_envs", num_envs) if num_envs is not None else ("num_grids", num_grids)
    if B is None:
        return 1
    if isinstance(B, bool) or not isinstance(B, (int, np.integer)) or B < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {B!r}")
    return int(B)
