"""``ffire plot DIR --out F.png``: the learning curve of an ``ffire train`` folder, with the
paper's baseline for its grid size, and the last-k statistics over seeds."""

from __future__ import annotations

import argparse

from baselines.cli.options import positive_int
from baselines.experiments.paper.figures import plot_learning_curve
from baselines.experiments.statistics import seed_stats
from baselines.experiments.summaries import read_returns


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="DIR", help="an `ffire train` output folder")
    parser.add_argument("--out", required=True, help="the PNG to write")
    parser.add_argument("--smooth", type=positive_int, default=100,
                        help="moving average over this many episodes (default 100)")
    parser.add_argument("--baseline", type=float, default=None,
                        help="the baseline line (default: the paper's for the run's grid size)")
    parser.add_argument("--paper", type=float, default=None,
                        help="also draw the paper's published mean of the last 2500 episodes")
    parser.add_argument("--title", default=None)
    parser.add_argument("--last", type=positive_int, default=2500,
                        help="also print the statistics of the last LAST episodes")


def main(args: argparse.Namespace) -> int:
    out = plot_learning_curve(args.run_dir, args.out, smooth=args.smooth, baseline=args.baseline,
                              published=args.paper, title=args.title)
    _, ret = read_returns(args.run_dir)
    k = min(args.last, ret.shape[1])
    s = seed_stats(ret[:, -k:].mean(axis=1))
    print(f"{out}: last {k} episodes: mean {s['mean']:.1f}, sd over seeds {s['sd']:.1f} "
          f"(95% CI [{s['ci_low']:.1f}, {s['ci_high']:.1f}]), best seed {s['best']:.1f}, "
          f"worst {s['worst']:.1f}")
    return 0
