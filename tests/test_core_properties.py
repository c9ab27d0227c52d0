"""Properties of the core over random play (hypothesis)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ffire_marl import FireConfig, FireCore
from ffire_marl.config import KINDS
from ffire_marl.core import BLOCKED, BURNING, BURNT, DUG, GRASS

ENTERABLE = np.array([v[2] for v in KINDS.values()])  # by kind: a bulldozer may enter
MOVES = np.array([(0, -1), (0, 1), (1, 0), (-1, 0)])  # N, S, E, W as (dx, dy)


def expected_masks(core: FireCore) -> np.ndarray:
    """docs/environment.md, "Action mask", by hand: alive, and the target cell on the
    grid, enterable and not burning; a living bulldozer with no such move, any."""
    B, K, N = core.num_envs, core.n_bulldozers, core.grid_size
    out = np.zeros((B, K, 4), np.int8)
    for b in range(B):
        for k in range(K):
            for a, (dx, dy) in enumerate(MOVES):
                x, y = core.pos[b, k] + (dx, dy)
                out[b, k, a] = (core.alive[b, k] and 0 <= x < N and 0 <= y < N
                                and ENTERABLE[core.kind[b, y, x]]
                                and core.cell[b, y, x] != BURNING)
            if core.alive[b, k] and not out[b, k].any():
                out[b, k] = 1
    return out


@st.composite
def configs(draw):
    n = draw(st.integers(5, 12))
    max_r = n - 1 - n // 2
    radii = draw(st.sets(st.integers(1, min(3, max_r)), min_size=1))
    k = draw(st.integers(1, 3))
    return FireConfig(
        grid_size=n,
        n_bulldozers=k,
        start_radii=tuple(sorted(radii)),
        reward_mode=draw(st.sampled_from(["priority", "sum"])),
        reward_sharing=draw(st.sampled_from(["team", "individual"])),
        invert_dug_plane=draw(st.booleans()),
        heat_factor=draw(st.sampled_from([0.54, 1.0, 2.0])),
        fuel=draw(st.sampled_from([20.0, 5.0, 3.5])),
        terrain=draw(st.sampled_from(["uniform", "uniform", "village", "river"])),
    )


PROPS = settings(max_examples=25, deadline=None)


@PROPS
@given(cfg=configs(), seed=st.integers(0, 2**31), steps=st.integers(20, 150))
def test_invariants_hold_under_random_play(cfg, seed, steps):
    B = 4
    core = FireCore(cfg, num_envs=B, seed=seed)
    core.reset()
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        cell0, fuel0, contained0 = core.cell.copy(), core.fuel.copy(), core.contained.copy()
        done0, alive0 = core.done.copy(), core.alive.copy()
        res = core.step(rng.integers(0, 4, (B, cfg.n_bulldozers)))
        cell = core.cell
        live = ~done0
        # fire never enters a dug cell; burnt cells never burn again or regrow
        assert not np.any((cell0 == DUG) & (cell != DUG))
        assert not np.any((cell0 == BURNT) & ((cell == BURNING) | (cell == GRASS)))
        # fuel: never negative; only burning cells lose exactly 1 (or hit 0)
        assert (core.fuel >= 0).all()
        burned = (cell0 == BURNING) & live[:, None, None]
        expected = np.where(burned, np.maximum(fuel0 - 1, 0), fuel0)
        np.testing.assert_allclose(core.fuel, expected)
        # counters match the grids
        np.testing.assert_array_equal(core.n_undamaged, (cell == GRASS).sum((1, 2)))
        np.testing.assert_array_equal(core.n_burning[live], (cell == BURNING).sum((1, 2))[live])
        # a living bulldozer never stands in fire: on a dug cell, or rock
        for b in range(B):
            for k in range(cfg.n_bulldozers):
                if core.alive[b, k]:
                    x, y = core.pos[b, k]
                    assert cell[b, y, x] in (DUG, BLOCKED)
        # containment is paid at most once and stays
        assert not np.any(res.newly_contained & contained0)
        assert np.all(core.contained >= contained0)
        # dead bulldozers get no reward; finished envs are frozen
        assert np.all(res.rewards[~alive0 & ~res.died] == 0)
        assert np.all(res.rewards[done0] == 0)
        # observation planes equal the state
        obs = core.observe()
        dug_plane = (cell == DUG) != cfg.invert_dug_plane
        np.testing.assert_array_equal(obs[:, :, 1], np.broadcast_to((cell == BURNING)[:, None], obs[:, :, 1].shape))
        np.testing.assert_array_equal(obs[:, :, 2], np.broadcast_to(dug_plane[:, None], obs[:, :, 2].shape))
        for b in range(B):
            for k in range(cfg.n_bulldozers):
                own = np.zeros((cfg.grid_size, cfg.grid_size), np.int8)
                if core.alive[b, k]:
                    own[core.pos[b, k, 1], core.pos[b, k, 0]] = 1
                np.testing.assert_array_equal(obs[b, k, 0], own)
                if cfg.n_bulldozers > 1:
                    others = np.zeros_like(own)
                    for j in range(cfg.n_bulldozers):
                        if j != k and core.alive[b, j]:
                            others[core.pos[b, j, 1], core.pos[b, j, 0]] = 1
                    np.testing.assert_array_equal(obs[b, k, 3], others)
        # action masks: docs/environment.md, "Action mask"
        masks = core.action_masks()
        assert masks.dtype == np.int8 and masks.shape == (B, cfg.n_bulldozers, 4)
        np.testing.assert_array_equal(masks, expected_masks(core))
        core.reset(core.done)


@PROPS
@given(cfg=configs(), seed=st.integers(0, 2**31))
def test_batch_of_b_equals_b_single_envs(cfg, seed):
    B, T = 5, 120
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 4, (T, B, cfg.n_bulldozers))
    batched = FireCore(cfg, num_envs=B, seed=seed)
    batched.reset()
    singles = [FireCore(cfg, num_envs=1, seed=seed + b) for b in range(B)]
    for s in singles:
        s.reset()
    for t in range(T):
        res = batched.step(actions[t])
        rewards, terms = res.rewards.copy(), res.terminated.copy()
        for b, s in enumerate(singles):
            r1 = s.step(actions[t, b][None])
            assert r1.rewards[0].tolist() == rewards[b].tolist()
            assert r1.terminated[0] == terms[b]
            np.testing.assert_array_equal(s.cell[0], batched.cell[b])
            np.testing.assert_array_equal(s.pos[0], batched.pos[b])
            np.testing.assert_array_equal(s.temperature[0], batched.temperature[b])
            if s.done[0]:
                s.reset()
        batched.reset(batched.done)


@PROPS
@given(seed=st.integers(0, 2**31))
def test_same_seed_same_trajectory(seed):
    cfg = FireConfig()
    runs = []
    for _ in range(2):
        core = FireCore(cfg, num_envs=3, seed=seed)
        core.reset()
        rng = np.random.default_rng(seed)
        trace = []
        for _ in range(200):
            res = core.step(rng.integers(0, 4, (3, 1)))
            trace.append((core.cell.copy(), res.rewards.copy()))
            core.reset(core.done)
        runs.append(trace)
    for (c1, r1), (c2, r2) in zip(*runs):
        np.testing.assert_array_equal(c1, c2)
        np.testing.assert_array_equal(r1, r2)
