"""Episodes of training runs, for both suites: the one reader of a run's
``episodes.csv`` (:func:`read_episodes`, by column name), and the compact results of a
paper setting: per-seed means of the last episodes, rates, and downsampled learning
curves (what ``ffire report`` reads, committed in ``docs/results``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from baselines.runs.folder import EPISODE_COLUMNS, EPISODES_CSV

CURVE_POINTS = 200  # points per seed in the stored learning curves


def summarize_episodes(seeds: np.ndarray, episode: np.ndarray, returns: np.ndarray,
                       died: np.ndarray, contained: np.ndarray, episodes: int,
                       last: int = 2500) -> dict:
    """Per-seed means of the last ``last`` episodes and downsampled curves.

    Also the statistics the paper's tables print beside the mean (their "Std. Dev." and
    "Best Reward", which fit the baseline only this way): the mean over seeds of each of
    the last ``last`` episodes is a curve; ``curve_sd`` is its standard deviation over
    those episodes and ``curve_best`` its maximum.
    """
    last = min(last, episodes)
    block = max(1, episodes // CURVE_POINTS)
    out = dict(last=last, curve_block=block, seeds=[], final_mean=[], final_death_rate=[],
               final_containment_rate=[], curve=[])
    tails = []
    for s in np.unique(seeds):
        sel = seeds == s
        order = np.argsort(episode[sel], kind="stable")
        r, d, c = returns[sel][order], died[sel][order], contained[sel][order]
        if len(r) != episodes:
            raise ValueError(f"seed {int(s)} has {len(r)} episodes, expected {episodes}")
        out["seeds"].append(int(s))
        out["final_mean"].append(float(r[-last:].mean()))
        tails.append(r[-last:])
        out["final_death_rate"].append(float(d[-last:].mean()))
        out["final_containment_rate"].append(float(c[-last:].mean()))
        n_blocks = episodes // block
        out["curve"].append([round(float(x), 2) for x in r[: n_blocks * block].reshape(n_blocks, block).mean(1)])
    mean_curve = np.mean(tails, axis=0)
    out["curve_sd"] = float(mean_curve.std())
    out["curve_best"] = float(mean_curve.max())
    return out


@dataclass(frozen=True)
class Episodes:
    """The rows of a training run's ``episodes.csv``, a column each (in file order)."""

    seed: np.ndarray       # int
    episode: np.ndarray    # int: the episode's index within its seed's run
    returns: np.ndarray    # float: the column ``return``
    length: np.ndarray     # int: env steps
    died: np.ndarray       # bool
    contained: np.ndarray  # bool

    def of_seed(self, seed: int) -> "Episodes":
        """The episodes of ``seed``, in episode order."""
        rows = np.flatnonzero(self.seed == seed)
        rows = rows[np.argsort(self.episode[rows], kind="stable")]
        return Episodes(*(getattr(self, f.name)[rows] for f in dataclasses.fields(self)))


def read_episodes(run_dir: Path) -> Episodes:
    """A training run's ``episodes.csv`` (``run_dir`` or the file itself), its columns
    found by name (:data:`baselines.runs.folder.EPISODE_COLUMNS`)."""
    path = Path(run_dir)
    if path.is_dir():
        path = path / EPISODES_CSV
    with open(path) as f:
        header = f.readline().strip().split(",")
    missing = [c for c in EPISODE_COLUMNS if c not in header]
    if missing:
        raise ValueError(f"{path}: no column {missing} in its header {header}")
    d = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2).reshape(-1, len(header))
    col = {name: d[:, header.index(name)] for name in EPISODE_COLUMNS}
    return Episodes(seed=col["seed"].astype(np.int64), episode=col["episode"].astype(np.int64),
                    returns=col["return"], length=col["length"].astype(np.int64),
                    died=col["died"].astype(bool), contained=col["contained"].astype(bool))


def read_returns(run_dir) -> tuple[list[int], np.ndarray]:
    """(seeds, returns (n_seeds, n_episodes)) of a training run's ``episodes.csv``, each
    seed's in episode order; seeds with fewer episodes than the others are cut to the
    common length."""
    d = read_episodes(run_dir)
    seeds = sorted(int(s) for s in np.unique(d.seed))
    per = [d.of_seed(s).returns for s in seeds]
    n = min(len(r) for r in per)
    return seeds, np.array([r[:n] for r in per], dtype=np.float64)


def summarize_run_dir(run_dir: Path, cfg: dict, last: int) -> dict:
    """:func:`summarize_episodes` of a training run's ``episodes.csv``, and its steps."""
    d = read_episodes(run_dir)
    out = summarize_episodes(d.seed, d.episode, d.returns, d.died, d.contained,
                             cfg["episodes"], last)
    return dict(out, env_steps=int(d.length.sum()))
