"""Subnormal Adam moments: what they cost, and what ``flush_denormals`` wins back.

Prints, never asserts. Late in a long run many of Adam's moments m and v are subnormal
(floats below 1.2e-38: the moments of weights whose inputs stopped firing decay by 0.9
and 0.999 per update), and x86 handles those in a slow microcode assist. This measures,
in this process with 1 torch thread, one fused Adam step of 10 stacked Dueling-SARSA
runs on 14x14 (10 x 59,155 parameters) with a given fraction of subnormal moments,
with and without ``flush_denormals``; the reference is the same step with no subnormal
moments, in the same process. The grid's 14x14 Dueling-SARSA checkpoint at episode
3,000 held 14 % subnormal moments.

    python benchmarks/denormals.py [--fractions 0 0.05 0.14 0.3] [--repeats 50]
    python benchmarks/denormals.py --checkpoint runs/paper/settings/S/workers/w0/checkpoint.pt

With ``--checkpoint`` it also continues a real training checkpoint for ``--iterations``
steps both ways (ms per iteration, and whether the episodes and weights agree).
"""

from __future__ import annotations

import argparse
import contextlib
import time

import numpy as np
import torch

from baselines.learning.adam import StackedAdam, flush_denormals
from baselines.learning.config import LearnerConfig
from baselines.learning.networks import StackedMLP

R, D = 10, 3 * 14 * 14


def adam_step_ms(fraction: float, flush: bool, repeats: int) -> float:
    """Best-of-``repeats`` wall time of one step, moments reset before every step."""
    cfg = LearnerConfig.for_algo("dueling-sarsa")
    params = StackedMLP(R, D, cfg.hidden, dueling=True).zeros()  # Adam is elementwise
    rng = np.random.default_rng(0)
    tiny = np.finfo(np.float32).tiny
    m0 = rng.normal(0, 1e-3, params.shape).astype(np.float32)
    v0 = (m0 * m0).astype(np.float32)
    pick = rng.random(params.shape) < fraction
    m0[pick] = (rng.uniform(-1, 1, pick.sum()) * tiny).astype(np.float32)
    v0[pick] = (rng.uniform(0, 1, pick.sum()) * tiny).astype(np.float32)
    # the weights with subnormal moments get no gradient: their inputs stopped firing
    grad = np.where(pick, 0.0, rng.normal(0, 1e-3, params.shape))
    grad = torch.from_numpy(grad.astype(np.float32))
    adam = StackedAdam(params, cfg.lr, clip_value=cfg.clip_value)
    best = float("inf")
    for _ in range(repeats):
        adam.m.numpy()[:] = m0  # plain numpy copies: subnormals survive them
        adam.v.numpy()[:] = v0
        with flush_denormals() if flush else contextlib.nullcontext():
            t = time.perf_counter()
            adam.step(grad)
            best = min(best, time.perf_counter() - t)
    return best * 1e3


def continue_checkpoint(path: str, iterations: int) -> None:
    from baselines.learning.trainer import Trainer
    from baselines.runs.checkpoint import load_checkpoint
    from ffire_marl.config import FireConfig

    state = load_checkpoint(path)
    cfg = state["config"]
    results = {}
    for flush in (False, True):
        trainer = Trainer(FireConfig.from_dict(cfg["fire_config"]),
                          LearnerConfig.from_dict(cfg["learner"]), cfg["seeds"], cfg["episodes"])
        trainer.load_state_dict(state["trainer"])
        ended = []
        with flush_denormals() if flush else contextlib.nullcontext():
            t = time.perf_counter()
            for _ in range(iterations):
                ended += trainer.step()
            dt = time.perf_counter() - t
        results[flush] = (dt, ended, trainer.learner.online.clone())
    (plain, ended, w), (flushed, ended_f, w_f) = results[False], results[True]
    print(f"{path}: {iterations} iterations, {plain / iterations * 1e3:.2f} ms each plain, "
          f"{flushed / iterations * 1e3:.2f} ms with flush_denormals ({plain / flushed:.1f}x); "
          f"episodes identical: {ended == ended_f} ({len(ended)}), "
          f"weights identical: {torch.equal(w, w_f)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fractions", type=float, nargs="+", default=[0.0, 0.05, 0.14, 0.3])
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--checkpoint", help="also continue this training checkpoint both ways")
    ap.add_argument("--iterations", type=int, default=500)
    args = ap.parse_args()
    torch.set_num_threads(1)
    ref = adam_step_ms(0.0, flush=False, repeats=args.repeats)
    print(f"one Adam step, R={R} stacked 14x14 Dueling-SARSA runs; reference "
          f"(no subnormals, no flushing): {ref:.3f} ms")
    print("| subnormal moments | plain | x reference | flush_denormals | x reference |")
    print("|---|---|---|---|---|")
    for f in args.fractions:
        plain = adam_step_ms(f, flush=False, repeats=args.repeats)
        flushed = adam_step_ms(f, flush=True, repeats=args.repeats)
        print(f"| {f:.0%} | {plain:.3f} ms | {plain / ref:.1f} | {flushed:.3f} ms | "
              f"{flushed / ref:.1f} |")
    if args.checkpoint:
        continue_checkpoint(args.checkpoint, args.iterations)


if __name__ == "__main__":
    main()
