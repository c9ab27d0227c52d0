"""Early learning beside the authors' logged runs: windows of episodes, compared by rank.

The authors published one JSON log per run (their repository's ``Logs/10-sized`` and
``Logs/14-sized``), named ``<ALGO><run>-<N>s-10k-<memories>m-<date>``: ``ALGO`` is
``DQN``, ``SARSA``, ``DDQN`` (dueling Q) or ``BOTH`` (Dueling-SARSA), and ``memories``
the demonstration transitions the run started with (0 for none; about 36 per
demonstration episode on 10×10 and 48 on 14×14, so fewer than 10,000 means 100
episodes and more means 1000). Each holds ``total_rewards``, the return of every
episode.

For a window of episodes, each run's mean return over it is one number; two sets of
runs are compared by their means and by a two-sided Mann–Whitney U test.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
from scipy.stats import mannwhitneyu

ALGO_OF_LOG = {"DQN": "q", "SARSA": "sarsa", "DDQN": "dueling-q", "BOTH": "dueling-sarsa"}
LOG_NAME = re.compile(r"^(DQN|SARSA|DDQN|BOTH)(\d+)-(\d+)s-(\d+)k-(\d+)m-")


def demos_of_memories(memories: int) -> int:
    """The demonstration episodes a log's starting memories stand for (0, 100 or 1000)."""
    return 0 if memories == 0 else (100 if memories < 10_000 else 1000)


def read_authors_logs(folder) -> dict[tuple[int, int, str], list[np.ndarray]]:
    """{(grid size, demos, algo): [returns of each run]} of every log in ``folder``;
    files of other names are skipped, a log that is not JSON raises ``ValueError``."""
    out: dict[tuple[int, int, str], list[np.ndarray]] = {}
    for path in sorted(Path(folder).iterdir()):
        m = LOG_NAME.match(path.name)
        if not m:
            continue
        try:
            returns = np.asarray(json.loads(path.read_text())["total_rewards"], np.float64)
        except (ValueError, KeyError, UnicodeDecodeError) as e:
            raise ValueError(f"{path}: not one of the authors' logs ({e})") from None
        algo, _, n, _, memories = m.groups()
        key = (int(n), demos_of_memories(int(memories)), ALGO_OF_LOG[algo])
        out.setdefault(key, []).append(returns)
    return out


def window_means(returns, lo: int, hi: int) -> np.ndarray:
    """Each run's mean return over episodes ``[lo, hi)``: ``returns`` is a list of
    per-episode arrays, one per run."""
    if any(len(r) < hi for r in returns):
        raise ValueError(f"a run holds fewer than {hi} episodes")
    return np.array([np.mean(r[lo:hi]) for r in returns])


def curve_window_means(result: dict, lo: int, hi: int) -> np.ndarray:
    """Each seed's mean return over episodes ``[lo, hi)`` from a compact result's
    stored curve (block means); the window must fall on block edges."""
    block = result["curve_block"]
    if lo % block or hi % block:
        raise ValueError(f"the window [{lo}, {hi}) does not fall on the curve's "
                         f"{block}-episode blocks")
    return np.asarray(result["curve"], np.float64)[:, lo // block:hi // block].mean(axis=1)


def compare(ours: np.ndarray, theirs: np.ndarray) -> dict:
    """Means of both sets of runs and the two-sided Mann–Whitney U p-value."""
    return dict(ours=float(np.mean(ours)), theirs=float(np.mean(theirs)), n_ours=len(ours),
                n_theirs=len(theirs),
                p=float(mannwhitneyu(ours, theirs, alternative="two-sided").pvalue))
