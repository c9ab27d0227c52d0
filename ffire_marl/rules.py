"""The rules of the simulator as compiled (numba) kernels: one small function per phase.

``docs/environment.md`` states every rule; this module is its one implementation. A
step of environment b runs, in order:

1. :func:`move_and_dig` -- every living bulldozer moves (an off-grid move stays put)
   and digs the cell it enters unless that cell burns;
2. :func:`deaths` -- a bulldozer standing in a burning cell dies;
3. :func:`spread_fire` -- the fire update, synchronous over the cells burning at its
   start (:func:`heat_neighbours` passes one cell's heat on);
4. :func:`update_containment` -- the containment test, only while it can still change;
5. :func:`pay_rewards` (:func:`bulldozer_reward` per bulldozer) and :func:`end_episode`.

:func:`observe_bulldozer` writes one observation. Every phase reads the rule
parameters from one :data:`Rules` struct and the batch from one :data:`State`, both
named tuples of scalars and arrays that :class:`ffire_marl.core.FireCore` builds once
(the entry kernels take them as plain tuples, see ``KERNEL``).

Conventions: grids are indexed ``[row, column]`` = ``[y, x]``; positions are stored as
``(x, y)``; y grows downward, so "north" is y - 1. Actions: 0 = N, 1 = S, 2 = E, 3 = W.
"""

from __future__ import annotations

from collections import namedtuple

import numba
import numpy as np

from ffire_marl.rng import randbelow

GRASS, BURNING, BURNT, DUG = 0, 1, 2, 3
IGNITING = 4  # transient code: ignited in this fire phase, gives heat from the next step on

N_ACTIONS = 4
ACTION_DELTAS = np.array([(0, -1), (0, 1), (1, 0), (-1, 0)], dtype=np.int64)  # (dx, dy)
PLANE_SELF, PLANE_BURNING, PLANE_DUG, PLANE_OTHERS = 0, 1, 2, 3

Rules = namedtuple("Rules", [
    "heat",               # heat a burning cell gives each grass neighbour per step
    "threshold",          # a cell ignites when its temperature is strictly above this
    "fuel",               # fuel of every cell at the start
    "start_temperature",  # temperature of the cell the fire starts in
    "origin_x", "origin_y",          # the fire's first cell
    "ring_dx", "ring_dy", "ring_len",  # (rings, L) start offsets around the origin
    "max_cycles",         # step limit, 0 = none
    "priority",           # one reward per step by priority (else their sum)
    "team",               # every bulldozer counts any death (else only its own)
    "r_contained", "r_death", "r_burnout", "r_step",
    "invert_dug",         # observation plane 2 as 1 = not dug
    "hide_offgrid",       # a bulldozer that tried to leave the grid is not observed
])
# The kernels allocate nothing, so they run without numba's reference counting
# (``_nrt=False``): with it, every array taken out of these structs inside the loops is
# counted, which made a batched step twice as slow. The entry kernels take plain tuples
# and name them inside: numba types a plain tuple argument faster than a named one,
# which a single environment's step would pay for.
KERNEL = dict(cache=True, _nrt=False)

State = namedtuple("State", ["cell", "temp", "fuel", "pos", "alive", "hidden", "n_burning",
                             "n_grass", "contained", "escaped", "done", "steps", "rng"])
Outcome = namedtuple("Outcome", ["rewards", "died", "terminated", "truncated",
                                 "newly_contained"])
Scratch = namedtuple("Scratch", ["stamp", "gen", "queue", "ignited"])


@numba.njit(inline="always", **KERNEL)
def on_border(x, y, n):
    return x == 0 or y == 0 or x == n - 1 or y == n - 1


# --------------------------------------------------------------------------------------
# reset
# --------------------------------------------------------------------------------------
@numba.njit(inline="always", **KERNEL)
def draw_start_cell(s, p, b, k):
    """A start cell for bulldozer k: a ring uniform, then a cell uniform on it; a cell an
    earlier bulldozer took is redrawn (k > 1 starts are distinct)."""
    rng, pos, ring_len = s.rng, s.pos, p.ring_len
    while True:
        r = randbelow(rng, b, ring_len.shape[0])
        i = randbelow(rng, b, ring_len[r])
        x = p.origin_x + p.ring_dx[r, i]
        y = p.origin_y + p.ring_dy[r, i]
        taken = False
        for j in range(k):
            if pos[b, j, 0] == x and pos[b, j, 1] == y:
                taken = True
        if not taken:
            return x, y


@numba.njit(**KERNEL)
def reset_kernel(mask, state, rules, use_starts, starts):
    """New episodes in the envs of ``mask``: grass everywhere, the fire at the origin,
    bulldozers on their start cells (``starts`` where ``use_starts``), which are dug."""
    s, p = State(*state), Rules(*rules)
    B, N, _ = s.cell.shape
    for b in range(B):
        if not mask[b]:
            continue
        s.cell[b] = GRASS
        s.temp[b] = 0.0
        s.fuel[b] = p.fuel
        s.cell[b, p.origin_y, p.origin_x] = BURNING
        s.temp[b, p.origin_y, p.origin_x] = p.start_temperature
        grass = N * N - 1
        for k in range(s.pos.shape[1]):
            if use_starts[b]:
                x, y = starts[b, k, 0], starts[b, k, 1]
            else:
                x, y = draw_start_cell(s, p, b, k)
            s.pos[b, k, 0] = x
            s.pos[b, k, 1] = y
            if s.cell[b, y, x] == GRASS:
                grass -= 1
            s.cell[b, y, x] = DUG
            s.alive[b, k] = True
            s.hidden[b, k] = False
        s.n_burning[b] = 1
        s.n_grass[b] = grass
        s.contained[b] = False
        s.escaped[b] = on_border(p.origin_x, p.origin_y, N)
        s.done[b] = False
        s.steps[b] = 0


# --------------------------------------------------------------------------------------
# the phases of a step
# --------------------------------------------------------------------------------------
@numba.njit(inline="always", **KERNEL)
def move_and_dig(s, p, actions, b):
    """Phase 1: each living bulldozer moves one cell; the cell it enters becomes dug
    unless it burns. A move off the grid leaves it where it is (and, with
    ``p.hide_offgrid``, out of the observations until it next moves)."""
    cell, pos, alive, hidden = s.cell, s.pos, s.alive, s.hidden
    N = cell.shape[1]
    for k in range(pos.shape[1]):
        if not alive[b, k]:
            continue
        a = actions[b, k]
        x = pos[b, k, 0] + (a == 2) - (a == 3)
        y = pos[b, k, 1] + (a == 1) - (a == 0)
        if x < 0 or y < 0 or x >= N or y >= N:
            hidden[b, k] = p.hide_offgrid
            continue
        hidden[b, k] = False
        pos[b, k, 0] = x
        pos[b, k, 1] = y
        c = cell[b, y, x]
        if c != BURNING:
            if c == GRASS:
                s.n_grass[b] -= 1
            cell[b, y, x] = DUG


@numba.njit(inline="always", **KERNEL)
def deaths(s, out, b):
    """Phase 2: a living bulldozer in a burning cell dies. Returns whether any died.
    (A bulldozer that did not enter fire stands on a dug cell, which never burns.)"""
    cell, pos, alive = s.cell, s.pos, s.alive
    any_death = False
    for k in range(pos.shape[1]):
        if alive[b, k] and cell[b, pos[b, k, 1], pos[b, k, 0]] == BURNING:
            out.died[b, k] = True
            alive[b, k] = False
            any_death = True
    return any_death


@numba.njit(inline="always", **KERNEL)
def heat_neighbours(s, p, sc, b, x, y, n_ign):
    """Cell (x, y) burns on: each orthogonal grass neighbour gets ``p.heat`` and ignites
    above the threshold. Returns the count of cells ignited in this phase so far."""
    cell, temp, heat, threshold = s.cell, s.temp, p.heat, p.threshold
    N = cell.shape[1]
    for d in range(4):
        ny = y + (d == 1) - (d == 0)
        nx = x + (d == 2) - (d == 3)
        if ny < 0 or nx < 0 or ny >= N or nx >= N or cell[b, ny, nx] != GRASS:
            continue
        temp[b, ny, nx] += heat
        if temp[b, ny, nx] > threshold:
            cell[b, ny, nx] = IGNITING
            sc.ignited[n_ign] = ny * N + nx
            n_ign += 1
            if on_border(nx, ny, N):
                s.escaped[b] = True
    return n_ign


@numba.njit(inline="always", **KERNEL)
def spread_fire(s, p, sc, b):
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
            n_ign = heat_neighbours(s, p, sc, b, x, y, n_ign)
    for i in range(n_ign):
        c = ignited[i]
        cell[b, c // N, c % N] = BURNING
    nb += n_ign
    s.n_grass[b] -= n_ign
    s.n_burning[b] = nb
    return nb


@numba.njit(**KERNEL)
def fire_reaches_border(cell_b, stamp, gen, queue):
    """True when some burning cell is connected to a border cell through non-dug cells.

    Breadth-first search from every burning cell over cells that are not dug (burnt
    cells do not block), stopping at the first border cell. ``stamp``/``gen`` mark
    visited cells without clearing a buffer per call.
    """
    N = cell_b.shape[0]
    head = 0
    tail = 0
    for y in range(N):
        for x in range(N):
            if cell_b[y, x] == BURNING:
                if on_border(x, y, N):
                    return True
                stamp[y * N + x] = gen
                queue[tail] = y * N + x
                tail += 1
    while head < tail:
        c = queue[head]
        head += 1
        y = c // N
        x = c - y * N
        for d in range(4):
            ny = y + (d == 1) - (d == 0)
            nx = x + (d == 2) - (d == 3)
            nc = ny * N + nx
            if cell_b[ny, nx] == DUG or stamp[nc] == gen:
                continue
            if on_border(nx, ny, N):
                return True
            stamp[nc] = gen
            queue[tail] = nc
            tail += 1
    return False


@numba.njit(inline="always", **KERNEL)
def update_containment(s, sc, b, n_burning):
    """Phase 4: True on the step the fire is first found contained. Tested only while
    it can still change: something burns, not yet contained, never at the border."""
    if n_burning == 0 or s.contained[b] or s.escaped[b]:
        return False
    gen = sc.gen[0] + 1
    sc.gen[0] = gen
    cell, stamp, queue = s.cell, sc.stamp, sc.queue
    if fire_reaches_border(cell[b], stamp, gen, queue):
        return False
    s.contained[b] = True
    return True


@numba.njit(inline="always", **KERNEL)
def bulldozer_reward(p, contained, died, burnt_out, undamaged):
    """Phase 5, one bulldozer: by priority contained > died > burnt out > step, or
    (``p.priority`` False) the sum of those that apply, the step reward when none does."""
    if p.priority:
        if contained:
            return p.r_contained
        if died:
            return p.r_death
        if burnt_out:
            return p.r_burnout * undamaged
        return p.r_step
    if not (contained or died or burnt_out):
        return p.r_step
    r = 0.0
    if contained:
        r += p.r_contained
    if died:
        r += p.r_death
    if burnt_out:
        r += p.r_burnout * undamaged
    return r


@numba.njit(inline="always", **KERNEL)
def pay_rewards(s, p, out, b, contained, any_death, burnt_out):
    """Phase 5: the reward of every bulldozer alive at the step's start (the dead get
    none). A team bulldozer counts any death, an individual one only its own. Returns
    the number still alive."""
    alive, died_now, rewards = s.alive, out.died, out.rewards
    N = s.cell.shape[1]
    undamaged = s.n_grass[b] * (1.0 / (N * N))
    n_alive = 0
    for k in range(alive.shape[1]):
        if alive[b, k]:
            n_alive += 1
        elif not died_now[b, k]:
            continue
        died = any_death if p.team else died_now[b, k]
        rewards[b, k] = bulldozer_reward(p, contained, died, burnt_out, undamaged)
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
        for k in range(s.pos.shape[1]):
            out.rewards[b, k] = 0.0
            out.died[b, k] = False
        if s.done[b]:
            continue
        s.steps[b] += 1
        move_and_dig(s, p, actions, b)
        any_death = deaths(s, out, b)
        n_burning = spread_fire(s, p, sc, b)
        contained = update_containment(s, sc, b, n_burning)
        out.newly_contained[b] = contained
        burnt_out = n_burning == 0
        n_alive = pay_rewards(s, p, out, b, contained, any_death, burnt_out)
        end_episode(s, p, out, b, n_alive, burnt_out)


# --------------------------------------------------------------------------------------
# views
# --------------------------------------------------------------------------------------
@numba.njit(inline="always", **KERNEL)
def observe_bulldozer(s, p, b, k, o):
    """o = the planes of bulldozer k of env b: itself, burning, dug[, other bulldozers].
    A dead bulldozer is in no plane, nor is a hidden one (``p.hide_offgrid``)."""
    cell, pos, alive, hidden = s.cell, s.pos, s.alive, s.hidden
    N = cell.shape[1]
    C = o.shape[0]
    dug_on = np.int8(0) if p.invert_dug else np.int8(1)
    dug_off = np.int8(1) - dug_on
    for y in range(N):
        for x in range(N):
            c = cell[b, y, x]
            o[PLANE_SELF, y, x] = 0
            o[PLANE_BURNING, y, x] = 1 if c == BURNING else 0
            o[PLANE_DUG, y, x] = dug_on if c == DUG else dug_off
            if C > 3:
                o[PLANE_OTHERS, y, x] = 0
    if alive[b, k] and not hidden[b, k]:
        o[PLANE_SELF, pos[b, k, 1], pos[b, k, 0]] = 1
    if C > 3:
        for j in range(pos.shape[1]):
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
def action_mask_kernel(state, out):
    """out[b, k, a] = 1 where move a stays on the grid and does not enter fire."""
    s = State(*state)
    cell, pos, alive = s.cell, s.pos, s.alive
    B, N, _ = cell.shape
    for b in range(B):
        for k in range(pos.shape[1]):
            for a in range(N_ACTIONS):
                x = pos[b, k, 0] + (a == 2) - (a == 3)
                y = pos[b, k, 1] + (a == 1) - (a == 0)
                ok = alive[b, k] and 0 <= x < N and 0 <= y < N and cell[b, y, x] != BURNING
                out[b, k, a] = 1 if ok else 0
