"""Adam for R stacked runs: one fused, masked pass over a flat ``(R, P)`` tensor.

Adam is elementwise, so one Adam over the stacked parameters is exactly R independent
Adams. Each gradient entry is clipped to [-clip, clip] first (Keras ``clipvalue``).
``formula="keras"`` is Keras 2's update, p -= lr·√(1−β₂ᵗ)/(1−β₁ᵗ) · m / (√v + ε);
``"torch"`` is ``torch.optim.Adam``'s, where ε is added to the bias-corrected √v̂. Runs
outside the mask keep their state untouched (a per-run step count).
"""

from __future__ import annotations

import contextlib
import math

import numba
import numpy as np
import torch


@numba.njit(cache=True, fastmath=True, error_model="numpy")
def _adam_kernel(p, g, m, v, mask, step_size, eps, b1, b2, clip):
    R, P = p.shape
    c1 = np.float32(1.0) - b1
    c2 = np.float32(1.0) - b2
    for r in range(R):
        if not mask[r]:
            continue
        a = step_size[r]
        e = eps[r]
        for i in range(P):
            gi = min(max(g[r, i], -clip), clip)
            mi = b1 * m[r, i] + c1 * gi
            vi = b2 * v[r, i] + c2 * gi * gi
            m[r, i] = mi
            v[r, i] = vi
            p[r, i] -= a * mi / (np.sqrt(vi) + e)


@contextlib.contextmanager
def flush_denormals():
    """Treat subnormal floats as zero in this thread (x86 FTZ/DAZ) while training.

    Why: Adam's moments of a weight whose input stopped firing decay geometrically (m by
    0.9, v by 0.999 per update) into the subnormal range, where x86 arithmetic takes a
    microcode assist ~100x slower than normal. By episode 3,000 of a 14x14 run 14 % of m
    and v are subnormal and an iteration takes 3.8x longer (benchmarks/denormals.py). A
    subnormal moment moves its weight by less than float32 resolves, so trajectories
    and weights are unchanged (tests/test_learner.py checks it on a run that makes them).
    """
    torch.set_flush_denormal(True)  # sets the MXCSR bits, which numba kernels honour too
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


class StackedAdam:
    """R independent Adams over the rows of one ``(R, P)`` float32 parameter tensor."""

    def __init__(self, params: torch.Tensor, lr: float, beta1: float = 0.9, beta2: float = 0.999,
                 eps: float = 1e-7, clip_value: float = math.inf, formula: str = "keras"):
        if params.dtype != torch.float32 or not params.is_contiguous():
            raise ValueError("StackedAdam needs a contiguous float32 (R, P) tensor")
        self.params = params
        self.lr, self.beta1, self.beta2, self.eps = lr, beta1, beta2, eps
        self.clip_value, self.formula = clip_value, formula
        self.m = torch.zeros_like(params)
        self.v = torch.zeros_like(params)
        self.t = np.zeros(params.shape[0], np.int64)  # updates done per run
        self._np = (params.numpy(), self.m.numpy(), self.v.numpy())

    def step(self, grad: torch.Tensor, mask: np.ndarray | None = None) -> None:
        """Clip ``grad`` (R, P) and update the rows in ``mask`` (all when None)."""
        R = self.params.shape[0]
        mask = np.ones(R, np.bool_) if mask is None else np.asarray(mask, np.bool_)
        self.t[mask] += 1
        t = np.maximum(self.t, 1).astype(np.float64)
        bc1 = 1.0 - self.beta1 ** t
        sq_bc2 = np.sqrt(1.0 - self.beta2 ** t)
        step_size = (self.lr * sq_bc2 / bc1).astype(np.float32)
        if self.formula == "keras":
            eps = np.full(R, self.eps, np.float32)
        else:  # torch: p -= lr/bc1 * m / (sqrt(v)/sqrt(bc2) + eps)
            eps = (self.eps * sq_bc2).astype(np.float32)
        p, m, v = self._np
        _adam_kernel(p, grad.numpy(), m, v, mask, step_size, eps, np.float32(self.beta1),
                     np.float32(self.beta2), np.float32(self.clip_value))

    def state_dict(self) -> dict:
        return dict(m=self.m.clone(), v=self.v.clone(), t=self.t.copy())

    def load_state_dict(self, d: dict) -> None:
        self.m.copy_(d["m"])
        self.v.copy_(d["v"])
        self.t[:] = np.asarray(d["t"])
