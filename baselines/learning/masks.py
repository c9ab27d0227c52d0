"""Action masks for the value learners (``LearnerConfig.action_mask``).

The env's mask (``docs/environment.md``, "Action mask") is 1 for a move that succeeds
and does not enter fire. A masked learner, as EPyMARL and JaxMARL do it, explores among
the allowed moves, acts greedily on the best allowed one and bootstraps (Q) from the
best move allowed in s'. A row with no allowed move (a dead bulldozer, or one boxed in)
allows every move: it must take some action, and the max over an empty set has no value.
"""

from __future__ import annotations

import numpy as np
import torch

from ffire_marl.info import make_dead_inert


def allowed_moves(mask):
    """``mask`` (..., A) as bool, a row without an allowed move allowing every move
    (numpy array or torch tensor alike)."""
    if isinstance(mask, torch.Tensor):
        mask = mask.bool()
        return mask | ~mask.any(dim=-1, keepdim=True)
    mask = np.asarray(mask).astype(np.bool_)
    return mask | ~mask.any(axis=-1, keepdims=True)


def core_allowed_moves(core) -> np.ndarray:
    """(B, k, A) bool: the moves each bulldozer of ``core`` may make, as a masked policy
    of another library plays them: a dead bulldozer's all (as the env shows it,
    :func:`ffire_marl.info.make_dead_inert`), a boxed-in one's all (:func:`allowed_moves`)."""
    masks = {"action_mask": core.action_masks(), "alive": core.alive}
    make_dead_inert(masks)
    return allowed_moves(masks["action_mask"])


def masked_argmax(q: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """The first best allowed action of each row of ``q`` (..., A) under ``mask``."""
    return q.masked_fill(~allowed_moves(mask), -torch.inf).argmax(dim=-1)


def masked_max(q: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """The best allowed value of each row of ``q`` (..., A) under ``mask`` (finite: a
    row with no allowed move takes the max over all)."""
    return q.masked_fill(~allowed_moves(mask), -torch.inf).amax(dim=-1)
