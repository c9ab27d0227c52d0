"""The clockwise scripted agent (docs/baselines.md): quadrant table, danger rule, RNG contract."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from baselines.agents.scripted import (MAX_DRAWS, ClockwiseAgent, ClockwisePolicy, E, N, S, W,
                                allowed_actions, nearest_fire, quadrant)
from ffire_marl.config import FireConfig
from ffire_marl.core import ACTION_DELTAS, BURNING, FireCore

CFG = FireConfig(grid_size=10)
M = CFG.fire_origin[0]  # 5


def table(x: int, y: int, m: int):
    """The table of docs/baselines.md, literally."""
    rows = []
    if x >= m and y > m:
        rows.append((S, W))
    if x > m and y <= m:
        rows.append((S, E))
    if x <= m and y < m:
        rows.append((N, E))
    if x < m and y >= m:
        rows.append((N, W))
    return rows


def reference_action(obs: np.ndarray, u: float, m: int) -> int:
    """The rule of docs/baselines.md literally, given the decision's double ``u`` (its top 12 bits = the draws)."""
    n = obs.shape[-1]
    ys, xs = np.nonzero(obs[0])
    if len(xs) == 0:
        return 0
    x, y = int(xs[0]), int(ys[0])
    (pair,) = table(x, y, m)
    v = int(u * 4096)
    action = None
    for i in range(MAX_DRAWS):
        action = pair[(v >> (MAX_DRAWS - 1 - i)) & 1]
        tx, ty = x + ACTION_DELTAS[action][0], y + ACTION_DELTAS[action][1]
        dangerous = 0 <= tx < n and 0 <= ty < n and obs[1, ty, tx] == 1
        if not dangerous:
            break
    return action


def make_obs(n: int, pos, burning=(), k_planes: int = 3) -> np.ndarray:
    obs = np.zeros((k_planes, n, n), np.int8)
    if pos is not None:
        obs[0, pos[1], pos[0]] = 1
    for x, y in burning:
        obs[1, y, x] = 1
    return obs


# -- the quadrant table -----------------------------------------------------------------
@pytest.mark.parametrize("x,y,pair", [
    # interiors of the four quadrants
    (M + 2, M + 2, (S, W)), (M + 2, M - 2, (S, E)), (M - 2, M - 2, (N, E)), (M - 2, M + 2, (N, W)),
    # the axes through the origin: each belongs to exactly one row
    (M, M + 1, (S, W)), (M, 9, (S, W)),          # x = m, y > m  -> row 1 (x >= m)
    (M + 1, M, (S, E)), (9, M, (S, E)),          # y = m, x > m  -> row 2 (y <= m)
    (M, M - 1, (N, E)), (M, 0, (N, E)),          # x = m, y < m  -> row 3 (x <= m)
    (M - 1, M, (N, W)), (0, M, (N, W)),          # y = m, x < m  -> row 4 (y >= m)
    # the diagonal neighbours and the corners
    (M + 1, M + 1, (S, W)), (M + 1, M - 1, (S, E)), (M - 1, M - 1, (N, E)), (M - 1, M + 1, (N, W)),
    (9, 9, (S, W)), (9, 0, (S, E)), (0, 0, (N, E)), (0, 9, (N, W)),
])
def test_quadrant_table_hand_placed(x, y, pair):
    assert tuple(allowed_actions(x, y, M)) == pair
    assert table(x, y, M) == [pair]


@pytest.mark.parametrize("n", [5, 6, 10, 11, 14])
def test_quadrant_conditions_partition_the_grid(n):
    m = n // 2
    for y in range(n):
        for x in range(n):
            rows = table(x, y, m)
            if (x, y) == (m, m):
                assert rows == []
                continue
            assert len(rows) == 1, (x, y, rows)
            assert tuple(allowed_actions(x, y, m)) == rows[0]
    xs, ys = np.meshgrid(np.arange(n), np.arange(n))
    q = quadrant(xs, ys, m)
    assert q.shape == (n, n) and set(np.unique(q)) <= {0, 1, 2, 3}


def test_no_move_from_a_neighbour_enters_the_origin():
    """Why the origin (outside the table) is unreachable for a living scripted agent."""
    for dx, dy in [(0, 1), (1, 0), (0, -1), (-1, 0)]:
        x, y = M + dx, M + dy
        for a in allowed_actions(x, y, M):
            assert (x + ACTION_DELTAS[a][0], y + ACTION_DELTAS[a][1]) != (M, M)


def test_both_actions_of_the_row_are_used_when_safe():
    agent = ClockwiseAgent(CFG, seed=3)
    obs = make_obs(10, (M + 2, M + 2))
    acts = {agent.act(obs) for _ in range(200)}
    assert acts == {S, W}


# -- the danger rule --------------------------------------------------------------------
def core_with_fire(pos, burning, config=CFG):
    core = FireCore(config, num_envs=1, seed=0)
    core.reset(starts=np.array([[pos]]))
    for x, y in burning:
        core.cell[0, y, x] = BURNING
    return core


def test_danger_avoided_with_fire_next_to_the_bulldozer():
    # agent at (m+1, m+2): row (S, W); the west target (m, m+2) burns
    pos = (M + 1, M + 2)
    core = core_with_fire(pos, [(M, M + 2)])
    obs = core.observe()[0, 0]
    assert obs[1, M + 2, M] == 1
    for seed in range(300):
        u = np.random.default_rng(seed).random()
        a = ClockwiseAgent(CFG, seed).act(obs)
        # S unless all 12 draws came up W (probability 2**-12)
        expected = W if int(u * 4096) == 0b111111111111 else S
        assert a == expected == reference_action(obs, u, M)


def test_danger_rule_from_a_stepped_state():
    """A fire that spread by itself (not written by hand) is avoided too."""
    core = FireCore(CFG, num_envs=1, seed=0)
    core.reset(starts=np.array([[[M - 1, M - 2]]]))
    # S, N, S, ... (19 moves): after 19 steps the bulldozer is back at (m-1, m-1), and
    # (m, m-1), heated by the origin alone, ignites on the 19th step (docs/environment.md)
    for i in range(19):
        core.step(np.array([[S if i % 2 == 0 else N]]))
    assert tuple(core.pos[0, 0]) == (M - 1, M - 1) and core.alive[0, 0]
    obs = core.observe()[0, 0]
    assert obs[1, M - 1, M] == 1  # the E target burns; row (N, E)
    for seed in range(200):
        u = np.random.default_rng(seed).random()
        a = ClockwiseAgent(CFG, seed).act(obs)
        assert a == reference_action(obs, u, M)
        assert a == (E if int(u * 4096) == 4095 else N)


def test_take_the_last_draw_when_both_moves_are_dangerous():
    pos = (M + 1, M + 2)              # row (S, W)
    burning = [(M + 1, M + 3), (M, M + 2)]
    obs = make_obs(10, pos, burning)
    seen = set()
    for seed in range(100):
        u = np.random.default_rng(seed).random()
        last = (S, W)[int(u * 4096) & 1]  # the 12th draw
        a = ClockwiseAgent(CFG, seed).act(obs)
        assert a == last
        seen.add(a)
    assert seen == {S, W}


def test_off_grid_target_is_not_dangerous():
    pos = (M, 9)                     # bottom edge, row (S, W); S leaves the grid
    obs = make_obs(10, pos, [(M - 1, 9)])
    for seed in range(100):
        assert ClockwiseAgent(CFG, seed).act(obs) == S


def test_dead_bulldozer_gets_action_zero():
    obs = make_obs(10, None, [(M, M)])
    assert ClockwiseAgent(CFG, 0).act(obs) == 0
    batched = ClockwisePolicy(CFG, 0)(obs[None, None])
    assert batched.shape == (1, 1) and batched[0, 0] == 0


# -- determinism and batched == single --------------------------------------------------
def test_determinism_under_a_seed():
    obs = make_obs(10, (M + 2, M + 2))
    ag1, ag2, ag3 = ClockwiseAgent(CFG, 7), ClockwiseAgent(CFG, 7), ClockwiseAgent(CFG, 8)
    s1 = [ag1.act(obs) for _ in range(64)]
    s2 = [ag2.act(obs) for _ in range(64)]
    s3 = [ag3.act(obs) for _ in range(64)]
    assert s1 == s2 and s1 != s3
    obsb = np.broadcast_to(obs, (8, 1) + obs.shape)
    p1, p2 = ClockwisePolicy(CFG, 7), ClockwisePolicy(CFG, 7)
    for _ in range(10):
        np.testing.assert_array_equal(p1(obsb), p2(obsb))


def _play(config, core_seed, episodes, act):
    """Actions and returns of ``episodes`` episodes with ``act(obs (1, 1, C, N, N)) -> int``."""
    core = FireCore(config, num_envs=1, seed=core_seed)
    acts, rets = [], []
    for _ in range(episodes):
        core.reset()
        ret = 0.0
        while not core.done[0]:
            a = act(core.observe(), core)
            acts.append(a)
            ret += core.step(np.array([[a]])).rewards[0, 0]
        rets.append(ret)
    return acts, rets


def _batched_act(policy):
    def act(obs, core):
        a = policy(obs, core)
        assert a.shape == (1, 1) and a.dtype == np.int64
        return int(a[0, 0])
    return act


@pytest.mark.parametrize("n", [10, 14])
def test_batched_b1_equals_single(n):
    cfg = FireConfig(grid_size=n)
    agent = ClockwiseAgent(cfg, 5)
    single = _play(cfg, 11, 20, lambda obs, core: agent.act(obs[0, 0]))
    batched = _play(cfg, 11, 20, _batched_act(ClockwisePolicy(cfg, 5)))
    assert single == batched
    assert len(single[0]) > 200


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 6), st.integers(1, 3), st.sampled_from([5, 10, 14]))
def test_batched_matches_reference_rowwise(seed, B, K, n):
    """Every (env, bulldozer) of a batched call follows the rule from its own position,
    with the double it drew (draws in C order over (B, k))."""
    rng = np.random.default_rng(seed)
    m = n // 2
    C = 3 if K == 1 else 4
    obs = np.zeros((B, K, C, n, n), np.int8)
    obs[:, :, 1] = np.broadcast_to(rng.random((B, 1, n, n)) < 0.4, (B, K, n, n))
    for b in range(B):
        for k in range(K):
            if rng.random() < 0.1:
                continue  # dead
            while True:
                x, y = rng.integers(0, n, 2)
                if (x, y) != (m, m):
                    break
            obs[b, k, 0, y, x] = 1
    cfg = FireConfig(grid_size=n, n_bulldozers=K, start_radii=(1,))
    acts = ClockwisePolicy(cfg, seed)(obs)
    u = np.random.default_rng(seed).random((B, K))
    for b in range(B):
        for k in range(K):
            assert acts[b, k] == reference_action(obs[b, k], u[b, k], m), (b, k)
    if B == 1 and K == 1:
        assert ClockwiseAgent(cfg, seed).act(obs[0, 0]) == acts[0, 0]


def test_scripted_agent_never_stands_on_the_origin():
    cfg = FireConfig(grid_size=10)
    core = FireCore(cfg, num_envs=64, seed=0)
    policy = ClockwisePolicy(cfg, 0)
    core.reset()
    while not core.done.all():
        core.step(policy(core.observe(), core))
        on = core.alive[:, 0] & (core.pos[:, 0, 0] == M) & (core.pos[:, 0, 1] == M)
        assert not on.any()


def test_multi_bulldozer_each_follows_its_own_position():
    cfg = FireConfig(grid_size=10, n_bulldozers=2)
    core = FireCore(cfg, num_envs=1, seed=0)
    core.reset(starts=np.array([[[M + 2, M + 2], [M - 2, M - 2]]]))
    for seed in range(20):
        a = ClockwisePolicy(cfg, seed)(core.observe())
        assert a[0, 0] in (S, W) and a[0, 1] in (N, E)


def test_bad_observation_shape_refused():
    with pytest.raises(ValueError):
        ClockwisePolicy(CFG, 0)(np.zeros((1, 3, 10, 10), np.int8))
    with pytest.raises(ValueError):
        ClockwiseAgent(CFG, 0).act(np.zeros((3, 14, 14), np.int8))


# -- fires away from the centre (docs/environment.md, "Ignition") ----------------------
@settings(max_examples=200, deadline=None)
@given(x=st.integers(0, 19), y=st.integers(0, 19), mx=st.integers(2, 17), my=st.integers(2, 17))
def test_the_quadrant_table_moves_with_the_fire(x, y, mx, my):
    assume((x, y) != (mx, my))  # the fire's own cell is in no row (never reached)
    (pair,) = table(x - mx + 10, y - my + 10, 10)  # the same cell around a centred fire
    assert tuple(allowed_actions(x, y, mx, my)) == pair


def test_the_ring_goes_around_the_fire_nearest_to_each_bulldozer():
    origins = np.array([[[3, 3], [15, 15]]])
    x, y = np.array([[4, 14]]), np.array([[5, 12]])
    mx, my = nearest_fire(origins, x, y)
    assert mx.tolist() == [[3, 15]] and my.tolist() == [[3, 15]]


def test_fires_away_from_the_centre_are_contained_when_the_ring_follows_them():
    """20 x 20, the fire anywhere: circling the fire contains it (197 of 200 envs when
    measured); circling the centre, as the paper's agent does, contains fewer than half."""
    cfg = FireConfig(grid_size=20, ignition="random")
    rates = []
    for follow in (True, False):
        core = FireCore(cfg, num_envs=200, seed=0)
        core.reset()
        policy = ClockwisePolicy(cfg, 0)
        while not core.done.all():
            origins = core.origins if follow else None
            core.step(policy(core.observe(), positions=(core.pos, core.alive), origins=origins))
        rates.append(core.contained.mean())
    assert rates[0] >= 0.95 and rates[1] <= 0.7
