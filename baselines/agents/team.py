"""The team heuristic: k bulldozers share the digging of one ring around the fire.

The rule (``docs/baselines.md``, "The team heuristic") is deterministic: the actions are
a function of the simulator's state alone (no random numbers, no memory of earlier
steps). With (x, y) = (column, row), y growing downward, and moves N, S, E, W:

1. **Done.** Once the fire is contained, or has reached the border (it can never be
   contained then), every bulldozer idles (step 6).
2. **Target.** Each living bulldozer targets the fire start (``core.origins``) nearest
   to it (Euclidean, the first on ties) among the fires not yet enclosed (no path of
   cells neither dug nor non-burnable leads from the start to the border through a
   region that still burns); with one fire, that fire. Bulldozers with the same target
   are a team.
3. **Rings.** The ring of radius r >= 1 around the start (ox, oy) is the boundary of
   the rectangle [ox - r, ox + r] x [oy - r, oy + r], each side clipped to the grid:
   L = 2 (w + h) cells for sides of w + 1 and h + 1 cells, numbered clockwise (as drawn,
   y down) from the top-left corner: east along the top, south, west along the bottom,
   north. It is usable if none of its cells burns, has burnt or cannot be entered; a
   cell is still to dig unless it is dug or non-burnable (rock). A connected fire that
   started inside cannot be outside a usable ring, so closing the ring encloses it.
4. **Plan on a ring.** A bulldozer off the ring walks to its nearest ring cell in d
   steps, its *delay* (from inside straight out through the nearest side, ties in the
   order W, E, N, S; from outside to the clamped cell, along x first, then y). From
   that cell it digs a cells counter-clockwise and b clockwise, the nearer end first:
   d + a + b + min(a, b) steps. The plan has the smallest makespan T (the largest of
   these) with which every cell still to dig is dug, the arcs in the team's order
   around the ring (by the cell each joins at, then bulldozer index). T is found by
   bisection; T is feasible when a greedy pass leaves nothing to dig. The pass starts
   at the *anchor* (the first in that order with the smallest delay), which reaches a0
   cells back, a0 tried from 0 upward over the cells to dig between the team's last
   bulldozer and it; every next bulldozer clockwise reaches back to the first cell
   still left (a = 0 if that lies ahead of it) and forward b = T - d - 2a if that is
   >= a, else (T - d - a) // 2 (the longest its budget allows); one with T - d - a < 0
   takes no part. The plan is the first feasible pass at the smallest T, each b cut
   back to the farthest cell to dig within it that no bulldozer before it reaches.
5. **Radius.** The fire needs at least t = ceil(theta / h) steps to cross a cell:
   theta the lowest ignition threshold on this map, h the most heat a cell can get in
   a step from the cells one ring nearer the fire, wind and diagonal spread included
   (t = 19 on the paper's grass). A fire started on step 0 cannot burn a cell at
   Chebyshev distance rho from its start before step t * rho, so a ring whose nearest
   side is rho from the start is *in time* if T < t * rho - steps (``core.steps``, the
   steps done). The team takes the smallest usable r (from 1) that is in time, else
   the usable one with the largest t * rho - steps - T (the smallest r on ties); with
   no usable ring it idles.
6. **Moves.** A bulldozer with a delay steps toward the ring; one with an arc steps
   along the ring toward the nearer end of its arc (clockwise on ties and when only
   that side is left); one without a part idles: the first of N, S, E, W onto a cell
   that costs no forest (dug, burnt or rock), else the first safe move, else N. A safe
   move is one the action mask allows (``docs/environment.md``, "Action mask"); a
   planned move that is not safe is replaced by the idle move. Dead bulldozers get N.

Following a plan, the next step's smallest makespan is one less, and so is the time
left, so a team keeps its ring and its plan step after step. At k = 1 the rule walks to
the tightest ring that is in time and digs it in one sweep (on the paper's grass field
the 8 cells around the fire's start, clockwise), then idles on dug cells.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ffire_marl.config import FireConfig
from ffire_marl.core import BLOCKED, BURNING, BURNT, DUG, FireCore, wind_factors
from ffire_marl.rules import (EAST, NORTH, SOUTH, TRAVERSABLE, WEST, fire_enclosed,
                              move_allowed, move_target, search_buffers)

N, S, E, W = NORTH, SOUTH, EAST, WEST  # the simulator's actions
JIT = dict(cache=True)  # compiled once, then loaded from numba's cache


# -- moves (where a move leads and which are safe: the simulator's own, ffire_marl.rules) --
@numba.njit(**JIT)
def _idle_move(cell, kind, traversable, x, y):
    """The first of N, S, E, W onto a safe cell that costs no forest (dug, burnt or rock:
    dug and rock cells never burn), else the first safe move, else N."""
    first_safe = -1
    for a in range(4):
        tx, ty = move_target(x, y, a)
        if not move_allowed(cell, kind, traversable, tx, ty):
            continue
        c = cell[ty, tx]
        if c == DUG or c == BURNT or c == BLOCKED:
            return a
        if first_safe < 0:
            first_safe = a
    return max(first_safe, 0)


@numba.njit(**JIT)
def _step_toward(x, y, tx, ty):
    """The move from (x, y) to the orthogonal neighbour (tx, ty)."""
    if tx > x:
        return E
    if tx < x:
        return W
    return S if ty > y else N


# -- ring geometry (rect = x0, y0, x1, y1) ----------------------------------------------
@numba.njit(**JIT)
def _rectangle(ox, oy, r, n):
    """The ring of radius r around (ox, oy): its rectangle, clipped to the n x n grid."""
    return max(ox - r, 0), max(oy - r, 0), min(ox + r, n - 1), min(oy + r, n - 1)


@numba.njit(**JIT)
def _ring_length(rect):
    """L, the number of cells on the boundary of ``rect``."""
    return 2 * ((rect[2] - rect[0]) + (rect[3] - rect[1]))


@numba.njit(**JIT)
def _ring_cell(i, rect):
    """(x, y) of ring cell i: clockwise from the top-left corner."""
    x0, y0, x1, y1 = rect
    w, h = x1 - x0, y1 - y0
    if i < w:
        return x0 + i, y0
    if i < w + h:
        return x1, y0 + i - w
    if i < 2 * w + h:
        return x1 - (i - w - h), y1
    return x0, y1 - (i - 2 * w - h)


@numba.njit(**JIT)
def _ring_index(x, y, rect):
    """The index of the ring cell (x, y)."""
    x0, y0, x1, y1 = rect
    w, h = x1 - x0, y1 - y0
    if y == y0 and x < x1:
        return x - x0
    if x == x1 and y < y1:
        return w + y - y0
    if y == y1 and x > x0:
        return w + h + x1 - x
    return 2 * w + h + y1 - y


@numba.njit(**JIT)
def _approach(x, y, rect):
    """(ring index of the nearest ring cell, steps to it, first move there or -1)."""
    x0, y0, x1, y1 = rect
    if x0 < x < x1 and y0 < y < y1:  # inside: straight out through the nearest side
        px, py, d, a = x0, y, x - x0, W
        if x1 - x < d:
            px, py, d, a = x1, y, x1 - x, E
        if y - y0 < d:
            px, py, d, a = x, y0, y - y0, N
        if y1 - y < d:
            px, py, d, a = x, y1, y1 - y, S
        return _ring_index(px, py, rect), d, a
    px, py = min(max(x, x0), x1), min(max(y, y0), y1)  # outside or on it: the clamp
    a = -1
    if px != x:
        a = E if px > x else W
    elif py != y:
        a = S if py > y else N
    return _ring_index(px, py, rect), abs(px - x) + abs(py - y), a


@numba.njit(**JIT)
def _read_ring(cell, kind, traversable, rect, undug):
    """Fill ``undug``: whether each ring cell is still to be dug. False when the ring is
    not usable: one of its cells burns, has burnt or cannot be entered."""
    for i in range(_ring_length(rect)):
        x, y = _ring_cell(i, rect)
        c = cell[y, x]
        if c == BURNING or c == BURNT or not traversable[kind[y, x]]:
            return False
        undug[i] = c != DUG and c != BLOCKED
    return True


# -- the plan: arcs of one ring -----------------------------------------------------------
@numba.njit(**JIT)
def _lookups(undug, start, L, nxt, prv):
    """Ring positions t relative to ring index ``start``, t in -L..2L+1 (stored at t + L):
    ``nxt`` the first undug position >= t (2L + 2 if none), ``prv`` the last <= t
    (-L - 1 if none)."""
    size = 3 * L + 2
    last = -L - 1
    for k in range(size):
        if undug[(start + k - L) % L]:
            last = k - L
        prv[k] = last
    first = 2 * L + 2
    for k in range(size - 1, -1, -1):
        if undug[(start + k - L) % L]:
            first = k - L
        nxt[k] = first


@numba.njit(**JIT)
def _cover(T, a0, q, d, L, nxt, prv, reach_a, reach_b):
    """One greedy pass for makespan T with the anchor (q[0] = 0) reaching a0 cells back:
    whether every ring cell gets dug. Fills each bulldozer's counter-clockwise and
    clockwise reach (-1: it takes no part)."""
    end = L - a0  # relative positions -a0 .. end - 1 are the ring, once
    covered = -a0 - 1
    reach_a[:] = -1
    reach_b[:] = -1
    for j in range(len(q)):
        t = nxt[covered + 1 + L]
        if t >= end:
            return True
        a = a0 if j == 0 else max(0, q[j] - t)
        budget = T - d[j] - a
        if budget < 0:
            if j == 0:
                return False
            continue
        b = budget - a if budget - a >= a else budget // 2  # the longest clockwise reach
        last = prv[min(q[j] + b, end - 1) + L]
        reach_a[j] = a
        reach_b[j] = last - q[j] if last > max(covered, q[j]) else 0
        covered = min(max(covered, q[j] + b, q[j]), end)
    return nxt[covered + 1 + L] >= end


@numba.njit(**JIT)
def _first_cut(T, q, d, L, nxt, prv, undug_before, reach_a, reach_b):
    """The smallest anchor reach a0 with which a pass for T succeeds, or -1. The anchor
    reaches back only as far as the undug cells since the last bulldozer."""
    if _cover(T, 0, q, d, L, nxt, prv, reach_a, reach_b):
        return 0
    for a0 in range(1, L - q[len(q) - 1] + 1):
        if undug_before[a0] and _cover(T, a0, q, d, L, nxt, prv, reach_a, reach_b):
            return a0
    return -1


@numba.njit(**JIT)
def _makespan(q, d, L, nxt, prv, reach_a, reach_b):
    """The smallest makespan of a plan (bisection), its reaches left in reach_a/b."""
    undug_before = np.zeros(L + 1, np.bool_)
    for a0 in range(1, L + 1):
        undug_before[a0] = nxt[-a0 + L] == -a0
    lo, hi = 0, d.max() + 2 * L
    while lo < hi:
        mid = (lo + hi) // 2
        if _first_cut(mid, q, d, L, nxt, prv, undug_before, reach_a, reach_b) >= 0:
            hi = mid
        else:
            lo = mid + 1
    _first_cut(lo, q, d, L, nxt, prv, undug_before, reach_a, reach_b)
    return lo


@numba.njit(**JIT)
def _after(s, members, i, j):
    """Whether team member i comes after j around the ring (ring index, then index)."""
    return s[i] > s[j] or (s[i] == s[j] and members[i] > members[j])


@numba.njit(**JIT)
def _team_order(s, d, members):
    """The team in its order around the ring (ring index, then bulldozer index), turned
    to start at the anchor: the first with the smallest delay."""
    m = len(members)
    order = np.arange(m)
    for i in range(1, m):  # insertion sort: teams are small
        j = i
        while j > 0 and _after(s, members, order[j - 1], order[j]):
            order[j - 1], order[j] = order[j], order[j - 1]
            j -= 1
    anchor = 0
    for i in range(m):
        if d[order[i]] < d[order[anchor]]:
            anchor = i
    return np.roll(order, -anchor), anchor


@numba.njit(**JIT)
def _plan_ring(cell, kind, traversable, pos, members, rect, moves):
    """The smallest makespan on ring ``rect`` (-1 if the ring is not usable) and each
    member's first move in ``moves`` (-1: no part, idle)."""
    L = _ring_length(rect)
    undug = np.zeros(L, np.bool_)
    if not _read_ring(cell, kind, traversable, rect, undug):
        return -1
    m = len(members)
    s, d, first = np.zeros(m, np.int64), np.zeros(m, np.int64), np.zeros(m, np.int64)
    for j in range(m):
        s[j], d[j], first[j] = _approach(pos[members[j], 0], pos[members[j], 1], rect)
    order, anchor = _team_order(s, d, members)
    q = np.zeros(m, np.int64)
    for i in range(m):
        q[i] = (s[order[i]] - s[order[0]]) % L
        if q[i] == 0 and i > 0 and i >= m - anchor:  # sorted before the anchor: at the end
            q[i] = L
    nxt, prv = np.zeros(3 * L + 2, np.int64), np.zeros(3 * L + 2, np.int64)
    _lookups(undug, s[order[0]], L, nxt, prv)
    reach_a, reach_b = np.zeros(m, np.int64), np.zeros(m, np.int64)
    T = _makespan(q, d[order], L, nxt, prv, reach_a, reach_b)
    for i in range(m):
        j = order[i]
        moves[j] = _arc_move(pos[members[j]], s[j], d[j], first[j], reach_a[i], reach_b[i],
                             rect, L)
    return T


@numba.njit(**JIT)
def _arc_move(p, s, d, first, a, b, rect, L):
    """A member's first move: toward the ring, or along it toward the nearer end of its
    arc (clockwise on ties); -1 without a part."""
    if a < 0 or (d == 0 and a == 0 and b == 0):
        return -1
    if d > 0:
        return first
    step = 1 if (a == 0 or (0 < b <= a)) else -1
    tx, ty = _ring_cell((s + step) % L, rect)
    return _step_toward(p[0], p[1], tx, ty)


# -- the team's ring and moves -------------------------------------------------------------
@numba.njit(**JIT)
def _team_moves(cell, kind, traversable, pos, members, ox, oy, steps, cross, moves):
    """The planned first moves of the team around the fire started at (ox, oy): on the
    smallest usable ring that is in time, else the usable one least late."""
    n = cell.shape[0]
    best_r, best_slack = -1, -(1 << 60)
    for r in range(1, max(ox, oy, n - 1 - ox, n - 1 - oy) + 1):
        rect = _rectangle(ox, oy, r, n)
        T = _plan_ring(cell, kind, traversable, pos, members, rect, moves)
        if T < 0:
            continue
        rho = min(ox - rect[0], rect[2] - ox, oy - rect[1], rect[3] - oy)
        slack = cross * rho - steps - T
        if slack > 0:
            return
        if slack > best_slack:
            best_r, best_slack = r, slack
    moves[:] = -1
    if best_r > 0:
        _plan_ring(cell, kind, traversable, pos, members, _rectangle(ox, oy, best_r, n), moves)


@numba.njit(**JIT)
def _targets(cell, pos, alive, origins, diagonal):
    """Each living bulldozer's fire (index into ``origins``): the nearest not yet
    enclosed (the simulator's containment test for that fire alone), the first on ties;
    -1 for the dead, or when every fire is enclosed."""
    F, K = origins.shape[0], pos.shape[0]
    open_fire = np.ones(F, np.bool_)
    if F > 1:  # with one fire, the caller's "not contained" says it already
        search, n_dirs = search_buffers(cell.shape[0]), 8 if diagonal else 4
        for f in range(F):
            open_fire[f] = not fire_enclosed(cell, search, f + 1, n_dirs,
                                             origins[f, 0], origins[f, 1])
    target = np.full(K, -1, np.int64)
    for k in range(K):
        best = -1
        for f in range(F):
            if alive[k] and open_fire[f]:
                dx, dy = pos[k, 0] - origins[f, 0], pos[k, 1] - origins[f, 1]
                dist = dx * dx + dy * dy
                if best < 0 or dist < best:
                    best, target[k] = dist, f
    return target


@numba.njit(**JIT)
def _crossing_steps(kind, threshold_of, heat_of, spread):
    """t: the fewest steps the fire may need to cross one cell of this map."""
    present = np.zeros(len(heat_of), np.bool_)
    for v in kind.ravel():
        present[v] = True
    low, high = np.inf, 0.0
    for v in range(len(heat_of)):
        if present[v] and heat_of[v] > 0:
            low, high = min(low, threshold_of[v]), max(high, heat_of[v])
    if high == 0.0:
        return 1 << 30
    return max(1, int(math.ceil(low / (high * spread))))


@numba.njit(**JIT)
def _env_actions(cell, kind, pos, alive, origins, steps, settled, rules, out):
    """One environment's actions (``rules``: see :func:`_team_actions`)."""
    traversable, threshold_of, heat_of, spread, diagonal = rules
    for k in range(pos.shape[0]):
        out[k] = _idle_move(cell, kind, traversable, pos[k, 0], pos[k, 1]) if alive[k] else N
    if settled:
        return
    target = _targets(cell, pos, alive, origins, diagonal)
    cross = _crossing_steps(kind, threshold_of, heat_of, spread)
    for f in range(origins.shape[0]):
        members = np.flatnonzero(target == f)
        if len(members) == 0:
            continue
        moves = np.full(len(members), -1, np.int64)
        _team_moves(cell, kind, traversable, pos, members, origins[f, 0], origins[f, 1],
                    steps, cross, moves)
        for j in range(len(members)):
            k = members[j]
            if moves[j] < 0:
                continue
            tx, ty = move_target(pos[k, 0], pos[k, 1], moves[j])
            if move_allowed(cell, kind, traversable, tx, ty):
                out[k] = moves[j]


@numba.njit(**JIT)
def _team_actions(cell, kind, pos, alive, origins, steps, settled, rules, out):
    """Every environment's actions into ``out`` (B, k); ``rules`` = (traversable by kind,
    ignition threshold by kind, heat by kind, the largest heat multiplier a cell gets
    from the cells one ring nearer the fire, diagonal spread)."""
    for b in range(cell.shape[0]):
        _env_actions(cell[b], kind[b], pos[b], alive[b], origins[b], steps[b], settled[b],
                     rules, out[b])


# -- the policy --------------------------------------------------------------------------
def spread_multiplier(config: FireConfig) -> float:
    """The most a cell's heat intake from the cells one ring nearer the fire can exceed a
    single still-air neighbour's: the strongest orthogonal wind factor, plus two of the
    strongest diagonal ones with ``diagonal_spread`` (a cell at Chebyshev distance rho
    has one orthogonal and up to two diagonal neighbours at rho - 1)."""
    w = wind_factors(config)
    return float(w[:4].max() + (2.0 * w[4:].max() if config.diagonal_spread else 0.0))


class TeamPolicy:
    """The team heuristic (module doc), batched: ``policy(obs, core) -> (B, k) int64``.

    It reads the simulator's state (``core``: cells, kinds, positions, fire starts,
    steps, containment), not the observation, which is only checked for its shape.
    """

    def __init__(self, config: FireConfig):
        self.config = config
        table = config.kind_table()
        self._rules = (TRAVERSABLE, np.ascontiguousarray(table[:, 1]),
                       np.ascontiguousarray(table[:, 2]), spread_multiplier(config),
                       bool(config.diagonal_spread))

    def __call__(self, obs: np.ndarray, core: FireCore | None = None) -> np.ndarray:
        if core is None:
            raise ValueError("TeamPolicy reads the simulator's state: call it as policy(obs, core)")
        n, K = self.config.grid_size, self.config.n_bulldozers
        expected = (core.num_envs, K) + self.config.observation_shape
        if core.grid_size != n or core.n_bulldozers != K or np.shape(obs) != expected:
            raise ValueError(f"obs: expected shape {expected} for this policy's config, got "
                             f"{np.shape(obs)} (core: {core.grid_size}x{core.grid_size}, "
                             f"{core.n_bulldozers} bulldozers)")
        out = np.zeros((core.num_envs, K), np.int64)
        _team_actions(core.cell, core.kind, core.pos, core.alive, core.origins, core.steps,
                      core.contained | core.escaped | core.done, self._rules, out)
        return out

