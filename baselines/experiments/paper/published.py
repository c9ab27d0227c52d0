"""The published numbers of Hammond et al., in one place: Tables II–VII.

Each table is one (grid size, demonstration episodes) pair of the protocol: 10 runs of
10,000 episodes per learner, and a learner's number is the mean over runs of each run's
mean return over its last 2500 episodes.
"""

from __future__ import annotations

LABELS = {"q": "Q-Network", "sarsa": "SARSA", "dueling-q": "Dueling Q-Network",
          "dueling-sarsa": "Dueling SARSA"}
GRID_SIZES = (10, 14)
DEMOS = (0, 100, 1000)
SEEDS, EPISODES_PER_RUN, LAST = 10, 10000, 2500
"""The protocol: runs per setting, episodes per run, the episodes a run is judged on."""

TABLE_NUMBERS = {(10, 0): "II", (10, 100): "III", (10, 1000): "IV",
                 (14, 0): "V", (14, 100): "VI", (14, 1000): "VII"}

MEANS = {
    (10, 0): {"q": 221, "sarsa": 132, "dueling-q": 956, "dueling-sarsa": 241},
    (10, 100): {"q": 878, "sarsa": 776, "dueling-q": 521, "dueling-sarsa": 1031},
    (10, 1000): {"q": 907, "sarsa": 1607, "dueling-q": 1369, "dueling-sarsa": 1745},
    (14, 0): {"q": -550, "sarsa": -398, "dueling-q": -40, "dueling-sarsa": -455},
    (14, 100): {"q": 652, "sarsa": 670, "dueling-q": 667, "dueling-sarsa": 836},
    (14, 1000): {"q": -459, "sarsa": 1057, "dueling-q": 522, "dueling-sarsa": 1713},
}
"""Mean of the last 2500 episodes over 10 runs, per (grid size, demonstrations) and learner."""

BASELINE = {10: 1129, 14: 1152}
"""The clockwise baseline as the tables print it."""

CURVE_SD_BEST = {
    (10, 0): {"baseline": (80, 1387), "q": (283, 715), "sarsa": (240, 563),
              "dueling-q": (352, 1335), "dueling-sarsa": (296, 582)},
    (10, 100): {"baseline": (80, 1387), "q": (357, 1758), "sarsa": (237, 1292),
                "dueling-q": (378, 1535), "dueling-sarsa": (162, 1312)},
    (10, 1000): {"baseline": (80, 1387), "q": (343, 1696), "sarsa": (108, 1748),
                 "dueling-q": (276, 1826), "dueling-sarsa": (83, 1860)},
    (14, 0): {"baseline": (125, 1513), "q": (144, -139), "sarsa": (116, -92),
              "dueling-q": (335, 349), "dueling-sarsa": (134, -44)},
    (14, 100): {"baseline": (125, 1513), "q": (418, 169), "sarsa": (257, 1275),
                "dueling-q": (404, 1748), "dueling-sarsa": (224, 1249)},
    (14, 1000): {"baseline": (125, 1513), "q": (253, 411), "sarsa": (316, 1626),
                 "dueling-q": (406, 1534), "dueling-sarsa": (108, 1846)},
}
"""The tables' "Std. Dev." and "Best Reward": the standard deviation and maximum over the
last 2500 episodes of the mean over runs of each episode (the only reading that fits
the baseline's 80 and 1387). Table VI's Q-network "best" of 169 lies below its own mean
of 652; it is kept as printed."""


def settings() -> list[tuple[int, int, str]]:
    """Every (grid size, demonstrations, algorithm) the tables report."""
    return [(n, d, a) for (n, d), means in MEANS.items() for a in means]
