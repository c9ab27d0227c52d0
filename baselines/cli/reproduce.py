"""``ffire reproduce``: the paper's experiment grid, resumable
(:mod:`baselines.experiments.paper.grid`).

The grid defaults to the paper's protocol: 4 algorithms x {0, 100, 1000} demonstrations
x {10, 14}, 10 seeds x 10,000 episodes, plus the scripted baseline on each grid size,
under the ``implementation`` preset (the authors' code produced the published tables).
``--preset paper`` runs the observation as the paper describes it; ``--set KEY=VALUE``
changes any ``FireConfig`` or ``LearnerConfig`` field for the whole grid. The options
are part of the grid's identity.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from baselines.cli.options import int_at_least, positive_int
from baselines.experiments.paper.grid import reproduce
from baselines.experiments.paper.protocol import DEFAULT_PRESET, grid, grid_options
from baselines.experiments.suite import RESULTS
from baselines.learning.config import ALGOS
from ffire_marl.config import PRESETS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR", help="folder of the grid run")
    parser.add_argument("--grid-sizes", type=positive_int, nargs="+", default=[10, 14])
    parser.add_argument("--demos", type=int_at_least(0), nargs="+", default=[1000, 100, 0],
                        help="demonstration episodes per run, run in this order "
                             "(default 1000 100 0: cheapest first)")
    parser.add_argument("--algos", nargs="+", choices=tuple(ALGOS), default=list(ALGOS))
    parser.add_argument("--seeds", type=positive_int, default=10, help="runs per setting (default 10)")
    parser.add_argument("--episodes", type=positive_int, default=10000, help="episodes per run")
    parser.add_argument("--last", type=positive_int, default=2500,
                        help="episodes at the end of each run that the tables average (default 2500)")
    parser.add_argument("--preset", choices=tuple(PRESETS), default=DEFAULT_PRESET,
                        help="rule preset of every setting (default 'implementation': the "
                             "observation as the authors' code drew it; 'paper': as described)")
    parser.add_argument("--set", dest="assignments", action="append", default=[],
                        metavar="KEY=VALUE",
                        help="change a FireConfig or LearnerConfig field for every setting "
                             "(repeatable), e.g. --set target_mode=masked")
    parser.add_argument("--backend", choices=("local", "ray"), default="local")
    parser.add_argument("--jobs", type=positive_int, default=None,
                        help="local backend: settings trained at once (default: CPU count "
                             "divided by --workers)")
    parser.add_argument("--workers", type=positive_int, default=1,
                        help="processes per setting, its seeds split between them (default 1; "
                             "2 with --jobs 1 halves a setting's wall time on 2 cores; "
                             "changes float rounding)")
    parser.add_argument("--ray-address", default="auto", help="ray backend: cluster address")
    parser.add_argument("--no-progress", action="store_true")


def main(args: argparse.Namespace) -> int:
    settings = grid(args.grid_sizes, args.demos, args.algos)
    try:
        options = grid_options(args.assignments, preset=args.preset)
        jobs = args.jobs or max(1, (os.cpu_count() or 1) // args.workers)
        results = reproduce(Path(args.out), settings, seeds=args.seeds, episodes=args.episodes,
                            last=args.last, options=options, backend=args.backend, jobs=jobs,
                            workers=args.workers, ray_address=args.ray_address,
                            progress=not args.no_progress)
    except ValueError as e:
        print(f"ffire reproduce: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ffire reproduce: interrupted; the same command resumes the grid from the "
              "settings' last checkpoints", file=sys.stderr)
        return 130
    for r in results:
        m = np.asarray(r["final_mean"])
        sd = m.std(ddof=1) if len(m) > 1 else 0
        print(f"{r['setting']:<24} mean of last {r['last']}: {m.mean():8.1f} (sd {sd:.1f})")
    print(f"results in {Path(args.out) / RESULTS}; tables and figures: ffire report {args.out}")
    return 0
