"""The egocentric observation view (``docs/environment.md``, "Observation view"):
``FireConfig(observation_view="egocentric", view_radius=r)``."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, seed_test

from ffire_marl import FireConfig, FireCore, ForestFireEnv, ForestFireVectorEnv, forest_fire_v0
from ffire_marl.core import EAST, NORTH
from ffire_marl.spaces import global_states, observation_space

EGO = dict(observation_view="egocentric")
SMALL = dict(grid_size=5, start_radii=(1, 2))  # the fire at (2, 2)


def planes(*rows_per_plane: str) -> np.ndarray:
    """Planes written by hand: one string per plane, rows split by spaces."""
    return np.array([[[int(ch) for ch in row] for row in p.split()] for p in rows_per_plane],
                    np.int8)


def core_at(starts, **fields) -> FireCore:
    core = FireCore(FireConfig(**SMALL, **fields), num_envs=1, seed=0)
    core.reset(starts=np.array([starts], np.int64))
    return core


# --------------------------------------------------------------------------------------
# small exact cases on 5 x 5 (the smallest grid): start cells are dug, the fire is at (2, 2)
# --------------------------------------------------------------------------------------
def test_a_corner_bulldozer_sees_the_whole_grid_below_and_right_of_the_centre():
    core = core_at([(0, 0)], **EGO)
    assert core.config.observation_shape == (4, 9, 9)
    assert core.config.plane_names == ("self", "burning", "dug", "outside")
    self_mark = "000000000 " * 4 + "000010000 " + "000000000 " * 4
    burning = "000000000 " * 6 + "000000100 " + "000000000 " * 2
    outside = "111111111 " * 4 + "111100000 " * 5
    expected = planes(self_mark, burning, self_mark, outside)
    np.testing.assert_array_equal(core.observe()[0, 0], expected)


def test_a_radius_crops_the_view_around_the_bulldozer():
    corner = core_at([(0, 0)], **EGO, view_radius=1)
    assert corner.config.observation_shape == (4, 3, 3)
    np.testing.assert_array_equal(corner.observe()[0, 0], planes(
        "000 010 000",   # self, at the centre
        "000 000 000",   # the fire at (2, 2) lies beyond radius 1
        "000 010 000",   # dug: the start cell
        "111 100 100"))  # outside: the row above and the column left of the grid
    middle = core_at([(1, 2)], **EGO, view_radius=1)  # just west of the fire
    np.testing.assert_array_equal(middle.observe()[0, 0], planes(
        "000 010 000", "000 001 000", "000 010 000", "000 000 000"))


def test_a_radius_past_the_grid_pads_with_outside_cells():
    core = core_at([(2, 4)], **EGO, view_radius=5)  # bottom row, middle column
    obs = core.observe()[0, 0]
    assert obs.shape == (4, 11, 11)
    inside = np.zeros((11, 11), bool)
    inside[1:6, 3:8] = True  # grid rows 0..4 at view rows 1..5, columns 0..4 at 3..7
    np.testing.assert_array_equal(obs[3], ~inside)
    assert obs[0, 5, 5] == 1 and obs[0].sum() == 1
    assert obs[1, 3, 5] == 1 and obs[1].sum() == 1  # the fire, two cells north


def test_the_others_plane_is_recentred_on_each_bulldozer():
    core = core_at([(0, 0), (1, 0)], **EGO, view_radius=1, n_bulldozers=2)
    assert core.config.plane_names == ("self", "burning", "dug", "others", "outside")
    obs = core.observe()[0]
    np.testing.assert_array_equal(obs[0], planes(
        "000 010 000", "000 000 000", "000 011 000", "000 001 000", "111 100 100"))
    np.testing.assert_array_equal(obs[1], planes(
        "000 010 000", "000 000 000", "000 110 000", "000 100 000", "111 000 000"))


def test_the_inverted_dug_plane_is_zero_outside_the_grid():
    core = core_at([(0, 0)], **EGO, view_radius=1, invert_dug_plane=True)
    np.testing.assert_array_equal(core.observe()[0, 0, 2], planes("000 001 011")[0])


def test_a_hidden_bulldozer_is_at_the_centre_of_its_view_without_its_self_mark():
    core = core_at([(0, 0)], **EGO, view_radius=1, hide_after_offgrid_move=True)
    core.step(np.array([[NORTH]]))  # off the grid: it stays at (0, 0), hidden
    assert core.hidden[0, 0] and core.pos[0, 0].tolist() == [0, 0]
    np.testing.assert_array_equal(core.observe()[0, 0], planes(
        "000 000 000", "000 000 000", "000 010 000", "111 100 100"))


def test_a_dead_bulldozer_sees_the_cell_it_died_in_at_the_centre():
    core = core_at([(1, 2)], **EGO, view_radius=1)
    core.step(np.array([[EAST]]))  # into the fire
    assert not core.alive[0, 0] and core.pos[0, 0].tolist() == [2, 2]
    np.testing.assert_array_equal(core.observe()[0, 0], planes(
        "000 000 000", "000 010 000", "000 100 000", "000 000 000"))


# --------------------------------------------------------------------------------------
# a property: the kernel against re-centring by hand
# --------------------------------------------------------------------------------------
def recentre_by_hand(grid: np.ndarray, x: int, y: int, r: int) -> np.ndarray:
    """(C, N, N) planes re-centred on (x, y) with radius r, the outside plane last: pad
    by r, so grid cell (x, y) is padded cell (x + r, y + r), the view's centre."""
    N = grid.shape[-1]
    padded = np.pad(grid, ((0, 0), (r, r), (r, r)))
    inside = np.pad(np.ones((1, N, N), np.int8), ((0, 0), (r, r), (r, r)))
    window = np.s_[:, y:y + 2 * r + 1, x:x + 2 * r + 1]
    return np.concatenate([padded[window], 1 - inside[window]])


@st.composite
def egocentric_configs(draw):
    N = draw(st.integers(5, 8))
    radius = draw(st.one_of(st.none(), st.integers(1, N + 1)))
    extras = draw(st.lists(st.sampled_from(["non_burnable", "burnt", "fuel", "agent_id"]),
                           unique=True, max_size=2))
    return FireConfig(grid_size=N, start_radii=(1, 2), n_bulldozers=draw(st.integers(1, 2)),
                      observation_view="egocentric", view_radius=radius,
                      hide_after_offgrid_move=draw(st.booleans()),
                      invert_dug_plane=draw(st.booleans()),
                      terrain=draw(st.sampled_from(["uniform", "wildland"])),
                      observation_planes=tuple(extras))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cfg=egocentric_configs(), seed=st.integers(0, 2**31),
       actions=st.lists(st.integers(0, 3), max_size=30))
def test_the_view_is_the_global_planes_recentred(cfg, seed, actions):
    flat = cfg.replace(observation_view="global", view_radius=None)
    ego, glob = FireCore(cfg, num_envs=2, seed=seed), FireCore(flat, num_envs=2, seed=seed)
    ego.reset()
    glob.reset()
    r = (cfg.view_size - 1) // 2
    assert r == (cfg.grid_size - 1 if cfg.view_radius is None else cfg.view_radius)
    for t in range(len(actions) + 1):
        obs, grid = ego.observe(), glob.observe()
        assert obs.shape == (2, cfg.n_bulldozers) + cfg.observation_shape
        np.testing.assert_array_equal(ego.observe_global(), grid)
        for b in range(2):
            for k in range(cfg.n_bulldozers):
                x, y = ego.pos[b, k]
                np.testing.assert_array_equal(obs[b, k], recentre_by_hand(grid[b, k], x, y, r))
                assert observation_space(cfg).contains(obs[b, k])
        np.testing.assert_array_equal(global_states(ego, obs), global_states(glob, grid))
        if t < len(actions) and not ego.done.all():
            a = np.full((2, cfg.n_bulldozers), actions[t])
            a[1] = (a[1] + 1) % 4
            ego.step(a)
            glob.step(a)


# --------------------------------------------------------------------------------------
# the adapters
# --------------------------------------------------------------------------------------
EGO_KWS = [dict(EGO), dict(EGO, view_radius=2), dict(EGO, view_radius=2, n_bulldozers=3)]


@pytest.mark.parametrize("kw", EGO_KWS)
def test_pettingzoo_api_and_seeds(kw):
    parallel_api_test(forest_fire_v0.parallel_env(**kw), num_cycles=100)
    api_test(forest_fire_v0.env(**kw), num_cycles=100)
    parallel_seed_test(lambda: forest_fire_v0.parallel_env(**kw), num_cycles=100)
    seed_test(lambda: forest_fire_v0.env(**kw), num_cycles=100)


@pytest.mark.parametrize("kw", EGO_KWS)
def test_pettingzoo_observations_lie_in_the_space_and_the_state_is_the_global_one(kw):
    env = forest_fire_v0.parallel_env(**kw, dead_agents="stay")
    flat = forest_fire_v0.parallel_env(n_bulldozers=kw.get("n_bulldozers", 1),
                                       dead_agents="stay")
    shape = env.config.observation_shape
    assert env.plane_names[-1] == "outside" and len(env.plane_names) == shape[0]
    assert env.state_space == flat.state_space
    assert env.state_plane_names == flat.state_plane_names
    obs, _ = env.reset(seed=7)
    flat.reset(seed=7)
    rng = np.random.default_rng(0)
    while env.agents:
        assert all(env.observation_space(a).shape == shape for a in env.agents)
        assert all(env.observation_space(a).contains(obs[a]) for a in env.agents)
        np.testing.assert_array_equal(env.state(), flat.state())
        actions = {a: int(rng.integers(4)) for a in env.agents}
        obs = env.step(actions)[0]
        flat.step(actions)


def test_gymnasium_and_the_vector_env_observations_lie_in_their_spaces():
    env = ForestFireEnv(**EGO, view_radius=3)
    assert env.observation_space.shape == (4, 7, 7)
    obs, _ = env.reset(seed=0)
    done = False
    while not done:
        assert env.observation_space.contains(obs)
        obs, _, term, trunc, _ = env.step(int(env.action_space.sample()))
        done = term or trunc
    venv = ForestFireVectorEnv(3, **EGO, n_bulldozers=2)
    assert venv.single_observation_space.shape == (5, 19, 19)
    obs, _ = venv.reset(seed=0)
    for _ in range(20):
        assert obs.shape == (6, 5, 19, 19) and obs in venv.observation_space
        obs = venv.step(venv.action_space.sample())[0]


def test_torchrl_specs_hold_with_the_egocentric_view():
    pytest.importorskip("torchrl")
    from torchrl.envs.utils import check_env_specs

    from ffire_marl.integrations.torchrl import ForestFireEnv as TorchEnv

    for layout, shape in (("flat", (2, 5 * 5 * 5)), ("image", (2, 5, 5, 5))):
        env = TorchEnv(num_envs=3, seed=0, observation_layout=layout, max_cycles=20,
                       n_bulldozers=2, **EGO, view_radius=2)
        check_env_specs(env)
        td = env.reset()
        assert tuple(td["bulldozers", "observation"].shape) == (3,) + shape
        assert tuple(td["state"].shape[1:]) == ((4 * 10 * 10,) if layout == "flat" else (10, 10, 4))


def test_sb3_vecenv_observations_lie_in_the_space():
    pytest.importorskip("stable_baselines3")
    from ffire_marl.integrations.sb3 import ForestFireVecEnv

    env = ForestFireVecEnv(num_envs=2, n_bulldozers=2, max_cycles=10, **EGO, view_radius=1)
    assert env.observation_space.shape == (5, 3, 3)
    obs = env.reset()
    for _ in range(12):
        assert all(env.observation_space.contains(o) for o in obs)
        env.step_async(np.zeros(4, np.int64))
        obs = env.step_wait()[0]


# --------------------------------------------------------------------------------------
# the heuristics read the grid, not the view
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("k", [1, 2])
def test_the_heuristics_play_the_same_episodes_in_either_view(k):
    from baselines.agents.heuristics import make_heuristic
    from baselines.agents.rollout import run_episodes

    for name in ("clockwise", "team"):
        logs = [run_episodes(make_heuristic(name, cfg, 3), cfg, 12, num_envs=4, seed=3)
                for cfg in (FireConfig(n_bulldozers=k),
                            FireConfig(n_bulldozers=k, **EGO, view_radius=2))]
        np.testing.assert_array_equal(logs[0].returns, logs[1].returns)
        np.testing.assert_array_equal(logs[0].lengths, logs[1].lengths)


def test_demonstrations_hold_egocentric_observations_of_the_same_episodes():
    from baselines.agents.demos import generate_demos

    cfg = FireConfig(**EGO, view_radius=2)
    ego = generate_demos(cfg, 4, seed=1, num_envs=4)
    flat = generate_demos(FireConfig(), 4, seed=1, num_envs=4)
    assert ego.obs.shape[1:] == cfg.observation_shape == ego.next_obs.shape[1:]
    np.testing.assert_array_equal(ego.actions, flat.actions)
    np.testing.assert_array_equal(ego.next_actions, flat.next_actions)
    assert (ego.obs[:, 0, 2, 2] == 1).all()  # the bulldozer's self mark at the centre


def test_the_clockwise_agent_refuses_an_egocentric_view_without_the_core():
    from baselines.agents.scripted import ClockwisePolicy

    cfg = FireConfig(grid_size=5, start_radii=(1, 2), **EGO, view_radius=2)  # 5 x 5 views
    core = FireCore(cfg, seed=0)
    core.reset()
    with pytest.raises(ValueError, match="global planes"):
        ClockwisePolicy(cfg)(core.observe())
    assert ClockwisePolicy(cfg)(core.observe(), core).shape == (1, 1)


# --------------------------------------------------------------------------------------
# the config: validation, files, the global view unchanged, the command line
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("fields, message", [
    ({"observation_view": "ego"}, "observation_view must be one of"),
    ({"observation_view": None}, "observation_view must be one of"),
    ({"view_radius": 2}, "egocentric view only"),
    ({"observation_view": "global", "view_radius": 1}, "egocentric view only"),
    ({**EGO, "view_radius": 0}, "view_radius must be None or an integer >= 1"),
    ({**EGO, "view_radius": -1}, "view_radius must be None or an integer >= 1"),
    ({**EGO, "view_radius": 2.0}, "view_radius must be None or an integer >= 1"),
    ({**EGO, "view_radius": True}, "view_radius must be None or an integer >= 1"),
])
def test_bad_views_are_refused_by_name(fields, message):
    with pytest.raises(ValueError, match=message):
        FireConfig(**fields)


def test_the_view_round_trips_and_old_configs_read_as_global():
    cfg = FireConfig(**EGO, view_radius=np.int64(3))
    assert cfg.view_radius == 3 and type(cfg.view_radius) is int
    d = cfg.to_dict()
    assert d["observation_view"] == "egocentric" and d["view_radius"] == 3
    assert FireConfig.from_dict(d) == cfg
    old = FireConfig().to_dict()
    del old["observation_view"], old["view_radius"]
    assert FireConfig.from_dict(old) == FireConfig()
    assert FireConfig().observation_view == "global" and FireConfig().view_radius is None


def test_the_global_view_is_as_it_was():
    cfg = FireConfig(n_bulldozers=2, observation_planes=("fuel",))
    assert cfg.observation_shape == (5, 10, 10) and cfg.plane_names == cfg.global_plane_names
    assert observation_space(cfg).shape == cfg.observation_shape
    core = FireCore(cfg, num_envs=2, seed=1)
    core.reset()
    np.testing.assert_array_equal(core.observe(), core.observe_global())
    with pytest.raises(ValueError, match="out: expected an int8 array of shape"):
        core.observe(out=np.empty((2, 2, 5, 9, 9), np.int8))


def test_the_command_line_takes_the_view():
    from baselines.cli.options import add_config_arguments, config_from_args

    parser = argparse.ArgumentParser()
    add_config_arguments(parser)
    cfg = config_from_args(parser.parse_args(["--observation-view", "egocentric",
                                              "--view-radius", "4"]))
    assert (cfg.observation_view, cfg.view_radius) == ("egocentric", 4)
    assert config_from_args(parser.parse_args([])) == FireConfig()
    with pytest.raises(ValueError, match="egocentric view only"):
        config_from_args(parser.parse_args(["--view-radius", "4"]))
    with pytest.raises(SystemExit):
        parser.parse_args(["--view-radius", "0"])


def test_a_core_given_another_view_observes_in_it():
    core = FireCore(FireConfig(), num_envs=2, seed=0)
    core.reset()
    grid = core.observe()
    core.config = core.config.replace(**EGO, view_radius=1)
    obs = core.observe()
    assert obs.shape == (2, 1, 4, 3, 3)
    for b in range(2):
        x, y = core.pos[b, 0]
        np.testing.assert_array_equal(obs[b, 0], recentre_by_hand(grid[b, 0], x, y, 1))
    core.config = FireConfig()
    np.testing.assert_array_equal(core.observe(), grid)
