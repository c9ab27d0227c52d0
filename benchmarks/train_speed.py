"""Training speed: gradient updates/s of the stacked learner, and one setting's wall time.

Prints, never asserts. Measures, in this process with 1 torch thread:

1. updates/s (one minibatch of 32 = one update of one run) of the stacked learner for
   R = 1, 10, 40, 240 stacked runs: replay sampling + target pass + online pass +
   hand-written backward + fused Adam, the exact calls ``ffire train`` makes per step;
2. the same for a plain ``nn.Module`` + ``torch.optim.Adam`` reference loop (autograd,
   one run, the same full-vector MSE target, ``clip_grad_value_``, float batch), and the
   ratio;
3. the CNN value nets (``--net cnn``, docs/baselines.md "CNN value nets") at R = 10
   (batch 32 per run, 10x10, C = 3): updates/s of the stacked CNN learner against a
   plain loop over R separate ``nn.Module`` CNNs of the same architecture, each with
   its own ``torch.optim.Adam``, updated one after the other on the same batches;
4. the whole training loop (environment, ε-greedy, replay, update) of 10 stacked runs
   in one process, in env steps/s, and from it an *extrapolated* wall time of one setting
   (10 seeds x 10,000 episodes, 10x10) for 1 and 2 worker processes, given a mean
   episode length (measured from ``--from-run DIR/episodes.csv`` when given). A
   setting actually run with ``ffire train`` reports its own wall time;
5. the cost of training through the vector env (``--only-adapter`` alone): the same
   training steps of 10 stacked runs through ``ForestFireVectorEnv`` and through a
   trainer that calls its ``FireCore`` directly (observations written in place, as the
   loop did before the vector env), alternately, best of 5; the extra time as a share
   of the direct loop's (k = 1, and k = 2).

    python benchmarks/train_speed.py [--algo dueling-sarsa] [--seconds 3] [--from-run DIR]
                                     [--only-cnn] [--only-adapter]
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

from baselines.agents.rollout import team_reward
from baselines.learning.config import LearnerConfig
from baselines.learning.learner import StackedLearner
from baselines.learning.replay import Batch, RunStreams, StackedReplay
from baselines.learning.trainer import EnvStep, Trainer
from ffire_marl.config import FireConfig

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from reference import reference_module, whole_stack  # noqa: E402  (the tests' references)
from test_cnn import reference_cnn  # noqa: E402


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


def _timed(one, seconds: float, refresh) -> float:
    """Calls of ``one`` per second over ``seconds`` (after 3 warm-up calls, at least 3
    timed); ``refresh`` is called every 20 calls (the target network's refresh)."""
    for _ in range(3):
        one()
    n, t0 = 0, time.perf_counter()
    while n < 3 or time.perf_counter() - t0 < seconds:
        one()
        n += 1
        if n % 20 == 0:
            refresh()
    return n / (time.perf_counter() - t0)


def cnn_updates_per_s(algo: str, R: int, seconds: float, N: int = 10) -> tuple[float, float]:
    """(stacked CNN, loop of R plain CNN modules) updates/s, on the same batches (the
    same replay and sampling stream, one batch per call for all R)."""
    cfg = LearnerConfig.for_algo(algo, net="cnn")
    D, m = 3 * N * N, cfg.batch_size
    learner = StackedLearner(cfg, R, D, init_seeds=list(range(R)), n_planes=3)
    rp, streams = _replay(R, D, T=2000), RunStreams(range(R))
    batch, mask = Batch(R, m, D), np.ones(R, np.bool_)

    def stacked():
        rp.sample_into(streams, mask, batch)
        learner.update(batch, mask)

    online = [reference_cnn(learner.net, learner.online[r]) for r in range(R)]
    target = [reference_cnn(learner.net, learner.online[r]) for r in range(R)]
    opts = [torch.optim.Adam(o.parameters(), lr=cfg.lr, eps=cfg.adam_eps) for o in online]
    ar = torch.arange(m)

    def loop():
        rp.sample_into(streams, mask, batch)
        for r in range(R):
            _module_update(cfg, online[r], target[r], opts[r], batch, r, ar)

    def refresh():
        for o, t in zip(online, target):
            t.load_state_dict(o.state_dict())

    # alternating rounds, best of each side: on a shared machine the load changes over
    # seconds, and one long measurement of each side would compare two different loads
    rounds = 5
    best = [0.0, 0.0]
    for _ in range(rounds):
        best[0] = max(best[0], _timed(stacked, seconds / rounds, learner.refresh_target))
        best[1] = max(best[1], _timed(loop, seconds / rounds, refresh))
    return best[0] * R, best[1] * R


def _module_update(cfg, online, target, opt, batch: Batch, r: int, ar: torch.Tensor) -> None:
    """One update of a plain module on run r's rows of ``batch`` (full-vector MSE)."""
    m = batch.size
    with torch.no_grad():
        qt = target(batch.x[r])
        full = qt[:m].clone()
        boot = qt[m:].max(1).values if cfg.target_rule == "q" else qt[m:][ar, batch.a2[r]]
        full[ar, batch.a[r]] = batch.r[r] + cfg.gamma * batch.nd[r] * boot
    opt.zero_grad(set_to_none=True)
    torch.nn.functional.mse_loss(online(batch.x[r, :m]), full).backward()
    torch.nn.utils.clip_grad_value_(online.parameters(), cfg.clip_value)
    opt.step()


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


def cnn_conv_flops(m: int = 32, N: int = 10, C: int = 3, c1: int = 16, c2: int = 32) -> float:
    """Floating-point operations of the convolutions in one update of one run: forward
    passes over 3m samples (target on s and s', online on s), backward over m (the
    second layer's input and kernel gradients, the first layer's kernel gradient)."""
    l1, l2 = N * N * 9 * C * c1, N * N * 9 * c1 * c2  # multiply-adds per sample
    return 2.0 * (3 * m * (l1 + l2) + m * (l1 + 2 * l2))


def print_cnn(algo: str, seconds: float, R: int = 10) -> None:
    stacked, loop = cnn_updates_per_s(algo, R, seconds)
    flops = cnn_conv_flops()
    print(f"  CNN value nets (--net cnn), R={R}, 10x10, C=3, batch 32 (best of 5 alternating "
          f"rounds each):")
    print(f"    loop of {R} nn.Module CNNs + optim.Adam: {loop:10.0f} updates/s")
    print(f"    stacked CNN learner            : {stacked:10.0f} updates/s  "
          f"({stacked / loop:5.2f}x the loop)")
    print(f"    the convolutions alone are {flops / 1e6:.0f} MFLOP per update: "
          f"{stacked * flops / 1e9:.1f} GFLOP/s stacked, {loop * flops / 1e9:.1f} GFLOP/s looped")


class DirectTrainer(Trainer):
    """The trainer with its env step done on the core directly: the reference for the
    vector env's cost (the results are the same, bit for bit)."""

    def _env_step(self) -> EnvStep:
        core, R, k = self.env.core, self.R, self.k
        res = core.step(self.act)
        if not hasattr(self, "_next"):
            self._next = np.empty_like(self._obs)
        core.observe(self._next)
        term = res.terminated
        return EnvStep(next_obs=self._next, rewards=res.rewards.astype(np.float32),
                       team_reward=team_reward(res.rewards, self.alive), died=res.died,
                       alive=core.alive.copy(), final=res.died | term[:, None],
                       terminated=term, done=term | res.truncated,
                       contained=core.contained.copy())


def adapter_cost(algo: str, k: int, steps: int = 400, rounds: int = 5) -> tuple[float, float]:
    """(through the vector env, direct) best seconds for ``steps`` training steps of 10
    stacked runs after a warm-up of 300 steps, the two alternating."""
    fire = FireConfig(n_bulldozers=k)
    lcfg = LearnerConfig.for_algo(algo)
    best = [math.inf, math.inf]
    for _ in range(rounds):
        for i, cls in enumerate((Trainer, DirectTrainer)):
            tr = cls(fire, lcfg, list(range(10)), episodes=10**6, demos=None)
            for _ in range(300):
                tr.step()
            t0 = time.perf_counter()
            for _ in range(steps):
                tr.step()
            best[i] = min(best[i], time.perf_counter() - t0)
    return best[0], best[1]


def print_adapter(algo: str) -> None:
    for k in (1, 2):
        via, direct = adapter_cost(algo, k)
        print(f"  vector env vs direct core, 10 runs, k={k}: {via / 400 * 1e6:6.0f} vs "
              f"{direct / 400 * 1e6:6.0f} us per training step: "
              f"{(via - direct) / direct * 100:+5.1f} % of the training time")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algo", default="dueling-sarsa")
    ap.add_argument("--seconds", type=float, default=3.0, help="time per measurement")
    ap.add_argument("--runs", default="1,10,40,240", help="stack sizes R")
    ap.add_argument("--from-run", default=None, help="an ffire train folder (mean episode length)")
    ap.add_argument("--only-cnn", action="store_true", help="measure the CNN value nets only")
    ap.add_argument("--only-adapter", action="store_true",
                    help="measure the vector env's cost in training only")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"train_speed: algo {args.algo}, 10x10 (300 inputs), batch 32, 1 torch thread, "
          f"{args.seconds:.0f} s per measurement")
    if args.only_cnn:
        print_cnn(args.algo, args.seconds)
        return
    if args.only_adapter:
        print_adapter(args.algo)
        return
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
    print_cnn(args.algo, args.seconds)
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
    print_adapter(args.algo)


if __name__ == "__main__":
    main()
