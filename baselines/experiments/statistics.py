"""Statistics over seeds: the one place that turns per-seed numbers into a mean and a
95 % Student-t confidence interval (report, plots and ``ffire evaluate`` use it), and
two sets of seeds into the difference of their means with its 95 % Welch interval."""

from __future__ import annotations

import numpy as np
from scipy import stats


def seed_stats(values) -> dict:
    """Mean, sd, standard error, best, worst and the 95 % Student-t interval of the mean
    of per-seed values. With one seed the sd, the error and the interval are NaN."""
    m = np.asarray(values, dtype=np.float64)
    n = len(m)
    if n == 0:
        raise ValueError("seed_stats: no values")
    sd = float(m.std(ddof=1)) if n > 1 else float("nan")
    half = float(stats.t.ppf(0.975, n - 1) * sd / np.sqrt(n)) if n > 1 else float("nan")
    stderr = float(sd / np.sqrt(n))
    mean = float(m.mean())
    return dict(n=n, mean=mean, sd=sd, stderr=stderr, best=float(m.max()),
                worst=float(m.min()), ci_low=mean - half, ci_high=mean + half)


def welch_difference(a, b) -> dict:
    """The difference of the means of per-seed values ``a`` and ``b`` (a - b) with its
    95 % Welch interval (unequal variances, Welch-Satterthwaite degrees of freedom); NaN
    bounds when either side has one seed. Both sides without spread give the bare
    difference as its own interval."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if len(a) == 0 or len(b) == 0:
        raise ValueError("welch_difference: no values")
    diff = float(a.mean() - b.mean())
    if len(a) < 2 or len(b) < 2:
        return dict(diff=diff, ci_low=float("nan"), ci_high=float("nan"))
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    if va + vb == 0:
        return dict(diff=diff, ci_low=diff, ci_high=diff)
    df = (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1))
    half = float(stats.t.ppf(0.975, df) * np.sqrt(va + vb))
    return dict(diff=diff, ci_low=diff - half, ci_high=diff + half)
