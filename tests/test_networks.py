"""The stacked MLPs: hand-written backward vs autograd, dueling merge, Glorot init."""

import math

import numpy as np
import pytest
import torch

from baselines.learning.networks import StackedMLP
from reference import reference_module


def _params(net, seed=0, noise=0.3):
    gens = [torch.Generator().manual_seed(seed + r) for r in range(net.n_runs)]
    p = net.init_glorot(gens)
    g = torch.Generator().manual_seed(1234 + seed)
    return p + noise * torch.randn(p.shape, generator=g)  # non-zero biases too


@pytest.mark.parametrize("dueling", [False, True])
def test_forward_and_backward_match_autograd(dueling):
    R, D, H = 3, 12, 5
    net = StackedMLP(R, D, hidden=H, dueling=dueling)
    p = _params(net)
    g = torch.Generator().manual_seed(7)
    x = (torch.rand(R, 9, D, generator=g) > 0.6).float()
    q, cache = net.forward(p, x)
    grad_q = torch.randn(q.shape, generator=g)
    grad = net.backward(p, cache, grad_q)
    for r in range(R):
        ref = reference_module(net, p[r])
        qr = ref(x[r])
        torch.testing.assert_close(qr, q[r], atol=1e-6, rtol=1e-6)
        (qr * grad_q[r]).sum().backward()
        torch.testing.assert_close(ref.flat_grad(), grad[r], atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("dueling", [False, True])
def test_backward_matches_autograd_on_flat_params(dueling):
    """Autograd straight through our own forward (views of the flat tensor)."""
    net = StackedMLP(2, 7, hidden=4, dueling=dueling)
    p = _params(net, seed=3).double().requires_grad_(True)
    x = torch.rand(2, 5, 7, dtype=torch.float64)
    q, _ = net.forward(p, x)
    w = torch.randn(q.shape, dtype=torch.float64)
    (q * w).sum().backward()
    with torch.no_grad():
        q2, cache = net.forward(p.detach(), x)
        mine = net.backward(p.detach(), cache, w, out=torch.zeros_like(p))
    torch.testing.assert_close(mine, p.grad, atol=1e-12, rtol=1e-10)


def test_dueling_mean_subtraction():
    net = StackedMLP(1, 3, hidden=2, dueling=True)
    p = net.zeros()
    v = net.views(p)
    v["bv"][0, 0, 0] = 10.0                        # V = 10 (weights zero)
    v["ba"][0, 0] = torch.tensor([1.0, 2.0, 3.0, 6.0])  # A, mean 3
    q = net.q_values(p, torch.rand(1, 4, 3))
    # Q = V + A - mean(A) = 10 + [-2, -1, 0, 3]
    torch.testing.assert_close(q, torch.tensor([8.0, 9.0, 10.0, 13.0]).expand(1, 4, 4))
    # adding a constant to every advantage changes nothing
    v["ba"][0, 0] += 100.0
    torch.testing.assert_close(net.q_values(p, torch.rand(1, 4, 3)), q)


def test_glorot_init_and_per_run_independence():
    D, H = 300, 50
    for dueling in (False, True):
        net = StackedMLP(3, D, hidden=H, dueling=dueling)
        p = net.init_glorot([torch.Generator().manual_seed(s) for s in (5, 6, 7)])
        v = net.views(p)
        lim1 = math.sqrt(6 / (D + H))
        assert v["W1"].abs().max() <= lim1 and v["W1"].abs().max() > 0.9 * lim1
        for b in ("b1", "bv", "ba") if dueling else ("b1", "b2"):
            assert torch.all(v[b] == 0)
        if dueling:
            assert v["Wv"].abs().max() <= math.sqrt(6 / (H + 1))
            assert v["Wa"].abs().max() <= math.sqrt(6 / (H + 4))
        else:
            assert v["W2"].abs().max() <= math.sqrt(6 / (H + 4))
        # run r's weights depend on its own generator only
        single = StackedMLP(1, D, hidden=H, dueling=dueling)
        p1 = single.init_glorot([torch.Generator().manual_seed(6)])
        assert torch.equal(p1[0], p[1])


def test_views_share_memory_and_reject_bad_shapes():
    net = StackedMLP(2, 4, hidden=3)
    p = net.zeros()
    net.views(p)["b2"][1, 0, 2] = 5.0
    assert p[1, net.offsets["b2"][0] + 2] == 5.0
    assert net.n_params == 4 * 3 + 3 + 3 * 4 + 4
    with pytest.raises(ValueError):
        net.views(torch.zeros(2, net.n_params + 1))


@pytest.mark.parametrize("hidden", [25, 50])
def test_the_dueling_head_draws_each_layer_as_keras_dense_does(hidden):
    """Keras ``Dense`` layers, ``glorot_uniform`` kernels and zero biases, each with its own
    fan-in and fan-out: the value and advantage streams (N² planes x 3 -> hidden) and their
    outputs (hidden -> 1, hidden -> 4) are each uniform on [-l, l], l = sqrt(6 / (in + out))."""
    from scipy import stats

    D, R = 300, 40
    net = StackedMLP(R, D, hidden=hidden, dueling=True)
    v = net.views(net.init_glorot([torch.Generator().manual_seed(s) for s in range(R)]))
    layers = {"value stream": (v["W1"][:, :, :hidden], D, hidden),
              "advantage stream": (v["W1"][:, :, hidden:], D, hidden),
              "value output": (v["Wv"], hidden, 1), "advantage output": (v["Wa"], hidden, 4)}
    for name, (w, fan_in, fan_out) in layers.items():
        lim = math.sqrt(6 / (fan_in + fan_out))
        x = w.reshape(-1).double().numpy()
        assert np.abs(x).max() <= lim, name
        assert stats.kstest(x, stats.uniform(-lim, 2 * lim).cdf).pvalue > 1e-3, name
    for b in ("b1", "bv", "ba"):
        assert torch.all(v[b] == 0)
    # the two streams are drawn independently of each other
    a, b = v["W1"][:, :, :hidden].reshape(-1), v["W1"][:, :, hidden:].reshape(-1)
    assert abs(float(np.corrcoef(a.numpy(), b.numpy())[0, 1])) < 0.01
