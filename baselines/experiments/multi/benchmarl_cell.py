"""One seed of a BenchMARL learner (MAPPO, QMIX) on a benchmark cell, through the shipped
task (:mod:`ffire_marl.integrations.benchmarl`): its training episodes and its final
policy as a ``policy(obs, core)`` for :func:`baselines.agents.rollout.run_episodes`.

BenchMARL's yaml defaults hold, except what a CPU budget needs (:func:`experiment_config`):
the frames per seed, 2000 frames per collection, 100 optimizer steps per QMIX
collection instead of 1000, a replay of 100,000 frames (the yaml's 10^6 would
preallocate GBs), no evaluation, logging or checkpoints of BenchMARL's own. The
action mask is on (the integration's default), so these learners never die.

A training episode's return is counted as for every other learner
(:func:`baselines.agents.rollout.team_reward`): per step, the mean reward of the
bulldozers alive at its start.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from benchmarl.algorithms import MappoConfig, QmixConfig
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.experiment.callback import Callback
from benchmarl.models import MlpConfig
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from baselines.agents.rollout import TeamEpisodeCounter
from baselines.learning.masks import core_allowed_moves
from ffire_marl.config import FireConfig
from ffire_marl.integrations.benchmarl import GROUP, ForestFireTask

ALGORITHMS = {"mappo": MappoConfig, "qmix": QmixConfig}
FRAMES_PER_BATCH = 2000
QMIX_OPTIMIZER_STEPS = 100
MEMORY_SIZE = 100_000


def experiment_config(frames: int, folder) -> ExperimentConfig:
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames, cfg.max_n_iters = int(frames), None
    cfg.on_policy_collected_frames_per_batch = FRAMES_PER_BATCH
    cfg.off_policy_collected_frames_per_batch = FRAMES_PER_BATCH
    cfg.off_policy_n_optimizer_steps = QMIX_OPTIMIZER_STEPS
    cfg.off_policy_memory_size = MEMORY_SIZE
    cfg.loggers, cfg.render, cfg.evaluation, cfg.create_json = [], False, False, False
    cfg.checkpoint_interval, cfg.checkpoint_at_end = 0, False
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    Path(folder).mkdir(parents=True, exist_ok=True)  # BenchMARL writes into it, never makes it
    cfg.save_folder = str(folder)
    return cfg


class EpisodeRecorder(Callback, TeamEpisodeCounter):
    """Every training episode BenchMARL's collector finishes (:class:`TeamEpisodeCounter`;
    the envs' count is known at the first batch)."""

    def __init__(self):
        super().__init__()
        self.rows: list[tuple[float, int, bool, bool]] = []
        self.running = None

    def on_batch_collected(self, batch):
        nxt = batch["next"]
        rewards = nxt[GROUP, "reward"][..., 0].numpy()           # (E, T, k)
        alive = nxt[GROUP, "info", "alive"].numpy().astype(bool)  # after each step
        died = nxt[GROUP, "info", "died"].numpy().astype(bool)
        contained = nxt[GROUP, "info", "contained"].numpy().astype(bool)[..., 0]
        done = nxt["done"].numpy().reshape(rewards.shape[:2])
        E, T, k = rewards.shape
        if self.running is None:
            self.start_counting(E, k)
        for t in range(T):
            self.count_step(rewards[:, t], alive[:, t], died[:, t], done[:, t], contained[:, t])


class GreedyBenchmarlPolicy:
    """A trained BenchMARL policy as ``policy(obs, core)``: the task's observation
    transforms (int8 to float, channels-first flattening) and masks, then the policy's
    deterministic action (QMIX: the greedy one; MAPPO: the mode)."""

    def __init__(self, policy, fire: FireConfig):
        self.policy, self.fire = policy, fire

    def __call__(self, obs: np.ndarray, core) -> np.ndarray:
        B, k = obs.shape[:2]
        mask = core_allowed_moves(core)  # masked sampling needs a move in every row
        td = TensorDict({GROUP: TensorDict({
            "observation": torch.as_tensor(obs, dtype=torch.float32).reshape(B, k, -1),
            "action_mask": torch.as_tensor(mask)}, batch_size=[B, k])}, batch_size=[B])
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            out = self.policy(td)
        return out[GROUP, "action"].numpy().astype(np.int64)


def task_config(fire: FireConfig) -> dict:
    """The shipped task's config for the rules ``fire`` (its fields, flat layout, masked),
    on the PettingZoo route the first edition's rows were trained on (the batched env,
    the task's default now, starts its episodes one reset earlier)."""
    return dict(fire.to_dict(), observation_layout="flat", action_mask=True,
                backend="pettingzoo")


def train_seed(fire: FireConfig, algorithm: str, seed: int, frames: int, folder):
    """Train one seed; returns (its training episodes as rows, its greedy policy)."""
    if algorithm not in ALGORITHMS:
        raise ValueError(f"unknown BenchMARL algorithm {algorithm!r}; choose from {tuple(ALGORITHMS)}")
    torch.set_num_threads(1)
    task = ForestFireTask.FOREST_FIRE.get_task(config=task_config(fire))
    recorder = EpisodeRecorder()
    experiment = Experiment(task=task, algorithm_config=ALGORITHMS[algorithm].get_from_yaml(),
                            model_config=MlpConfig.get_from_yaml(),
                            critic_model_config=MlpConfig.get_from_yaml(), seed=int(seed),
                            config=experiment_config(frames, folder), callbacks=[recorder])
    experiment.run()
    if not recorder.rows:
        raise RuntimeError(f"{algorithm} seed {seed}: no training episode ended in {frames} "
                           "frames; raise the protocol's frames")
    return recorder.rows, GreedyBenchmarlPolicy(experiment.policy, fire)
