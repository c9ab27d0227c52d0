"""The stacked CNN value nets (``--net cnn``): against plain nn.Modules, run by run; run
independence; the dueling merge; two grid sizes; training, resume and the wrong-net error."""

import json
import math

import numpy as np
import pytest
import torch

from baselines.learning.cnn import StackedCNN
from baselines.learning.config import LearnerConfig
from baselines.learning.learner import LearnerStateError, StackedLearner
from baselines.learning.replay import Batch
from baselines.learning.trainer import Trainer, TrainerError
from baselines.runs.folder import CHECKPOINT, worker_dir
from ffire_marl.config import FireConfig

from reference import random_batch


class ReferenceCNN(torch.nn.Module):
    """The architecture of :class:`StackedCNN` for one run, as plain torch modules."""

    def __init__(self, n_planes: int, n_actions: int = 4, dueling: bool = False,
                 channels: tuple[int, int] = (16, 32)):
        super().__init__()
        c1, c2 = channels
        self.n_planes, self.dueling = n_planes, dueling
        self.conv1 = torch.nn.Conv2d(n_planes, c1, 3, padding=1)
        self.conv2 = torch.nn.Conv2d(c1, c2, 3, padding=1)
        if dueling:
            self.value = torch.nn.Linear(c2, 1)
            self.advantage = torch.nn.Linear(c2, n_actions)
        else:
            self.head = torch.nn.Linear(c2, n_actions)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Q-values ``(B, A)`` of flattened planes ``(B, C·N·N)`` or ``(B, C, N, N)``."""
        if x.dim() == 2:
            N = math.isqrt(x.shape[1] // self.n_planes)
            x = x.view(len(x), self.n_planes, N, N)
        f = torch.relu(self.conv2(torch.relu(self.conv1(x)))).mean(dim=(2, 3))
        if not self.dueling:
            return self.head(f)
        a = self.advantage(f)
        return self.value(f) + a - a.mean(dim=1, keepdim=True)

    def pairs(self) -> list[tuple[str, torch.Tensor, bool]]:
        """(view name, parameter, stored transposed) for every parameter."""
        out = [("K1", self.conv1.weight, False), ("b1", self.conv1.bias, False),
               ("K2", self.conv2.weight, False), ("b2", self.conv2.bias, False)]
        if self.dueling:
            return out + [("Wv", self.value.weight, True), ("bv", self.value.bias, False),
                          ("Wa", self.advantage.weight, True), ("ba", self.advantage.bias, False)]
        return out + [("W3", self.head.weight, True), ("b3", self.head.bias, False)]

    def flat_grad(self, net: StackedCNN) -> torch.Tensor:
        """The parameters' ``.grad`` in the stacked layout, shape (P,)."""
        out = net.zeros(1)
        g = net.views(out)
        for name, param, transposed in self.pairs():
            g[name][0].copy_((param.grad.T if transposed else param.grad).reshape(g[name][0].shape))
        return out[0]


def reference_cnn(net: StackedCNN, params_row: torch.Tensor) -> ReferenceCNN:
    """A plain module computing the run whose parameters are ``params_row`` (P,) (copied);
    also the speed benchmark's reference."""
    ref = ReferenceCNN(net.n_planes, net.n_actions, net.dueling, net.channels)
    v = net.views(params_row.detach().reshape(1, -1).clone())
    with torch.no_grad():
        for name, param, transposed in ref.pairs():
            w = v[name][0]
            param.copy_((w.T if transposed else w).reshape(param.shape))
    return ref


def _params(net: StackedCNN, seed: int = 0, noise: float = 0.1) -> torch.Tensor:
    p = net.init_glorot([torch.Generator().manual_seed(seed + r) for r in range(net.n_runs)])
    g = torch.Generator().manual_seed(1234 + seed)
    return p + noise * torch.randn(p.shape, generator=g)  # non-zero biases too


def _planes(R: int, B: int, C: int, N: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(R, B, C * N * N, generator=g) < 0.2).float()


# --------------------------------------------------------------------------------------
# the network
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("dueling", [False, True])
@pytest.mark.parametrize("grid,C", [(5, 3), (10, 3), (6, 5)])  # C=5: padded to 8 planes
def test_q_values_and_gradients_match_plain_modules_run_by_run(dueling, grid, C):
    R, B = 3, 6
    net = StackedCNN(R, C, dueling=dueling)
    p = _params(net)
    x = _planes(R, B, C, grid, seed=grid)
    q, cache = net.forward(p, x)
    grad_q = torch.randn(q.shape, generator=torch.Generator().manual_seed(7))
    grad = net.backward(p, cache, grad_q)
    torch.testing.assert_close(net.q_values(p, x), q, atol=0, rtol=0)
    for r in range(R):
        ref = reference_cnn(net, p[r])
        qr = ref(x[r])
        torch.testing.assert_close(qr, q[r], atol=1e-6, rtol=1e-5)
        (qr * grad_q[r]).sum().backward()
        torch.testing.assert_close(ref.flat_grad(net), grad[r], atol=1e-5, rtol=1e-5)


def test_backward_writes_into_the_given_flat_gradient():
    net = StackedCNN(2, 3)
    p = _params(net)
    out = torch.full((4, net.n_params), 7.0)
    q, cache = net.forward(p, _planes(2, 4, 3, 6, seed=1))
    assert net.backward(p, cache, torch.ones_like(q), out=out[1:3]) is not None
    assert torch.all(out[0] == 7.0) and torch.all(out[3] == 7.0)
    assert not torch.any(out[1:3] == 7.0)
    assert not p.requires_grad and q.grad_fn is None  # the graph stays in the cache


def test_parameter_count_layout_and_views():
    plain, dueling = StackedCNN(2, 3), StackedCNN(2, 3, dueling=True)
    # conv 3->16: 3·16·9 + 16 = 448; conv 16->32: 16·32·9 + 32 = 4640; heads 32·4 + 4 = 132
    assert plain.n_params == 448 + 4640 + 132 == 5220
    assert dueling.n_params == 448 + 4640 + 33 + 132 == 5253
    p = plain.zeros()
    v = plain.views(p)
    v["b3"][1, 0, 2] = 5.0
    assert p[1, plain.offsets["b3"][0] + 2] == 5.0
    assert v["K1"].shape == (2, 16, 3, 3, 3) and v["W3"].shape == (2, 32, 4)
    with pytest.raises(ValueError):
        plain.views(torch.zeros(2, plain.n_params + 1))
    with pytest.raises(ValueError, match="not 3 planes"):
        StackedCNN(1, 3, n_inputs=301)


def test_dueling_mean_subtraction():
    net = StackedCNN(1, 3, dueling=True)
    p = net.zeros()
    v = net.views(p)
    v["bv"][0, 0, 0] = 10.0  # V = 10 (weights zero)
    v["ba"][0, 0] = torch.tensor([1.0, 2.0, 3.0, 6.0])  # A, mean 3
    x = _planes(1, 4, 3, 5, seed=0)
    q = net.q_values(p, x)
    torch.testing.assert_close(q, torch.tensor([8.0, 9.0, 10.0, 13.0]).expand(1, 4, 4))
    v["ba"][0, 0] += 100.0  # adding a constant to every advantage changes nothing
    torch.testing.assert_close(net.q_values(p, x), q)


def test_one_net_runs_on_two_grid_sizes():
    net = StackedCNN(2, 3, dueling=True)
    p = _params(net, seed=5)
    for N in (10, 14):
        x = _planes(2, 5, 3, N, seed=N)
        q = net.q_values(p, x)
        assert q.shape == (2, 5, 4)
        torch.testing.assert_close(q[1], reference_cnn(net, p[1])(x[1]), atol=1e-6, rtol=1e-5)
        # flat planes and (C, N, N) planes are the same input
        torch.testing.assert_close(net.q_values(p, x.view(2, 5, 3, N, N)), q, atol=0, rtol=0)


def test_glorot_init_per_layer_and_per_run():
    net = StackedCNN(3, 3, dueling=True)
    p = net.init_glorot([torch.Generator().manual_seed(s) for s in (5, 6, 7)])
    v = net.views(p)
    for name, fan_in, fan_out in (("K1", 27, 144), ("K2", 144, 288), ("Wv", 32, 1),
                                  ("Wa", 32, 4)):
        lim = math.sqrt(6 / (fan_in + fan_out))
        assert 0.8 * lim < v[name].abs().max() <= lim, name
    for b in ("b1", "b2", "bv", "ba"):
        assert torch.all(v[b] == 0)
    single = StackedCNN(1, 3, dueling=True).init_glorot([torch.Generator().manual_seed(6)])
    assert torch.equal(single[0], p[1])  # run r's init depends on its own generator only


# --------------------------------------------------------------------------------------
# in the learner
# --------------------------------------------------------------------------------------
def _rows(b: Batch, lo: int, hi: int) -> Batch:
    out = Batch(hi - lo, b.size, b.x_np.shape[2])
    for k in ("x_np", "a_np", "r_np", "a2_np", "nd_np"):
        getattr(out, k)[:] = getattr(b, k)[lo:hi]
    return out


def _cnn_learner(algo, R, N, seeds, **changes):
    cfg = LearnerConfig.for_algo(algo, net="cnn", **changes)
    return StackedLearner(cfg, R, 3 * N * N, init_seeds=seeds, n_planes=3)


@pytest.mark.parametrize("algo", ["q", "dueling-sarsa"])
def test_a_runs_update_does_not_depend_on_the_other_runs(algo):
    R, N, m = 3, 6, 8
    stacked = _cnn_learner(algo, R, N, [10, 11, 12])
    singles = [_cnn_learner(algo, 1, N, [s]) for s in (10, 11, 12)]
    for r in range(R):
        assert torch.equal(singles[r].online[0], stacked.online[r])
    for step in range(3):
        b = random_batch(R, m, 3 * N * N, step)
        stacked.update(b, np.ones(R, bool))
        for r in range(R):
            singles[r].update(_rows(b, r, r + 1), np.ones(1, bool))
        if step == 1:
            stacked.refresh_target()
            for s in singles:
                s.refresh_target()
    for r in range(R):
        torch.testing.assert_close(singles[r].online[0], stacked.online[r], atol=1e-5, rtol=1e-4)
    assert not torch.equal(stacked.online, stacked.target)


@pytest.mark.parametrize("grid", [10, 14])
def test_updating_segments_rounds_exactly_as_the_whole_stack(grid, monkeypatch):
    """The learner computes only segments of the stack: for the CNN too that must give
    the very bits of the whole stack (so a run's results do not depend on which other
    runs are still training)."""
    import baselines.learning.learner as learner_mod
    from reference import whole_stack

    R, N, m = 6, grid, 16
    masks = np.random.default_rng(0).random((5, R)) < 0.4
    masks[0] = False
    masks[0, [2, 5]] = True  # two lone runs, the last at the edge
    assert any(learner_mod.run_segments(mask) != [(0, R)] for mask in masks)
    out = []
    for split in (True, False):
        if not split:
            monkeypatch.setattr(learner_mod, "run_segments", whole_stack)
        lr = _cnn_learner("dueling-q", R, N, list(range(R)))
        lr.target.add_(0.05)
        for step, mask in enumerate(masks):
            lr.update(random_batch(R, m, 3 * N * N, step), mask)
        out.append((lr.online.clone(), lr.adam.m.clone()))
        monkeypatch.undo()
    for a, b in zip(*out):
        assert torch.equal(a, b)


def test_the_learner_update_matches_a_module_with_torch_adam():
    """The whole step (full-vector MSE, clip, Adam) vs autograd + torch.optim.Adam."""
    N, m = 6, 6
    lr = _cnn_learner("q", 1, N, [4], adam_formula="torch", clip_value=0.01)
    ref, tgt = reference_cnn(lr.net, lr.online[0]), reference_cnn(lr.net, lr.target[0])
    opt = torch.optim.Adam(ref.parameters(), lr=lr.config.lr, eps=lr.config.adam_eps)
    for step in range(3):
        b = random_batch(1, m, 3 * N * N, 100 + step)
        lr.update(b, np.ones(1, bool))
        s, s2 = b.x[0, :m], b.x[0, m:]
        with torch.no_grad():
            target = tgt(s).clone()
            target[torch.arange(m), b.a[0]] = b.r[0] + lr.config.gamma * b.nd[0] * \
                tgt(s2).max(dim=1).values
        opt.zero_grad()
        torch.nn.functional.mse_loss(ref(s), target).backward()
        torch.nn.utils.clip_grad_value_(ref.parameters(), 0.01)
        opt.step()
    torch.testing.assert_close(reference_cnn(lr.net, lr.online[0]).conv2.weight, ref.conv2.weight,
                               atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(reference_cnn(lr.net, lr.online[0])(s), ref(s), atol=1e-4,
                               rtol=1e-4)


def test_net_is_a_validated_config_field():
    assert LearnerConfig().net == "mlp"
    d = LearnerConfig.for_algo("q").to_dict()
    del d["net"]  # a config written before the field: an MLP
    assert LearnerConfig.from_dict(d).net == "mlp"
    with pytest.raises(ValueError, match="net must be one of"):
        LearnerConfig(net="rnn")
    with pytest.raises(ValueError, match="n_planes"):
        StackedLearner(LearnerConfig(net="cnn"), 1, 300)


# --------------------------------------------------------------------------------------
# training, resume, the wrong network
# --------------------------------------------------------------------------------------
FIRE = FireConfig()


def test_a_cnn_state_loaded_as_an_mlp_names_both():
    cnn = Trainer(FIRE, LearnerConfig.for_algo("q", net="cnn"), [0, 1], episodes=2)
    mlp = Trainer(FIRE, LearnerConfig.for_algo("q"), [0, 1], episodes=2)
    for _ in range(3):
        cnn.step()
        mlp.step()
    with pytest.raises(TrainerError, match="a CNN checkpoint cannot be loaded as an MLP"):
        mlp.load_state_dict(cnn.state_dict())
    with pytest.raises(TrainerError, match="an MLP checkpoint cannot be loaded as a CNN"):
        cnn.load_state_dict(mlp.state_dict())
    old = mlp.learner.state_dict()
    del old["net"]  # a checkpoint from before the field holds an MLP
    mlp.learner.load_state_dict(old)
    with pytest.raises(LearnerStateError, match="shape"):
        Trainer(FIRE, LearnerConfig.for_algo("q", hidden=7), [0, 1], 2).learner.load_state_dict(old)


# 8x8: shorter episodes than 10x10, and a grid other than the paper's
TRAIN = ["train", "--algo", "dueling-sarsa", "--net", "cnn", "--grid-size", "8", "--demos", "2",
         "--seeds", "2", "--episodes", "5", "--workers", "1", "--checkpoint-every", "2",
         "--no-progress"]


def test_cnn_training_resumes_byte_identically(tmp_path, monkeypatch, capsys):
    """Interrupted without warning after its first checkpoint (as SIGKILL would), a CNN
    run resumes to the very bytes of an uninterrupted one."""
    from baselines import cli

    full, killed = tmp_path / "full", tmp_path / "killed"
    assert cli.main([*TRAIN, "--out", str(full)]) == 0
    step = Trainer.step

    def dies_after_the_first_checkpoint(self):
        ended = step(self)
        if self.episodes_done.min() >= 3:
            raise KeyboardInterrupt("killed")
        return ended

    monkeypatch.setattr(Trainer, "step", dies_after_the_first_checkpoint)
    assert cli.main([*TRAIN, "--out", str(killed)]) == 130
    monkeypatch.undo()
    n_killed = len((killed / "episodes.csv").read_text().splitlines())
    assert 1 <= n_killed < 1 + 2 * 5
    assert cli.main(["train", "--resume", str(killed), "--no-progress"]) == 0
    assert (killed / "episodes.csv").read_bytes() == (full / "episodes.csv").read_bytes()
    cfg = json.loads((full / "config.json").read_text())
    assert cfg["learner"]["net"] == "cnn" and cfg["learner"]["head"] == "dueling"
    from baselines.runs.checkpoint import load_checkpoint

    state = load_checkpoint(worker_dir(full, 0) / CHECKPOINT)
    assert state["config"]["learner"]["net"] == "cnn" and state["trainer"]["learner"]["net"] == "cnn"

    # the run's config edited to say MLP: its CNN checkpoint is refused, naming both
    cfg["learner"]["net"] = "mlp"
    (full / "config.json").write_text(json.dumps(cfg))
    capsys.readouterr()
    assert cli.main(["train", "--resume", str(full), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "learner.net: 'cnn' != 'mlp'" in err and "Traceback" not in err
