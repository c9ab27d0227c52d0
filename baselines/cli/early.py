"""``ffire early``: our early learning beside the authors' logged runs
(:mod:`baselines.experiments.paper.early`).

For each learner of one (grid size, demonstrations) cell: the mean over runs of each
run's mean return in every window of episodes, ours and the authors', and the two-sided
Mann–Whitney U p-value. Ours come from compact results (``--results``, the grid's) or,
per learner, from an ``ffire train`` folder (``--run ALGO=DIR``).

    ffire early --logs THEIR_REPO/Logs/10-sized --grid-size 10 --demos 1000
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from baselines.cli.options import int_at_least, positive_int
from baselines.experiments.paper.early import (compare, curve_window_means, read_authors_logs,
                                         window_means)
from baselines.experiments.summaries import read_returns
from baselines.learning.config import ALGOS


def _window(text: str) -> tuple[int, int]:
    lo, sep, hi = text.partition(":")
    try:
        lo_i, hi_i = int(lo), int(hi)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a window is LO:HI episodes, got {text!r}") from None
    if not sep or not 0 <= lo_i < hi_i:
        raise argparse.ArgumentTypeError(f"a window is LO:HI with 0 <= LO < HI, got {text!r}")
    return lo_i, hi_i


def _run(text: str) -> tuple[str, Path]:
    algo, sep, folder = text.partition("=")
    if not sep or algo not in ALGOS:
        raise argparse.ArgumentTypeError(f"--run takes ALGO=DIR with ALGO one of {tuple(ALGOS)}, "
                                         f"got {text!r}")
    return algo, Path(folder)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--logs", required=True, metavar="DIR",
                        help="a folder of the authors' logs (their Logs/10-sized or Logs/14-sized)")
    parser.add_argument("--grid-size", type=positive_int, default=10)
    parser.add_argument("--demos", type=int_at_least(0), default=1000,
                        help="demonstration episodes of the cell (0, 100 or 1000)")
    parser.add_argument("--results", default="docs/results", metavar="DIR",
                        help="compact results of ours (default docs/results)")
    parser.add_argument("--run", type=_run, action="append", default=[], metavar="ALGO=DIR",
                        help="take this learner's runs from an `ffire train` folder instead")
    parser.add_argument("--windows", type=_window, nargs="+", default=[(0, 500), (500, 1000)],
                        metavar="LO:HI", help="windows of episodes (default 0:500 500:1000)")


def _ours(args, algo: str, lo: int, hi: int):
    runs = dict(args.run)
    if algo in runs:
        return window_means(list(read_returns(runs[algo])[1]), lo, hi), str(runs[algo])
    path = Path(args.results) / f"N{args.grid_size}_d{args.demos}_{algo}.json"
    if not path.exists():
        return None, None
    return curve_window_means(json.loads(path.read_text()), lo, hi), str(path.parent)


def main(args: argparse.Namespace) -> int:
    try:
        logs = read_authors_logs(args.logs)
    except (OSError, ValueError) as e:
        print(f"ffire early: error: {e}", file=sys.stderr)
        return 2
    head = "".join(f" {lo}–{hi}: ours | theirs | p |" for lo, hi in args.windows)
    print(f"{args.grid_size}×{args.grid_size}, {args.demos} demonstrations; mean over runs of "
          f"each run's mean return in the window; p: two-sided Mann–Whitney U")
    print(f"| learner | ours from | runs (ours, theirs) |{head}")
    print("|---|---|---|" + "---|---|---|" * len(args.windows))
    for algo in ALGOS:
        theirs = logs.get((args.grid_size, args.demos, algo))
        if not theirs:
            continue
        cells, source, n = [], None, None
        try:
            for lo, hi in args.windows:
                ours, source = _ours(args, algo, lo, hi)
                if ours is None:
                    break
                c = compare(ours, window_means(theirs, lo, hi))
                n = f"{c['n_ours']}, {c['n_theirs']}"
                cells.append(f" {c['ours']:.0f} | {c['theirs']:.0f} | {c['p']:.3f} |")
        except ValueError as e:
            print(f"ffire early: error: {algo}: {e}", file=sys.stderr)
            return 2
        if cells:
            print(f"| {algo} | `{source}` | {n} |" + "".join(cells))
    return 0
