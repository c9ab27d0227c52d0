"""The PettingZoo adapter ``ffire_marl.forest_fire_v0``: API conformance, determinism,
input validation and the multi-bulldozer rules as seen through the env."""

from __future__ import annotations

import os
import types

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
)

from ffire_marl import FireConfig, FireCore, forest_fire_v0
from ffire_marl.forest_fire_v0 import ForestFireParallelEnv

KS = [1, 3]
M = 5  # fire origin (N // 2) on the default 10 x 10 grid


def first_three(k):
    return [f"bulldozer_{i}" for i in range(k)]


# --------------------------------------------------------------------------------------
# PettingZoo's own test suite
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("k", KS)
def test_parallel_api(k):
    parallel_api_test(forest_fire_v0.parallel_env(n_bulldozers=k), num_cycles=300)


@pytest.mark.parametrize("k", KS)
def test_aec_api(k):
    api_test(forest_fire_v0.env(n_bulldozers=k), num_cycles=300)


@pytest.mark.parametrize("k", KS)
def test_parallel_seed(k):
    parallel_seed_test(lambda: forest_fire_v0.parallel_env(n_bulldozers=k), num_cycles=300)


@pytest.mark.parametrize("k", KS)
def test_aec_seed(k):
    seed_test(lambda: forest_fire_v0.env(n_bulldozers=k), num_cycles=300)


@pytest.mark.parametrize("k", KS)
def test_max_cycles(k):
    # max_cycles_test resets without a seed and samples actions without a mask, and it
    # requires the episode to last exactly max_cycles = 4 steps. With the paper's start
    # radii a bulldozer can walk into the fire on step 1 (about 4 % of episodes), so the
    # test would be flaky; on the radius-4 ring no bulldozer can reach the fire before
    # step 4, which makes it deterministic while exercising the same module functions.
    mod = types.SimpleNamespace(
        parallel_env=lambda **kw: forest_fire_v0.parallel_env(n_bulldozers=k, start_radii=(4,), **kw),
        env=lambda **kw: forest_fire_v0.env(n_bulldozers=k, start_radii=(4,), **kw),
    )
    max_cycles_test(mod)


@pytest.mark.parametrize("k", KS)
def test_render(k):
    render_test(lambda render_mode=None: forest_fire_v0.env(render_mode=render_mode, n_bulldozers=k))


def test_module_surface():
    assert forest_fire_v0.raw_env().metadata["name"] == "forest_fire_v0"
    par = forest_fire_v0.parallel_env()
    assert isinstance(par, ForestFireParallelEnv)
    assert par.metadata["is_parallelizable"] is True
    assert set(par.metadata["render_modes"]) == {"human", "rgb_array", "ansi"}
    assert par.metadata["render_fps"] > 0
    import ffire_marl

    assert ffire_marl.forest_fire_v0 is forest_fire_v0


# --------------------------------------------------------------------------------------
# spaces, reset, infos, state
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("k,n", [(1, 10), (3, 10), (1, 14), (2, 7)])
def test_spaces_and_reset(k, n):
    env = forest_fire_v0.parallel_env(grid_size=n, n_bulldozers=k)
    c = 3 if k == 1 else 4
    assert env.possible_agents == first_three(k)
    for a in env.possible_agents:
        assert env.observation_space(a).shape == (c, n, n)
        assert env.observation_space(a).dtype == np.int8
        assert env.action_space(a).n == 4
        assert env.observation_space(a) is env.observation_space(a)
        assert env.action_space(a) is env.action_space(a)
    assert env.agents == []
    obs, infos = env.reset(seed=3)
    assert env.agents == env.possible_agents
    for a in env.agents:
        assert env.observation_space(a).contains(obs[a])
        assert obs[a][0].sum() == 1                      # itself
        assert obs[a][1].sum() == 1 and obs[a][1, n // 2, n // 2] == 1  # the fire
        assert obs[a][2].sum() == k                      # k dug start cells
        if k > 1:
            assert obs[a][3].sum() == k - 1
        info = infos[a]
        assert info["action_mask"].dtype == np.int8 and info["action_mask"].shape == (4,)
        assert info["contained"] is False
        assert info["n_burning"] == 1
        assert info["undamaged_fraction"] == pytest.approx((n * n - 1 - k) / n**2)
        assert info["died"] is False


def test_observations_are_fresh_and_views_of_the_core():
    env = forest_fire_v0.parallel_env(n_bulldozers=2)
    obs, infos = env.reset(seed=0, options={"starts": {"bulldozer_0": (1, 1), "bulldozer_1": (8, 8)}})
    keep = {a: o.copy() for a, o in obs.items()}
    mkeep = {a: i["action_mask"].copy() for a, i in infos.items()}
    np.testing.assert_array_equal(obs["bulldozer_0"], env.core.observe()[0, 0])
    for _ in range(5):
        obs2, _, _, _, infos2 = env.step({"bulldozer_0": 1, "bulldozer_1": 0})
    for a in keep:
        np.testing.assert_array_equal(obs[a], keep[a])      # not mutated by later steps
        np.testing.assert_array_equal(infos[a]["action_mask"], mkeep[a])
    assert not np.shares_memory(obs["bulldozer_0"], obs["bulldozer_1"])
    np.testing.assert_array_equal(obs2["bulldozer_1"], env.core.observe()[0, 1])
    np.testing.assert_array_equal(infos2["bulldozer_0"]["action_mask"], env.core.action_masks()[0, 0])


def test_reset_starts_option():
    env = forest_fire_v0.parallel_env(n_bulldozers=3)
    starts = {"bulldozer_0": (0, 0), "bulldozer_1": (9, 9), "bulldozer_2": np.array([2, 7])}
    obs, _ = env.reset(options={"starts": starts})
    for a, (x, y) in starts.items():
        assert obs[a][0, y, x] == 1 and obs[a][0].sum() == 1
    assert env.core.pos[0].tolist() == [[0, 0], [9, 9], [2, 7]]


def test_reset_ignores_unknown_options_and_seed_equals_core():
    env = forest_fire_v0.parallel_env()
    obs, _ = env.reset(seed=11, options={"something_else": 1})
    core = FireCore(FireConfig(), num_envs=1, seed=11)
    core.reset()
    np.testing.assert_array_equal(obs["bulldozer_0"], core.observe()[0, 0])


def test_state():
    env = forest_fire_v0.parallel_env(n_bulldozers=3)
    obs, _ = env.reset(seed=1)
    s = env.state()
    assert env.state_space.contains(s) and s.shape == (5, 10, 10)
    assert env.state_plane_names == ["bulldozer_0", "bulldozer_1", "bulldozer_2", "burning", "dug"]
    np.testing.assert_array_equal(s[3:], obs["bulldozer_0"][1:3])
    for k, a in enumerate(env.possible_agents):  # one plane per bulldozer: who is where
        np.testing.assert_array_equal(s[k], obs[a][0])
    aec = forest_fire_v0.env(n_bulldozers=3)
    aec.reset(seed=1)
    np.testing.assert_array_equal(aec.state(), s)


def test_max_cycles_attribute_setter():
    env = forest_fire_v0.parallel_env(start_radii=(3,))
    assert env.max_cycles is None
    env.max_cycles = 3
    env.reset(seed=0)
    for t in range(3):
        _, _, term, trunc, _ = env.step({"bulldozer_0": 0 if env.core.pos[0, 0, 1] > M else 1})
    assert trunc == {"bulldozer_0": True} and term == {"bulldozer_0": False}
    assert env.agents == []
    with pytest.raises(ValueError, match="max_cycles"):
        env.max_cycles = 0


# --------------------------------------------------------------------------------------
# determinism
# --------------------------------------------------------------------------------------
def run_episode(env, seed, action_seed, max_steps=1000):
    rng = np.random.default_rng(action_seed)
    obs, infos = env.reset(seed=seed)
    trace = [({a: o.copy() for a, o in obs.items()}, None, None, None)]
    for _ in range(max_steps):
        if not env.agents:
            break
        acts = {a: int(rng.integers(4)) for a in env.agents}
        obs, rew, term, trunc, infos = env.step(acts)
        trace.append(({a: o.copy() for a, o in obs.items()}, rew, term, trunc))
    return trace


def assert_same_trace(t1, t2):
    assert len(t1) == len(t2)
    for (o1, r1, te1, tr1), (o2, r2, te2, tr2) in zip(t1, t2):
        assert o1.keys() == o2.keys()
        for a in o1:
            np.testing.assert_array_equal(o1[a], o2[a])
        assert r1 == r2 and te1 == te2 and tr1 == tr2


@pytest.mark.parametrize("k", KS)
def test_multi_step_determinism(k):
    for seed in (0, 7, 123):
        t1 = run_episode(forest_fire_v0.parallel_env(n_bulldozers=k), seed, seed + 1)
        t2 = run_episode(forest_fire_v0.parallel_env(n_bulldozers=k), seed, seed + 1)
        assert_same_trace(t1, t2)
        # the same env object, reseeded after other episodes, repeats it too
        env = forest_fire_v0.parallel_env(n_bulldozers=k)
        run_episode(env, seed + 1000, 5)
        assert_same_trace(t1, run_episode(env, seed, seed + 1))
        assert len(t1) > 1


# --------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs,field",
    [
        ({"grid_size": 4}, "grid_size"),
        ({"start_radii": (5,)}, "start_radii"),
        ({"n_bulldozers": 100}, "n_bulldozers"),
        ({"fuel": -1}, "fuel"),
        ({"reward_mode": "max"}, "reward_mode"),
        ({"max_cycles": 0}, "max_cycles"),
    ],
)
@pytest.mark.parametrize("ctor", [forest_fire_v0.parallel_env, forest_fire_v0.env, forest_fire_v0.raw_env])
def test_impossible_config(ctor, kwargs, field):
    with pytest.raises(ValueError, match=field):
        ctor(**kwargs)


def test_config_keyword_and_unknown_kwargs():
    cfg = FireConfig(grid_size=14, n_bulldozers=2, start_radii=(1, 2))
    env = forest_fire_v0.parallel_env(config=cfg)
    assert env.config is cfg and env.observation_space("bulldozer_1").shape == (4, 14, 14)
    assert forest_fire_v0.parallel_env(start_radii=[1, 2]).config.start_radii == (1, 2)
    with pytest.raises(ValueError, match="not both"):
        forest_fire_v0.parallel_env(config=cfg, grid_size=10)
    with pytest.raises(TypeError, match="wind"):
        forest_fire_v0.parallel_env(wind=3)
    with pytest.raises(TypeError, match="config"):
        forest_fire_v0.parallel_env(config={"grid_size": 10})
    with pytest.raises(ValueError, match="render_mode"):
        forest_fire_v0.parallel_env(render_mode="video")


def test_unknown_agent():
    env = forest_fire_v0.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="bulldozer_7"):
        env.step({"bulldozer_0": 0, "bulldozer_7": 1})
    with pytest.raises(ValueError, match="firefighter"):
        env.step({"firefighter": 1})
    with pytest.raises(ValueError, match="bulldozer_1"):
        env.action_space("bulldozer_1")
    with pytest.raises(ValueError, match="nobody"):
        env.observation_space("nobody")


@pytest.mark.parametrize("bad", [4, -1, 17, np.int64(4), np.array(-2)])
def test_out_of_range_action(bad):
    env = forest_fire_v0.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=rf"bulldozer_0.*{int(bad)}"):
        env.step({"bulldozer_0": bad})


@pytest.mark.parametrize("bad", [1.0, np.float32(2), True, np.bool_(True), "1", None, [1], np.array([1]), 2 + 0j])
def test_non_integer_action(bad):
    env = forest_fire_v0.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="bulldozer_0"):
        env.step({"bulldozer_0": bad})


@pytest.mark.parametrize("good", [0, 3, np.int64(1), np.int32(2), np.uint8(3), np.array(1), np.array(2, np.int16)])
def test_integer_like_actions_accepted(good):
    env = forest_fire_v0.parallel_env()
    env.reset(seed=0, options={"starts": {"bulldozer_0": (1, 1)}})
    env.step({"bulldozer_0": good})
    dx, dy = [(0, -1), (0, 1), (1, 0), (-1, 0)][int(good)]
    assert env.core.pos[0, 0].tolist() == [max(0, 1 + dx), max(0, 1 + dy)]


def test_bad_input_leaves_state_untouched():
    env = forest_fire_v0.parallel_env(n_bulldozers=2)
    env.reset(seed=0)
    before = env.core.cell.copy(), env.core.pos.copy(), int(env.core.steps[0])
    for acts in ({"bulldozer_0": 1}, {"bulldozer_0": 1, "bulldozer_1": 9}, {"bulldozer_0": 1, "x": 0}):
        with pytest.raises(ValueError):
            env.step(acts)
    np.testing.assert_array_equal(env.core.cell, before[0])
    np.testing.assert_array_equal(env.core.pos, before[1])
    assert env.core.steps[0] == before[2]


def test_missing_action_for_live_bulldozer():
    env = forest_fire_v0.parallel_env(n_bulldozers=3)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="bulldozer_2"):
        env.step({"bulldozer_0": 0, "bulldozer_1": 1})
    with pytest.raises(ValueError, match="bulldozer_0"):
        env.step({})
    with pytest.raises(ValueError, match="dict"):
        env.step([0, 1, 2])


def test_step_before_reset_and_after_end():
    env = forest_fire_v0.parallel_env()
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    env.reset(options={"starts": {"bulldozer_0": (M + 1, M)}})
    _, rew, term, _, _ = env.step({"bulldozer_0": 3})  # west, into the fire
    assert term == {"bulldozer_0": True} and rew == {"bulldozer_0": -1000.0}
    assert env.agents == []
    assert env.step({}) == ({}, {}, {}, {}, {})
    assert env.step({}) == ({}, {}, {}, {}, {})
    with pytest.raises(ValueError, match="bulldozer_0"):
        env.step({"bulldozer_0": 0})


@pytest.mark.parametrize(
    "starts,match",
    [
        ({"bulldozer_0": (1, 1)}, "bulldozer_1"),                                       # missing
        ({"bulldozer_0": (1, 1), "bulldozer_1": (2, 2), "bulldozer_9": (3, 3)}, "bulldozer_9"),
        ({"bulldozer_0": (1, 1), "bulldozer_1": (2, 2, 2)}, "bulldozer_1"),              # shape
        ({"bulldozer_0": (1.5, 1), "bulldozer_1": (2, 2)}, "bulldozer_0"),               # float
        ({"bulldozer_0": (1, 1), "bulldozer_1": (10, 2)}, "bulldozer_1"),                # off grid
        ({"bulldozer_0": (1, 1), "bulldozer_1": (M, M)}, "fire"),                        # on the fire
        ([(1, 1), (2, 2)], "dict"),
    ],
)
def test_bad_starts(starts, match):
    env = forest_fire_v0.parallel_env(n_bulldozers=2)
    with pytest.raises(ValueError, match=match):
        env.reset(options={"starts": starts})


def test_bad_seed_and_options():
    env = forest_fire_v0.parallel_env()
    for seed in (-1, 1.5, "3", True):
        with pytest.raises(ValueError, match="seed"):
            env.reset(seed=seed)
    with pytest.raises(ValueError, match="starts"):
        env.reset(options={"start": (1, 1)})
    with pytest.raises(ValueError, match="options"):
        env.reset(options=[1])


def test_aec_env_rejects_out_of_bounds():
    env = forest_fire_v0.env()
    env.reset(seed=0)
    with pytest.raises(AssertionError):
        env.step(4)


# --------------------------------------------------------------------------------------
# several bulldozers
# --------------------------------------------------------------------------------------
def two_starts():
    # bulldozer_0 just east of the fire; bulldozer_1 far away in the north-west
    return {"starts": {"bulldozer_0": (M + 1, M), "bulldozer_1": (1, 1)}}


def test_dead_bulldozer_leaves_agents_team_reward():
    env = forest_fire_v0.parallel_env(n_bulldozers=2)
    env.reset(seed=0, options=two_starts())
    obs, rew, term, trunc, infos = env.step({"bulldozer_0": 3, "bulldozer_1": 0})
    assert set(obs) == set(rew) == set(term) == set(trunc) == set(infos) == {"bulldozer_0", "bulldozer_1"}
    assert term == {"bulldozer_0": True, "bulldozer_1": False}
    assert trunc == {"bulldozer_0": False, "bulldozer_1": False}
    assert rew == {"bulldozer_0": -1000.0, "bulldozer_1": -1000.0}  # team: any death counts
    assert infos["bulldozer_0"]["died"] is True and infos["bulldozer_1"]["died"] is False
    assert env.agents == ["bulldozer_1"]
    assert obs["bulldozer_0"][0].sum() == 0      # a dead bulldozer sees no self
    assert obs["bulldozer_1"][3].sum() == 0      # ... and is not seen by the others
    assert infos["bulldozer_1"]["action_mask"].sum() > 0
    np.testing.assert_array_equal(infos["bulldozer_0"]["action_mask"], 0)
    # the survivor plays on alone; an action for the dead one is ignored, a name that is
    # no bulldozer's is refused
    twin = forest_fire_v0.parallel_env(n_bulldozers=2)
    twin.reset(seed=0, options=two_starts())
    twin.step({"bulldozer_0": 3, "bulldozer_1": 0})
    obs, rew, term, trunc, infos = env.step({"bulldozer_0": 2, "bulldozer_1": 1})
    assert set(obs) == {"bulldozer_1"} and rew == {"bulldozer_1": -1.0}
    assert term == {"bulldozer_1": False}
    obs_twin = twin.step({"bulldozer_1": 1})[0]
    np.testing.assert_array_equal(obs["bulldozer_1"], obs_twin["bulldozer_1"])
    with pytest.raises(ValueError, match="bulldozer_7"):
        env.step({"bulldozer_1": 1, "bulldozer_7": 0})


def test_individual_reward_sharing():
    env = forest_fire_v0.parallel_env(n_bulldozers=2, reward_sharing="individual")
    env.reset(seed=0, options=two_starts())
    _, rew, term, _, _ = env.step({"bulldozer_0": 3, "bulldozer_1": 0})
    assert rew == {"bulldozer_0": -1000.0, "bulldozer_1": -1.0}
    assert term == {"bulldozer_0": True, "bulldozer_1": False}


def test_all_dead_terminates_everyone():
    env = forest_fire_v0.parallel_env(n_bulldozers=2)
    env.reset(options={"starts": {"bulldozer_0": (M + 1, M), "bulldozer_1": (M, M - 1)}})
    _, rew, term, trunc, _ = env.step({"bulldozer_0": 3, "bulldozer_1": 1})
    assert term == {"bulldozer_0": True, "bulldozer_1": True}
    assert not any(trunc.values()) and env.agents == []


def test_truncation_for_all_remaining():
    env = forest_fire_v0.parallel_env(n_bulldozers=3, max_cycles=5)
    env.reset(options={"starts": {"bulldozer_0": (M + 1, M), "bulldozer_1": (1, 1), "bulldozer_2": (8, 8)}})
    _, _, term, _, _ = env.step({"bulldozer_0": 3, "bulldozer_1": 2, "bulldozer_2": 3})
    assert term["bulldozer_0"] and env.agents == ["bulldozer_1", "bulldozer_2"]
    for t in range(2, 6):
        _, _, term, trunc, _ = env.step({"bulldozer_1": 2 if t % 2 else 3, "bulldozer_2": 0 if t % 2 else 1})
    assert trunc == {"bulldozer_1": True, "bulldozer_2": True}
    assert term == {"bulldozer_1": False, "bulldozer_2": False}
    assert env.agents == []


def test_burnout_terminates_everyone_with_the_same_reward():
    env = forest_fire_v0.parallel_env(n_bulldozers=3, fuel=1)
    env.reset(seed=4)
    _, rew, term, trunc, infos = env.step({a: 0 for a in env.agents})
    assert all(term.values()) and not any(trunc.values())
    p = infos["bulldozer_0"]["undamaged_fraction"]
    assert infos["bulldozer_0"]["n_burning"] == 0
    assert rew == {a: pytest.approx(1000.0 * p) for a in first_three(3)}


@pytest.mark.parametrize("seed", range(5))
def test_team_reward_equal_for_all_living(seed):
    env = forest_fire_v0.parallel_env(n_bulldozers=3)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    while env.agents:
        _, rew, _, _, _ = env.step({a: int(rng.integers(4)) for a in env.agents})
        assert len(set(rew.values())) == 1


# --------------------------------------------------------------------------------------
# the env is a view of the core: a property test
# --------------------------------------------------------------------------------------
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.sampled_from([5, 7, 10]),
    k=st.integers(1, 3),
    seed=st.integers(0, 2**32),
    actions=st.lists(st.lists(st.integers(0, 3), min_size=3, max_size=3), min_size=1, max_size=60),
    sharing=st.sampled_from(["team", "individual"]),
)
def test_env_matches_core(n, k, seed, actions, sharing):
    radii = tuple(range(1, n - 1 - n // 2 + 1))
    cfg = FireConfig(grid_size=n, n_bulldozers=k, start_radii=radii, reward_sharing=sharing)
    env = forest_fire_v0.parallel_env(config=cfg)
    core = FireCore(cfg, num_envs=1, seed=seed)
    obs, _ = env.reset(seed=seed)
    core.reset()
    for row in actions:
        if not env.agents:
            assert core.done[0]
            break
        live = list(env.agents)
        assert live == [f"bulldozer_{i}" for i in np.flatnonzero(core.alive[0])]
        res = core.step(np.array([row[:k]]))
        obs, rew, term, trunc, infos = env.step({a: row[int(a.split("_")[1])] for a in live})
        ref = core.observe()[0]
        for a in live:
            i = int(a.split("_")[1])
            np.testing.assert_array_equal(obs[a], ref[i])
            assert rew[a] == res.rewards[0, i]
            assert term[a] == bool(res.died[0, i] or res.terminated[0])
            assert trunc[a] == bool(res.truncated[0] and not res.died[0, i])
            assert env.observation_space(a).contains(obs[a])
