"""``ffire authors``: the authors' logged runs as compact results
(:mod:`baselines.experiments.paper.authors`), which ``ffire report`` holds ours against.

    ffire authors --logs THEIR_REPO/Logs --out docs/results/authors
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--logs", required=True, metavar="DIR",
                        help="the authors' Logs/ folder (it holds 10-sized/ and 14-sized/)")
    parser.add_argument("--out", default="docs/results/authors", metavar="DIR",
                        help="where the compact files go (default docs/results/authors)")


def main(args: argparse.Namespace) -> int:
    from baselines.experiments.paper.authors import derive

    try:
        written = derive(args.logs, args.out)
    except (OSError, ValueError) as e:
        print(f"ffire authors: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {len(written)} settings of the authors' runs to {args.out}")
    return 0
