"""The trainer's side of the modern learner options: E envs per run, the replay ratio and
learning starts, the per-step ε, target refreshes over E envs, n-step transitions
(online and from demonstrations), their checkpoints, and ``ffire train``'s flags and
``--learner-preset``."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from baselines.agents.demos import Transitions, generate_demos
from baselines.learning.config import LearnerConfig, learner_preset
from baselines.learning.nstep import (NStepQueues, demo_sequences, discounted,
                                      joint_demo_sequences, nstep_demos)
from baselines.learning.trainer import Trainer, TrainerError, env_seed, joint_demos
from baselines.runs.checkpoint import (CHECKPOINT_FORMAT, CHECKPOINT_VERSION, load_checkpoint,
                                       save_checkpoint)
from baselines.runs.config import RunConfig
from ffire_marl.config import FireConfig

FIRE = FireConfig(grid_size=6, start_radii=(1, 2), max_cycles=30)
TEAM = FireConfig(grid_size=6, start_radii=(1, 2), max_cycles=30, n_bulldozers=2)
SMALL = dict(batch_size=8, hidden=8)


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread: these tiny matrices only lose time to more on a busy machine."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def play(tr: Trainer, iterations: int | None = None) -> list[tuple]:
    """The episodes ``tr`` logs until it finishes (or for ``iterations`` steps)."""
    rows = []
    while not tr.finished and (iterations is None or iterations > 0):
        rows += tr.step()
        iterations = None if iterations is None else iterations - 1
    return rows


def of_run(rows: list[tuple], r: int) -> list[tuple]:
    return [row[1:] for row in rows if row[0] == r]


# --------------------------------------------------------------------------------------
# E envs per run
# --------------------------------------------------------------------------------------
MODERNISH = [
    ("q", FIRE, dict(envs_per_run=2, n_step=3, replay_ratio=0.5, learning_starts=10,
                     double_q=True, loss="huber", epsilon_schedule="linear-steps",
                     epsilon_decay_steps=100, target_update=7, action_mask=True)),
    ("sarsa", TEAM, dict(envs_per_run=3, n_step=2, mixer="vdn", replay_ratio=2.0)),
]


@pytest.mark.parametrize("algo,fire,changes", MODERNISH, ids=["q-k1", "vdn-sarsa-k2"])
def test_a_runs_episodes_with_E_envs_do_not_depend_on_the_other_runs(algo, fire, changes):
    lcfg = LearnerConfig.for_algo(algo, **SMALL, **changes)
    both = play(Trainer(fire, lcfg, [4, 9], episodes=5, demos=1))
    alone = play(Trainer(fire, lcfg, [9], episodes=5, demos=1))
    assert of_run(both, 1) == of_run(alone, 0)
    assert [e for e, *_ in of_run(both, 0)] == list(range(5))


def test_a_run_of_E_envs_counts_its_steps_and_episodes_over_all_of_them():
    E = 3
    tr = Trainer(FIRE, LearnerConfig.for_algo("q", **SMALL, envs_per_run=E), [0], episodes=7)
    assert tr.env.num_envs == E and tr.act.shape == (1, E)
    rows = play(tr)
    assert [e for _, e, *_ in rows] == list(range(7))  # the budget, no more
    # every step of every env counts, the dropped episodes' included
    assert tr.env_steps[0] == E * tr.iteration >= sum(row[3] for row in rows)
    assert tr.episodes_done[0] == 7


def test_env_e_of_a_run_gets_its_own_seed_and_env_0_the_runs_old_one():
    from baselines.learning.trainer import Stream, stream_seed

    assert env_seed(5, 0) == stream_seed(5, Stream.ENV)
    seeds = {env_seed(s, e) for s in range(3) for e in range(4)}
    assert len(seeds) == 12
    tr = Trainer(FIRE, LearnerConfig.for_algo("q", envs_per_run=2), [0], episodes=1)
    tr.start()
    obs = tr._obs[0]
    one = Trainer(FIRE, LearnerConfig.for_algo("q"), [0], episodes=1)
    one.start()
    np.testing.assert_array_equal(one._obs[0, 0], obs[0])  # env 0: the run's one of old


def test_a_bad_env_for_E_envs_is_refused():
    from ffire_marl.vector_env import ForestFireVectorEnv

    env = ForestFireVectorEnv(2, config=FIRE, autoreset_mode="Disabled")
    with pytest.raises(TrainerError, match="2 runs of 2 envs"):
        Trainer(FIRE, LearnerConfig.for_algo("q", envs_per_run=2), [0, 1], episodes=1, env=env)


# --------------------------------------------------------------------------------------
# the defaults are the paper's loop
# --------------------------------------------------------------------------------------
def test_the_explicit_defaults_give_the_implicit_ones_episodes():
    explicit = LearnerConfig.for_algo("dueling-sarsa", envs_per_run=1, replay_ratio=1.0,
                                      learning_starts=0, n_step=1, demo_margin_weight=0.0)
    a = Trainer(FIRE, LearnerConfig.for_algo("dueling-sarsa"), [2], episodes=4, demos=1)
    b = Trainer(FIRE, explicit, [2], episodes=4, demos=1)
    assert play(a) == play(b)
    assert torch.equal(a.learner.online, b.learner.online) and a.updates == b.updates
    assert "envs_per_run" not in a.state_dict() and "nstep" not in a.state_dict()


# --------------------------------------------------------------------------------------
# replay ratio, learning starts
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("ratio", [0.25, 1.0, 3.0])
@pytest.mark.parametrize("E", [1, 2])
def test_updates_are_floor_of_steps_times_ratio_after_the_warm_up(ratio, E):
    lcfg = LearnerConfig.for_algo("q", **SMALL, envs_per_run=E, replay_ratio=ratio,
                                  learning_starts=13)
    tr = Trainer(FIRE, lcfg, [1], episodes=10_000)
    draws = []
    sample = tr.replay.sample_into
    tr.replay.sample_into = lambda *a: (draws.append(1), sample(*a))
    ready_from, T = None, 40
    for t in range(1, T + 1):
        before = tr.updates
        tr.step()
        ready = tr.replay.sizes()[0] > lcfg.batch_size and tr.env_steps[0] >= 13
        if ready and ready_from is None:
            ready_from = t - 1  # iterations of warm-up
        due = int(np.floor(t * E * ratio)) - int(np.floor((t - 1) * E * ratio))
        assert tr.updates - before == (due if ready else 0)
    assert ready_from is not None
    want = int(np.floor(T * E * ratio)) - int(np.floor(ready_from * E * ratio))
    assert tr.updates == len(draws) == want  # each update on its own minibatch


def test_targets_refresh_when_the_steps_cross_a_multiple_of_target_update():
    tr = Trainer(FIRE, LearnerConfig.for_algo("q", **SMALL, envs_per_run=3, target_update=5),
                 [0], episodes=10_000)
    play(tr, 20)
    # 3 steps an iteration: 60 steps cross the multiples 5, 10, ..., 60
    assert tr.learner.target_refreshes[0] == 60 // 5


# --------------------------------------------------------------------------------------
# ε per env step
# --------------------------------------------------------------------------------------
def test_linear_steps_epsilon_is_the_formula_at_the_runs_env_step():
    lcfg = LearnerConfig.for_algo("sarsa", **SMALL, envs_per_run=2,
                                  epsilon_schedule="linear-steps", epsilon_decay_steps=60)
    tr = Trainer(FIRE, lcfg, [0, 3], episodes=10_000)
    seen = []
    draw = tr.streams.eps_greedy
    tr.streams.eps_greedy = lambda greedy, eps, *a: (seen.append((eps.copy(), tr.env_steps.copy())),
                                                    draw(greedy, eps, *a))[1]
    play(tr, 50)
    assert seen[0][1].tolist() == [0, 0] and seen[0][0].tolist() == [1.0, 1.0]
    for eps, t in seen:
        np.testing.assert_allclose(eps, np.maximum(1 - 0.95 * t / 60, 0.05), rtol=0, atol=1e-12)
    assert min(float(e.min()) for e, _ in seen) == 0.05  # the floor was reached


# --------------------------------------------------------------------------------------
# n-step transitions
# --------------------------------------------------------------------------------------
def _episodes():
    """Episodes of one slot: rewards and whether the episode ends terminally."""
    episode = st.tuples(st.lists(st.integers(-5, 5), min_size=1, max_size=9), st.booleans())
    return st.lists(episode, min_size=1, max_size=5)


@settings(max_examples=60, deadline=None)
@given(episodes=_episodes(), n=st.integers(1, 4), gamma=st.sampled_from([0.5, 0.9, 1.0]))
def test_each_nstep_transition_sums_its_rewards_and_ends_with_its_episode(episodes, n, gamma):
    q = NStepQueues(1, 1, n, gamma, obs_shape=(1,))
    got, t0 = [], 0
    for rewards, terminal in episodes:
        L = len(rewards)
        for i, r in enumerate(rewards):
            t = t0 + i  # the step, in the action; s' names step t + 1 in next_actions
            last = i == L - 1
            one = lambda v: np.array([v])  # noqa: E731
            for b in q.push(0, one(True), np.zeros((1, 1)), one(t), one(np.float32(r)),
                            np.zeros((1, 1)), one(t + 1), one(last and terminal), one(last)):
                assert b.mask.tolist() == [True]
                got.append((int(b.actions[0]), int(b.next_actions[0]), float(b.rewards[0]),
                            bool(b.dones[0]), int(b.boot_steps[0])))
        for i in range(L):  # the direct computation
            j = min(n, L - i)
            R = sum(gamma ** m * rewards[i + m] for m in range(j))
            want = (t0 + i, t0 + i + j, R, terminal and i + j == L, j)
            row = next(g for g in got if g[0] == t0 + i)
            assert row[:2] == want[:2] and row[3:] == want[3:]
            assert row[2] == pytest.approx(R, rel=1e-6, abs=1e-6)
        t0 += L
        assert q.length[0, 0] == 0  # flushed with the episode
    assert sorted(g[0] for g in got) == list(range(t0))  # one per one-step transition


def test_discounted_sums_in_order():
    assert discounted(np.array([[1.0, 2.0, 4.0]]), 0.5).tolist() == [3.0]
    assert discounted(np.array([[1.0, 0.0, 0.0]]), 0.5).tolist() == [1.0]


def _fields(b, names):
    return tuple(np.asarray(getattr(b, n)) for n in names)


def handmade_demos() -> Transitions:
    """Two episodes of two bulldozers: 5 steps, bulldozer 1 dying on the third; 2 steps."""
    alive = [(0, 1), (0, 1), (0, 1), (0,), (0,), (0, 1), (0, 1)]
    step_rewards = [1, -2, -5, 3, 4, 2, 7]
    agents = np.array([i for a in alive for i in a])
    rewards = np.array([r for a, r in zip(alive, step_rewards) for _ in a], np.float32)
    T = len(agents)
    rng = np.random.default_rng(0)
    obs = rng.integers(0, 2, (T, 4, 3, 3)).astype(np.uint8)
    dones = np.zeros(T, bool)
    dones[5] = True  # bulldozer 1 of step 2
    return Transitions(obs=obs, actions=np.arange(T) % 4, rewards=rewards,
                       next_obs=rng.integers(0, 2, (T, 4, 3, 3)).astype(np.uint8),
                       next_actions=(np.arange(T) + 1) % 4, dones=dones,
                       episode_lengths=np.array([8, 4]), agents=agents,
                       episode_steps=np.array([5, 2]),
                       next_masks=rng.integers(0, 2, (T, 4)).astype(bool))


def demo_cases():
    return [handmade_demos(), generate_demos(TEAM, 3, seed=2, policy="team", keep_deaths=True)]


@pytest.mark.parametrize("case", [0, 1], ids=["handmade", "generated"])
def test_demonstrations_convert_as_the_online_queues_build_them(case):
    tr = demo_cases()[case]
    n, gamma = 3, 0.9
    conv, steps = nstep_demos(tr, demo_sequences(tr), n, gamma)
    assert len(conv) == len(tr) and np.array_equal(conv.obs, tr.obs)
    # online: bulldozer i's rows through queue i, each flushed at its last row in the episode
    q = NStepQueues(1, 2, n, gamma, obs_shape=tr.obs.shape[1:], masks=True)
    emitted = {0: [], 1: []}
    starts = np.cumsum(tr.episode_lengths) - tr.episode_lengths
    one = lambda v: np.asarray(v)[None]  # noqa: E731
    for s, L in zip(starts, tr.episode_lengths):
        rows = range(s, s + L)
        lasts = {i: max(t for t in rows if tr.agents[t] == i) for i in set(tr.agents[s:s + L])}
        for t in rows:
            i = int(tr.agents[t])
            emitted[i] += q.push(i, one(True), one(tr.obs[t]), one(tr.actions[t]),
                                 one(tr.rewards[t]), one(tr.next_obs[t]),
                                 one(tr.next_actions[t]), one(tr.dones[t]), one(t == lasts[i]),
                                 next_masks=one(tr.next_masks[t]))
    names = ("obs", "actions", "rewards", "next_obs", "next_actions", "dones", "next_masks")
    for i in (0, 1):
        mine = np.flatnonzero(tr.agents == i)
        assert len(emitted[i]) == len(mine)
        for t, b in zip(mine, emitted[i]):
            for have, want in zip(_fields(b, names), (conv.obs[t], conv.actions[t], conv.rewards[t],
                                                      conv.next_obs[t], conv.next_actions[t],
                                                      conv.dones[t], conv.next_masks[t])):
                np.testing.assert_array_equal(have[0], want)
            assert b.boot_steps[0] == steps[t]
    if case == 0:  # a death, ends, and full windows were among them
        assert steps.tolist() == [3, 3, 3, 2, 3, 1, 2, 1, 2, 2, 1, 1]
        assert conv.dones.tolist() == [0, 1, 0, 1, 0, 1, 0, 0, 0, 0, 0, 0]
        assert conv.rewards[0] == pytest.approx(1 - 2 * 0.9 - 5 * 0.81)


@pytest.mark.parametrize("case", [0, 1], ids=["handmade", "generated"])
def test_joint_demonstrations_convert_as_the_joint_queues_build_them(case):
    tr = demo_cases()[case]
    j = joint_demos(tr, 2)
    n, gamma = 2, 0.99
    conv, steps = nstep_demos(j, joint_demo_sequences(tr.episode_steps), n, gamma)
    q = NStepQueues(1, 1, n, gamma, obs_shape=tr.obs.shape[1:], agents=2, masks=True)
    out = []
    ends = set(np.cumsum(tr.episode_steps) - 1)
    one = lambda v: np.asarray(v)[None]  # noqa: E731
    for s in range(len(j.actions)):
        out += q.push(0, one(True), one(j.obs[s]), one(j.actions[s]), one(j.rewards[s]),
                      one(j.next_obs[s]), one(j.next_actions[s]), one(j.dones[s]),
                      one(s in ends), one(j.alive[s]), one(j.alive2[s]), one(j.next_masks[s]))
    assert len(out) == len(j.actions)
    for s, b in enumerate(out):  # one slot: emitted in time order
        for name in ("obs", "actions", "rewards", "next_obs", "next_actions", "dones", "alive",
                     "alive2", "next_masks"):
            np.testing.assert_array_equal(getattr(b, name)[0], getattr(conv, name)[s], name)
        assert b.boot_steps[0] == steps[s]


def test_nstep_runs_store_their_boot_steps():
    tr = Trainer(FIRE, LearnerConfig.for_algo("q", **SMALL, n_step=3), [0], episodes=3, demos=1)
    d = int(tr.demo_transitions[0])
    play(tr)
    n = int(tr.replay.sizes()[0])
    steps = tr.replay.steps[0, :n]
    assert steps[:d].max() == 3 and steps.min() >= 1 and (steps[d:] == 3).mean() > 0.5


# --------------------------------------------------------------------------------------
# an env-step limit beside the episode budget
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("E", [1, 3])
def test_a_run_stops_on_the_step_that_reaches_its_env_step_limit(E):
    lcfg = LearnerConfig.for_algo("q", **SMALL, envs_per_run=E)
    limited = Trainer(FIRE, lcfg, [3], episodes=1000, demos=1, max_env_steps=50)
    rows = play(limited)
    steps = -(-50 // E) * E  # the first multiple of E at or past the limit
    assert limited.env_steps[0] == steps and limited.iteration == steps // E
    # until then it plays as the run without the limit does
    free = Trainer(FIRE, lcfg, [3], episodes=1000, demos=1)
    assert rows == play(free, steps // E) and len(rows) >= 1
    assert torch.equal(limited.learner.online, free.learner.online)
    assert limited.episode.length.sum() == 0  # the episodes still playing were dropped


def test_with_both_budgets_each_run_stops_at_the_first_it_reaches_alone_as_in_a_stack():
    algo, _, changes = MODERNISH[0]
    lcfg = LearnerConfig.for_algo(algo, **SMALL, **changes)
    stack = Trainer(FIRE, lcfg, [4, 9, 11], episodes=3, demos=1, max_env_steps=40)
    both = play(stack)
    assert np.all((stack.episodes_done == 3) | (stack.env_steps >= 40))
    for r, seed in enumerate([4, 9, 11]):
        alone = Trainer(FIRE, lcfg, [seed], episodes=3, demos=1, max_env_steps=40)
        assert of_run(both, r) == of_run(play(alone), 0)
        assert alone.env_steps[0] == stack.env_steps[r]


def test_a_run_with_an_env_step_limit_resumes_to_the_same_episodes_and_refuses_another():
    lcfg = LearnerConfig.for_algo("q", **SMALL, envs_per_run=2)

    def make(limit=60):
        return Trainer(FIRE, lcfg, [0, 1], episodes=100, demos=1, max_env_steps=limit)

    full, first = make(), make()
    want, got = play(full), play(first, 11)
    state = first.state_dict()
    second = make()
    second.load_state_dict(state)
    assert got + play(second) == want
    with pytest.raises(TrainerError, match="max_env_steps=60, this trainer has 80"):
        make(80).load_state_dict(state)
    with pytest.raises(TrainerError, match="max_env_steps=60, this trainer has None"):
        Trainer(FIRE, lcfg, [0, 1], episodes=100).load_state_dict(state)
    with pytest.raises(TrainerError, match="positive integer"):
        make(0)


# --------------------------------------------------------------------------------------
# checkpoints
# --------------------------------------------------------------------------------------
def test_a_run_of_E_envs_with_nstep_resumes_to_the_same_episodes(tmp_path):
    lcfg = LearnerConfig.for_algo("dueling-sarsa", **SMALL, envs_per_run=2, n_step=3,
                                  replay_ratio=0.75)
    full = Trainer(FIRE, lcfg, [0, 1], episodes=6, demos=1)
    want = play(full)
    first = Trainer(FIRE, lcfg, [0, 1], episodes=6, demos=1)
    got = play(first, 37)
    assert first.nstep.length.any()  # queues were mid-way
    save_checkpoint(tmp_path / "ck", dict(format=CHECKPOINT_FORMAT,
                                          format_version=CHECKPOINT_VERSION,
                                          trainer=first.state_dict()))
    second = Trainer(FIRE, lcfg, [0, 1], episodes=6)
    second.load_state_dict(load_checkpoint(tmp_path / "ck")["trainer"])
    got += play(second)
    assert got == want
    assert torch.equal(second.learner.online, full.learner.online)
    assert second.updates == full.updates


def test_a_state_of_another_E_or_n_step_is_refused():
    lcfg = LearnerConfig.for_algo("q", **SMALL)
    one = Trainer(FIRE, lcfg, [0], episodes=2)
    play(one, 3)
    with pytest.raises(TrainerError, match="env"):
        Trainer(FIRE, LearnerConfig.for_algo("q", **SMALL, envs_per_run=2), [0],
                episodes=2).load_state_dict(one.state_dict())
    with pytest.raises(TrainerError, match="n-step"):
        Trainer(FIRE, LearnerConfig.for_algo("q", **SMALL, n_step=2), [0],
                episodes=2).load_state_dict(one.state_dict())


# --------------------------------------------------------------------------------------
# ffire train
# --------------------------------------------------------------------------------------
def _requested(argv: list[str]) -> dict:
    from baselines import cli
    from baselines.cli.train import requested_config

    args = cli.build_parser().parse_args(["train", *argv])
    return requested_config(args, None)


def test_the_modern_preset_is_recorded_with_its_fields(tmp_path):
    from baselines import cli

    out = tmp_path / "run"
    assert cli.main(["train", "--learner-preset", "modern", "--algo", "dueling-q",
                     "--grid-size", "8", "--max-cycles", "20",
                     "--episodes", "2", "--seeds", "1", "--out", str(out),
                     "--no-progress"]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["learner_preset"] == "modern" and cfg["algo"] == "dueling-q"
    assert LearnerConfig.from_dict(cfg["learner"]) == learner_preset("modern", "dueling-q")
    assert len((out / "episodes.csv").read_text().splitlines()) == 1 + 2
    assert cli.main(["train", "--resume", str(out), "--no-progress"]) == 0  # complete


def test_flags_go_on_top_of_the_preset_and_the_algorithm():
    cfg = _requested(["--learner-preset", "modern", "--algo", "sarsa", "--lr", "1e-3",
                      "--n-step", "5", "--no-action-mask"])
    lcfg = LearnerConfig.from_dict(cfg["learner"])
    assert (lcfg.lr, lcfg.n_step, lcfg.action_mask) == (1e-3, 5, False)
    assert lcfg.target_rule == "sarsa" and not lcfg.double_q  # the preset's double Q dropped
    assert lcfg == learner_preset("modern", "sarsa", lr=1e-3, n_step=5, action_mask=False)
    paper = _requested(["--algo", "q", "--envs-per-run", "4", "--replay-ratio", "0.5",
                        "--learning-starts", "100", "--activation", "relu",
                        "--hidden-layers", "2", "--loss", "huber", "--double-q",
                        "--epsilon-schedule", "linear-steps", "--epsilon-decay-steps", "10",
                        "--demo-margin-weight", "1", "--demo-margin", "0.5",
                        "--net", "mlp", "--replay-mode", "demos-kept", "--action-mask"])
    assert "learner_preset" not in paper  # a paper run's config.json is as it was
    assert LearnerConfig.from_dict(paper["learner"]) == LearnerConfig.for_algo(
        "q", envs_per_run=4, replay_ratio=0.5, learning_starts=100, activation="relu",
        hidden_layers=2, loss="huber", double_q=True, epsilon_schedule="linear-steps",
        epsilon_decay_steps=10, demo_margin_weight=1.0, demo_margin=0.5,
        replay_mode="demos-kept", action_mask=True)


def test_ffire_train_max_env_steps_is_recorded_resumed_and_held(tmp_path, capsys):
    from baselines import cli

    out = tmp_path / "run"
    argv = ["train", "--algo", "q", "--grid-size", "8", "--max-cycles", "30", "--episodes",
            "1000", "--max-env-steps", "45", "--seeds", "2", "--workers", "1", "--no-progress"]
    assert cli.main([*argv, "--out", str(out)]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["max_env_steps"] == 45 and RunConfig.from_dict(cfg).max_env_steps == 45
    rows = [line.split(",") for line in (out / "episodes.csv").read_text().splitlines()[1:]]
    for seed in ("0", "1"):  # each seed's logged episodes fit in its 45 steps
        assert 1 <= sum(int(r[3]) for r in rows if r[0] == seed) <= 45
    capsys.readouterr()
    assert cli.main(["train", "--resume", str(out), "--no-progress"]) == 0
    assert "complete" in capsys.readouterr().out
    assert cli.main(["train", "--resume", str(out), "--max-env-steps", "90",
                     "--no-progress"]) == 2
    assert "max_env_steps" in capsys.readouterr().err
    without = dict(cfg)
    del without["max_env_steps"]
    assert RunConfig.from_dict(without).max_env_steps is None
    assert "max_env_steps" not in RunConfig.from_dict(without).to_dict()


def test_a_combination_that_cannot_work_is_a_clear_error(capsys):
    from baselines import cli

    assert cli.main(["train", "--algo", "sarsa", "--double-q", "--out", "/nonexistent/x",
                     "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "double_q" in err and "target_rule='q'" in err


def test_a_config_without_a_preset_reads_as_paper():
    cfg = _requested(["--algo", "q"])
    run = RunConfig.from_dict(cfg)
    assert run.learner_preset == "paper"
    assert RunConfig.from_dict(dict(cfg, learner_preset="modern")).learner_preset == "modern"
    with pytest.raises(Exception, match="unknown preset"):
        RunConfig.from_dict(dict(cfg, learner_preset="future"))
