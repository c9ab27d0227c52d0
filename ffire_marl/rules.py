"""The rules of the simulator as compiled (numba) kernels: one small function per phase.

``docs/environment.md`` states every rule; this module is its one implementation. A
step of environment b runs, in order:

1. :func:`move_and_dig` -- every living bulldozer moves (a move off the grid or into a
   cell it cannot enter fails: it stays put) and digs the cell it enters unless that
   cell burns or cannot be dug;
2. :func:`deaths` -- a bulldozer standing in a burning cell dies;
3. :func:`spread_fire` -- the fire update, synchronous over the cells burning at its
   start (:func:`heat_neighbours` passes one cell's heat on, shaped by the wind);
4. :func:`update_containment` -- the containment test, only while it can still change;
5. :func:`pay_rewards` (:func:`bulldozer_reward` per bulldozer) and :func:`end_episode`.

:func:`reset_kernel` draws a map (:mod:`ffire_marl.terrain`), the fires
(:func:`place_fires`) and the bulldozers' start cells; :func:`observe_bulldozer` writes
one observation. :func:`move_target` (where a move leads), :func:`move_allowed` (the
action mask) and :func:`fire_enclosed` (the containment test for one fire of several)
are the rules a policy that reads the state calls too, rather than restating them (the
team heuristic of ``baselines`` does). Every phase reads the rule parameters from one
:data:`Rules` struct and the batch from one :data:`State`, both named tuples of scalars
and arrays that :class:`ffire_marl.core.FireCore` builds once (the entry kernels take
them as plain tuples, see ``KERNEL``); State's fields are the core's attributes, by name.

Conventions: grids are indexed ``[row, column]`` = ``[y, x]``; positions are stored as
``(x, y)``; y grows downward, so "north" is y - 1. Actions: 0 = N, 1 = S, 2 = E, 3 = W
(``NORTH`` .. ``WEST``).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numba
import numpy as np

from ffire_marl.config import HOUSE, KINDS
from ffire_marl.rng import randbelow
from ffire_marl.terrain import clear_around, generate

GRASS, BURNING, BURNT, DUG = 0, 1, 2, 3
IGNITING = 4  # transient code: ignited in this fire phase, gives heat from the next step on
BLOCKED = 5   # a cell that never burns: water or rock (its kind says which)

PLANE_SELF, PLANE_BURNING, PLANE_DUG, PLANE_OTHERS = 0, 1, 2, 3
# the 8 neighbour directions (dx, dy): N, S, E, W, NE, NW, SE, SW; their compass
# bearings in degrees. The first four are the moves too (action a is direction a, see
# move_target) and the orthogonal spread.
NEIGHBOURS = np.array([(0, -1), (0, 1), (1, 0), (-1, 0), (1, -1), (-1, -1), (1, 1), (-1, 1)],
                      dtype=np.int64)
NORTH, SOUTH, EAST, WEST = 0, 1, 2, 3  # the actions: directions 0..3 of NEIGHBOURS
N_ACTIONS = 4
ACTION_DELTAS = NEIGHBOURS[:N_ACTIONS].copy()  # (dx, dy) of each action, for numpy callers
BEARINGS = (0.0, 180.0, 90.0, 270.0, 45.0, 315.0, 135.0, 225.0)
DIAGONAL_HEAT = 1.0 / math.sqrt(2.0)
# extra observation planes, by code (config.EXTRA_PLANES order); agent-id plane j is
# code X_AGENT_0 + j
X_NON_BURNABLE, X_HOUSE, X_BURNT, X_FUEL, X_AGENT_0 = 0, 1, 2, 3, 4
BURNABLE = np.array([v[1] for v in KINDS.values()], np.bool_)  # by kind (config.KINDS)
TRAVERSABLE = np.array([v[2] for v in KINDS.values()], np.bool_)

# The kernels allocate nothing, so they run without numba's reference counting
# (``_nrt=False``): with it, every array taken out of these structs inside the loops is
# counted, which made a batched step twice as slow. The entry kernels take plain tuples
# and name them inside: numba types a plain tuple argument faster than a named one,
# which a single environment's step would pay for.
KERNEL = dict(cache=True, _nrt=False)

Rules = namedtuple("Rules", [
    "kinds",              # (kinds, 3) fuel, threshold, heat of each cell kind
    "burnable",           # (kinds,) bool: can burn (else a BLOCKED cell)
    "traversable",        # (kinds,) bool: a bulldozer may enter
    "wind",               # (8,) heat multiplier per neighbour direction (wind, diagonal)
    "n_dirs",             # 4, or 8 with diagonal spread
    "start_temperature",  # a starting fire's temperature; NaN = its threshold + 1
    "terrain",            # generator code (terrain.TERRAIN_CODES), -1: the fixed map
    "fixed_map",          # (N, N) int8 kinds of the fixed map (zeros when none)
    "random_ignition",    # the first fire anywhere (else at the centre)
    "n_fires",
    "margin",             # the largest start radius: random fires keep this from the border
    "ring_dx", "ring_dy", "ring_len",  # (rings, L) start offsets around a fire
    "max_cycles",         # step limit, 0 = none
    "priority",           # one reward per step by priority (else their sum)
    "team",               # every bulldozer counts any death (else only its own)
    "several",            # k > 1: a death is never hidden by the containment reward
    "r_contained", "r_death", "r_burnout", "r_step", "r_house",
    "invert_dug",         # observation plane 2 as 1 = not dug
    "hide_offgrid",       # a bulldozer whose move failed is not observed
    "planes",             # (extra planes,) codes of the extra observation planes
])
# the fields of State are FireCore's public arrays, by the same names (core.STATE_KEYS)
State = namedtuple("State", ["cell", "kind", "temperature", "fuel", "fuel0", "threshold",
                             "heat", "pos", "alive", "hidden", "origins", "n_burning",
                             "n_undamaged", "n_burnable", "houses_burnt", "contained",
                             "escaped", "done", "steps", "rng_state"])
# Outcome: core.StepResult's arrays, by the same names
Outcome = namedtuple("Outcome", ["rewards", "died", "terminated", "truncated",
                                 "newly_contained", "houses"])
Scratch = namedtuple("Scratch", ["stamp", "gen", "queue", "parent", "escape", "escape_len",
                                 "ignited", "noise", "lattice"])
Search = namedtuple("Search", ["stamp", "queue", "parent"])  # a search's buffers, as in Scratch


@numba.njit(inline="always", **KERNEL)
def on_border(x, y, n):
    return x == 0 or y == 0 or x == n - 1 or y == n - 1


# --------------------------------------------------------------------------------------
# moves: the one definition of where a move leads and which moves the mask allows
# --------------------------------------------------------------------------------------
@numba.njit(inline="always", **KERNEL)
def move_target(x, y, a):
    """The cell (x, y) + direction a of ``NEIGHBOURS``: for a in 0..3 the cell move a
    (N, S, E, W) aims at."""
    return x + NEIGHBOURS[a, 0], y + NEIGHBOURS[a, 1]


@numba.njit(inline="always", **KERNEL)
def can_enter(kind_b, traversable, x, y):
    """Whether a move onto (x, y) succeeds: the cell is on the grid and of a kind a
    bulldozer may enter (else the bulldozer stays put)."""
    N = kind_b.shape[0]
    return 0 <= x < N and 0 <= y < N and traversable[kind_b[y, x]]


@numba.njit(inline="always", **KERNEL)
def move_allowed(cell_b, kind_b, traversable, x, y):
    """Whether the action mask allows a move onto (x, y): it succeeds and the cell does
    not burn (``docs/environment.md``, "Action mask")."""
    return can_enter(kind_b, traversable, x, y) and cell_b[y, x] != BURNING


# --------------------------------------------------------------------------------------
# reset
# --------------------------------------------------------------------------------------
@numba.njit(inline="always", **KERNEL)
def paint_cells(s, p, b):
    """The cells of env b from its map: codes, fuel, thresholds, heat; counts."""
    N = s.cell.shape[1]
    burnable = 0
    for y in range(N):
        for x in range(N):
            k = s.kind[b, y, x]
            blocked = not p.burnable[k]
            s.cell[b, y, x] = BLOCKED if blocked else GRASS
            s.temperature[b, y, x] = 0.0
            s.fuel[b, y, x] = p.kinds[k, 0]
            s.fuel0[b, y, x] = p.kinds[k, 0]
            s.threshold[b, y, x] = p.kinds[k, 1]
            s.heat[b, y, x] = p.kinds[k, 2]
            if not blocked:
                burnable += 1
    s.n_burnable[b] = burnable


@numba.njit(inline="always", **KERNEL)
def draw_fire_cell(s, p, b, f):
    """A random cell at least ``p.margin`` from the border that can burn and holds none
    of the fires before fire f."""
    N = s.cell.shape[1]
    span = N - 2 * p.margin
    x = y = p.margin
    for _ in range(100000):
        x = p.margin + randbelow(s.rng_state, b, span)
        y = p.margin + randbelow(s.rng_state, b, span)
        ok = p.burnable[s.kind[b, y, x]]
        for g in range(f):
            if s.origins[b, g, 0] == x and s.origins[b, g, 1] == y:
                ok = False
        if ok:
            break
    return x, y


@numba.njit(inline="always", **KERNEL)
def place_fires(s, p, b):
    """The first fire at the centre or anywhere, the others anywhere (random)."""
    N = s.cell.shape[1]
    for f in range(p.n_fires):
        if f == 0 and not p.random_ignition:
            x, y = N // 2, N // 2
        else:
            x, y = draw_fire_cell(s, p, b, f)
        s.origins[b, f, 0] = x
        s.origins[b, f, 1] = y
        if p.terrain >= 0:  # generated maps keep the fire's surroundings passable
            clear_around(s.kind[b], x, y, p.margin, p.burnable, p.traversable)


@numba.njit(inline="always", **KERNEL)
def ignite_fires(s, p, b):
    for f in range(p.n_fires):
        x, y = s.origins[b, f, 0], s.origins[b, f, 1]
        s.cell[b, y, x] = BURNING
        t = p.start_temperature
        s.temperature[b, y, x] = s.threshold[b, y, x] + 1.0 if math.isnan(t) else t
        if on_border(x, y, s.cell.shape[1]):
            s.escaped[b] = True


@numba.njit(inline="always", **KERNEL)
def draw_start_cell(s, p, b, k):
    """A start cell for bulldozer k on a ring around fire k mod n_fires: a ring uniform,
    then a cell uniform on it; a cell that burns, cannot be entered or an earlier
    bulldozer took is redrawn (k > 1 starts are distinct)."""
    rng, pos, ring_len = s.rng_state, s.pos, p.ring_len
    ox, oy = s.origins[b, k % p.n_fires, 0], s.origins[b, k % p.n_fires, 1]
    x, y = ox, oy
    for _ in range(100000):
        r = randbelow(rng, b, ring_len.shape[0])
        i = randbelow(rng, b, ring_len[r])
        x = ox + p.ring_dx[r, i]
        y = oy + p.ring_dy[r, i]
        ok = s.cell[b, y, x] != BURNING and p.traversable[s.kind[b, y, x]]
        for j in range(k):
            if pos[b, j, 0] == x and pos[b, j, 1] == y:
                ok = False
        if ok:
            break
    return x, y


@numba.njit(**KERNEL)
def reset_kernel(mask, state, rules, use_starts, starts, scratch):
    """New episodes in the envs of ``mask``: a map, the fires, and the bulldozers on
    their start cells (``starts`` where ``use_starts``), which are dug."""
    s, p, sc = State(*state), Rules(*rules), Scratch(*scratch)
    B, N, _ = s.cell.shape
    for b in range(B):
        if not mask[b]:
            continue
        if p.terrain < 0:
            for y in range(N):
                for x in range(N):
                    s.kind[b, y, x] = p.fixed_map[y, x]
        else:
            generate(p.terrain, s.rng_state, b, s.kind[b], sc.noise, sc.lattice)
        s.escaped[b] = False
        sc.escape_len[b] = 0
        place_fires(s, p, b)
        paint_cells(s, p, b)
        ignite_fires(s, p, b)
        for k in range(s.pos.shape[1]):
            if use_starts[b]:
                x, y = starts[b, k, 0], starts[b, k, 1]
            else:
                x, y = draw_start_cell(s, p, b, k)
            s.pos[b, k, 0] = x
            s.pos[b, k, 1] = y
            if s.cell[b, y, x] == GRASS and s.kind[b, y, x] != HOUSE:
                s.cell[b, y, x] = DUG
            s.alive[b, k] = True
            s.hidden[b, k] = False
        undamaged = 0
        for y in range(N):
            for x in range(N):
                undamaged += s.cell[b, y, x] == GRASS
        s.n_undamaged[b] = undamaged
        s.n_burning[b] = p.n_fires
        s.houses_burnt[b] = 0
        s.contained[b] = False
        s.done[b] = False
        s.steps[b] = 0


# --------------------------------------------------------------------------------------
# the phases of a step
# --------------------------------------------------------------------------------------
@numba.njit(inline="always", **KERNEL)
def move_and_dig(s, p, actions, b):
    """Phase 1: each living bulldozer moves one cell; the cell it enters becomes dug
    unless it burns or cannot be dug (rock). A move off the grid, or into water or a
    house, fails: the bulldozer stays where it is (and, with ``p.hide_offgrid``, out of
    the observations until its next move succeeds)."""
    cell, pos, alive, hidden, kind_b = s.cell, s.pos, s.alive, s.hidden, s.kind[b]
    for k in range(pos.shape[1]):
        if not alive[b, k]:
            continue
        x, y = move_target(pos[b, k, 0], pos[b, k, 1], actions[b, k])
        if not can_enter(kind_b, p.traversable, x, y):
            hidden[b, k] = p.hide_offgrid
            continue
        hidden[b, k] = False
        pos[b, k, 0] = x
        pos[b, k, 1] = y
        c = cell[b, y, x]
        if c != BURNING and c != BLOCKED:
            if c == GRASS:
                s.n_undamaged[b] -= 1
            cell[b, y, x] = DUG


@numba.njit(inline="always", **KERNEL)
def deaths(s, out, b):
    """Phase 2: a living bulldozer in a burning cell dies. Returns whether any died.
    (A bulldozer that did not enter fire stands on a dug or rock cell, which never burns.)"""
    cell, pos, alive = s.cell, s.pos, s.alive
    any_death = False
    for k in range(pos.shape[1]):
        if alive[b, k] and cell[b, pos[b, k, 1], pos[b, k, 0]] == BURNING:
            out.died[b, k] = True
            alive[b, k] = False
            any_death = True
    return any_death


@numba.njit(inline="always", **KERNEL)
def heat_neighbours(s, p, sc, out, b, x, y, n_ign):
    """Cell (x, y) burns on: each burnable neighbour (4, or 8 with diagonal spread) gets
    the cell's heat times the wind's factor for its direction, and ignites above its own
    threshold. Returns the count of cells ignited in this phase so far."""
    h = s.heat[b, y, x]
    for d in range(4):  # orthogonal: a loop of constant length, which the compiler unrolls
        nx, ny = move_target(x, y, d)
        n_ign = heat_one(s, sc, out, b, nx, ny, h * p.wind[d], n_ign)
    if p.n_dirs == 8:
        for d in range(4, 8):
            nx, ny = move_target(x, y, d)
            n_ign = heat_one(s, sc, out, b, nx, ny, h * p.wind[d], n_ign)
    return n_ign


@numba.njit(inline="always", **KERNEL)
def heat_one(s, sc, out, b, nx, ny, heat, n_ign):
    """``heat`` into cell (nx, ny) if it is on the grid and can burn; it ignites above
    its threshold."""
    cell, temp = s.cell, s.temperature
    N = cell.shape[1]
    if ny < 0 or nx < 0 or ny >= N or nx >= N or cell[b, ny, nx] != GRASS:
        return n_ign
    temp[b, ny, nx] += heat
    if temp[b, ny, nx] > s.threshold[b, ny, nx]:
        cell[b, ny, nx] = IGNITING
        sc.ignited[n_ign] = ny * N + nx
        n_ign += 1
        if s.kind[b, ny, nx] == HOUSE:
            out.houses[b] += 1
        if on_border(nx, ny, N):
            s.escaped[b] = True
    return n_ign


@numba.njit(inline="always", **KERNEL)
def spread_fire(s, p, sc, out, b):
    """Phase 3, over the cells burning at its start: each loses 1 fuel and burns out at
    <= 0, or heats its neighbours; the cells it ignites burn from the next step on.
    Returns the number of cells burning after it."""
    cell, fuel, ignited = s.cell, s.fuel, sc.ignited
    N = cell.shape[1]
    n_ign = 0
    nb = 0
    for y in range(N):
        for x in range(N):
            if cell[b, y, x] != BURNING:
                continue
            f = fuel[b, y, x] - 1.0
            if f <= 0.0:
                fuel[b, y, x] = 0.0  # a fractional fuel never goes negative
                cell[b, y, x] = BURNT
                continue
            fuel[b, y, x] = f
            nb += 1
            n_ign = heat_neighbours(s, p, sc, out, b, x, y, n_ign)
    for i in range(n_ign):
        c = ignited[i]
        cell[b, c // N, c % N] = BURNING
    nb += n_ign
    s.n_undamaged[b] -= n_ign
    s.n_burning[b] = nb
    s.houses_burnt[b] += out.houses[b]
    return nb


@numba.njit(**KERNEL)
def search_escape(cell_b, sc, gen, n_dirs):
    """A path from a burning cell to a border cell through cells that are neither dug
    nor non-burnable, by the first ``n_dirs`` steps of ``NEIGHBOURS`` (4: orthogonal;
    8: diagonal too): (its border cell, the cell before it; -1 when the fire is its own
    border cell), or (-1, -1) when there is none: the fire is contained.

    Breadth-first search from every burning cell (burnt cells do not block), stopping
    at the first border cell. ``sc.stamp``/``gen`` mark visited cells without clearing a
    buffer per call; ``sc.parent`` keeps the search tree, from which the path is kept
    (:func:`keep_escape`).
    """
    tail = seed_search(cell_b, sc, gen)
    if tail < 0:
        return -1 - tail, -1
    head = 0
    while head < tail:
        c = sc.queue[head]
        head += 1
        tail, border = spread_neighbours(cell_b, sc, gen, n_dirs, c, tail, True)
        if border >= 0:
            return border, c
    return -1, -1


@numba.njit(**KERNEL)
def fire_enclosed(cell_b, sc, gen, n_dirs, x, y):
    """The containment test for the one fire started at (x, y), where several burn: True
    when it can no longer reach the border, i.e. the region of cells neither dug nor
    non-burnable connected to (x, y) (by the first ``n_dirs`` ``NEIGHBOURS``) holds no
    burning cell or no border cell. ``sc``/``gen`` as in :func:`search_escape`
    (:func:`search_buffers` makes them)."""
    N = cell_b.shape[0]
    c = y * N + x
    sc.stamp[c] = gen
    sc.parent[c] = -1
    sc.queue[0] = c
    head, tail = 0, 1
    border = burning = False
    while head < tail:
        c = sc.queue[head]
        head += 1
        cy = c // N
        border = border or on_border(c - cy * N, cy, N)
        burning = burning or cell_b[cy, c - cy * N] == BURNING
        if border and burning:
            return False
        tail, _ = spread_neighbours(cell_b, sc, gen, n_dirs, c, tail, False)
    return True


@numba.njit(inline="always", **KERNEL)
def spread_neighbours(cell_b, sc, gen, n_dirs, c, tail, stop_at_border):
    """Queue (at ``sc.queue[tail:]``, marked with ``gen``) the neighbours of cell c that
    no cell of this search reached yet and that a fire can still spread through: neither
    dug (3) nor non-burnable (5); no cell is igniting (4) outside the fire phase.
    Returns (the new tail, -1); with ``stop_at_border`` (c is then never a border cell,
    so its neighbours are on the grid) it stops at the first border neighbour,
    unqueued: (tail, that cell)."""
    N = cell_b.shape[0]
    y = c // N
    x = c - y * N
    edge = not stop_at_border and on_border(x, y, N)
    for d in range(n_dirs):
        nx, ny = move_target(x, y, d)
        if edge and not (0 <= nx < N and 0 <= ny < N):
            continue
        nc = ny * N + nx
        if cell_b[ny, nx] >= DUG or sc.stamp[nc] == gen:
            continue
        if stop_at_border and on_border(nx, ny, N):
            return tail, nc
        sc.stamp[nc] = gen
        sc.parent[nc] = c
        sc.queue[tail] = nc
        tail += 1
    return tail, -1


@numba.njit(cache=True)
def search_buffers(n):
    """Fresh buffers for the searches on an n x n grid (the first search is gen 1)."""
    cells = n * n
    return Search(np.zeros(cells, np.int64), np.zeros(cells, np.int64),
                  np.zeros(cells, np.int64))


@numba.njit(inline="always", **KERNEL)
def seed_search(cell_b, sc, gen):
    """Queue every burning cell; -1 - c when a burning cell c is a border cell."""
    N = cell_b.shape[0]
    tail = 0
    for y in range(N):
        for x in range(N):
            if cell_b[y, x] == BURNING:
                c = y * N + x
                if on_border(x, y, N):
                    return -1 - c
                sc.stamp[c] = gen
                sc.parent[c] = -1
                sc.queue[tail] = c
                tail += 1
    return tail


@numba.njit(inline="always", **KERNEL)
def escape_still_open(cell_b, sc, b):
    """True when the escape kept from an earlier search still shows the fire reaching
    the border: none of its cells is dug or non-burnable and one of them burns (from it
    on, the path leads out). Cells only ever become dug or burnt, never open again, so
    a false answer here is not a proof of containment: the search decides."""
    N = cell_b.shape[0]
    n = sc.escape_len[b]
    if n == 0:
        return False
    burns = False
    for i in range(n):
        c = sc.escape[b, i]
        code = cell_b[c // N, c % N]
        if code >= DUG:
            return False
        burns = burns or code == BURNING
    return burns


@numba.njit(inline="always", **KERNEL)
def keep_escape(sc, b, border, last):
    """Keep the path the search found, border cell first, back to a burning cell (or
    nothing when it is longer than the buffer)."""
    n = 0
    c = border
    while c >= 0 and n < sc.escape.shape[1]:
        sc.escape[b, n] = c
        n += 1
        c = last
        last = sc.parent[c] if c >= 0 else -1
    sc.escape_len[b] = n if c < 0 else 0


@numba.njit(inline="always", **KERNEL)
def update_containment(s, p, sc, b, n_burning):
    """Phase 4: True on the step the fire is first found contained. Tested only while
    it can still change: something burns, not yet contained, never at the border.

    The answer is the search's; an escape path kept from the last search that still
    holds answers "not contained" without one, which at 32x32 is most steps."""
    if n_burning == 0 or s.contained[b] or s.escaped[b]:
        return False
    if escape_still_open(s.cell[b], sc, b):
        return False
    gen = sc.gen[0] + 1
    sc.gen[0] = gen
    border, last = search_escape(s.cell[b], sc, gen, p.n_dirs)
    if border >= 0:
        keep_escape(sc, b, border, last)
        return False
    s.contained[b] = True
    return True


@numba.njit(inline="always", **KERNEL)
def bulldozer_reward(p, contained, died, burnt_out, undamaged_fraction):
    """Phase 5, one bulldozer: by priority contained > died > burnt out > step, or
    (``p.priority`` False) the sum of those that apply, the step reward when none does.
    With several bulldozers a death on the containment step costs its penalty too."""
    if p.priority:
        if contained:
            return p.r_contained + (p.r_death if died and p.several else 0.0)
        if died:
            return p.r_death
        if burnt_out:
            return p.r_burnout * undamaged_fraction
        return p.r_step
    if not (contained or died or burnt_out):
        return p.r_step
    r = 0.0
    if contained:
        r += p.r_contained
    if died:
        r += p.r_death
    if burnt_out:
        r += p.r_burnout * undamaged_fraction
    return r


@numba.njit(inline="always", **KERNEL)
def pay_rewards(s, p, out, b, contained, any_death, burnt_out):
    """Phase 5: the reward of every bulldozer alive at the step's start (the dead get
    none): the one of :func:`bulldozer_reward` (a team bulldozer counts any death, an
    individual one only its own), plus ``p.r_house`` per house that caught fire.
    Returns the number still alive."""
    alive, died_now, rewards = s.alive, out.died, out.rewards
    undamaged_fraction = s.n_undamaged[b] * (1.0 / s.n_burnable[b])
    houses = out.houses[b]
    n_alive = 0
    for k in range(alive.shape[1]):
        if alive[b, k]:
            n_alive += 1
        elif not died_now[b, k]:
            continue
        died = any_death if p.team else died_now[b, k]
        r = bulldozer_reward(p, contained, died, burnt_out, undamaged_fraction)
        if houses > 0:
            r += houses * p.r_house
        rewards[b, k] = r
    return n_alive


@numba.njit(inline="always", **KERNEL)
def end_episode(s, p, out, b, n_alive, burnt_out):
    """Terminated when every bulldozer is dead or nothing burns; else truncated at the
    step limit."""
    term = n_alive == 0 or burnt_out
    trunc = (not term) and p.max_cycles > 0 and s.steps[b] >= p.max_cycles
    out.terminated[b] = term
    out.truncated[b] = trunc
    s.done[b] = term or trunc


@numba.njit(**KERNEL)
def step_kernel(actions, state, rules, outcome, scratch):
    """One step of every env that is not done (finished envs are left as they are)."""
    s, p, out, sc = State(*state), Rules(*rules), Outcome(*outcome), Scratch(*scratch)
    for b in range(s.cell.shape[0]):
        out.newly_contained[b] = False
        out.terminated[b] = False
        out.truncated[b] = False
        out.houses[b] = 0
        for k in range(s.pos.shape[1]):
            out.rewards[b, k] = 0.0
            out.died[b, k] = False
        if s.done[b]:
            continue
        s.steps[b] += 1
        move_and_dig(s, p, actions, b)
        any_death = deaths(s, out, b)
        n_burning = spread_fire(s, p, sc, out, b)
        contained = update_containment(s, p, sc, b, n_burning)
        out.newly_contained[b] = contained
        burnt_out = n_burning == 0
        n_alive = pay_rewards(s, p, out, b, contained, any_death, burnt_out)
        end_episode(s, p, out, b, n_alive, burnt_out)


# --------------------------------------------------------------------------------------
# views
# --------------------------------------------------------------------------------------
@numba.njit(inline="always", **KERNEL)
def extra_plane(s, code, b, y, x):
    """The value of extra plane ``code`` at cell (x, y) of env b."""
    k = s.kind[b, y, x]
    c = s.cell[b, y, x]
    if code == X_NON_BURNABLE:  # BLOCKED: a kind that cannot burn (paint_cells)
        return 1 if c == BLOCKED else 0
    if code == X_HOUSE:
        return 1 if (k == HOUSE and c == GRASS) else 0
    if code == X_BURNT:
        return 1 if c == BURNT else 0
    f0 = s.fuel0[b, y, x]
    return 0 if f0 <= 0.0 else int(round(100.0 * s.fuel[b, y, x] / f0))


@numba.njit(inline="always", **KERNEL)
def observe_bulldozer(s, p, b, k, o):
    """o = the planes of bulldozer k of env b: itself, burning, dug[, other bulldozers],
    then the extra planes. A dead bulldozer is in no plane, nor is a hidden one."""
    cell, pos, alive, hidden = s.cell, s.pos, s.alive, s.hidden
    N = cell.shape[1]
    K = pos.shape[1]
    first_extra = 3 if K == 1 else 4
    dug_on = np.int8(0) if p.invert_dug else np.int8(1)
    dug_off = np.int8(1) - dug_on
    for y in range(N):
        for x in range(N):
            c = cell[b, y, x]
            o[PLANE_SELF, y, x] = 0
            o[PLANE_BURNING, y, x] = 1 if c == BURNING else 0
            o[PLANE_DUG, y, x] = dug_on if c == DUG else dug_off
            if K > 1:
                o[PLANE_OTHERS, y, x] = 0
            for i in range(p.planes.shape[0]):
                code = p.planes[i]
                if code >= X_AGENT_0:  # the observer's own id plane is all ones
                    o[first_extra + i, y, x] = 1 if code - X_AGENT_0 == k else 0
                else:
                    o[first_extra + i, y, x] = extra_plane(s, code, b, y, x)
    if alive[b, k] and not hidden[b, k]:
        o[PLANE_SELF, pos[b, k, 1], pos[b, k, 0]] = 1
    if K > 1:
        for j in range(K):
            if j != k and alive[b, j] and not hidden[b, j]:
                o[PLANE_OTHERS, pos[b, j, 1], pos[b, j, 0]] = 1


@numba.njit(**KERNEL)
def observe_kernel(state, rules, out):
    """out[b, k] = the observation of bulldozer k of env b."""
    s, p = State(*state), Rules(*rules)
    for b in range(s.cell.shape[0]):
        for k in range(s.pos.shape[1]):
            observe_bulldozer(s, p, b, k, out[b, k])


@numba.njit(**KERNEL)
def action_mask_kernel(state, rules, out):
    """out[b, k, a] = 1 where bulldozer k of env b lives and :func:`move_allowed` allows
    move a; a living bulldozer boxed in, with no move allowed, may take any
    (``docs/environment.md``, "Action mask")."""
    s, p = State(*state), Rules(*rules)
    pos, alive = s.pos, s.alive
    for b in range(pos.shape[0]):
        cell_b, kind_b = s.cell[b], s.kind[b]
        for k in range(pos.shape[1]):
            n_allowed = 0
            for a in range(N_ACTIONS):
                x, y = move_target(pos[b, k, 0], pos[b, k, 1], a)
                ok = alive[b, k] and move_allowed(cell_b, kind_b, p.traversable, x, y)
                out[b, k, a] = 1 if ok else 0
                n_allowed += ok
            if alive[b, k] and n_allowed == 0:  # no move is safe: a mask must allow one
                for a in range(N_ACTIONS):
                    out[b, k, a] = 1
