"""``ffire report DIR``: Tables II–VII and Fig. 4 of a reproduce folder beside the
paper's (:mod:`baselines.experiments.report`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from baselines.experiments.report import write_report


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", metavar="DIR", help="a `ffire reproduce` folder (or a results folder)")
    parser.add_argument("--docs", default="docs", help="where reproduction.md and figures/ go")


def main(args: argparse.Namespace) -> int:
    try:
        out = write_report(Path(args.dir), Path(args.docs))
    except ValueError as e:
        print(f"ffire report: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {out} and {Path(args.docs) / 'figures' / 'fig4.png'}")
    return 0
