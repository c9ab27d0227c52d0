"""Training throughput of the modern learner preset against the paper's shared learner.

Prints, never asserts. In this process, with 1 torch thread (one core), the training loop
of one benchmark cell (``baselines/experiments/multi/cells.py``: the rules, the learner
config and 5 stacked seeds, as ``ffire benchmark --workers 1`` runs it) for two learners:

- ``ds``: the shared Dueling-SARSA with the paper's hyperparameters (one env per seed,
  one update of 32 per env step);
- ``mdq``: the modern masked Dueling Q (``--learner-preset modern``: 8 envs per seed, a
  replay ratio of 0.25 updates of 64 per env step, n-step 3, Double-Q, 256 x 2 ReLU).

Each learner is warmed up past its learning start, then timed for ``--seconds`` in
alternating rounds (best of ``--rounds``) so that both see the same machine; the ratio of
their env steps/s (one env step = one step of one fire, all its bulldozers) is the figure
of docs/benchmark_notes.md. The fires are those of early training (high epsilon), as in the
cells' first thousand episodes. ``--sweep`` adds ``mdq`` at other replay ratios and envs per
seed (``LearnerConfig.replay_ratio``, ``envs_per_run``): what the loop's speed is bound by.
``--learners`` times other value learners of the benchmark beside ``ds`` (its
``--sweep`` then varies the first of them).

    python benchmarks/learner_preset_speed.py [--scenario paper] [--grid-size 14]
                                              [--bulldozers 2] [--seconds 10] [--rounds 3]
                                              [--learners mdq ...] [--sweep]
"""

from __future__ import annotations

import argparse
import time

import torch

from baselines.experiments.multi.cells import Cell, cell_fire_config, learner_config
from baselines.learning.trainer import Trainer

SEEDS = list(range(5))  # a cell's seeds, stacked in one process
DEMOS = 20  # team demonstration episodes per seed: enough to pass the learning start


SWEEP = [dict(replay_ratio=r, envs_per_run=e) for e in (8, 32)
         for r in (0.25, 1 / 16, 1 / 32, 1 / 64)]
"""--sweep: the variants of the first ``--learners`` learner timed beside the others."""


def trainer(scenario: str, n: int, k: int, learner: str, **changes) -> Trainer:
    cell = Cell(scenario, n, k, learner)
    tr = Trainer(cell_fire_config(cell), learner_config(cell, changes), SEEDS, 10**6,
                 demos=DEMOS, demo_policy="team")
    for _ in range(200):  # warm up: numba, torch, the first updates
        tr.step()
    return tr


def steps_per_s(tr: Trainer, seconds: float) -> float:
    s0, t0 = int(tr.env_steps.sum()), time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(10):
            tr.step()
    return (int(tr.env_steps.sum()) - s0) / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper", choices=("paper", "wildland-wind"))
    ap.add_argument("--grid-size", type=int, default=14)
    ap.add_argument("--bulldozers", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--learners", nargs="+", default=["mdq"],
                    help="value learners of the benchmark timed beside ds (default mdq)")
    ap.add_argument("--sweep", action="store_true", help="also the first of --learners at other "
                                                         "replay ratios and envs per seed")
    args = ap.parse_args()
    torch.set_num_threads(1)
    where = (args.scenario, args.grid_size, args.bulldozers)
    trainers = {n: trainer(*where, n) for n in dict.fromkeys(["ds", *args.learners])}
    swept = args.learners[0]
    for changes in SWEEP if args.sweep else []:
        preset = trainers[swept].lcfg
        if (changes["envs_per_run"], changes["replay_ratio"]) != (preset.envs_per_run,
                                                                  preset.replay_ratio):
            name = f"{swept} E={changes['envs_per_run']} ratio={changes['replay_ratio']:.4g}"
            trainers[name] = trainer(*where, swept, **changes)
    names = tuple(trainers)
    best = dict.fromkeys(names, 0.0)
    for _ in range(args.rounds):
        for n in names:
            best[n] = max(best[n], steps_per_s(trainers[n], args.seconds))
    print(f"{args.scenario} {args.grid_size}x{args.grid_size}, k = {args.bulldozers}, "
          f"{len(SEEDS)} stacked seeds, 1 thread, best of {args.rounds} x {args.seconds:g} s")
    for n in names:
        tr = trainers[n]
        print(f"  {n:<32} {best[n]:7.0f} env steps/s, {best[n] / best['ds']:5.2f}x ds  "
              f"({tr.E} env(s) per seed, {tr.lcfg.replay_ratio:.4g} updates of "
              f"{tr.lcfg.batch_size} per env step)")


if __name__ == "__main__":
    main()
