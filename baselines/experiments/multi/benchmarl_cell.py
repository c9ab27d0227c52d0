"""One seed of a BenchMARL learner (MAPPO, IPPO, QMIX) on a benchmark cell, through the
shipped task (:mod:`ffire_marl.integrations.benchmarl`): its training episodes and its
final policy as a ``policy(obs, core)`` for :func:`baselines.agents.rollout.run_episodes`.

Two routes (:data:`ROUTES`), each with its experiment config:

* ``"batched"`` (the second edition): the task's batched TorchRL env under the shipped
  CPU config (:func:`ffire_marl.integrations.benchmarl_cpu.cpu_experiment_config`: 64
  fires per batch, few passes per batch), as a user of the integration runs it;
* ``"pettingzoo"`` (the first edition's rows): PettingZoo copies in a ``SerialEnv``, with
  BenchMARL's yaml defaults except what a CPU budget needs (:func:`pettingzoo_config`):
  2000 frames per collection, 100 optimizer steps per QMIX collection instead of 1000, a
  replay of 100,000 frames (the yaml's 10^6 would preallocate GBs).

Both: the frames per seed, no evaluation, logging or checkpoints of BenchMARL's own. The
action mask is on (the integration's default), so these learners never die.

A training episode's return is counted as for every other learner
(:func:`baselines.agents.rollout.team_reward`): per step, the mean reward of the
bulldozers alive at its start.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from benchmarl.algorithms import IppoConfig, MappoConfig, QmixConfig
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.experiment.callback import Callback
from benchmarl.models import MlpConfig
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from baselines.agents.rollout import TeamEpisodeCounter
from baselines.learning.masks import core_allowed_moves
from ffire_marl.config import FireConfig
from ffire_marl.integrations.benchmarl import GROUP, ForestFireTask
from ffire_marl.integrations.benchmarl_cpu import cpu_experiment_config

ALGORITHMS = {"mappo": MappoConfig, "ippo": IppoConfig, "qmix": QmixConfig}
ROUTES = ("batched", "pettingzoo")
FRAMES_PER_BATCH = 2000
QMIX_OPTIMIZER_STEPS = 100
MEMORY_SIZE = 100_000


def pettingzoo_config() -> ExperimentConfig:
    """The first edition's config: the yaml's, resized for its CPU budget."""
    cfg = ExperimentConfig.get_from_yaml()
    cfg.on_policy_collected_frames_per_batch = FRAMES_PER_BATCH
    cfg.off_policy_collected_frames_per_batch = FRAMES_PER_BATCH
    cfg.off_policy_n_optimizer_steps = QMIX_OPTIMIZER_STEPS
    cfg.off_policy_memory_size = MEMORY_SIZE
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    return cfg


def experiment_config(frames: int, folder, route: str = "pettingzoo") -> ExperimentConfig:
    """The route's config (module docstring) for ``frames`` frames, writing only into
    ``folder``."""
    if route not in ROUTES:
        raise ValueError(f"unknown BenchMARL route {route!r}; choose from {ROUTES}")
    cfg = cpu_experiment_config() if route == "batched" else pettingzoo_config()
    cfg.max_n_frames, cfg.max_n_iters = int(frames), None
    cfg.loggers, cfg.render, cfg.evaluation, cfg.create_json = [], False, False, False
    cfg.checkpoint_interval, cfg.checkpoint_at_end = 0, False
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


def task_config(fire: FireConfig, route: str = "pettingzoo") -> dict:
    """The shipped task's config for the rules ``fire`` (its fields, flat layout, masked)
    on ``route`` (the PettingZoo route starts its episodes one reset later than the
    batched env: the two play different fires for one seed)."""
    return dict(fire.to_dict(), observation_layout="flat", action_mask=True, backend=route)


def train_seed(fire: FireConfig, algorithm: str, seed: int, frames: int, folder,
               route: str = "pettingzoo"):
    """Train one seed; returns (its training episodes as rows, its greedy policy)."""
    if algorithm not in ALGORITHMS:
        raise ValueError(f"unknown BenchMARL algorithm {algorithm!r}; choose from {tuple(ALGORITHMS)}")
    config = experiment_config(frames, folder, route)
    torch.set_num_threads(1)
    task = ForestFireTask.FOREST_FIRE.get_task(config=task_config(fire, route))
    recorder = EpisodeRecorder()
    experiment = Experiment(task=task, algorithm_config=ALGORITHMS[algorithm].get_from_yaml(),
                            model_config=MlpConfig.get_from_yaml(),
                            critic_model_config=MlpConfig.get_from_yaml(), seed=int(seed),
                            config=config, callbacks=[recorder])
    experiment.run()
    if not recorder.rows:
        raise RuntimeError(f"{algorithm} seed {seed}: no training episode ended in {frames} "
                           "frames; raise the protocol's frames")
    return recorder.rows, GreedyBenchmarlPolicy(experiment.policy, fire)
