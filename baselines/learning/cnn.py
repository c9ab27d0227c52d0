"""Convolutional value networks (``--net cnn``), stacked over R independent runs.

* trunk: conv 3x3 (C -> 16) ReLU, conv 3x3 (16 -> 32) ReLU, both padding 1, then the
  mean of each of the 32 feature maps over the grid (global average pooling);
* plain head: linear 32 -> 4 (Q-values);
* dueling head: two linear heads on the shared trunk, value (32 -> 1) and advantage
  (32 -> 4), merged as Q = V + (A - mean_a A), as the dueling MLP merges its streams.

Global average pooling makes the parameter count independent of the grid, so one
network runs on any N x N (a fully convolutional Q-map would have to be read out at the
bulldozer's cell, which ties the net to one plane's meaning). The cost: after two 3x3
convolutions each feature sees a 5x5 window, and the pooled features say how often a
local pattern occurs, not where; the mean (not the sum) keeps their scale the same
from one grid size to another.

The stacking follows :class:`baselines.learning.networks.StackedMLP`: all parameters
of run r live in row r of one flat ``(R, P)`` float32 tensor, cut into named views by
:meth:`StackedCNN.views`. The forward pass runs every run at once: the inputs of the R
runs become the channels of one image batch ``(B, R·C', N, N)`` (C' is C padded with
zero planes to a multiple of 4, see :meth:`StackedCNN._q`) and each convolution is one
grouped convolution (``groups=R``: group r sees only run r's channels and kernels), the
heads one ``baddbmm``. The backward pass is autograd through that forward, taken
against the flat parameter tensor itself, and copied into the flat gradient tensor the
fused Adam reads, so the learner's Adam, clip and target rules apply unchanged.

Layout of one run's P parameters (plain): ``K1 (16, C, 3, 3) | b1 (16) | K2 (32, 16,
3, 3) | b2 (32) | W3 (32, A) | b3 (A)``; dueling: ``... | Wv (32, 1) | bv (1) | Wa (32, A)
| ba (A)``. Kernels are Glorot-uniform with Keras ``Conv2D``'s fans (fan_in = 9·in,
fan_out = 9·out), linear weights Glorot-uniform, biases zero; each run draws from its
own ``torch.Generator``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from baselines.learning.networks import FlatLayout
from ffire_marl.core import N_ACTIONS

KERNEL = 3
_HEAD_BIASES = ("b3", "bv", "ba")


@dataclass
class CNNCache:
    """What :meth:`StackedCNN.backward` needs from a forward pass: the graph's output
    and the flat parameter tensor it was built against."""

    params: torch.Tensor  # (R, P) leaf with requires_grad
    q: torch.Tensor  # (R, B, A), attached to the graph


class StackedCNN(FlatLayout):
    """Shapes and maths of R stacked CNN value nets; the parameters live outside.

    The same interface as :class:`~baselines.learning.networks.StackedMLP` (``views``,
    ``init_glorot``, ``forward``, ``backward``, ``q_values``, ``run_q_function``), with
    inputs ``(R, B, C·N·N)`` flattened planes as the learner stores them (or
    ``(R, B, C, N, N)``), for any N.
    """

    def __init__(self, n_runs: int, n_planes: int, n_actions: int = N_ACTIONS,
                 dueling: bool = False, channels: tuple[int, int] = (16, 32),
                 n_inputs: int | None = None):
        """``n_inputs``: the flattened input size the caller will feed (checked now that
        it is C·N·N for some N); None: any grid."""
        if n_runs < 1 or n_planes < 1 or n_actions < 1 or min(channels) < 1:
            raise ValueError("n_runs, n_planes, n_actions and channels must be >= 1")
        self.n_runs, self.n_planes, self.n_actions = int(n_runs), int(n_planes), int(n_actions)
        self.dueling, self.channels = bool(dueling), tuple(int(c) for c in channels)
        self.padded_planes = -(-self.n_planes // 4) * 4  # see _q
        self.n_inputs = n_inputs
        if n_inputs is not None:
            self.grid_size(n_inputs)
        self._set_layout(self._layout())

    def _layout(self) -> list[tuple[str, tuple[int, ...]]]:
        C, (c1, c2), A, k = self.n_planes, self.channels, self.n_actions, KERNEL
        trunk = [("K1", (c1, C, k, k)), ("b1", (c1,)), ("K2", (c2, c1, k, k)), ("b2", (c2,))]
        if self.dueling:
            return trunk + [("Wv", (c2, 1)), ("bv", (1,)), ("Wa", (c2, A)), ("ba", (A,))]
        return trunk + [("W3", (c2, A)), ("b3", (A,))]

    def grid_size(self, n_inputs: int) -> int:
        """N for a flattened input of ``n_inputs`` = C·N·N values (ValueError if none)."""
        n2, rest = divmod(int(n_inputs), self.n_planes)
        N = math.isqrt(n2)
        if rest or N * N != n2 or N < 1:
            raise ValueError(f"{n_inputs} inputs are not {self.n_planes} planes of N x N")
        return N

    # -- parameter tensors ---------------------------------------------------------------
    def _view_shape(self, name: str, shape: tuple[int, ...]) -> tuple[int, ...]:
        """Kernels ``(out, in, 3, 3)``, conv biases ``(out,)``, head weights ``(32, out)``
        and head biases ``(1, out)`` (broadcast over the batch by ``baddbmm``)."""
        return (1,) + shape if name in _HEAD_BIASES else shape

    def init_glorot(self, generators: list[torch.Generator]) -> torch.Tensor:
        """A fresh ``(R, P)`` parameter tensor: Glorot-uniform weights, zero biases.

        Run r draws from ``generators[r]`` only, layer by layer in the layout's order.
        """
        if len(generators) != self.n_runs:
            raise ValueError(f"expected {self.n_runs} generators, got {len(generators)}")
        C, (c1, c2), A, k2 = self.n_planes, self.channels, self.n_actions, KERNEL * KERNEL
        layers = [("K1", C * k2, c1 * k2), ("K2", c1 * k2, c2 * k2)]
        layers += [("Wv", c2, 1), ("Wa", c2, A)] if self.dueling else [("W3", c2, A)]
        flat = self.zeros()
        for r, g in enumerate(generators):
            v = self.views(flat[r:r + 1])
            for name, fan_in, fan_out in layers:
                lim = math.sqrt(6.0 / (fan_in + fan_out))
                w = torch.empty(self.shapes[name]).uniform_(-lim, lim, generator=g)
                v[name][0].copy_(w)
        return flat

    # -- maths ---------------------------------------------------------------------------
    def _images(self, x: torch.Tensor) -> torch.Tensor:
        """Inputs ``(R, B, C·N·N)`` or ``(R, B, C, N, N)`` as one image batch
        ``(B, R·C', N, N)``: run r's planes are channels rC'..rC'+C-1, and C' - C zero
        planes pad each run's C planes to a multiple of 4 (see :meth:`_q`)."""
        R, B = x.shape[:2]
        N = self.grid_size(x.shape[2]) if x.dim() == 3 else x.shape[-1]
        C, Cp = self.n_planes, self.padded_planes
        images = x.new_zeros(B, R, Cp, N, N)
        images[:, :, :C] = x.reshape(R, B, C, N, N).transpose(0, 1)
        return images.view(B, R * Cp, N, N)

    def _q(self, p: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        """Q-values ``(R, B, A)``: two convolutions, pooling, the head."""
        R, B = x.shape[:2]
        (c1, c2), pad = self.channels, KERNEL // 2
        # group r of a grouped convolution sees run r's channels and run r's kernels only.
        # With 3 input channels per group oneDNN rounds differently for different numbers
        # of groups (a run's result would depend on how many runs share the call, and the
        # learner computes segments of the stack); with 4 it does not: zero planes and
        # zero kernel slices pad C to a multiple of 4, which adds nothing to the sums.
        k1 = F.pad(p["K1"], (0, 0, 0, 0, 0, self.padded_planes - self.n_planes))
        h = F.conv2d(self._images(x), k1.reshape(R * c1, *k1.shape[2:]), p["b1"].reshape(-1),
                     padding=pad, groups=R).relu_()
        h = F.conv2d(h, p["K2"].reshape(R * c2, *p["K2"].shape[2:]), p["b2"].reshape(-1),
                     padding=pad, groups=R).relu_()
        f = h.mean(dim=(2, 3)).view(B, R, c2).transpose(0, 1)  # (R, B, c2)
        if not self.dueling:
            return torch.baddbmm(p["b3"], f, p["W3"])
        v = torch.baddbmm(p["bv"], f, p["Wv"])
        a = torch.baddbmm(p["ba"], f, p["Wa"])
        return v + (a - a.mean(dim=2, keepdim=True))

    def forward(self, params: torch.Tensor, x: torch.Tensor) -> tuple[torch.Tensor, CNNCache]:
        """Q-values ``(R, B, A)`` for float32 inputs ``x``, and the graph for
        :meth:`backward` (built against a detached alias of ``params``)."""
        leaf = params.detach().requires_grad_(True)
        with torch.enable_grad():
            q = self._q(self.cut(leaf), x)
        return q.detach(), CNNCache(params=leaf, q=q)

    def q_values(self, params: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self._q(self.views(params), x)

    def single_run(self) -> "StackedCNN":
        return StackedCNN(1, self.n_planes, self.n_actions, self.dueling, self.channels)

    def backward(self, params: torch.Tensor, cache: CNNCache, grad_q: torch.Tensor,
                 out: torch.Tensor | None = None) -> torch.Tensor:
        """Gradient of a loss w.r.t. the parameters, given dLoss/dQ ``(R, B, A)``.

        Autograd through the forward pass's graph; writes into ``out`` (an ``(R, P)``
        tensor, allocated when None) and returns it. ``params`` is the tensor the
        forward pass was given (its alias in ``cache`` carries the graph).
        """
        if out is None:
            out = self.zeros(params.shape[0])
        (g,) = torch.autograd.grad(cache.q, cache.params, grad_q)
        out.copy_(g)
        return out
