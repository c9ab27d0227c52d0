"""The RLlib integration (``ffire_marl.integrations.rllib``): the registered env keeps a
constant agent set, ``dead_agents="remove"`` is refused, and one PPO iteration trains.

Skipped unless ``ray[rllib]`` (with torch) is installed: plain ``ray`` ships the
``ray.rllib`` package without its dependencies, so importing it fails there."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("ray.rllib")
pytest.importorskip("ray.rllib.algorithms.ppo")  # pulls in RLlib's dependencies (dm-tree, ...)
pytest.importorskip("torch")

import ray  # noqa: E402
from ray.tune.registry import ENV_CREATOR, _global_registry  # noqa: E402

from ffire_marl.integrations import rllib  # noqa: E402

ENV_CONFIG = {"grid_size": 10, "n_bulldozers": 2, "max_cycles": 100}
AGENTS = ["bulldozer_0", "bulldozer_1"]


def registered_creator(name: str):
    """The env creator Tune hands to RLlib's env runners under ``name``."""
    return _global_registry.get(ENV_CREATOR, rllib.register(name))


def test_dead_agents_remove_is_refused():
    creator = registered_creator("forest_fire_test_refuse")
    with pytest.raises(ValueError, match="dead_agents='remove'.*constant agent set"):
        creator({**ENV_CONFIG, "dead_agents": "remove"})
    with pytest.raises(ValueError, match="constant agent set"):
        rllib.ppo_config({"dead_agents": "remove"})
    # "stay", given or not, is accepted
    assert creator({**ENV_CONFIG, "dead_agents": "stay"}).par_env.dead_agents == "stay"


def _episode_with_a_death(env, rng: np.random.Generator, seed: int):
    """Random, unmasked actions until a bulldozer dies; then the step results and the
    death step's outcome (None if the episode ended with no death)."""
    obs, _ = env.reset(seed=seed)
    assert sorted(obs) == AGENTS
    while True:
        actions = {a: int(rng.integers(4)) for a in env.par_env.agents}
        obs, rew, term, trunc, infos = env.step(actions)
        if any(not i["alive"] for i in infos.values()):
            return obs, rew, term, trunc, infos
        if term["__all__"] or trunc["__all__"]:
            return None


def test_the_agent_set_stays_constant_after_a_death():
    env = registered_creator("forest_fire_test_agents")(ENV_CONFIG)
    rng = np.random.default_rng(0)
    for seed in range(200):  # random moves die within a few episodes
        out = _episode_with_a_death(env, rng, seed)
        if out is not None and not (out[2]["__all__"] or out[3]["__all__"]):
            break
    else:
        pytest.fail("no bulldozer died mid-episode in 200 random episodes")
    obs, rew, term, trunc, infos = out
    dead = [a for a in AGENTS if not infos[a]["alive"]]
    assert sorted(obs) == sorted(env.par_env.agents) == AGENTS  # the dead one is still listed
    assert not any(term[a] or trunc[a] for a in dead)  # it terminates with the episode
    # the episode goes on for at least one more step, the dead bulldozer in it and inert
    obs, rew, term, trunc, infos = env.step({a: int(rng.integers(4)) for a in AGENTS})
    assert sorted(obs) == sorted(rew) == sorted(infos) == AGENTS
    assert all(rew[a] == 0 and infos[a]["action_mask"].tolist() == [1, 1, 1, 1] for a in dead)
    if not (term["__all__"] or trunc["__all__"]):
        assert sorted(env.par_env.agents) == AGENTS


@pytest.fixture(scope="module")
def ray_session():
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_one_ppo_iteration_trains_the_shared_policy(ray_session):
    config = (
        rllib.ppo_config({**ENV_CONFIG, "max_cycles": 50}, name="forest_fire_test_ppo")
        .env_runners(num_env_runners=0)
        .learners(num_learners=0)
        .training(train_batch_size=200, minibatch_size=100, num_epochs=1)
        .debugging(seed=0)
    )
    algo = config.build_algo()
    try:
        module = algo.get_module(rllib.SHARED_POLICY)
        # FlattenObservations: the module sees C*N*N floats, not the int8 (C, N, N) image
        assert module.observation_space.shape == (4 * 10 * 10,)
        assert module.observation_space.dtype == np.float32
        result = algo.train()
    finally:
        algo.stop()
    runners = result["env_runners"]
    assert runners["num_episodes"] >= 1  # 200 env steps, at most 50 per episode
    assert math.isfinite(runners["episode_return_mean"])
    assert 1 <= runners["episode_len_mean"] <= 50
    assert sorted(runners["agent_episode_returns_mean"]) == AGENTS  # both map to one module
    assert list(runners["module_episode_returns_mean"]) == [rllib.SHARED_POLICY]
    assert math.isfinite(result["learners"][rllib.SHARED_POLICY]["total_loss"])
