"""The benchmark's verdicts: a learner against a heuristic of its cell, the edition's
goals read off them, and whether a learner was still improving when its budget ran out
(docs/baselines.md, the benchmark's protocol).

Every comparison is on the test fires (each seed's final policy, greedy, on the cell's
200 fires of ``Stream.EVAL``), the fires a heuristic's return is measured on: the
difference of the means over seeds with its 95 % Welch interval
(:func:`baselines.experiments.statistics.welch_difference`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from baselines.experiments.statistics import seed_stats, welch_difference

PAPER_GAP = 0.05
"""The paper-fire goal: the best learner's greedy return within this fraction of the team
heuristic's, in every cell."""


def known(values) -> list[float]:
    """The per-seed values that were measured (a seed without one is left out)."""
    return [x for x in values if x is not None]


def verdict(diff: dict) -> str:
    """beats when the 95 % interval of the difference lies above zero, loses when below,
    ties otherwise; "–" without an interval (one seed)."""
    if math.isnan(diff["ci_low"]):
        return "–"
    return "beats" if diff["ci_low"] > 0 else "loses" if diff["ci_high"] < 0 else "ties"


@dataclass(frozen=True)
class Comparison:
    """A learned cell against a heuristic of the same (scenario, N, k)."""

    learned: dict
    reference: dict
    test: dict   # welch_difference of greedy returns on the test fires: the verdict's
    train: dict  # the same of the training returns (they carry ε and the training fires)

    @property
    def verdict(self) -> str:
        return verdict(self.test)

    @property
    def gap(self) -> float:
        """The reference's greedy return above the learner's, as a fraction of its size."""
        ref = float(np.mean(known(self.reference["eval_return"])))
        return (ref - float(np.mean(known(self.learned["eval_return"])))) / abs(ref)


def compare(learned: dict, reference: dict) -> Comparison:
    return Comparison(learned, reference,
                      welch_difference(known(learned["eval_return"]), known(reference["eval_return"])),
                      welch_difference(learned["final_mean"], reference["final_mean"]))


def _cells(results: list[dict]) -> dict[tuple, dict[str, dict]]:
    out: dict[tuple, dict[str, dict]] = {}
    for r in results:
        out.setdefault((r["scenario"], r["grid_size"], r["n_bulldozers"]), {})[r["learner"]] = r
    return dict(sorted(out.items()))


def _learned(cell: dict[str, dict]) -> list[dict]:
    return [r for r in cell.values() if r["learner_kind"] != "heuristic" and known(r["eval_return"])]


def best_against(results: list[dict], reference: str = "team") -> list[Comparison]:
    """Per cell with ``reference`` and a learner: its best learner (highest mean greedy
    return) against the reference."""
    out = []
    for cell in _cells(results).values():
        learned = _learned(cell)
        if reference in cell and learned:
            best = max(learned, key=lambda r: float(np.mean(known(r["eval_return"]))))
            out.append(compare(best, cell[reference]))
    return out


def every_against(results: list[dict], reference: str, scenario: str,
                  n_bulldozers: int) -> list[Comparison]:
    """Every learner of ``scenario``'s cells at ``n_bulldozers`` against ``reference``."""
    return [compare(r, cell[reference]) for (s, _, k), cell in _cells(results).items()
            if (s, k) == (scenario, n_bulldozers) and reference in cell for r in _learned(cell)]


@dataclass(frozen=True)
class Goal:
    """One of the edition's goals: what it asks, whether the cells that ran meet it, and
    the comparisons it was read from."""

    text: str
    met: bool | None  # None: no cell it speaks of has run
    comparisons: list[Comparison]
    some: bool  # "in at least one cell": once met it stays met as more cells run

    def status(self, complete: bool) -> str:
        """Met or missed once every cell of the edition has run (``complete``), else
        whether it is met so far."""
        if self.met is None:
            return "not yet run"
        if complete or (self.met and self.some):
            return "met" if self.met else "missed"
        return "met so far" if self.met else "not met so far"


def goals(results: list[dict]) -> list[Goal]:
    best = best_against(results)
    wind = [c for c in best if c.learned["scenario"] == "wildland-wind"]
    clockwise = every_against(results, "clockwise", "wildland-wind", 4)
    paper = [c for c in best if c.learned["scenario"] == "paper"]
    return [
        Goal("A learned team beats the team heuristic in at least one wildland-wind cell",
             any(c.verdict == "beats" for c in wind) if wind else None, wind, some=True),
        Goal("Every learner beats k clockwise agents on wildland-wind at k = 4",
             all(c.verdict == "beats" for c in clockwise) if clockwise else None, clockwise,
             some=False),
        Goal(f"On the paper's fire the best learner is within {PAPER_GAP:.0%} of the team "
             "heuristic in every cell",
             all(c.gap <= PAPER_GAP for c in paper) if paper else None, paper, some=False),
    ]


TREND_WINDOW = 0.2
"""The share of a seed's env steps in each of the two windows :func:`trend` compares."""


def trend(result: dict) -> dict | None:
    """Per seed, the mean of its learning curve's blocks (training returns) that end in the
    last :data:`TREND_WINDOW` of its env steps minus the mean of those in the window
    before; over seeds their mean with its 95 % Student-t interval
    (:func:`~baselines.experiments.statistics.seed_stats`). None when no seed has a block
    in both windows."""
    changes = []
    for steps, returns in zip(result["curve_steps"], result["curve_return"]):
        steps, returns = np.asarray(steps, np.float64), np.asarray(returns, np.float64)
        end = steps[-1]
        last = returns[steps > (1 - TREND_WINDOW) * end]
        before = returns[(steps > (1 - 2 * TREND_WINDOW) * end) & (steps <= (1 - TREND_WINDOW) * end)]
        if len(last) and len(before):
            changes.append(float(last.mean() - before.mean()))
    return seed_stats(changes) if changes else None


def trend_reading(stats: dict | None) -> str:
    """still rising (the interval above zero), falling (below) or level (around zero)."""
    if stats is None:
        return "–"
    return {"beats": "still rising", "loses": "falling", "ties": "level", "–": "–"}[verdict(stats)]
