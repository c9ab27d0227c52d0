"""The learner's modern options and DQfD's replay: Huber's loss, double Q, n-step targets,
the demos-kept replay and its demonstration flags, the large-margin loss, and old states.

Each gradient is checked against autograd on the same loss written out in plain torch;
targets against hand computations on constant (bias-only) networks.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import baselines.learning.learner as learner_mod
from baselines.learning.config import LearnerConfig
from baselines.learning.learner import StackedLearner
from baselines.learning.replay import Batch, RunStreams, StackedReplay
from reference import whole_stack

GAMMA = 0.9
A = 4


def learner(algo="q", n_runs=1, D=3, **changes) -> StackedLearner:
    cfg = LearnerConfig.for_algo(algo, **{"gamma": GAMMA, "hidden": 2, **changes})
    return StackedLearner(cfg, n_runs, D, init_seeds=list(range(n_runs)))


def constant_q(lr: StackedLearner, params: torch.Tensor, values) -> None:
    """Make ``params`` (the plain MLP's) give Q(s, ·) = ``values`` whatever s."""
    params.zero_()
    lr.net.views(params)["b2"][0, 0] = torch.tensor(values, dtype=torch.float32)


def huber(e: torch.Tensor) -> torch.Tensor:
    """Huber's loss with δ = 1, written out."""
    return torch.where(e.abs() <= 1, 0.5 * e ** 2, e.abs() - 0.5)


def random_q(R, n, seed):
    g = torch.Generator().manual_seed(seed)
    return (3 * torch.randn(R, n, A, generator=g)).requires_grad_(True)


def random_batch(R, m, D, seed, agents=1, masks=False, n_step=1, demo_flags=False) -> Batch:
    rng = np.random.default_rng(seed)
    b = Batch(R, m, D, agents=agents, masks=masks, n_step=n_step, demo_flags=demo_flags)
    b.x_np[:] = rng.integers(0, 2, b.x_np.shape)
    b.r_np[:] = rng.choice([-1.0, 3.0, -2.5, 0.5], size=(R, m))
    b.nd_np[:] = rng.random((R, m)) >= 0.2
    b.a_np[:] = rng.integers(0, A, b.a_np.shape)
    b.a2_np[:] = rng.integers(0, A, b.a2_np.shape)
    if agents > 1:
        b.alive_np[:] = rng.random(b.alive_np.shape) < 0.8
        b.alive2_np[:] = b.alive_np * (rng.random(b.alive_np.shape) < 0.8)
    if masks:
        b.m2_np[:] = rng.random(b.m2_np.shape) < 0.6
    if n_step > 1:
        b.boot_steps_np[:] = rng.integers(1, n_step + 1, (R, m))
    if demo_flags:
        b.demo_np[:] = rng.random((R, m)) < 0.5
    return b


# --------------------------------------------------------------------------------------
# Huber's loss
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("target_mode", ["masked", "full"])
def test_huber_gradient_is_autograd_of_the_huber_loss(target_mode):
    R, m = 2, 6
    lr = learner(loss="huber", target_mode=target_mode)
    q = random_q(R, m, 0)
    y = 3 * torch.randn(R, m, generator=torch.Generator().manual_seed(1))
    qt_s = 3 * torch.randn(R, m, A, generator=torch.Generator().manual_seed(2))
    a = torch.randint(0, A, (R, m), generator=torch.Generator().manual_seed(3))
    if target_mode == "masked":  # each run's loss: the mean over its batch
        loss = huber(q.gather(2, a.unsqueeze(2)).squeeze(2) - y).mean(dim=1).sum()
    else:
        full = qt_s.scatter(2, a.unsqueeze(2), y.unsqueeze(2))
        loss = huber(q - full).mean(dim=(1, 2)).sum()
    (expected,) = torch.autograd.grad(loss, q)
    e = (q - qt_s.scatter(2, a.unsqueeze(2), y.unsqueeze(2))).abs()
    assert (e > 1).any() and (e < 1).any()  # both branches of Huber's loss
    got = lr.loss_grad_q(q.detach(), y, qt_s if target_mode == "full" else None, a)
    torch.testing.assert_close(got, expected)


def test_huber_vdn_gradient_is_autograd_of_the_team_huber_loss():
    R, m, K = 2, 5, 3
    lr = learner(loss="huber", mixer="vdn")
    b = random_batch(R, m, 3, 0, agents=K)
    q = random_q(R, m * K, 4)
    y = 3 * torch.randn(R, m, generator=torch.Generator().manual_seed(5))
    q_tot = (q.gather(2, b.a.unsqueeze(2)).squeeze(2) * b.alive).view(R, m, K).sum(dim=2)
    loss = huber(q_tot - y).sum() / (A * m)  # the VDN MSE's scale 1/(A m)
    (expected,) = torch.autograd.grad(loss, q)
    got = lr.vdn_grad_q(q.detach(), y, b.a, b.alive, K)
    torch.testing.assert_close(got, expected)


def test_huber_is_half_the_mse_gradient_within_the_unit_interval_and_clipped_beyond():
    mse, hub = learner(target_mode="masked"), learner(target_mode="masked", loss="huber")
    q = torch.zeros(1, 3, A)
    y, a = torch.tensor([[0.5, 4.0, -7.0]]), torch.tensor([[1, 2, 3]])
    g = hub.loss_grad_q(q, y, None, a)[0]
    torch.testing.assert_close(g[[0, 1, 2], [1, 2, 3]], torch.tensor([-0.5, -1.0, 1.0]) / 3)
    torch.testing.assert_close(g[0, 1], mse.loss_grad_q(q, y, None, a)[0, 0, 1] / 2)


# --------------------------------------------------------------------------------------
# double Q
# --------------------------------------------------------------------------------------
def test_double_q_takes_the_online_argmax_and_reads_the_target_value():
    lr = learner(double_q=True)
    constant_q(lr, lr.target, [1.0, 2.0, 3.0, 4.0])
    constant_q(lr, lr.online, [0.0, 5.0, 1.0, -1.0])  # online best: move 1
    b = random_batch(1, 3, 3, 0)
    b.r_np[0], b.nd_np[0] = [1.0, -1.0, 5.0], [1.0, 1.0, 0.0]
    y, _ = lr.td_targets(b)
    torch.testing.assert_close(y[0], torch.tensor([1 + GAMMA * 2, -1 + GAMMA * 2, 5.0]))
    plain = learner()  # the plain max: Q_target's best, 4
    plain.target.copy_(lr.target)
    torch.testing.assert_close(plain.td_targets(b)[0][0],
                               torch.tensor([1 + GAMMA * 4, -1 + GAMMA * 4, 5.0]))


def test_double_q_under_masks_takes_the_best_allowed_online_move():
    lr = learner(double_q=True, action_mask=True)
    constant_q(lr, lr.target, [1.0, 2.0, 3.0, 4.0])
    constant_q(lr, lr.online, [0.0, 5.0, 1.0, -1.0])
    b = random_batch(1, 3, 3, 0, masks=True)
    b.r_np[0], b.nd_np[0] = 0.0, 1.0
    b.m2_np[0] = [[1, 0, 1, 1],   # best allowed online: move 2 (1.0), target 3
                  [0, 0, 0, 0],   # none allowed: any, online best 1, target 2
                  [0, 0, 0, 1]]   # only move 3: target 4
    y, _ = lr.td_targets(b)
    torch.testing.assert_close(y[0], GAMMA * torch.tensor([3.0, 2.0, 4.0]))


@pytest.mark.parametrize("head", ["plain", "dueling"])
@pytest.mark.parametrize("masks", [False, True])
def test_double_q_target_by_hand_on_random_nets(head, masks):
    R, m, D = 2, 7, 5
    lr = learner("q" if head == "plain" else "dueling-q", R, D, double_q=True,
                 action_mask=masks, target_mode="masked")
    lr.target.copy_(learner("q" if head == "plain" else "dueling-q", R + 1, D).online[1:])
    b = random_batch(R, m, D, 3, masks=masks)
    qo, qt = lr.net.q_values(lr.online, b.s2), lr.net.q_values(lr.target, b.s2)
    expected = torch.zeros(R, m)
    for r in range(R):
        for i in range(m):
            allowed = [k for k in range(A) if not masks or b.m2_np[r, i, k]] or list(range(A))
            best = max(allowed, key=lambda k: float(qo[r, i, k]))
            expected[r, i] = b.r[r, i] + GAMMA * b.nd[r, i] * qt[r, i, best]
    torch.testing.assert_close(lr.td_targets(b)[0], expected)


def test_double_q_vdn_bootstraps_each_bulldozer_from_its_online_argmax():
    R, m, K, D = 1, 4, 2, 3
    lr = learner(mixer="vdn", double_q=True)
    constant_q(lr, lr.target, [1.0, 2.0, 3.0, 4.0])
    constant_q(lr, lr.online, [0.0, 0.0, 9.0, 1.0])  # online best: move 2, target 3
    b = random_batch(R, m, D, 1, agents=K)
    team = (b.alive2.view(R, m, K).sum(dim=2)) * 3.0
    torch.testing.assert_close(lr.vdn_targets(b), b.r + GAMMA * b.nd * team)


def test_double_q_with_sarsa_is_refused():
    with pytest.raises(ValueError, match="double_q"):
        LearnerConfig.for_algo("sarsa", double_q=True)


# --------------------------------------------------------------------------------------
# n-step targets
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("algo", ["q", "sarsa"])
def test_n_step_target_discounts_the_bootstrap_by_gamma_to_the_j(algo):
    lr = learner(algo, n_step=3)
    constant_q(lr, lr.target, [1.0, 2.0, 3.0, 4.0])
    b = random_batch(1, 4, 3, 0, n_step=3)
    b.r_np[0], b.nd_np[0] = [1.0, -1.0, 5.0, 2.0], [1.0, 1.0, 1.0, 0.0]
    b.a2_np[0], b.boot_steps_np[0] = [0, 1, 2, 3], [1, 2, 3, 2]
    boot = [4.0] * 4 if algo == "q" else [1.0, 2.0, 3.0, 4.0]
    expected = [1 + GAMMA * boot[0], -1 + GAMMA ** 2 * boot[1], 5 + GAMMA ** 3 * boot[2], 2.0]
    torch.testing.assert_close(lr.td_targets(b)[0][0], torch.tensor(expected))


@pytest.mark.parametrize("target_mode", ["full", "masked"])
@pytest.mark.parametrize("seed", range(4))
def test_the_one_step_target_is_the_old_formula_bit_for_bit(target_mode, seed):
    R, m, D = 3, 16, 12
    lr = learner("dueling-q", R, D, target_mode=target_mode, gamma=0.999)
    lr.target.add_(0.05)
    b = random_batch(R, m, D, seed)
    old = torch.addcmul(b.r, b.nd, lr.net.q_values(lr.target, b.s2).amax(dim=2), value=0.999)
    assert torch.equal(lr.td_targets(b)[0], old)


def test_n_step_with_every_j_one_matches_the_one_step_target():
    one, three = learner(n_step=1, D=6), learner(n_step=3, D=6)
    three.target.copy_(one.target.add_(0.1))
    b1, b3 = random_batch(1, 9, 6, 5), random_batch(1, 9, 6, 5, n_step=3)
    b3.boot_steps_np[:] = 1
    torch.testing.assert_close(three.td_targets(b3)[0], one.td_targets(b1)[0])
    vdn1, vdn3 = learner(mixer="vdn", D=6), learner(mixer="vdn", n_step=2, D=6)
    vdn3.target.copy_(vdn1.target)
    j1, j3 = random_batch(1, 9, 6, 5, agents=2), random_batch(1, 9, 6, 5, agents=2, n_step=2)
    j3.boot_steps_np[:] = 1
    torch.testing.assert_close(vdn3.vdn_targets(j3), vdn1.vdn_targets(j1))


def test_an_n_step_learner_refuses_a_batch_without_bootstrap_distances():
    with pytest.raises(ValueError, match="bootstrap distance"):
        learner(n_step=3).td_targets(random_batch(1, 4, 3, 0))


def transitions(T, D, seed, agents=1):
    rng = np.random.default_rng(seed)
    per = (agents,) if agents > 1 else ()
    return dict(obs=rng.integers(0, 2, (T, *per, D)), actions=rng.integers(0, A, (T, *per)),
                rewards=np.arange(T, dtype=np.float32),
                next_obs=rng.integers(0, 2, (T, *per, D)),
                next_actions=rng.integers(0, A, (T, *per)), dones=rng.random(T) < 0.2)


def test_the_replay_stores_and_gathers_the_bootstrap_distances():
    """Run 0: 40 demonstrations (ids 0..39, random j), then both runs 30 own transitions
    (ids 40.., j = 1, 2, 3, 1, ...) in a ring of 25; a transition's id is its reward."""
    D, T = 7, 40
    rp = StackedReplay(2, D, capacity=25, mode="demos-kept", n_step=3)
    steps = np.random.default_rng(0).integers(1, 4, T)
    rp.prefill(0, **transitions(T, D, 0), boot_steps=steps)
    obs = np.ones((2, D), np.int8)
    for t in range(30):
        rp.add(np.ones(2, bool), obs, np.zeros(2, np.int64), np.full(2, T + t, np.float32), obs,
               np.zeros(2, np.int64), np.zeros(2, bool), boot_steps=np.full(2, 1 + t % 3))
    b = Batch(2, 16, D, n_step=3)
    streams = RunStreams([1, 2])
    for _ in range(10):
        rp.sample_into(streams, np.ones(2, bool), b)
        ids = b.r_np.astype(int)
        want = np.where(ids < T, steps[np.minimum(ids, T - 1)], 1 + (ids - T) % 3)
        np.testing.assert_array_equal(b.boot_steps_np, want)
        assert (ids[1] >= T + 5).all()  # run 1's ring: its newest 25


def test_n_step_replay_refusals():
    D = 5
    tr = transitions(4, D, 0)
    with pytest.raises(ValueError, match="boot_steps"):
        StackedReplay(1, D, n_step=3).prefill(0, **tr)
    with pytest.raises(ValueError, match=r"1\.\.3"):
        StackedReplay(1, D, n_step=3).prefill(0, **tr, boot_steps=np.array([1, 2, 4, 1]))
    with pytest.raises(ValueError, match=r"1\.\.1"):
        StackedReplay(1, D).prefill(0, **tr, boot_steps=np.array([1, 2, 1, 1]))
    rp = StackedReplay(1, D)
    rp.prefill(0, **tr, boot_steps=np.ones(4, np.int64))  # all 1 at n = 1: fine, not stored
    assert "steps" not in rp.state_dict()
    with pytest.raises(ValueError, match="n-step replay"):
        rp.sample_into(RunStreams([0]), np.ones(1, bool), Batch(1, 2, D, n_step=3))


# --------------------------------------------------------------------------------------
# the replay modes and their demonstration flags
# --------------------------------------------------------------------------------------
def expected_ids(mode, T, adds, cap):
    """The transitions a run holds, oldest first: demos are -1..-T, own ones 1..adds."""
    demos, own = [-(i + 1) for i in range(T)], [i + 1 for i in range(adds)]
    if mode == "demos-kept":
        return demos + own[max(adds - cap, 0):]
    if mode == "implementation" and T > 0:
        return demos + own
    return (demos[max(T - cap, 0):] + own)[-cap:]


def fill(mode, Ts, adds, cap, D=5, agents=1, masks=False):
    """A replay of len(Ts) runs: run r prefilled with Ts[r] demos, then ``adds`` own
    transitions each; a transition's id is its reward, its s' mask a function of it."""
    R = len(Ts)
    rp = StackedReplay(R, D, capacity=cap, mode=mode, agents=agents, masks=masks)
    per = (agents,) if agents > 1 else ()
    mask_of = lambda ids: (np.abs(ids)[..., None] >> np.arange(A)) & 1  # noqa: E731
    extra = lambda n: {} if agents == 1 else dict(alive=np.ones((n, agents), bool),  # noqa: E731
                                                  alive2=np.ones((n, agents), bool))
    for r, T in enumerate(Ts):
        ids = -np.arange(1, T + 1)
        tr = transitions(T, D, r, agents)
        tr["rewards"] = ids.astype(np.float32)
        nm = np.broadcast_to(mask_of(ids)[:, None] if per else mask_of(ids), (T, *per, A))
        rp.prefill(r, **tr, **extra(T), next_masks=nm if masks else None)
    for t in range(adds):
        obs = np.ones((R, *per, D), np.int8)
        ids = np.full(R, t + 1)
        nm = np.broadcast_to(mask_of(ids)[:, None] if per else mask_of(ids), (R, *per, A))
        rp.add(np.ones(R, bool), obs, np.zeros((R, *per), np.int64), ids.astype(np.float32),
               obs, np.zeros((R, *per), np.int64), np.zeros(R, bool), **extra(R),
               next_masks=nm if masks else None)
    return rp


@settings(max_examples=60, deadline=None)
@given(mode=st.sampled_from(["implementation", "bounded", "demos-kept"]),
       Ts=st.lists(st.integers(0, 30), min_size=1, max_size=3), cap=st.integers(1, 20),
       adds=st.integers(0, 60), masks=st.booleans(), agents=st.sampled_from([1, 2]),
       seed=st.integers(0, 2 ** 31))
def test_held_transitions_and_demo_flags_in_every_mode(mode, Ts, cap, adds, masks, agents, seed):
    rp = fill(mode, Ts, adds, cap, agents=agents, masks=masks)
    held = rp.held_demos()
    for r, T in enumerate(Ts):
        ids = expected_ids(mode, T, adds, cap)
        np.testing.assert_array_equal(rp.r[r, rp.logical_slots(r)], ids)
        assert rp.sizes()[r] == len(ids) and held[r] == sum(i < 0 for i in ids)
    if mode == "demos-kept":
        assert rp.slots <= max(Ts) + cap  # the storage stops growing at demos + capacity
    m = int(min(rp.sizes().min(), 8))
    if m == 0:
        return
    b = Batch(len(Ts), m, rp.obs_dim, agents=agents, masks=masks, demo_flags=True)
    streams = RunStreams([seed + r for r in range(len(Ts))])
    for _ in range(3):
        rp.sample_into(streams, np.ones(len(Ts), bool), b)
        for r, T in enumerate(Ts):
            ids = b.r_np[r].astype(int)
            assert set(ids) <= set(expected_ids(mode, T, adds, cap)) and len(set(ids)) == m
            np.testing.assert_array_equal(b.demo_np[r], ids < 0)
            if masks:  # the s' masks follow their transitions through the mapping
                want = (np.abs(ids)[:, None] >> np.arange(A)) & 1
                np.testing.assert_array_equal(b.m2_np[r].reshape(m, agents, A),
                                              np.repeat(want[:, None], agents, axis=1))


def test_bounded_mode_flags_the_demonstrations_it_still_holds():
    rp = fill("bounded", [4], adds=3, cap=5)
    assert list(rp.r[0, rp.logical_slots(0)]) == [-3, -4, 1, 2, 3] and rp.held_demos()[0] == 2
    b = Batch(1, 5, 5, demo_flags=True)
    rp.sample_into(RunStreams([0]), np.ones(1, bool), b)
    np.testing.assert_array_equal(b.demo_np[0], b.r_np[0] < 0)
    assert b.demo_np[0].sum() == 2


def test_demos_kept_state_round_trips_and_goes_on_as_the_original():
    rp, twin = fill("demos-kept", [7, 3], adds=9, cap=4), fill("demos-kept", [7, 3], 9, 4)
    back = StackedReplay(2, 5, capacity=4, mode="demos-kept")
    back.load_state_dict(rp.state_dict())
    obs = np.ones((2, 5), np.int8)
    for t in range(6):
        for x in (twin, back):
            x.add(np.array([True, t % 2 == 0]), obs, np.zeros(2, np.int64),
                  np.full(2, 100 + t, np.float32), obs, np.zeros(2, np.int64), np.zeros(2, bool))
    np.testing.assert_array_equal(back.held_demos(), [7, 3])
    for r in range(2):
        np.testing.assert_array_equal(back.r[r, back.logical_slots(r)],
                                      twin.r[r, twin.logical_slots(r)])
    with pytest.raises(ValueError, match="mode"):
        StackedReplay(2, 5, capacity=4).check_state(rp.state_dict())


def test_old_replay_states_load():
    """A state saved before demonstration counts and n-step transitions: no such keys."""
    rp = fill("implementation", [6, 0], adds=4, cap=3)
    old = {k: v for k, v in rp.state_dict().items() if k not in ("demos", "n_step")}
    back = StackedReplay(2, 5, capacity=3)
    back.load_state_dict(old)
    for r in range(2):
        np.testing.assert_array_equal(back.r[r, back.logical_slots(r)],
                                      rp.r[r, rp.logical_slots(r)])
    np.testing.assert_array_equal(back.held_demos(), [0, 0])  # unknown: none flagged
    with pytest.raises(ValueError, match="n_step"):
        StackedReplay(2, 5, capacity=3, n_step=3).check_state(old)
    plain = StackedReplay(1, 5, capacity=3)
    assert set(plain.state_dict()) == {"capacity", "mode", "obs_dim", "unbounded", "count",
                                       "slots", "s", "s2", "a", "r", "a2", "done"}


def test_old_learner_states_load_into_the_modern_options():
    lr = learner()
    state = lr.state_dict()
    del state["net"]  # a state from before the CNN
    modern = learner(loss="huber", double_q=True, n_step=3, demo_margin_weight=1.0,
                     target_mode="masked")
    modern.load_state_dict(state)
    assert torch.equal(modern.online, lr.online) and torch.equal(modern.target, lr.target)


# --------------------------------------------------------------------------------------
# DQfD's large-margin loss
# --------------------------------------------------------------------------------------
def margin_loss(q, a, demo, lam, l, alive=None):
    """λ J_E written out: per row, max_a [Q + l·[a ≠ a_E]] − Q(a_E), on demo rows."""
    margins = torch.full_like(q, l).scatter(2, a.unsqueeze(2), 0.0)
    hinge = (q + margins).amax(dim=2) - q.gather(2, a.unsqueeze(2)).squeeze(2)
    m = demo.shape[1]
    w = demo.float()
    if alive is not None:
        w = w.repeat_interleave(q.shape[1] // m, dim=1) * alive
    return lam * (w * hinge).sum() / m


def test_margin_gradient_is_autograd_of_the_margin_loss():
    R, m = 2, 9
    lr = learner(demo_margin_weight=0.7, demo_margin=0.8)
    q = random_q(R, m, 6)
    g = torch.Generator().manual_seed(7)
    a, demo = torch.randint(0, A, (R, m), generator=g), torch.rand(R, m, generator=g) < 0.6
    (expected,) = torch.autograd.grad(margin_loss(q, a, demo, 0.7, 0.8), q)
    got = lr.margin_grad_q(q.detach(), a, demo)
    torch.testing.assert_close(got, expected)
    assert (got[~demo] == 0).all()


def test_margin_gradient_by_hand():
    lr = learner(demo_margin_weight=2.0, demo_margin=0.8)
    q = torch.tensor([[[0.0, 1.0, 0.5, 0.0],    # a_E 2: the margin's argmax is 1 (1.8)
                       [0.0, 2.0, 0.5, 0.0],    # a_E 1: 2 beats 0.5 + 0.8: no gradient
                       [0.0, 1.0, 0.5, 0.0]]])  # not a demonstration
    g = lr.margin_grad_q(q, torch.tensor([[2, 1, 0]]), torch.tensor([[True, True, False]]))
    expected = torch.zeros(1, 3, A)
    expected[0, 0, 1], expected[0, 0, 2] = 2.0 / 3, -2.0 / 3
    torch.testing.assert_close(g, expected)


def test_vdn_margin_gradient_is_autograd_on_the_living_bulldozers_rows():
    R, m, K = 2, 5, 3
    lr = learner(mixer="vdn", demo_margin_weight=0.5)
    b = random_batch(R, m, 3, 2, agents=K, demo_flags=True)
    q = random_q(R, m * K, 8)
    loss = margin_loss(q, b.a, b.demo, 0.5, 0.8, alive=b.alive)
    (expected,) = torch.autograd.grad(loss, q)
    torch.testing.assert_close(lr.margin_grad_q(q.detach(), b.a, b.demo, b.alive), expected)


def td_loss(lr: StackedLearner, q, y, qt_s, a):
    """The TD loss written out (one run's mean over its batch, runs summed)."""
    ai = a.unsqueeze(2)
    ell = huber if lr.config.loss == "huber" else (lambda e: e ** 2)
    if lr.config.target_mode == "full":
        return ell(q - qt_s.scatter(2, ai, y.unsqueeze(2))).mean(dim=(1, 2)).sum()
    return ell(q.gather(2, ai).squeeze(2) - y).mean(dim=1).sum()


@pytest.mark.parametrize("target_mode", ["full", "masked"])
@pytest.mark.parametrize("loss", ["mse", "huber"])
def test_the_update_descends_the_td_loss_plus_lambda_times_the_margin_loss(target_mode, loss):
    R, m, D = 2, 8, 6
    lr = learner("dueling-q", R, D, target_mode=target_mode, loss=loss, double_q=True,
                 n_step=3, demo_margin_weight=0.4, action_mask=True)
    lr.target.add_(0.3)
    b = random_batch(R, m, D, 9, masks=True, n_step=3, demo_flags=True)
    gq, _ = lr._grad_q(lr.online, lr.target, b)
    q = lr.net.q_values(lr.online, b.s).requires_grad_(True)
    y, qt_s = lr.td_targets(b)
    total = td_loss(lr, q, y, qt_s, b.a) + margin_loss(q, b.a, b.demo, 0.4, 0.8)
    (expected,) = torch.autograd.grad(total, q)
    torch.testing.assert_close(gq, expected)


def test_the_vdn_update_descends_the_team_loss_plus_the_margin_loss():
    R, m, K, D = 2, 6, 2, 6
    lr = learner("q", R, D, mixer="vdn", loss="huber", double_q=True, n_step=2,
                 demo_margin_weight=0.3)
    b = random_batch(R, m, D, 4, agents=K, n_step=2, demo_flags=True)
    gq, _ = lr._grad_q(lr.online, lr.target, b)
    q = lr.net.q_values(lr.online, b.s).requires_grad_(True)
    q_tot = (q.gather(2, b.a.unsqueeze(2)).squeeze(2) * b.alive).view(R, m, K).sum(dim=2)
    total = huber(q_tot - lr.vdn_targets(b)).sum() / (A * m) + margin_loss(
        q, b.a, b.demo, 0.3, 0.8, alive=b.alive)
    (expected,) = torch.autograd.grad(total, q)
    torch.testing.assert_close(gq, expected)


def test_a_margin_learner_refuses_a_batch_without_demo_flags():
    lr = learner(demo_margin_weight=1.0)
    with pytest.raises(ValueError, match="demo_flags"):
        lr.update(random_batch(1, 4, 3, 0), np.ones(1, bool))


@pytest.mark.parametrize("mixer", ["none", "vdn"])
def test_modern_updates_on_segments_round_exactly_as_the_whole_stack(mixer, monkeypatch):
    R, D, m = 6, 12, 8
    agents = 2 if mixer == "vdn" else 1
    masks = np.random.default_rng(0).random((5, R)) < 0.4
    masks[0] = np.arange(R) == 5
    out = []
    for split in (True, False):
        if not split:
            monkeypatch.setattr(learner_mod, "run_segments", whole_stack)
        lr = learner("q", R, D, mixer=mixer, loss="huber", double_q=True, n_step=3,
                     demo_margin_weight=0.5, action_mask=True)
        lr.target.add_(0.05)
        for step, mask in enumerate(masks):
            lr.update(random_batch(R, m, D, step, agents=agents, masks=True, n_step=3,
                                   demo_flags=True), mask)
        out.append((lr.online.clone(), lr.adam.m.clone()))
        monkeypatch.undo()
    for a, b in zip(*out):
        assert torch.equal(a, b)
    assert not torch.equal(out[0][0], learner("q", R, D).online)


def test_the_modern_preset_leaves_a_cnn_the_paper_s_mlp_only_fields():
    """--learner-preset modern --net cnn-flat works: the preset's ReLU and two layers are
    the MLP's, so a CNN keeps the defaults (given explicitly they are refused)."""
    from baselines.learning.config import learner_preset

    cnn = learner_preset("modern", "dueling-q", net="cnn-flat")
    assert (cnn.net, cnn.activation, cnn.hidden_layers, cnn.double_q) == ("cnn-flat", "sigmoid", 1, True)
    assert learner_preset("modern", "dueling-q").activation == "relu"
    assert learner_preset("modern", "sarsa").double_q is False
    with pytest.raises(ValueError, match="activation and hidden_layers are the MLP's"):
        learner_preset("modern", "q", net="cnn", activation="relu")
    with pytest.raises(ValueError, match="unknown learner preset 'fancy'"):
        learner_preset("fancy")
