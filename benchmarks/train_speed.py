"""Training speed: gradient updates/s of the stacked learner, and one setting's wall time.

Prints, never asserts. Measures, in this process with 1 torch thread:

1. updates/s (one minibatch of 32 = one update of one run) of the stacked learner for
   R = 1, 10, 40, 240 stacked runs: replay sampling + target pass + online pass +
   hand-written backward + fused Adam, the exact calls ``ffire train`` makes per step;
2. the same for a plain ``nn.Module`` + ``torch.optim.Adam`` reference loop (autograd,
   one run, the same full-vector MSE target, ``clip_grad_value_``, float batch), and the
   ratio;
3. the whole training loop (environment, ε-greedy, replay, update) of 10 stacked runs
   in one process, in env steps/s, and from it an *extrapolated* wall time of one setting
   (10 seeds x 10,000 episodes, 10x10) for 1 and 2 worker processes, given a mean
   episode length (measured from ``--from-run DIR/episodes.csv`` when given). A
   setting actually run with ``ffire train`` reports its own wall time.

    python benchmarks/train_speed.py [--algo dueling-sarsa] [--seconds 3] [--from-run DIR]
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

from baselines.learning.config import LearnerConfig
from baselines.learning.learner import StackedLearner
from baselines.learning.replay import Batch, RunStreams, StackedReplay
from baselines.learning.trainer import Trainer
from ffire_marl.config import FireConfig

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from reference import reference_module, whole_stack  # noqa: E402  (the tests' references)


def _replay(R: int, D: int, T: int = 4000, seed: int = 0) -> StackedReplay:
    rng = np.random.default_rng(seed)
    rp = StackedReplay(R, D, capacity=20000)
    obs = (rng.random((T, D)) < 0.12).astype(np.uint8)
    for r in range(R):
        rp.prefill(r, obs, rng.integers(0, 4, T), rng.choice([-1.0, 1000.0], T).astype(np.float32),
                   obs[::-1], rng.integers(0, 4, T), rng.random(T) < 0.03)
    return rp


def stacked_updates_per_s(algo: str, R: int, seconds: float, D: int = 300) -> float:
    cfg = LearnerConfig.for_algo(algo)
    learner = StackedLearner(cfg, R, D, init_seeds=list(range(R)))
    rp = _replay(R, D, T=2000 if R > 40 else 4000)
    streams = RunStreams(range(R))
    batch = Batch(R, cfg.batch_size, D)
    mask = np.ones(R, np.bool_)
    for _ in range(5):
        rp.sample_into(streams, mask, batch)
        learner.update(batch, mask)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(10):
            rp.sample_into(streams, mask, batch)
            learner.update(batch, mask)
            n += 1
            if n % 20 == 0:
                learner.refresh_target()
    return n * R / (time.perf_counter() - t0)


def reference_updates_per_s(algo: str, seconds: float, D: int = 300) -> float:
    """Autograd + torch.optim.Adam, one run, same work per update."""
    cfg = LearnerConfig.for_algo(algo)
    learner = StackedLearner(cfg, 1, D, init_seeds=[0])
    online = reference_module(learner.net, learner.online[0])
    target = reference_module(learner.net, learner.online[0])
    opt = torch.optim.Adam(online.parameters(), lr=cfg.lr, eps=cfg.adam_eps)
    rp = _replay(1, D)
    streams = RunStreams([0])
    batch = Batch(1, cfg.batch_size, D)
    mask = np.ones(1, np.bool_)
    m = cfg.batch_size
    ar = torch.arange(m)

    def one():
        rp.sample_into(streams, mask, batch)
        s = batch.x[0, :m]
        a, a2 = batch.a[0], batch.a2[0]
        with torch.no_grad():
            qt = target(batch.x[0])
            full = qt[:m].clone()
            boot = qt[m:].max(1).values if cfg.target_rule == "q" else qt[m:][ar, a2]
            full[ar, a] = batch.r[0] + cfg.gamma * batch.nd[0] * boot
        opt.zero_grad(set_to_none=True)
        loss = torch.nn.functional.mse_loss(online(s), full)
        loss.backward()
        torch.nn.utils.clip_grad_value_(online.parameters(), cfg.clip_value)
        opt.step()

    for _ in range(5):
        one()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(10):
            one()
            n += 1
            if n % 20 == 0:
                target.load_state_dict(online.state_dict())
    return n / (time.perf_counter() - t0)


def update_time_by_active_runs(algo: str, R: int = 10, D: int = 300, reps: int = 200) -> dict:
    """Seconds per update with k of R runs training (the last k), best of ``reps``: the
    segments the learner computes vs the whole stack."""
    import baselines.learning.learner as learner_mod

    cfg = LearnerConfig.for_algo(algo)
    learner = StackedLearner(cfg, R, D, init_seeds=list(range(R)))
    rp = _replay(R, D, T=2000)
    batch = Batch(R, cfg.batch_size, D)
    rp.sample_into(RunStreams(range(R)), np.ones(R, np.bool_), batch)
    out = {}
    for k in (R, R // 2, 2, 1):
        mask = np.arange(R) >= R - k
        best = {}
        for name, segments in (("segments", learner_mod.run_segments),
                               ("whole", whole_stack)):
            learner_mod.run_segments, saved = segments, learner_mod.run_segments
            try:
                learner.update(batch, mask)
                t_best = math.inf
                for _ in range(reps):
                    t0 = time.perf_counter()
                    learner.update(batch, mask)
                    t_best = min(t_best, time.perf_counter() - t0)
            finally:
                learner_mod.run_segments = saved
            best[name] = t_best
        out[k] = best
    return out


def loop_steps_per_s(algo: str, R: int, seconds: float, demos: int) -> float:
    """Env steps/s (= updates/s) of the whole training loop with R stacked runs."""
    tr = Trainer(FireConfig(), LearnerConfig.for_algo(algo), list(range(R)), 10**6, demos=demos)
    for _ in range(100):
        tr.step()
    s0, t0 = tr.env_steps.sum(), time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(20):
            tr.step()
    return (tr.env_steps.sum() - s0) / (time.perf_counter() - t0)


def mean_length(run_dir: str | None) -> tuple[float, str]:
    if run_dir:
        path = Path(run_dir) / "episodes.csv"
        with open(path) as f:
            lengths = [int(r["length"]) for r in csv.DictReader(f)]
        if lengths:
            return float(np.mean(lengths)), f"measured over {len(lengths)} episodes of {path}"
    return 30.0, "assumed (no --from-run): ~30 steps, a typical learned 10x10 episode"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algo", default="dueling-sarsa")
    ap.add_argument("--seconds", type=float, default=3.0, help="time per measurement")
    ap.add_argument("--runs", default="1,10,40,240", help="stack sizes R")
    ap.add_argument("--from-run", default=None, help="an ffire train folder (mean episode length)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"train_speed: algo {args.algo}, 10x10 (300 inputs), batch 32, 1 torch thread, "
          f"{args.seconds:.0f} s per measurement")
    ref = reference_updates_per_s(args.algo, args.seconds)
    print(f"  reference nn.Module + optim.Adam (1 run): {ref:10.0f} updates/s")
    for R in [int(x) for x in args.runs.split(",")]:
        ups = stacked_updates_per_s(args.algo, R, args.seconds)
        print(f"  stacked learner R={R:<4d}               {ups:10.0f} updates/s  "
              f"({ups / ref:5.1f}x the reference)")
    print("  one update, k of 10 runs training (best of 200; 'whole' = every run computed):")
    for k, t in update_time_by_active_runs(args.algo).items():
        print(f"    k={k:<2d} segments {t['segments'] * 1e6:7.0f} us, whole stack "
              f"{t['whole'] * 1e6:7.0f} us  (x{t['whole'] / t['segments']:4.2f})")
    sps10 = loop_steps_per_s(args.algo, 10, args.seconds * 2, demos=100)
    sps5 = loop_steps_per_s(args.algo, 5, args.seconds * 2, demos=100)
    print(f"  whole training loop (env + act + replay + update), 1 process: "
          f"R=10 {sps10:7.0f} env steps/s, R=5 {sps5:7.0f} env steps/s (1 step = 1 update)")
    L, how = mean_length(args.from_run)
    total = 10 * 10000 * L
    print(f"  EXTRAPOLATED wall time of one setting (10 seeds x 10,000 episodes; mean episode "
          f"length {L:.1f} steps, {how}):")
    print(f"    1 process, 10 stacked runs : {total / sps10 / 60:6.1f} min")
    print(f"    2 workers x 5 stacked runs : {total / (2 * sps5) / 60:6.1f} min "
          f"(if the two processes do not slow each other down)")

if __name__ == "__main__":
    main()
