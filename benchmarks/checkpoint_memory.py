"""Memory of a checkpoint: what saving and resuming cost on top of the live replay.

Prints, never asserts. With demonstrations the replay is unbounded (docs/baselines.md):
a 14x14 run of the grid ends holding ~1.3 M transitions per seed, ~2.5 GB for its 10
seeds, so every extra copy a checkpoint makes counts. This fills the replay of 10 stacked 14x14 runs with
``--transitions`` random transitions each, then measures, as multiples of the replay's
own bytes (the reference, in the same process):

* the resident memory that ``save_checkpoint`` adds at its peak;
* the resident memory held after resuming from that checkpoint the way a training
  worker does (load, check, restore into a fresh trainer), over the trainer's own.

    python benchmarks/checkpoint_memory.py [--transitions 300000] [--dir /tmp]

Linux only (reads /proc/self/status; resets the peak through /proc/self/clear_refs).
"""

from __future__ import annotations

import argparse
import gc
import tempfile
from pathlib import Path

import numpy as np

from baselines.learning.config import LearnerConfig
from baselines.learning.trainer import Trainer
from baselines.runs.checkpoint import (CHECKPOINT_FORMAT, CHECKPOINT_VERSION, load_checkpoint,
                                       save_checkpoint)
from ffire_marl.config import FireConfig

SEEDS = list(range(10))


def rss_and_peak_mb() -> tuple[float, float]:
    fields = dict(line.split(":", 1) for line in Path("/proc/self/status").read_text().splitlines())
    return int(fields["VmRSS"].split()[0]) / 1024, int(fields["VmHWM"].split()[0]) / 1024


def reset_peak() -> None:
    Path("/proc/self/clear_refs").write_text("5")  # VmHWM := VmRSS


def filled_trainer(fire: FireConfig, lcfg: LearnerConfig, n: int) -> Trainer:
    """A trainer whose runs each hold ``n`` random transitions, unbounded as with demos."""
    tr = Trainer(fire, lcfg, SEEDS, episodes=10)
    rp = tr.replay
    rp.unbounded[:] = True
    rp._grow(n)
    rng = np.random.default_rng(0)
    for r in range(len(SEEDS)):  # written, so that the pages are resident
        rp.s[r, :n] = rng.integers(0, 256, (n, rp.n_bytes), dtype=np.uint8)
        rp.s2[r, :n] = rng.integers(0, 256, (n, rp.n_bytes), dtype=np.uint8)
        rp.a[r, :n] = rng.integers(0, 4, n)
        rp.a2[r, :n] = rng.integers(0, 4, n)
        rp.r[r, :n] = rng.normal(size=n)
        rp.done[r, :n] = rng.random(n) < 0.01
    rp.count[:] = n
    return tr


def replay_mb(tr: Trainer) -> float:
    rp = tr.replay
    return sum(getattr(rp, k)[:, :int(rp.count.max())].nbytes for k in rp._KEYS) / 2**20


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--transitions", type=int, default=300_000, help="per run (default 300000)")
    ap.add_argument("--dir", default=None, help="where the checkpoint is written (default: a temp dir)")
    args = ap.parse_args()
    fire, lcfg = FireConfig(grid_size=14), LearnerConfig.for_algo("dueling-sarsa")
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        path = Path(tmp) / "checkpoint.pt"
        tr = filled_trainer(fire, lcfg, args.transitions)
        ref = replay_mb(tr)
        gc.collect()
        before, _ = rss_and_peak_mb()
        reset_peak()
        save_checkpoint(path, dict(format=CHECKPOINT_FORMAT, format_version=CHECKPOINT_VERSION,
                                   trainer=tr.state_dict()))
        _, peak = rss_and_peak_mb()
        print(f"replay of 10 runs x {args.transitions:,} transitions on 14x14: {ref:,.0f} MB; "
              f"checkpoint file {path.stat().st_size / 2**20:,.0f} MB")
        print(f"save_checkpoint adds at its peak   {peak - before:8,.0f} MB = "
              f"{(peak - before) / ref:.2f} x the replay")
        del tr
        gc.collect()
        empty, _ = rss_and_peak_mb()
        fresh = Trainer(fire, lcfg, SEEDS, episodes=10)
        base, _ = rss_and_peak_mb()
        state = load_checkpoint(path)
        fresh.load_state_dict(state["trainer"])
        held_with_state, _ = rss_and_peak_mb()
        del state  # what the training worker does once it has restored its trainer
        gc.collect()
        held, _ = rss_and_peak_mb()
        print(f"resumed trainer holds (state kept) {held_with_state - base:8,.0f} MB = "
              f"{(held_with_state - base) / ref:.2f} x the replay")
        print(f"resumed trainer holds (state freed){held - base:8,.0f} MB = "
              f"{(held - base) / ref:.2f} x the replay   (empty process {empty:,.0f} MB)")


if __name__ == "__main__":
    main()
