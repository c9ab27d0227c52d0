"""The deeper and ReLU MLPs (``activation``, ``hidden_layers``) and the CNN-flat value net
(``net="cnn-flat"``): against plain nn.Modules run by run, run independence, per-run
Glorot init, what the flatten buys over pooling, bad inputs and wrong checkpoints, and
one learner update with each."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from baselines.learning.cnn import StackedCNN
from baselines.learning.cnn_flat import StackedCNNFlat
from baselines.learning.config import LearnerConfig
from baselines.learning.learner import LearnerStateError, StackedLearner, build_net
from baselines.learning.networks import StackedMLP

from reference import random_batch


def _activation(name: str) -> torch.nn.Module:
    return torch.nn.Sigmoid() if name == "sigmoid" else torch.nn.ReLU()


class ReferenceNet(torch.nn.Module):
    """One run of a stacked net as plain torch layers: ``trunk`` (an nn.Sequential), then
    either ``head`` (plain) or ``value`` and ``advantage`` (dueling), merged as
    Q = V + A − mean A. ``links`` ties each layer's weight and bias to the stacked
    layout: (weight block, bias block, columns, layer)."""

    def __init__(self, trunk, head=None, value=None, advantage=None, links=()):
        super().__init__()
        self.trunk, self.head, self.value, self.advantage = trunk, head, value, advantage
        self.links = list(links)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.trunk(x)
        if self.head is not None:
            return self.head(f)
        a = self.advantage(f)
        return self.value(f) + a - a.mean(dim=1, keepdim=True)

    def load_row(self, net, row: torch.Tensor) -> "ReferenceNet":
        v = net.views(row.detach().reshape(1, -1).clone())
        with torch.no_grad():
            for w, b, cols, layer in self.links:
                layer.weight.copy_(_to_layer(v[w][0][..., cols], layer.weight))
                layer.bias.copy_(v[b][0].reshape(-1)[cols])
        return self

    def flat_grad(self, net) -> torch.Tensor:
        """The layers' ``.grad`` in the stacked layout, shape (P,)."""
        out = net.zeros(1)
        g = net.views(out)
        for w, b, cols, layer in self.links:
            g[w][0][..., cols] = _to_block(layer.weight.grad, g[w][0][..., cols])
            g[b][0].reshape(-1)[cols] = layer.bias.grad
        return out[0]


def _to_layer(block: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """A stacked block as the layer's weight: dense blocks are (in, out), nn.Linear's
    (out, in); conv kernels have one shape in both."""
    return block.T if weight.dim() == 2 else block


def _to_block(weight: torch.Tensor, block: torch.Tensor) -> torch.Tensor:
    return weight.T if weight.dim() == 2 else weight.reshape(block.shape)


def reference_mlp(net: StackedMLP, row: torch.Tensor) -> ReferenceNet:
    """Run ``row``'s MLP (copied) as nn.Linear layers; also the speed benchmark's."""
    D, H, A, L = net.n_inputs, net.hidden, net.n_actions, net.hidden_layers
    every = slice(None)
    layers, links = [], []
    n_shared = L - 1 if net.dueling else L
    for i in range(1, n_shared + 1):
        lin = torch.nn.Linear(D if i == 1 else H, H)
        layers += [lin, _activation(net.activation)]
        links.append((f"W{i}", f"b{i}", every, lin))
    trunk = torch.nn.Sequential(*layers)
    if not net.dueling:
        out = torch.nn.Linear(H, A)
        links.append((f"W{L + 1}", f"b{L + 1}", every, out))
        return ReferenceNet(trunk, head=out, links=links).load_row(net, row)
    fan_in = D if L == 1 else H
    streams = {}
    for name, cols, (w, b, n_out) in (("value", slice(0, H), ("Wv", "bv", 1)),
                                      ("advantage", slice(H, 2 * H), ("Wa", "ba", A))):
        hid, out = torch.nn.Linear(fan_in, H), torch.nn.Linear(H, n_out)
        streams[name] = torch.nn.Sequential(hid, _activation(net.activation), out)
        links += [(f"W{L}", f"b{L}", cols, hid), (w, b, every, out)]
    return ReferenceNet(trunk, **streams, links=links).load_row(net, row)


def reference_cnn_flat(net: StackedCNNFlat, row: torch.Tensor) -> ReferenceNet:
    """Run ``row``'s CNN-flat (copied) as an nn.Sequential of Conv2d, Flatten and Linear
    layers on ``(B, C, S, S)`` images; also the speed benchmark's."""
    (c1, c2), H, A, every = net.channels, net.hidden, net.n_actions, slice(None)
    conv1 = torch.nn.Conv2d(net.n_planes, c1, 3, padding=1)
    conv2 = torch.nn.Conv2d(c1, c2, 3, stride=2, padding=1)
    dense = torch.nn.Linear(net.n_features, H)
    trunk = torch.nn.Sequential(conv1, torch.nn.ReLU(), conv2, torch.nn.ReLU(),
                                torch.nn.Flatten(), dense, torch.nn.ReLU())
    links = [("K1", "b1", every, conv1), ("K2", "b2", every, conv2), ("W3", "b3", every, dense)]
    if not net.dueling:
        head = torch.nn.Linear(H, A)
        links.append(("W4", "b4", every, head))
        return ReferenceNet(trunk, head=head, links=links).load_row(net, row)
    value, advantage = torch.nn.Linear(H, 1), torch.nn.Linear(H, A)
    links += [("W4", "b4", slice(0, 1), value), ("W4", "b4", slice(1, 1 + A), advantage)]
    return ReferenceNet(trunk, value=value, advantage=advantage, links=links).load_row(net, row)


def _params(net, seed: int = 0, noise: float = 0.1) -> torch.Tensor:
    p = net.init_glorot([torch.Generator().manual_seed(seed + r) for r in range(net.n_runs)])
    return p + noise * torch.randn(p.shape, generator=torch.Generator().manual_seed(99 + seed))


def _inputs(R: int, B: int, D: int, seed: int) -> torch.Tensor:
    return (torch.rand(R, B, D, generator=torch.Generator().manual_seed(seed)) < 0.3).float()


MLP_CASES = [(act, L, dueling) for act in ("sigmoid", "relu") for L in (1, 2, 3)
             for dueling in (False, True)]


def _mlp(R, act, L, dueling, D=20, H=6):
    return StackedMLP(R, D, hidden=H, dueling=dueling, activation=act, hidden_layers=L)


def _flat(R, dueling, C=3, S=7, H=10):
    return StackedCNNFlat(R, C, C * S * S, hidden=H, dueling=dueling)


# --------------------------------------------------------------------------------------
# against nn.Modules
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("act,L,dueling", MLP_CASES)
def test_mlp_q_values_and_gradients_match_nn_modules(act, L, dueling):
    R, B = 3, 7
    net = _mlp(R, act, L, dueling)
    p = _params(net, noise=0.3)
    x = _inputs(R, B, net.n_inputs, seed=L)
    q, cache = net.forward(p, x)
    grad_q = torch.randn(q.shape, generator=torch.Generator().manual_seed(7))
    grad = net.backward(p, cache, grad_q)
    for r in range(R):
        ref = reference_mlp(net, p[r])
        qr = ref(x[r])
        torch.testing.assert_close(qr, q[r], atol=1e-6, rtol=1e-5)
        (qr * grad_q[r]).sum().backward()
        torch.testing.assert_close(ref.flat_grad(net), grad[r], atol=1e-6, rtol=1e-5)


@pytest.mark.parametrize("act,L,dueling", [c for c in MLP_CASES if c[1] > 1 or c[0] == "relu"])
def test_mlp_backward_matches_autograd_through_its_own_forward(act, L, dueling):
    """In float64, so the hand-written backward is checked to 1e-10, not to float32's
    rounding (ReLU's kink has measure zero on random inputs)."""
    net = _mlp(2, act, L, dueling, D=9, H=5)
    p = _params(net, seed=3, noise=0.3).double().requires_grad_(True)
    x = torch.rand(2, 6, 9, dtype=torch.float64)
    q, _ = net.forward(p, x)
    w = torch.randn(q.shape, dtype=torch.float64)
    (q * w).sum().backward()
    with torch.no_grad():
        _, cache = net.forward(p.detach(), x)
        mine = net.backward(p.detach(), cache, w, out=torch.zeros_like(p))
    torch.testing.assert_close(mine, p.grad, atol=1e-12, rtol=1e-10)


@pytest.mark.parametrize("dueling", [False, True])
@pytest.mark.parametrize("C,S", [(3, 7), (9, 8), (4, 13)])  # an even side too
def test_cnn_flat_q_values_and_gradients_match_nn_modules(dueling, C, S):
    R, B = 3, 5
    net = StackedCNNFlat(R, C, C * S * S, hidden=12, dueling=dueling)
    assert net.flat_side == math.ceil(S / 2)
    p = _params(net)
    x = _inputs(R, B, net.n_inputs, seed=S)
    q, cache = net.forward(p, x)
    grad_q = torch.randn(q.shape, generator=torch.Generator().manual_seed(7))
    grad = net.backward(p, cache, grad_q)
    assert not p.requires_grad and q.grad_fn is None  # the graph stays in the cache
    torch.testing.assert_close(net.q_values(p, x), q, atol=0, rtol=0)
    torch.testing.assert_close(net.q_values(p, x.view(R, B, C, S, S)), q, atol=0, rtol=0)
    for r in range(R):
        ref = reference_cnn_flat(net, p[r])
        qr = ref(x[r].view(B, C, S, S))
        torch.testing.assert_close(qr, q[r], atol=1e-6, rtol=1e-5)
        (qr * grad_q[r]).sum().backward()
        torch.testing.assert_close(ref.flat_grad(net), grad[r], atol=1e-5, rtol=1e-5)


def test_cnn_flat_dueling_merge_and_backward_into_a_given_gradient():
    net = _flat(1, dueling=True)
    p = net.zeros()
    v = net.views(p)
    v["b4"][0, 0] = torch.tensor([10.0, 1.0, 2.0, 3.0, 6.0])  # V = 10, A mean 3 (weights 0)
    x = _inputs(1, 4, net.n_inputs, seed=0)
    torch.testing.assert_close(net.q_values(p, x), torch.tensor([8.0, 9, 10, 13]).expand(1, 4, 4))
    net2 = _flat(2, dueling=False)
    p2 = _params(net2)
    out = torch.full((4, net2.n_params), 7.0)
    q, cache = net2.forward(p2, _inputs(2, 4, net2.n_inputs, seed=1))
    assert net2.backward(p2, cache, torch.ones_like(q), out=out[1:3]) is not None
    assert torch.all(out[0] == 7.0) and torch.all(out[3] == 7.0)
    assert not torch.any(out[1:3] == 7.0)


# --------------------------------------------------------------------------------------
# run independence and init
# --------------------------------------------------------------------------------------
def _alone_and_stacked(make, R=5, B=6, seed=0):
    """(run r's Q and gradient in a stack of R; computed in stacks [lo, hi)) for a few
    windows, bit for bit."""
    net = make(R)
    p = _params(net, seed=seed)
    x = _inputs(R, B, net.n_inputs, seed=seed)
    gq = torch.randn(R, B, net.n_actions, generator=torch.Generator().manual_seed(seed))
    q, cache = net.forward(p, x)
    grad = net.backward(p, cache, gq)
    for lo, hi in [(0, 1), (2, 3), (4, 5), (0, 2), (3, 5), (1, 4)]:
        sub = make(hi - lo)
        qs, cs = sub.forward(p[lo:hi], x[lo:hi])
        assert torch.equal(qs, q[lo:hi]), (lo, hi)
        assert torch.equal(sub.backward(p[lo:hi], cs, gq[lo:hi]), grad[lo:hi]), (lo, hi)


@pytest.mark.parametrize("act,L,dueling", [c for c in MLP_CASES if c[1] > 1 or c[0] == "relu"])
def test_an_mlp_runs_values_and_gradient_do_not_depend_on_the_stack(act, L, dueling):
    _alone_and_stacked(lambda R: _mlp(R, act, L, dueling, D=40, H=16))


@pytest.mark.parametrize("dueling", [False, True])
@pytest.mark.parametrize("C,S", [(3, 7), (9, 13), (5, 27)])
def test_a_cnn_flat_runs_values_and_gradient_do_not_depend_on_the_stack(dueling, C, S):
    """Bit for bit, one run alone as in a stack: the convolutions run run by run (no
    grouped convolution, whose rounding depends on the groups), and the dueling head is
    one product (cnn_flat.py's docstring)."""
    _alone_and_stacked(lambda R: StackedCNNFlat(R, C, C * S * S, hidden=16, dueling=dueling),
                       B=4)


def _glorot_ok(w: torch.Tensor, fan_in: int, fan_out: int) -> bool:
    lim = math.sqrt(6 / (fan_in + fan_out))
    return 0.8 * lim < float(w.abs().max()) <= lim


@pytest.mark.parametrize("dueling", [False, True])
@pytest.mark.parametrize("act", ["sigmoid", "relu"])
def test_a_deep_mlps_init_is_glorot_per_layer_per_run_biases_zero(act, dueling):
    D, H, L = 60, 40, 3
    net = StackedMLP(3, D, hidden=H, dueling=dueling, activation=act, hidden_layers=L)
    p = net.init_glorot([torch.Generator().manual_seed(s) for s in (5, 6, 7)])
    v = net.views(p)
    assert _glorot_ok(v["W1"], D, H) and _glorot_ok(v["W2"], H, H)
    if dueling:
        assert v["W3"].shape == (3, H, 2 * H) and _glorot_ok(v["W3"], H, H)
        assert _glorot_ok(v["Wv"], H, 1) and _glorot_ok(v["Wa"], H, 4)
        biases = ("b1", "b2", "b3", "bv", "ba")
    else:
        assert _glorot_ok(v["W3"], H, H) and _glorot_ok(v["W4"], H, 4)
        biases = ("b1", "b2", "b3", "b4")
    assert set(net.offsets) == {b.replace("b", "W", 1) for b in biases} | set(biases)
    for b in biases:
        assert torch.all(v[b] == 0)
    single = StackedMLP(1, D, hidden=H, dueling=dueling, activation=act, hidden_layers=L)
    assert torch.equal(single.init_glorot([torch.Generator().manual_seed(6)])[0], p[1])
    # the activation changes no weight: one init rule
    other = StackedMLP(1, D, hidden=H, dueling=dueling, hidden_layers=L,
                       activation="relu" if act == "sigmoid" else "sigmoid")
    assert torch.equal(other.init_glorot([torch.Generator().manual_seed(6)])[0], p[1])


def test_one_hidden_layer_keeps_the_papers_layout():
    for dueling, names in ((False, ["W1", "b1", "W2", "b2"]),
                           (True, ["W1", "b1", "Wv", "bv", "Wa", "ba"])):
        for act in ("sigmoid", "relu"):
            net = StackedMLP(2, 30, hidden=7, dueling=dueling, activation=act)
            assert list(net.offsets) == names
    two = dict(hidden=7, hidden_layers=2)
    assert StackedMLP(1, 30, **two).n_params == 30 * 7 + 7 + 7 * 7 + 7 + 7 * 4 + 4
    assert StackedMLP(1, 30, dueling=True, **two).n_params == \
        30 * 7 + 7 + 7 * 14 + 14 + 7 + 1 + 7 * 4 + 4


@pytest.mark.parametrize("dueling", [False, True])
def test_cnn_flat_init_is_glorot_per_layer_per_run_biases_zero(dueling):
    C, S, H = 4, 9, 30
    net = StackedCNNFlat(3, C, C * S * S, hidden=H, dueling=dueling)
    assert net.n_features == 32 * 5 * 5
    p = net.init_glorot([torch.Generator().manual_seed(s) for s in (5, 6, 7)])
    v = net.views(p)
    assert _glorot_ok(v["K1"], 9 * C, 9 * 16) and _glorot_ok(v["K2"], 9 * 16, 9 * 32)
    assert _glorot_ok(v["W3"], 800, H)
    if dueling:
        assert _glorot_ok(v["W4"][..., :1], H, 1) and _glorot_ok(v["W4"][..., 1:], H, 4)
    else:
        assert _glorot_ok(v["W4"], H, 4)
    for b in ("b1", "b2", "b3", "b4"):
        assert torch.all(v[b] == 0)
    single = StackedCNNFlat(1, C, C * S * S, hidden=H, dueling=dueling)
    assert torch.equal(single.init_glorot([torch.Generator().manual_seed(6)])[0], p[1])
    k1 = 16 * C * 9 + 16
    assert net.n_params == k1 + 4640 + 800 * H + H + (H * 5 + 5 if dueling else H * 4 + 4)


# --------------------------------------------------------------------------------------
# what the flatten is for
# --------------------------------------------------------------------------------------
def test_cnn_flat_localizes_where_the_pooled_cnn_cannot():
    """A 2x2 fire moved inside a zero-bordered 13x13 image (a circular shift that wraps
    nothing): the pooled CNN's mean over the maps sees the same patterns, so the same Q
    (up to the order of the sums); the CNN-flat's dense layer sees them elsewhere."""
    C, S = 3, 13
    image = torch.zeros(1, 1, C, S, S)
    image[..., 1, 4:6, 4:6] = 1.0  # plane 1 (burning)
    moved = torch.roll(image, shifts=(2, 3), dims=(3, 4))
    assert moved[..., 1, 6:8, 7:9].sum() == 4 and moved.sum() == 4
    pooled = StackedCNN(1, C)
    pp = _params(pooled, noise=0.2)
    torch.testing.assert_close(pooled.q_values(pp, moved), pooled.q_values(pp, image),
                               atol=1e-6, rtol=1e-6)
    flat = StackedCNNFlat(1, C, C * S * S, hidden=16)
    pf = _params(flat, noise=0.2)
    q0, q1 = flat.q_values(pf, image), flat.q_values(pf, moved)
    assert float((q1 - q0).abs().max()) > 1e-2
    # and the pooled one is not merely blind: the moved fire against no fire
    assert float((pooled.q_values(pp, torch.zeros_like(image)) -
                  pooled.q_values(pp, image)).abs().max()) > 1e-3


# --------------------------------------------------------------------------------------
# errors
# --------------------------------------------------------------------------------------
def test_cnn_flat_refuses_inputs_that_are_not_its_square_images():
    with pytest.raises(ValueError, match="square images: 3528 inputs are not 9 planes"):
        StackedCNNFlat(1, 9, 9 * 14 * 28)  # 14 x 28: not square
    with pytest.raises(ValueError, match="square images"):
        StackedCNNFlat(1, 9, 9 * 49 + 1)
    net = _flat(2, dueling=False)  # 3 planes of 7 x 7
    p = _params(net)
    with pytest.raises(ValueError, match="3 planes of 7 x 7"):
        net.q_values(p, torch.zeros(2, 4, 3 * 9 * 9))  # another side
    with pytest.raises(ValueError, match="3 planes of 7 x 7"):
        net.forward(p, torch.zeros(2, 4, 3, 7, 8))
    with pytest.raises(ValueError, match="n_planes"):
        build_net(LearnerConfig(net="cnn-flat"), 1, 147)
    with pytest.raises(ValueError, match="activation must be one of"):
        StackedMLP(1, 4, activation="tanh")
    with pytest.raises(ValueError, match="hidden_layers"):
        StackedMLP(1, 4, hidden_layers=0)


def _learner(net="mlp", R=2, C=3, S=7, **changes):
    cfg = LearnerConfig.for_algo("dueling-q", net=net, hidden=8, **changes)
    return StackedLearner(cfg, R, C * S * S, init_seeds=list(range(R)), n_planes=C)


def test_a_checkpoint_of_one_net_loaded_into_another_is_refused():
    flat, mlp, cnn = _learner("cnn-flat"), _learner(), _learner("cnn")
    deep = _learner(activation="relu", hidden_layers=2)
    for src, dst, says in ((mlp, flat, "an MLP checkpoint cannot be loaded as a CNN-flat"),
                           (cnn, flat, "a CNN checkpoint cannot be loaded as a CNN-flat"),
                           (flat, mlp, "a CNN-flat checkpoint cannot be loaded as an MLP"),
                           (flat, cnn, "a CNN-flat checkpoint cannot be loaded as a CNN"),
                           (_learner("cnn-flat", S=9), flat, "shape"),
                           (mlp, deep, "shape")):
        with pytest.raises(LearnerStateError, match=says):
            dst.load_state_dict(src.state_dict())
    twin = _learner("cnn-flat")
    twin.online.add_(1.0)
    flat.load_state_dict(twin.state_dict())
    assert torch.equal(flat.online, twin.online)


# --------------------------------------------------------------------------------------
# in the learner
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("net,changes", [
    ("mlp", dict(activation="relu", hidden_layers=2)),
    ("mlp", dict(activation="sigmoid", hidden_layers=3)),
    ("cnn-flat", {}),
])
@pytest.mark.parametrize("algo", ["q", "dueling-sarsa"])
def test_one_learner_update_with_each_new_net(net, changes, algo):
    C, S, R = 3, 7, 3
    cfg = LearnerConfig.for_algo(algo, net=net, hidden=16, **changes)
    lr = StackedLearner(cfg, R, C * S * S, init_seeds=[4, 5, 6], n_planes=C)
    kind = StackedCNNFlat if net == "cnn-flat" else StackedMLP
    assert isinstance(lr.net, kind) and lr.net.dueling == (cfg.head == "dueling")
    if net == "mlp":
        assert (lr.net.activation, lr.net.hidden_layers) == (cfg.activation, cfg.hidden_layers)
    before = lr.online.clone()
    mask = np.array([True, False, True])
    lr.update(random_batch(R, 8, C * S * S, seed=1), mask)
    assert torch.isfinite(lr.online).all()
    assert not torch.equal(lr.online[0], before[0]) and not torch.equal(lr.online[2], before[2])
    assert torch.equal(lr.online[1], before[1]) and torch.equal(lr.target, before)
    # the policy file's and evaluate's Q-function: run r alone, as in the stack
    x = random_batch(R, 5, C * S * S, seed=2).x
    q = lr.net.run_q_function(lr.online, 2)(x[2].numpy())
    torch.testing.assert_close(torch.from_numpy(q), lr.net.q_values(lr.online, x)[2],
                               atol=0, rtol=0)
