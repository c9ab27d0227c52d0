"""The greedy policy of a Q-function: in every state, the action of highest value.

The Q-function is any callable from flattened observations ``(n, C·N·N)`` float32 to
values ``(n, 4)``; :func:`baselines.learning.networks.StackedMLP.run_q_function` makes
one from a trained network. Ties go to the first action of highest value.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

QFunction = Callable[[np.ndarray], np.ndarray]


class GreedyPolicy:
    """``policy(obs (B, k, C, N, N), core=None) -> (B, k)``: each bulldozer acts
    greedily on its own observation (a ``run_episodes`` policy)."""

    def __init__(self, q_function: QFunction):
        self.q_function = q_function

    def __call__(self, obs: np.ndarray, core=None) -> np.ndarray:
        B, K = obs.shape[:2]
        x = np.ascontiguousarray(obs).reshape(B * K, -1).astype(np.float32)
        q = np.asarray(self.q_function(x))
        return q.argmax(axis=1).astype(np.int64).reshape(B, K)
