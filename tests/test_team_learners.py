"""The learners on k bulldozers through the vector env: one shared network per run, one
transition per living bulldozer, a dead bulldozer's last transition terminal, exact
resume, and any vector env with the same spaces."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from baselines.learning.config import LearnerConfig
from baselines.learning.trainer import Stream, Trainer, TrainerError, stream_seed
from ffire_marl import ForestFireEnv, ForestFireVectorEnv
from ffire_marl.config import FireConfig

K2 = FireConfig(n_bulldozers=2, max_cycles=60)


def run(tr: Trainer, steps: int) -> list:
    return [e for _ in range(steps) for e in tr.step()]


@pytest.mark.parametrize("algo, net", [("q", "mlp"), ("sarsa", "mlp"), ("dueling-q", "mlp"),
                                       ("dueling-sarsa", "mlp"), ("dueling-sarsa", "cnn")])
def test_every_learner_trains_on_two_bulldozers_and_resumes_exactly(algo, net):
    def more_than_one_transition_per_step(tr):
        assert tr.updates > 0 and tr.replay.sizes().min() > 80

    trains_and_resumes_exactly(LearnerConfig.for_algo(algo, batch_size=8, net=net),
                               more_than_one_transition_per_step)


def trains_and_resumes_exactly(lcfg: LearnerConfig, check_after_80) -> Trainer:
    """80 + 120 steps of k = 2 in one go equal 80 steps, a checkpoint and 120 more;
    returns the trainer checkpointed after 80."""
    whole = Trainer(K2, lcfg, [0, 1], episodes=6)
    first = run(whole, 80)
    check_after_80(whole)
    later = run(whole, 120)
    cut = Trainer(K2, lcfg, [0, 1], episodes=6)
    assert run(cut, 80) == first
    resumed = Trainer(K2, lcfg, [0, 1], episodes=6)
    resumed.load_state_dict(cut.state_dict())
    assert run(resumed, 120) == later
    assert torch.equal(resumed.learner.online, whole.learner.online)
    return cut


def test_one_transition_per_living_bulldozer_and_a_terminal_death():
    tr = Trainer(K2, LearnerConfig.for_algo("sarsa"), [3], episodes=50)
    seen_death = False
    for _ in range(2000):
        before, alive = int(tr.replay.sizes()[0]), tr.alive[0].copy()
        episode_before = tr.episodes_done[0]
        tr.step()
        n = int(tr.replay.sizes()[0])
        assert n - before == alive.sum()  # the living ones, bulldozer by bulldozer
        died_now = alive & ~tr.alive[0] if tr.episodes_done[0] == episode_before else None
        if died_now is not None and died_now.any() and alive.all():
            i = int(np.flatnonzero(died_now)[0])
            slot = before + i  # bulldozer i's transition of this step
            assert tr.replay.done[0, slot] and tr.replay.a2[0, slot] == 0
            seen_death = True
            break
    assert seen_death


def test_a_team_episode_return_is_the_team_reward_as_the_baseline_counts_it():
    for seed in range(20):  # the first episode with a death: the dead one's 0 is not counted
        total, deaths, ended = one_episode_beside_the_trainer(seed)
        if deaths:
            assert ended[2] == pytest.approx(total, abs=1e-9) and ended[4]
            return
    pytest.fail("no bulldozer died in 20 episodes")


def one_episode_beside_the_trainer(seed: int):
    """(the living bulldozers' team reward summed over the episode, deaths, the
    trainer's row of that episode)."""
    tr = Trainer(K2, LearnerConfig.for_algo("q"), [seed], episodes=1)
    tr.start()
    env = ForestFireVectorEnv(1, config=K2, autoreset_mode="Disabled")
    env.reset(seed=[stream_seed(seed, Stream.ENV)])
    total, ended, deaths, alive = 0.0, [], 0, np.ones(2, bool)
    while not ended:
        _, rew, _, _, info = env.step(tr.act.reshape(-1).copy())  # the trainer's next actions
        total += float(rew[alive].mean())
        alive = info["alive"].copy()
        deaths += int(info["died"].sum())
        ended = tr.step()
    return total, deaths, ended[0]


def twin_envs(R: int, fire: FireConfig):
    """Our vector env, and Gymnasium's own vectorisation of the single env: both Disabled."""
    ours = ForestFireVectorEnv(R, config=fire, autoreset_mode="Disabled")
    theirs = SyncVectorEnv([lambda: ForestFireEnv(config=fire) for _ in range(R)],
                           autoreset_mode=AutoresetMode.DISABLED)
    return ours, theirs


def test_the_learners_train_alike_on_a_vector_env_that_is_not_ours():
    fire, lcfg = FireConfig(max_cycles=80), LearnerConfig.for_algo("dueling-sarsa", batch_size=8)
    ours, theirs = twin_envs(3, fire)
    a = Trainer(fire, lcfg, [0, 1, 2], episodes=4, env=ours)
    b = Trainer(fire, lcfg, [0, 1, 2], episodes=4, env=theirs)
    assert run(a, 300) == run(b, 300)
    assert torch.equal(a.learner.online, b.learner.online)
    with pytest.raises(TrainerError, match="cannot be checkpointed"):
        b.state_dict()


def test_an_env_the_trainer_cannot_use_is_named():
    fire, lcfg = FireConfig(), LearnerConfig.for_algo("q")
    with pytest.raises(TrainerError, match="3 sub-envs; 2 runs"):
        Trainer(fire, lcfg, [0, 1], episodes=2, env=ForestFireVectorEnv(3, autoreset_mode="Disabled"))
    with pytest.raises(TrainerError, match="DISABLED"):
        Trainer(fire, lcfg, [0, 1], episodes=2, env=ForestFireVectorEnv(2))
    with pytest.raises(TrainerError, match="observations of shape"):
        Trainer(K2, lcfg, [0], episodes=2).load_state_dict(Trainer(fire, lcfg, [0], episodes=2).state_dict())
    with pytest.raises(TrainerError, match=r"\['fuel'\] are not binary"):
        Trainer(FireConfig(observation_planes=("burnt", "fuel")), lcfg, [0], episodes=2)


def test_the_agent_id_planes_widen_the_shared_network_and_train():
    fire = FireConfig(n_bulldozers=2, max_cycles=40, observation_planes=("agent_id",))
    tr = Trainer(fire, LearnerConfig.for_algo("dueling-q", batch_size=8), [0], episodes=3)
    assert tr.D == (4 + 2) * 10 * 10
    run(tr, 60)
    assert tr.updates > 0
    x = tr._obs[0].reshape(2, -1)
    assert x[0, 400:500].all() and not x[0, 500:].any() and x[1, 500:].all()
