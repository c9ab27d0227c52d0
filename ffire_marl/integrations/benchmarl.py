"""The forest-fire env as a BenchMARL task (``docs/environment.md``, "Integrations").

``ForestFireTask.FOREST_FIRE.get_task(config={...})`` gives a task that BenchMARL's
algorithms (MAPPO, IPPO, QMIX, VDN, ...) train on with no code of the user's::

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment
    from benchmarl.models import MlpConfig
    from ffire_marl.integrations.benchmarl import ForestFireTask
    from ffire_marl.integrations.benchmarl_cpu import cpu_experiment_config

    task = ForestFireTask.FOREST_FIRE.get_task(config={"n_bulldozers": 2, "max_cycles": 100})
    Experiment(task, MappoConfig.get_from_yaml(), MlpConfig.get_from_yaml(),
               MlpConfig.get_from_yaml(), seed=0, config=cpu_experiment_config()).run()

The config holds keywords of ``forest_fire_v0.parallel_env`` (``FireConfig`` fields or
``scenario``) and three of the task's own:

* ``backend``: ``"batched"`` (default) runs the task on ONE batched TorchRL env,
  :class:`ffire_marl.integrations.torchrl.ForestFireEnv` with ``num_envs`` fires, as
  VMAS tasks run: BenchMARL sees ``batch_size == (num_envs,)`` and steps it directly,
  without ``SerialEnv``. ``"pettingzoo"`` runs ``num_envs`` PettingZoo copies through
  TorchRL's ``PettingZooWrapper`` in a ``SerialEnv`` (the route before the batched env,
  for comparison: what a learner reads is laid out alike, but collection is many times
  slower; ``benchmarks/benchmarl_speed.py``). Its infos are float and also hold
  ``n_burning``, ``houses_burnt`` and ``undamaged_fraction``; the batched env's are bool.
* ``observation_layout``: ``"flat"`` (default; a float vector per bulldozer for
  BenchMARL's default ``MlpConfig``) or ``"image"`` (float ``(N, N, C)``, channels last,
  as BenchMARL's ``CnnConfig`` reads images; ``(V, V, C + 1)`` in the egocentric
  ``observation_view``). The centralised state is laid out alike, over the whole grid.
* ``action_mask``: ``True`` (default) hands the env's action masks to BenchMARL, whose
  policies then never pick a move into fire (so never die); ``False`` trains unmasked.

What the task fixes, and why:

* ``dead_agents="stay"``: the agent set is constant, a dead bulldozer is inert and the
  survivors play on until the episode ends (TorchRL's batched tensors need a constant
  agent set; its PettingZoo wrapper would otherwise reset at the first death).
* ``max_cycles`` must be set (default 100): BenchMARL's evaluation rollouts need it.
* The state is ``env.state()``: a plane per bulldozer, so a critic or mixer tells them
  apart.
* Seeding: fire (or copy) ``i`` of an env BenchMARL asks for with ``seed`` plays the
  episodes of the PettingZoo env seeded ``seed + i``. The batched env does this itself;
  the PettingZoo route seeds its copies apart (BenchMARL seeds every copy alike).
  On the PettingZoo route TorchRL's wrapper spends the seeded reset when it wraps a
  copy, so its episodes start one later than the batched env's: the two backends play
  different fires for the same seed.
* No render during evaluation; BenchMARL's ``parallel_collection`` does not apply.
"""

from __future__ import annotations

import copy
from typing import Any, Callable

import torch
from benchmarl.environments.common import Task, TaskClass
from pettingzoo.utils import BaseParallelWrapper
from torchrl.data import Composite
from torchrl.envs import (DTypeCastTransform, EnvBase, FlattenObservation, PermuteTransform,
                          PettingZooWrapper, SerialEnv, Transform)

from ffire_marl import forest_fire_v0
from ffire_marl.integrations.torchrl import GROUP, LAYOUTS, ForestFireEnv

DEFAULTS: dict[str, Any] = {"grid_size": 10, "n_bulldozers": 2, "max_cycles": 100}
BACKENDS = ("batched", "pettingzoo")
TASK_KEYS = ("observation_layout", "action_mask", "backend")


def env_keywords(config: dict[str, Any]) -> dict[str, Any]:
    """The ``parallel_env`` keywords of a task config (validated by the env itself)."""
    kwargs = {k: v for k, v in config.items() if k not in TASK_KEYS}
    if kwargs.get("dead_agents", "stay") != "stay":
        raise ValueError("the BenchMARL task runs dead_agents='stay' (a constant agent set); "
                         f"got dead_agents={kwargs['dead_agents']!r}")
    if kwargs.get("max_cycles") is None:
        raise ValueError("the BenchMARL task needs max_cycles (an int): BenchMARL's "
                         "evaluation rollouts are step-limited")
    kwargs["dead_agents"] = "stay"
    return kwargs


def check_task_keys(config: dict[str, Any]) -> None:
    """The task's own keys (``backend``, ``observation_layout``, ``action_mask``)."""
    if config.get("backend", "batched") not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {config['backend']!r}")
    if config.get("observation_layout", "flat") not in LAYOUTS:
        raise ValueError(f"observation_layout must be one of {LAYOUTS}, "
                         f"got {config['observation_layout']!r}")
    if not isinstance(config.get("action_mask", True), bool):
        raise ValueError(f"action_mask must be True or False, got {config['action_mask']!r}")


def make_batched_env(config: dict[str, Any], num_envs: int, seed: int | None,
                     device) -> ForestFireEnv:
    """The batched env (batch size ``(num_envs,)``) of the task config; fire i is seeded
    ``seed + i``."""
    return ForestFireEnv(num_envs=num_envs, device=device, seed=seed,
                         observation_layout=config.get("observation_layout", "flat"),
                         action_mask=config.get("action_mask", True), **env_keywords(config))


class _NoActionMask(BaseParallelWrapper):
    """Drops ``action_mask`` from the infos, so TorchRL's wrapper sees none."""

    def reset(self, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        return obs, _without_mask(infos)

    def step(self, actions):
        obs, rew, term, trunc, infos = self.env.step(actions)
        return obs, rew, term, trunc, _without_mask(infos)

    def state(self):
        return self.env.state()


def _without_mask(infos: dict) -> dict:
    return {a: {k: v for k, v in info.items() if k != "action_mask"} for a, info in infos.items()}


def make_env(config: dict[str, Any], seed: int | None, device) -> EnvBase:
    """One PettingZoo copy of the task config as a TorchRL env (batch size ``()``): the
    ``"pettingzoo"`` backend's unit."""
    env = forest_fire_v0.parallel_env(**env_keywords(config))
    group_map = {GROUP: list(env.possible_agents)}
    if not config.get("action_mask", True):
        env = _NoActionMask(env)
    return PettingZooWrapper(env, return_state=True, categorical_actions=True, seed=seed,
                             group_map=group_map, device=device)


class ForestFireClass(TaskClass):
    """The task behind :class:`ForestFireTask`; its config is explained in the module docstring."""

    def __init__(self, name: str, config: dict[str, Any] | None):
        config = {**DEFAULTS, **(config or {})}
        check_task_keys(config)
        probe = forest_fire_v0.parallel_env(**env_keywords(config))  # bad keywords fail here
        self._agents = list(probe.possible_agents)
        super().__init__(name, config)

    @property
    def backend(self) -> str:
        """``"batched"`` (one ``ForestFireEnv``) or ``"pettingzoo"`` (copies in a ``SerialEnv``)."""
        return self.config.get("backend", "batched")

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device) -> Callable[[], EnvBase]:
        """An env of batch size ``(num_envs,)`` either way, so BenchMARL never wraps it."""
        config = copy.deepcopy(self.config)
        if self.backend == "batched":
            return lambda: make_batched_env(config, num_envs, seed, device)
        makers = [_maker(config, None if seed is None else seed + i, device)
                  for i in range(num_envs)]
        return lambda: _Copies(num_envs, makers, device=device)

    def supports_continuous_actions(self) -> bool:
        return False

    def supports_discrete_actions(self) -> bool:
        return True

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return int(self.config["max_cycles"])

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return {GROUP: list(self._agents)}

    def get_env_transforms(self, env: EnvBase) -> list[Transform]:
        if self.backend == "batched":
            return []  # the batched env gives float32 in the layout asked for
        keys = [(group, "observation") for group in self.group_map(env)] + ["state"]
        shape = FlattenObservation(-3, -1, in_keys=keys)
        if self.config.get("observation_layout", "flat") == "image":
            shape = PermuteTransform((-2, -1, -3), in_keys=keys)
        return [DTypeCastTransform(torch.int8, torch.float32, in_keys=keys), shape]

    def observation_spec(self, env: EnvBase) -> Composite:
        return _only(env, self.group_map(env), "observation")

    def info_spec(self, env: EnvBase) -> Composite | None:
        return _only(env, self.group_map(env), "info")

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        spec = _only(env, self.group_map(env), "action_mask")
        return None if spec.is_empty() else spec

    def state_spec(self, env: EnvBase) -> Composite:
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    @staticmethod
    def env_name() -> str:
        return "ffire_marl"


class _Copies(SerialEnv):
    """A ``SerialEnv`` that may be closed unused (BenchMARL closes its evaluation env even
    when evaluation is off, and a never-started ``SerialEnv`` raises on close)."""

    def close(self, *, raise_if_closed: bool = True) -> None:
        super().close(raise_if_closed=False)


def _maker(config: dict[str, Any], seed: int | None, device) -> Callable[[], EnvBase]:
    return lambda: make_env(config, seed, device)


def _only(env: EnvBase, group_map: dict, key: str) -> Composite:
    """The env's observation spec keeping, per group, only ``key`` (empty groups dropped)."""
    spec = env.full_observation_spec_unbatched.clone()
    del spec["state"]
    for group in group_map:
        for k in list(spec[group].keys()):
            if k != key:
                del spec[group][k]
        if spec[group].is_empty():
            del spec[group]
    return spec


class ForestFireTask(Task):
    """BenchMARL's enum of the forest-fire tasks."""

    FOREST_FIRE = None

    @staticmethod
    def associated_class():
        return ForestFireClass

    def get_from_yaml(self, path: str | None = None) -> TaskClass:
        """With no path, the defaults (k = 2 on 10 x 10, ``max_cycles=100``): BenchMARL's
        own task folder has no file for this task."""
        if path is None:
            return self.get_task(config=dict(DEFAULTS))
        from benchmarl.utils import _read_yaml_config

        return self.get_task(config=_read_yaml_config(path))
