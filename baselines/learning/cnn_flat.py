"""A CNN value net that keeps where things are (``--net cnn-flat``), stacked over R runs.

* trunk: conv 3x3 (C -> 16, padding 1) ReLU, conv 3x3 stride 2 (16 -> 32, padding 1)
  ReLU, then the 32 feature maps of side S₂ = ⌈S/2⌉ flattened (32·S₂² features);
* a dense ReLU layer of ``hidden`` units on them;
* plain head: linear hidden -> 4 (Q-values); dueling head: value (hidden -> 1) and
  advantage (hidden -> 4) on the shared dense layer, merged as Q = V + (A - mean_a A),
  as :mod:`baselines.learning.cnn` merges its heads. The two are stored side by side
  as one (hidden, 1 + 4) layer (they share no weight), so that both are one product,
  which rounds the same for one run as for a stack (a (hidden, 1) product of one run
  takes another kernel).

Meant for the egocentric view (``observation_view="egocentric"``, docs/environment.md):
a square image of C planes and side S = 2r + 1 centred on the bulldozer. The pooled CNN
(:mod:`baselines.learning.cnn`) averages its feature maps over the grid, so it can say
how much fire there is but not where; here the flatten keeps every feature's position,
so the dense layer sees where a fire is *relative to the bulldozer* (the centre). The
cost is a parameter count that grows with S (the dense layer has 32·S₂²·hidden weights);
with a fixed view radius the same weights run on any grid N.

Stacking: as everywhere in the learners, all parameters of run r live in row r of one
flat ``(R, P)`` float32 tensor, cut into named views. The convolutions run run by run
(one ``conv2d`` per run and layer on run r's images and kernels), the dense layer and
the heads as one ``baddbmm`` over the runs. Run by run, not one grouped convolution as
in :mod:`baselines.learning.cnn`: on one CPU thread oneDNN's grouped convolutions were
no faster than R separate ones here (R = 10, 9 planes, a minibatch of 64: about as fast
at S = 7 and 13, half as fast at S = 27), and for some plane counts (9 or 12, say) a
group of one rounds otherwise than a group among several; separate calls make run r's
convolutions the same bits whatever runs share the stack, with no padding planes. The
dense layer and the heads then cost as much as a loop of R modules would
(benchmarks/network_stack_speed.py). The backward pass is autograd through that
forward, against one leaf per parameter block (views of the flat tensor; a leaf for the
whole flat tensor would have autograd build an ``(R, P)`` zero tensor per block),
copied into the flat gradient the fused Adam reads.

Layout of one run's P parameters (plain): ``K1 (16, C, 3, 3) | b1 (16) | K2 (32, 16, 3,
3) | b2 (32) | W3 (32·S₂², H) | b3 (H) | W4 (H, A) | b4 (A)``; dueling: the same with
``W4 (H, 1 + A) | b4 (1 + A)``, column 0 the value output and columns 1..A the
advantages. ``W3``'s rows are in ``torch.flatten``'s order of the (32, S₂, S₂) maps
(channel, row, column). Kernels are Glorot-uniform with Keras ``Conv2D``'s fans
(fan_in = 9·in, fan_out = 9·out), dense weights Glorot-uniform (the dueling head's value
and advantage columns each with its own fan-out, 1 and A, as two Keras ``Dense``
layers), biases zero; each run draws from its own ``torch.Generator``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from baselines.learning.networks import FlatLayout
from ffire_marl.core import N_ACTIONS

KERNEL = 3
STRIDE = 2  # the second convolution's
_DENSE_BIASES = ("b3", "b4")


@dataclass
class FlatCNNCache:
    """What :meth:`StackedCNNFlat.backward` needs from a forward pass: the graph's output
    and the parameter leaves it was built against."""

    leaves: dict[str, torch.Tensor]  # block name -> (R, ...) leaf with requires_grad
    q: torch.Tensor  # (R, B, A), attached to the graph


def image_side(n_inputs: int, n_planes: int) -> int:
    """S for a flattened input of ``n_inputs`` = C·S·S values (ValueError if none)."""
    s2, rest = divmod(int(n_inputs), int(n_planes))
    S = math.isqrt(s2)
    if rest or S * S != s2 or S < 1:
        raise ValueError(f"cnn-flat needs square images: {n_inputs} inputs are not "
                         f"{n_planes} planes of S x S")
    return S


class StackedCNNFlat(FlatLayout):
    """Shapes and maths of R stacked CNN-flat value nets; the parameters live outside.

    The interface of :class:`~baselines.learning.networks.StackedMLP` (``views``,
    ``init_glorot``, ``forward``, ``backward``, ``q_values``, ``run_q_function``), with
    inputs ``(R, B, C·S·S)`` flattened planes as the learner stores them (or
    ``(R, B, C, S, S)``), for the one side S that ``n_inputs`` gives.
    """

    def __init__(self, n_runs: int, n_planes: int, n_inputs: int, hidden: int = 50,
                 n_actions: int = N_ACTIONS, dueling: bool = False,
                 channels: tuple[int, int] = (16, 32)):
        if n_runs < 1 or n_planes < 1 or hidden < 1 or n_actions < 1 or min(channels) < 1:
            raise ValueError("n_runs, n_planes, hidden, n_actions and channels must be >= 1")
        self.n_runs, self.n_planes, self.n_inputs = int(n_runs), int(n_planes), int(n_inputs)
        self.hidden, self.n_actions, self.dueling = int(hidden), int(n_actions), bool(dueling)
        self.channels = tuple(int(c) for c in channels)
        self.side = image_side(n_inputs, n_planes)
        self.flat_side = (self.side - 1) // STRIDE + 1  # 3x3, stride 2, padding 1
        self.n_features = self.channels[1] * self.flat_side ** 2
        self._set_layout([(name, shape) for name, shape, _ in self._layers()])

    def _layers(self) -> list[tuple[str, tuple[int, ...], list[tuple[slice, int, int]]]]:
        """(block, shape, Glorot draws) in layout order; a draw is (the block's last-axis
        slice, fan_in, fan_out), none for a bias."""
        C, (c1, c2), H, A, k = self.n_planes, self.channels, self.hidden, self.n_actions, KERNEL
        k2, every, n_feat = k * k, slice(None), self.n_features
        head = [(slice(0, 1), H, 1), (slice(1, 1 + A), H, A)] if self.dueling else [(every, H, A)]
        n_out = 1 + A if self.dueling else A
        return [("K1", (c1, C, k, k), [(every, C * k2, c1 * k2)]), ("b1", (c1,), []),
                ("K2", (c2, c1, k, k), [(every, c1 * k2, c2 * k2)]), ("b2", (c2,), []),
                ("W3", (n_feat, H), [(every, n_feat, H)]), ("b3", (H,), []),
                ("W4", (H, n_out), head), ("b4", (n_out,), [])]

    # -- parameter tensors ---------------------------------------------------------------
    def _view_shape(self, name: str, shape: tuple[int, ...]) -> tuple[int, ...]:
        """Kernels ``(out, in, 3, 3)``, conv biases ``(out,)``, dense weights
        ``(in, out)`` and their biases ``(1, out)`` (broadcast over the batch)."""
        return (1,) + shape if name in _DENSE_BIASES else shape

    def init_glorot(self, generators: list[torch.Generator]) -> torch.Tensor:
        """A fresh ``(R, P)`` parameter tensor: Glorot-uniform weights, zero biases.

        Run r draws from ``generators[r]`` only, layer by layer in the layout's order.
        """
        if len(generators) != self.n_runs:
            raise ValueError(f"expected {self.n_runs} generators, got {len(generators)}")
        draws = [(name, part, fan_in, fan_out) for name, _, parts in self._layers()
                 for part, fan_in, fan_out in parts]
        flat = self.zeros()
        for r, g in enumerate(generators):
            v = self.views(flat[r:r + 1])
            for name, part, fan_in, fan_out in draws:
                lim = math.sqrt(6.0 / (fan_in + fan_out))
                block = v[name][0][..., part]
                block.copy_(torch.empty(block.shape).uniform_(-lim, lim, generator=g))
        return flat

    # -- maths ---------------------------------------------------------------------------
    def _images(self, x: torch.Tensor) -> torch.Tensor:
        """Inputs ``(R, B, C·S·S)`` or ``(R, B, C, S, S)`` as ``(R, B, C, S, S)``."""
        C, S = self.n_planes, self.side
        if x.dim() == 3 and x.shape[2] == self.n_inputs:
            return x.reshape(*x.shape[:2], C, S, S)
        if x.dim() == 5 and tuple(x.shape[2:]) == (C, S, S):
            return x
        raise ValueError(f"this cnn-flat takes {C} planes of {S} x {S} ({self.n_inputs} "
                         f"inputs) per row, got inputs of shape {tuple(x.shape)}")

    def _features(self, p: dict[str, torch.Tensor], images: torch.Tensor) -> torch.Tensor:
        """The flattened conv features ``(R, B, 32·S₂²)``, run by run (module doc)."""
        pad = KERNEL // 2
        out = []
        for r in range(images.shape[0]):
            h = F.conv2d(images[r], p["K1"][r], p["b1"][r], padding=pad).relu_()
            h = F.conv2d(h, p["K2"][r], p["b2"][r], stride=STRIDE, padding=pad).relu_()
            out.append(h.flatten(1))
        return torch.stack(out)

    def _q(self, p: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        """Q-values ``(R, B, A)``: the convolutions, the dense layer, the head."""
        f = self._features(p, self._images(x))
        h = torch.baddbmm(p["b3"], f, p["W3"]).relu_()
        out = torch.baddbmm(p["b4"], h, p["W4"])
        if not self.dueling:
            return out
        v, a = out[:, :, :1], out[:, :, 1:]
        return v + (a - a.mean(dim=2, keepdim=True))

    def forward(self, params: torch.Tensor, x: torch.Tensor) -> tuple[torch.Tensor, FlatCNNCache]:
        """Q-values ``(R, B, A)`` for float32 inputs ``x``, and the graph for
        :meth:`backward` (built against detached aliases of ``params``' blocks)."""
        leaves = {name: v.detach().requires_grad_(True) for name, v in self.cut(params).items()}
        with torch.enable_grad():
            q = self._q(leaves, x)
        return q.detach(), FlatCNNCache(leaves=leaves, q=q)

    def q_values(self, params: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self._q(self.views(params), x)

    def single_run(self) -> "StackedCNNFlat":
        return StackedCNNFlat(1, self.n_planes, self.n_inputs, self.hidden, self.n_actions,
                             self.dueling, self.channels)

    def backward(self, params: torch.Tensor, cache: FlatCNNCache, grad_q: torch.Tensor,
                 out: torch.Tensor | None = None) -> torch.Tensor:
        """Gradient of a loss w.r.t. the parameters, given dLoss/dQ ``(R, B, A)``.

        Autograd through the forward pass's graph; writes into ``out`` (an ``(R, P)``
        tensor, allocated when None) and returns it. ``params`` is the tensor the
        forward pass was given (its blocks' aliases in ``cache`` carry the graph).
        """
        if out is None:
            out = self.zeros(params.shape[0])
        names = list(cache.leaves)
        grads = torch.autograd.grad(cache.q, [cache.leaves[n] for n in names], grad_q)
        g = self.cut(out)
        for name, grad in zip(names, grads):
            g[name].copy_(grad)
        return out
