"""``ffire baseline``: a scripted policy's statistics.

``--policy clockwise`` (the default) is the paper's clockwise agent, every bulldozer on
its own; ``--policy team`` the team heuristic (``baselines/agents/team.py``). The policy
runs until each episode ends (it does not stop at containment), batched over
``--num-envs`` environments; env b is seeded ``seed + b`` and the clockwise policy with
``seed`` (the team heuristic draws no random numbers). Prints mean return with std and
standard error, min/max, death rate, containment rate, mean length and steps/s;
``--extra-stats`` adds the mean step that paid the containment reward and the forest
saved (the undamaged fraction at the episode's end); ``--json`` prints one JSON object
instead; ``--out`` writes every episode as CSV.
"""

from __future__ import annotations

import argparse
import json
import sys

from baselines.agents.heuristics import HEURISTICS, make_heuristic
from baselines.agents.scripted import run_baseline
from baselines.cli.options import (add_config_arguments, config_from_args, format_summary,
                                   json_safe, positive_int)

def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", choices=tuple(HEURISTICS), default="clockwise",
                        help="; ".join(f"'{h.name}': {h.about}" for h in HEURISTICS.values())
                        + " (default 'clockwise')")
    parser.add_argument("--episodes", type=positive_int, default=10000,
                        help="episodes to run (default 10000)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--num-envs", type=positive_int, default=256,
                        help="environments run in parallel (default 256)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object (the summary and the config) to stdout")
    parser.add_argument("--out", metavar="FILE.csv", default=None,
                        help="write every episode (episode,return,length,died,contained)")
    parser.add_argument("--extra-stats", action="store_true",
                        help="also report the mean step that paid the containment reward "
                             "and the forest saved (undamaged fraction at the end)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    add_config_arguments(parser)


def main(args: argparse.Namespace) -> int:
    try:
        config = config_from_args(args)
    except ValueError as e:
        print(f"ffire baseline: error: {e}", file=sys.stderr)
        return 2
    policy = make_heuristic(args.policy, config, args.seed)
    log = run_baseline(config, args.episodes, seed=args.seed, num_envs=args.num_envs,
                       progress=not args.no_progress, policy=policy)
    s = log.summary()
    extra = _outcomes(log) if args.extra_stats else {}
    if args.out:
        log.to_csv(args.out)
    if args.json:
        out = dict(json_safe(s), **json_safe(extra), seed=args.seed, num_envs=args.num_envs,
                   config=config.to_dict())
        if args.policy != "clockwise":
            out["policy"] = args.policy
        if args.out:
            out["out"] = str(args.out)
        print(json.dumps(out))
    else:
        print(format_summary(s, config, HEURISTICS[args.policy].title))
        if extra:
            print(format_extra(extra))
        if args.out:
            print(f"  episodes written to {args.out}")
    sys.stdout.flush()
    return 0


def _outcomes(log) -> dict:
    """:meth:`EpisodeLog.outcomes`, the mean undamaged fraction also under the env's name
    for it, ``undamaged_fraction`` (``forest_saved``: its name before, kept)."""
    out = log.outcomes()
    return dict(out, undamaged_fraction=out["forest_saved"])


def format_extra(extra: dict) -> str:
    """The printed lines of :meth:`EpisodeLog.outcomes`."""
    return (f"  contained after  {extra['mean_steps_to_containment']:9.1f} steps "
            f"(mean over contained episodes)\n"
            f"  forest saved     {extra['undamaged_fraction']:9.2%}")
