"""``ffire demos``: successful scripted episodes, cut at containment, to a ``.npz`` file
(:mod:`baselines.agents.demos` describes the episodes and the file).

``--policy clockwise`` is the paper's clockwise agent (the default for one bulldozer),
``--policy team`` the team heuristic (the default for ``--n-bulldozers`` k > 1); for
k > 1 the file holds one transition per bulldozer alive at each step's start.
"""

from __future__ import annotations

import argparse
import sys

from baselines.agents.demos import default_policy, generate_demos, save_demos
from baselines.agents.heuristics import HEURISTICS
from baselines.cli.options import add_config_arguments, config_from_args, positive_int


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--count", "--episodes", dest="count", type=positive_int, default=1000,
                        help="successful demonstration episodes to keep (default 1000)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--out", required=True, help="output .npz file")
    parser.add_argument("--num-envs", type=positive_int, default=256,
                        help="environments run in parallel (default 256)")
    parser.add_argument("--max-attempts", type=positive_int, default=None,
                        help="episodes to try at most (default 50 * count + 1000)")
    parser.add_argument("--policy", choices=tuple(HEURISTICS), default=None,
                        help="the demonstrator: 'clockwise' (default for one bulldozer) or "
                             "'team' (the team heuristic, default for k > 1)")
    parser.add_argument("--keep-deaths", action="store_true",
                        help="k > 1: keep episodes the survivors contained after a death "
                             "(its death step terminal); default: discard them")
    add_config_arguments(parser)


def main(args: argparse.Namespace) -> int:
    try:
        config = config_from_args(args)
        policy = args.policy or default_policy(config)
        tr = generate_demos(config, args.count, seed=args.seed, num_envs=args.num_envs,
                            max_attempts=args.max_attempts, policy=policy,
                            keep_deaths=args.keep_deaths)
    except (ValueError, RuntimeError) as e:
        print(f"ffire demos: error: {e}", file=sys.stderr)
        return 2
    path = save_demos(args.out, tr, config, args.seed)
    s, n = tr.stats, config.grid_size
    print(f"demonstrations: {s.episodes} episodes, {s.transitions} transitions "
          f"({s.mean_transitions:.2f} per episode) on {n}x{n}")
    if config.n_bulldozers > 1 or policy != "clockwise":
        print(f"{policy} policy, {config.n_bulldozers} bulldozer(s): {s.steps} env steps "
              f"({s.steps / s.episodes:.2f} per episode)")
    print(f"attempts: {s.attempts} (success rate {s.success_rate:.1%}), "
          f"{s.seconds:.2f} s, written to {path}")
    return 0
