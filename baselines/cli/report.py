"""``ffire report DIR``: Tables II–VII and Fig. 4 of a reproduce folder beside the
paper's (:mod:`baselines.experiments.paper.report`); with ``--suite multi``, the
multi-bulldozer benchmark's report of a benchmark folder
(:mod:`baselines.experiments.multi.report`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

SUITES = ("paper", "multi")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", metavar="DIR",
                        help="a `ffire reproduce` or `ffire benchmark` folder (or its results folder)")
    parser.add_argument("--suite", choices=SUITES, default="paper",
                        help="'paper' (default): reproduction.md of a reproduce folder; "
                             "'multi': multi_bulldozer.md of a benchmark folder")
    parser.add_argument("--docs", default="docs", help="where the report and figures/ go")


def main(args: argparse.Namespace) -> int:
    if args.suite == "multi":
        from baselines.experiments.multi.report import write_multi_report as write
    else:
        from baselines.experiments.paper.report import write_report as write
    try:
        out = write(Path(args.dir), Path(args.docs))
    except ValueError as e:
        print(f"ffire report: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {out} and its figures in {Path(args.docs) / 'figures'}")
    return 0
