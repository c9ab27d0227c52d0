"""``ffire evaluate DIR``: the greedy policies of a training run's latest checkpoint.

Each run's network plays ``--episodes`` episodes greedily; the command prints the same
statistics as ``ffire baseline`` for every run, then their mean, spread and 95 % interval
over runs and the best run. ``--json`` prints one JSON object instead; ``--gif FILE``
records one greedy episode of the best (or ``--gif-run``) run, and ``--save-policy FILE``
writes that run's network as a policy file (``ffire show --checkpoint FILE`` plays it).
A run trained with ``--action-mask`` is evaluated with the mask too (its greedy action
is the best allowed move). ``--grid-size N`` (and ``--max-cycles``) play the same networks
on another grid: a run trained on an egocentric view with a ``--view-radius`` sees
observations of one shape on every N, so one set of weights plays them all.
"""

from __future__ import annotations

import argparse
import json
import sys

import torch

from baselines.cli.options import format_summary, json_safe, positive_int
from baselines.experiments.evaluate import TrainedRuns, evaluate_runs, record_gif
from baselines.runs.config import DemoSource
from baselines.runs.folder import RunError
from baselines.runs.policy_file import save_policy


def add_arguments(parser: argparse.ArgumentParser) -> None:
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
                        help="record (and save) this seed's run instead of the best one")
    parser.add_argument("--save-policy", default=None, metavar="FILE",
                        help="write the best (or --gif-run) run's network as a policy file")
    parser.add_argument("--grid-size", type=positive_int, default=None, metavar="N",
                        help="play on an N x N grid instead of the trained one (the network "
                             "must see observations of the trained shape: an egocentric "
                             "view with a view radius)")
    parser.add_argument("--max-cycles", type=positive_int, default=None,
                        help="the step limit of the played fire (default: the trained one's)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    torch.set_num_threads(1)
    try:
        changes = {k: v for k, v in (("grid_size", args.grid_size),
                                     ("max_cycles", args.max_cycles)) if v is not None}
        runs = TrainedRuns(args.run_dir, changes)
    except RunError as e:
        print(f"ffire evaluate: error: {e}", file=sys.stderr)
        return 2
    if (args.gif or args.save_policy) and args.gif_run is not None and args.gif_run not in runs.seeds:
        print(f"ffire evaluate: error: --gif-run {args.gif_run} is not one of the seeds "
              f"{runs.seeds}", file=sys.stderr)
        return 2
    per_run, over = evaluate_runs(runs, args.episodes, seed=args.seed, num_envs=args.num_envs,
                                  progress=not args.no_progress)
    gif_info = None
    if args.gif:
        seed = over["best_seed"] if args.gif_run is None else args.gif_run
        steps = record_gif(runs.policy(runs.seeds.index(seed)), runs.fire, args.gif,
                           seed=args.seed)
        gif_info = dict(path=str(args.gif), seed=seed, steps=steps)
    if args.save_policy:
        seed = over["best_seed"] if args.gif_run is None else args.gif_run
        save_policy(args.save_policy, runs.trained_policy(runs.seeds.index(seed), dict(
            run=str(args.run_dir), algo=runs.config["algo"], demos=runs.config["demos"],
            training_episodes=runs.config["episodes"], seed=seed,
            evaluation=dict(command=("ffire evaluate " + " ".join(sys.argv[2:])
                                     if sys.argv[1:2] == ["evaluate"] else None),
                            **next(x for x in per_run if x["seed"] == seed)))))
    cfg = runs.config
    if args.json:
        print(json.dumps(dict(run_dir=str(args.run_dir), algo=cfg["algo"],
                              action_mask=runs.learner.action_mask, episodes=args.episodes,
                              seed=args.seed, runs=[json_safe(x) for x in per_run],
                              over_runs=json_safe(over), gif=gif_info, config=runs.fire.to_dict(),
                              trained_config=runs.trained_fire.to_dict())))
        return 0
    masked = ", action-masked" if runs.learner.action_mask else ""
    demos = DemoSource.from_dict(cfg.get('demos')).episodes
    trained_on = ("" if runs.fire == runs.trained_fire else
                  f", trained on {runs.trained_fire.grid_size}x{runs.trained_fire.grid_size}")
    print(f"greedy policies of {args.run_dir} ({cfg['algo']}{masked}, {demos} "
          f"demos, {cfg['episodes']} training episodes per run{trained_on})")
    for x in per_run:
        text = format_summary(x, runs.fire, what="greedy policy").splitlines()
        print(f"seed {x['seed']}: {text[0]}")
        print("\n".join(text[1:]))
    print(f"over {len(per_run)} runs: mean return {over['mean_return']:.1f} "
          f"(sd over runs {over['sd_over_runs']:.1f}, stderr {over['stderr_over_runs']:.1f}, "
          f"95 % CI [{over['ci95_low']:.1f}, {over['ci95_high']:.1f}]); "
          f"best seed {over['best_seed']} ({over['best_mean_return']:.1f}); "
          f"death rate {over['death_rate']:.2%}, containment {over['containment_rate']:.2%}")
    if gif_info:
        print(f"GIF of seed {gif_info['seed']} ({gif_info['steps']} steps) written to {args.gif}")
    if args.save_policy:
        print(f"policy written to {args.save_policy}")
    return 0
