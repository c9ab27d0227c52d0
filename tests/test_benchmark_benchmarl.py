"""The benchmark's BenchMARL cells: training episodes counted as for every learner, and
the trained policy played by our own episode runner."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("benchmarl")

import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402

from baselines.agents.rollout import run_episodes  # noqa: E402
from baselines.experiments.multi.benchmarl_cell import EpisodeRecorder, train_seed  # noqa: E402
from baselines.experiments.multi.cells import (BENCHMARK_SCENARIOS, Cell, cell_fire_config,  # noqa: E402
                                             cells)
from ffire_marl.integrations.benchmarl import GROUP  # noqa: E402

pytestmark = [pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested"),
              pytest.mark.filterwarnings("ignore:SyncDataCollector has been deprecated")]


def batch(rewards, alive, died, contained, done):
    """A collector batch of one env: (T, k) rewards, alive and died after each step."""
    E, T, k = 1, len(rewards), len(rewards[0])
    f = lambda x, dt: torch.tensor(np.asarray(x), dtype=dt).reshape(E, T, k, 1)  # noqa: E731
    info = TensorDict({"alive": f(alive, torch.bool)[..., 0], "died": f(died, torch.bool)[..., 0],
                       "contained": f(np.repeat(np.asarray(contained)[:, None], k, 1), torch.bool)[..., 0]},
                      batch_size=[E, T, k])
    group = TensorDict({"reward": f(rewards, torch.float32), "info": info}, batch_size=[E, T, k])
    nxt = TensorDict({GROUP: group, "done": torch.tensor(done).reshape(E, T, 1)}, batch_size=[E, T])
    return TensorDict({"next": nxt}, batch_size=[E, T])


def test_recorder_counts_the_team_return_over_bulldozers_alive_at_each_step():
    rec = EpisodeRecorder()
    # k = 2: bulldozer 1 dies on step 2 (its -1000 counts, shared by the two alive at the
    # start); from step 3 only bulldozer 0 counts; the episode ends contained on step 4
    rec.on_batch_collected(batch(rewards=[[-1, -1], [-1, -1001]], alive=[[1, 1], [1, 0]],
                                 died=[[0, 0], [0, 1]], contained=[0, 0], done=[False, False]))
    rec.on_batch_collected(batch(rewards=[[-1, 0], [1500, 0], [-1, -1]], alive=[[1, 0], [1, 0], [1, 1]],
                                 died=[[0, 0], [0, 0], [0, 0]], contained=[0, 1, 0],
                                 done=[False, True, False]))
    assert rec.rows == [(-1 - 501 - 1 + 1500, 4, True, True)]
    assert rec.running.ret[0] == -1 and rec.running.length[0] == 1  # the next episode's start


@pytest.mark.parametrize("algorithm", ["mappo", "qmix"])
def test_a_trained_policy_plays_masked_through_our_runner(algorithm, tmp_path):
    fire = cell_fire_config(Cell("wildland-wind", 10, 2, algorithm))
    rows, policy = train_seed(fire, algorithm, 3, 2000, tmp_path)
    assert rows and all(length >= 1 for _, length, _, _ in rows)
    log = run_episodes(policy, fire, 8, num_envs=4, seed=1)
    assert len(log) == 8 and not log.died.any()  # masked policies never step into fire


@pytest.mark.parametrize("learner", ["ippo-cpu", "qmix-cpu"])
def test_the_second_editions_learners_train_on_the_batched_env(learner, tmp_path):
    from baselines.experiments.multi.cells import LEARNERS

    option = LEARNERS[learner].option
    fire = cell_fire_config(Cell("wildland-wind", 10, 2, learner))
    # one batch of the shipped CPU config: 64 fires x 100 steps, so every episode that
    # ended is at most 100 steps long
    rows, policy = train_seed(fire, option("algorithm"), 3, 6400, tmp_path, option("route"))
    lengths = [length for _, length, _, _ in rows]
    assert rows and max(lengths) <= 100 and sum(lengths) <= 6400
    log = run_episodes(policy, fire, 8, num_envs=4, seed=1)
    assert len(log) == 8 and not log.died.any()


def test_an_unknown_route_is_named(tmp_path):
    fire = cell_fire_config(Cell("paper", 10, 2, "mappo"))
    with pytest.raises(ValueError, match="unknown BenchMARL route 'serial'"):
        train_seed(fire, "mappo", 0, 2000, tmp_path, route="serial")


@pytest.mark.parametrize("scenario", BENCHMARK_SCENARIOS)
def test_at_k1_mappos_critic_reads_what_ippos_reads(scenario):
    # the state (MAPPO's critic input) is the one bulldozer's observation (IPPO's), so at
    # k = 1 the two are one learner, seed for seed, as the benchmark's results show
    from ffire_marl.integrations.torchrl import ForestFireEnv

    (cell,) = cells([scenario], [14], [1], ["team"], edition_number=2)  # its fire
    env = ForestFireEnv(num_envs=3, config=cell_fire_config(cell), seed=5)
    play = env.rollout(40, break_when_any_done=False)
    for td in (play, play["next"]):
        assert torch.equal(td[GROUP, "observation"][..., 0, :], td["state"])
