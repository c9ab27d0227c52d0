"""RLlib (new API stack) for the PettingZoo forest-fire env: one PPO policy for all bulldozers.

Needs ``ray[rllib]`` and ``torch``; ``ffire_marl`` itself never imports this module.

* :func:`register` registers an env creator with Tune's registry (``register_env``). The
  creator takes RLlib's ``env_config`` dict of :func:`ffire_marl.forest_fire_v0.parallel_env`
  keywords and wraps the env in RLlib's ``ParallelPettingZooEnv``.
* :func:`ppo_config` returns a ``PPOConfig`` (torch, new API stack) with a single policy
  ``"shared"`` that every ``bulldozer_i`` maps to. Training hyperparameters (batch sizes,
  learning rate, env runners, ...) are left at RLlib's defaults for you to tune.

Why the pieces are as they are:

* ``dead_agents="stay"`` is forced: RLlib's multi-agent episodes want the agent set to stay
  the same from reset to the episode's end, so a dead bulldozer stays in ``agents``, inert
  (its actions are ignored, its reward is 0, its action mask all ones), and terminates with
  everyone else. ``dead_agents="remove"`` is rejected with ``ValueError``. A dead
  bulldozer's inert steps are sampled and trained on like any other (reward 0).
* Connector: the ``FlattenObservations`` env-to-module connector (``multi_agent=True``), the
  only one added to RLlib's defaults. The observation is a channels-first ``(C, N, N)`` int8
  image, but RLlib's default encoder takes a 3-D Box for a channels-last image: it has no
  default CNN for most N (``ValueError``), and for N = 10 it silently builds one that reads
  C as the height and N as the channels. The connector turns each observation into a flat
  float32 vector of ``C * N * N`` numbers (int8 -> float32; the product of
  ``config.observation_shape`` in any ``observation_view``), which the default MLP encoder
  takes, and writes it back into the episodes, so the learner trains on the same vectors
  (no learner connector is needed).
* ``infos[agent]["action_mask"]`` is advisory and not used: the policy learns to avoid the
  fire from the death penalty.
* Episode length: ``max_cycles`` defaults to ``None`` (no limit), which is fine for RLlib,
  because every episode ends when the fire burns out (or every bulldozer is dead); pass
  ``max_cycles`` in ``env_config`` to bound episodes (and so the time of a rollout).
* Returns: RLlib's ``result["env_runners"]["episode_return_mean"]`` sums the rewards of all
  bulldozers (with ``reward_sharing="team"`` each gets the team reward while it lives, 0
  once dead), averaged over the last ``metrics_num_episodes_for_smoothing`` (100) episodes;
  ``agent_episode_returns_mean`` gives each bulldozer's.
* Reproducibility: ``.debugging(seed=s)`` seeds ``random``, NumPy and torch in each env
  runner (``s`` plus the runner's index) and the env at its first reset, yet two runs with
  the same ``s`` still differ unless ``PYTHONHASHSEED`` is fixed. RLlib iterates a
  multi-agent episode's agent IDs as a ``set`` (``MultiAgentEpisode.agent_ids``,
  ``get_agents_that_stepped``), and a set of strings iterates in the order of their
  hashes, which Python salts at random in each process. That order is the row order of
  the shared module's batch, so it decides which bulldozer gets which sampled action and
  how the learner's minibatches fall. Start Python with ``PYTHONHASHSEED`` set, e.g.
  ``PYTHONHASHSEED=0 python train.py`` (``examples/rllib_ppo.py`` reruns itself with
  :data:`HASH_SEED`); remote env runners started by a local ``ray.init()`` inherit it
  from the driver (on a cluster, set it where the workers start).

Example::

    from ffire_marl.integrations import rllib
    algo = rllib.ppo_config({"grid_size": 10, "n_bulldozers": 2, "max_cycles": 100}).build_algo()
    result = algo.train()
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.connectors.env_to_module import FlattenObservations
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.tune.registry import register_env

from ffire_marl import forest_fire_v0

__all__ = ["HASH_SEED", "SHARED_POLICY", "env_creator", "ppo_config", "register"]

SHARED_POLICY = "shared"
# PYTHONHASHSEED for reproducible runs: RLlib orders the agents by their string hashes
HASH_SEED = "0"


def _env_kwargs(env_config: Mapping[str, Any] | None) -> dict[str, Any]:
    """``parallel_env`` keywords from ``env_config``, with ``dead_agents="stay"``."""
    kwargs = dict(env_config or {})  # also turns RLlib's EnvContext into a plain dict
    mode = kwargs.setdefault("dead_agents", "stay")
    if mode != "stay":
        raise ValueError(
            f"dead_agents={mode!r} is not supported with RLlib: its multi-agent episodes need "
            "a constant agent set, so dead bulldozers must stay in `agents` "
            "(leave dead_agents out or pass dead_agents='stay')"
        )
    return kwargs


def env_creator(env_config: Mapping[str, Any] | None = None) -> ParallelPettingZooEnv:
    """The env RLlib builds: ``parallel_env(**env_config, dead_agents="stay")``, wrapped in
    ``ParallelPettingZooEnv``."""
    return ParallelPettingZooEnv(forest_fire_v0.parallel_env(**_env_kwargs(env_config)))


def register(name: str = "forest_fire") -> str:
    """Register :func:`env_creator` with Tune under ``name`` and return ``name``."""
    register_env(name, env_creator)
    return name


def _to_shared(agent_id: Any, episode: Any = None, **kwargs: Any) -> str:
    """Policy mapping: every bulldozer acts with (and trains) the one shared policy."""
    return SHARED_POLICY


def _flatten_connector(env: Any = None, spaces: Any = None, device: Any = None):
    """Env-to-module connector: each agent's int8 (C, H, W) observation -> flat float32."""
    return FlattenObservations(multi_agent=True)


def ppo_config(env_config: Mapping[str, Any] | None = None, name: str = "forest_fire") -> PPOConfig:
    """A ``PPOConfig`` for the env with ``env_config`` keywords, one policy for all bulldozers.

    Registers the env under ``name`` (see :func:`register`), so the config can be built
    right away; ``dead_agents="remove"`` raises ``ValueError`` here already.
    """
    env_config = _env_kwargs(env_config)
    return (
        PPOConfig()
        .api_stack(enable_rl_module_and_learner=True, enable_env_runner_and_connector_v2=True)
        .environment(register(name), env_config=env_config)
        .framework("torch")
        .multi_agent(policies={SHARED_POLICY}, policy_mapping_fn=_to_shared)
        # one default (MLP) module, shared: its spaces come from the flattened observations
        .rl_module(rl_module_spec=MultiRLModuleSpec(
            rl_module_specs={SHARED_POLICY: RLModuleSpec()}))
        .env_runners(env_to_module_connector=_flatten_connector)
    )
