"""Ablations of benchmark cells: one table of variants that each change a few options.

An ablation folder holds one compact benchmark folder per variant (``benchmark.json``
and ``results/``, as ``ffire benchmark --out DIR --set KEY=VALUE`` leaves them); the
variant is the ``--set`` options its spec records (none: the control). :func:`table`
puts every variant's cells in one table, with the peak of each seed's smoothed
learning curve beside its final return, so that a curve that rises and then falls shows
as a peak above the final return. ``ffire report DIR --suite ablations --page P``
writes it into page P's generated block ``ablations: DIR's name``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from baselines.experiments.multi.benchmark import BENCHMARK_FILE
from baselines.experiments.multi.cells import LEARNERS
from baselines.experiments.multi.report import format_ci, format_number, load_cells, mean_of_known

SMOOTHING = 10  # curve points (blocks of episodes) in the moving average the peak is of


def variants(root: Path) -> list[tuple[str, list[dict]]]:
    """(the options that make each variant, its cells) for every variant folder of
    ``root``: the ``--set`` options not shared by every variant (those every run had are
    the setting, not the ablation), the control (none left) first, then by options."""
    root = Path(root)
    folders = sorted(p.parent for p in root.glob(f"*/{BENCHMARK_FILE}"))
    if not folders:
        raise ValueError(f"no variant folders (each with a {BENCHMARK_FILE}) in {root}")
    options = []
    for folder in folders:
        spec = json.loads((folder / BENCHMARK_FILE).read_text())
        options.append({k: json.dumps(v) for part in ("fire", "learner")
                        for k, v in spec["options"][part].items()})
    shared = set.intersection(*(set(o.items()) for o in options))
    out = []
    for folder, opts in zip(folders, options):
        changed = sorted(set(opts.items()) - shared)
        label = ", ".join(f"`{k}={v}`" for k, v in changed) or "none (control)"
        out.append((label, load_cells(folder)[0]))
    return sorted(out, key=lambda v: (v[0] != "none (control)", v[0]))


def peak(curves) -> float:
    """The mean over seeds of each seed's highest :data:`SMOOTHING`-point moving average."""
    kernel = np.ones(SMOOTHING) / SMOOTHING
    peaks = [np.convolve(c, kernel, "valid").max() if len(c) >= SMOOTHING else max(c)
             for c in curves]
    return float(np.mean(peaks))


def table(root: Path) -> list[str]:
    """The ablation table of ``root`` (module docstring), as markdown lines."""
    lines = ["| options changed | cell | return [95 % CI] | peak of the curve | greedy return "
             "| deaths | contained | minutes |", "|---|---|---|---|---|---|---|---|"]
    for label, cells in variants(root):
        for r in cells:
            cell = (f"{r['scenario']} {r['grid_size']}×{r['grid_size']}, k = "
                    f"{r['n_bulldozers']}, {LEARNERS[r['learner']].label}")
            lines.append(f"| {label} | {cell} | {format_ci(r['final_mean'])} "
                         f"| {peak(r['curve_return']):.0f} "
                         f"| {format_number(mean_of_known(r['eval_return']), '{:.0f}')} "
                         f"| {format_number(mean_of_known(r['death_rate']), '{:.0%}')} "
                         f"| {format_number(mean_of_known(r['containment_rate']), '{:.0%}')} "
                         f"| {r['wall_s'] / 60:.1f} |")
    seeds = sorted({len(r["final_mean"]) for _, cells in variants(root) for r in cells})
    return lines + ["", f"Seeds per row: {', '.join(map(str, seeds))}; the benchmark's protocol "
                    f"otherwise. Written by `ffire report {root.as_posix()} --suite ablations "
                    "--page PAGE`."]
