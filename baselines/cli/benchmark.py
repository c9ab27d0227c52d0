"""``ffire benchmark``: the multi-bulldozer benchmark, resumable
(:mod:`baselines.experiments.multi.benchmark`; the cells and the protocol are in
:mod:`baselines.experiments.multi.cells`, the results in ``docs/multi_bulldozer.md``).

By default every cell of the benchmark with its protocol (5 seeds; value learners 1000
episodes after 1000 team demonstrations; BenchMARL and SB3 learners 50,000 frames). Options
narrow the cells (``--scenarios``, ``--grid-sizes``, ``--bulldozers``, ``--learners``) or
change the protocol and, with ``--set KEY=VALUE``, any ``FireConfig`` or ``LearnerConfig``
field of every cell; all of them but the cell choice are part of the benchmark's identity.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from baselines.cli.options import int_at_least, positive_int
from baselines.experiments.multi.cells import (BENCHMARK_SCENARIOS, BULLDOZERS, GRID_SIZES,
                                               LEARNERS, VALUE_BUDGETS, Protocol, cells)
from baselines.experiments.suite import RESULTS, suite_options

DEFAULT = Protocol()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR", help="folder of the benchmark run")
    parser.add_argument("--scenarios", nargs="+", choices=tuple(BENCHMARK_SCENARIOS),
                        default=list(BENCHMARK_SCENARIOS))
    parser.add_argument("--grid-sizes", type=positive_int, nargs="+", default=list(GRID_SIZES),
                        help="N (default 14 20 32; each learner runs on its own N among them)")
    parser.add_argument("--bulldozers", type=positive_int, nargs="+", default=list(BULLDOZERS),
                        help="k (default 1 2 4)")
    parser.add_argument("--learners", nargs="+", choices=tuple(LEARNERS), default=list(LEARNERS))
    parser.add_argument("--seeds", type=positive_int, default=DEFAULT.seeds)
    parser.add_argument("--episodes", type=positive_int, default=DEFAULT.episodes,
                        help=f"value learners: training episodes per seed (default {DEFAULT.episodes})")
    parser.add_argument("--demos", type=int_at_least(0), default=DEFAULT.demos,
                        help=f"value learners: team demonstration episodes per seed (default {DEFAULT.demos})")
    parser.add_argument("--frames", type=positive_int, default=DEFAULT.frames,
                        help=f"BenchMARL and SB3 learners (value learners too with --value-budget "
                             f"frames): env steps per seed (default {DEFAULT.frames})")
    parser.add_argument("--value-budget", choices=VALUE_BUDGETS, default=DEFAULT.value_budget,
                        help="value learners train --episodes episodes or --frames env steps "
                             f"per seed (default {DEFAULT.value_budget})")
    parser.add_argument("--eval-episodes", type=positive_int, default=DEFAULT.eval_episodes,
                        help=f"greedy episodes per seed (default {DEFAULT.eval_episodes})")
    parser.add_argument("--set", dest="assignments", action="append", default=[],
                        metavar="KEY=VALUE",
                        help="change a FireConfig or LearnerConfig field of every cell (repeatable)")
    parser.add_argument("--backend", choices=("local", "ray"), default="local")
    parser.add_argument("--jobs", type=positive_int, default=None,
                        help="local backend: cells run at once (default: CPU count / --workers)")
    parser.add_argument("--workers", type=positive_int, default=1,
                        help="processes per value-learner cell, its seeds split between them")
    parser.add_argument("--ray-address", default="auto", help="ray backend: cluster address")
    parser.add_argument("--no-progress", action="store_true")


def main(args: argparse.Namespace) -> int:
    try:
        todo = cells(args.scenarios, args.grid_sizes, args.bulldozers, args.learners)
        if not todo:
            raise ValueError("no cell has these scenarios, grid sizes, bulldozers and learners")
        protocol = Protocol(seeds=args.seeds, episodes=args.episodes, demos=args.demos,
                            frames=args.frames, eval_episodes=args.eval_episodes,
                            value_budget=args.value_budget)
        options = suite_options(args.assignments, preset="paper", suite="benchmark")
        jobs = args.jobs or max(1, (os.cpu_count() or 1) // args.workers)
        from baselines.experiments.multi.benchmark import benchmark

        results = benchmark(Path(args.out), todo, protocol, options=options, backend=args.backend,
                            jobs=jobs, workers=args.workers, ray_address=args.ray_address,
                            progress=not args.no_progress)
    except ValueError as e:
        print(f"ffire benchmark: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ffire benchmark: interrupted; the same command resumes it", file=sys.stderr)
        return 130
    for r in results:
        print(f"{r['name']:<34} return {np.mean(r['final_mean']):8.1f}  contained "
              f"{np.mean(r['containment_rate']):6.1%}")
    print(f"results in {Path(args.out) / RESULTS}; report: ffire report {args.out} --suite multi")
    return 0
