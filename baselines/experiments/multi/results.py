"""A benchmark cell's compact result from its episodes: per-seed returns of the last
training episodes, learning curves against env steps, and the outcomes of greedy play.

Shared by every kind of learner, so that each column of ``docs/multi_bulldozer.md``
means the same for a heuristic, a value learner and a library's (BenchMARL, SB3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from baselines.agents.rollout import EpisodeLog

CURVE_POINTS = 100  # points per seed in a stored learning curve


def training_summary(returns: np.ndarray, lengths: np.ndarray, last_fraction: float) -> dict:
    """One seed's training episodes (in order): the mean return of the last
    ``last_fraction`` of them, and its curve of (env steps so far, mean return of a block
    of episodes), at most :data:`CURVE_POINTS` blocks."""
    returns, lengths = np.asarray(returns, np.float64), np.asarray(lengths, np.int64)
    n = len(returns)
    if n == 0:
        raise ValueError("a seed without training episodes")
    last = max(1, int(round(n * last_fraction)))
    block = max(1, math.ceil(n / CURVE_POINTS))
    steps = np.cumsum(lengths)
    ends = list(range(block, n, block)) + [n]
    starts = [0] + ends[:-1]
    return dict(final_mean=float(returns[-last:].mean()), episodes=int(n), last=int(last),
                env_steps=int(steps[-1]),
                curve_steps=[int(steps[e - 1]) for e in ends],
                curve_return=[round(float(returns[s:e].mean()), 2) for s, e in zip(starts, ends)])


def greedy_summary(log: EpisodeLog) -> dict:
    """One seed's greedy episodes: the outcome columns of the report."""
    s, o = log.summary(), log.outcomes()
    return dict(eval_return=s["mean_return"], containment_rate=s["containment_rate"],
                death_rate=s["death_rate"], steps_to_containment=o["mean_steps_to_containment"],
                undamaged_fraction=o["forest_saved"], eval_episodes=s["episodes"])


OLD_KEYS = {"forest_saved": "undamaged_fraction"}
"""The keys of cell results written before, and their names now."""


def read_cell_result(d: dict) -> dict:
    """A cell's compact result as this version names its keys (a result written before
    a rename reads the same)."""
    return {OLD_KEYS.get(k, k): v for k, v in d.items()}


def seed_rows(training: list[dict], greedy: list[dict]) -> dict:
    """Per-seed lists of every field of :func:`training_summary` and :func:`greedy_summary`
    (NaN as None: JSON has none)."""
    out: dict[str, list] = {}
    for part in (training, greedy):
        for row in part:
            for k, v in row.items():
                out.setdefault(k, []).append(None if isinstance(v, float) and math.isnan(v) else v)
    return out


@dataclass
class SeedResult:
    """One seed of a cell: its :func:`training_summary` and :func:`greedy_summary`, the
    wall time it took, and the identity of the cell it belongs to. A BenchMARL cell keeps
    each finished seed as ``settings/<cell>/seed_<s>.json`` (:meth:`to_dict`)."""

    training: dict
    greedy: dict
    wall_s: float = 0.0
    identity: dict | None = None

    def to_dict(self) -> dict:
        return dict(identity=self.identity, training=self.training, greedy=self.greedy,
                    wall_s=self.wall_s)

    @classmethod
    def from_dict(cls, d: dict) -> "SeedResult":
        return cls(d["training"], read_cell_result(d["greedy"]), float(d["wall_s"]),
                   d.get("identity"))


@dataclass
class CellRun:
    """What running a cell gave: each seed's result, and the time the cell took in
    earlier invocations (a resumed cell)."""

    seeds: list[SeedResult] = field(default_factory=list)
    earlier_s: float = 0.0

    def best_seed(self) -> int:
        """The seed whose greedy episodes returned most (the one the GIF shows)."""
        return int(np.argmax([s.greedy["eval_return"] for s in self.seeds]))

    def rows(self) -> dict:
        """The per-seed lists of the cell's result (:func:`seed_rows`)."""
        return seed_rows([s.training for s in self.seeds], [s.greedy for s in self.seeds])
