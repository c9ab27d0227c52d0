"""The team heuristic (baselines/agents/team.py, docs/baselines.md "The team heuristic"):
its ring, its split of the digging, its safety, determinism and batching, and
``ffire baseline --policy team``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from baselines import cli
from baselines.agents.rollout import run_episodes
from baselines.agents.scripted import run_baseline
from baselines.agents.team import E, N, S, W, TeamPolicy, _ring_cell, _ring_index
from ffire_marl.config import FireConfig
from ffire_marl.core import BURNING, BURNT, DUG, GRASS, FireCore


def play(core: FireCore, policy, limit: int = 1000):
    """Step ``core`` (one env) with ``policy`` until it is done: the actions and the
    bulldozers' positions after each step."""
    actions, positions = [], []
    while not core.done[0] and len(actions) < limit:
        a = policy(core.observe(), core)
        actions.append(a[0].tolist())
        core.step(a)
        positions.append(core.pos[0].tolist())
    return actions, positions


def ring(x0, y0, x1, y1):
    """The cells of the boundary of the rectangle [x0, x1] x [y0, y1]."""
    return {(x, y) for x in range(x0, x1 + 1) for y in range(y0, y1 + 1)
            if x in (x0, x1) or y in (y0, y1)}


def dug_cells(core: FireCore, b: int = 0):
    ys, xs = np.nonzero(core.cell[b] == DUG)
    return set(zip(xs.tolist(), ys.tolist()))


# -- exact small cases -----------------------------------------------------------------
def test_two_neighbours_dig_opposite_ways_and_meet_on_the_far_side_10x10():
    # the fire at (5, 5); its 8-cell ring is numbered clockwise from (4, 4): the
    # bulldozers stand on ring cells 2 and 3, so the six cells left are 3 + 3
    cfg = FireConfig(grid_size=10, n_bulldozers=2)
    core = FireCore(cfg, num_envs=1, seed=0)
    core.reset(starts=np.array([[[6, 4], [6, 5]]]))
    actions, positions = play(core, TeamPolicy(cfg))
    assert actions[:3] == [[W, S], [W, W], [S, W]]  # counter-clockwise / clockwise
    assert positions[:3] == [[[5, 4], [6, 6]], [[4, 4], [5, 6]], [[4, 5], [4, 6]]]
    assert dug_cells(core) == ring(4, 4, 6, 6)  # nothing else was dug, idling included
    assert core.contained[0] and core.alive[0].all()
    assert len(actions) == 20  # the fire's only cell burns out on step 20


def test_one_bulldozer_digs_a_fresh_ring_clockwise():
    cfg = FireConfig(grid_size=10)
    core = FireCore(cfg, num_envs=1, seed=0)
    core.reset(starts=np.array([[[4, 4]]]))  # the ring's first cell, top-left
    actions, _ = play(core, TeamPolicy(cfg))
    assert [a[0] for a in actions[:7]] == [E, E, S, S, W, W, N]
    assert core.contained[0] and dug_cells(core) == ring(4, 4, 6, 6)


def test_four_bulldozers_at_the_corners_close_the_ring_in_one_step():
    cfg = FireConfig(grid_size=10, n_bulldozers=4)
    core = FireCore(cfg, num_envs=1, seed=0)
    core.reset(starts=np.array([[[4, 4], [6, 4], [6, 6], [4, 6]]]))
    a = TeamPolicy(cfg)(core.observe(), core)
    assert a[0].tolist() == [E, S, W, N]  # each one cell clockwise
    core.step(a)
    assert core.contained[0] and core.steps[0] == 1


def test_an_off_centre_fire_on_14x14_is_ringed_where_it_burns():
    cfg = FireConfig(grid_size=14, n_bulldozers=2, ignition="random")
    core = FireCore(cfg, num_envs=1, seed=3)
    core.reset()
    ox, oy = core.origins[0, 0]
    assert (ox, oy) != (7, 7)
    core.seed(3)
    core.reset(starts=np.array([[[ox + 3, oy - 1], [ox + 3, oy]]]))  # 3 cells east
    assert tuple(core.origins[0, 0]) == (ox, oy)  # the same fire
    actions, positions = play(core, TeamPolicy(cfg))
    assert actions[:2] == [[W, W], [W, W]]  # onto ring cells 2 and 3 around (ox, oy)
    assert actions[2] == [W, S]  # then apart: counter-clockwise and clockwise
    assert core.contained[0] and core.alive[0].all()
    assert ring(ox - 1, oy - 1, ox + 1, oy + 1) <= dug_cells(core)
    assert len(dug_cells(core)) == 8 + 2 + 2  # the ring, the start cells, one on each way


def test_a_late_start_takes_the_tightest_ring_that_is_in_time():
    # the bulldozers push against the top border for 45 steps; by then the fire reaches
    # Chebyshev distance 2 and would reach 3 on step 57 and 4 on step 76 (19 per cell):
    # from the corner, the ring of radius 3 cannot be closed in 12 steps, radius 4 can
    cfg = FireConfig(grid_size=14, n_bulldozers=2)
    core = FireCore(cfg, num_envs=1, seed=0)
    core.reset(starts=np.array([[[0, 0], [1, 0]]]))
    for _ in range(45):
        core.step(np.array([[N, N]]))
    assert tuple(core.pos[0].ravel()) == (0, 0, 1, 0)
    play(core, TeamPolicy(cfg))
    assert core.contained[0] and core.alive[0].all()
    assert ring(3, 3, 11, 11) <= dug_cells(core)
    ys, xs = np.nonzero((core.cell[0] == BURNT) | (core.cell[0] == BURNING))
    assert xs.min() > 3 and xs.max() < 11 and ys.min() > 3 and ys.max() < 11


def test_the_ring_is_numbered_clockwise_from_its_top_left_corner():
    for rect in [(4, 4, 6, 6), (0, 2, 5, 9), (3, 0, 13, 1)]:
        cells = ring(*rect)
        L = len(cells)
        order = [_ring_cell(i, rect) for i in range(L)]
        assert set(order) == cells and order[0] == rect[:2] and order[1] == (rect[0] + 1, rect[1])
        for i, (x, y) in enumerate(order):
            assert _ring_index(x, y, rect) == i
            nx, ny = order[(i + 1) % L]
            assert abs(nx - x) + abs(ny - y) == 1


# -- whole episodes --------------------------------------------------------------------
@pytest.mark.parametrize("n, k, extra", [(14, 1, {}), (20, 2, {"ignition": "random"}),
                                         (32, 4, {"ignition": "random", "n_fires": 2}),
                                         (20, 2, {"wind_speed": 0.8, "diagonal_spread": True})])
def test_every_fire_is_contained_without_a_death(n, k, extra):
    cfg = FireConfig(grid_size=n, n_bulldozers=k, **extra)
    log = run_episodes(TeamPolicy(cfg), cfg, 64, num_envs=64, seed=0)
    assert log.contained.all() and not log.died.any()


def test_the_team_beats_two_clockwise_agents_on_14x14():
    cfg = FireConfig(grid_size=14, n_bulldozers=2)
    team = run_baseline(cfg, 256, seed=0, policy=TeamPolicy(cfg))
    clockwise = run_baseline(cfg, 256, seed=0)
    assert team.summary()["mean_return"] > clockwise.summary()["mean_return"] + 500


def test_outcomes_agree_with_the_return():
    """k = 1, contained, no death: return = 1000 + 1000 p - (length - 2)."""
    cfg = FireConfig(grid_size=10)
    log = run_episodes(TeamPolicy(cfg), cfg, 50, num_envs=16, seed=0)
    np.testing.assert_allclose(log.returns, 1000 + 1000 * log.undamaged_fraction - (log.lengths - 2))
    assert np.all((log.contained_step >= 1) & (log.contained_step <= log.lengths))
    o = log.outcomes()
    assert o["mean_steps_to_containment"] == pytest.approx(log.contained_step.mean())
    assert o["forest_saved"] == pytest.approx(log.undamaged_fraction.mean())


# -- random states: safety, range, determinism, batching ----------------------------------
def random_core(seed: int, B: int, k: int, n: int, fires: int) -> FireCore:
    """A core in a random state: cells burning, burnt, dug or grass anywhere, bulldozers
    on cells that do not burn (some dead), any step count."""
    rng = np.random.default_rng(seed)
    cfg = FireConfig(grid_size=n, n_bulldozers=k, ignition="random", n_fires=fires)
    core = FireCore(cfg, num_envs=B, seed=seed)
    core.reset()
    codes = rng.choice([GRASS, BURNING, BURNT, DUG], size=(B, n, n), p=[0.6, 0.15, 0.1, 0.15])
    core.cell[:] = np.where(core.cell == BURNING, BURNING, codes)
    for b in range(B):
        for j in range(k):
            x, y = core.pos[b, j]
            core.cell[b, y, x] = DUG  # a bulldozer's cell never burns
            core.alive[b, j] = rng.random() > 0.1
    core.steps[:] = rng.integers(0, 200, B)
    return core


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 5), st.integers(1, 4), st.sampled_from([10, 14, 20]),
       st.integers(1, 2))
def test_random_states(seed, B, k, n, fires):
    core = random_core(seed, B, k, n, fires)
    policy = TeamPolicy(core.config)
    a = policy(core.observe(), core)
    assert a.shape == (B, k) and a.dtype == np.int64 and a.min() >= 0 and a.max() <= 3
    # never into fire while a safe move exists
    mask = core.action_masks()
    has_safe = mask.any(axis=2) & core.alive
    chosen = np.take_along_axis(mask, a[..., None], axis=2)[..., 0]
    assert np.all(chosen[has_safe] == 1)
    # the same state, the same actions, from this policy and from a fresh one
    np.testing.assert_array_equal(policy(core.observe(), core), a)
    np.testing.assert_array_equal(TeamPolicy(core.config)(core.observe(), core), a)
    # the batch equals B single environments
    state = core.state_dict()
    for b in range(B):
        single = FireCore(core.config, num_envs=1)
        single.load_state_dict({key: v[b:b + 1] for key, v in state.items()})
        np.testing.assert_array_equal(policy(single.observe(), single), a[b:b + 1])


def test_batched_episodes_equal_single_ones():
    cfg = FireConfig(grid_size=14, n_bulldozers=2, ignition="random")
    batched = run_episodes(TeamPolicy(cfg), cfg, 8, num_envs=8, seed=5)
    for b in range(8):
        single = run_episodes(TeamPolicy(cfg), cfg, 1, num_envs=1, seed=5 + b)
        i = int(np.flatnonzero(batched.returns == single.returns[0])[0])
        assert batched.lengths[i] == single.lengths[0]


def test_the_policy_needs_the_core():
    cfg = FireConfig(grid_size=10)
    core = FireCore(cfg, num_envs=1, seed=0)
    core.reset()
    with pytest.raises(ValueError, match="core"):
        TeamPolicy(cfg)(core.observe())
    with pytest.raises(ValueError, match="obs"):
        TeamPolicy(FireConfig(grid_size=14))(core.observe(), core)


# -- the command line ------------------------------------------------------------------
def test_cli_team_json(capsys):
    assert cli.main(["baseline", "--policy", "team", "--n-bulldozers", "2", "--grid-size", "14",
                     "--episodes", "20", "--num-envs", "20", "--no-progress", "--json",
                     "--extra-stats"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["policy"] == "team" and out["config"]["n_bulldozers"] == 2
    assert out["containment_rate"] == 1.0 and out["death_rate"] == 0.0
    assert 0 < out["mean_steps_to_containment"] < 19 and out["forest_saved"] > 0.9


def test_cli_default_output_has_no_new_keys(capsys):
    assert cli.main(["baseline", "--episodes", "3", "--num-envs", "3", "--no-progress",
                     "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert not {"policy", "mean_steps_to_containment", "forest_saved"} & set(out)


def test_cli_team_text(capsys):
    assert cli.main(["baseline", "--policy", "team", "--episodes", "5", "--num-envs", "5",
                     "--no-progress", "--extra-stats"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("team heuristic, 10x10, 1 bulldozer(s), 5 episodes")
    assert "contained after" in text and "forest saved" in text


@pytest.mark.parametrize("argv, message", [
    (["--policy", "foo"], "invalid choice: 'foo'"),
    (["--policy", "team", "--n-bulldozers", "0"], "--n-bulldozers: must be an integer >= 1, got 0"),
])
def test_cli_bad_input_is_an_argparse_error(argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["baseline", "--episodes", "2", *argv])
    assert e.value.code == 2
    assert message in capsys.readouterr().err


def test_a_bulldozer_targets_the_nearest_fire_that_is_not_enclosed():
    from baselines.agents.team import _targets

    cell = np.full((10, 10), GRASS, np.int8)
    cell[1:4, 1:4] = DUG
    cell[2, 2] = BURNING  # fire 0 at (2, 2), enclosed by a dug ring
    cell[7, 7] = BURNING  # fire 1 at (7, 7), open
    origins = np.array([[2, 2], [7, 7]])
    pos, alive = np.array([[4, 4], [9, 9]]), np.array([True, False])
    assert _targets(cell, pos, alive, origins, False).tolist() == [1, -1]
    cell[3, 2] = GRASS  # a gap in the ring: fire 0 is open again, and nearer
    assert _targets(cell, pos, alive, origins, False).tolist() == [0, -1]
