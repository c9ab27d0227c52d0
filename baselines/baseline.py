"""``ffire baseline``: evaluate the clockwise scripted agent (SPEC §2).

The scripted policy runs until each episode ends (it does not stop at containment),
batched over ``--num-envs`` environments; env b is seeded ``seed + b`` and the policy
with ``seed``. Prints mean return with std and standard error, min/max, death rate,
containment rate, mean length and steps/s; ``--json`` prints one JSON object instead;
``--out`` writes every episode as CSV.
"""

from __future__ import annotations

import argparse
import json
import sys

from baselines.rollout import (EpisodeLog, add_config_arguments, config_from_args,
                               positive_int, run_episodes)
from baselines.scripted import ClockwisePolicy
from ffire_marl.config import FireConfig


def run_baseline(config: FireConfig, episodes: int, *, seed: int = 0, num_envs: int = 256,
                 progress: bool = False) -> EpisodeLog:
    """``episodes`` episodes of the clockwise agent under ``config``."""
    return run_episodes(ClockwisePolicy(config, seed), config, episodes, num_envs=num_envs,
                        seed=seed, progress=progress, desc="baseline")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--episodes", type=positive_int, default=10000,
                        help="episodes to run (default 10000)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--num-envs", type=positive_int, default=256,
                        help="environments run in parallel (default 256)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object (the summary and the config) to stdout")
    parser.add_argument("--out", metavar="FILE.csv", default=None,
                        help="write every episode (episode,return,length,died,contained)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    add_config_arguments(parser)


def format_summary(s: dict, config: FireConfig) -> str:
    n = config.grid_size
    lines = [
        f"clockwise baseline, {n}x{n}, {config.n_bulldozers} bulldozer(s), "
        f"{s['episodes']} episodes",
        f"  mean return      {s['mean_return']:9.1f}  (std {s['std_return']:.1f}, "
        f"stderr {s['stderr_return']:.2f})",
        f"  min / max        {s['min_return']:9.1f} / {s['max_return']:.1f}",
        f"  death rate       {s['death_rate']:9.2%}",
        f"  containment rate {s['containment_rate']:9.2%}",
        f"  mean length      {s['mean_length']:9.1f} steps",
        f"  speed            {s['steps_per_s']:9.0f} steps/s",
    ]
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    progress = not args.no_progress
    log = run_baseline(config, args.episodes, seed=args.seed, num_envs=args.num_envs,
                       progress=progress)
    s = log.summary()
    if args.out:
        log.to_csv(args.out)
    if args.json:
        out = {k: (None if isinstance(v, float) and v != v else v) for k, v in s.items()}
        out = dict(out, seed=args.seed, num_envs=args.num_envs, config=config.to_dict())
        if args.out:
            out["out"] = str(args.out)
        print(json.dumps(out))
    else:
        print(format_summary(s, config))
        if args.out:
            print(f"  episodes written to {args.out}")
    sys.stdout.flush()
    return 0
