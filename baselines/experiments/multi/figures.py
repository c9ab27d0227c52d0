"""The benchmark report's figures (matplotlib, Agg): return against k, and learning curves
against env steps, one PNG per scenario each."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from baselines.experiments.multi.cells import LEARNERS
from baselines.experiments.plotting import pyplot
from baselines.experiments.statistics import seed_stats


def _palette(results: list[dict]) -> dict[str, tuple]:
    """A colour per learner of ``results``, the same in every panel and figure of a page,
    none shared while there are at most 20 (matplotlib's tab10, then tab20's light ones)."""
    from matplotlib import colormaps

    names = [n for n in LEARNERS if any(r["learner"] == n for r in results)]
    colors = list(colormaps["tab10"].colors) + list(colormaps["tab20"].colors[1::2])
    return {n: colors[i % len(colors)] for i, n in enumerate(names)}


def _save(fig, path: Path, plt) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def return_vs_k(results: list[dict], scenario: str, path: Path) -> None:
    """One panel per N: each learner's mean return (95 % CI over seeds) against k."""
    plt = pyplot()
    rs = [r for r in results if r["scenario"] == scenario]
    color = _palette(results)
    sizes = sorted({r["grid_size"] for r in rs})
    fig, axes = plt.subplots(1, len(sizes), figsize=(5 * len(sizes), 4), squeeze=False)
    for ax, n in zip(axes[0], sizes):
        for name, learner in LEARNERS.items():
            cells = sorted((r for r in rs if r["grid_size"] == n and r["learner"] == name),
                           key=lambda r: r["n_bulldozers"])
            if not cells:
                continue
            st = [seed_stats(r["final_mean"]) for r in cells]
            mu = np.array([s["mean"] for s in st])
            half = np.nan_to_num(np.array([s["ci_high"] - s["mean"] for s in st]))
            ks = [r["n_bulldozers"] for r in cells]
            style = "--" if learner.kind == "heuristic" else "-"
            ax.errorbar(ks, mu, yerr=half, ls=style, marker="o", capsize=3, label=learner.label,
                        color=color[name])
        ax.set_title(f"{scenario}, {n}×{n}")
        ax.set_xlabel("bulldozers k")
        ax.set_xticks(sorted({r["n_bulldozers"] for r in rs}))
        ax.set_ylabel("return")
        ax.grid(alpha=0.3)
    # the panel with the most learners names them all: the colours are the same in every panel
    fullest = max(axes[0], key=lambda ax: len(ax.get_legend_handles_labels()[1]))
    fullest.legend(fontsize=7, loc="best")
    _save(fig, path, plt)


CURVE_GRID = 100  # env-step points a panel's curves are read at


def curve_band(steps: list[list[int]], returns: list[list[float]]):
    """The seeds' learning curves (each block's return at its env steps) read on one grid
    of env steps, from the latest first point to the earliest last one (where every seed
    has a point), linear between points: (env steps, mean over seeds, 95 % Student-t
    interval low, high). With one seed the interval is NaN."""
    lo, hi = max(s[0] for s in steps), min(s[-1] for s in steps)
    x = np.linspace(lo, hi, CURVE_GRID) if hi > lo else np.array([float(lo)])
    ys = np.array([np.interp(x, s, r) for s, r in zip(steps, returns)])
    st = [seed_stats(ys[:, i]) for i in range(len(x))]
    return (x, np.array([t["mean"] for t in st]), np.array([t["ci_low"] for t in st]),
            np.array([t["ci_high"] for t in st]))


def learning_curves(results: list[dict], scenario: str, path: Path) -> None:
    """One panel per (N, k) with learners: each learner's return per block of training
    episodes against env steps (:func:`curve_band`: the mean over seeds with its 95 %
    band), the team heuristic's mean as a dashed line."""
    plt = pyplot()
    rs = [r for r in results if r["scenario"] == scenario]
    color = _palette(results)
    panels = sorted({(r["grid_size"], r["n_bulldozers"]) for r in rs
                     if r["learner_kind"] != "heuristic"})
    if not panels:
        return
    cols = min(3, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 3.6 * rows), squeeze=False)
    for ax, (n, k) in zip(axes.flat, panels):
        for r in rs:
            if (r["grid_size"], r["n_bulldozers"]) != (n, k) or r["learner_kind"] == "heuristic":
                continue
            x, y, low, high = curve_band(r["curve_steps"], r["curve_return"])
            ax.plot(x, y, lw=1.2, label=LEARNERS[r["learner"]].label, color=color[r["learner"]])
            ax.fill_between(x, low, high, color=color[r["learner"]], alpha=0.15, lw=0)
        team = [r for r in rs if (r["grid_size"], r["n_bulldozers"], r["learner"]) == (n, k, "team")]
        if team:
            ax.axhline(np.mean(team[0]["final_mean"]), color="k", ls="--", lw=1, label="team heuristic")
        ax.set_title(f"{scenario}, {n}×{n}, k = {k}")
        ax.set_xlabel("env steps per seed")
        ax.locator_params(axis="x", nbins=5)  # six-digit step counts overlap at the default
        ax.set_ylabel("return")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    _save(fig, path, plt)
