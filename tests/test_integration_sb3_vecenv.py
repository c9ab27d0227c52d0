"""``ffire_marl.integrations.sb3.ForestFireVecEnv``: SB3's VecEnv over the native vector env.

References: SB3's own ``DummyVecEnv`` of the Gymnasium env (k = 1, seeded through
``VecEnv.seed``: env b gets ``s + b``), and the Gymnasium vector env reset by hand right
after a grid ends (any k), both step by step under the same actions.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
sb3_contrib = pytest.importorskip("sb3_contrib")
import torch  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from sb3_contrib import MaskablePPO  # noqa: E402
from sb3_contrib.common.maskable.utils import get_action_masks, is_masking_supported  # noqa: E402
from sb3_contrib.common.wrappers import ActionMasker  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.logger import Logger  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.utils import check_for_correct_spaces  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecCheckNan, VecMonitor  # noqa: E402

from ffire_marl import ENV_ID  # noqa: E402
from ffire_marl.integrations.sb3 import ForestFireVecEnv  # noqa: E402
from ffire_marl.vector_env import ForestFireVectorEnv  # noqa: E402

CONFIGS = st.sampled_from([
    {},
    {"scenario": "wildland"},  # wind, terrain, random ignition, map planes
    {"wind_speed": 0.6, "wind_direction": 200.0, "diagonal_spread": True},
])


def _actions(rng, masks: np.ndarray) -> np.ndarray:
    """Mostly allowed moves (so episodes reach the step limit), sometimes any move (so
    bulldozers die, and at k > 1 the survivors play on)."""
    pick = np.array([rng.choice(np.flatnonzero(m)) for m in masks])
    return np.where(rng.random(len(masks)) < 0.8, pick, rng.integers(0, 4, len(masks)))


def _assert_infos_equal(ours: list[dict], ref: list[dict]) -> None:
    assert len(ours) == len(ref)
    for j, (a, b) in enumerate(zip(ours, ref)):
        assert a.keys() == b.keys(), (j, a.keys(), b.keys())
        for key in a:
            assert type(a[key]) is type(b[key]), (j, key)
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"sub-env {j}, {key}")


def _masker(env: gym.Env) -> np.ndarray:
    return env.unwrapped.core.action_masks()[0, 0].astype(bool)


def _dummy(B: int, **kw) -> DummyVecEnv:
    """SB3's route for the Gymnasium env: B copies, masks through ActionMasker."""
    return DummyVecEnv([lambda: ActionMasker(gym.make(ENV_ID, **kw), _masker)
                        for _ in range(B)])


# -- equality ------------------------------------------------------------------------------
@settings(max_examples=8, deadline=None)
@given(B=st.integers(1, 3), N=st.integers(7, 10), extra=CONFIGS, seed=st.integers(0, 2**40),
       max_cycles=st.integers(3, 15))
def test_k1_equals_sb3s_dummy_vec_env_of_the_gymnasium_env(B, N, extra, seed, max_cycles):
    kw = dict(grid_size=N, max_cycles=max_cycles, **extra)
    ours, ref = ForestFireVecEnv(B, **kw), _dummy(B, **kw)
    assert ours.seed(seed) == ref.seed(seed) == [seed + b for b in range(B)]
    np.testing.assert_array_equal(ours.reset(), ref.reset())
    _assert_infos_equal(ours.reset_infos, ref.reset_infos)
    rng, ends = np.random.default_rng(seed), 0
    for _ in range(30):
        masks = ours.action_masks()
        np.testing.assert_array_equal(masks, get_action_masks(ref))
        actions = _actions(rng, masks)
        (obs, rew, done, infos), ref_out = ours.step(actions), ref.step(actions)
        np.testing.assert_array_equal(obs, ref_out[0])
        assert rew.dtype == ref_out[1].dtype == np.float32
        np.testing.assert_array_equal(rew, ref_out[1])
        np.testing.assert_array_equal(done, ref_out[2])
        _assert_infos_equal(infos, ref_out[3])
        _assert_infos_equal(ours.reset_infos, ref.reset_infos)
        ends += int(done.sum())
    assert ends > 0


@settings(max_examples=8, deadline=None)
@given(B=st.integers(1, 4), k=st.integers(1, 3), N=st.integers(7, 10), extra=CONFIGS,
       seed=st.integers(0, 2**40), max_cycles=st.integers(3, 15))
def test_equals_the_gymnasium_vector_env_reset_after_each_end(B, k, N, extra, seed, max_cycles):
    kw = dict(grid_size=N, n_bulldozers=k, max_cycles=max_cycles, **extra)
    ours = ForestFireVecEnv(B, **kw)
    ref = ForestFireVectorEnv(B, autoreset_mode="Disabled", **kw)
    assert ours.num_envs == ref.num_envs == B * k
    ours.seed(seed)
    ref_obs, ref_info = ref.reset(seed=seed)
    np.testing.assert_array_equal(ours.reset(), ref_obs)
    rng, ends = np.random.default_rng(seed), 0
    for _ in range(30):
        np.testing.assert_array_equal(ours.action_masks(), ref_info["action_mask"].astype(bool))
        actions = _actions(rng, ours.action_masks())
        obs, rew, done, infos = ours.step(actions)
        final_obs, ref_rew, term, trunc, ref_info = ref.step(actions)
        ended = (term | trunc).reshape(B, k)
        assert (ended == ended[:, :1]).all()  # a grid's sub-envs end together
        np.testing.assert_array_equal(done, term | trunc)
        np.testing.assert_array_equal(rew, ref_rew.astype(np.float32))
        for j, info in enumerate(infos):
            assert info["TimeLimit.truncated"] == (trunc[j] and not term[j])
            for key in ("action_mask", "alive", "died", "contained", "n_burning",
                        "undamaged_fraction", "houses_burnt"):
                np.testing.assert_array_equal(info[key], ref_info[key][j], err_msg=key)
            assert ("terminal_observation" in info) == done[j]
            if done[j]:
                np.testing.assert_array_equal(info["terminal_observation"], final_obs[j])
        if ended.any():  # SB3's convention: the next episode starts on the same step
            ref_obs, ref_info = ref.reset(options={"reset_mask": ended[:, 0]})
            for j in np.flatnonzero(done):
                assert ours.reset_infos[j]["alive"] and not ours.reset_infos[j]["died"]
        else:
            ref_obs = final_obs
        np.testing.assert_array_equal(obs, ref_obs)
        ends += int(ended[:, 0].sum())
    assert ends > 0


# -- SB3's checks and conventions -----------------------------------------------------------
def test_the_vec_env_contract():
    env = ForestFireVecEnv(3, grid_size=8, n_bulldozers=2, max_cycles=6)
    assert env.num_envs == 6 and (env.num_grids, env.n_agents) == (3, 2)
    check_for_correct_spaces(env, gym.spaces.Box(0, 1, (4, 8, 8), np.int8),
                             gym.spaces.Discrete(4))
    checked = VecCheckNan(env, raise_exception=True)  # SB3's VecEnv checker: no NaN or inf
    obs = checked.reset()
    assert isinstance(obs, np.ndarray) and obs.shape == (6, 4, 8, 8) and obs.dtype == np.int8
    assert all(env.observation_space.contains(o) for o in obs)
    assert len(env.reset_infos) == 6
    rng = np.random.default_rng(0)
    for _ in range(8):
        obs, rew, done, infos = checked.step(rng.integers(0, 4, 6))
        assert obs.shape == (6, 4, 8, 8) and all(env.observation_space.contains(o) for o in obs)
        assert rew.shape == done.shape == (6,) and done.dtype == np.bool_
        assert isinstance(infos, list) and len(infos) == 6
        assert all(isinstance(i["TimeLimit.truncated"], bool) for i in infos)
    assert env.get_attr("render_mode") == [None] * 6 and env.render_mode is None
    assert env.get_attr("n_agents", indices=[0, 5]) == [2, 2]
    assert env.has_attr("action_masks") and not env.has_attr("no_such_thing")
    assert is_masking_supported(env) and is_masking_supported(VecMonitor(env))
    assert env.env_is_wrapped(Monitor) == [False] * 6
    assert env.env_method("action_masks", indices=[1])[0].shape == (4,)
    states = env.env_method("state_dict")  # the vector env's, called once, for every sub-env
    assert len(states) == 6 and all(s is states[0] for s in states) and "core" in states[0]
    env.set_attr("tag", 7)
    assert env.get_attr("tag") == [7] * 6
    with pytest.raises(ValueError, match="share one vector env"):
        env.set_attr("tag", 8, indices=[0])
    with pytest.raises(ValueError, match="share one vector env"):
        env.env_method("render", indices=[0, 1])
    with pytest.raises(IndexError, match="outside 0..5"):
        env.get_attr("tag", indices=[6])
    env.close()


def _first_allowed(masks: np.ndarray) -> np.ndarray:
    return masks.argmax(-1)


def _towards_the_fire(env: ForestFireVecEnv) -> np.ndarray:
    """Every bulldozer's move one cell closer to the fire's origin (x first, then y)."""
    core = env.vector_env.core
    cx, cy = core.origins[:, :1, 0], core.origins[:, :1, 1]  # (B, 1): the first fire
    x, y = core.pos[..., 0], core.pos[..., 1]
    move = np.where(x < cx, 2, np.where(x > cx, 3, np.where(y < cy, 1, 0)))  # E, W, S, N
    return move.reshape(env.num_envs)


def test_a_truncated_episode_ends_with_the_time_limit_infos():
    """Allowed moves only: nobody dies, the fires still burn after T steps; on step T every
    sub-env is done with TimeLimit.truncated and its last observation, and obs holds the
    next episode's first (only the k start cells dug)."""
    B, k, T = 3, 2, 4
    env = ForestFireVecEnv(B, grid_size=12, n_bulldozers=k, max_cycles=T)
    env.seed(0)
    env.reset()
    for t in range(1, T + 1):
        obs, rew, done, infos = env.step(_first_allowed(env.action_masks()))
        assert done.all() == (t == T) and done.any() == (t == T)
        assert not any(i["TimeLimit.truncated"] for i in infos) or t == T
    dug = env.plane_names.index("dug")
    for j, info in enumerate(infos):
        assert info["TimeLimit.truncated"] and info["alive"] and info["n_burning"] > 0
        assert obs[j, dug].sum() == k  # the next episode's first: the start cells
        assert info["terminal_observation"][dug].sum() > k  # the episode's last: a fire line
    assert (env.vector_env.core.steps == 0).all()
    assert all(i["alive"] and not i["died"] for i in env.reset_infos)


def test_a_terminated_episode_ends_without_the_time_limit_flag():
    """Both bulldozers walk into the fire: the grid terminates when the second dies; the
    first one is inert (not done) in between."""
    B, k = 2, 2
    env = ForestFireVecEnv(B, grid_size=10, n_bulldozers=k, max_cycles=50)
    env.seed(2)
    env.reset()
    ended = np.zeros(B, bool)
    for _ in range(30):
        obs, rew, done, infos = env.step(_towards_the_fire(env) * ~ended.repeat(k))
        for b in np.flatnonzero(done[::k] & ~ended):
            rows = range(b * k, (b + 1) * k)
            assert all(done[j] and not infos[j]["TimeLimit.truncated"] for j in rows)
            assert all(not infos[j]["alive"] for j in rows) and any(infos[j]["died"] for j in rows)
            assert all(infos[j]["terminal_observation"].shape == obs[j].shape for j in rows)
            ended[b] = True
        for j in np.flatnonzero(~done):
            assert "terminal_observation" not in infos[j] and not infos[j]["TimeLimit.truncated"]
        if ended.all():
            break
    assert ended.all()


def test_a_dead_bulldozer_is_inert_until_its_grid_ends():
    env = ForestFireVecEnv(16, grid_size=8, n_bulldozers=2, max_cycles=40)
    env.seed(3)
    env.reset()
    rng = np.random.default_rng(3)
    dead: set[int] = set()
    inert_steps = 0
    for _ in range(200):
        obs, rew, done, infos = env.step(rng.integers(0, 4, env.num_envs))
        for j in sorted(dead):
            if done[j]:
                dead.discard(j)
                continue
            assert not infos[j]["alive"] and not infos[j]["died"] and rew[j] == 0.0
            assert env.action_masks()[j].all() and not obs[j, 0].any()  # no own position
            inert_steps += 1
        for j, info in enumerate(infos):
            if info["died"] and not done[j]:
                dead.add(j)
                partner = j ^ 1  # the other bulldozer of the grid plays on
                assert infos[partner]["alive"]
        if inert_steps >= 5:
            break
    assert inert_steps >= 5


def test_seed_gives_grid_b_seed_plus_b_from_the_next_reset():
    env = ForestFireVecEnv(3, grid_size=10, n_bulldozers=2)
    assert env.seed(40) == [40, 40, 41, 41, 42, 42]
    obs = env.reset()
    ref = ForestFireVectorEnv(3, grid_size=10, n_bulldozers=2)
    np.testing.assert_array_equal(obs, ref.reset(seed=40)[0])
    other = ForestFireVectorEnv(3, grid_size=10, n_bulldozers=2)
    assert not np.array_equal(obs, other.reset(seed=41)[0])
    np.testing.assert_array_equal(env.reset(), ref.reset()[0])  # unseeded: the streams go on


def test_set_options_reach_the_next_reset_only():
    env = ForestFireVecEnv(2, grid_size=10, n_bulldozers=2)
    starts = np.array([[[1, 1], [8, 2]], [[0, 9], [2, 2]]])
    env.set_options({"starts": starts})
    env.reset()
    np.testing.assert_array_equal(env.vector_env.core.pos, starts)
    env.reset()
    assert not np.array_equal(env.vector_env.core.pos, starts)


def test_render_tiles_one_frame_per_grid():
    env = ForestFireVecEnv(2, grid_size=8, render_mode="rgb_array")
    env.reset()
    frames = env.get_images()
    assert len(frames) == 2 and frames[0].ndim == 3 and frames[0].shape[-1] == 3
    image = env.render()
    assert image.dtype == np.uint8 and image.shape[-1] == 3 and image.size >= 2 * frames[0].size
    with pytest.raises(NotImplementedError, match="render_mode='rgb_array'"):
        ForestFireVecEnv(1, grid_size=8).get_images()


@pytest.mark.parametrize("num_envs", [0, -2, 1.5, True, "4"])
def test_bad_num_envs(num_envs):
    with pytest.raises(ValueError, match="num_envs"):
        ForestFireVecEnv(num_envs, grid_size=8)


@pytest.mark.parametrize("actions, match", [
    (np.zeros(3, np.int64), r"expected shape \(4,\)"),
    (np.zeros((4, 1), np.int64), r"expected shape \(4,\)"),
    (np.zeros(4, np.float32), "integers in 0..3"),
    (np.array([0, 4, 1, 2]), r"in 0..3 .*\[4\] at sub-envs \[1\]"),
    (np.array([0, 1, -1, 2]), r"\[-1\]"),
])
def test_bad_actions(actions, match):
    env = ForestFireVecEnv(2, grid_size=8, n_bulldozers=2)
    env.reset()
    with pytest.raises(ValueError, match=match):
        env.step(actions)


def test_other_bad_input():
    with pytest.raises(ValueError, match="dead_agents"):
        ForestFireVecEnv(2, grid_size=8, dead_agents="remove")
    env = ForestFireVecEnv(2, grid_size=8)
    with pytest.raises(ValueError, match="one dict"):
        env.set_options([{}, {}])
    env.reset()
    with pytest.raises(RuntimeError, match="step_async"):
        env.step_wait()


# -- learners ---------------------------------------------------------------------------------
class FirstRollout(BaseCallback):
    """Keeps a copy of the first rollout's observations, actions and masks."""

    def __init__(self):
        super().__init__()
        self.data: dict[str, np.ndarray] | None = None

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        if self.data is None:
            buf = self.model.rollout_buffer
            self.data = {"obs": buf.observations.copy(), "actions": buf.actions.copy(),
                         "rewards": buf.rewards.copy()}
            if hasattr(buf, "action_masks"):
                self.data["masks"] = buf.action_masks.copy()


def _train(algo, seed: int, n_steps: int = 16):
    env = VecMonitor(ForestFireVecEnv(3, grid_size=8, n_bulldozers=2, max_cycles=12))
    model = algo("MlpPolicy", env, n_steps=n_steps, batch_size=48, n_epochs=2, seed=seed,
                 device="cpu", verbose=0)
    model.set_logger(Logger(None, []))  # SB3's default logger makes a folder in the temp dir
    first = FirstRollout()
    model.learn(total_timesteps=2 * n_steps * env.num_envs, callback=first)
    return model, first.data


@pytest.mark.parametrize("algo", [PPO, MaskablePPO])
def test_trains_two_rollouts_and_a_seed_repeats_the_first(algo):
    a, first_a = _train(algo, seed=4)
    b, first_b = _train(algo, seed=4)
    assert a.num_timesteps == b.num_timesteps == 2 * 16 * 6
    assert first_a.keys() == first_b.keys()
    for key in first_a:
        np.testing.assert_array_equal(first_a[key], first_b[key], err_msg=key)
    sa, sb = a.policy.state_dict(), b.policy.state_dict()
    assert all(torch.equal(sa[key], sb[key]) for key in sa)
    assert len(a.ep_info_buffer) > 0  # VecMonitor saw episodes end (max_cycles = 12 < 32)
    _, first_c = _train(algo, seed=5)
    assert not np.array_equal(first_a["obs"], first_c["obs"])


def test_maskable_ppo_never_picks_a_masked_move():
    model, first = _train(MaskablePPO, seed=0)
    masks, actions = first["masks"], first["actions"]  # (n_steps, B·k, 4), (n_steps, B·k, 1)
    masks = masks.reshape(*actions.shape[:2], 4).astype(bool)
    assert not masks.all()  # some moves were masked, so the check below can fail
    chosen = np.take_along_axis(masks, actions.astype(np.int64), axis=-1)
    assert chosen.all()


def test_the_example_trains(capsys):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "sb3_ppo.py"
    spec = importlib.util.spec_from_file_location("sb3_ppo_example", path)
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    assert example.main(["--timesteps", "1024", "--n-envs", "2", "--masked"]) == 0
    out = capsys.readouterr().out
    assert "MaskablePPO(seed=0)" in out and "timesteps 1024 (4 bulldozer sub-envs)" in out
