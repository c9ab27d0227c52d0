"""DQN (Tianshou 2.1) for two bulldozers on the AEC env with ``dead_agents="stay"``.

One DQN per bulldozer through Tianshou's ``PettingZooEnv`` wrapper and its
``MultiAgentOffPolicyAlgorithm``, a few short epochs. It shows that with
``dead_agents="stay"`` Tianshou's episode goes on after a bulldozer dies (the survivor
plays on until the fire is out, both are dead, or ``max_cycles``); with the default
``"remove"`` it ended at the first death. An episode hook counts such episodes.

Lengths are Tianshou's: AEC turns, two per env cycle. Caveat (Tianshou's AEC handling, not
this env): a cycle's rewards arrive on the turn of its last bulldozer, so the transitions of
``bulldozer_0`` carry reward 0 and its DQN learns from no reward; a printed line counts this.
Needs ``tianshou`` 2.1 and ``torch``; about half a minute on two CPU cores:

    python examples/tianshou_dqn.py --epochs 3 --seed 0
"""

from __future__ import annotations

import argparse
import logging
import math
import time

import numpy as np
import torch
from torch import nn
from tianshou.algorithm import DQN, MultiAgentOffPolicyAlgorithm
from tianshou.algorithm.modelfree.dqn import DiscreteQLearningPolicy
from tianshou.algorithm.optim import AdamOptimizerFactory
from tianshou.data import Collector, CollectStats, VectorReplayBuffer
from tianshou.env import DummyVectorEnv
from tianshou.env.pettingzoo_env import PettingZooEnv
from tianshou.trainer import OffPolicyTrainerParams

from ffire_marl import forest_fire_v0

ENV_KWARGS = dict(grid_size=10, n_bulldozers=2, max_cycles=100, dead_agents="stay")


def make_env() -> PettingZooEnv:
    return PettingZooEnv(forest_fire_v0.env(**ENV_KWARGS))


class QNet(nn.Module):
    """Q-values from the int8 ``(C, N, N)`` planes, flattened and cast to float here."""

    def __init__(self, obs_shape: tuple[int, ...], n_actions: int, hidden: int = 128):
        super().__init__()
        self.mlp = nn.Sequential(nn.Flatten(), nn.Linear(math.prod(obs_shape), hidden), nn.ReLU(),
                                 nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, n_actions))

    def forward(self, obs, state=None, info=None):
        return self.mlp(torch.as_tensor(obs, dtype=torch.float32)), state


def make_algorithm(env: PettingZooEnv, lr: float) -> MultiAgentOffPolicyAlgorithm:
    """One DQN per bulldozer (``env.agents`` order); unmasked, epsilon-greedy."""
    algorithms = []
    for _ in env.agents:
        model = QNet(env.observation_space.shape, env.action_space.n)
        policy = DiscreteQLearningPolicy(model=model, action_space=env.action_space,
                                         eps_training=0.2, eps_inference=0.05)
        algorithms.append(DQN(policy=policy, optim=AdamOptimizerFactory(lr=lr), gamma=0.99,
                              target_update_freq=200))
    return MultiAgentOffPolicyAlgorithm(algorithms=algorithms, env=env)


class DeathCounter:
    """Episode hook: how many episodes went on after a bulldozer died.

    A transition's ``info`` is that of the bulldozer whose turn comes next; a dead one's
    turns keep coming with ``alive`` False, so a dead bulldozer in a transition before the
    episode's last means the episode continued past a death.
    """

    def __init__(self):
        self.episodes = self.continued = 0

    def __call__(self, episode) -> None:
        self.episodes += 1
        dead_before_end = ~np.asarray(episode.info.alive[:-1], bool)
        self.continued += int(dead_before_end.any())


def summary(stats: CollectStats) -> str:
    rets = ", ".join(f"({r[0]:.0f}, {r[1]:.0f})" for r in np.asarray(stats.returns))
    return f"returns (bulldozer_0, bulldozer_1) [{rets}]; lengths {np.asarray(stats.lens).tolist()}"


def own_reward_counts(buffer, agents: list[str]) -> dict[str, tuple[int, int]]:
    """Per bulldozer: (its transitions, those with a nonzero reward of its own)."""
    data = buffer[buffer.sample_indices(0)]  # every stored transition
    out = {}
    for k, a in enumerate(agents):
        mine = data.obs.agent_id == a
        out[a] = (int(mine.sum()), int((data.rew[mine][:, k] != 0).sum()))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--epochs", type=int, default=3)
    p.add_argument("--epoch-steps", type=int, default=3000, help="AEC turns collected per epoch")
    p.add_argument("--train-envs", type=int, default=4)
    p.add_argument("--test-episodes", type=int, default=4)
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    torch.set_num_threads(1)  # the nets are tiny: threads only cost here
    # returns are (episodes, 2), one column per bulldozer: Tianshou warns that its summary
    # statistics flatten them, which is what we want
    logging.getLogger("tianshou.data.stats").setLevel(logging.ERROR)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    start = time.perf_counter()

    env = make_env()
    algorithm = make_algorithm(env, args.lr)
    train_envs = DummyVectorEnv([make_env] * args.train_envs)
    test_envs = DummyVectorEnv([make_env] * 2)
    train_envs.seed(args.seed)  # env i: seed + i (the collectors' resets go on from there)
    test_envs.seed(args.seed + 1000)
    train_deaths, test_deaths = DeathCounter(), DeathCounter()
    train_collector = Collector(algorithm, train_envs, VectorReplayBuffer(20_000, args.train_envs),
                                exploration_noise=True, on_episode_done_hook=train_deaths)
    test_collector = Collector(algorithm, test_envs, VectorReplayBuffer(2_000, 2),
                               exploration_noise=True, on_episode_done_hook=test_deaths)
    trainer = algorithm.create_trainer(OffPolicyTrainerParams(
        training_collector=train_collector, test_collector=test_collector,
        max_epochs=args.epochs, epoch_num_steps=args.epoch_steps,
        collection_step_num_env_steps=100, update_step_num_gradient_steps_per_sample=0.1,
        batch_size=64, test_step_num_episodes=args.test_episodes,
        verbose=False, show_progress=False))
    trainer.reset()  # runs the initial test step
    for _ in range(args.epochs):
        stats = trainer.execute_epoch()
        print(f"epoch {stats.epoch}: test {summary(stats.test_collect_stat)}")

    print(f"training episodes {train_deaths.episodes}, continued after a death "
          f"{train_deaths.continued}; test episodes {test_deaths.episodes}, continued after "
          f"a death {test_deaths.continued}")
    counts = own_reward_counts(train_collector.buffer, env.agents)
    print("training transitions with a nonzero own reward: "
          + ", ".join(f"{a} {n} of {m}" for a, (m, n) in counts.items()))
    print(f"wall time {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
