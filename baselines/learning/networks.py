"""The paper's value networks, and deeper or ReLU MLPs, stacked over R independent runs.

* plain MLP: 3N² inputs -> 50 sigmoid units -> 4 linear outputs (Q-values);
* dueling MLP: two *separate* 50-unit sigmoid streams from the input, a value stream
  (-> 1) and an advantage stream (-> 4), merged as Q = V + (A - mean_a A).

Those are the paper's nets (``activation="sigmoid"``, ``hidden_layers=1``). The same
class builds ``hidden_layers`` = L >= 1 hidden layers of ``hidden`` units, sigmoid or
ReLU (``activation``): plain, L layers then the linear output; dueling, L - 1 shared
layers, then the last hidden layer split into the value and advantage streams (at L = 1
the paper's two streams from the input).

The R runs of one setting (the paper's 10 seeds) are one set of tensors with a leading
run axis: all parameters of run r live in row r of a single flat ``(R, P)`` float32
tensor, and the layer weights are *views* of it (``W1`` is ``(R, in, hidden)`` and so
on). The forward pass is one ``torch.baddbmm`` per layer over all runs; the backward
pass is written by hand (no autograd: an MLP's gradient is a handful of batched matrix
products per layer, and it writes straight into the flat gradient tensor that the
fused optimizer reads). The tests check it against autograd. The paper's nets run the
very ops they ran before deeper nets existed (one layer, sigmoid), so their results
keep their bits.

Weights are Glorot-uniform and biases zero, as Keras initialised ``Dense`` layers, for
ReLU too (Keras's default whatever the activation: one rule for every net, so changing
the activation changes nothing else); each run draws its weights from its own
``torch.Generator``, so run r's initial network does not depend on which other runs
share the stack.

Layout of one run's P parameters (plain, L hidden layers): ``W1 (in, H) | b1 (H) | ... |
WL (H, H) | bL (H) | W(L+1) (H, A) | b(L+1) (A)``; at L = 1 ``W1 | b1 | W2 | b2``.
Dueling: ``W1 | b1 | ... | W(L-1) | b(L-1)`` (shared, H wide), ``WL (in_L, 2H) | bL (2H)
| Wv (H, 1) | bv (1) | Wa (H, A) | ba (A)``, where the first H units of layer L are the
value stream and the last H the advantage stream (two separate layers stored side by
side: they share no weight, so this is exactly two streams, computed in one matrix
product); at L = 1, ``W1 (in, 2H) | b1 (2H) | Wv | bv | Wa | ba``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from baselines.learning.config import ACTIVATIONS
from ffire_marl.core import N_ACTIONS


@dataclass
class ForwardCache:
    """What :meth:`StackedMLP.backward` needs from a forward pass."""

    x: torch.Tensor  # (R, B, in) input
    h: torch.Tensor  # (R, B, hidden_total) activations of the last hidden layer
    trunk: tuple[torch.Tensor, ...] = ()  # activations of hidden layers 1..L-1


class FlatLayout:
    """Named parameter blocks of R stacked runs in one flat ``(R, P)`` tensor, in order;
    :meth:`views` cuts any tensor of that layout into named views (cached for the
    long-lived ones). A net sets its blocks with :meth:`_set_layout` and says how each is
    viewed with :meth:`_view_shape`."""

    def _set_layout(self, shapes: list[tuple[str, tuple[int, ...]]]) -> None:
        self.shapes = dict(shapes)
        self.offsets: dict[str, tuple[int, int]] = {}
        o = 0
        for name, shape in shapes:
            n = math.prod(shape)
            self.offsets[name] = (o, o + n)
            o += n
        self.n_params = o
        # views of long-lived tensors (online/target/gradient) are cut once
        self._views: dict = {}

    def _view_shape(self, name: str, shape: tuple[int, ...]) -> tuple[int, ...]:
        """The shape (after the run axis) block ``name`` is viewed with."""
        return shape

    def zeros(self, n_runs: int | None = None) -> torch.Tensor:
        return torch.zeros(self.n_runs if n_runs is None else n_runs, self.n_params)

    def views(self, flat: torch.Tensor) -> dict[str, torch.Tensor]:
        """Named views of a ``(R, P)`` tensor (see :meth:`_view_shape`)."""
        key = id(flat)
        cached = self._views.get(key)
        if cached is not None and cached[0] is flat:
            return cached[1]
        out = self.cut(flat)
        if len(self._views) > 16:
            self._views.clear()
        self._views[key] = (flat, out)
        return out

    def single_run(self) -> "FlatLayout":
        """This net's shapes for one run (:meth:`run_q_function`'s)."""
        raise NotImplementedError

    def run_q_function(self, params: torch.Tensor, r: int):
        """Run r's Q-function alone, ``q(x (n, inputs) float32 ndarray) -> (n, A)
        ndarray``, on a copy of its parameters (row r of ``params``)."""
        net = self.single_run()
        row = params[r].reshape(1, -1).contiguous().clone()

        def q(x: np.ndarray) -> np.ndarray:
            with torch.no_grad():
                return net.q_values(row, torch.from_numpy(x).reshape(1, len(x), -1))[0].numpy()

        return q

    def cut(self, flat: torch.Tensor) -> dict[str, torch.Tensor]:
        """:meth:`views` without the cache (for a tensor that lives one call)."""
        if flat.dim() != 2 or flat.shape[1] != self.n_params:
            raise ValueError(f"expected an (R, {self.n_params}) tensor, got {tuple(flat.shape)}")
        R = flat.shape[0]
        return {name: flat[:, a:b].view(R, *self._view_shape(name, self.shapes[name]))
                for name, (a, b) in self.offsets.items()}


class StackedMLP(FlatLayout):
    """Shapes and maths of R stacked MLPs; the parameters live outside.

    The object holds no parameters itself: :meth:`views` cuts any ``(R, P)`` tensor
    (online weights, target weights, gradients, Adam moments) into named layer views,
    so every such tensor shares one layout.
    """

    def __init__(self, n_runs: int, n_inputs: int, hidden: int = 50, n_actions: int = N_ACTIONS,
                 dueling: bool = False, activation: str = "sigmoid", hidden_layers: int = 1):
        if n_runs < 1 or n_inputs < 1 or hidden < 1 or n_actions < 1 or hidden_layers < 1:
            raise ValueError("n_runs, n_inputs, hidden, n_actions and hidden_layers must be >= 1")
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {ACTIVATIONS}, got {activation!r}")
        self.n_runs, self.n_inputs, self.hidden = int(n_runs), int(n_inputs), int(hidden)
        self.n_actions, self.dueling = int(n_actions), bool(dueling)
        self.activation, self.hidden_layers = activation, int(hidden_layers)
        self._set_layout([(name, shape) for name, shape, _ in self._layers()])
        self.hidden_total = 2 * self.hidden if dueling else self.hidden

    def _layers(self) -> list[tuple[str, tuple[int, ...], int | None]]:
        """(block, shape, Glorot fan-out or None for a bias) in layout order."""
        D, H, A, L = self.n_inputs, self.hidden, self.n_actions, self.hidden_layers
        out = []
        for i in range(1, L + 1):
            fan_in = D if i == 1 else H
            width = 2 * H if self.dueling and i == L else H  # the two streams side by side
            out += [(f"W{i}", (fan_in, width), H), (f"b{i}", (width,), None)]
        if self.dueling:
            return out + [("Wv", (H, 1), 1), ("bv", (1,), None), ("Wa", (H, A), A),
                          ("ba", (A,), None)]
        return out + [(f"W{L + 1}", (H, A), A), (f"b{L + 1}", (A,), None)]

    # -- parameter tensors ---------------------------------------------------------------
    def _view_shape(self, name: str, shape: tuple[int, ...]) -> tuple[int, ...]:
        """Weights ``(fan_in, fan_out)``, biases ``(1, fan_out)`` (ready for ``baddbmm``)."""
        return (1,) + shape if len(shape) == 1 else shape

    def init_glorot(self, generators: list[torch.Generator]) -> torch.Tensor:
        """A fresh ``(R, P)`` parameter tensor: Glorot-uniform weights, zero biases.

        Run r draws from ``generators[r]`` only, layer by layer in the layout's order.
        Glorot uniform is U(-l, l) with l = sqrt(6 / (fan_in + fan_out)) for each Dense
        layer (for the dueling net, each stream's layers have their own fan-out: 50,
        then 1 for V and 4 for A; the split layer's two streams are drawn in one call).
        """
        if len(generators) != self.n_runs:
            raise ValueError(f"expected {self.n_runs} generators, got {len(generators)}")
        weights = [(name, shape[0], fan_out) for name, shape, fan_out in self._layers()
                   if fan_out is not None]
        flat = self.zeros()
        for r, g in enumerate(generators):
            v = self.views(flat[r:r + 1])
            for name, fan_in, fan_out in weights:
                lim = math.sqrt(6.0 / (fan_in + fan_out))
                w = torch.empty(self.shapes[name]).uniform_(-lim, lim, generator=g)
                v[name][0].copy_(w)
        return flat

    # -- maths ---------------------------------------------------------------------------
    def _activate(self, pre: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(pre) if self.activation == "sigmoid" else pre.relu_()

    def _activation_grad_(self, g_h: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """dLoss/d(pre-activation) from dLoss/dh, in place: sigmoid' = h (1 - h),
        ReLU' = [h > 0]."""
        if self.activation == "sigmoid":
            return g_h.mul_(h).mul_(1.0 - h)
        return g_h.masked_fill_(h <= 0, 0.0)

    def forward(self, params: torch.Tensor, x: torch.Tensor) -> tuple[torch.Tensor, ForwardCache]:
        """Q-values ``(R, B, A)`` for inputs ``x`` ``(R, B, in)`` float32."""
        p = self.views(params)
        L = self.hidden_layers
        hs = []
        h = x
        for i in range(1, L + 1):
            h = self._activate(torch.baddbmm(p[f"b{i}"], h, p[f"W{i}"]))
            hs.append(h)
        if self.dueling:
            H = self.hidden
            v = torch.baddbmm(p["bv"], h[:, :, :H], p["Wv"])
            a = torch.baddbmm(p["ba"], h[:, :, H:], p["Wa"])
            q = a.sub_(a.mean(dim=2, keepdim=True)).add_(v)
        else:
            q = torch.baddbmm(p[f"b{L + 1}"], h, p[f"W{L + 1}"])
        return q, ForwardCache(x=x, h=h, trunk=tuple(hs[:-1]))

    def q_values(self, params: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return self.forward(params, x)[0]

    def single_run(self) -> "StackedMLP":
        return StackedMLP(1, self.n_inputs, self.hidden, self.n_actions, self.dueling,
                          self.activation, self.hidden_layers)

    def backward(self, params: torch.Tensor, cache: ForwardCache, grad_q: torch.Tensor,
                 out: torch.Tensor | None = None) -> torch.Tensor:
        """Gradient of a loss w.r.t. the parameters, given dLoss/dQ ``(R, B, A)``.

        Writes into ``out`` (an ``(R, P)`` tensor, allocated when None) and returns it.
        Biases' gradients are sums over the batch.
        """
        if out is None:
            out = self.zeros(params.shape[0])
        p = self.views(params)
        g = self.views(out)
        L, h = self.hidden_layers, cache.h
        if self.dueling:
            H = self.hidden
            hv, ha = h[:, :, :H], h[:, :, H:]
            # Q_j = V + A_j - mean_k A_k  =>  dV = sum_j gQ_j,  dA_j = gQ_j - mean_k gQ_k
            g_v = grad_q.sum(dim=2, keepdim=True)
            g_a = grad_q - grad_q.mean(dim=2, keepdim=True)
            torch.bmm(hv.transpose(1, 2), g_v, out=g["Wv"])
            torch.sum(g_v, dim=1, keepdim=True, out=g["bv"])
            torch.bmm(ha.transpose(1, 2), g_a, out=g["Wa"])
            torch.sum(g_a, dim=1, keepdim=True, out=g["ba"])
            g_h = torch.cat((torch.bmm(g_v, p["Wv"].transpose(1, 2)),
                             torch.bmm(g_a, p["Wa"].transpose(1, 2))), dim=2)
        else:
            torch.bmm(h.transpose(1, 2), grad_q, out=g[f"W{L + 1}"])
            torch.sum(grad_q, dim=1, keepdim=True, out=g[f"b{L + 1}"])
            g_h = torch.bmm(grad_q, p[f"W{L + 1}"].transpose(1, 2))
        hs = (cache.x, *cache.trunk, h)  # hs[i] = layer i's output, hs[0] the input
        for i in range(L, 0, -1):
            g_pre = self._activation_grad_(g_h, hs[i])
            torch.bmm(hs[i - 1].transpose(1, 2), g_pre, out=g[f"W{i}"])
            torch.sum(g_pre, dim=1, keepdim=True, out=g[f"b{i}"])
            if i > 1:  # (the split layer's two streams both read the shared layer below)
                g_h = torch.bmm(g_pre, p[f"W{i}"].transpose(1, 2))
        return out
