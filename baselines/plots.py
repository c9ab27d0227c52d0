"""Learning curves of ``ffire train`` runs (matplotlib, Agg backend).

    python -m baselines.plots runs/ds_1000_10 --out docs/figures/ds_1000_10.png \\
        [--baseline 1130.2] [--paper 1745]

The curve is the return per episode, smoothed per seed with a moving average over
``smooth`` (100) episodes, then averaged over seeds, with a ±1 sd band over seeds; the
clockwise baseline is a horizontal line.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

BASELINE_10 = 1130.2  # SPEC §2: the authors' 100,000 logged baseline episodes, 10x10
BASELINE_14 = 1151.4


def read_returns(run_dir) -> tuple[list[int], np.ndarray]:
    """(seeds, returns (n_seeds, n_episodes)) from ``run_dir/episodes.csv``.

    Seeds with fewer episodes than the others are cut to the common length.
    """
    path = Path(run_dir)
    if path.is_dir():
        path = path / "episodes.csv"
    per: dict[int, dict[int, float]] = {}
    with open(path) as f:
        for row in csv.DictReader(f):
            per.setdefault(int(row["seed"]), {})[int(row["episode"])] = float(row["return"])
    seeds = sorted(per)
    n = min(len(per[s]) for s in seeds)
    out = np.array([[per[s][e] for e in range(n)] for s in seeds], dtype=np.float64)
    return seeds, out


def moving_average(x: np.ndarray, k: int) -> np.ndarray:
    """Trailing mean over the last k episodes along the last axis (shorter at the start)."""
    c = np.cumsum(np.concatenate([np.zeros(x.shape[:-1] + (1,)), x], axis=-1), axis=-1)
    n = x.shape[-1]
    i = np.arange(1, n + 1)
    lo = np.maximum(i - k, 0)
    return (c[..., i] - c[..., lo]) / (i - lo)


def last_k_stats(returns: np.ndarray, k: int = 2500) -> dict:
    """The paper's table numbers: mean of the last k episodes per seed, then over seeds."""
    per_seed = returns[:, -k:].mean(axis=1)
    n = len(per_seed)
    sd = float(per_seed.std(ddof=1)) if n > 1 else 0.0
    return dict(k=int(min(k, returns.shape[1])), per_seed=per_seed.tolist(),
                mean=float(per_seed.mean()), sd_over_seeds=sd,
                ci95_halfwidth=float(1.96 * sd / np.sqrt(n)) if n > 1 else 0.0,
                best=float(per_seed.max()), worst=float(per_seed.min()))


def plot_learning_curve(run_dir, out, *, smooth: int = 100, baseline: float | None = BASELINE_10,
                        paper: float | None = None, title: str | None = None) -> Path:
    """Mean ± sd over seeds of the smoothed return per episode -> PNG ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seeds, ret = read_returns(run_dir)
    sm = moving_average(ret, smooth)
    mean, sd = sm.mean(axis=0), sm.std(axis=0, ddof=1) if len(seeds) > 1 else np.zeros(sm.shape[1])
    ep = np.arange(1, ret.shape[1] + 1)
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    ax.plot(ep, mean, color="C0", lw=1.4, label=f"mean over {len(seeds)} seeds")
    ax.fill_between(ep, mean - sd, mean + sd, color="C0", alpha=0.25, lw=0, label="±1 sd over seeds")
    if baseline is not None:
        ax.axhline(baseline, color="k", ls="--", lw=1, label=f"clockwise baseline ({baseline:.0f})")
    if paper is not None:
        ax.axhline(paper, color="C3", ls=":", lw=1.2, label=f"paper, last 2500 ({paper:.0f})")
    ax.set_xlabel("episode")
    ax.set_ylabel(f"return (moving average over {smooth} episodes)")
    ax.set_title(title or str(run_dir))
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="plot an ffire train run's learning curve")
    ap.add_argument("run_dir")
    ap.add_argument("--out", required=True)
    ap.add_argument("--smooth", type=int, default=100)
    ap.add_argument("--baseline", type=float, default=BASELINE_10)
    ap.add_argument("--paper", type=float, default=None)
    ap.add_argument("--title", default=None)
    ap.add_argument("--last", type=int, default=2500, help="also print the last-k statistics")
    args = ap.parse_args(argv)
    out = plot_learning_curve(args.run_dir, args.out, smooth=args.smooth, baseline=args.baseline,
                              paper=args.paper, title=args.title)
    _, ret = read_returns(args.run_dir)
    s = last_k_stats(ret, args.last)
    print(f"{out}: last {s['k']} episodes: mean {s['mean']:.1f}, sd over seeds "
          f"{s['sd_over_seeds']:.1f} (95% CI ±{s['ci95_halfwidth']:.1f}), best seed "
          f"{s['best']:.1f}, worst {s['worst']:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
