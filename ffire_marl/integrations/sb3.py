"""The forest-fire env as a Stable-Baselines3 ``VecEnv`` (``docs/environment.md``,
"Integrations").

:class:`ForestFireVecEnv` is SB3's ``VecEnv`` over ONE native
:class:`ffire_marl.vector_env.ForestFireVectorEnv`: B grids x k bulldozers step in one
kernel call, and each bulldozer is a sub-env of its own, so one shared SB3 policy plays
every bulldozer (parameter sharing, as SuperSuit's ``pettingzoo_env_to_vec_env`` gives it,
without SuperSuit or env copies)::

    from sb3_contrib import MaskablePPO
    from ffire_marl.integrations.sb3 import ForestFireVecEnv

    env = ForestFireVecEnv(num_envs=64, grid_size=14, n_bulldozers=2, max_cycles=100)
    model = MaskablePPO("MlpPolicy", env, seed=0)  # seeds grid i with 0 + i
    model.learn(10_000)

Counts: ``num_envs=B`` is the constructor's number of grids (``num_grids``); the
``VecEnv``'s ``num_envs`` is B·k (``n_agents`` = k), as SB3 counts sub-envs. Sub-env
``b * k + i`` is bulldozer ``i`` of grid ``b``. The spaces are one bulldozer's:
``Box(0, high, config.observation_shape, int8)`` ((C, N, N) in the global view) and
``Discrete(4)`` (0 = N, 1 = S, 2 = E, 3 = W).

SB3's conventions: ``reset()`` returns the observations only (its infos go to
``reset_infos``); ``step`` returns ``(obs, rewards, dones, infos)`` with float32 rewards and
one info dict per sub-env (the Gymnasium env's keys, ``docs/environment.md``, "Info", plus
``"TimeLimit.truncated"``). The sub-envs of a grid end together, when its episode ends
(nothing burns, every bulldozer dead, or ``max_cycles``): on that step each is ``done``,
its info is the episode's last (with ``"terminal_observation"``, and
``"TimeLimit.truncated"`` True when ``max_cycles`` ended it and nothing else did), the
grid is reset at once, and ``obs`` holds the next episode's first observations, as SB3's
``DummyVecEnv`` does. A bulldozer that dies before its grid ends stays, inert, as with
``dead_agents="stay"`` (the only value accepted): ``info["died"]`` on its death step, then
``info["alive"]`` False, reward 0, an all-True action mask and its actions ignored, and
not ``done`` until its grid is.

``action_masks()`` gives the ``(B·k, 4)`` bool mask (``docs/environment.md``, "Action
mask") that sb3-contrib's ``MaskablePPO`` reads through ``env_method("action_masks")``.
``seed(s)`` (which SB3's ``set_random_seed`` calls) gives grid b the stream of seed
``s + b`` from the next ``reset()``, as everywhere in ffire_marl. The sub-envs are views
of one vector env: ``get_attr``/``set_attr``/``env_method`` read, set or call the vector
env's attribute once (``set_attr`` and methods other than ``action_masks`` only for all
sub-envs together); no sub-env is wrapped. ``render()`` tiles one ``rgb_array`` frame per
grid. An action of the wrong shape, not an integer or outside 0..3 raises ``ValueError``.

This module imports stable_baselines3 (the ``sb3`` extra); ``ffire_marl`` itself never
imports it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn)

from ffire_marl.config import FireConfig
from ffire_marl.core import N_ACTIONS
from ffire_marl.info import INFO_KEYS
from ffire_marl.validate import as_seed, check_dead_agents
from ffire_marl.vector_env import ForestFireVectorEnv

__all__ = ["ForestFireVecEnv"]

MASK_METHOD = "action_masks"  # the name sb3-contrib's MaskablePPO calls
_SCALAR_KEYS = tuple(key for key in INFO_KEYS if key != "action_mask")


class ForestFireVecEnv(VecEnv):
    """B grids x k bulldozers as SB3's ``VecEnv`` of B·k sub-envs; see the module
    docstring."""

    def __init__(self, num_envs: int = 1, *, config: FireConfig | None = None,
                 render_mode: str | None = None, dead_agents: str = "stay", **kwargs: Any):
        if (isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer))
                or num_envs < 1):
            raise ValueError(f"num_envs (the grids, B; the VecEnv has B·k sub-envs) must be "
                             f"an integer >= 1, got {num_envs!r}")
        if check_dead_agents(dead_agents) != "stay":
            raise ValueError("the SB3 VecEnv keeps every bulldozer's sub-env until its grid "
                             "ends (dead_agents='stay', a constant number of sub-envs); got "
                             f"dead_agents={dead_agents!r}")
        # resets are done here, right after the step that ends a grid (SB3's convention)
        self._vec = ForestFireVectorEnv(int(num_envs), config, render_mode,
                                        AutoresetMode.DISABLED, **kwargs)
        self.config = self._vec.config
        self.num_grids, self.n_agents = self._vec.num_grids, self._vec.n_agents
        self.plane_names = list(self._vec.plane_names)
        self._pending_seed: int | None = None
        self._pending_options: dict = {}
        self._actions: np.ndarray | None = None
        self._masks = np.ones((self.num_grids * self.n_agents, N_ACTIONS), np.bool_)
        super().__init__(self._vec.num_envs, self._vec.single_observation_space,
                         self._vec.single_action_space)

    @property
    def vector_env(self) -> ForestFireVectorEnv:
        """The underlying Gymnasium vector env (read it, do not step it)."""
        return self._vec

    # -- reset and step -------------------------------------------------------------------
    def reset(self) -> VecEnvObs:
        seed, options = self._pending_seed, self._pending_options
        self._pending_seed, self._pending_options = None, {}
        self._reset_seeds()
        self._reset_options()
        obs, infos = self._vec.reset(seed=seed, options=options or None)
        self.reset_infos = _info_dicts(infos)
        self._masks = infos["action_mask"].astype(np.bool_)
        self._actions = None
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        a = np.asarray(actions)
        if a.shape != (self.num_envs,):
            raise ValueError(f"actions: expected shape ({self.num_envs},) (one per bulldozer "
                             f"of every grid, B·k = {self.num_grids}·{self.n_agents}), "
                             f"got {a.shape}")
        if a.dtype.kind not in "iu":
            raise ValueError(f"actions must be integers in 0..3 (N, S, E, W), got dtype {a.dtype}")
        bad = (a < 0) | (a >= N_ACTIONS)
        if bad.any():
            raise ValueError(f"actions must be in 0..3 (N, S, E, W), got "
                             f"{sorted(set(a[bad].tolist()))} at sub-envs "
                             f"{np.flatnonzero(bad).tolist()}")
        self._actions = a

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() without a step_async(actions) before it")
        actions, self._actions = self._actions, None
        obs, rewards, terminated, truncated, step_info = self._vec.step(actions)
        dones = terminated | truncated
        infos = _info_dicts(step_info, time_limit=truncated & ~terminated)
        masks = step_info["action_mask"]
        if dones.any():
            final_obs = obs
            ended = dones.reshape(self.num_grids, self.n_agents)[:, 0]
            obs, reset_info = self._vec.reset(options={"reset_mask": ended})
            masks = reset_info["action_mask"]  # every grid's mask now, the reset ones' new
            fresh = _info_dicts(reset_info)
            for j in np.flatnonzero(dones):
                infos[j]["terminal_observation"] = final_obs[j]
                self.reset_infos[j] = fresh[j]
        self._masks = masks.astype(np.bool_)
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self._vec.close()

    # -- seeding and options ----------------------------------------------------------------
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Grid b gets ``seed + b`` from the next ``reset()`` (None: a seed drawn from
        NumPy's global generator, as SB3's ``VecEnv.seed`` draws it); the seed of every
        sub-env (its grid's)."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._pending_seed = as_seed(seed)
        self._seeds = [self._pending_seed + b for b in range(self.num_grids)
                       for _ in range(self.n_agents)]
        return self._seeds

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """One dict of :class:`ForestFireVectorEnv` reset options (``"starts"``,
        ``"reset_mask"``) for the next ``reset()``: the sub-envs share that env."""
        if options is not None and not isinstance(options, Mapping):
            raise ValueError("options: the sub-envs share one vector env, so give one dict of "
                             "its reset options (e.g. {'starts': ...}), not one per sub-env; "
                             f"got {type(options).__name__}")
        self._pending_options = dict(options or {})

    # -- masks ------------------------------------------------------------------------------
    def action_masks(self) -> np.ndarray:
        """``(B·k, 4)`` bool: the moves each bulldozer may make now (all True for a dead
        one)."""
        return self._masks.copy()

    # -- the sub-envs as views of one vector env --------------------------------------------
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = self._shared(attr_name)
        return [value] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._all_of(indices, f"set_attr({attr_name!r})")
        setattr(self._vec, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None,
                   **method_kwargs) -> list[Any]:
        chosen = self._indices(indices)
        if method_name == MASK_METHOD:
            masks = self.action_masks(*method_args, **method_kwargs)
            return [masks[j] for j in chosen]
        self._all_of(indices, f"env_method({method_name!r})")
        result = self._shared(method_name)(*method_args, **method_kwargs)
        return [result] * len(chosen)

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False] * len(self._indices(indices))  # no gymnasium.Wrapper around a sub-env

    def _shared(self, name: str) -> Any:
        """The vector env's attribute, or this VecEnv's ``action_masks`` (``AttributeError``
        when neither has it, as ``VecEnv.has_attr`` expects)."""
        return self.action_masks if name == MASK_METHOD else getattr(self._vec, name)

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        chosen = [int(j) for j in self._get_indices(indices)]
        bad = [j for j in chosen if not 0 <= j < self.num_envs]
        if bad:
            raise IndexError(f"sub-env indices {bad} outside 0..{self.num_envs - 1}")
        return chosen

    def _all_of(self, indices: VecEnvIndices, what: str) -> None:
        if sorted(set(self._indices(indices))) != list(range(self.num_envs)):
            raise ValueError(f"{what}: the {self.num_envs} sub-envs share one vector env, so "
                             "this applies to all of them at once (indices=None)")

    # -- render -----------------------------------------------------------------------------
    def get_images(self) -> Sequence[np.ndarray | None]:
        """One ``rgb_array`` frame per grid (its k sub-envs share it)."""
        if self.render_mode != "rgb_array":
            raise NotImplementedError("get_images needs ForestFireVecEnv(render_mode='rgb_array'), "
                                      f"got render_mode={self.render_mode!r}")
        return list(self._vec.render())

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(num_grids={self.num_grids}, n_agents={self.n_agents}, "
                f"num_envs={self.num_envs}, grid_size={self.config.grid_size})")


def _info_dicts(infos: dict[str, np.ndarray],
                time_limit: np.ndarray | None = None) -> list[dict[str, Any]]:
    """The vector env's info arrays as one dict per sub-env, with the Gymnasium env's keys
    and types (Python scalars; the mask an int8 row), and SB3's ``"TimeLimit.truncated"``
    (ended by ``max_cycles`` alone) when ``time_limit`` is given, as ``DummyVecEnv`` adds
    it on every step."""
    keys = ["action_mask", *_SCALAR_KEYS]
    columns = [list(infos["action_mask"]), *(infos[key].tolist() for key in _SCALAR_KEYS)]
    if time_limit is not None:
        keys.append("TimeLimit.truncated")
        columns.append(time_limit.tolist())
    return [dict(zip(keys, row)) for row in zip(*columns)]

