"""``ffire evaluate DIR``: the greedy policies of a training run's latest checkpoint.

Each run's network (one per seed) plays ``--episodes`` episodes greedily (no
exploration) through :func:`baselines.rollout.run_episodes`; the command prints the
same statistics as ``ffire baseline`` for every run, then their mean and spread over
runs and the best run. ``--json`` prints one JSON object instead; ``--gif FILE``
records one greedy episode of the best (or ``--gif-run``) run.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from baselines.checkpoint import load_checkpoint
from baselines.learner import LearnerConfig
from baselines.networks import StackedMLP
from baselines.runs import CHECKPOINT, TrainError, read_run_config, worker_dir, worker_seeds
from ffire_marl.config import FireConfig


def load_policies(run_dir) -> tuple[dict, FireConfig, list[int], StackedMLP, torch.Tensor]:
    """(config, FireConfig, seeds, net, params (R, P)) of a run's latest checkpoints."""
    run_dir = Path(run_dir)
    cfg = read_run_config(run_dir)
    fire = FireConfig.from_dict(cfg["fire_config"])
    lcfg = LearnerConfig.from_dict(cfg["learner"])
    seeds, rows = [], []
    for w, block in enumerate(worker_seeds(cfg)):
        state = load_checkpoint(worker_dir(run_dir, w) / CHECKPOINT)
        seeds += list(state["trainer"]["seeds"])
        rows.append(torch.as_tensor(state["trainer"]["learner"]["online"]))
    params = torch.cat(rows, dim=0)
    D = fire.n_planes * fire.grid_size ** 2
    net = StackedMLP(len(seeds), D, hidden=lcfg.hidden, dueling=lcfg.head == "dueling")
    return cfg, fire, seeds, net, params


class GreedyPolicy:
    """The greedy policy of one run's network, as a ``run_episodes`` policy."""

    def __init__(self, net: StackedMLP, params_row: torch.Tensor):
        self.net = StackedMLP(1, net.n_inputs, net.hidden, net.n_actions, net.dueling)
        self.params = params_row.reshape(1, -1).contiguous().clone()

    def __call__(self, obs: np.ndarray, core=None) -> np.ndarray:
        B = obs.shape[0]
        x = torch.from_numpy(np.ascontiguousarray(obs).reshape(1, B, -1)).float()
        with torch.no_grad():
            q = self.net.q_values(self.params, x)
        return q.argmax(dim=2).numpy().reshape(B, 1)


def record_gif(policy: GreedyPolicy, fire: FireConfig, path, seed: int = 0, fps: float = 5) -> int:
    """Play one greedy episode in a fresh env seeded ``seed`` and save it as a GIF."""
    from ffire_marl.core import FireCore
    from ffire_marl.render import rgb_array, save_gif

    core = FireCore(fire, num_envs=1, seed=seed)
    core.reset()
    frames = [rgb_array(core, 0)]
    while not core.done[0]:
        core.step(policy(core.observe(), core))
        frames.append(rgb_array(core, 0))
    save_gif(frames, path, fps=fps)
    return len(frames) - 1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from baselines.rollout import positive_int

    parser.add_argument("run_dir", metavar="DIR", help="an `ffire train` output folder")
    parser.add_argument("--episodes", type=positive_int, default=1000,
                        help="greedy episodes per run (default 1000)")
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed (default 0)")
    parser.add_argument("--num-envs", type=positive_int, default=256,
                        help="environments run in parallel (default 256)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--gif", default=None, metavar="FILE",
                        help="record one greedy episode of the best run as a GIF")
    parser.add_argument("--gif-run", type=int, default=None, metavar="SEED",
                        help="record this seed's run instead of the best one")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _clean(d: dict) -> dict:
    return {k: (None if isinstance(v, float) and v != v else v) for k, v in d.items()}


def main(args: argparse.Namespace) -> int:
    from baselines.baseline import format_summary
    from baselines.rollout import run_episodes

    torch.set_num_threads(1)
    try:
        cfg, fire, seeds, net, params = load_policies(args.run_dir)
    except TrainError as e:
        print(f"ffire evaluate: error: {e}", file=sys.stderr)
        return 2
    runs = []
    for r, s in enumerate(seeds):
        log = run_episodes(GreedyPolicy(net, params[r]), fire, args.episodes,
                           num_envs=min(args.num_envs, args.episodes), seed=args.seed,
                           progress=not args.no_progress, desc=f"evaluate seed {s}")
        runs.append(dict(log.summary(), seed=int(s)))
    means = np.array([x["mean_return"] for x in runs])
    best = int(np.argmax(means))
    over = dict(runs=len(runs), mean_return=float(means.mean()),
                sd_over_runs=float(means.std(ddof=1)) if len(means) > 1 else 0.0,
                stderr_over_runs=float(means.std(ddof=1) / np.sqrt(len(means)))
                if len(means) > 1 else 0.0,
                best_seed=runs[best]["seed"], best_mean_return=float(means[best]),
                death_rate=float(np.mean([x["death_rate"] for x in runs])),
                containment_rate=float(np.mean([x["containment_rate"] for x in runs])),
                mean_length=float(np.mean([x["mean_length"] for x in runs])))
    gif_info = None
    if args.gif:
        gi = best if args.gif_run is None else seeds.index(args.gif_run) \
            if args.gif_run in seeds else None
        if gi is None:
            print(f"ffire evaluate: error: --gif-run {args.gif_run} is not one of the seeds "
                  f"{seeds}", file=sys.stderr)
            return 2
        steps = record_gif(GreedyPolicy(net, params[gi]), fire, args.gif, seed=args.seed)
        gif_info = dict(path=str(args.gif), seed=seeds[gi], steps=steps)
    if args.json:
        print(json.dumps(dict(run_dir=str(args.run_dir), algo=cfg["algo"], episodes=args.episodes,
                              seed=args.seed, runs=[_clean(x) for x in runs], over_runs=over,
                              gif=gif_info, config=fire.to_dict())))
        return 0
    print(f"greedy policies of {args.run_dir} ({cfg['algo']}, {cfg['demos'].get('episodes', 0)} "
          f"demos, {cfg['episodes']} training episodes per run)")
    for x in runs:
        text = format_summary(x, fire).splitlines()
        print(f"seed {x['seed']}: " + text[0].replace("clockwise baseline", "greedy policy"))
        print("\n".join(text[1:]))
    print(f"over {len(runs)} runs: mean return {over['mean_return']:.1f} "
          f"(sd over runs {over['sd_over_runs']:.1f}, stderr {over['stderr_over_runs']:.1f}); "
          f"best seed {over['best_seed']} ({over['best_mean_return']:.1f}); "
          f"death rate {over['death_rate']:.2%}, containment {over['containment_rate']:.2%}")
    if gif_info:
        print(f"GIF of seed {gif_info['seed']} ({gif_info['steps']} steps) written to {args.gif}")
    return 0
