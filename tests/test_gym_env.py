"""The Gymnasium adapters: ForestFireEnv, ForestFireVectorEnv and the registration."""

from __future__ import annotations

import importlib
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import ffire_marl
from ffire_marl import ENV_ID, FireConfig, FireCore, ForestFireEnv, ForestFireVectorEnv, forest_fire_v0

M = 5


# --------------------------------------------------------------------------------------
# single env
# --------------------------------------------------------------------------------------
def test_check_env_direct_and_made():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # check_env's warnings are failures here
        check_env(gym.make(ENV_ID).unwrapped)
        check_env(gym.make(ENV_ID, grid_size=14, max_cycles=50).unwrapped)
        check_env(gym.make(ENV_ID, render_mode="rgb_array").unwrapped)
        check_env(gym.make(ENV_ID, render_mode="ansi").unwrapped)
        # a directly built env has no spec, so check_env can only warn that it cannot
        # try the other render modes
        warnings.filterwarnings("ignore", message=".*not having a spec")
        check_env(ForestFireEnv())


def test_make_passes_kwargs():
    env = gym.make(ENV_ID, grid_size=14, reward_mode="sum")
    assert env.observation_space.shape == (3, 14, 14) and env.observation_space.dtype == np.int8
    assert env.action_space == gym.spaces.Discrete(4)
    assert env.unwrapped.config.reward_mode == "sum"
    obs, info = env.reset(seed=0)
    assert obs.shape == (3, 14, 14)
    assert set(info) >= {"action_mask", "contained", "n_burning", "undamaged_fraction"}


def test_single_env_episode_and_info():
    env = ForestFireEnv()
    obs, info = env.reset(seed=5, options={"start": (2, 3)})
    assert obs[0, 3, 2] == 1 and obs[0].sum() == 1 and obs[2, 3, 2] == 1
    assert info["action_mask"].tolist() == [1, 1, 1, 1]
    total, steps = 0.0, 0
    rng = np.random.default_rng(0)
    while True:
        legal = np.flatnonzero(info["action_mask"])
        obs, r, term, trunc, info = env.step(int(rng.choice(legal)))
        total += r
        steps += 1
        assert isinstance(r, float) and isinstance(term, bool) and isinstance(trunc, bool)
        if term or trunc:
            break
    assert term and not trunc
    assert info["n_burning"] == 0 or info["died"]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_single_env_seed_means_the_same_everywhere():
    for seed in (0, 1, 99):
        g = ForestFireEnv()
        p = forest_fire_v0.parallel_env()
        core = FireCore(FireConfig(), num_envs=1, seed=seed)
        core.reset()
        og, _ = g.reset(seed=seed)
        op, _ = p.reset(seed=seed)
        np.testing.assert_array_equal(og, op["bulldozer_0"])
        np.testing.assert_array_equal(og, core.observe()[0, 0])


def test_single_env_unseeded_first_reset_draws_from_np_random():
    g1, g2 = ForestFireEnv(), ForestFireEnv()
    g1.np_random, _ = gym.utils.seeding.np_random(3)
    g2.np_random, _ = gym.utils.seeding.np_random(3)
    o1 = [g1.reset()[0] for _ in range(5)]
    o2 = [g2.reset()[0] for _ in range(5)]
    for a, b in zip(o1, o2):
        np.testing.assert_array_equal(a, b)


def test_single_env_bad_input():
    with pytest.raises(ValueError, match="n_bulldozers"):
        ForestFireEnv(n_bulldozers=2)
    with pytest.raises(ValueError, match="n_bulldozers"):
        gym.make(ENV_ID, n_bulldozers=3)
    for kwargs, field in (({"grid_size": 4}, "grid_size"), ({"start_radii": (5,)}, "start_radii"),
                          ({"fuel": -1}, "fuel"), ({"n_bulldozers": 100}, "n_bulldozers")):
        with pytest.raises(ValueError, match=field):
            ForestFireEnv(**kwargs)
        with pytest.raises(ValueError, match=field):
            ForestFireVectorEnv(num_envs=2, **kwargs)
    with pytest.raises(TypeError, match="colour"):
        ForestFireEnv(colour="red")
    env = ForestFireEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    for bad in (4, -1, 1.0, True, "0", np.array([1])):
        with pytest.raises(ValueError, match="bulldozer"):
            env.step(bad)
    env.step(np.int64(1))
    env.step(np.array(2))
    for start, match in (((M, M), "fire"), ((10, 0), "grid"), ((1,), "pair")):
        with pytest.raises(ValueError, match=match):
            env.reset(options={"start": start})


# --------------------------------------------------------------------------------------
# vector env
# --------------------------------------------------------------------------------------
def test_vector_spaces_and_shapes():
    B = 5
    venv = ForestFireVectorEnv(num_envs=B, grid_size=14)
    assert venv.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert venv.single_observation_space == gym.spaces.Box(0, 1, (3, 14, 14), np.int8)
    assert venv.single_action_space == gym.spaces.Discrete(4)
    assert venv.observation_space.shape == (B, 3, 14, 14)
    assert venv.action_space == gym.spaces.MultiDiscrete([4] * B)
    obs, infos = venv.reset(seed=0)
    assert obs.shape == (B, 3, 14, 14) and obs.dtype == np.int8 and obs in venv.observation_space
    assert infos["action_mask"].shape == (B, 4) and infos["_action_mask"].all()
    obs, rew, term, trunc, infos = venv.step(venv.action_space.sample())
    assert rew.shape == (B,) and rew.dtype == np.float64
    assert term.shape == trunc.shape == (B,) and term.dtype == trunc.dtype == np.bool_
    for key in ("action_mask", "contained", "n_burning", "undamaged_fraction", "died"):
        assert infos[key].shape[0] == B and infos[f"_{key}"].shape == (B,)
    keep = obs.copy()
    venv.step(venv.action_space.sample())
    np.testing.assert_array_equal(obs, keep)  # returned arrays are not reused


def death_starts(B):
    """Sub-env 0 starts east of the fire (and walks west into it); the others far away."""
    starts = np.tile([1, 1], (B, 1))
    starts[0] = (M + 1, M)
    return starts


def test_vector_next_step_autoreset():
    B = 3
    venv = ForestFireVectorEnv(num_envs=B)
    venv.reset(seed=0, options={"starts": death_starts(B)})
    obs, rew, term, trunc, infos = venv.step(np.array([3, 0, 0]))
    assert term.tolist() == [True, False, False] and rew[0] == -1000.0
    assert infos["died"].tolist() == [True, False, False]
    assert obs[0, 0].sum() == 0                 # the final observation: bulldozer dead
    obs, rew, term, trunc, infos = venv.step(np.array([3, 1, 1]))
    # sub-env 0 was reset on this step: action ignored, reward 0, not done, fresh obs
    assert rew[0] == 0.0 and not term[0] and not trunc[0]
    assert venv.core.steps[0] == 0 and venv.core.steps[1] == 2
    assert obs[0, 0].sum() == 1 and obs[0, 1].sum() == 1 and obs[0, 2].sum() == 1
    np.testing.assert_array_equal(obs, venv.core.observe()[:, 0])
    safe = int(np.flatnonzero(infos["action_mask"][0])[0])
    obs, rew, term, trunc, infos = venv.step(np.array([safe, 1, 1]))
    assert venv.core.steps.tolist() == [1, 3, 3] and rew[0] == -1.0


def test_vector_same_step_autoreset():
    B = 3
    venv = ForestFireVectorEnv(num_envs=B, autoreset_mode="SameStep")
    assert venv.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert type(venv).metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP  # class untouched
    venv.reset(seed=0, options={"starts": death_starts(B)})
    obs, rew, term, trunc, infos = venv.step(np.array([3, 0, 0]))
    assert term.tolist() == [True, False, False] and rew[0] == -1000.0
    assert venv.core.steps[0] == 0               # already reset
    assert obs[0, 0].sum() == 1                   # the new episode's first observation
    assert infos["_final_obs"].tolist() == [True, False, False]
    assert infos["final_obs"][0][0].sum() == 0 and infos["final_obs"][1] is None
    assert infos["final_info"]["died"][0] and infos["final_info"]["_died"].tolist() == [True, False, False]
    assert infos["_final_info"].tolist() == [True, False, False]
    assert not infos["died"].any()
    safe = int(np.flatnonzero(infos["action_mask"][0])[0])
    obs, rew, term, trunc, infos = venv.step(np.array([safe, 1, 1]))
    assert rew[0] == -1.0 and "final_obs" not in infos


def test_vector_disabled_autoreset_and_reset_mask():
    B = 2
    venv = ForestFireVectorEnv(num_envs=B, autoreset_mode=AutoresetMode.DISABLED)
    venv.reset(seed=0, options={"starts": death_starts(B)})
    _, _, term, _, _ = venv.step(np.array([3, 0]))
    assert term.tolist() == [True, False]
    _, rew, term, _, _ = venv.step(np.array([3, 0]))
    assert rew[0] == 0.0 and not term[0] and venv.core.done[0]   # stays finished
    steps1 = int(venv.core.steps[1])
    obs, infos = venv.reset(options={"reset_mask": np.array([True, False])})
    assert not venv.core.done[0] and venv.core.steps[1] == steps1  # sub-env 1 untouched
    safe = int(np.flatnonzero(infos["action_mask"][0])[0])
    _, rew, _, _, _ = venv.step(np.array([safe, 0]))
    assert rew[0] == -1.0


def run_singles(seed, B, actions, **kw):
    """B ForestFireEnvs seeded seed + i, each reset right after it ends, lock-stepped with
    a NEXT_STEP vector env: on the vector env's reset step the single env is reset."""
    envs = [ForestFireEnv(**kw) for _ in range(B)]
    out = []
    first = [e.reset(seed=seed + i)[0] for i, e in enumerate(envs)]
    pending = [False] * B
    for t in range(len(actions)):
        obs, rew, term, trunc = [], [], [], []
        for i, e in enumerate(envs):
            if pending[i]:
                o, _ = e.reset()
                r, te, tr = 0.0, False, False
                pending[i] = False
            else:
                o, r, te, tr, _ = e.step(int(actions[t, i]))
                pending[i] = te or tr
            obs.append(o), rew.append(r), term.append(te), trunc.append(tr)
        out.append((np.stack(obs), np.array(rew), np.array(term), np.array(trunc)))
    return np.stack(first), out


@pytest.mark.parametrize("kw", [{}, {"max_cycles": 12}, {"grid_size": 7, "start_radii": (1, 2)}])
def test_vector_equals_single_envs(kw):
    B, T, seed = 4, 250, 17
    actions = np.random.default_rng(1).integers(0, 4, size=(T, B))
    first, singles = run_singles(seed, B, actions, **kw)
    venv = ForestFireVectorEnv(num_envs=B, **kw)
    obs, _ = venv.reset(seed=seed)
    np.testing.assert_array_equal(obs, first)
    episodes = np.zeros(B, int)
    for t in range(T):
        obs, rew, term, trunc, _ = venv.step(actions[t])
        s_obs, s_rew, s_term, s_trunc = singles[t]
        np.testing.assert_array_equal(obs, s_obs)
        np.testing.assert_array_equal(rew, s_rew)
        np.testing.assert_array_equal(term, s_term)
        np.testing.assert_array_equal(trunc, s_trunc)
        episodes += term | trunc
    assert (episodes >= 2).all()  # several episodes per sub-env were compared


def test_vector_seed_list():
    seeds = [5, 50, 500]
    venv = ForestFireVectorEnv(num_envs=3)
    obs, _ = venv.reset(seed=seeds)
    for i, s in enumerate(seeds):
        np.testing.assert_array_equal(obs[i], ForestFireEnv().reset(seed=s)[0])
    obs2, _ = ForestFireVectorEnv(num_envs=3).reset(seed=[5, None, 500])
    np.testing.assert_array_equal(obs2[0], obs[0])
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=-3)


def test_vector_bad_input():
    venv = ForestFireVectorEnv(num_envs=3)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros(3, np.int64))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros(2, np.int64))
    with pytest.raises(ValueError, match="0..3"):
        venv.step(np.array([0, 4, 0]))
    with pytest.raises(ValueError, match="integers"):
        venv.step(np.array([0.0, 1.0, 2.0]))
    with pytest.raises(ValueError, match="starts"):
        venv.reset(options={"starts": np.zeros((3, 3), np.int64)})
    with pytest.raises(ValueError, match="fire"):
        venv.reset(options={"starts": np.full((3, 2), M)})
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": [1, 0, 1]})
    with pytest.raises(ValueError, match="num_envs"):
        ForestFireVectorEnv(num_envs=0)
    with pytest.raises(ValueError, match="autoreset_mode"):
        ForestFireVectorEnv(num_envs=2, autoreset_mode="sometimes")


def test_make_vec_vector_entry_point():
    venv = gym.make_vec(ENV_ID, num_envs=6, vectorization_mode="vector_entry_point", grid_size=14)
    assert isinstance(venv, ForestFireVectorEnv) and venv.num_envs == 6
    assert venv.single_observation_space.shape == (3, 14, 14)
    obs, _ = venv.reset(seed=3)
    ref, _ = ForestFireVectorEnv(num_envs=6, grid_size=14).reset(seed=3)
    np.testing.assert_array_equal(obs, ref)
    same = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point",
                        autoreset_mode="SameStep")
    assert same.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    # Gymnasium's own sync vectorisation of the single env agrees with the native one
    sync = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="sync")
    native = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    o1, _ = sync.reset(seed=8)
    o2, _ = native.reset(seed=8)
    np.testing.assert_array_equal(o1, o2)
    acts = np.random.default_rng(2).integers(0, 4, size=(120, 3))
    for a in acts:
        r1 = sync.step(a)
        r2 = native.step(a)
        for x, y in zip(r1[:4], r2[:4]):
            np.testing.assert_array_equal(x, y)


def test_vector_wrappers_and_render():
    from gymnasium.wrappers.vector import RecordEpisodeStatistics

    venv = RecordEpisodeStatistics(ForestFireVectorEnv(num_envs=4))
    venv.reset(seed=0)
    finished = 0
    for _ in range(200):
        _, _, term, trunc, infos = venv.step(venv.action_space.sample())
        if "episode" in infos:
            finished += int(infos["_episode"].sum())
    assert finished > 0
    r = ForestFireVectorEnv(num_envs=2, render_mode="rgb_array")
    r.reset(seed=0)
    frames = r.render()
    assert len(frames) == 2 and frames[0].ndim == 3 and frames[0].dtype == np.uint8
    a = ForestFireVectorEnv(num_envs=2, render_mode="ansi")
    a.reset(seed=0)
    assert all(isinstance(s, str) and s.count("B") == 1 for s in a.render())


def test_registration_is_idempotent():
    assert ENV_ID in gym.registry
    spec = gym.spec(ENV_ID)
    assert spec.vector_entry_point == "ffire_marl.vector_env:ForestFireVectorEnv"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        importlib.reload(ffire_marl)
    assert gym.spec(ENV_ID).entry_point == "ffire_marl.gym_env:ForestFireEnv"
