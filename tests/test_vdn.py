"""VDN (``mixer="vdn"``): the team's target and gradient by hand and against autograd,
dead bulldozers out of the sums, one joint transition per env step, team demonstrations
regrouped, every learner training and resuming exactly, and the refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from baselines import cli
from baselines.agents.demos import Transitions, generate_demos
from baselines.learning.config import ALGOS, LearnerConfig
from baselines.learning.learner import StackedLearner
from baselines.learning.replay import Batch, RunStreams, StackedReplay
from baselines.learning.trainer import Trainer, TrainerError, joint_demos
from ffire_marl.config import FireConfig
from test_team_learners import run, trains_and_resumes_exactly

GAMMA = 0.9
D, K, M, A = 3, 2, 4, 4
K2 = FireConfig(n_bulldozers=2, max_cycles=60)

# four joint transitions of two bulldozers: (r, nd, alive, alive2, a, a2)
#  0: both play on;  1: bulldozer 1 dies;  2: bulldozer 0 dead before, the episode ends;
#  3: bulldozer 0 dead before, 1 plays on. Masked-out actions are 3 (they would count).
ROWS = [(1.0, 1.0, (1, 1), (1, 1), (3, 0), (0, 2)),
        (-1000.0, 1.0, (1, 1), (1, 0), (1, 2), (1, 3)),
        (5.0, 0.0, (0, 1), (0, 0), (3, 2), (3, 3)),
        (-1.0, 1.0, (0, 1), (0, 1), (3, 1), (3, 3))]
# the target net's Q(s', .) is [1, 2, 3, 4] everywhere: max 4, SARSA a' + 1
Y = {"q": [1 + GAMMA * 8, -1000 + GAMMA * 4, 5.0, -1 + GAMMA * 4],
     "sarsa": [1 + GAMMA * (1 + 3), -1000 + GAMMA * 2, 5.0, -1 + GAMMA * 4]}


def joint_batch(seed: int = 0) -> Batch:
    """:data:`ROWS` as a batch of one run, random 0/1 observations."""
    b = Batch(1, M, D, agents=K)
    b.x_np[:] = np.random.default_rng(seed).integers(0, 2, b.x_np.shape)
    for q, (r, nd, alive, alive2, a, a2) in enumerate(ROWS):
        b.r_np[0, q], b.nd_np[0, q] = r, nd
        rows = slice(q * K, (q + 1) * K)
        b.alive_np[0, rows], b.alive2_np[0, rows] = alive, alive2
        b.a_np[0, rows], b.a2_np[0, rows] = a, a2
    return b


def vdn_learner(algo: str) -> StackedLearner:
    """A VDN learner with a tiny online net and a constant target net (Q = [1, 2, 3, 4])."""
    cfg = LearnerConfig.for_algo(algo, gamma=GAMMA, hidden=2, mixer="vdn")
    lr = StackedLearner(cfg, 1, D, init_seeds=[7])
    v = lr.net.views(lr.target)
    lr.target.zero_()
    if cfg.head == "dueling":
        v["bv"][0, 0, 0] = 2.5
        v["ba"][0, 0] = torch.tensor([-1.5, -0.5, 0.5, 1.5])
    else:
        v["b2"][0, 0] = torch.tensor([1.0, 2.0, 3.0, 4.0])
    return lr


def plain_torch_q(lr: StackedLearner, params: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """The net's Q (n, A) for inputs x (n, D), written out in plain torch."""
    p = {k: v[0] for k, v in lr.net.views(params).items()}
    h = torch.sigmoid(x @ p["W1"] + p["b1"])
    if not lr.net.dueling:
        return h @ p["W2"] + p["b2"]
    H = lr.net.hidden
    value = h[:, :H] @ p["Wv"] + p["bv"]
    adv = h[:, H:] @ p["Wa"] + p["ba"]
    return value + adv - adv.mean(dim=1, keepdim=True)


@pytest.mark.parametrize("algo", list(ALGOS))
def test_the_team_target_by_hand(algo):
    lr, b = vdn_learner(algo), joint_batch()
    y = lr.vdn_targets(b)
    torch.testing.assert_close(y[0], torch.tensor(Y[lr.config.target_rule]))


@pytest.mark.parametrize("algo", list(ALGOS))
def test_the_gradient_is_autograd_on_the_explicit_q_tot_loss(algo):
    lr, b = vdn_learner(algo), joint_batch()
    before = lr.online.clone()
    lr.update(b, np.ones(1, np.bool_))  # leaves the flat gradient in lr.grad
    leaf = before.clone().requires_grad_(True)
    q = plain_torch_q(lr, leaf, b.s[0]).view(M, K, A)
    alive, a = b.alive[0].view(M, K), b.a[0].view(M, K)
    q_tot = (q.gather(2, a.unsqueeze(2)).squeeze(2) * alive).sum(dim=1)
    y = torch.tensor(Y[lr.config.target_rule])
    loss = ((q_tot - y) ** 2).sum() / (A * M)  # the full-vector MSE's scale
    (expected,) = torch.autograd.grad(loss, leaf)
    torch.testing.assert_close(lr.grad, expected, rtol=1e-5, atol=1e-6)
    assert not torch.equal(lr.online, before)


def test_the_gradient_on_q_is_the_team_error_on_the_living_taken_actions():
    lr, b = vdn_learner("q"), joint_batch()
    q = torch.arange(M * K * A, dtype=torch.float32).view(1, M * K, A) / 10
    y = lr.vdn_targets(b)
    g = lr.vdn_grad_q(q, y, b.a, b.alive, K)[0].view(M, K, A)
    expected = torch.zeros(M, K, A)
    qv = q[0].view(M, K, A)
    for t, (_, _, alive, _, a, _) in enumerate(ROWS):
        q_tot = sum(float(qv[t, i, a[i]]) for i in range(K) if alive[i])
        for i in range(K):
            if alive[i]:
                expected[t, i, a[i]] = 2 * (q_tot - float(y[0, t])) / (A * M)
    torch.testing.assert_close(g, expected)


@pytest.mark.parametrize("algo", ["q", "dueling-sarsa"])
def test_a_dead_bulldozer_is_in_neither_sum(algo):
    """Changing a dead bulldozer's observations and actions changes neither the target
    nor the gradient: it is out of Q_tot (dead before) and of the next-state sum (died)."""
    ref, b = vdn_learner(algo), joint_batch()
    ref.update(b, np.ones(1, np.bool_))
    other = joint_batch(seed=1)
    other.x_np[:] = b.x_np
    dead_now, dead_next = [], []
    for t, (_, _, alive, alive2, _, _) in enumerate(ROWS):
        dead_now += [t * K + i for i in range(K) if not alive[i]]
        dead_next += [t * K + i for i in range(K) if not alive2[i]]
    rng = np.random.default_rng(5)
    for row in dead_now:
        other.x_np[0, row] = rng.integers(0, 2, D)
        other.a_np[0, row] = 0
    for row in dead_next:
        other.x_np[0, M * K + row] = rng.integers(0, 2, D)
        other.a2_np[0, row] = 0
    assert not np.array_equal(other.x_np, b.x_np)
    lr = vdn_learner(algo)
    torch.testing.assert_close(lr.vdn_targets(other), ref.vdn_targets(b))
    lr.update(other, np.ones(1, np.bool_))
    torch.testing.assert_close(lr.grad, ref.grad)
    # bulldozer 0 of transition 2 (dead before) gets no gradient on Q
    q, _ = lr.net.forward(lr.online, other.s)
    g = lr.vdn_grad_q(q, lr.vdn_targets(other), other.a, other.alive, K)
    assert not g[0, 2 * K].any() and g[0, 2 * K + 1].any()


def test_the_joint_replay_samples_whole_transitions_without_replacement():
    rp = StackedReplay(2, D, capacity=50, agents=K)
    rng = np.random.default_rng(0)
    for t in range(40):
        obs = rng.integers(0, 2, (2, K, D))
        code = np.array([[t, 100 + t], [200 + t, 300 + t]])  # actions name the rows
        alive = rng.random((2, K)) < 0.7
        rp.add(np.ones(2, np.bool_), obs, code, np.array([t, -t], np.float32), 1 - obs,
               code + 1, np.array([t % 5 == 0] * 2), alive, alive & (rng.random((2, K)) < 0.5))
    b = Batch(2, 8, D, agents=K)
    rp.sample_into(RunStreams([1, 2]), np.ones(2, np.bool_), b)
    for r in range(2):
        assert len(set(b.idx[r])) == 8
        for q, t in enumerate(b.idx[r]):
            rows = slice(q * K, (q + 1) * K)
            np.testing.assert_array_equal(b.a_np[r, rows], rp.a[r, t])
            np.testing.assert_array_equal(b.a2_np[r, rows], rp.a[r, t] + 1)
            np.testing.assert_array_equal(b.alive_np[r, rows], rp.alive[r, t])
            np.testing.assert_array_equal(b.alive2_np[r, rows], rp.alive2[r, t])
            bits = np.unpackbits(rp.s[r, t], axis=-1)[:, :D]
            np.testing.assert_array_equal(b.x_np[r, rows], bits)
            np.testing.assert_array_equal(b.x_np[r, 8 * K + q * K:8 * K + (q + 1) * K],
                                          1 - b.x_np[r, rows])
            assert b.r_np[r, q] == rp.r[r, t] and b.nd_np[r, q] == (not rp.done[r, t])
    with pytest.raises(ValueError, match="agent"):
        rp.sample_into(RunStreams([1, 2]), np.ones(2, np.bool_), Batch(2, 8, D))
    with pytest.raises(ValueError, match="alive masks"):
        rp.add(np.ones(2, np.bool_), obs, code, np.zeros(2, np.float32), obs, code,
               np.zeros(2, np.bool_))


def recording_env_rewards(tr: Trainer) -> list:
    """Wrap ``tr``'s env so that each step's rewards (R, k) are appended to a list."""
    paid, step = [], tr.env.step

    def recorded(actions):
        out = step(actions)
        paid.append(np.asarray(out[1]).reshape(tr.R, tr.k).copy())
        return out

    tr.env.step = recorded
    return paid


def test_one_joint_transition_per_env_step_with_the_team_reward_and_masks():
    tr = Trainer(K2, LearnerConfig.for_algo("sarsa", mixer="vdn"), [3], episodes=50)
    paid = recording_env_rewards(tr)
    rp, seen_death = tr.replay, False
    while not (seen_death and tr.iteration > 100) and not tr.finished:
        n, alive, episode = int(rp.sizes()[0]), tr.alive[0].copy(), tr.episodes_done[0]
        tr.step()
        assert rp.sizes()[0] == n + 1  # one per step, whoever is alive
        np.testing.assert_array_equal(rp.alive[0, n], alive)
        assert (paid[-1][0][alive] == rp.r[0, n]).all()  # each living one's is the team's
        if tr.episodes_done[0] == episode:  # the episode goes on: alive2 = alive after
            np.testing.assert_array_equal(rp.alive2[0, n], tr.alive[0])
            assert not rp.done[0, n]
            died = alive & ~tr.alive[0]
            seen_death |= bool(died.any() and not died.all())
            assert (rp.a2[0, n][died] == 0).all()
        elif rp.done[0, n]:
            assert not rp.alive2[0, n].any()
    assert seen_death
    assert tr.updates == max(tr.iteration - 32, 0)  # one per step once the buffer holds 33


def team_transitions() -> Transitions:
    """Two episodes of two bulldozers by hand: (0, 1), (0, 1 dies), (0); then (0, 1)."""
    agents = np.array([0, 1, 0, 1, 0, 0, 1])
    T = len(agents)
    obs = np.arange(T * 3, dtype=np.uint8).reshape(T, 3, 1, 1) % 2
    return Transitions(obs=obs, actions=np.arange(T) % 4, rewards=np.array(
        [1, 1, -5, -5, 2, 7, 7], np.float32), next_obs=1 - obs, next_actions=(np.arange(T) + 1) % 4,
        dones=np.array([0, 0, 0, 1, 0, 0, 0], bool), episode_lengths=np.array([5, 2]),
        agents=agents, episode_steps=np.array([3, 1]))


def test_team_demonstrations_regroup_into_joint_transitions():
    j = joint_demos(team_transitions(), 2)
    np.testing.assert_array_equal(j.alive, [[1, 1], [1, 1], [1, 0], [1, 1]])
    np.testing.assert_array_equal(j.alive2, [[1, 1], [1, 0], [1, 0], [1, 1]])
    np.testing.assert_array_equal(j.rewards, [1, -5, 2, 7])
    np.testing.assert_array_equal(j.actions, [[0, 1], [2, 3], [0, 0], [1, 2]])
    np.testing.assert_array_equal(j.next_actions[:, 0], [1, 3, 1, 2])
    assert not j.dones.any() and j.obs.shape == (4, 2, 3, 1, 1)
    assert j.obs[2, 1].sum() == 0  # bulldozer 1, dead, has zeros
    bad = team_transitions()
    bad.rewards[1] = 0.0
    with pytest.raises(ValueError, match="team reward"):
        joint_demos(bad, 2)
    with pytest.raises(ValueError, match="this run has 1"):
        joint_demos(team_transitions(), 1)


def test_a_vdn_run_prefills_one_joint_transition_per_demonstration_step():
    demos = generate_demos(K2, 4, seed=2)
    tr = Trainer(K2, LearnerConfig.for_algo("dueling-sarsa", mixer="vdn", batch_size=4), [0, 1],
                 episodes=2, demos=demos)
    steps = int(demos.episode_steps.sum())
    assert steps < len(demos) and (tr.demo_transitions == steps).all()
    assert (tr.replay.sizes() == steps).all() and tr.replay.unbounded.all()
    assert tr.replay.alive[0, :steps].all() and not tr.replay.done[0, :steps].any()
    for _ in range(20):
        tr.step()
    assert tr.updates > 0


@pytest.mark.parametrize("algo", list(ALGOS))
def test_every_learner_trains_with_vdn_and_resumes_exactly(algo):
    def one_joint_transition_per_step(tr):
        assert tr.updates == 2 * (80 - 8) and (tr.replay.sizes() == 80).all()

    cut = trains_and_resumes_exactly(LearnerConfig.for_algo(algo, batch_size=8, mixer="vdn"),
                                     one_joint_transition_per_step)
    independent = Trainer(K2, LearnerConfig.for_algo(algo, batch_size=8), [0, 1], episodes=6)
    with pytest.raises(TrainerError, match="another mixer"):
        independent.load_state_dict(cut.state_dict())


def test_the_refusals():
    with pytest.raises(ValueError, match="target_mode='masked'"):
        LearnerConfig.for_algo("q", mixer="vdn", target_mode="masked")
    with pytest.raises(ValueError, match="mixer must be one of"):
        LearnerConfig(mixer="qmix")
    vdn = LearnerConfig.for_algo("q", mixer="vdn")
    with pytest.raises(TrainerError, match="n_bulldozers > 1.*n_bulldozers=1"):
        Trainer(FireConfig(), vdn, [0], episodes=1)
    with pytest.raises(TrainerError, match="mixer='vdn'.*reward_sharing='individual'"):
        Trainer(FireConfig(n_bulldozers=2, reward_sharing="individual"), vdn, [0], episodes=1)


@pytest.mark.parametrize("flags, error", [
    ([], "n_bulldozers > 1"),
    (["--n-bulldozers", "2", "--reward-sharing", "individual"], "reward_sharing='individual'"),
    (["--n-bulldozers", "2", "--target-mode", "masked"], "target_mode='masked'"),
])
def test_the_cli_refuses_before_writing(flags, error, tmp_path, capsys):
    out = tmp_path / "run"
    args = ["train", "--algo", "sarsa", "--mixer", "vdn", *flags, "--out", str(out)]
    assert cli.main(args) == 2
    assert error in capsys.readouterr().err and not out.exists()


def test_the_cli_saves_the_mixer_and_resumes(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["train", "--algo", "dueling-q", "--mixer", "vdn", "--n-bulldozers", "2",
            "--grid-size", "10", "--demos", "2", "--episodes", "3", "--seeds", "2",
            "--workers", "1", "--no-progress", "--out", str(out)]
    assert cli.main(args) == 0
    assert json.loads((out / "config.json").read_text())["learner"]["mixer"] == "vdn"
    assert cli.main(["train", "--resume", str(out), "--no-progress"]) == 0
    assert "already complete" in capsys.readouterr().out
    assert cli.main(["train", "--resume", str(out), "--mixer", "none", "--no-progress"]) == 2
    assert "learner.mixer: 'vdn' != 'none'" in capsys.readouterr().err


def test_vdn_trains_the_cnn_too():
    lcfg = LearnerConfig.for_algo("dueling-q", batch_size=4, mixer="vdn", net="cnn")
    tr = Trainer(K2, lcfg, [0, 1], episodes=3)
    before = tr.learner.online.clone()
    run(tr, 12)
    assert tr.updates == 2 * (12 - 4) and not torch.equal(tr.learner.online, before)


def random_joint_batch(R: int, m: int, dim: int, seed: int) -> Batch:
    rng = np.random.default_rng(seed)
    b = Batch(R, m, dim, agents=K)
    b.x_np[:] = rng.integers(0, 2, b.x_np.shape)
    b.r_np[:] = rng.choice([-1.0, 1000.0, -1000.0], size=(R, m))
    b.nd_np[:] = rng.random((R, m)) >= 0.2
    b.a_np[:], b.a2_np[:] = rng.integers(0, 4, (2, R, m * K))
    b.alive_np[:] = rng.random((R, m * K)) < 0.8
    b.alive2_np[:] = b.alive_np * (rng.random((R, m * K)) < 0.8)
    return b


@pytest.mark.parametrize("algo", ["q", "dueling-sarsa"])
def test_vdn_segments_round_exactly_as_the_whole_stack(algo, monkeypatch):
    """As for the independent learners: a partial mask updates segments of the stack,
    with the very bits of the whole stack, so a run's results do not depend on which
    runs still train."""
    import baselines.learning.learner as learner_mod
    from reference import whole_stack

    R, dim, m = 10, 300, 32
    masks = np.random.default_rng(1).random((6, R)) < 0.3
    masks[0] = np.arange(R) == 9
    out = []
    for split in (True, False):
        if not split:
            monkeypatch.setattr(learner_mod, "run_segments", whole_stack)
        lr = StackedLearner(LearnerConfig.for_algo(algo, mixer="vdn"), R, dim,
                            init_seeds=list(range(R)))
        lr.target.add_(0.05)
        for step, mask in enumerate(masks):
            lr.update(random_joint_batch(R, m, dim, step), mask)
        out.append((lr.online.clone(), lr.adam.m.clone()))
        monkeypatch.undo()
    for a, b in zip(*out):
        assert torch.equal(a, b)
