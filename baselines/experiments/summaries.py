"""The compact results of a setting: per-seed means of the last episodes, rates, and
downsampled learning curves (what ``ffire report`` reads, committed in ``docs/results``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from baselines.runs.folder import EPISODES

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


def read_episodes(run_dir: Path) -> np.ndarray:
    """A training run's ``episodes.csv`` as a float array, one row per episode, columns
    seed, episode, return, length, died, contained (:mod:`baselines.runs.folder`)."""
    return np.loadtxt(Path(run_dir) / EPISODES, delimiter=",", skiprows=1, ndmin=2)


def summarize_run_dir(run_dir: Path, cfg: dict, last: int) -> dict:
    """:func:`summarize_episodes` of a training run's ``episodes.csv``, and its steps."""
    d = read_episodes(run_dir)
    out = summarize_episodes(d[:, 0].astype(int), d[:, 1].astype(int), d[:, 2],
                             d[:, 4].astype(bool), d[:, 5].astype(bool), cfg["episodes"], last)
    return dict(out, env_steps=int(d[:, 3].sum()))
