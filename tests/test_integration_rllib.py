"""The RLlib integration (``ffire_marl.integrations.rllib``): the registered env keeps a
constant agent set, ``dead_agents="remove"`` is refused, one PPO iteration trains, and
two runs of ``examples/rllib_ppo.py`` with the same seed are equal.

Skipped unless ``ray[rllib]`` (with torch) is installed: plain ``ray`` ships the
``ray.rllib`` package without its dependencies, so importing it fails there. CI runs this
file in a venv of its own with ``FFIRE_MARL_REQUIRE_RLLIB=1``, where a failed import is
an error instead of a skip."""

from __future__ import annotations

import importlib
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest


def _import_or_skip(name: str) -> None:
    if os.environ.get("FFIRE_MARL_REQUIRE_RLLIB") == "1":
        importlib.import_module(name)  # the RLlib venv: it must be there
    else:
        pytest.importorskip(name)


_import_or_skip("ray.rllib")
_import_or_skip("ray.rllib.algorithms.ppo")  # pulls in RLlib's dependencies (dm-tree, ...)
_import_or_skip("torch")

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


ROOT = Path(__file__).resolve().parents[1]
# two PYTHONHASHSEED values under which a set of the two agent IDs iterates in opposite orders
OPPOSITE_HASH_SEEDS = ("1", "5")

AGENT_ORDER = """
from ray.rllib.connectors.connector_v2 import ConnectorV2
from ray.rllib.env.multi_agent_episode import MultiAgentEpisode
episode = MultiAgentEpisode(agent_module_ids={"bulldozer_0": "shared", "bulldozer_1": "shared"})
episode.add_env_reset(observations={"bulldozer_0": 0, "bulldozer_1": 0}, infos={})
print(*(e.agent_id for e in ConnectorV2.single_agent_episode_iterator([episode])))
"""


def _python(args: list[str], hash_seed: str) -> str:
    """stdout of ``python *args`` in the repository root, with ``PYTHONHASHSEED=hash_seed``."""
    env = {**os.environ, "PYTHONHASHSEED": hash_seed}
    return subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, check=True, timeout=600).stdout


def test_rllib_batches_the_agents_in_the_order_of_their_string_hashes():
    """The cause of unequal runs: RLlib's connectors put each agent's observation into the
    shared module's batch in the iteration order of a set of agent IDs, which follows the
    process's hash seed; so the same seeds sample actions for the bulldozers in another order."""
    orders = {_python(["-c", AGENT_ORDER], h).strip() for h in OPPOSITE_HASH_SEEDS}
    assert orders == {"bulldozer_0 bulldozer_1", "bulldozer_1 bulldozer_0"}


def test_the_example_gives_equal_runs_for_one_seed_whatever_the_hash_seed():
    """``examples/rllib_ppo.py`` reruns itself with ``PYTHONHASHSEED=HASH_SEED``: started
    under the two opposite hash seeds above, it prints the same returns and weights."""
    args = ["examples/rllib_ppo.py", "--iterations", "1", "--seed", "3"]
    runs = [[line for line in _python(args, h).splitlines() if not line.startswith("done in")]
            for h in OPPOSITE_HASH_SEEDS]
    assert runs[0][0].startswith("iteration 1: episode_return_mean=")
    assert runs[0][-1].startswith("policy weights digest: ")
    assert runs[0] == runs[1]
