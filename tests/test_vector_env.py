"""The vector env with k bulldozers: B grids x k bulldozers as B·k sub-envs, each grid
equal to a PettingZoo env with ``dead_agents="stay"`` (k = 1 is in tests/test_gym_env.py)."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from hypothesis import given, settings
from hypothesis import strategies as st

from ffire_marl import ForestFireVectorEnv, forest_fire_v0


def twins(B: int, k: int, seed: int, autoreset_mode="NextStep", **kw):
    venv = ForestFireVectorEnv(num_envs=B, n_bulldozers=k, autoreset_mode=autoreset_mode, **kw)
    envs = [forest_fire_v0.parallel_env(n_bulldozers=k, dead_agents="stay", **kw) for _ in range(B)]
    obs, infos = venv.reset(seed=seed)
    ref = [e.reset(seed=seed + b) for b, e in enumerate(envs)]
    return venv, envs, obs, infos, ref


def assert_fire_matches(obs, rew, infos, b, k, env_obs, env_rew, env_infos):
    for i, a in enumerate(f"bulldozer_{i}" for i in range(k)):
        j = b * k + i
        np.testing.assert_array_equal(obs[j], env_obs[a])
        if env_rew is not None:
            assert rew[j] == env_rew[a]
        for key in ("alive", "died", "contained", "n_burning", "undamaged_fraction"):
            assert infos[key][j] == env_infos[a][key], (key, j)
        if k > 1 or env_infos[a]["alive"]:  # k = 1 keeps its pre-0.4 mask at death
            np.testing.assert_array_equal(infos["action_mask"][j], env_infos[a]["action_mask"])


def play_one_episode_each(B: int, k: int, seed: int, **kw) -> int:
    """Random unmasked play until every fire is over; returns the deaths seen mid-fire."""
    venv, envs, obs, infos, ref = twins(B, k, seed, autoreset_mode="Disabled", **kw)
    for b, (o, i) in enumerate(ref):
        assert_fire_matches(obs, None, infos, b, k, o, None, i)
    rng = np.random.default_rng(seed)
    over = np.zeros(B, bool)
    deaths_mid_fire = 0
    while not over.all():
        a = rng.integers(0, 4, size=B * k)
        obs, rew, term, trunc, infos = venv.step(a)
        for b, env in enumerate(envs):
            if over[b]:
                assert not rew[b * k:(b + 1) * k].any()  # a finished fire stays finished
                continue
            o, r, te, tr, inf = env.step({f"bulldozer_{i}": int(a[b * k + i]) for i in range(k)})
            assert_fire_matches(obs, rew, infos, b, k, o, r, inf)
            assert list(term[b * k:(b + 1) * k]) == [te[x] for x in sorted(te)]
            assert list(trunc[b * k:(b + 1) * k]) == [tr[x] for x in sorted(tr)]
            over[b] = env.agents == []
            deaths_mid_fire += sum(inf[x]["died"] for x in inf) if not over[b] else 0
    return deaths_mid_fire


def test_each_fire_is_a_stay_pettingzoo_env_bulldozer_by_bulldozer():
    assert play_one_episode_each(B=3, k=2, seed=5, max_cycles=60) > 0  # deaths were seen


@settings(max_examples=15, deadline=None)
@given(B=st.integers(1, 3), k=st.integers(1, 3), seed=st.integers(0, 2**31),
       grid=st.sampled_from([7, 10]))
def test_any_batch_of_any_team_equals_its_pettingzoo_envs(B, k, seed, grid):
    play_one_episode_each(B, k, seed, grid_size=grid, max_cycles=40)


def test_layout_spaces_and_team_axis():
    venv = ForestFireVectorEnv(num_grids=4, n_bulldozers=3, grid_size=10, n_fires=2)
    assert (venv.num_envs, venv.num_grids, venv.n_agents) == (12, 4, 3)
    assert venv.num_fires == 4 and venv.core.n_fires == 2  # the old name of num_grids is B
    assert venv.single_observation_space.shape == (4, 10, 10)
    assert venv.observation_space.shape == (12, 4, 10, 10) and venv.action_space.shape == (12,)
    obs, infos = venv.reset(seed=0)
    team = obs.reshape(venv.num_grids, venv.n_agents, 4, 10, 10)
    np.testing.assert_array_equal(team[1, 2], venv.core.observe()[1, 2])
    assert infos["_alive"].shape == (12,) and infos["alive"].all()


def test_next_step_resets_a_whole_fire_with_reward_zero():
    B, k, seed = 2, 2, 3
    venv, envs, *_ = twins(B, k, seed, max_cycles=4)
    rng = np.random.default_rng(0)
    for t in range(4):
        obs, rew, term, trunc, _ = venv.step(rng.integers(0, 4, size=B * k))
    assert trunc.all()  # every fire truncated together, all its bulldozers at once
    obs, rew, term, trunc, infos = venv.step(rng.integers(0, 4, size=B * k))
    assert not rew.any() and not term.any() and not trunc.any() and infos["alive"].all()
    for b, env in enumerate(envs):
        env.reset(seed=seed + b)
        for _ in range(4):
            env.step({a: 0 for a in env.agents})
        first, _ = env.reset()  # the stream goes on, as the vector env's reset
        for i in range(k):
            np.testing.assert_array_equal(obs[b * k + i], first[f"bulldozer_{i}"])


def test_same_step_keeps_the_final_observation_of_every_bulldozer():
    venv = ForestFireVectorEnv(num_envs=2, n_bulldozers=2, max_cycles=3,
                               autoreset_mode=AutoresetMode.SAME_STEP)
    venv.reset(seed=1)
    for _ in range(3):
        obs, rew, term, trunc, infos = venv.step(np.zeros(4, np.int64))
    assert trunc.all() and infos["_final_obs"].all() and len(infos["final_obs"]) == 4
    assert infos["final_obs"][3].shape == (4, 10, 10)
    assert not np.array_equal(infos["final_obs"][0], obs[0])  # obs is the new episode's


def test_same_step_keeps_the_deaths_of_the_grids_that_play_on():
    """A grid that plays on reports its deaths even when another grid ends on the same
    step (the same-step reset must not wipe them): against a vector env without
    autoreset, reset by hand."""
    kw = dict(num_grids=6, n_bulldozers=2, grid_size=7, max_cycles=30)
    same = ForestFireVectorEnv(autoreset_mode=AutoresetMode.SAME_STEP, **kw)
    ref = ForestFireVectorEnv(autoreset_mode=AutoresetMode.DISABLED, **kw)
    same.reset(seed=4)
    ref.reset(seed=4)
    rng, seen = np.random.default_rng(0), 0
    for _ in range(300):
        a = rng.integers(0, 4, size=12)
        obs, _, _, _, infos = same.step(a)
        ref_obs, _, term, trunc, ref_infos = ref.step(a)
        done = (term | trunc).reshape(6, 2).any(axis=1)
        on = ~np.repeat(done, 2)
        np.testing.assert_array_equal(infos["died"][on], ref_infos["died"][on])
        np.testing.assert_array_equal(infos["died"][~on], False)  # a new episode's first step
        seen += int(ref_infos["died"][on].any() and done.any())
        if done.any():
            ref_obs, _ = ref.reset(options={"reset_mask": done})
        np.testing.assert_array_equal(obs, ref_obs)
    assert seen > 0  # the case happened


def test_a_dead_bulldozer_is_inert_with_an_all_ones_mask():
    M = 5
    venv = ForestFireVectorEnv(num_envs=1, n_bulldozers=2, autoreset_mode="Disabled")
    venv.reset(seed=0, options={"starts": np.array([[[M + 1, M], [1, 1]]])})
    obs, rew, *_, infos = venv.step(np.array([3, 0]))  # bulldozer 0 drives into the fire
    assert infos["died"].tolist() == [True, False] and infos["alive"].tolist() == [False, True]
    np.testing.assert_array_equal(infos["action_mask"][0], 1)
    obs, rew, *_, infos = venv.step(np.array([2, 1]))
    assert rew[0] == 0.0 and rew[1] == -1.0 and obs[0][0].sum() == 0


@pytest.mark.parametrize("call, words", [
    (lambda v: v.step(np.zeros(3, np.int64)), r"actions: expected shape \(4,\)"),
    (lambda v: v.reset(options={"starts": np.zeros((2, 2), np.int64)}), r"\(2, 2, 2\)"),
    (lambda v: v.reset(options={"starts": np.full((2, 2, 2), 10)}), "grid 0, bulldozer 0"),
    (lambda v: v.reset(options={"starts": np.full((2, 2, 2), 5)}), "start on the fire"),
    (lambda v: v.reset(options={"reset_mask": np.ones(4, bool)}), "one per grid"),
    (lambda v: v.reset(seed=[1, 2, 3, 4]), "one per grid"),
])
def test_bad_input_is_named(call, words):
    venv = ForestFireVectorEnv(num_envs=2, n_bulldozers=2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=words):
        call(venv)


def test_b_is_num_grids_or_num_envs_the_name_gym_make_vec_passes():
    import gymnasium

    assert ForestFireVectorEnv(3, n_bulldozers=2).num_envs == 6
    assert ForestFireVectorEnv(num_envs=3, n_bulldozers=2).num_grids == 3
    assert ForestFireVectorEnv(n_bulldozers=2).num_grids == 1
    venv = gymnasium.make_vec("ffire_marl/ForestFire-v0", num_envs=3, n_bulldozers=2,
                              vectorization_mode="vector_entry_point")
    assert (venv.num_grids, venv.num_envs) == (3, 6)
    with pytest.raises(ValueError, match="not both"):
        ForestFireVectorEnv(num_grids=3, num_envs=3)
    with pytest.raises(ValueError, match="num_grids must be an integer >= 1"):
        ForestFireVectorEnv(0)
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1"):
        ForestFireVectorEnv(num_envs=True)
