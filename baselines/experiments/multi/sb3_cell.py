"""One seed of sb3-contrib's ``MaskablePPO`` on a benchmark cell, through the shipped SB3
``VecEnv`` (:mod:`ffire_marl.integrations.sb3`): one policy shared by every bulldozer,
the off-the-shelf single-agent library as a user would first try it. Returns its
training episodes and its greedy policy as a ``policy(obs, core)`` for
:func:`baselines.agents.rollout.run_episodes`.

SB3's defaults hold (``MaskablePPO("MlpPolicy", env)``: 2048 steps per sub-env and
rollout, minibatches of 64, 10 epochs, lr 3e-4), on :data:`GRIDS` grids of one vector
env and one torch thread. SB3 counts a step of every sub-env, and each bulldozer is a
sub-env, so it learns for ``frames · k`` of its timesteps: ``frames`` env (grid) steps,
as every other learner of the benchmark. The action mask is on (``MaskablePPO`` reads
it), so it never walks into fire.

A training episode's return is counted as for every other learner
(:func:`baselines.agents.rollout.team_reward`): per step, the mean reward of the
bulldozers alive at its start.
"""

from __future__ import annotations

import numpy as np
import torch
from sb3_contrib import MaskablePPO
from stable_baselines3.common.callbacks import BaseCallback

from baselines.agents.rollout import TeamEpisodeCounter
from baselines.learning.masks import core_allowed_moves
from ffire_marl.config import FireConfig
from ffire_marl.integrations.sb3 import ForestFireVecEnv

GRIDS = 8  # grids per vector env: 8·k sub-envs, 2048 steps each per rollout


class EpisodeRecorder(BaseCallback, TeamEpisodeCounter):
    """Every training episode the rollouts finish, grid by grid (:class:`TeamEpisodeCounter`)."""

    def __init__(self, grids: int, k: int):
        super().__init__()
        self.grids, self.k = grids, k
        self.start_counting(grids, k)

    def _by_grid(self, key: str) -> np.ndarray:
        return np.array([info[key] for info in self.locals["infos"]]).reshape(self.grids, self.k)

    def _on_step(self) -> bool:
        rewards = np.asarray(self.locals["rewards"], np.float64).reshape(self.grids, self.k)
        done = np.asarray(self.locals["dones"]).reshape(self.grids, self.k)[:, 0]
        self.count_step(rewards, self._by_grid("alive"), self._by_grid("died"), done,
                        self._by_grid("contained")[:, 0])
        return True


class GreedyMaskablePolicy:
    """A trained ``MaskablePPO`` as ``policy(obs, core)``: every bulldozer's observation
    through the shared policy, its most likely allowed move (a dead bulldozer's mask all
    True, as the VecEnv shows it)."""

    def __init__(self, model: MaskablePPO):
        self.model = model

    def __call__(self, obs: np.ndarray, core) -> np.ndarray:
        B, k = obs.shape[:2]
        mask = core_allowed_moves(core).reshape(B * k, -1)
        actions, _ = self.model.predict(obs.reshape(B * k, *obs.shape[2:]), action_masks=mask,
                                        deterministic=True)
        return np.asarray(actions, np.int64).reshape(B, k)


def train_seed(fire: FireConfig, seed: int, frames: int, *, grids: int = GRIDS,
               n_steps: int | None = None):
    """Train one seed for ``frames`` env steps (rounded up to whole rollouts, as SB3
    does); returns (its training episodes as rows, its greedy policy). ``grids`` and
    ``n_steps`` (SB3's, per sub-env and rollout; None: its default) let a test run small."""
    torch.set_num_threads(1)
    env = ForestFireVecEnv(grids, config=fire)
    recorder = EpisodeRecorder(grids, fire.n_bulldozers)
    extra = {} if n_steps is None else dict(n_steps=int(n_steps), batch_size=min(64, n_steps))
    model = MaskablePPO("MlpPolicy", env, seed=int(seed), device="cpu", verbose=0, **extra)
    model.learn(total_timesteps=int(frames) * fire.n_bulldozers, callback=recorder)
    env.close()
    if not recorder.rows:
        raise RuntimeError(f"MaskablePPO seed {seed}: no training episode ended in {frames} "
                           "frames; raise the protocol's frames")
    return recorder.rows, GreedyMaskablePolicy(model)
