"""Two grids of the paper's settings side by side (``ffire report DIR --compare OTHER
--page FILE``): per setting each grid's mean (sd) [95 % CI] over seeds, the paper's mean
and whether it lies inside each interval, then the counts. Each grid is named by the
options of :data:`~baselines.experiments.paper.report.TEXT_VS_IMPLEMENTATION` on which the
two differ, so the table says what the comparison varies.
"""

from __future__ import annotations

from baselines.experiments.paper import published
from baselines.experiments.paper.authors import setting_name
from baselines.experiments.paper.report import TEXT_VS_IMPLEMENTATION, paper_inside, values_used
from baselines.experiments.statistics import seed_stats


def block_name(grid: str, other: str) -> str:
    """The generated block of a comparison, named by the two folders as given."""
    return f"comparison: {grid} vs {other}"


def differing_options(grid: dict, other: dict) -> tuple[str, str]:
    """Each grid's values of the options on which the two grids' learners differ."""
    mine, theirs = [], []
    for section, key, _, _ in TEXT_VS_IMPLEMENTATION:
        a, b = (values_used([r for r in g.values() if r["kind"] == "learner"], section, key)
                for g in (grid, other))
        if a != b:
            mine.append(f"`{key}={'|'.join(a)}`")
            theirs.append(f"`{key}={'|'.join(b)}`")
    if not mine:
        raise ValueError("the two grids' learners ran the same options: nothing to compare")
    return ", ".join(mine), ", ".join(theirs)


def _cell(r: dict | None, paper: float) -> tuple[str, str]:
    """(mean (sd) [CI], whether the paper's mean lies inside) of one setting's result."""
    if r is None:
        return "not run", "–"
    s = seed_stats(r["final_mean"])
    where = ("yes" if paper_inside(s, paper)
             else "no, below" if s["ci_high"] < paper else "no, above")
    return f"{s['mean']:.0f} ({s['sd']:.0f}) [{s['ci_low']:.0f}, {s['ci_high']:.0f}]", where


def comparison_lines(grid: dict, other: dict) -> list[str]:
    """The comparison of two grids' results (``load_results`` of each), every setting of
    the paper's tables that either grid ran."""
    label, other_label = differing_options(grid, other)
    rows = [f"| setting | {label} | {other_label} | paper | paper inside: left / right |",
            "|---|---|---|---|---|"]
    inside = {0: [], 1: []}
    for n, d, a in published.settings():
        name, paper = setting_name(n, d, a), published.MEANS[(n, d)][a]
        if name not in grid and name not in other:
            continue
        (first, in_first), (second, in_second) = _cell(grid.get(name), paper), _cell(other.get(name), paper)
        for side, where in enumerate((in_first, in_second)):
            if where != "–":
                inside[side].append(where == "yes")
        rows.append(f"| {n}×{n}, {d} demos, {published.LABELS[a]} | {first} | {second} | {paper} "
                    f"| {in_first} / {in_second} |")
    counts = (f"The paper's mean inside the 95 % interval: {sum(inside[0])} of {len(inside[0])} "
              f"settings with {label}, {sum(inside[1])} of {len(inside[1])} with {other_label}.")
    return [*rows, "", counts]
