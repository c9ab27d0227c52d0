"""The greedy policies of a training run's latest checkpoints, evaluated.

Each run's network (one per seed) plays episodes greedily (no exploration) through
:func:`baselines.agents.rollout.run_episodes`, with the statistics of ``ffire
baseline`` per run; over runs, :func:`baselines.experiments.statistics.seed_stats`.
The fire they play may differ from the one they trained on (``fire_changes``, e.g.
another grid size) as long as the observations keep their shape: an egocentric view
cropped by ``view_radius`` does, the global view of another N does not.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from baselines.agents.greedy import GreedyPolicy
from baselines.agents.rollout import run_episodes
from baselines.experiments.statistics import seed_stats
from baselines.learning.config import LearnerConfig
from baselines.learning.learner import build_net
from baselines.runs.checkpoint import load_checkpoint
from baselines.runs.policy_file import TrainedPolicy
from baselines.runs.folder import (CHECKPOINT, RunError, read_run_config, worker_dir,
                                   worker_seeds)
from ffire_marl.config import FireConfig
from ffire_marl.core import FireCore
from ffire_marl.render import rgb_array, save_gif


class TrainedRuns:
    """The networks of a run folder's latest checkpoints: ``policy(r)`` is run r's
    greedy policy; ``seeds[r]`` its seed; ``fire`` the rules they play (``trained_fire``
    with ``fire_changes``)."""

    def __init__(self, run_dir, fire_changes: dict | None = None):
        run_dir = Path(run_dir)
        self.config = read_run_config(run_dir)
        self.trained_fire = FireConfig.from_dict(self.config["fire_config"])
        self.fire = played_fire(self.trained_fire, fire_changes or {})
        self.learner = lcfg = LearnerConfig.from_dict(self.config["learner"])
        self.seeds, rows = [], []
        for w, _ in enumerate(worker_seeds(self.config)):
            state = load_checkpoint(worker_dir(run_dir, w) / CHECKPOINT)
            self.seeds += [int(s) for s in state["trainer"]["seeds"]]
            rows.append(torch.as_tensor(state["trainer"]["learner"]["online"]))
        self.params = torch.cat(rows, dim=0)
        D = math.prod(self.fire.observation_shape)
        self.net = build_net(lcfg, len(self.seeds), D, self.fire.n_planes)

    def policy(self, r: int) -> GreedyPolicy:
        return GreedyPolicy(self.net.run_q_function(self.params, r),
                            masked=self.learner.action_mask)

    def trained_policy(self, r: int, provenance: dict) -> TrainedPolicy:
        """Run r's network alone, for a policy file."""
        return TrainedPolicy(self.trained_fire, self.learner, self.seeds[r],
                             self.params[r:r + 1].clone(), provenance)


def played_fire(trained: FireConfig, changes: dict) -> FireConfig:
    """``trained`` with ``changes``; ``RunError`` when its observations would not fit the
    trained network (another shape) or a field is bad."""
    try:
        fire = FireConfig.from_dict({**trained.to_dict(), **changes})
    except (TypeError, ValueError) as e:
        raise RunError(f"the fire to play: {e}") from None
    if fire.observation_shape != trained.observation_shape:
        raise RunError(
            f"the network was trained on observations of shape {trained.observation_shape}; "
            f"{', '.join(f'{k}={v}' for k, v in changes.items())} gives "
            f"{fire.observation_shape}: only an egocentric view cropped by view_radius keeps "
            f"the shape on another grid size")
    return fire


def evaluate_runs(runs: TrainedRuns, episodes: int, *, seed: int = 0, num_envs: int = 256,
                  progress: bool = False) -> tuple[list[dict], dict]:
    """(per-run summaries, the summary over runs) of ``episodes`` greedy episodes each."""
    per_run = []
    for r, s in enumerate(runs.seeds):
        log = run_episodes(runs.policy(r), runs.fire, episodes,
                           num_envs=min(num_envs, episodes), seed=seed, progress=progress,
                           desc=f"evaluate seed {s}")
        per_run.append(dict(log.summary(), seed=s))
    means = [x["mean_return"] for x in per_run]
    st = seed_stats(means)
    best = int(np.argmax(means))
    over = dict(runs=len(per_run), mean_return=st["mean"], sd_over_runs=st["sd"],
                stderr_over_runs=st["stderr"], ci95_low=st["ci_low"], ci95_high=st["ci_high"],
                best_seed=per_run[best]["seed"], best_mean_return=float(means[best]),
                death_rate=float(np.mean([x["death_rate"] for x in per_run])),
                containment_rate=float(np.mean([x["containment_rate"] for x in per_run])),
                mean_length=float(np.mean([x["mean_length"] for x in per_run])))
    return per_run, over


def record_gif(policy, fire: FireConfig, path, seed: int = 0, fps: float = 5) -> int:
    """Play one episode of ``policy`` in a fresh env seeded ``seed``, save it as a GIF;
    returns its steps."""
    core = FireCore(fire, num_envs=1, seed=seed)
    core.reset()
    frames = [rgb_array(core, 0)]
    while not core.done[0]:
        core.step(policy(core.observe(), core))
        frames.append(rgb_array(core, 0))
    save_gif(frames, path, fps=fps)
    return len(frames) - 1
