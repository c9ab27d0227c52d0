"""Demonstrations (docs/baselines.md): cut at containment, successes only, file format."""

from __future__ import annotations

import json

import numpy as np
import pytest

from baselines.agents.demos import Transitions, generate_demos, load_demos, read_metadata, save_demos
from baselines.agents.scripted import allowed_actions
from baselines.agents.team import TeamPolicy
from ffire_marl.config import SCENARIOS, FireConfig
from ffire_marl.core import FireCore

CFG = FireConfig(grid_size=10)


@pytest.fixture(scope="module")
def demos() -> Transitions:
    return generate_demos(CFG, 40, seed=3, num_envs=16)


def episodes(tr: Transitions):
    ends = np.cumsum(tr.episode_lengths)
    starts = ends - tr.episode_lengths
    return list(zip(starts, ends))


def test_shapes_and_dtypes(demos):
    T = len(demos)
    assert demos.n_episodes == 40 and T == int(demos.episode_lengths.sum())
    assert demos.obs.shape == (T, 3, 10, 10) and demos.obs.dtype == np.uint8
    assert demos.next_obs.shape == (T, 3, 10, 10) and demos.next_obs.dtype == np.uint8
    assert demos.actions.dtype == np.int64 and demos.next_actions.dtype == np.int64
    assert demos.rewards.dtype == np.float32 and demos.dones.dtype == np.bool_
    assert demos.episode_lengths.dtype == np.int64
    assert set(np.unique(demos.actions)) <= {0, 1, 2, 3}
    assert demos.stats.episodes == 40 and demos.stats.transitions == T
    assert demos.stats.attempts >= 40


def test_every_episode_ends_with_containment_and_is_not_terminal(demos):
    for s, e in episodes(demos):
        assert demos.rewards[e - 1] == 1000.0
        assert np.all(demos.rewards[s:e - 1] == -1.0)
        assert not demos.dones[s:e].any()


def test_transitions_chain_within_episodes(demos):
    for s, e in episodes(demos):
        np.testing.assert_array_equal(demos.next_obs[s:e - 1], demos.obs[s + 1:e])
        np.testing.assert_array_equal(demos.next_actions[s:e - 1], demos.actions[s + 1:e])
        # the cut transition's next action is what the rule would do from s'
        ys, xs = np.nonzero(demos.next_obs[e - 1, 0])
        assert len(xs) == 1
        assert demos.next_actions[e - 1] in allowed_actions(xs[0], ys[0], CFG.fire_origin[0])


def test_episodes_replay_exactly_in_the_core(demos):
    """Stepping the stored actions from the stored start reproduces every transition, and
    the containment reward comes exactly on the last one."""
    core = FireCore(CFG, num_envs=1, seed=0)
    for s, e in episodes(demos)[:15]:
        ys, xs = np.nonzero(demos.obs[s, 0])
        core.reset(starts=np.array([[[xs[0], ys[0]]]]))
        np.testing.assert_array_equal(core.observe()[0, 0], demos.obs[s])
        for t in range(s, e):
            res = core.step(np.array([[demos.actions[t]]]))
            assert res.rewards[0, 0] == demos.rewards[t]
            assert bool(res.newly_contained[0]) == (t == e - 1)
            np.testing.assert_array_equal(core.observe()[0, 0], demos.next_obs[t])
        assert not core.done[0]


def test_deterministic_under_a_seed(demos):
    again = generate_demos(CFG, 40, seed=3, num_envs=16)
    for f in ("obs", "actions", "rewards", "next_obs", "next_actions", "dones", "episode_lengths"):
        np.testing.assert_array_equal(getattr(again, f), getattr(demos, f))
    other = generate_demos(CFG, 40, seed=4, num_envs=16)
    assert not np.array_equal(other.episode_lengths, demos.episode_lengths)


def test_mean_transitions_per_episode_near_the_paper():
    tr = generate_demos(CFG, 400, seed=0)
    # the authors' logs: ~36.2k memories per 1000 demos on 10x10 (paper: "35")
    assert 33.0 < len(tr) / tr.n_episodes < 39.5


def test_invert_dug_plane_is_what_is_stored():
    cfg = CFG.replace(invert_dug_plane=True)
    tr = generate_demos(cfg, 3, seed=0, num_envs=4)
    # the start cell is dug: 0 there in the inverted plane, 1 on (most) other cells
    ys, xs = np.nonzero(tr.obs[0, 0])
    assert tr.obs[0, 2, ys[0], xs[0]] == 0 and tr.obs[0, 2].sum() == 99


def test_bad_policy_and_counts_refused():
    with pytest.raises(ValueError, match="policy"):
        generate_demos(CFG, 5, policy="greedy")
    for n in (0, -3):
        with pytest.raises(ValueError, match="positive"):
            generate_demos(CFG, n)


def test_impossible_containment_raises_clearly():
    # huge heat: every neighbour of a burning cell ignites at once, the fire reaches the
    # border in a few steps, before any ring can close
    hot = CFG.replace(heat_potential=100.0)
    with pytest.raises(RuntimeError, match="reached containment"):
        generate_demos(hot, 5, seed=0, num_envs=8, max_attempts=64)


# -- file format ------------------------------------------------------------------------
def test_save_load_round_trip(demos, tmp_path):
    path = save_demos(tmp_path / "d.npz", demos, CFG, seed=3)
    assert path.exists()
    meta = read_metadata(path)
    assert meta["config"] == CFG.to_dict() and meta["seed"] == 3
    assert meta["count"] == 40 and meta["transitions"] == len(demos)
    back = load_demos(path, FireConfig(grid_size=10))
    for f in ("obs", "actions", "rewards", "next_obs", "next_actions", "dones", "episode_lengths"):
        a, b = getattr(back, f), getattr(demos, f)
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("change,field", [
    (dict(grid_size=14), "grid_size"),
    (dict(invert_dug_plane=True), "invert_dug_plane"),
    (dict(heat_factor=0.6), "heat_factor"),
    (dict(reward_mode="sum"), "reward_mode"),
    (dict(max_cycles=100), "max_cycles"),
    (dict(start_radii=(1, 2)), "start_radii"),
])
def test_metadata_mismatch_refused(demos, tmp_path, change, field):
    path = save_demos(tmp_path / "d.npz", demos, CFG, seed=3)
    with pytest.raises(ValueError, match=field):
        load_demos(path, CFG.replace(**change))


def test_missing_and_corrupt_files_refused(demos, tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.npz"):
        load_demos(tmp_path / "nope.npz", CFG)
    bad = tmp_path / "garbage.npz"
    bad.write_bytes(b"this is not a zip file")
    with pytest.raises(ValueError, match="garbage.npz"):
        load_demos(bad, CFG)
    # a valid .npz that is not a demonstrations file
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(ValueError, match="other.npz"):
        load_demos(other, CFG)
    # a truncated demonstrations file
    good = save_demos(tmp_path / "good.npz", demos, CFG, seed=3)
    cut = tmp_path / "cut.npz"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(ValueError, match="cut.npz"):
        load_demos(cut, CFG)
    # wrong metadata version
    arrays = dict(np.load(good))
    meta = json.loads(str(arrays.pop("metadata")))
    meta["format_version"] = 99
    v99 = tmp_path / "v99.npz"
    np.savez(v99, metadata=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(ValueError, match="version"):
        load_demos(v99, CFG)


def test_cli_writes_a_file(tmp_path, capsys):
    from baselines.cli import main

    out = tmp_path / "demos_10.npz"
    assert main(["demos", "--grid-size", "10", "--count", "12", "--seed", "0",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "12 episodes" in text and "transitions" in text and "attempts" in text
    assert len(load_demos(out, CFG).episode_lengths) == 12


@pytest.mark.parametrize("count", ["0", "-5"])
def test_cli_refuses_non_positive_count(tmp_path, count):
    from baselines.cli import main

    with pytest.raises(SystemExit) as e:
        main(["demos", "--count", count, "--out", str(tmp_path / "x.npz")])
    assert e.value.code == 2
    assert not (tmp_path / "x.npz").exists()


def test_a_file_written_before_a_config_field_existed_loads(demos, tmp_path):
    # a rule field added later takes its default, which is what the file's episodes ran
    path = save_demos(tmp_path / "d.npz", demos, CFG, seed=3)
    arrays = dict(np.load(path))
    meta = json.loads(str(arrays.pop("metadata")))
    del meta["config"]["ignition_temperature"]
    old = tmp_path / "old.npz"
    np.savez(old, metadata=np.array(json.dumps(meta)), **arrays)
    np.testing.assert_array_equal(load_demos(old, CFG).actions, demos.actions)
    meta["config"]["bogus_field"] = 1
    np.savez(old, metadata=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(ValueError, match="bogus_field"):
        load_demos(old, CFG)


def test_single_bulldozer_transitions_name_bulldozer_zero(demos):
    assert demos.policy == "clockwise" and not demos.keep_deaths
    assert demos.agents.dtype == np.int64 and not demos.agents.any()
    np.testing.assert_array_equal(demos.episode_steps, demos.episode_lengths)
    assert demos.stats.steps == len(demos)


def test_a_file_written_before_team_demonstrations_loads(demos, tmp_path):
    # no agents / episode_steps arrays, no n_bulldozers / policy keys: a k = 1 clockwise file
    path = save_demos(tmp_path / "d.npz", demos, CFG, seed=3)
    arrays = dict(np.load(path))
    meta = json.loads(str(arrays.pop("metadata")))
    for k in ("n_bulldozers", "policy", "keep_deaths"):
        del meta[k]
    old = tmp_path / "old.npz"
    np.savez(old, metadata=np.array(json.dumps(meta)),
             **{k: v for k, v in arrays.items() if k not in ("agents", "episode_steps")})
    back = load_demos(old, CFG)
    assert back.policy == "clockwise" and not back.agents.any()
    np.testing.assert_array_equal(back.episode_steps, demos.episode_lengths)


# -- team demonstrations (k > 1) ----------------------------------------------------------
CFG2 = FireConfig(grid_size=10, n_bulldozers=2)


@pytest.fixture(scope="module")
def team() -> Transitions:
    return generate_demos(CFG2, 30, seed=1, num_envs=8)


def steps_of(tr: Transitions, s: int, e: int) -> list[np.ndarray]:
    """The transition indices of each env step of the episode [s, e): a new step starts
    wherever the bulldozer index does not grow."""
    new = np.flatnonzero(np.diff(tr.agents[s:e]) <= 0) + 1
    return np.split(np.arange(s, e), new)


def test_team_defaults_shapes_and_metadata(team, tmp_path):
    T = len(team)
    assert team.policy == "team" and team.n_episodes == 30
    assert team.obs.shape == (T, 4, 10, 10) and team.next_obs.shape == (T, 4, 10, 10)
    assert team.agents.dtype == np.int64 and set(np.unique(team.agents)) == {0, 1}
    assert team.stats.steps == int(team.episode_steps.sum())
    # no death is kept by default: every bulldozer has a transition on every step
    np.testing.assert_array_equal(team.episode_lengths, 2 * team.episode_steps)
    assert not team.dones.any()
    meta = read_metadata(save_demos(tmp_path / "t.npz", team, CFG2, seed=1))
    assert meta["n_bulldozers"] == 2 and meta["policy"] == "team" and not meta["keep_deaths"]
    assert meta["config"]["n_bulldozers"] == 2 and meta["transitions"] == T


def test_team_episodes_end_with_containment(team):
    for ep, (s, e) in enumerate(episodes(team)):
        steps = steps_of(team, s, e)
        assert len(steps) == team.episode_steps[ep]
        for idx in steps:  # bulldozers 0..k-1 in order, one reward for the team
            np.testing.assert_array_equal(team.agents[idx], np.arange(len(idx)))
            assert len(set(team.rewards[idx])) == 1
        assert np.all(team.rewards[steps[-1]] == 1000.0)
        assert np.all(team.rewards[s:steps[-1][0]] == -1.0)


def test_team_transitions_chain_step_to_step(team):
    """next_obs / next_actions of a bulldozer's transition are its obs / action one step
    later: k transitions on, since every bulldozer is alive throughout."""
    k = 2
    for s, e in episodes(team):
        np.testing.assert_array_equal(team.next_obs[s:e - k], team.obs[s + k:e])
        np.testing.assert_array_equal(team.next_actions[s:e - k], team.actions[s + k:e])
        # each bulldozer sees itself in plane 0 and the other in plane 3
        for t in range(s, e):
            assert team.obs[t, 0].sum() == 1 and team.obs[t, 3].sum() == 1


def replay_team(cfg: FireConfig, seed: int, steps: int):
    """``steps`` steps of env 0 (seeded ``seed``, as generate_demos seeds it) under the
    team heuristic: yields (obs (k, C, N, N), actions, rewards, next obs, contained)."""
    core, policy = FireCore(cfg, num_envs=1, seed=seed), TeamPolicy(cfg)
    core.reset()
    obs = core.observe()
    for _ in range(steps):
        act = policy(obs, core)
        res = core.step(act)
        nxt = core.observe()
        yield obs[0], act[0], res.rewards[0].copy(), nxt[0], bool(res.newly_contained[0])
        obs = nxt


def test_team_transitions_are_the_cores_observations_and_rewards():
    """Two episodes on one env, replayed through the core: the first episode's
    transitions, bulldozer by bulldozer, are exactly what the core showed and paid."""
    tr = generate_demos(CFG2, 2, seed=0, num_envs=1)
    assert tr.stats.attempts == 2  # both attempts contained: episode 0 is env 0's first
    n = int(tr.episode_steps[0])
    for j, (obs, act, rew, nxt, contained) in enumerate(replay_team(CFG2, 0, n)):
        for i in range(2):
            t = 2 * j + i
            assert tr.agents[t] == i and tr.actions[t] == act[i]
            assert tr.rewards[t] == np.float32(rew[i]) and not tr.dones[t]
            np.testing.assert_array_equal(tr.obs[t], obs[i])
            np.testing.assert_array_equal(tr.next_obs[t], nxt[i])
        assert contained == (j == n - 1)
    # the cut step's next actions: the heuristic's on s' (idle: the fire is contained)
    core, policy = FireCore(CFG2, num_envs=1, seed=0), TeamPolicy(CFG2)
    core.reset()
    for _, act, _, _, _ in replay_team(CFG2, 0, n):
        core.step(act[None])
    np.testing.assert_array_equal(tr.next_actions[2 * n - 2:2 * n],
                                  policy(core.observe(), core)[0])


def test_team_deterministic_and_clockwise_selectable(team):
    again = generate_demos(CFG2, 30, seed=1, num_envs=8)
    for f in ("obs", "actions", "rewards", "next_obs", "next_actions", "dones",
              "episode_lengths", "agents", "episode_steps"):
        np.testing.assert_array_equal(getattr(again, f), getattr(team, f))
    cw = generate_demos(CFG2, 5, seed=1, num_envs=8, policy="clockwise")
    assert cw.policy == "clockwise"
    for s, e in episodes(cw):
        # k clockwise agents, each on its own: each action is one its quadrant allows
        for t in range(s, e):
            ys, xs = np.nonzero(cw.obs[t, 0])
            assert cw.actions[t] in allowed_actions(xs[0], ys[0], CFG2.fire_origin[0])


DEATHS = FireConfig(grid_size=14, n_bulldozers=3, wind_speed=0.8, diagonal_spread=True,
                    heat_potential=0.5)
"""A fast windy fire on which k clockwise agents sometimes die before containment."""


def test_keep_deaths_death_transition_is_terminal_and_last():
    tr = generate_demos(DEATHS, 200, seed=1, num_envs=64, policy="clockwise", keep_deaths=True)
    assert tr.keep_deaths and tr.dones.sum() >= 1
    for ep, (s, e) in enumerate(episodes(tr)):
        steps = steps_of(tr, s, e)
        assert len(steps) == tr.episode_steps[ep]
        alive = set(range(3))
        for idx in steps:  # the bulldozers alive at the step's start, in order
            assert list(tr.agents[idx]) == sorted(alive)
            for t in idx:
                if tr.dones[t]:  # died: it is off plane 0 in s', and gone afterwards
                    assert tr.next_obs[t, 0].sum() == 0
                    alive.discard(int(tr.agents[t]))
        assert sum(len(idx) for idx in steps) == tr.episode_lengths[ep]
        assert alive and not tr.dones[steps[-1]].all()  # the survivors contained the fire
        assert tr.rewards[steps[-1][0]] == 1000.0
    # by default, no kept episode holds a death
    assert not generate_demos(DEATHS, 50, seed=1, num_envs=64, policy="clockwise").dones.any()


@pytest.mark.parametrize("change,message", [
    (dict(n_bulldozers=1), "n_bulldozers=2, this run has 1"),
    (dict(n_bulldozers=3), "n_bulldozers=2, this run has 3"),
    (dict(grid_size=14), "grid_size=10, this run has 14"),
    (SCENARIOS["windy"], "wind_direction=0.0, this run has 90.0; wind_speed=0.0, this run has 0.8"),
])
def test_team_file_of_another_config_refused(team, tmp_path, change, message):
    path = save_demos(tmp_path / "t.npz", team, CFG2, seed=1)
    back = load_demos(path, CFG2)
    for f in ("obs", "actions", "agents", "episode_steps", "episode_lengths"):
        np.testing.assert_array_equal(getattr(back, f), getattr(team, f))
    assert back.policy == "team"
    with pytest.raises(ValueError, match=message):
        load_demos(path, CFG2.replace(**change))


def test_team_file_without_agents_refused(team, tmp_path):
    path = save_demos(tmp_path / "t.npz", team, CFG2, seed=1)
    arrays = dict(np.load(path))
    del arrays["agents"]
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    with pytest.raises(ValueError, match="agents"):
        load_demos(bad, CFG2)


def test_cli_team_demos(tmp_path, capsys):
    from baselines.cli import main

    out = tmp_path / "team.npz"
    assert main(["demos", "--grid-size", "10", "--n-bulldozers", "2", "--episodes", "3",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "3 episodes" in text and "team policy, 2 bulldozer(s)" in text
    meta = read_metadata(out)
    assert meta["n_bulldozers"] == 2 and meta["policy"] == "team" and meta["count"] == 3
    tr = load_demos(out, CFG2)
    np.testing.assert_array_equal(tr.episode_lengths, 2 * tr.episode_steps)
    assert main(["demos", "--grid-size", "10", "--n-bulldozers", "2", "--count", "2",
                 "--policy", "clockwise", "--out", str(out)]) == 0
    assert read_metadata(out)["policy"] == "clockwise"
