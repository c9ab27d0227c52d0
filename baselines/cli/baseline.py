"""``ffire baseline``: the clockwise scripted agent's statistics.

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

from baselines.agents.scripted import run_baseline
from baselines.cli.options import (add_config_arguments, config_from_args, format_summary,
                                   json_safe, positive_int)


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


def main(args: argparse.Namespace) -> int:
    try:
        config = config_from_args(args)
    except ValueError as e:
        print(f"ffire baseline: error: {e}", file=sys.stderr)
        return 2
    log = run_baseline(config, args.episodes, seed=args.seed, num_envs=args.num_envs,
                       progress=not args.no_progress)
    s = log.summary()
    if args.out:
        log.to_csv(args.out)
    if args.json:
        out = dict(json_safe(s), seed=args.seed, num_envs=args.num_envs, config=config.to_dict())
        if args.out:
            out["out"] = str(args.out)
        print(json.dumps(out))
    else:
        print(format_summary(s, config))
        if args.out:
            print(f"  episodes written to {args.out}")
    sys.stdout.flush()
    return 0
