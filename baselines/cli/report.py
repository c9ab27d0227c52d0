"""``ffire report DIR``: Tables II–VII and Fig. 4 of a reproduce folder beside the
paper's (:mod:`baselines.experiments.paper.report`); with ``--suite multi``, the
multi-bulldozer benchmark's report of a benchmark folder
(:mod:`baselines.experiments.multi.report`); with ``--suite ablations``, the table of a
folder of benchmark variants written into a page's generated block
(:mod:`baselines.experiments.multi.ablations`); with ``--compare OTHER``, two paper grids
side by side in a page's generated block (:mod:`baselines.experiments.paper.compare`)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

SUITES = ("paper", "multi", "ablations")
AUTHORS = Path("docs/results/authors")  # where `ffire authors` writes by default
SUMMARY_BLOCKS = {"paper": "reproduction-summary", "multi": "benchmark-summary"}
"""The README's generated block each suite's ``--readme`` rewrites."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", metavar="DIR",
                        help="a `ffire reproduce` or `ffire benchmark` folder (or its results folder)")
    parser.add_argument("--suite", choices=SUITES, default="paper",
                        help="'paper' (default): reproduction.md of a reproduce folder; "
                             "'multi': multi_bulldozer.md of a benchmark folder; 'ablations': "
                             "the table of a folder of benchmark variants, into --page")
    parser.add_argument("--docs", default="docs", help="where the report and figures/ go")
    parser.add_argument("--authors", metavar="DIR", default=None,
                        help="paper suite: the authors' logged runs (`ffire authors`'s folder) to "
                             f"hold every setting against (default {AUTHORS}, when it exists)")
    parser.add_argument("--readme", metavar="FILE", default=None,
                        help="also rewrite this page's generated block (the README's summary), "
                             "linking the report: " + ", ".join(
                                 f"'{b}' ({s} suite)" for s, b in SUMMARY_BLOCKS.items()))
    parser.add_argument("--page", metavar="FILE", default=None,
                        help="ablations suite: the page whose generated block "
                             "'ablations: NAME' (NAME: DIR's folder name) gets the table; "
                             "with --compare: the page that gets the comparison")
    parser.add_argument("--compare", metavar="OTHER", default=None,
                        help="paper suite: instead of the report, write DIR's grid beside "
                             "OTHER's (another reproduce folder, run with other options) into "
                             "--page's generated block 'comparison: DIR vs OTHER'")


def main(args: argparse.Namespace) -> int:
    try:
        if args.suite == "ablations":
            out = _ablations(args)
            print(f"wrote the table of {args.dir} into {out}")
            return 0
        if args.compare is not None:
            out = _comparison(args)
            print(f"wrote the comparison of {args.dir} and {args.compare} into {out}")
            return 0
        if args.suite == "multi":
            from baselines.experiments.multi.report import write_multi_report

            out = write_multi_report(Path(args.dir), Path(args.docs))
            if args.readme:
                from baselines.experiments.generated import write_block
                from baselines.experiments.multi.report import summary_lines

                write_block(args.readme, SUMMARY_BLOCKS["multi"],
                            summary_lines(Path(args.dir), Path(args.docs), Path(args.readme).parent))
        else:
            out = _paper(args)
    except ValueError as e:
        print(f"ffire report: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {out} and its figures in {Path(args.docs) / 'figures'}")
    return 0


def _ablations(args: argparse.Namespace) -> Path:
    from baselines.experiments.generated import write_block
    from baselines.experiments.multi.ablations import table

    if args.page is None:
        raise ValueError("--suite ablations needs --page FILE (the page to write the table into)")
    root = Path(args.dir)
    write_block(args.page, f"ablations: {root.resolve().name}", table(root))
    return Path(args.page)


def _comparison(args: argparse.Namespace) -> Path:
    from baselines.experiments.generated import write_block
    from baselines.experiments.paper.compare import block_name, comparison_lines
    from baselines.experiments.paper.report import load_results

    if args.suite != "paper" or args.page is None:
        raise ValueError("--compare OTHER needs the paper suite and --page FILE (the page "
                         "to write the comparison into)")
    lines = comparison_lines(load_results(Path(args.dir)), load_results(Path(args.compare)))
    write_block(args.page, block_name(args.dir, args.compare), lines)
    return Path(args.page)


def _paper(args: argparse.Namespace) -> Path:
    from baselines.experiments.generated import write_block
    from baselines.experiments.paper import authors
    from baselines.experiments.paper.report import load_results, summary_lines, write_report

    folder = Path(args.authors) if args.authors else (AUTHORS if AUTHORS.is_dir() else None)
    out = write_report(Path(args.dir), Path(args.docs), folder)
    if args.readme:
        if folder is None:
            raise ValueError(f"--readme needs the authors' runs (--authors DIR; {AUTHORS} "
                             "is missing)")
        readme = Path(args.readme)
        page = Path(os.path.relpath(out, readme.parent)).as_posix()
        write_block(readme, SUMMARY_BLOCKS["paper"],
                    summary_lines(load_results(Path(args.dir)), authors.load(folder), page))
    return out
