"""The greedy policy of a Q-function: in every state, the action of highest value.

The Q-function is any callable from flattened observations ``(n, C·N·N)`` float32 to
values ``(n, 4)``; :func:`baselines.learning.networks.StackedMLP.run_q_function` makes
one from a trained network. Ties go to the first action of highest value. A policy
trained with action masks (``masked=True``) takes the best move the env's action mask
allows (``docs/environment.md``, "Action mask"), any move where it allows none.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

QFunction = Callable[[np.ndarray], np.ndarray]


class GreedyPolicy:
    """``policy(obs (B, k, C, N, N), core=None, masks=None) -> (B, k)``: each bulldozer
    acts greedily on its own observation (a ``run_episodes`` policy). ``masked``: among
    the moves its action mask allows, ``masks`` (B, k, 4) or else the core's."""

    def __init__(self, q_function: QFunction, masked: bool = False):
        self.q_function = q_function
        self.masked = bool(masked)

    def __call__(self, obs: np.ndarray, core=None, masks: np.ndarray | None = None) -> np.ndarray:
        B, K = obs.shape[:2]
        x = np.ascontiguousarray(obs).reshape(B * K, -1).astype(np.float32)
        q = np.asarray(self.q_function(x))
        if self.masked:
            q = np.where(self._allowed(B, K, core, masks), q, -np.inf)
        return q.argmax(axis=1).astype(np.int64).reshape(B, K)

    @staticmethod
    def _allowed(B: int, K: int, core, masks) -> np.ndarray:
        """(B·K, 4) bool: the allowed moves, every move in a row that allows none."""
        if masks is None:
            if core is None:
                raise ValueError("a masked greedy policy needs the action masks (masks=) or "
                                 "the core to read them from")
            masks = core.action_masks()
        m = np.asarray(masks).astype(np.bool_).reshape(B * K, -1)
        return m | ~m.any(axis=1, keepdims=True)
