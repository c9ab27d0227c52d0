"""Demonstrations (docs/baselines.md): cut at containment, successes only, file format."""

from __future__ import annotations

import json

import numpy as np
import pytest

from baselines.agents.demos import Transitions, generate_demos, load_demos, read_metadata, save_demos
from baselines.agents.scripted import allowed_actions
from ffire_marl.config import FireConfig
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


def test_multi_bulldozer_and_bad_counts_refused():
    with pytest.raises(ValueError, match="n_bulldozers"):
        generate_demos(CFG.replace(n_bulldozers=2), 5)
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
