"""SuperSuit vectorisation of the PettingZoo env (one vector slot per bulldozer).

A SuperSuit detail worth knowing: ``black_death_v3`` decides that the episode is over with
``(terminations & truncations).all()`` (an ``&`` where ``|`` is meant), so it never sees
the real end of an episode. It ends one step later instead: our env's ``step({})`` after
the end returns empty dicts, and ``np.fromiter([]).all()`` is True, so the black-death
wrapper then reports every slot done (all-zero observations, reward 0) and
``MarkovVectorEnv`` resets. The real last transition therefore arrives with done=False and
the episode gains one dummy step. Training code that needs exact episode ends for k > 1
should use the parallel env directly (or SuperSuit's behaviour should be fixed upstream).
"""

from __future__ import annotations

import numpy as np
import supersuit

from ffire_marl import forest_fire_v0


def vec_of(par, n=2):
    vec = supersuit.pettingzoo_env_to_vec_env_v1(par)
    return supersuit.concat_vec_envs_v1(vec, num_vec_envs=n, num_cpus=0, base_class="gymnasium")


def test_single_bulldozer_concat_vec_env():
    venv = vec_of(forest_fire_v0.parallel_env())
    assert venv.num_envs == 2
    obs, infos = venv.reset(seed=0)
    assert obs.shape == (2, 3, 10, 10) and obs.dtype == np.int8
    rng = np.random.default_rng(0)
    dones = 0
    for _ in range(400):
        obs, rew, term, trunc, infos = venv.step(rng.integers(0, 4, size=2))
        assert obs.shape == (2, 3, 10, 10) and rew.shape == (2,)
        for i in np.flatnonzero(term | trunc):
            dones += 1
            assert "terminal_observation" in infos[i]
            assert obs[i, 0].sum() == 1 and obs[i, 1].sum() == 1   # already reset
    assert dones >= 4
    venv.close()


def test_three_bulldozers_black_death_concat_vec_env():
    par = supersuit.black_death_v3(forest_fire_v0.parallel_env(n_bulldozers=3))
    venv = vec_of(par)
    assert venv.num_envs == 6
    obs, infos = venv.reset(seed=1)
    assert obs.shape == (6, 4, 10, 10)
    rng = np.random.default_rng(1)
    resets = 0
    saw_black = False
    for _ in range(400):
        obs, rew, term, trunc, infos = venv.step(rng.integers(0, 4, size=6))
        assert obs.shape == (6, 4, 10, 10)
        done = term | trunc
        # the black-death wrapper ends all three slots of one env together
        assert (done.reshape(2, 3).all(axis=1) == done.reshape(2, 3).any(axis=1)).all()
        resets += int(done.reshape(2, 3).all(axis=1).sum())
        blank = ~obs.reshape(6, -1).any(axis=1)
        saw_black |= bool((blank & ~done).any())  # a dead bulldozer mid-episode
    assert resets >= 2
    assert saw_black
    venv.close()
