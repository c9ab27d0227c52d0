"""Exact, hand-computed cases for the batched core (the rules of docs/environment.md).

Numbers used below: heat per burning neighbour per step = 0.54 * 0.3 = 0.162, and a
cell ignites when its temperature is strictly above 3.0; so k burning neighbours
ignite a cell after ceil-above(3.0 / (k * 0.162)) steps = 19, 10, 7, 5 for k = 1..4.
"""

from __future__ import annotations

import numpy as np
import pytest

from ffire_marl import FireConfig, FireCore
from ffire_marl.config import ring_cells
from ffire_marl.core import BURNING, BURNT, DUG, GRASS

N_, S_, E_, W_ = 0, 1, 2, 3


def make_core(config: FireConfig | None = None, starts=((0, 0),), burning=(), dug=(), burnt=(),
              fuel=None, clear_origin=False) -> FireCore:
    """One env, bulldozers at ``starts`` (x, y), extra burning/dug/burnt cells set by hand."""
    config = config or FireConfig(n_bulldozers=len(starts))
    core = FireCore(config, num_envs=1, seed=0)
    core.reset(starts=np.array([starts], dtype=np.int64))
    if clear_origin:
        ox, oy = config.fire_origin
        core.cell[0, oy, ox] = GRASS
        core.temperature[0, oy, ox] = 0.0
    for x, y in burning:
        core.cell[0, y, x] = BURNING
        core.temperature[0, y, x] = config.ignition_threshold + 1
    for x, y in dug:
        core.cell[0, y, x] = DUG
    for x, y in burnt:
        core.cell[0, y, x] = BURNT
        core.fuel[0, y, x] = 0.0
    for (x, y), f in (fuel or {}).items():
        core.fuel[0, y, x] = f
    core.n_undamaged[0] = int((core.cell[0] == GRASS).sum())
    core.n_burning[0] = int((core.cell[0] == BURNING).sum())
    return core


def stay(core: FireCore, steps: int) -> list[float]:
    """Step with the bulldozer pushing north from row 0, i.e. staying put."""
    rewards = []
    for _ in range(steps):
        res = core.step(np.full((1, core.n_bulldozers), N_))
        rewards.append(float(res.rewards[0, 0]))
    return rewards


# --------------------------------------------------------------------------------------
# fire physics
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "n_neighbours, ignite_after",
    [(1, 19), (2, 10), (3, 7), (4, 5)],
)
def test_ignition_time_by_number_of_burning_neighbours(n_neighbours, ignite_after):
    target = (3, 3)
    around = [(2, 3), (4, 3), (3, 2), (3, 4)][:n_neighbours]
    core = make_core(burning=around, clear_origin=True)
    for t in range(1, ignite_after):
        core.step(np.array([[N_]]))
        assert core.cell[0, 3, 3] == GRASS, f"ignited too early, at step {t}"
    np.testing.assert_allclose(core.temperature[0, 3, 3], (ignite_after - 1) * n_neighbours * 0.162)
    core.step(np.array([[N_]]))
    assert core.cell[0, target[1], target[0]] == BURNING


def test_centre_burns_19_steps_with_heat_and_out_on_its_20th():
    core = make_core()  # bulldozer parked at (0, 0), fire at (5, 5)
    for _ in range(19):
        core.step(np.array([[N_]]))
    assert core.cell[0, 5, 5] == BURNING
    # its 4 neighbours got heat on each of its 19 heat-giving steps and ignited on the 19th
    for x, y in [(4, 5), (6, 5), (5, 4), (5, 6)]:
        assert core.cell[0, y, x] == BURNING
    core.step(np.array([[N_]]))
    assert core.cell[0, 5, 5] == BURNT
    assert core.fuel[0, 5, 5] == 0.0


def test_newly_ignited_cell_gives_heat_only_from_next_step():
    # (4,5) ignites at step 19 together with the others; (3,5) gets its first heat at step 20
    core = make_core()
    for _ in range(19):
        core.step(np.array([[N_]]))
    assert core.temperature[0, 5, 3] == 0.0
    core.step(np.array([[N_]]))
    np.testing.assert_allclose(core.temperature[0, 5, 3], 0.162)


def test_fire_does_not_heat_dug_or_burnt_cells():
    core = make_core(dug=[(4, 5)], burnt=[(6, 5)])
    for _ in range(25):
        core.step(np.array([[N_]]))
    assert core.cell[0, 5, 4] == DUG and core.temperature[0, 5, 4] == 0.0
    assert core.cell[0, 5, 6] == BURNT


def test_fractional_fuel_never_goes_negative():
    core = make_core(config=FireConfig(fuel=2.5))
    for _ in range(3):
        core.step(np.array([[N_]]))
    assert core.cell[0, 5, 5] == BURNT
    assert (core.fuel >= 0).all()


# --------------------------------------------------------------------------------------
# moves, digging, death
# --------------------------------------------------------------------------------------
def test_off_grid_moves_leave_the_bulldozer_in_place():
    core = make_core(starts=((0, 0),))
    for a in (N_, W_):
        core.step(np.array([[a]]))
        assert core.pos[0, 0].tolist() == [0, 0]
    obs = core.observe()[0, 0]
    assert obs[0, 0, 0] == 1 and obs[0].sum() == 1  # still drawn
    core.step(np.array([[E_]]))
    assert core.pos[0, 0].tolist() == [1, 0]
    assert core.cell[0, 0, 1] == DUG and core.cell[0, 0, 0] == DUG


def test_actions_follow_compass_convention():
    core = make_core(starts=((2, 2),))
    moves = {N_: (2, 1), S_: (2, 3), E_: (3, 2), W_: (1, 2)}
    for a, expected in moves.items():
        core.pos[0, 0] = (2, 2)
        core.step(np.array([[a]]))
        assert tuple(core.pos[0, 0]) == expected


def test_entering_fire_kills_with_minus_1000_and_ends_episode():
    core = make_core(starts=((5, 4),))  # just north of the fire at (5, 5)
    res = core.step(np.array([[S_]]))
    assert res.died[0, 0] and not core.alive[0, 0]
    assert res.rewards[0, 0] == -1000.0
    assert res.terminated[0] and core.done[0]
    assert core.cell[0, 5, 5] == BURNING  # entering does not dig a burning cell
    assert core.observe()[0, 0, 0].sum() == 0  # a dead bulldozer is not drawn


def test_finished_env_is_not_stepped_again():
    core = make_core(starts=((5, 4),))
    core.step(np.array([[S_]]))
    before = core.cell.copy()
    res = core.step(np.array([[S_]]))
    assert res.rewards[0, 0] == 0.0 and not res.terminated[0]
    np.testing.assert_array_equal(core.cell, before)


# --------------------------------------------------------------------------------------
# containment and the reward sequence
# --------------------------------------------------------------------------------------
RING_WALK = [E_, E_, S_, S_, W_, W_, N_]  # from (4, 4) around the fire at (5, 5)


def test_closed_ring_pays_1000_once_then_burnout_pays_1000p():
    core = make_core(starts=((4, 4),))
    walk = RING_WALK + [N_, E_, E_, S_, S_, W_, W_, N_] * 2  # keep circling on dug cells
    rewards = []
    for a in walk:
        res = core.step(np.array([[a]]))
        rewards.append(float(res.rewards[0, 0]))
        if core.done[0]:
            break
    # steps 1-6: -1; step 7 closes the ring: +1000; 8-19: -1; step 20 the centre burns out:
    # 1000 * p with p = (100 - 8 dug - 1 burnt) / 100
    expected = [-1.0] * 6 + [1000.0] + [-1.0] * 12 + [910.0]
    assert rewards == pytest.approx(expected)
    assert sum(rewards) == pytest.approx(1892.0)
    assert core.contained[0] and core.done[0]


def test_containment_needs_all_four_orthogonal_sides_not_the_diagonals():
    core = make_core(dug=[(5, 4), (6, 5), (5, 6)], starts=((0, 0),))
    assert core.step(np.array([[N_]])).newly_contained[0] == False  # noqa: E712
    core.cell[0, 5, 4] = DUG
    assert core.step(np.array([[N_]])).newly_contained[0]


def test_burnt_cells_do_not_block_the_path_to_the_border():
    # a ring around (5, 5) whose east side is burnt instead of dug: not contained
    ring = [(5, 4), (5, 6), (4, 5)]
    core = make_core(dug=ring, burnt=[(6, 5)])
    res = core.step(np.array([[N_]]))
    assert not res.newly_contained[0] and not core.contained[0]
    # the same ring with the east side dug is contained
    core = make_core(dug=ring + [(6, 5)])
    assert core.step(np.array([[N_]])).newly_contained[0]


def _border_fire_then_enclosed_centre(forget_escape: bool) -> list[bool]:
    """(1, 5) burns and ignites the border cell (0, 5) at step 19; both burn out at step 20,
    leaving only the centre, enclosed by a dug ring since the start."""
    ring = [(5, 4), (6, 5), (5, 6), (4, 5)]
    shield = [(1, 4), (1, 6), (2, 5)]  # (1, 5) may heat only the border cell
    core = make_core(starts=((9, 9),), burning=[(1, 5)], dug=ring + shield,
                     fuel={(0, 5): 1.0, (5, 5): 100.0})
    contained = []
    for t in range(1, 22):
        res = core.step(np.array([[S_]]))
        if t == 19:
            assert core.cell[0, 5, 0] == BURNING and core.escaped[0]
            if forget_escape:
                core.escaped[0] = False
        contained.append(bool(res.newly_contained[0]))
    assert core.cell[0, 5, 0] == BURNT and core.cell[0, 5, 1] == BURNT
    return contained


def test_fire_that_reached_the_border_is_never_contained():
    assert not any(_border_fire_then_enclosed_centre(forget_escape=False))
    # control: without the rule, the enclosed centre would count as contained at step 20
    assert _border_fire_then_enclosed_centre(forget_escape=True).index(True) == 19


def test_burnout_without_containment_pays_only_1000p():
    core = make_core(config=FireConfig(fuel=2.0))
    rewards = stay(core, 2)
    assert rewards == pytest.approx([-1.0, 980.0])  # 100 - dug start - burnt centre = 98
    assert core.done[0] and not core.contained[0]


def _death_and_containment_on_one_step(mode: str) -> float:
    # the bulldozer walks into an outside fire (fuel 1) that burns out in the same step,
    # which leaves only the enclosed fire at (5, 5): contained and died together
    cfg = FireConfig(reward_mode=mode)
    core = make_core(config=cfg, starts=((2, 1),), dug=[(5, 4), (6, 5), (5, 6), (4, 5)],
                     burning=[(2, 2)], fuel={(2, 2): 1.0})
    res = core.step(np.array([[S_]]))
    assert res.died[0, 0] and res.newly_contained[0] and res.terminated[0]
    return float(res.rewards[0, 0])


def test_reward_priority_contained_beats_death():
    assert _death_and_containment_on_one_step("priority") == 1000.0


def test_reward_sum_mode_adds_simultaneous_rewards():
    assert _death_and_containment_on_one_step("sum") == 0.0


def test_truncation_at_max_cycles():
    core = make_core(config=FireConfig(max_cycles=3))
    for t in range(3):
        res = core.step(np.array([[N_]]))
    assert res.truncated[0] and not res.terminated[0] and core.done[0]


# --------------------------------------------------------------------------------------
# several bulldozers
# --------------------------------------------------------------------------------------
def test_team_reward_counts_any_death_and_individual_only_ones_own():
    for sharing, expected in (("team", [-1000.0, -1000.0]), ("individual", [-1000.0, -1.0])):
        cfg = FireConfig(n_bulldozers=2, reward_sharing=sharing)
        core = make_core(config=cfg, starts=((5, 4), (0, 0)))
        res = core.step(np.array([[S_, N_]]))
        assert res.rewards[0].tolist() == expected
        assert core.alive[0].tolist() == [False, True] and not core.done[0]
        # the dead bulldozer gets nothing afterwards
        res = core.step(np.array([[S_, N_]]))
        assert res.rewards[0].tolist() == [0.0, -1.0]


def test_other_bulldozers_plane_and_shared_cell():
    cfg = FireConfig(n_bulldozers=2)
    core = make_core(config=cfg, starts=((1, 0), (0, 0)))
    core.step(np.array([[W_, N_]]))  # both on (0, 0): sharing a cell is allowed
    obs = core.observe()[0]
    assert obs.shape == (2, 4, 10, 10)
    assert obs[0, 0, 0, 0] == 1 and obs[0, 3, 0, 0] == 1 and obs[0, 3].sum() == 1


def test_distinct_random_starts_on_the_rings():
    cfg = FireConfig(n_bulldozers=36)  # every ring cell of radii 1..3
    core = FireCore(cfg, num_envs=4, seed=3)
    core.reset()
    allowed = set(cfg.start_cells)
    for b in range(4):
        cells = {tuple(p) for p in core.pos[b].tolist()}
        assert cells == allowed


# --------------------------------------------------------------------------------------
# start distribution, config validation, input errors
# --------------------------------------------------------------------------------------
def test_ring_sizes_and_start_distribution():
    cfg = FireConfig()
    assert [len(FireConfig(start_radii=(r,)).start_cells) for r in (1, 2, 3)] == [8, 12, 16]
    core = FireCore(cfg, num_envs=20000, seed=1)
    core.reset()
    ox, oy = cfg.fire_origin
    radius_of = {(ox + dx, oy + dy): r for r in (1, 2, 3) for dx, dy in ring_cells(r)}
    radius = np.array([radius_of[tuple(p)] for p in core.pos[:, 0].tolist()])
    # radius uniform over {1, 2, 3}, then the cell uniform on its ring
    np.testing.assert_allclose(np.bincount(radius, minlength=4)[1:] / 20000, [1 / 3] * 3, atol=0.015)
    on_ring_3 = core.pos[radius == 3, 0]
    cells, counts = np.unique(on_ring_3, axis=0, return_counts=True)
    assert len(cells) == 16 and counts.min() > 0.6 * counts.mean()
    assert set(map(tuple, core.pos[:, 0].tolist())) == set(cfg.start_cells)
    assert (core.cell[np.arange(20000), core.pos[:, 0, 1], core.pos[:, 0, 0]] == DUG).all()


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"grid_size": 4}, "grid_size"),
        ({"grid_size": 10.0}, "grid_size"),
        ({"start_radii": (5,)}, "start_radii"),
        ({"grid_size": 5}, "start_radii"),  # radius 3 leaves a 5x5 grid
        ({"n_bulldozers": 37}, "n_bulldozers"),
        ({"n_bulldozers": 0}, "n_bulldozers"),
        ({"fuel": -1}, "fuel"),
        ({"heat_factor": -0.1}, "heat_factor"),
        ({"max_cycles": 0}, "max_cycles"),
        ({"reward_mode": "max"}, "reward_mode"),
        ({"reward_sharing": "solo"}, "reward_sharing"),
    ],
)
def test_impossible_configuration_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        FireConfig(**kwargs)


def test_small_grids_work_with_small_radii():
    core = FireCore(FireConfig(grid_size=5, start_radii=(1, 2)), num_envs=8, seed=0)
    core.reset()
    for _ in range(60):
        core.step(np.zeros((8, 1), np.int64))
        core.reset(core.done)


def test_step_before_reset_is_an_error():
    with pytest.raises(RuntimeError, match="reset"):
        FireCore(FireConfig(), num_envs=2, seed=0).step(np.zeros((2, 1), np.int64))


def test_bad_actions_and_starts_are_refused():
    core = make_core()
    with pytest.raises(ValueError, match="actions"):
        core.step(np.array([[4]]))
    with pytest.raises(ValueError, match="actions"):
        core.step(np.array([[1.5]]))
    with pytest.raises(ValueError, match="actions"):
        core.step(np.array([[0, 1]]))
    with pytest.raises(ValueError, match="starts"):
        core.reset(starts=np.array([[[10, 0]]]))
    with pytest.raises(ValueError, match="starts"):
        core.reset(starts=np.array([[[5, 5]]]))


def test_config_round_trips_through_a_dict():
    cfg = FireConfig(grid_size=14, reward_mode="sum", start_radii=(1, 2))
    assert FireConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="bogus"):
        FireConfig.from_dict({"bogus": 1})


def test_state_dict_round_trip_continues_the_same_trajectory():
    cfg = FireConfig(n_bulldozers=2)
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 4, (120, 3, 2))
    core = FireCore(cfg, num_envs=3, seed=7)
    core.reset()
    for a in actions[:40]:
        core.step(a)
        core.reset(core.done)
    saved = core.state_dict()
    restored = FireCore(cfg, num_envs=3, seed=99)  # another seed: everything must come from the state
    restored.load_state_dict(saved)
    for a in actions[40:]:
        r1, r2 = core.step(a).rewards.copy(), restored.step(a).rewards.copy()
        np.testing.assert_array_equal(r1, r2)
        core.reset(core.done)
        restored.reset(restored.done)
    np.testing.assert_array_equal(core.cell, restored.cell)
    with pytest.raises(ValueError, match="does not fit"):
        FireCore(cfg, num_envs=2).load_state_dict(saved)


# --------------------------------------------------------------------------------------
# presets, the ignition temperature, configs written before a field existed
# --------------------------------------------------------------------------------------
def test_the_two_presets_differ_only_in_how_the_observation_is_drawn():
    from ffire_marl.config import IMPLEMENTATION, PAPER, PRESETS, preset

    assert PAPER == FireConfig() and not PAPER.invert_dug_plane
    assert IMPLEMENTATION == FireConfig(invert_dug_plane=True, hide_after_offgrid_move=True)
    diff = {k for k, v in PAPER.to_dict().items() if IMPLEMENTATION.to_dict()[k] != v}
    assert diff == {"invert_dug_plane", "hide_after_offgrid_move"}
    assert set(PRESETS) == {"paper", "implementation"}
    assert preset("implementation", grid_size=14).grid_size == 14
    with pytest.raises(ValueError, match="unknown preset 'described'"):
        preset("described")


def test_the_fire_starts_at_the_ignition_temperature():
    for cfg, expected in [(FireConfig(), 4.0), (FireConfig(ignition_threshold=5.0), 6.0),
                          (FireConfig(ignition_temperature=7.5), 7.5)]:
        core = FireCore(cfg, num_envs=2, seed=0)
        core.reset()
        assert core.temperature[:, 5, 5].tolist() == [expected, expected]
        assert core.temperature.sum() == 2 * expected  # every other cell starts cold
    for bad in (3.0, 1.0, True, "hot"):
        with pytest.raises(ValueError, match="ignition_temperature"):
            FireConfig(ignition_temperature=bad)


def test_a_config_dict_written_before_a_field_existed_reads_with_its_default():
    d = FireConfig(grid_size=14).to_dict()
    del d["ignition_temperature"]
    assert FireConfig.from_dict(d) == FireConfig(grid_size=14)


def test_state_dict_holds_the_state_only_and_refuses_what_does_not_fit():
    core = FireCore(FireConfig(), num_envs=2, seed=1)
    core.reset()
    state = core.state_dict()
    from ffire_marl.core import STATE_KEYS

    assert set(state) == set(STATE_KEYS) and "rng_state" in state and "kind" in state
    other = FireCore(FireConfig(), num_envs=2, seed=2)
    other.load_state_dict(dict(state, _stamp=np.zeros(3), _gen=np.zeros(1)))  # scratch: ignored
    np.testing.assert_array_equal(other.pos, core.pos)
    with pytest.raises(ValueError, match="does not fit"):
        other.load_state_dict(dict(state, bogus=np.zeros(2)))
    with pytest.raises(ValueError, match="does not fit"):
        other.load_state_dict({k: v for k, v in state.items() if k != "fuel"})


def test_changing_the_rules_of_a_core_takes_effect_and_keeps_its_shape():
    core = make_core()
    core.config = core.config.replace(max_cycles=2)
    stay(core, 2)
    assert core.done[0] and not core.contained[0]
    with pytest.raises(ValueError, match="cannot change"):
        core.config = core.config.replace(grid_size=14)


def test_a_bulldozer_that_tried_to_leave_the_grid_is_hidden_until_it_moves_on():
    cfg = FireConfig(n_bulldozers=2, hide_after_offgrid_move=True)
    core = make_core(config=cfg, starts=((0, 0), (9, 9)))
    core.step(np.array([[N_, S_]]))  # both push against the border
    obs = core.observe()[0]
    assert core.hidden[0].tolist() == [True, True] and core.alive[0].all()
    assert obs[0, 0].sum() == 0 and obs[0, 3].sum() == 0  # neither itself nor the other
    assert core.pos[0].tolist() == [[0, 0], [9, 9]]
    core.step(np.array([[E_, N_]]))
    obs = core.observe()[0]
    assert core.hidden[0].tolist() == [False, False]
    assert obs[0, 0, 0, 1] == 1 and obs[0, 3, 8, 9] == 1 and obs[1, 0, 8, 9] == 1
    # by default a bulldozer that bumps the border stays in view
    core = make_core(starts=((0, 0),))
    core.step(np.array([[N_]]))
    assert not core.hidden[0, 0] and core.observe()[0, 0, 0, 0, 0] == 1


def test_the_scripted_agent_knows_where_a_hidden_bulldozer_is():
    from baselines.agents.scripted import ClockwisePolicy

    cfg = FireConfig(hide_after_offgrid_move=True)
    core = make_core(config=cfg, starts=((0, 0),))
    core.step(np.array([[N_]]))
    obs = core.observe()
    assert obs[0, 0, 0].sum() == 0
    # (0, 0) is in the quadrant x <= m, y < m: N or E; N leaves the grid, E does not burn
    actions = {int(ClockwisePolicy(cfg, seed)(obs, core)[0, 0]) for seed in range(40)}
    assert actions == {N_, E_}
    assert {int(ClockwisePolicy(cfg, s)(obs)[0, 0]) for s in range(40)} == {0}  # "dead"


def test_a_core_state_saved_before_the_terrain_existed_loads_on_the_grass_field():
    from ffire_marl.core import _LATER_KEYS

    core = FireCore(FireConfig(), num_envs=2, seed=1)
    core.reset()
    rng = np.random.default_rng(0)
    for _ in range(5):
        core.step(rng.integers(0, 4, (2, 1)))
    state = core.state_dict()
    old = {k: v for k, v in state.items() if k not in _LATER_KEYS}
    other = FireCore(FireConfig(), num_envs=2, seed=2)
    other.load_state_dict(old)
    for k in state:
        np.testing.assert_array_equal(getattr(other, k), state[k], err_msg=k)
    with pytest.raises(ValueError, match="cannot rebuild"):
        FireCore(FireConfig(terrain="patches"), num_envs=2).load_state_dict(old)


def test_a_core_state_saved_under_the_old_name_n_grass_loads():
    core = FireCore(FireConfig(), num_envs=2, seed=1)
    core.reset()
    core.step(np.zeros((2, 1), np.int64))
    state = core.state_dict()
    old = {("n_grass" if k == "n_undamaged" else k): v for k, v in state.items()}
    other = FireCore(FireConfig(), num_envs=2, seed=2)
    other.load_state_dict(old)
    np.testing.assert_array_equal(other.n_undamaged, core.n_undamaged)
    assert other.n_grass is other.n_undamaged  # the old attribute name reads the same array


def test_the_kernels_state_fields_are_the_cores_attributes_by_name():
    from ffire_marl.core import STATE_KEYS
    from ffire_marl.rules import State

    core = FireCore(FireConfig(n_bulldozers=2), num_envs=3, seed=0)
    assert STATE_KEYS == State._fields
    for name, array in zip(State._fields, core._state):
        assert array is getattr(core, name), name


def test_one_move_table_for_the_moves_the_spread_and_the_numpy_callers():
    from ffire_marl.rules import ACTION_DELTAS, NEIGHBOURS, move_target

    assert ACTION_DELTAS.tolist() == [[0, -1], [0, 1], [1, 0], [-1, 0]]  # N, S, E, W
    for d in range(8):
        assert move_target(5, 5, d) == (5 + NEIGHBOURS[d, 0], 5 + NEIGHBOURS[d, 1])


def test_the_mask_forbids_off_grid_fire_water_and_houses_but_not_rock():
    from ffire_marl.config import GRASS_KIND, HOUSE, ROCK, WATER

    grid = np.full((10, 10), GRASS_KIND, np.int8)
    grid[4, 3], grid[6, 3], grid[5, 4] = WATER, HOUSE, ROCK  # N, S and E of (3, 5)
    cfg = FireConfig(n_bulldozers=2, terrain_map=grid.tolist())
    core = FireCore(cfg, num_envs=1, seed=0)
    core.reset(starts=np.array([[[3, 5], [0, 0]]]))
    core.cell[0, 5, 2] = BURNING  # W of (3, 5)
    assert core.action_masks()[0].tolist() == [[0, 0, 1, 0], [0, 1, 1, 0]]
    core.alive[0, 1] = False
    assert core.action_masks()[0, 1].tolist() == [0, 0, 0, 0]


def test_a_boxed_in_bulldozer_may_take_any_move():
    """In the corner (0, 0), east and south burning: no move is safe, so the mask allows
    every move (masked sampling needs one); a dead bulldozer's stays all zeros."""
    core = make_core(starts=((0, 0), (8, 8)), burning=((1, 0), (0, 1)))
    assert core.action_masks()[0].tolist() == [[1, 1, 1, 1], [1, 1, 1, 1]]
    core.cell[0, 0, 1] = GRASS  # east is free again: only east
    assert core.action_masks()[0, 0].tolist() == [0, 0, 1, 0]
    core.cell[0, 0, 1] = BURNING
    core.alive[0, 0] = False
    assert core.action_masks()[0, 0].tolist() == [0, 0, 0, 0]


def test_the_containment_test_for_one_fire_of_several():
    from ffire_marl.rules import fire_enclosed, search_buffers

    cell = np.full((10, 10), GRASS, np.int8)
    cell[1:4, 1:4] = DUG
    cell[2, 2] = BURNING  # fire A at (2, 2), in a dug ring
    cell[7, 7] = BURNING  # fire B at (7, 7), open
    sc = search_buffers(10)
    assert fire_enclosed(cell, sc, 1, 4, 2, 2) and not fire_enclosed(cell, sc, 2, 4, 7, 7)
    # the region reaches its burning cell only along the border row: still open
    cell[:, :] = DUG
    cell[0, :] = GRASS
    cell[1, 5] = BURNT  # the fire's start, burnt out; (9, 0) burns
    cell[0, 9] = BURNING
    assert not fire_enclosed(cell, sc, 3, 4, 5, 1)
    cell[0, 9] = BURNT  # nothing burns in its region any more
    assert fire_enclosed(cell, sc, 4, 4, 5, 1)
    cell[1, 5] = BURNING  # burning, but the diagonal way out needs 8 directions
    cell[0, :] = DUG
    cell[0, 4] = GRASS
    cell[0, 5] = DUG
    assert fire_enclosed(cell, sc, 5, 4, 5, 1) and not fire_enclosed(cell, sc, 6, 8, 5, 1)
