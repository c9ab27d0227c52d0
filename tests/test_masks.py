"""Action masks for the value learners (LearnerConfig.action_mask): the masked target,
masked ε-greedy and greedy acting, the replay's packed masks, resume, old files."""

import json

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from baselines.agents.greedy import GreedyPolicy
from baselines.agents.demos import generate_demos
from baselines.agents.rollout import run_episodes
from baselines.learning.config import LearnerConfig
from baselines.learning.learner import StackedLearner
from baselines.learning.masks import allowed_moves, masked_argmax, masked_max
from baselines.learning.replay import Batch, RunStreams, StackedReplay
from baselines.learning.trainer import Trainer, TrainerError
from baselines.runs.checkpoint import (CHECKPOINT_FORMAT, CHECKPOINT_VERSION, load_checkpoint,
                                      save_checkpoint)
from baselines.runs.policy_file import TrainedPolicy, load_policy, save_policy
from ffire_marl.config import SCENARIOS, FireConfig
from ffire_marl.core import FireCore

GAMMA = 0.9
FIRE = FireConfig()


def _learner(algo: str) -> StackedLearner:
    """A learner whose target net gives Q(s, ·) = [1, 2, 3, 4] whatever s."""
    lr = StackedLearner(LearnerConfig.for_algo(algo, gamma=GAMMA, hidden=2, action_mask=True),
                        1, 3, init_seeds=[0])
    lr.target.zero_()
    lr.net.views(lr.target)["b2"][0, 0] = torch.tensor([1.0, 2.0, 3.0, 4.0])
    return lr


def _batch() -> Batch:
    """Three transitions by hand: r, done, a', and the mask of s'."""
    b = Batch(1, 3, 3, masks=True)
    b.r_np[0] = [1.0, -1.0, 5.0]
    b.nd_np[0] = [1.0, 1.0, 0.0]  # the third is terminal
    b.a2_np[0] = [0, 2, 1]
    b.m2_np[0] = [[1, 0, 1, 0],   # best allowed: move 2, Q 3
                  [0, 0, 0, 0],   # none allowed: every move, Q 4
                  [0, 1, 0, 0]]
    return b


def test_masked_q_target_maximises_over_the_allowed_next_moves():
    y, _ = _learner("q").td_targets(_batch())
    torch.testing.assert_close(y[0], torch.tensor([1 + GAMMA * 3, -1 + GAMMA * 4, 5.0]))


def test_masked_sarsa_target_reads_the_stored_next_action():
    y, _ = _learner("sarsa").td_targets(_batch())
    torch.testing.assert_close(y[0], torch.tensor([1 + GAMMA * 1, -1 + GAMMA * 3, 5.0]))


def test_masked_max_and_argmax_by_hand_and_the_all_false_row():
    q = torch.tensor([[1.0, 5.0, 3.0, 2.0], [1.0, 5.0, 3.0, 2.0], [7.0, 7.0, 7.0, 7.0]])
    m = torch.tensor([[1, 0, 1, 0], [0, 0, 0, 0], [0, 1, 1, 0]], dtype=torch.bool)
    assert masked_max(q, m).tolist() == [3.0, 5.0, 7.0]
    assert masked_argmax(q, m).tolist() == [2, 1, 1]  # ties: the first allowed
    assert allowed_moves(np.zeros((2, 4), np.int8)).all()


@settings(max_examples=40, deadline=None)
@given(st.lists(st.lists(st.booleans(), min_size=4, max_size=4), min_size=1, max_size=6),
       st.floats(0.0, 1.0), st.integers(0, 2**32 - 1))
def test_eps_greedy_never_picks_a_masked_move(rows, eps, seed):
    masks = np.array(rows, np.bool_)
    R = len(masks)
    allowed = allowed_moves(masks)
    q = torch.from_numpy(np.random.default_rng(seed).normal(size=(R, 4)).astype(np.float32))
    greedy = masked_argmax(q, torch.from_numpy(masks)).numpy()
    streams = RunStreams(list(range(seed, seed + R)))
    out = np.zeros(R, np.int64)
    seen = np.zeros((R, 4), np.bool_)
    for _ in range(200):
        streams.eps_greedy(greedy, np.full(R, eps), np.ones(R, np.bool_), out, 4, masks)
        assert allowed[np.arange(R), out].all()
        seen[np.arange(R), out] = True
    if eps == 1.0:  # pure exploration reaches every allowed move (all four in an empty row)
        assert (seen == allowed).all()


def test_eps_greedy_with_an_all_false_row_takes_any_move():
    streams = RunStreams([0])
    out, seen = np.zeros(1, np.int64), set()
    for _ in range(200):
        streams.eps_greedy(np.zeros(1, np.int64), np.ones(1), np.ones(1, np.bool_), out, 4,
                           np.zeros((1, 4), np.bool_))
        seen.add(int(out[0]))
    assert seen == {0, 1, 2, 3}


def test_greedy_policy_takes_the_best_allowed_move_and_any_when_none():
    q = np.array([[1.0, 5.0, 3.0, 2.0]] * 2, np.float32)
    policy = GreedyPolicy(lambda x: q[:len(x)], masked=True)
    obs = np.zeros((2, 1, 3, 2, 2), np.int8)
    masks = np.array([[[1, 0, 1, 1]], [[0, 0, 0, 0]]], np.int8)
    assert policy(obs, masks=masks).tolist() == [[2], [1]]
    assert GreedyPolicy(lambda x: q[:len(x)])(obs).tolist() == [[1], [1]]
    with pytest.raises(ValueError, match="action masks"):
        policy(obs)


@pytest.mark.parametrize("agents", [1, 2])
def test_replay_round_trips_the_packed_masks(agents):
    rng = np.random.default_rng(agents)
    R, D, T = 2, 11, 40
    per = (agents,) if agents > 1 else ()
    rep = StackedReplay(R, D, capacity=25, mode="bounded", agents=agents, masks=True)
    masks = rng.integers(0, 2, (T, R, *per, 4)).astype(np.bool_)
    for t in range(T):  # a(t) = t: each sampled transition names the mask it must carry
        act = np.full((R, *per), t, np.int64)
        joint = dict(alive=np.ones((R, *per), np.bool_), alive2=np.ones((R, *per), np.bool_)) \
            if agents > 1 else {}
        rep.add(np.ones(R, np.bool_), rng.integers(0, 2, (R, *per, D)), act,
                np.zeros(R, np.float32), rng.integers(0, 2, (R, *per, D)), act,
                np.zeros(R, np.bool_), next_masks=masks[t], **joint)
    again = StackedReplay(R, D, capacity=25, mode="bounded", agents=agents, masks=True)
    again.load_state_dict(rep.state_dict())
    for replay in (rep, again):
        batch = Batch(R, 25, D, agents=agents, masks=True)
        replay.sample_into(RunStreams([0, 1]), np.ones(R, np.bool_), batch)
        t = batch.a_np.reshape(R, 25, agents)[:, :, 0]
        want = np.stack([masks[t[r], r] for r in range(R)]).reshape(R, 25 * agents, 4)
        assert (batch.m2_np == want).all()
    with pytest.raises(ValueError, match="action masks"):
        StackedReplay(R, D, capacity=25, mode="bounded", agents=agents).check_state(rep.state_dict())


@pytest.mark.parametrize("scenario", ["paper", "wildland"])
def test_demonstrations_record_the_envs_masks_of_the_next_states(scenario):
    """Each demonstration transition keeps the core's own action mask of s' (a masked
    learner bootstraps over it): replayed in a fresh core seeded alike, the masks after
    each step are the recorded ones."""
    fire = FireConfig.from_dict(dict(SCENARIOS[scenario], grid_size=10, n_bulldozers=2))
    tr = generate_demos(fire, 1, seed=3, num_envs=1, policy="team", keep_deaths=True)
    assert tr.stats.attempts == 1  # the first attempt is the episode kept: replayable
    core = FireCore(fire, num_envs=1, seed=3)
    core.reset()
    row = 0
    for _ in range(int(tr.episode_steps[0])):
        alive = core.alive[0].copy()
        n = int(alive.sum())
        actions = np.zeros((1, 2), np.int64)
        actions[0, alive] = tr.actions[row:row + n]
        core.step(actions)
        np.testing.assert_array_equal(tr.next_obs[row:row + n], core.observe()[0][alive])
        np.testing.assert_array_equal(tr.next_masks[row:row + n],
                                      core.action_masks()[0][alive].astype(bool))
        row += n
    assert row == len(tr) and not tr.next_masks.all()  # some move was forbidden


def test_a_masked_run_refuses_demonstrations_without_masks():
    fire = FireConfig()
    tr = generate_demos(fire, 2, seed=0, num_envs=2)
    tr.next_masks = None  # as a file written before masked learners loads
    learner = LearnerConfig.for_algo("q", action_mask=True)
    with pytest.raises(TrainerError, match="regenerate them with `ffire demos`"):
        Trainer(fire, learner, seeds=[0], episodes=1, demos=tr)
    Trainer(fire, LearnerConfig.for_algo("q"), seeds=[0], episodes=1, demos=tr)  # unmasked: fine


def _run(trainer: Trainer, steps: int) -> list:
    return [e for _ in range(steps) for e in trainer.step()]


@pytest.mark.parametrize("algo,k,mixer", [("q", 1, "none"), ("dueling-sarsa", 2, "none"),
                                          ("sarsa", 2, "vdn")])
def test_masked_training_moves_only_where_allowed_and_resumes_identically(tmp_path, algo, k,
                                                                           mixer):
    fire = FireConfig(grid_size=8, n_bulldozers=k)
    lcfg = LearnerConfig.for_algo(algo, mixer=mixer, action_mask=True, batch_size=8)
    make = lambda: Trainer(fire, lcfg, [0, 1], 6, demos=2)  # noqa: E731
    a = make()
    first = _run(a, 40)
    save_checkpoint(tmp_path / "c.pt", dict(format=CHECKPOINT_FORMAT,
                                            format_version=CHECKPOINT_VERSION,
                                            trainer=a.state_dict()))
    b = make()
    b.load_state_dict(load_checkpoint(tmp_path / "c.pt")["trainer"])
    rest = _run(a, 60)
    assert rest == _run(b, 60)
    torch.testing.assert_close(a.learner.online, b.learner.online, rtol=0, atol=0)
    assert not any(died for *_, died, _ in first + rest)  # allowed moves never enter fire
    if a.sarsa:  # a' of every online transition still playing was drawn under s' mask
        rep = a.replay
        for r in range(2):
            lo, n = int(a.demo_transitions[r]), int(rep.sizes()[r])
            m2 = np.unpackbits(rep.m2[r, lo:n, ..., None], axis=-1)[..., :4].astype(bool)
            a2 = rep.a2[r, lo:n]
            ok = np.take_along_axis(allowed_moves(m2), a2[..., None], -1)[..., 0]
            playing = rep.alive2[r, lo:n] if rep.joint else ~rep.done[r, lo:n]
            assert playing.any() and ok[playing].all()


def test_an_unmasked_state_does_not_load_into_a_masked_trainer():
    fire = FireConfig(grid_size=8)
    plain = Trainer(fire, LearnerConfig.for_algo("q", batch_size=8), [0], 2, demos=1)
    _run(plain, 5)
    masked = Trainer(fire, LearnerConfig.for_algo("q", batch_size=8, action_mask=True), [0], 2,
                     demos=1)
    with pytest.raises(TrainerError, match="action masks"):
        masked.load_state_dict(plain.state_dict())


def test_a_masked_greedy_policy_never_dies_on_the_paper_fire():
    lcfg = LearnerConfig.for_algo("dueling-sarsa", action_mask=True)
    trainer = Trainer(FIRE, lcfg, [0], 3, demos=2)
    while not trainer.finished:
        trainer.step()
    q = trainer.learner.net.run_q_function(trainer.learner.online, 0)
    log = run_episodes(GreedyPolicy(q, masked=True), FIRE, 64, num_envs=64, seed=1)
    assert log.summary()["death_rate"] == 0.0
    assert run_episodes(GreedyPolicy(q), FIRE, 64, num_envs=64, seed=1).summary()["death_rate"] > 0


def test_old_config_and_policy_files_load_as_unmasked(tmp_path):
    old = LearnerConfig.for_algo("q").to_dict()
    del old["action_mask"]
    assert LearnerConfig.from_dict(old).action_mask is False
    p = TrainedPolicy(FIRE, LearnerConfig.for_algo("q"), 0,
                      StackedLearner(LearnerConfig.for_algo("q"), 1, 300).online, {})
    save_policy(tmp_path / "p.pt", p)
    raw = torch.load(tmp_path / "p.pt", weights_only=True)
    del raw["learner"]["action_mask"]
    torch.save(raw, tmp_path / "old.pt")
    loaded = load_policy(tmp_path / "old.pt")
    assert loaded.learner.action_mask is False and loaded.policy().masked is False
    masked = TrainedPolicy(FIRE, LearnerConfig.for_algo("q", action_mask=True), 0, p.online, {})
    save_policy(tmp_path / "m.pt", masked)
    assert load_policy(tmp_path / "m.pt").policy().masked is True
    with pytest.raises(ValueError, match="action_mask"):
        LearnerConfig(action_mask=1)
    json.dumps(LearnerConfig(action_mask=True).to_dict())


def test_train_evaluate_and_show_apply_the_runs_mask(tmp_path, capsys):
    from baselines import cli

    out = tmp_path / "run"
    assert cli.main(["train", "--algo", "dueling-sarsa", "--demos", "2", "--seeds", "2",
                     "--episodes", "3", "--workers", "1", "--action-mask", "--no-progress",
                     "--out", str(out)]) == 0
    assert json.loads((out / "config.json").read_text())["learner"]["action_mask"] is True
    capsys.readouterr()
    policy = tmp_path / "p.pt"
    assert cli.main(["evaluate", str(out), "--episodes", "32", "--json", "--no-progress",
                     "--save-policy", str(policy)]) == 0
    report = json.loads(capsys.readouterr().out.splitlines()[0])
    assert report["over_runs"]["death_rate"] == 0.0 and report["action_mask"] is True
    assert load_policy(policy).policy().masked is True
    from baselines.cli.show import trained

    for checkpoint in (out, policy):
        assert trained(checkpoint)[0].masked is True
        assert cli.main(["show", "--checkpoint", str(checkpoint), "--gif", "", "--png", "",
                         "--every", "1000"]) == 0


def test_evaluate_plays_an_egocentric_cnn_on_another_grid_size_with_the_same_weights(
        tmp_path, capsys):
    """One set of weights on two grids: the cropped egocentric view has one shape on
    every N; the global view of another N is refused, naming the shapes."""
    from baselines import cli

    ego, flat = tmp_path / "ego", tmp_path / "flat"
    common = ["train", "--algo", "dueling-q", "--demos", "2", "--seeds", "2", "--episodes", "2",
              "--workers", "1", "--action-mask", "--no-progress", "--grid-size", "8"]
    assert cli.main(common + ["--net", "cnn-flat", "--observation-view", "egocentric",
                              "--view-radius", "2", "--out", str(ego)]) == 0
    assert cli.main(common + ["--out", str(flat)]) == 0
    capsys.readouterr()
    reports = {}
    for n in (None, 8, 11):
        grid = [] if n is None else ["--grid-size", str(n), "--max-cycles", "50"]
        assert cli.main(["evaluate", str(ego), "--episodes", "16", "--json", "--no-progress"]
                        + grid) == 0
        reports[n] = json.loads(capsys.readouterr().out.splitlines()[0])
    assert reports[11]["config"]["grid_size"] == 11 and reports[11]["config"]["max_cycles"] == 50
    assert reports[11]["trained_config"]["grid_size"] == 8
    assert reports[11]["over_runs"]["death_rate"] == 0.0
    assert reports[None]["config"] == reports[None]["trained_config"]
    assert reports[None]["config"]["max_cycles"] != 50  # the flags changed the played fire
    assert cli.main(["evaluate", str(flat), "--grid-size", "11", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "trained on observations of shape" in err and "grid_size=11" in err


def test_a_library_policy_may_move_a_dead_or_boxed_in_bulldozer_anywhere():
    from types import SimpleNamespace

    from baselines.learning.masks import core_allowed_moves

    masks = np.array([[[1, 0, 0, 1], [0, 0, 0, 0], [0, 1, 0, 0]]], np.int8)  # (B=1, k=3, 4)
    core = SimpleNamespace(action_masks=lambda: masks.copy(),
                           alive=np.array([[True, True, False]]))
    got = core_allowed_moves(core)
    assert got.dtype == np.bool_ and got.tolist() == [[[True, False, False, True],
                                                       [True] * 4, [True] * 4]]
