"""The ``info`` of every adapter, built in one place from a core.

Per bulldozer: ``action_mask`` (int8 (4,): ``docs/environment.md``, "Action mask"),
``contained`` (the containment reward has been paid), ``n_burning``
(burning cells after the step), ``undamaged_fraction`` (p), ``houses_burnt`` (houses
that caught fire in this episode), ``alive`` and ``died`` (it entered fire on this
step). :func:`batch_info` gives them as arrays over the whole batch,
:func:`bulldozer_info` one bulldozer's as Python scalars, and :func:`vector_info` the
Gymnasium vector env's arrays (one entry per bulldozer) with their ``_key`` masks.
"""

from __future__ import annotations

import numpy as np

from ffire_marl.core import FireCore

INFO_KEYS = ("action_mask", "contained", "n_burning", "undamaged_fraction", "houses_burnt",
             "alive", "died")


def batch_info(core: FireCore, died: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Fresh arrays: ``action_mask`` (B, k, 4), ``alive`` and ``died`` (B, k) (``died``
    all False when None)
    and per env (B,) ``contained``, ``n_burning``, ``undamaged_fraction``,
    ``houses_burnt``."""
    return {
        "action_mask": core.action_masks(),
        "contained": core.contained.copy(),
        "n_burning": core.n_burning.copy(),
        "undamaged_fraction": core.undamaged_fraction,
        "houses_burnt": core.houses_burnt.copy(),
        "alive": core.alive.copy(),
        "died": np.zeros(core.alive.shape, np.bool_) if died is None else died.copy(),
    }


def bulldozer_info(batch: dict[str, np.ndarray], b: int, k: int) -> dict:
    """Bulldozer k of env b: the mask as an array view, the rest as Python scalars."""
    return {
        "action_mask": batch["action_mask"][b, k],
        "contained": bool(batch["contained"][b]),
        "n_burning": int(batch["n_burning"][b]),
        "undamaged_fraction": float(batch["undamaged_fraction"][b]),
        "houses_burnt": int(batch["houses_burnt"][b]),
        "alive": bool(batch["alive"][b, k]),
        "died": bool(batch["died"][b, k]),
    }


def make_dead_inert(batch: dict[str, np.ndarray]) -> None:
    """A dead bulldozer that stays (``dead_agents="stay"``, the vector env's k > 1) has an
    all-ones action mask: its actions are all equally ignored, and masked sampling stays
    valid."""
    batch["action_mask"][~batch["alive"]] = 1


PER_BULLDOZER = ("action_mask", "alive", "died")


def vector_info(batch: dict[str, np.ndarray], mask: np.ndarray | None = None) -> dict:
    """Every bulldozer of every env as one sub-env (env b's bulldozer i is sub-env
    ``b * k + i``; an env's values repeated for each of its bulldozers), each key with
    its Gymnasium ``_key`` mask (``mask``: (B,) envs, all True when None)."""
    B, k = batch["alive"].shape
    m = np.ones(B * k, np.bool_) if mask is None else np.repeat(mask, k)
    out = {}
    for key in INFO_KEYS:
        v = batch[key]
        out[key] = v.reshape(B * k, *v.shape[2:]) if key in PER_BULLDOZER else np.repeat(v, k)
        out["_" + key] = m
    return out
