"""Learner (targets, loss, Adam, ε, target refresh) and the stacked replay."""

import contextlib

import numpy as np
import pytest
import torch

from baselines.learning.adam import StackedAdam
from baselines.learning.config import ALGOS, LearnerConfig
from baselines.learning.learner import StackedLearner
from reference import reference_module, replay_contents, whole_stack
from baselines.learning.replay import Batch, RunStreams, StackedReplay

GAMMA = 0.9


def _batch(D=3):
    """Three transitions by hand: r, done, a, a'."""
    b = Batch(1, 3, D)
    b.x_np[:] = np.random.default_rng(0).integers(0, 2, b.x_np.shape)
    b.r_np[0] = [1.0, -1.0, 5.0]
    b.nd_np[0] = [1.0, 1.0, 0.0]  # the third is terminal
    b.a_np[0] = [3, 0, 2]
    b.a2_np[0] = [0, 2, 1]
    return b


def _learner(algo, target_mode="full", D=3):
    cfg = LearnerConfig.for_algo(algo, gamma=GAMMA, target_mode=target_mode, hidden=2)
    lr = StackedLearner(cfg, 1, D, init_seeds=[0])
    v = lr.net.views(lr.target)
    lr.target.zero_()
    # constant target Q(s, .) = [1, 2, 3, 4] whatever s (all weights zero)
    if cfg.head == "dueling":
        v["bv"][0, 0, 0] = 2.5
        v["ba"][0, 0] = torch.tensor([-1.5, -0.5, 0.5, 1.5])  # mean 0: Q = 2.5 + A
    else:
        v["b2"][0, 0] = torch.tensor([1.0, 2.0, 3.0, 4.0])
    return lr


@pytest.mark.parametrize("algo", list(ALGOS))
def test_textbook_targets(algo):
    lr = _learner(algo)
    y, qt_s = lr.td_targets(_batch())
    if lr.config.target_rule == "q":
        # r + 0.9 * max_a' Q = r + 3.6; terminal: r
        expected = [1 + 3.6, -1 + 3.6, 5.0]
    else:
        # SARSA uses the stored a' = [0, 2, (1)]: r + 0.9 * Q(s', a') = r + 0.9 * (a' + 1)
        expected = [1 + 0.9 * 1, -1 + 0.9 * 3, 5.0]
    torch.testing.assert_close(y[0], torch.tensor(expected))
    torch.testing.assert_close(qt_s[0], torch.tensor([[1.0, 2, 3, 4]] * 3))


@pytest.mark.parametrize("algo", ["q", "dueling-sarsa"])
def test_full_vector_and_masked_loss_gradients(algo):
    lr = _learner(algo)
    b = _batch()
    y, qt_s = lr.td_targets(b)
    q = torch.tensor([[[0.0, 0.0, 0.0, 0.0]] * 3])
    g = lr.loss_grad_q(q, y, qt_s, b.a)
    # full: target = Qt(s, .) with entry a replaced by y; dL/dQ = 2 (Q - target) / (3 * 4)
    target = torch.tensor([[1.0, 2, 3, 4]] * 3)
    for i, a in enumerate([3, 0, 2]):
        target[i, a] = y[0, i]
    torch.testing.assert_close(g[0], 2 * (q[0] - target) / 12)
    # masked: only the taken action, dL/dQ(s, a) = 2 (Q(s, a) - y) / 3
    lr.config.target_mode = "masked"
    y2, qt2 = lr.td_targets(b)
    assert qt2 is None
    torch.testing.assert_close(y2, y)
    g2 = lr.loss_grad_q(q, y2, None, b.a)
    exp = torch.zeros(3, 4)
    for i, a in enumerate([3, 0, 2]):
        exp[i, a] = 2 * (0.0 - y[0, i]) / 3
    torch.testing.assert_close(g2[0], exp)


def test_epsilon_schedules():
    cfg = LearnerConfig()
    # 0.01 + 0.99 exp(-0.005 e)
    for e, want in [(0, 1.0), (1, 0.9950623544), (100, 0.6104653531), (1000, 0.0166705675)]:
        assert cfg.epsilon(e) == pytest.approx(want, abs=1e-9)
    tab = LearnerConfig(epsilon_schedule="table")
    # 0.005 + 0.995 exp(-0.01 e)
    for e, want in [(0, 1.0), (1, 0.9900995846), (100, 0.3710400440), (1000, 0.0050451729)]:
        assert tab.epsilon(e) == pytest.approx(want, abs=1e-9)
    np.testing.assert_allclose(cfg.epsilon(np.array([0, 100])), [1.0, 0.6104653531])
    # the authors' loop: episode e >= 1 ran with the epsilon of episode e - 1
    lagged = LearnerConfig(epsilon_lag=1)
    np.testing.assert_allclose(lagged.epsilon(np.array([0, 1, 101])), [1.0, 1.0, 0.6104653531])
    with pytest.raises(ValueError, match="epsilon_lag"):
        LearnerConfig(epsilon_lag=-1)


def test_config_validation():
    with pytest.raises(ValueError):
        LearnerConfig(target_rule="expected-sarsa")
    with pytest.raises(ValueError):
        LearnerConfig.for_algo("double-q")
    assert LearnerConfig.for_algo("dueling-sarsa").algo == "dueling-sarsa"
    d = LearnerConfig.for_algo("sarsa").to_dict()
    assert LearnerConfig.from_dict(d) == LearnerConfig.for_algo("sarsa")


def _random_batch(R, m, D, seed):
    rng = np.random.default_rng(seed)
    b = Batch(R, m, D)
    b.x_np[:] = rng.integers(0, 2, b.x_np.shape)
    b.r_np[:] = rng.choice([-1.0, 1000.0, -1000.0, 730.0], size=(R, m))
    b.nd_np[:] = rng.random((R, m)) >= 0.2
    b.a_np[:] = rng.integers(0, 4, (R, m))
    b.a2_np[:] = rng.integers(0, 4, (R, m))
    return b


def _slice_batch(b, r):
    out = Batch(1, b.size, b.x_np.shape[2])
    for k in ("x_np", "a_np", "r_np", "a2_np", "nd_np"):
        getattr(out, k)[:] = getattr(b, k)[r:r + 1]
    return out


@pytest.mark.parametrize("algo", list(ALGOS))
def test_stacked_update_equals_separate_updates(algo):
    R, D, m = 3, 20, 8
    cfg = LearnerConfig.for_algo(algo)
    stacked = StackedLearner(cfg, R, D, init_seeds=[10, 11, 12])
    singles = [StackedLearner(cfg, 1, D, init_seeds=[s]) for s in (10, 11, 12)]
    for r in range(R):
        assert torch.equal(singles[r].online[0], stacked.online[r])
    for step in range(4):
        b = _random_batch(R, m, D, step)
        stacked.update(b, np.ones(R, bool))
        for r in range(R):
            singles[r].update(_slice_batch(b, r), np.ones(1, bool))
        if step == 1:
            stacked.refresh_target()
            for s in singles:
                s.refresh_target()
    for r in range(R):
        torch.testing.assert_close(singles[r].online[0], stacked.online[r], atol=1e-6, rtol=1e-5)
        torch.testing.assert_close(singles[r].adam.m[0], stacked.adam.m[r], atol=1e-6, rtol=1e-5)
    assert not torch.equal(stacked.online, stacked.target)


@pytest.mark.parametrize("grid", [10, 14])
@pytest.mark.parametrize("algo", list(ALGOS))
def test_updating_segments_rounds_exactly_as_the_whole_stack(algo, grid, monkeypatch):
    """A partial mask computes only segments of the stack (views), and that must give
    the very bits the whole-stack computation gives, or results would depend on which
    runs are still training."""
    import baselines.learning.learner as learner_mod

    R, D, m = 10, 3 * grid * grid, 32
    masks = np.random.default_rng(grid).random((8, R)) < 0.3
    masks[0] = False
    masks[0, [3, 9]] = True  # two lone runs, the last at the edge
    masks[1] = np.arange(R) == 0
    for target_mode in ("full", "masked"):
        out = []
        for split in (True, False):
            if not split:
                monkeypatch.setattr(learner_mod, "run_segments", whole_stack)
            cfg = LearnerConfig.for_algo(algo, target_mode=target_mode)
            lr = StackedLearner(cfg, R, D, init_seeds=list(range(R)))
            lr.target.add_(0.05)
            for step, mask in enumerate(masks):
                lr.update(_random_batch(R, m, D, step), mask)
            out.append((lr.online.clone(), lr.adam.m.clone(), lr.adam.v.clone()))
            monkeypatch.undo()
        for a, b in zip(*out):
            assert torch.equal(a, b)


def test_run_segments_cover_the_mask_with_ranges_of_two_or_more():
    from baselines.learning.learner import run_segments

    rng = np.random.default_rng(0)
    assert run_segments(np.zeros(10, bool)) == []
    assert run_segments(np.ones(10, bool)) == [(0, 10)]
    assert run_segments(np.eye(10, dtype=bool)[9]) == [(8, 10)]
    assert run_segments(np.eye(10, dtype=bool)[0] | np.eye(10, dtype=bool)[9]) == [(0, 2), (8, 10)]
    for _ in range(300):
        R = int(rng.integers(1, 16))
        mask = rng.random(R) < rng.random()
        segs = run_segments(mask)
        covered = np.zeros(R, bool)
        for lo, hi in segs:
            assert 0 <= lo < hi <= R and (hi - lo >= 2 or R == 1)
            covered[lo:hi] = True
        assert np.all(covered[mask])
        assert all(a[1] < b[0] for a, b in zip(segs, segs[1:]))  # sorted, disjoint


def test_masked_runs_are_untouched():
    cfg = LearnerConfig.for_algo("dueling-q")
    lr = StackedLearner(cfg, 3, 10, init_seeds=[0, 1, 2])
    before = lr.online.clone()
    lr.update(_random_batch(3, 4, 10, 0), np.array([True, False, True]))
    assert torch.equal(lr.online[1], before[1])
    assert not torch.equal(lr.online[0], before[0])
    assert list(lr.adam.t) == [1, 0, 1]
    lr.refresh_target(np.array([False, True, False]))
    assert list(lr.target_refreshes) == [0, 1, 0]


@pytest.mark.parametrize("dueling", [False, True])
def test_update_matches_nn_module_and_torch_adam(dueling):
    """Our whole step (full-vector MSE, clip by value, Adam) vs autograd + torch.optim.Adam."""
    D, m = 15, 6
    algo = "dueling-q" if dueling else "q"
    cfg = LearnerConfig.for_algo(algo, adam_formula="torch", clip_value=0.01)
    lr = StackedLearner(cfg, 1, D, init_seeds=[4])
    ref = reference_module(lr.net, lr.online[0])
    tgt = reference_module(lr.net, lr.target[0])
    opt = torch.optim.Adam(ref.parameters(), lr=cfg.lr, eps=cfg.adam_eps)
    for step in range(3):
        b = _random_batch(1, m, D, 100 + step)
        lr.update(b, np.ones(1, bool))
        s, s2 = b.x[0, :m], b.x[0, m:]
        with torch.no_grad():
            target = tgt(s).clone()
            y = b.r[0] + cfg.gamma * b.nd[0] * tgt(s2).max(dim=1).values
            target[torch.arange(m), b.a[0]] = y
        opt.zero_grad()
        loss = torch.nn.functional.mse_loss(ref(s), target)  # mean over batch and 4 outputs
        loss.backward()
        torch.nn.utils.clip_grad_value_(ref.parameters(), cfg.clip_value)
        opt.step()
    ref_flat = torch.cat([p.detach().reshape(-1) for p in ref.parameters()])
    ours = reference_module(lr.net, lr.online[0])
    ours_flat = torch.cat([p.detach().reshape(-1) for p in ours.parameters()])
    torch.testing.assert_close(ours_flat, ref_flat, atol=2e-6, rtol=1e-5)


def test_keras_adam_formula():
    p = torch.tensor([[1.0, -2.0, 0.5]])
    adam = StackedAdam(p, lr=0.1, eps=1e-7, clip_value=1.0, formula="keras")
    g = torch.tensor([[0.5, -3.0, 0.0]])
    adam.step(g.clone())
    gc = g.clamp(-1, 1)
    m, v = 0.1 * gc, 0.001 * gc * gc
    lr_t = 0.1 * np.sqrt(1 - 0.999) / (1 - 0.9)
    expected = torch.tensor([[1.0, -2.0, 0.5]]) - lr_t * m / (v.sqrt() + 1e-7)
    torch.testing.assert_close(p, expected)


# --------------------------------------------------------------------------------------
# replay
# --------------------------------------------------------------------------------------
def _demo(T, D, seed):
    rng = np.random.default_rng(seed)
    return dict(obs=rng.integers(0, 2, (T, D)).astype(np.uint8), actions=rng.integers(0, 4, T),
                rewards=rng.normal(size=T).astype(np.float32),
                next_obs=rng.integers(0, 2, (T, D)).astype(np.uint8),
                next_actions=rng.integers(0, 4, T), dones=rng.random(T) < 0.1)


def test_prefill_holds_exactly_the_demos_and_grows_unbounded():
    D, cap = 13, 50
    rp = StackedReplay(2, D, capacity=cap, mode="implementation")
    demo = _demo(80, D, 0)
    rp.prefill(0, **demo)
    c = replay_contents(rp, 0)
    for k in demo:
        np.testing.assert_array_equal(c[k], demo[k])
    assert list(rp.sizes()) == [80, 0]
    # one new transition per step: run 0 (with demos) never evicts, run 1 is a FIFO
    rng = np.random.default_rng(1)
    for _ in range(60):
        o = rng.integers(0, 2, (2, D)).astype(np.int8)
        rp.add(np.ones(2, bool), o, np.zeros(2, np.int64), np.ones(2, np.float32), o,
               np.zeros(2, np.int64), np.zeros(2, bool))
    assert list(rp.sizes()) == [140, 50]
    np.testing.assert_array_equal(replay_contents(rp, 0)["obs"][:80], demo["obs"])


def test_bounded_mode_evicts_oldest():
    D, cap = 9, 30
    rp = StackedReplay(1, D, capacity=cap, mode="bounded")
    demo = _demo(40, D, 2)
    rp.prefill(0, **demo)
    assert rp.sizes()[0] == cap
    np.testing.assert_array_equal(replay_contents(rp, 0)["obs"], demo["obs"][10:])
    o = np.ones((1, D), np.int8)
    for i in range(5):
        rp.add(np.ones(1, bool), o, np.array([i]), np.zeros(1, np.float32), o, np.zeros(1, np.int64),
               np.zeros(1, bool))
    c = replay_contents(rp, 0)
    assert rp.sizes()[0] == cap
    np.testing.assert_array_equal(c["obs"][:25], demo["obs"][15:])
    np.testing.assert_array_equal(c["actions"][25:], np.arange(5))


def test_sampling_is_without_replacement_and_gathers_right_rows():
    D = 21
    rp = StackedReplay(2, D, capacity=1000)
    demo = _demo(40, D, 3)
    demo["actions"] = np.arange(40)
    rp.prefill(0, **demo)
    rp.prefill(1, **_demo(33, D, 4))
    streams = RunStreams([5, 6])
    b = Batch(2, 32, D)
    for _ in range(20):
        rp.sample_into(streams, np.ones(2, bool), b)
        idx = b.a_np[0]
        assert len(set(idx.tolist())) == 32 and idx.min() >= 0 and idx.max() < 40
        np.testing.assert_array_equal(b.x_np[0, :32], demo["obs"][idx])
        np.testing.assert_array_equal(b.x_np[0, 32:], demo["next_obs"][idx])
        np.testing.assert_array_equal(b.nd_np[0], 1 - demo["dones"][idx])
        assert len(set(b.idx[1].tolist())) == 32
    with pytest.raises(ValueError):
        StackedReplay(1, D, capacity=10).sample_into(streams, np.ones(1, bool), Batch(1, 32, D))


def test_replay_state_roundtrip():
    D = 11
    rp = StackedReplay(2, D, capacity=20)
    rp.prefill(0, **_demo(30, D, 7))
    o = np.ones((2, D), np.int8)
    rp.add(np.array([True, True]), o, np.array([1, 2]), np.zeros(2, np.float32), o,
           np.zeros(2, np.int64), np.zeros(2, bool))
    rp2 = StackedReplay(2, D, capacity=20)
    rp2.load_state_dict(rp.state_dict())
    for r in range(2):
        for k, v in replay_contents(rp, r).items():
            np.testing.assert_array_equal(replay_contents(rp2, r)[k], v)


def _subnormal_count(t: torch.Tensor) -> int:
    a = t.numpy()
    return int(((a != 0) & (np.abs(a) < np.finfo(np.float32).tiny)).sum())


@pytest.mark.parametrize("algo", ["dueling-sarsa", "q"])
def test_flushing_subnormals_leaves_training_unchanged(algo):
    """Late in a long run many Adam moments are subnormal (14 % of them by episode 3,000
    on 14x14); ``flush_denormals`` makes them cheap. Put a run into that state by hand,
    continue it with and without flushing: the episodes and weights must not change."""
    from baselines.learning.adam import flush_denormals
    from baselines.learning.trainer import Trainer
    from ffire_marl.config import FireConfig

    tr = Trainer(FireConfig(), LearnerConfig.for_algo(algo), [0, 1], 10**6, demos=5)
    for _ in range(300):
        tr.step()
    rng = np.random.default_rng(0)
    tiny = np.finfo(np.float32).tiny
    for moment in (tr.learner.adam.m, tr.learner.adam.v):
        a = moment.numpy()
        pick = rng.random(a.shape) < 0.3
        a[pick] = (rng.uniform(-1, 1, pick.sum()) * tiny).astype(np.float32)
    tr.learner.adam.v.abs_()
    state = tr.state_dict()  # clones; must not run under flushing, which would zero them
    assert _subnormal_count(state["learner"]["adam"]["m"]) > 0.25 * tr.learner.adam.m.numel()

    def continue_run(flush: bool):
        run = Trainer(FireConfig(), LearnerConfig.for_algo(algo), [0, 1], 10**6, demos=None)
        run.load_state_dict(state)
        ended = []
        with flush_denormals() if flush else contextlib.nullcontext():
            for _ in range(400):
                ended += run.step()
        return ended, run.learner.online.clone(), run.learner.adam.m.clone()

    ended, weights, m = continue_run(flush=False)
    ended_f, weights_f, m_f = continue_run(flush=True)
    assert _subnormal_count(m) > 0.01 * m.numel()  # unflushed, many survive 400 updates
    assert _subnormal_count(m_f) == 0
    assert len(ended) > 5 and ended == ended_f
    assert torch.equal(weights, weights_f)
