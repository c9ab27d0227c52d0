"""SuperSuit -> Stable-Baselines3 PPO with ``dead_agents="stay"`` and no ``black_death``.

``PPO(seed=s)`` fails on SuperSuit's ``ConcatVecEnv`` (it has no ``seed()``, which SB3's
``set_random_seed`` calls through ``VecEnvWrapper.seed``), so the runs here are seeded as
the SuperSuit recipe in ``examples/sb3_ppo.py``'s docstring says: SB3's
``set_random_seed`` plus the inner ``ConcatVecEnv.reset(seed=s)``, and ``PPO(seed=None)``.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
ss = pytest.importorskip("supersuit")
import torch  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.logger import Logger  # noqa: E402
from stable_baselines3.common.utils import set_random_seed  # noqa: E402
from stable_baselines3.common.vec_env import VecMonitor  # noqa: E402

from ffire_marl import forest_fire_v0  # noqa: E402

KW = dict(grid_size=10, n_bulldozers=2, max_cycles=100, dead_agents="stay")
K = KW["n_bulldozers"]


def sb3_vec_env(n_envs: int):
    """``n_envs`` copies, one SB3 slot per bulldozer (copy c owns slots c*K .. c*K+K-1)."""
    vec = ss.pettingzoo_env_to_vec_env_v1(forest_fire_v0.parallel_env(**KW))
    return ss.concat_vec_envs_v1(vec, n_envs, num_cpus=0, base_class="stable_baselines3")


def stacked(obs: dict, agents: list[str]) -> np.ndarray:
    return np.stack([obs[a] for a in agents])


def test_episode_goes_on_after_a_death_and_ends_on_time():
    """Random unmasked play beside one reference parallel env per copy, in lockstep.

    The reference copy c is seeded as ``ConcatVecEnv.reset(seed=s)`` seeds copy c
    (``s + c``) and gets the same actions, so it says when the real episode ends.
    """
    n, seed = 2, 11
    vec = sb3_vec_env(n)
    refs = [forest_fire_v0.parallel_env(**KW) for _ in range(n)]
    agents = refs[0].possible_agents
    obs, _ = vec.venv.reset(seed=seed)
    for c, ref in enumerate(refs):
        ref_obs, _ = ref.reset(seed=seed + c)
        assert np.array_equal(obs[c * K:(c + 1) * K], stacked(ref_obs, agents))
    rng = np.random.default_rng(0)
    t = np.zeros(n, int)  # steps into each copy's episode
    dead_mid_episode = [set() for _ in range(n)]  # slots dead in the running episode
    deaths_continued = post_death_steps = episodes = 0
    for _ in range(3000):
        actions = rng.integers(0, 4, size=vec.num_envs)
        obs, rew, dones, infos = vec.step(actions)
        for c, ref in enumerate(refs):
            s = slice(c * K, (c + 1) * K)
            ref_obs, _, ref_term, ref_trunc, _ = ref.step(dict(zip(agents, actions[s].tolist())))
            t[c] += 1
            real_end = not ref.agents
            # done on the real last step, for every slot of the copy, never a step late
            assert dones[s].tolist() == [real_end] * K, (c, t[c])
            if real_end:  # infos are the next episode's now: MarkovVectorEnv merges its reset infos
                assert ref.core.steps[0] == t[c] <= KW["max_cycles"]
                if any(ref_trunc.values()):
                    assert t[c] == KW["max_cycles"]
                else:
                    assert all(ref_term.values())
                ref_obs, _ = ref.reset()  # the vec env's unseeded auto-reset continues the stream
                t[c], dead_mid_episode[c] = 0, set()
                episodes += 1
            else:
                for j in dead_mid_episode[c]:  # a step taken after a death: the dead one is inert
                    assert not infos[c * K + j]["alive"] and rew[c * K + j] == 0.0
                    assert not obs[c * K + j, 0].any()  # its own-position plane is empty
                    post_death_steps += 1
                for j in range(K):
                    if infos[c * K + j]["died"]:
                        dead_mid_episode[c].add(j)
                        deaths_continued += 1
                assert len(dead_mid_episode[c]) < K  # else the episode would have ended
                for j in set(range(K)) - dead_mid_episode[c]:  # the survivor plays on
                    assert infos[c * K + j]["alive"]
            assert np.array_equal(obs[s], stacked(ref_obs, agents)), (c, t[c])
        if deaths_continued and post_death_steps and episodes >= 2:
            break
    vec.close()
    assert deaths_continued >= 1 and post_death_steps >= 1 and episodes >= 2


def ppo_run(seed: int, n_envs: int = 2, n_steps: int = 64):
    """Two PPO rollout/update iterations, seeded by hand; (seeded first obs, model)."""
    vec = sb3_vec_env(n_envs)
    set_random_seed(seed)
    first_obs, _ = vec.venv.reset(seed=seed)
    with warnings.catch_warnings():  # ConcatVecEnv has no get_attr("render_mode")
        warnings.simplefilter("ignore", UserWarning)
        env = VecMonitor(vec)
    model = PPO("MlpPolicy", env, n_steps=n_steps, batch_size=64, n_epochs=2, seed=None,
                device="cpu", verbose=0)
    model.set_logger(Logger(None, []))  # SB3's default logger makes a folder in the temp dir
    model.learn(total_timesteps=2 * n_steps * vec.num_envs)
    env.close()
    return first_obs, model


def test_ppo_same_seed_same_parameters():
    obs_a, a = ppo_run(5)
    obs_b, b = ppo_run(5)
    assert a.num_timesteps == b.num_timesteps == 2 * 64 * 2 * K  # two rollouts, 4 slots
    assert obs_a.tobytes() == obs_b.tobytes()
    assert np.array_equal(a.rollout_buffer.observations, b.rollout_buffer.observations)
    sa, sb = a.policy.state_dict(), b.policy.state_dict()
    assert sa.keys() == sb.keys()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    # and the seed does reach the envs: another seed starts elsewhere
    other, _ = sb3_vec_env(2).venv.reset(seed=6)
    assert other.tobytes() != obs_a.tobytes()
