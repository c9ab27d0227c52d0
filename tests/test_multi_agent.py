"""The multi-agent API (docs/environment.md, "Multi-agent API"): dead bulldozers that
stay, actions for the dead, the centralised state, a death never free for a team."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

from ffire_marl import forest_fire_v0
from ffire_marl.core import DUG

M = 5  # the centre of 10 x 10
N_, S_, E_, W_ = 0, 1, 2, 3


def two_starts():
    # bulldozer_0 just east of the fire (it dies moving west); bulldozer_1 far away
    return {"starts": {"bulldozer_0": (M + 1, M), "bulldozer_1": (1, 1)}}


def test_stay_passes_the_api_tests():
    kw = dict(n_bulldozers=3, max_cycles=100, dead_agents="stay")
    parallel_api_test(forest_fire_v0.parallel_env(**kw), num_cycles=300)
    api_test(forest_fire_v0.env(**kw), num_cycles=300)
    parallel_seed_test(lambda: forest_fire_v0.parallel_env(**kw), num_cycles=100)


def test_a_dead_bulldozer_stays_inert_until_the_episode_ends():
    env = forest_fire_v0.parallel_env(n_bulldozers=2, dead_agents="stay", max_cycles=30)
    env.reset(seed=0, options=two_starts())
    obs, rew, term, trunc, infos = env.step({"bulldozer_0": W_, "bulldozer_1": N_})
    assert env.agents == ["bulldozer_0", "bulldozer_1"]          # the agent set is constant
    assert term == trunc == {"bulldozer_0": False, "bulldozer_1": False}
    assert rew == {"bulldozer_0": -1000.0, "bulldozer_1": -1000.0}  # the death step, as "remove"
    assert infos["bulldozer_0"]["died"] and not infos["bulldozer_0"]["alive"]
    assert infos["bulldozer_1"]["alive"]
    np.testing.assert_array_equal(infos["bulldozer_0"]["action_mask"], 1)  # any action: ignored
    assert obs["bulldozer_0"][0].sum() == 0 and obs["bulldozer_1"][3].sum() == 0
    twin = forest_fire_v0.parallel_env(n_bulldozers=2, dead_agents="stay", max_cycles=30)
    twin.reset(seed=0, options=two_starts())
    twin.step({"bulldozer_0": W_, "bulldozer_1": N_})
    for t in range(2, 31):
        obs, rew, term, trunc, infos = env.step({"bulldozer_0": t % 4, "bulldozer_1": N_})
        twin_obs = twin.step({"bulldozer_1": N_})[0]  # the dead one's action may be left out
        np.testing.assert_array_equal(obs["bulldozer_0"], twin_obs["bulldozer_0"])
        assert rew["bulldozer_0"] == 0.0 and rew["bulldozer_1"] == -1.0
        assert not infos["bulldozer_0"]["died"] and not infos["bulldozer_0"]["alive"]
        if t < 30:
            assert not any(term.values()) and not any(trunc.values())
    assert trunc == {"bulldozer_0": True, "bulldozer_1": True} and env.agents == []


def test_actions_for_the_dead_are_ignored_and_unknown_names_refused():
    env = forest_fire_v0.parallel_env(n_bulldozers=2)
    env.reset(seed=0, options=two_starts())
    env.step({"bulldozer_0": W_, "bulldozer_1": N_})
    assert env.agents == ["bulldozer_1"]
    env.step({"bulldozer_0": 3, "bulldozer_1": N_})  # ignored, as aec_to_parallel does
    with pytest.raises(ValueError, match="unknown agent 'bulldozer_2'"):
        env.step({"bulldozer_1": N_, "bulldozer_2": 0})
    with pytest.raises(ValueError, match="missing action.*bulldozer_1"):
        env.step({"bulldozer_0": 0})


def containment_with_a_death(k: int, **kw):
    """Three sides of the fire dug; bulldozer_0 (north of it) drives into it while, with
    k = 2, bulldozer_1 digs the fourth side: containment and a death on one step."""
    env = forest_fire_v0.parallel_env(n_bulldozers=k, **kw)
    starts = {"bulldozer_0": (M, M - 1), "bulldozer_1": (M + 2, M)}
    env.reset(seed=0, options={"starts": {a: starts[a] for a in env.possible_agents}})
    for x, y in ((M, M - 1), (M, M + 1), (M - 1, M)) + (((M + 1, M),) if k == 1 else ()):
        env.core.cell[0, y, x] = DUG
    actions = {"bulldozer_0": S_, "bulldozer_1": W_}
    _, rew, _, _, infos = env.step({a: actions[a] for a in env.agents})
    assert infos["bulldozer_0"]["died"] and infos["bulldozer_0"]["contained"]
    return rew


def test_a_death_is_never_free_for_a_team():
    # k = 1 keeps the paper's priority: the containment reward alone
    assert containment_with_a_death(1) == {"bulldozer_0": 1000.0}
    # k > 1: the death's penalty is added to the containment reward
    assert containment_with_a_death(2) == {"bulldozer_0": 0.0, "bulldozer_1": 0.0}
    assert containment_with_a_death(2, reward_sharing="individual") == {
        "bulldozer_0": 0.0, "bulldozer_1": 1000.0}
    assert containment_with_a_death(2, reward_mode="sum") == {
        "bulldozer_0": 0.0, "bulldozer_1": 0.0}


def test_the_state_tells_the_bulldozers_apart_and_can_be_markov():
    env = forest_fire_v0.parallel_env(n_bulldozers=2, state_planes=("temperature", "fuel_left"),
                                      observation_planes=("burnt",), hide_after_offgrid_move=True)
    assert env.state_plane_names == ["bulldozer_0", "bulldozer_1", "burning", "dug", "burnt",
                                     "temperature", "fuel_left"]
    env.reset(seed=0, options={"starts": {"bulldozer_0": (0, 0), "bulldozer_1": (M + 1, M)}})
    for _ in range(3):
        env.step({"bulldozer_0": N_, "bulldozer_1": E_})  # bulldozer_0 pushes off the grid
    s = env.state()
    assert s.dtype == np.float32 and env.state_space.contains(s)
    assert s[0, 0, 0] == 1 and env.core.hidden[0, 0]  # hidden from the views, not the state
    assert s[1, M, M + 4] == 1 and s[1].sum() == 1
    np.testing.assert_array_equal(s[5], env.core.temperature[0].astype(np.float32))
    np.testing.assert_array_equal(s[6], env.core.fuel[0].astype(np.float32))
    assert s[5, M + 1, M] == pytest.approx(3 * 0.162)  # the south neighbour, heated 3 steps
    env.step({"bulldozer_0": S_, "bulldozer_1": W_})
    env.step({"bulldozer_0": S_, "bulldozer_1": W_})
    env.step({"bulldozer_0": S_, "bulldozer_1": W_})
    env.step({"bulldozer_0": S_, "bulldozer_1": W_})  # bulldozer_1 enters the fire
    assert not env.core.alive[0, 1] and env.state()[1].sum() == 0


def test_a_masked_policy_never_dies():
    """The mask forbids entering fire, and a bulldozer's own cell is dug, so it never
    burns: masked play has no deaths (the docs say so)."""
    env = forest_fire_v0.parallel_env(n_bulldozers=3, dead_agents="stay")
    rng = np.random.default_rng(0)
    deaths = steps = 0
    for episode in range(30):
        _, infos = env.reset(seed=episode)
        while env.agents:
            actions = {a: int(rng.choice(np.flatnonzero(infos[a]["action_mask"]))) for a in env.agents}
            _, _, _, _, infos = env.step(actions)
            deaths += sum(info["died"] for info in infos.values())
            steps += 1
    assert steps > 1000 and deaths == 0


def test_agent_id_planes_tell_a_shared_network_which_bulldozer_it_is():
    kw = dict(n_bulldozers=3, observation_planes=("burnt", "agent_id"), dead_agents="stay")
    env = forest_fire_v0.parallel_env(**kw)
    assert env.plane_names == ["self", "burning", "dug", "others", "burnt",
                               "agent_0", "agent_1", "agent_2"]
    assert env.state_plane_names == ["bulldozer_0", "bulldozer_1", "bulldozer_2", "burning",
                                     "dug", "burnt"]  # the id planes are the observer's
    obs, _ = env.reset(seed=0)
    for k, a in enumerate(env.possible_agents):
        ids = obs[a][5:]
        assert ids[k].all() and ids.sum() == 100  # its own plane all ones, the others zero
        assert env.observation_space(a).contains(obs[a])
    assert env.state().shape == env.state_space.shape == (6, 10, 10)
    parallel_api_test(forest_fire_v0.parallel_env(**kw, max_cycles=50), num_cycles=100)
