"""Wind, diagonal spread, cell kinds and maps, fires anywhere, extra planes, scenarios:
hand-computed cases (docs/environment.md, "Richer fires") and properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ffire_marl import FireConfig, FireCore, forest_fire_v0
from ffire_marl.config import GRASS_KIND, HOUSE, ROCK, SCENARIOS, TREES, WATER
from ffire_marl.core import BLOCKED, BURNING, DUG, GRASS, wind_factors

N_, S_, E_, W_ = 0, 1, 2, 3


def grid_map(n=10, **cells):
    """An n x n grass map with the given kinds: ``water=[(x, y), ...]`` and so on."""
    m = np.zeros((n, n), np.int8)
    for name, code in (("trees", TREES), ("water", WATER), ("rock", ROCK), ("house", HOUSE)):
        for x, y in cells.get(name, []):
            m[y, x] = code
    return m


def first_step_above(heat_per_step: float, threshold: float = 3.0, limit: int = 200) -> int:
    """The step on which a cell heated ``heat_per_step`` a step ignites (the kernel's
    own sums), or 0 when it does not within ``limit`` steps."""
    t, temp = 0, 0.0
    while t < limit:
        t += 1
        temp += heat_per_step
        if temp > threshold:
            return t
    return 0


def ignition_steps(config: FireConfig, steps: int = 25) -> dict[tuple[int, int], int]:
    """Step on which each neighbour of the centre fire ignites (the bulldozer parked in
    the corner, pushing against the border)."""
    core = FireCore(config, num_envs=1, seed=0)
    core.reset(starts=np.zeros((1, 1, 2), np.int64))
    m = config.grid_size // 2
    around = [(m, m - 1), (m, m + 1), (m + 1, m), (m - 1, m), (m + 1, m - 1), (m - 1, m - 1),
              (m + 1, m + 1), (m - 1, m + 1)]
    lit = {}
    for t in range(1, steps + 1):
        core.step(np.array([[N_]]))
        for x, y in around:
            if (x, y) not in lit and core.cell[0, y, x] == BURNING:
                lit[(x, y)] = t
    return lit


# --------------------------------------------------------------------------------------
# wind and diagonal spread
# --------------------------------------------------------------------------------------
def test_wind_factors_by_direction():
    east = wind_factors(FireConfig(wind_speed=1.0, wind_direction=90.0))
    np.testing.assert_allclose(east[:4], [1.0, 1.0, 2.0, 0.0], atol=1e-12)  # N, S, E, W
    np.testing.assert_allclose(east[4:], np.array([1 + math.sqrt(0.5), 1 - math.sqrt(0.5),
                                                    1 + math.sqrt(0.5), 1 - math.sqrt(0.5)])
                               / math.sqrt(2.0), atol=1e-12)  # NE, NW, SE, SW
    assert wind_factors(FireConfig()).tolist()[:4] == [1.0, 1.0, 1.0, 1.0]  # exactly
    strong = wind_factors(FireConfig(wind_speed=3.0, wind_direction=0.0))
    assert strong[1] == 0.0 and strong[0] == pytest.approx(4.0)  # upwind never below 0


def test_ignition_times_downwind_upwind_and_across():
    # wind 0.5 toward the north: N gets 0.162 x 1.5, S 0.162 x 0.5, E and W 0.162
    lit = ignition_steps(FireConfig(wind_speed=0.5, wind_direction=0.0), steps=25)
    north, south, east, west = (5, 4), (5, 6), (6, 5), (4, 5)
    assert lit[north] == first_step_above(0.162 * 1.5) == 13
    assert lit[east] == lit[west] == first_step_above(0.162) == 19
    # the south cell would need 38 steps of the centre's heat, which burns 19, until the
    # east and west cells, burning from step 19, heat it diagonally: not at all without
    # diagonal spread
    assert first_step_above(0.162 * 0.5) == 38 and south not in lit


def test_without_wind_the_paper_times_hold():
    lit = ignition_steps(FireConfig(), steps=20)
    assert sorted(lit) == sorted([(5, 4), (5, 6), (6, 5), (4, 5)])
    assert set(lit.values()) == {19}


def test_diagonal_spread_heats_the_diagonals_by_one_over_root_two():
    core = FireCore(FireConfig(diagonal_spread=True), num_envs=1, seed=0)
    core.reset(starts=np.zeros((1, 1, 2), np.int64))
    for _ in range(5):
        core.step(np.array([[N_]]))
    np.testing.assert_allclose(core.temperature[0, 4, 6], 5 * 0.162 / math.sqrt(2), rtol=1e-12)
    np.testing.assert_allclose(core.temperature[0, 4, 5], 5 * 0.162, rtol=1e-12)


def test_a_diagonal_gap_lets_a_diagonal_fire_out():
    plus = [(5, 4), (6, 5), (5, 6), (4, 5)]  # dug on the four sides, open on the diagonals
    for diagonal, contained in ((False, True), (True, False)):
        core = FireCore(FireConfig(diagonal_spread=diagonal), num_envs=1, seed=0)
        core.reset(starts=np.zeros((1, 1, 2), np.int64))
        for x, y in plus:
            core.cell[0, y, x] = DUG
        assert bool(core.step(np.array([[N_]])).newly_contained[0]) is contained


def test_a_strong_wind_takes_the_fire_to_the_downwind_border_first():
    for direction, border in ((90.0, "east"), (270.0, "west"), (0.0, "north"), (180.0, "south")):
        cfg = FireConfig(grid_size=20, wind_speed=2.0, wind_direction=direction, start_radii=(3,))
        core = FireCore(cfg, num_envs=1, seed=1)
        core.reset()
        while not core.escaped[0]:
            core.step(np.array([[N_]]))
        burning = core.cell[0] == BURNING
        edges = {"north": burning[0].any(), "south": burning[-1].any(),
                 "west": burning[:, 0].any(), "east": burning[:, -1].any()}
        assert [e for e, hit in edges.items() if hit] == [border]


# --------------------------------------------------------------------------------------
# cell kinds and maps
# --------------------------------------------------------------------------------------
def test_water_blocks_the_fire_and_counts_as_a_fire_line():
    ring = [(5 + dx, 5 + dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if (dx, dy) != (0, 0)]
    cfg = FireConfig(terrain_map=grid_map(water=ring), start_radii=(2, 3))
    core = FireCore(cfg, num_envs=1, seed=0)
    core.reset()
    assert (core.cell[0][core.kind[0] == WATER] == BLOCKED).all()
    res = core.step(np.array([[N_]]))
    assert res.newly_contained[0] and res.rewards[0, 0] == 1000.0  # contained by the lake
    for _ in range(30):
        core.step(np.array([[N_]]))
    assert not (core.cell[0] == BURNING).any() and core.done[0]
    assert (core.cell[0][core.kind[0] == GRASS_KIND] != 2).sum() == 99 - 8  # only the centre burnt


def test_trees_need_more_heat_and_burn_longer():
    # a trees cell with its four neighbours burning: 4 x 0.162 a step against threshold 4
    cfg = FireConfig(terrain_map=grid_map(trees=[(2, 2)]))
    core = FireCore(cfg, num_envs=1, seed=0)
    core.reset(starts=np.array([[[9, 9]]]))
    core.cell[0, 5, 5] = GRASS
    for x, y in [(1, 2), (3, 2), (2, 1), (2, 3)]:
        core.cell[0, y, x] = BURNING
    t = 0
    while core.cell[0, 2, 2] != BURNING:
        core.step(np.array([[S_]]))
        t += 1
    assert t == first_step_above(4 * 0.162, threshold=4.0) == 7
    assert core.fuel[0, 2, 2] == 40.0 and core.threshold[0, 2, 2] == 4.0


def test_houses_cost_their_reward_when_they_catch_fire():
    cfg = FireConfig(terrain_map=grid_map(house=[(5, 4)]), house_reward=-200.0)
    core = FireCore(cfg, num_envs=1, seed=0)
    core.reset(starts=np.zeros((1, 1, 2), np.int64))
    rewards = []
    while not core.done[0]:
        rewards.append(float(core.step(np.array([[N_]])).rewards[0, 0]))
    # the house (threshold 5) takes more than the centre's 19 x 0.162: it catches fire
    # once its other neighbours burn; that step pays -1 - 200
    assert core.houses_burnt[0] == 1 and rewards.count(-201.0) == 1
    assert rewards.index(-201.0) + 1 > 19 and core.cell[0, 4, 5] != GRASS


def test_the_info_counts_the_houses_lost_on_the_step_they_cost():
    env = forest_fire_v0.parallel_env(terrain_map=grid_map(house=[(5, 4)]), house_reward=-200.0)
    _, infos = env.reset(seed=0, options={"starts": {"bulldozer_0": (0, 0)}})
    seen = [(infos["bulldozer_0"]["houses_burnt"], 0.0)]
    while env.agents:
        _, rewards, _, _, infos = env.step({"bulldozer_0": N_})
        seen.append((infos["bulldozer_0"]["houses_burnt"], rewards["bulldozer_0"]))
    first = [h for h, _ in seen].index(1)
    assert seen[first][1] == -201.0 and [h for h, _ in seen[:first]] == [0] * first


def test_bulldozers_cannot_enter_water_or_houses_but_drive_over_rock():
    cfg = FireConfig(terrain_map=grid_map(water=[(1, 0)], house=[(0, 1)], rock=[(2, 2)]),
                     hide_after_offgrid_move=True)
    core = FireCore(cfg, num_envs=1, seed=0)
    core.reset(starts=np.zeros((1, 1, 2), np.int64))
    # N, S, E, W all shut: boxed in, the mask allows any move (docs/environment.md)
    np.testing.assert_array_equal(core.action_masks()[0, 0], [1, 1, 1, 1])
    core.step(np.array([[E_]]))
    assert core.pos[0, 0].tolist() == [0, 0] and core.hidden[0, 0]  # a failed move
    core.reset(starts=np.array([[[2, 1]]]))
    n_undamaged = int(core.n_undamaged[0])
    core.step(np.array([[S_]]))
    assert core.pos[0, 0].tolist() == [2, 2] and core.cell[0, 2, 2] == BLOCKED
    assert core.n_undamaged[0] == n_undamaged  # rock is not dug


def test_the_burnout_reward_counts_only_cells_that_could_burn():
    water = [(x, 0) for x in range(10)] + [(x, 9) for x in range(10)]  # 20 cells
    cfg = FireConfig(terrain_map=grid_map(water=water), fuel=2.0)
    core = FireCore(cfg, num_envs=1, seed=0)
    core.reset(starts=np.array([[[3, 3]]]))
    rewards = [float(core.step(np.array([[N_]])).rewards[0, 0]) for _ in range(2)]
    # the centre burns out on step 2; p = (80 burnable - 1 burnt - 3 dug) / 80, where the
    # paper's grass field would give (100 - 4) / 100
    assert rewards == [-1.0, pytest.approx(1000.0 * 76 / 80)]
    assert core.n_burnable[0] == 80 and core.undamaged_fraction[0] == pytest.approx(76 / 80)


@pytest.mark.parametrize("terrain", ["patches", "wildland", "river", "village"])
def test_generated_maps_are_seeded_and_keep_the_start_clear(terrain):
    cfg = FireConfig(grid_size=20, terrain=terrain, n_bulldozers=3)
    a, b = FireCore(cfg, num_envs=4, seed=7), FireCore(cfg, num_envs=4, seed=7)
    a.reset(), b.reset()
    np.testing.assert_array_equal(a.kind, b.kind)
    assert len({a.kind[i].tobytes() for i in range(4)}) == 4  # a new map per env
    for i in range(4):
        x, y = a.origins[i, 0]
        near = a.kind[i, y - 3:y + 4, x - 3:x + 4]
        assert np.isin(near, [GRASS_KIND, TREES]).all()
        for k in range(3):
            px, py = a.pos[i, k]
            assert a.cell[i, py, px] == DUG
    a.reset()
    assert not np.array_equal(a.kind, b.kind)  # drawn afresh each episode
    kinds = set(np.unique(a.kind).tolist())
    expected = {"patches": {GRASS_KIND, TREES}, "wildland": {GRASS_KIND, TREES, WATER},
                "river": {GRASS_KIND, TREES, WATER}, "village": {GRASS_KIND, TREES, ROCK, HOUSE}}
    assert kinds <= expected[terrain] and len(kinds) >= 2


def test_a_fixed_map_is_kept_and_hashed(tmp_path):
    m = grid_map(water=[(0, 0), (9, 9)], trees=[(3, 3)])
    np.save(tmp_path / "map.npy", m)
    a = FireConfig(terrain_map=str(tmp_path / "map.npy"))
    assert a == FireConfig(terrain_map=m) and a.terrain_hash == FireConfig(terrain_map=m).terrain_hash
    assert FireConfig.from_dict(a.to_dict()) == a
    assert a.terrain_hash != FireConfig(terrain_map=grid_map()).terrain_hash
    core = FireCore(a, num_envs=2, seed=0)
    core.reset()
    np.testing.assert_array_equal(core.kind[1], m)


# --------------------------------------------------------------------------------------
# fires anywhere
# --------------------------------------------------------------------------------------
def test_random_fires_start_on_burnable_cells_away_from_the_border():
    cfg = FireConfig(grid_size=14, ignition="random", n_fires=2, n_bulldozers=4, terrain="wildland")
    core = FireCore(cfg, num_envs=64, seed=3)
    core.reset()
    o = core.origins
    assert (o >= 3).all() and (o <= 10).all()
    assert (o[:, 0] != o[:, 1]).any(axis=1).all()  # two different cells
    assert (core.n_burning == 2).all() and len({tuple(x) for x in o[:, 0].tolist()}) > 20
    for b in range(64):
        for k in range(4):  # bulldozer k starts on a ring around fire k mod 2
            fx, fy = o[b, k % 2]
            px, py = core.pos[b, k]
            assert 1 <= max(abs(px - fx), abs(py - fy)) <= 3


def test_the_paper_draws_no_random_number_for_its_map_or_its_fire():
    a = FireCore(FireConfig(), num_envs=3, seed=5)
    b = FireCore(FireConfig(wind_speed=0.7, diagonal_spread=True), num_envs=3, seed=5)
    a.reset(), b.reset()
    np.testing.assert_array_equal(a.rng_state, b.rng_state)
    np.testing.assert_array_equal(a.pos, b.pos)


# --------------------------------------------------------------------------------------
# extra planes
# --------------------------------------------------------------------------------------
def test_extra_planes_show_the_map_and_the_fuel():
    m = grid_map(water=[(0, 0)], rock=[(1, 0)], house=[(2, 0)])
    cfg = FireConfig(terrain_map=m, observation_planes=("non_burnable", "house", "burnt", "fuel"))
    core = FireCore(cfg, num_envs=1, seed=0)
    core.reset(starts=np.array([[[9, 9]]]))
    core.step(np.array([[N_]]))
    obs = core.observe()[0, 0]
    assert cfg.plane_names == ("self", "burning", "dug", "non_burnable", "house", "burnt", "fuel")
    assert obs.shape == (7, 10, 10)
    assert obs[3, 0, :3].tolist() == [1, 1, 0] and obs[3].sum() == 2
    assert obs[4, 0, 2] == 1 and obs[4].sum() == 1
    assert obs[5].sum() == 0
    assert obs[6, 5, 5] == 95 and obs[6, 0, 0] == 0 and obs[6, 3, 3] == 100  # 19 of 20 left


# --------------------------------------------------------------------------------------
# scenarios and validation
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_scenarios_are_configs_with_overrides(name):
    cfg = FireConfig.from_scenario(name, grid_size=16)
    assert cfg.grid_size == 16 and all(getattr(cfg, k) == v for k, v in SCENARIOS[name].items())
    assert FireConfig.from_scenario("paper") == FireConfig()


@pytest.mark.parametrize("kwargs, field", [
    ({"wind_speed": -1.0}, "wind_speed"),
    ({"wind_direction": float("nan")}, "wind_direction"),
    ({"wind_direction": float("inf")}, "wind_direction"),
    ({"terrain": "desert"}, "terrain"),
    ({"terrain_map": np.zeros((9, 9), np.int8)}, "terrain_map"),
    ({"terrain_map": np.full((10, 10), 7, np.int8)}, "unknown cell kinds"),
    ({"terrain_map": grid_map(water=[(5, 5)])}, "cannot burn"),
    ({"terrain_map": np.zeros((10, 10)), }, "integer"),
    ({"terrain": "patches", "terrain_map": grid_map()}, "not both"),
    ({"ignition": "edge"}, "ignition"),
    ({"n_fires": 0}, "n_fires"),
    ({"n_fires": 17, "ignition": "random"}, "n_fires"),
    ({"observation_planes": ("wind",)}, "observation_planes"),
    ({"observation_planes": ("fuel", "fuel")}, "observation_planes"),
    ({"house_reward": float("nan")}, "house_reward"),
    ({"diagonal_spread": 1}, "diagonal_spread"),
])
def test_bad_rich_fire_options_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        FireConfig(**kwargs)
    with pytest.raises(ValueError, match="unknown scenario 'city'"):
        FireConfig.from_scenario("city")


# --------------------------------------------------------------------------------------
# properties over random play
# --------------------------------------------------------------------------------------
@st.composite
def rich_configs(draw):
    n = draw(st.integers(7, 16))
    return FireConfig(
        grid_size=n, n_bulldozers=draw(st.integers(1, 3)),
        start_radii=(1, 2), ignition=draw(st.sampled_from(["center", "random"])),
        n_fires=draw(st.integers(1, 2)), terrain=draw(st.sampled_from(
            ["uniform", "patches", "wildland", "river", "village"])),
        wind_speed=draw(st.sampled_from([0.0, 0.6, 2.0])),
        wind_direction=draw(st.floats(0, 360)), diagonal_spread=draw(st.booleans()),
        house_reward=-50.0, hide_after_offgrid_move=draw(st.booleans()))


@settings(max_examples=30, deadline=None)
@given(cfg=rich_configs(), seed=st.integers(0, 2**31))
def test_rich_fires_keep_the_invariants_and_a_batch_equals_single_envs(cfg, seed):
    B, T = 3, 60
    rng = np.random.default_rng(seed)
    acts = rng.integers(0, 4, (T, B, cfg.n_bulldozers))
    batch = FireCore(cfg, num_envs=B, seed=seed)
    singles = [FireCore(cfg, num_envs=1, seed=seed + b) for b in range(B)]
    batch.reset()
    for s in singles:
        s.reset()
    for t in range(T):
        kind0, cell0 = batch.kind.copy(), batch.cell.copy()
        res = batch.step(acts[t])
        assert not ((cell0 == BLOCKED) != (batch.cell == BLOCKED)).any()  # never burns
        np.testing.assert_array_equal(batch.kind, kind0)
        np.testing.assert_array_equal(batch.n_undamaged, (batch.cell == GRASS).sum((1, 2)))
        for b in range(B):
            for k in range(cfg.n_bulldozers):
                if batch.alive[b, k]:
                    x, y = batch.pos[b, k]
                    assert batch.kind[b, y, x] not in (WATER, HOUSE)
        rewards = res.rewards.copy()
        for b, s in enumerate(singles):
            r1 = s.step(acts[t, b][None])
            assert r1.rewards[0].tolist() == rewards[b].tolist()
            np.testing.assert_array_equal(s.cell[0], batch.cell[b])
            if s.done[0]:
                s.reset()
        batch.reset(batch.done)


def reaches_border(cell: np.ndarray, diagonal: bool) -> bool:
    """The containment rule written plainly: a flood from the burning cells through
    cells that are neither dug nor non-burnable reaches the border."""
    n = cell.shape[0]
    steps = [(0, -1), (0, 1), (1, 0), (-1, 0)] + ([(1, -1), (-1, -1), (1, 1), (-1, 1)]
                                                  if diagonal else [])
    todo = [(x, y) for y in range(n) for x in range(n) if cell[y, x] == BURNING]
    seen = set(todo)
    while todo:
        x, y = todo.pop()
        if x in (0, n - 1) or y in (0, n - 1):
            return True
        for dx, dy in steps:
            c = (x + dx, y + dy)
            if c not in seen and cell[c[1], c[0]] < DUG:
                seen.add(c)
                todo.append(c)
    return False


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(8, 24), diagonal=st.booleans(),
       water=st.floats(0.0, 0.45))
def test_containment_is_the_flood_rule_on_every_step(seed, n, diagonal, water):
    """The kernel keeps each env's last escape path and searches only when it closes:
    over random lakes and random digging its answer stays the plain rule's."""
    rng = np.random.default_rng(seed)
    lakes = np.where(rng.random((n, n)) < water, WATER, GRASS_KIND).astype(np.int8)
    m = n // 2
    lakes[m - 2:m + 3, m - 2:m + 3] = GRASS_KIND  # room for the fire and the start rings
    cfg = FireConfig(grid_size=n, n_bulldozers=2, start_radii=(1, 2), terrain_map=lakes,
                     diagonal_spread=diagonal)
    core = FireCore(cfg, num_envs=4, seed=seed)
    core.reset()
    checked = 0
    for _ in range(80):
        live, contained0 = ~core.done, core.contained.copy()
        res = core.step(rng.integers(0, 4, (4, 2)))
        for b in np.flatnonzero(live & ~contained0 & (core.n_burning > 0)):
            assert res.newly_contained[b] == (not reaches_border(core.cell[b], diagonal))
            checked += 1
        core.reset(core.done)
    assert checked > 0


# --------------------------------------------------------------------------------------
# the scenarios through the libraries' own API tests, on large grids too
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [10, 20, 32, 64])
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_every_scenario_passes_the_api_tests(name, n):
    import gymnasium
    from gymnasium.utils.env_checker import check_env
    from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

    from ffire_marl import ForestFireEnv, forest_fire_v0

    kw = dict(scenario=name, grid_size=n, n_bulldozers=2, max_cycles=60)
    parallel_api_test(forest_fire_v0.parallel_env(**kw), num_cycles=100)
    api_test(forest_fire_v0.env(**kw), num_cycles=100)
    parallel_seed_test(lambda: forest_fire_v0.parallel_env(**kw), num_cycles=60)
    env = ForestFireEnv(scenario=name, grid_size=n, max_cycles=60)
    check_env(env, skip_render_check=True)
    made = gymnasium.make("ffire_marl/ForestFire-v0", scenario=name, grid_size=n)
    obs, _ = made.reset(seed=0)
    assert made.observation_space.contains(obs)
    vec = gymnasium.make_vec("ffire_marl/ForestFire-v0", num_envs=3, scenario=name,
                             grid_size=n, vectorization_mode="vector_entry_point")
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (3, len(FireConfig.from_scenario(name, grid_size=n).plane_names), n, n)
