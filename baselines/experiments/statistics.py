"""Statistics over seeds: the one place that turns per-seed numbers into a mean and a
95 % Student-t confidence interval (report, plots and ``ffire evaluate`` use it)."""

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
