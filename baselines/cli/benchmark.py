"""``ffire benchmark``: the multi-bulldozer benchmark, resumable
(:mod:`baselines.experiments.multi.benchmark`; the cells and the protocol are in
:mod:`baselines.experiments.multi.cells`, the results in ``docs/multi_bulldozer.md``).

By default every cell of the benchmark's second edition with its protocol (5 seeds; every
learner the same env steps per seed, value learners after 1000 team demonstrations);
``--edition 1`` gives the first edition's learners and protocol (value learners 1000
episodes, BenchMARL 50,000 frames). Options narrow the cells (``--scenarios``,
``--grid-sizes``, ``--bulldozers``, ``--learners``: any learner, of any edition or study) or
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
from baselines.experiments.multi.cells import (BENCHMARK_SCENARIOS, BULLDOZERS, EDITION,
                                               EDITIONS, GRID_SIZES, LEARNERS, VALUE_BUDGETS,
                                               Protocol, cells, edition)
from baselines.experiments.suite import RESULTS, suite_options

PROTOCOL_FIELDS = ("seeds", "episodes", "demos", "frames", "eval_episodes", "value_budget")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR", help="folder of the benchmark run")
    parser.add_argument("--scenarios", nargs="+", choices=tuple(BENCHMARK_SCENARIOS),
                        default=list(BENCHMARK_SCENARIOS))
    parser.add_argument("--grid-sizes", type=positive_int, nargs="+", default=list(GRID_SIZES),
                        help="N (default 14 20 32; each learner runs on its own N among them)")
    parser.add_argument("--bulldozers", type=positive_int, nargs="+", default=list(BULLDOZERS),
                        help="k (default 1 2 4)")
    parser.add_argument("--edition", type=int, choices=tuple(EDITIONS), default=EDITION,
                        help=f"the benchmark edition whose learners and protocol are the "
                             f"defaults (default {EDITION})")
    parser.add_argument("--learners", nargs="+", choices=tuple(LEARNERS), default=None,
                        help="default: the edition's learners (the edition's cuts apply to them)")
    first, second = EDITIONS[1].protocol, EDITIONS[2].protocol
    parser.add_argument("--seeds", type=positive_int, default=None,
                        help=f"seeds per cell (default {second.seeds})")
    parser.add_argument("--episodes", type=positive_int, default=None,
                        help=f"value learners: training episodes per seed with --value-budget "
                             f"episodes (edition 1's default {first.episodes})")
    parser.add_argument("--demos", type=int_at_least(0), default=None,
                        help=f"value learners: team demonstration episodes per seed "
                             f"(default {second.demos})")
    parser.add_argument("--frames", type=positive_int, default=None,
                        help=f"env steps per seed for BenchMARL and SB3 learners, and for value "
                             f"learners with --value-budget frames (default {second.frames:,}; "
                             f"edition 1's {first.frames:,})")
    parser.add_argument("--value-budget", choices=VALUE_BUDGETS, default=None,
                        help="value learners train --episodes episodes or --frames env steps "
                             f"per seed (default {second.value_budget}; edition 1's "
                             f"{first.value_budget})")
    parser.add_argument("--eval-episodes", type=positive_int, default=None,
                        help=f"greedy episodes per seed (default {second.eval_episodes})")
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


def edition_protocol(args: argparse.Namespace) -> Protocol:
    """The edition's protocol with the fields the command line gives."""
    fields = edition(args.edition).protocol.to_dict()
    fields.update({f: getattr(args, f) for f in PROTOCOL_FIELDS if getattr(args, f) is not None})
    return Protocol.from_dict(fields)


def main(args: argparse.Namespace) -> int:
    try:
        todo = cells(args.scenarios, args.grid_sizes, args.bulldozers, args.learners,
                     edition_number=args.edition)
        if not todo:
            raise ValueError("no cell has these scenarios, grid sizes, bulldozers and learners")
        protocol = edition_protocol(args)
        options = suite_options(args.assignments, preset="paper", suite="benchmark")
        jobs = args.jobs or max(1, (os.cpu_count() or 1) // args.workers)
        from baselines.experiments.multi.benchmark import benchmark

        results = benchmark(Path(args.out), todo, protocol, options=options, backend=args.backend,
                            jobs=jobs, workers=args.workers, ray_address=args.ray_address,
                            progress=not args.no_progress, edition_number=args.edition)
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
