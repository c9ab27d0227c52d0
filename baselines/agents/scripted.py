"""The clockwise scripted agent (the paper's Fig. 3 and Algorithm 1; ``docs/baselines.md``).

With (x, y) the bulldozer (x = column, y = row, y grows downward) and (m, m) the fire
origin (the cell the fire started in nearest to the bulldozer, or the centre,
``config.fire_origin``, without a core), the two allowed actions are

======================  =======
quadrant condition      actions
======================  =======
x >= m and y >  m       S, W
x >  m and y <= m       S, E
x <= m and y <  m       N, E
x <  m and y >= m       N, W
======================  =======

The four conditions partition every cell except the origin itself. The origin is
unreachable for a living scripted bulldozer: it never starts there, and none of the
origin's four neighbours has the move that enters it among its two actions. Should a
hand-made observation put the bulldozer there anyway, it is treated as the first row
(S, W).

One decision: pick one of the two actions uniformly; if its target cell is inside the
grid and burning ("dangerous"), draw again from the same two, at most 12 draws in all,
and take the last draw anyway. Draws are independent, so a move is dangerous-but-taken
only when both are dangerous, or when the one dangerous move came up 12 times running.

The agent acts from its position and plane 1 of the observation (burning cells), plus
the fire origin from the config. Its position is the simulator's when the policy is
given the core (the authors' agent read it from the simulator too, which matters only
when ``hide_after_offgrid_move`` hides it from the observation), else plane 0. A dead
bulldozer gets action 0 (N); the simulator ignores it.

Randomness: every decision consumes exactly one double from a
``numpy.random.Generator`` (seeded with ``seed``), whose top 12 bits are the 12 coin
flips (bit i = draw i + 1; 0 = the first action of the row, 1 = the second). A decision
is made — and a double consumed — for every bulldozer slot on every call, alive or not.
:class:`ClockwisePolicy` is the rule, batched: it draws an array of shape (B, k) per
call in C order, env by env, bulldozer by bulldozer. For k > 1 each bulldozer follows
the rule from its own position (the others are ignored; the rule only looks at planes
0 and 1). :class:`ClockwiseAgent` is the same policy for one bulldozer's observation.
:func:`run_baseline` is the baseline: the policy run over whole episodes.
"""

from __future__ import annotations

import numpy as np

from baselines.agents.rollout import EpisodeLog, Policy, run_episodes
from ffire_marl.config import FireConfig
from ffire_marl.core import ACTION_DELTAS, EAST, NORTH, PLANE_BURNING, PLANE_SELF, SOUTH, WEST

N, S, E, W = NORTH, SOUTH, EAST, WEST  # the simulator's actions, short for the table below
MAX_DRAWS = 12

# quadrant index -> the two allowed actions, in the table's order
QUADRANT_ACTIONS = np.array([(S, W), (S, E), (N, E), (N, W)], dtype=np.int64)


def quadrant(x, y, m, my=None):
    """Row of the quadrant table for position(s) (x, y) around origin (m, my), by
    default (m, m).

    Works on scalars and arrays; 0: x>=m, y>my; 1: x>m, y<=my; 2: x<=m, y<my;
    3: x<m, y>=my. The origin itself maps to 0 (unreachable, see the module doc).
    """
    x, y = np.asarray(x), np.asarray(y)
    mx, my = m, m if my is None else my
    q = np.zeros(np.broadcast(x, y, mx, my).shape, dtype=np.int64)
    q = np.where((x > mx) & (y <= my), 1, q)
    q = np.where((x <= mx) & (y < my), 2, q)
    q = np.where((x < mx) & (y >= my), 3, q)
    return q


def nearest_fire(origins: np.ndarray, x: np.ndarray, y: np.ndarray):
    """(mx, my) of the fire start nearest (Euclidean; the first on ties) to each
    bulldozer: ``origins`` (B, fires, 2), ``x``, ``y`` (B, k)."""
    dx = x[:, :, None] - origins[:, None, :, 0]
    dy = y[:, :, None] - origins[:, None, :, 1]
    i = np.argmin(dx * dx + dy * dy, axis=2)[..., None]
    return (np.take_along_axis(origins[:, None, :, 0], i, axis=2)[..., 0],
            np.take_along_axis(origins[:, None, :, 1], i, axis=2)[..., 0])


def allowed_actions(x, y, m, my=None) -> np.ndarray:
    """The two allowed actions for position(s) (x, y): shape (..., 2)."""
    return QUADRANT_ACTIONS[quadrant(x, y, m, my)]


def _bits(u: np.ndarray) -> np.ndarray:
    """Doubles in [0, 1) -> their top 12 bits as (..., 12) coin flips (0/1)."""
    v = (np.asarray(u) * (1 << MAX_DRAWS)).astype(np.int64)  # uniform on 0..4095
    shifts = np.arange(MAX_DRAWS - 1, -1, -1, dtype=np.int64)
    return (v[..., None] >> shifts) & 1


def _choose(pair: np.ndarray, danger: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Vectorised draw: pair (..., 2) actions, danger (..., 2) bool, u (...) doubles.

    Returns the first of the 12 drawn actions that is not dangerous, or the 12th.
    """
    bits = _bits(u)                                            # (..., 12)
    safe = ~np.take_along_axis(danger, bits, axis=-1)          # (..., 12)
    first = np.where(safe.any(axis=-1), safe.argmax(axis=-1), MAX_DRAWS - 1)
    pick = np.take_along_axis(bits, first[..., None], axis=-1)[..., 0]
    return np.take_along_axis(pair, pick[..., None], axis=-1)[..., 0]


class ClockwisePolicy:
    """Batched clockwise agent: ``policy(obs (B, k, C, N, N)) -> (B, k) int64``.

    ``__call__(obs, core=None)`` matches the runner's ``policy(obs, core)`` contract;
    the rule reads only the global planes and the fire origin. With
    ``observation_view="egocentric"`` it reads the core's global planes
    (``core.observe_global()``), or ``obs`` must be those.
    """

    def __init__(self, config: FireConfig, seed: int | None = 0):
        self.config = config
        self.grid_size = config.grid_size
        self.origin = config.fire_origin
        self.rng = np.random.default_rng(seed)

    def __call__(self, obs: np.ndarray, core=None, positions=None, origins=None) -> np.ndarray:
        """Actions (B, k) for ``obs``. The bulldozers' positions are ``positions`` =
        (pos (B, k, 2), alive (B, k)), else the core's, else plane 0 of ``obs``; the fire
        starts are ``origins`` (B, fires, 2), else the core's, else the centre."""
        if self.config.observation_view != "global" and core is not None:
            obs = core.observe_global()
        obs = np.asarray(obs)
        if obs.ndim != 5:
            raise ValueError(f"obs: expected shape (B, k, C, N, N), got {obs.shape}")
        if self.config.observation_view != "global" and \
                obs.shape[2] != len(self.config.global_plane_names):
            raise ValueError(f"obs: the clockwise agent reads the global planes, "
                             f"{len(self.config.global_plane_names)} of N x N, not an "
                             f"egocentric view; call it as policy(obs, core)")
        Bn, K, _, n, n2 = obs.shape
        if n != self.grid_size or n2 != self.grid_size:
            raise ValueError(f"obs: expected a {self.grid_size}x{self.grid_size} grid, got {n}x{n2}")
        u = self.rng.random((Bn, K))  # one double per decision, see the module doc
        if positions is None and core is not None:
            positions = (core.pos, core.alive)
        if positions is None:
            me = obs[:, :, PLANE_SELF].reshape(Bn, K, n * n)
            alive = me.any(axis=-1)
            y, x = np.divmod(me.argmax(axis=-1), n)
        else:
            pos, alive = positions
            x, y = pos[..., 0], pos[..., 1]
        if origins is None and core is not None:
            origins = core.origins
        if origins is not None:  # the fire start nearest to each bulldozer
            mx, my = nearest_fire(origins, x, y)
        else:
            mx, my = self.origin
        pair = allowed_actions(x, y, mx, my)                   # (B, k, 2)
        tx = x[..., None] + ACTION_DELTAS[pair, 0]
        ty = y[..., None] + ACTION_DELTAS[pair, 1]
        inside = (tx >= 0) & (tx < n) & (ty >= 0) & (ty < n)
        burning = obs[:, :, PLANE_BURNING].reshape(Bn, K, n * n)
        cell = np.where(inside, np.clip(ty, 0, n - 1) * n + np.clip(tx, 0, n - 1), 0)
        danger = inside & (np.take_along_axis(burning, cell, axis=-1) != 0)
        act = _choose(pair, danger, u)
        return np.where(alive, act, 0).astype(np.int64)


class ClockwiseAgent:
    """The clockwise policy for one bulldozer: ``act(obs (C, N, N)) -> int``.

    Each ``act`` is one :class:`ClockwisePolicy` call with B = 1, k = 1 (one double of
    the stream).
    """

    def __init__(self, config: FireConfig, seed: int | None = 0):
        self.policy = ClockwisePolicy(config, seed)

    def act(self, obs: np.ndarray, origins=None) -> int:
        """The action for ``obs``; ``origins`` (fires, 2) are the cells (x, y) the fires
        started in (``env.core.origins[0]``), the centre when not given."""
        obs = np.asarray(obs)
        n = self.policy.grid_size
        if obs.ndim != 3 or obs.shape[1:] != (n, n):
            raise ValueError(f"obs: expected shape (C, {n}, {n}), got {obs.shape}")
        if origins is not None:
            origins = np.asarray(origins, dtype=np.int64)
            if origins.ndim != 2 or origins.shape[1] != 2:
                raise ValueError(f"origins: expected shape (fires, 2), got {origins.shape}")
            origins = origins[None]
        return int(self.policy(obs[None, None], origins=origins)[0, 0])


def run_baseline(config: FireConfig, episodes: int, *, seed: int = 0, num_envs: int = 256,
                 progress: bool = False, policy: Policy | None = None) -> EpisodeLog:
    """``episodes`` whole episodes of ``policy`` (default: the clockwise policy seeded
    ``seed``) under ``config``: env b of the batch is seeded ``seed + b``."""
    if policy is None:
        policy = ClockwisePolicy(config, seed)
    return run_episodes(policy, config, episodes, num_envs=num_envs, seed=seed,
                        progress=progress, desc="baseline")
