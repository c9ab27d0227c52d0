"""The forest-fire env as a batched TorchRL env (``docs/environment.md``, "Integrations").

:class:`ForestFireEnv` is a TorchRL ``EnvBase`` over ONE ``FireCore(config, num_envs=B)``,
as VMAS plugs into TorchRL: ``batch_size=[B]``, all B fires advance in one kernel call,
and BenchMARL (or any TorchRL collector) steps it directly, without ``SerialEnv``::

    from torchrl.envs.utils import check_env_specs
    from ffire_marl.integrations.torchrl import ForestFireEnv

    env = ForestFireEnv(num_envs=256, grid_size=14, n_bulldozers=2, max_cycles=100)
    env.set_seed(0)  # fire i plays the episodes of parallel_env(...) reset with seed 0 + i
    rollout = env.rollout(100, break_when_any_done=False)

Keywords: ``num_envs`` (B), ``device``, ``observation_layout``, ``action_mask``, ``seed``
and those of :func:`ffire_marl.forest_fire_v0.parallel_env` (``FireConfig`` fields,
``scenario``, ``config``; ``dead_agents`` may only be ``"stay"``).

Tensordict layout (one group, ``"bulldozers"``, of the k bulldozers; MAPPO-style
``ALL_IN_ONE_GROUP``):

* ``("bulldozers", "observation")`` float32 ``[B, k, F]``: the planes of
  ``env.plane_names`` flattened (``observation_layout="flat"``, for BenchMARL's
  ``MlpConfig``), or ``[B, k, N, N, C]`` (``"image"``): channels last, indexed
  ``[y, x, plane]``, which is how BenchMARL's ``CnnConfig`` reads images (it moves the
  last axis to the front before its convolutions). With ``observation_view="egocentric"``
  the planes are each bulldozer's re-centred view, ``config.observation_shape`` = (C + 1,
  V, V) (``docs/environment.md``, "Observation view"); the state stays the grid's.
* ``("bulldozers", "action")`` ``[B, k]`` int64, ``Categorical(4)``: 0 = N, 1 = S,
  2 = E, 3 = W. An action outside 0..3, of another shape or not an integer raises
  ``ValueError``; nothing is cast.
* ``("bulldozers", "action_mask")`` bool ``[B, k, 4]`` (with ``action_mask=True``): the
  allowed moves (``docs/environment.md``, "Action mask"); all True for a dead bulldozer.
* ``("bulldozers", "reward")`` float32 ``[B, k, 1]``; ``("bulldozers", "done")`` and
  ``("bulldozers", "terminated")`` bool ``[B, k, 1]``; ``("bulldozers", "info", key)``
  bool ``[B, k]`` for ``alive``, ``died`` (entered fire on this step) and ``contained``.
* ``"state"`` float32: ``parallel_env(...).state()`` (``env.state_plane_names``), laid
  out as the observations (``[B, S·N·N]`` or ``[B, N, N, S]``).
* ``"done"``, ``"terminated"``, ``"truncated"`` bool ``[B, 1]``.

Semantics are those of ``parallel_env(dead_agents="stay")``: a constant agent set; a
dead bulldozer stays, inert (plane 0 empty, reward 0 after its death step, its actions
ignored), while the survivors play on; every bulldozer terminates with its fire
(nothing burns, or all are dead); ``max_cycles`` is truncation. A finished fire stays
done until it is reset; resets are partial through TorchRL's ``"_reset"`` entries (root
``[B, 1]`` or group ``[B, k, 1]``), which TorchRL's collectors and ``rollout`` write.

Seeding: ``set_seed(s)`` (or ``seed=s``) gives fire i the start-cell stream of seed
``s + i``, so fire i plays exactly the episodes of ``parallel_env(...)`` reset with
``seed=s + i`` and then reset without a seed (:mod:`ffire_marl.rng`).

This module imports torch and torchrl (the ``benchmarl`` extra); ``ffire_marl`` itself
never imports it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from ffire_marl.config import FireConfig
from ffire_marl.core import N_ACTIONS, FireCore
from ffire_marl.info import batch_info, make_dead_inert
from ffire_marl.spaces import global_states, observation_space, state_space
from ffire_marl.validate import as_seed, build_config, check_dead_agents

__all__ = ["GROUP", "INFO_KEYS", "LAYOUTS", "ForestFireEnv"]

GROUP = "bulldozers"  # one group: the bulldozers are alike
LAYOUTS = ("flat", "image")
INFO_KEYS = ("alive", "died", "contained")


def as_layout(planes: np.ndarray, layout: str) -> torch.Tensor:
    """Planes ``(..., C, N, N)`` as a contiguous float32 tensor ``(..., C·N·N)`` ("flat")
    or ``(..., N, N, C)`` ("image"): one copy at most (none for float32 flat)."""
    t = torch.from_numpy(planes)
    t = t.flatten(-3) if layout == "flat" else t.movedim(-3, -1)
    return t.to(torch.float32, memory_format=torch.contiguous_format).contiguous()


class ForestFireEnv(EnvBase):
    """B forest fires x k bulldozers as one TorchRL env of ``batch_size=[B]``; see the
    module docstring."""

    def __init__(self, num_envs: int = 1, device: Any = "cpu", observation_layout: str = "flat",
                 action_mask: bool = True, seed: int | None = None,
                 config: FireConfig | None = None, dead_agents: str = "stay",
                 render_mode: str | None = None, **kwargs: Any):
        cfg = build_config(config, **kwargs)
        if (isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer))
                or num_envs < 1):
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if observation_layout not in LAYOUTS:
            raise ValueError(f"observation_layout must be one of {LAYOUTS}, "
                             f"got {observation_layout!r}")
        if not isinstance(action_mask, bool):
            raise ValueError(f"action_mask must be True or False, got {action_mask!r}")
        if check_dead_agents(dead_agents) != "stay":
            raise ValueError("the TorchRL env runs dead_agents='stay' (a constant agent set, "
                             f"as TorchRL's batched tensors need); got dead_agents={dead_agents!r}")
        if render_mode is not None:
            raise ValueError(f"the TorchRL env does not render; got render_mode={render_mode!r} "
                             "(render a forest_fire_v0.parallel_env seeded alike)")
        B, K = int(num_envs), cfg.n_bulldozers
        super().__init__(device=device, batch_size=torch.Size([B]))
        self.config = cfg
        self.num_envs, self.n_agents = B, K
        self.observation_layout = observation_layout
        self.action_mask = action_mask
        self.agent_names = [f"bulldozer_{k}" for k in range(K)]
        self.group_map = {GROUP: list(self.agent_names)}
        self.plane_names = list(cfg.plane_names)
        self.state_plane_names = list(cfg.state_plane_names)
        self._core = FireCore(cfg, num_envs=B)
        self._terminated = np.zeros(B, np.bool_)  # sticky until the fire is reset
        self._truncated = np.zeros(B, np.bool_)
        self._make_specs()
        if seed is not None:
            self.set_seed(seed)

    @property
    def core(self) -> FireCore:
        """The underlying batched :class:`FireCore` (read it, do not step it)."""
        return self._core

    # -- specs --------------------------------------------------------------------------
    def _make_specs(self) -> None:
        """Unbatched specs (EnvBase expands them to ``[B, ...]``), as VMAS builds them."""
        cfg, K, dev, flag = self.config, self.n_agents, self.device, torch.bool
        layout = self.observation_layout
        obs_high = as_layout(observation_space(cfg).high, layout)
        group_obs = {"observation": _plane_spec(obs_high.expand(K, *obs_high.shape), dev),
                     "info": Composite({key: Categorical(2, (K,), dtype=flag, device=dev)
                                        for key in INFO_KEYS}, shape=(K,), device=dev)}
        if self.action_mask:
            group_obs["action_mask"] = Categorical(2, (K, N_ACTIONS), dtype=flag, device=dev)
        self.full_observation_spec_unbatched = Composite({
            GROUP: Composite(group_obs, shape=(K,), device=dev),
            "state": _plane_spec(as_layout(state_space(cfg).high, layout), dev),
        }, device=dev)
        self.full_action_spec_unbatched = Composite({GROUP: Composite(
            {"action": Categorical(N_ACTIONS, (K,), dtype=torch.int64, device=dev)},
            shape=(K,), device=dev)}, device=dev)
        self.full_reward_spec_unbatched = Composite({GROUP: Composite(
            {"reward": Unbounded((K, 1), dtype=torch.float32, device=dev)},
            shape=(K,), device=dev)}, device=dev)
        done = lambda *shape: Categorical(2, shape, dtype=flag, device=dev)  # noqa: E731
        self.full_done_spec_unbatched = Composite({
            "done": done(1), "terminated": done(1), "truncated": done(1),
            GROUP: Composite({"done": done(K, 1), "terminated": done(K, 1)},
                             shape=(K,), device=dev),
        }, device=dev)

    # -- EnvBase ------------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        """Fire i gets the stream of ``seed + i`` (fresh entropy when None); it applies
        from the next reset of each fire."""
        self._core.seed(None if seed is None else as_seed(seed))

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        mask = self._reset_mask(tensordict)
        self._core.reset(mask=mask)
        chosen = slice(None) if mask is None else mask
        self._terminated[chosen] = False
        self._truncated[chosen] = False
        return self._output(died=None, rewards=None)

    def _reset_mask(self, tensordict: TensorDictBase | None) -> np.ndarray | None:
        """The fires to reset: those of the root or the group ``"_reset"`` (all when
        neither is given)."""
        if tensordict is None:
            return None
        masks = [tensordict.get(key, None) for key in ("_reset", (GROUP, "_reset"))]
        masks = [m.reshape(self.num_envs, -1).any(-1) for m in masks if m is not None]
        if not masks:
            return None
        mask = masks[0] if len(masks) == 1 else masks[0] | masks[1]
        return mask.cpu().numpy()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = self._actions(tensordict.get((GROUP, "action"), None))
        res = self._core.step(actions)
        self._terminated |= res.terminated
        self._truncated |= res.truncated
        return self._output(died=res.died, rewards=res.rewards)

    def _actions(self, action: torch.Tensor | None) -> np.ndarray:
        """``("bulldozers", "action")`` as the core's ``(B, k)`` int array, checked."""
        key, shape = f"('{GROUP}', 'action')", (self.num_envs, self.n_agents)
        if action is None:
            raise ValueError(f"the tensordict has no {key} entry")
        if tuple(action.shape) != shape:
            raise ValueError(f"{key}: expected shape {shape} (categorical, one int per "
                             f"bulldozer), got {tuple(action.shape)}")
        if action.dtype.is_floating_point or action.dtype.is_complex or action.dtype == torch.bool:
            raise ValueError(f"{key} must be integers in 0..3 (N, S, E, W), "
                             f"got dtype {action.dtype}")
        a = action.detach().cpu().numpy()
        bad = (a < 0) | (a >= N_ACTIONS)
        if bad.any():
            raise ValueError(f"{key} must be in 0..3 (N, S, E, W), "
                             f"got {sorted(set(a[bad].tolist()))}")
        return a

    # -- the core's arrays as tensors, once per step ---------------------------------------
    def _output(self, died: np.ndarray | None, rewards: np.ndarray | None) -> TensorDictBase:
        """Observations, masks, infos, state, dones (and rewards) from fresh arrays: the
        core overwrites its own on the next step, and TorchRL keeps a rollout's steps and
        writes into done entries during partial resets, so every tensor here owns its
        memory and none is shared by two keys."""
        core, B, K = self._core, self.num_envs, self.n_agents
        planes = core.observe()  # (B, k) + observation_shape int8, fresh
        info = batch_info(core, died)
        make_dead_inert(info)
        term, trunc = self._terminated[:, None], self._truncated[:, None]
        done = term | trunc
        group = {
            "observation": as_layout(planes, self.observation_layout),
            "info": _tensordict({"alive": torch.from_numpy(info["alive"]),
                                 "died": torch.from_numpy(info["died"]),
                                 "contained": _per_bulldozer(info["contained"], K)}, (B, K)),
            "done": _per_bulldozer(done, K), "terminated": _per_bulldozer(term, K),
        }
        if self.action_mask:  # 0/1 int8 read as bool: zero-copy
            group["action_mask"] = torch.from_numpy(info["action_mask"].view(np.bool_))
        if rewards is not None:
            group["reward"] = torch.from_numpy(rewards).to(torch.float32).unsqueeze(-1)
        out = _tensordict({
            GROUP: _tensordict(group, (B, K)),
            "state": as_layout(global_states(core, planes), self.observation_layout),
            "done": torch.from_numpy(done), "terminated": torch.from_numpy(term.copy()),
            "truncated": torch.from_numpy(trunc.copy()),
        }, (B,))
        return out if self.device == _CPU else out.to(self.device)

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(num_envs={self.num_envs}, n_agents={self.n_agents}, "
                f"grid_size={self.config.grid_size}, observation_layout="
                f"{self.observation_layout!r}, device={self.device})")


_CPU = torch.device("cpu")


def _tensordict(source: dict, batch_size: tuple) -> TensorDict:
    """A CPU TensorDict of checked tensors without TensorDict's per-value checks (as
    TorchRL's own Brax and Gym wrappers build theirs: the checks cost more than a step)."""
    return TensorDict._new_unsafe(source, batch_size=torch.Size(batch_size), device=_CPU)


def _per_bulldozer(x: np.ndarray, k: int) -> torch.Tensor:
    """``(B, ...)`` per fire as a fresh ``(B, k, ...)`` tensor."""
    return torch.from_numpy(np.repeat(x[:, None], k, axis=1))


def _plane_spec(high: torch.Tensor, device) -> Bounded | Unbounded:
    """``Bounded(0, high)`` float32, or ``Unbounded`` when a plane has no upper bound
    (the continuous state planes)."""
    if torch.isinf(high).any():
        return Unbounded(high.shape, dtype=torch.float32, device=device)
    return Bounded(torch.zeros_like(high), high.clone(), high.shape, dtype=torch.float32,
                   device=device)
