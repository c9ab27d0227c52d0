"""The figures: the paper's Fig. 4 from compact results, and the learning curve of one
``ffire train`` run (matplotlib, Agg backend).

The learning curve is the return per episode, smoothed per seed with a moving average
over ``smooth`` (100) episodes, then averaged over seeds, with a ±1 sd band over seeds;
the clockwise baseline is a horizontal line.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from baselines.experiments.paper.published import BASELINE, LABELS
from baselines.experiments.plotting import pyplot
from baselines.experiments.summaries import read_returns


def _grid_size(run_dir) -> int | None:
    path = Path(run_dir) / "config.json"
    try:
        return int(json.loads(path.read_text())["fire_config"]["grid_size"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def fig4(results: dict, path: Path, smooth: int = 2, authors: dict | None = None) -> None:
    """Fig. 4: 2 rows (grid sizes) x 3 columns (demonstrations), mean ± sd over seeds;
    with ``authors`` (their logged runs in compact form), theirs dashed beside ours."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(15, 8), sharex=True)
    for i, n in enumerate((10, 14)):
        base = results.get(f"baseline_N{n}")
        for j, demos in enumerate((0, 100, 1000)):
            ax = axes[i, j]
            for c, (algo, label) in enumerate(LABELS.items()):
                name = f"N{n}_d{demos}_{algo}"
                for r, style, who in ((results.get(name), "-", label),
                                      ((authors or {}).get(name), "--", f"{label}, authors")):
                    if r is not None:
                        _curve(ax, r, smooth, color=f"C{c}", ls=style, label=who,
                               band=0.2 if style == "-" else 0.08)
            if base:
                ax.axhline(np.mean(base["final_mean"]), color="k", ls="--", lw=1, label="Baseline")
            ax.set_title(f"{n}×{n}, {demos} demonstration episodes")
            ax.set_ylim(-1200, 2000)
            ax.grid(alpha=0.3)
            if i == 1:
                ax.set_xlabel("episode")
            if j == 0:
                ax.set_ylabel("return")
    legend = {}  # label -> handle, over every panel (a panel may lack some learners)
    for ax in axes.flat:
        for h, label in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(label, h)
    if legend:
        fig.legend(list(legend.values()), list(legend), loc="lower center", ncol=5)
    fig.tight_layout(rect=(0, 0.05 if authors is None else 0.09, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _curve(ax, r: dict, smooth: int, *, color: str, ls: str, label: str, band: float) -> None:
    """One setting's mean ± sd over runs of its block means, smoothed over ``smooth``
    blocks (as the paper smoothed episodes)."""
    c = np.asarray(r["curve"], dtype=np.float64)  # (runs, blocks) block means
    if smooth > 1:
        k = np.ones(smooth) / smooth
        c = np.stack([np.convolve(row, k, mode="valid") for row in c])
    x = (np.arange(c.shape[1]) + smooth / 2) * r["curve_block"]
    mu, sd = c.mean(0), c.std(0)
    ax.plot(x, mu, color=color, ls=ls, label=label, lw=1.2 if ls == "-" else 0.9)
    ax.fill_between(x, mu - sd, mu + sd, color=color, alpha=band, lw=0)


def moving_average(x: np.ndarray, k: int) -> np.ndarray:
    """Trailing mean over the last k episodes along the last axis (shorter at the start)."""
    c = np.cumsum(np.concatenate([np.zeros(x.shape[:-1] + (1,)), x], axis=-1), axis=-1)
    n = x.shape[-1]
    i = np.arange(1, n + 1)
    lo = np.maximum(i - k, 0)
    return (c[..., i] - c[..., lo]) / (i - lo)


def plot_learning_curve(run_dir, out, *, smooth: int = 100, baseline: float | None = None,
                        published: float | None = None, title: str | None = None) -> Path:
    """Mean ± sd over seeds of the smoothed return per episode -> PNG ``out``; the
    baseline line is the paper's for the run's grid size unless ``baseline`` is given."""
    plt = pyplot()
    if baseline is None:
        baseline = BASELINE.get(_grid_size(run_dir))
    seeds, ret = read_returns(run_dir)
    sm = moving_average(ret, smooth)
    mean, sd = sm.mean(axis=0), sm.std(axis=0, ddof=1) if len(seeds) > 1 else np.zeros(sm.shape[1])
    ep = np.arange(1, ret.shape[1] + 1)
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    ax.plot(ep, mean, color="C0", lw=1.4, label=f"mean over {len(seeds)} seeds")
    ax.fill_between(ep, mean - sd, mean + sd, color="C0", alpha=0.25, lw=0, label="±1 sd over seeds")
    if baseline is not None:
        ax.axhline(baseline, color="k", ls="--", lw=1, label=f"clockwise baseline ({baseline:.0f})")
    if published is not None:
        ax.axhline(published, color="C3", ls=":", lw=1.2,
                   label=f"paper, last 2500 ({published:.0f})")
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
