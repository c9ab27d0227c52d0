"""The batched forest-fire simulator: the one implementation of every rule.

State for B environments lives in arrays with a leading batch axis; ``FireCore.step``
advances all of them at once in one compiled (numba) kernel, and every adapter
(PettingZoo, Gymnasium, the vector env, the scripted agent) is a view of it.

Conventions
-----------
* Grids are indexed ``[row, column]`` = ``[y, x]``; positions are stored as ``(x, y)``;
  y grows downward, so "north" is y - 1.
* Actions: 0 = N (y - 1), 1 = S (y + 1), 2 = E (x + 1), 3 = W (x - 1).
* Cell codes: ``GRASS`` (burnable), ``BURNING``, ``BURNT``, ``DUG`` (fire line).

One step, in order (SPEC §1): every living bulldozer moves (an off-grid move stays
put) and digs the cell it enters unless that cell burns, in which case it dies; then
the fire update runs synchronously over the cells burning at its start; then the
containment test (only while it can still change: not yet contained, fire never at the
border, something burning); then the reward and termination.

Randomness (start cells) comes from a per-environment counter-based stream
(splitmix64, :mod:`ffire_marl.rng`), so environment b of a batch behaves exactly as a single environment
seeded the same way, whatever the batch size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from ffire_marl.config import FireConfig, ring_cells
from ffire_marl.rng import randbelow, seed_to_state

GRASS, BURNING, BURNT, DUG = 0, 1, 2, 3
_IGNITING = 4  # transient code: ignited in this fire phase, gives heat from the next step on

N_ACTIONS = 4
ACTION_NAMES = ("N", "S", "E", "W")
# (dx, dy) per action
ACTION_DELTAS = np.array([(0, -1), (0, 1), (1, 0), (-1, 0)], dtype=np.int64)

PLANE_SELF, PLANE_BURNING, PLANE_DUG, PLANE_OTHERS = 0, 1, 2, 3

# --------------------------------------------------------------------------------------
# kernels
# --------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _reset_kernel(mask, cell, temp, fuel, pos, alive, n_burning, n_grass, contained, escaped,
                  done, steps, rng, fuel0, ignite_temp, origin_x, origin_y,
                  ring_dx, ring_dy, ring_len, use_starts, starts):
    B, N, _ = cell.shape
    K = pos.shape[1]
    R = ring_len.shape[0]
    border_origin = origin_x == 0 or origin_y == 0 or origin_x == N - 1 or origin_y == N - 1
    for b in range(B):
        if not mask[b]:
            continue
        cell[b] = GRASS
        temp[b] = 0.0
        fuel[b] = fuel0
        cell[b, origin_y, origin_x] = BURNING
        temp[b, origin_y, origin_x] = ignite_temp
        grass = N * N - 1
        for k in range(K):
            if use_starts[b]:
                x = starts[b, k, 0]
                y = starts[b, k, 1]
            else:
                # radius uniform, then a cell uniform on that ring; redraw a cell an
                # earlier bulldozer already took (k > 1 starts are distinct)
                while True:
                    r = randbelow(rng, b, R)
                    i = randbelow(rng, b, ring_len[r])
                    x = origin_x + ring_dx[r, i]
                    y = origin_y + ring_dy[r, i]
                    taken = False
                    for j in range(k):
                        if pos[b, j, 0] == x and pos[b, j, 1] == y:
                            taken = True
                    if not taken:
                        break
            pos[b, k, 0] = x
            pos[b, k, 1] = y
            if cell[b, y, x] == GRASS:
                grass -= 1
            cell[b, y, x] = DUG
            alive[b, k] = True
        n_burning[b] = 1
        n_grass[b] = grass
        contained[b] = False
        escaped[b] = border_origin
        done[b] = False
        steps[b] = 0


@numba.njit(cache=True)
def _fire_reaches_border(cell_b, stamp, gen, queue):
    """True when some burning cell is connected to a border cell through non-dug cells.

    Breadth-first search from every burning cell over cells that are not dug (burnt
    cells do not block, as in the implementation), stopping at the first border cell.
    ``stamp``/``gen`` mark visited cells without clearing a buffer per call.
    """
    N = cell_b.shape[0]
    head = 0
    tail = 0
    for y in range(N):
        for x in range(N):
            if cell_b[y, x] == BURNING:
                if y == 0 or x == 0 or y == N - 1 or x == N - 1:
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
            if ny == 0 or nx == 0 or ny == N - 1 or nx == N - 1:
                return True
            stamp[nc] = gen
            queue[tail] = nc
            tail += 1
    return False


@numba.njit(cache=True)
def _step_kernel(actions, cell, temp, fuel, pos, alive, n_burning, n_grass, contained, escaped,
                 done, steps, heat, threshold, max_cycles, priority, team,
                 r_contained, r_death, r_burnout, r_step,
                 rewards, died, terminated, truncated, newly_contained, burnt_out,
                 stamp, gen_counter, queue, ignited):
    B, N, _ = cell.shape
    K = pos.shape[1]
    inv_cells = 1.0 / (N * N)
    gen = gen_counter[0]
    for b in range(B):
        newly_contained[b] = False
        burnt_out[b] = False
        terminated[b] = False
        truncated[b] = False
        for k in range(K):
            rewards[b, k] = 0.0
            died[b, k] = False
        if done[b]:
            continue
        steps[b] += 1

        # 1-2. moves, digging, death
        any_death = False
        for k in range(K):
            if not alive[b, k]:
                continue
            a = actions[b, k]
            x = pos[b, k, 0] + (a == 2) - (a == 3)
            y = pos[b, k, 1] + (a == 1) - (a == 0)
            if x < 0 or y < 0 or x >= N or y >= N:
                continue  # off-grid: stay where it is
            pos[b, k, 0] = x
            pos[b, k, 1] = y
            c = cell[b, y, x]
            if c == BURNING:
                died[b, k] = True
                alive[b, k] = False
                any_death = True
            else:
                if c == GRASS:
                    n_grass[b] -= 1
                cell[b, y, x] = DUG

        # 3. fire update, synchronous over the cells burning now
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
                for d in range(4):
                    ny = y + (d == 1) - (d == 0)
                    nx = x + (d == 2) - (d == 3)
                    if ny < 0 or nx < 0 or ny >= N or nx >= N or cell[b, ny, nx] != GRASS:
                        continue
                    temp[b, ny, nx] += heat
                    if temp[b, ny, nx] > threshold:
                        cell[b, ny, nx] = _IGNITING
                        ignited[n_ign] = ny * N + nx
                        n_ign += 1
                        if ny == 0 or nx == 0 or ny == N - 1 or nx == N - 1:
                            escaped[b] = True
        for i in range(n_ign):
            c = ignited[i]
            cell[b, c // N, c % N] = BURNING
        nb += n_ign
        n_grass[b] -= n_ign
        n_burning[b] = nb

        # containment: only while it can still change
        nc = False
        if nb > 0 and not contained[b] and not escaped[b]:
            gen += 1
            if not _fire_reaches_border(cell[b], stamp, gen, queue):
                contained[b] = True
                nc = True
        newly_contained[b] = nc

        # 4. reward and termination
        is_out = nb == 0
        burnt_out[b] = is_out
        p = n_grass[b] * inv_cells
        n_alive = 0
        for k in range(K):
            if alive[b, k]:
                n_alive += 1
            elif not died[b, k]:
                continue  # dead before this step: no reward
            d = any_death if team else died[b, k]
            if priority:
                if nc:
                    r = r_contained
                elif d:
                    r = r_death
                elif is_out:
                    r = r_burnout * p
                else:
                    r = r_step
            else:
                r = 0.0
                if nc:
                    r += r_contained
                if d:
                    r += r_death
                if is_out:
                    r += r_burnout * p
                if not (nc or d or is_out):
                    r = r_step
            rewards[b, k] = r
        term = n_alive == 0 or is_out
        trunc = (not term) and max_cycles > 0 and steps[b] >= max_cycles
        terminated[b] = term
        truncated[b] = trunc
        done[b] = term or trunc
    gen_counter[0] = gen


@numba.njit(cache=True)
def _observe_kernel(cell, pos, alive, invert_dug, out):
    """out[b, k] = planes (self, burning, dug[, others]) for bulldozer k of env b."""
    B, N, _ = cell.shape
    K = pos.shape[1]
    C = out.shape[2]
    dug_on = np.int8(0) if invert_dug else np.int8(1)
    dug_off = np.int8(1) - dug_on
    for b in range(B):
        for k in range(K):
            o = out[b, k]
            for y in range(N):
                for x in range(N):
                    c = cell[b, y, x]
                    o[PLANE_SELF, y, x] = 0
                    o[PLANE_BURNING, y, x] = 1 if c == BURNING else 0
                    o[PLANE_DUG, y, x] = dug_on if c == DUG else dug_off
                    if C > 3:
                        o[PLANE_OTHERS, y, x] = 0
            if alive[b, k]:
                o[PLANE_SELF, pos[b, k, 1], pos[b, k, 0]] = 1
            if C > 3:
                for j in range(K):
                    if j != k and alive[b, j]:
                        o[PLANE_OTHERS, pos[b, j, 1], pos[b, j, 0]] = 1


@numba.njit(cache=True)
def _action_mask_kernel(cell, pos, alive, out):
    """out[b, k, a] = 1 where move a stays on the grid and does not enter fire."""
    B, N, _ = cell.shape
    K = pos.shape[1]
    for b in range(B):
        for k in range(K):
            for a in range(4):
                x = pos[b, k, 0] + (a == 2) - (a == 3)
                y = pos[b, k, 1] + (a == 1) - (a == 0)
                ok = alive[b, k] and 0 <= x < N and 0 <= y < N and cell[b, y, x] != BURNING
                out[b, k, a] = 1 if ok else 0


# --------------------------------------------------------------------------------------
# the batched core
# --------------------------------------------------------------------------------------
@dataclass
class StepResult:
    """What one batched step produced. Arrays are owned by the core and overwritten by
    the next step: copy what you keep."""

    rewards: np.ndarray          # (B, K) float64; 0 for bulldozers dead before the step
    terminated: np.ndarray       # (B,) bool: ended on this step (all dead or fire out)
    truncated: np.ndarray        # (B,) bool: hit max_cycles on this step
    died: np.ndarray             # (B, K) bool: entered fire on this step
    newly_contained: np.ndarray  # (B,) bool: containment reward paid on this step
    burnt_out: np.ndarray        # (B,) bool: no cell burns after this step


class FireCore:
    """B forest-fire environments with k bulldozers each, stepped together.

    Public state (read it, do not write it outside ``reset``/``step``):
    ``cell`` (B, N, N) int8 codes, ``temperature`` and ``fuel`` (B, N, N) float64,
    ``pos`` (B, k, 2) int64 (x, y), ``alive`` (B, k) bool, ``n_burning``, ``n_grass``,
    ``steps`` (B,) int64, ``contained`` (containment reward paid), ``escaped`` (a border
    cell has burned, so the fire can never be contained) and ``done`` (B,) bool.
    """

    def __init__(self, config: FireConfig, num_envs: int = 1, seed: int | None = None):
        if not isinstance(config, FireConfig):
            raise TypeError(f"config must be a FireConfig, got {type(config).__name__}")
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        self.config = config
        B, N, K = int(num_envs), config.grid_size, config.n_bulldozers
        self.num_envs, self.grid_size, self.n_bulldozers = B, N, K

        self.cell = np.zeros((B, N, N), np.int8)
        self.temperature = np.zeros((B, N, N), np.float64)
        self.fuel = np.zeros((B, N, N), np.float64)
        self.pos = np.zeros((B, K, 2), np.int64)
        self.alive = np.zeros((B, K), np.bool_)
        self.n_burning = np.zeros(B, np.int64)
        self.n_grass = np.zeros(B, np.int64)
        self.contained = np.zeros(B, np.bool_)
        self.escaped = np.zeros(B, np.bool_)
        self.done = np.ones(B, np.bool_)  # nothing to step before the first reset
        self.steps = np.zeros(B, np.int64)
        self.rng_state = np.zeros(B, np.uint64)
        self.seed(seed)

        radii = config.start_radii
        rings = [ring_cells(r) for r in radii]
        L = max(len(r) for r in rings)
        self._ring_dx = np.zeros((len(rings), L), np.int64)
        self._ring_dy = np.zeros((len(rings), L), np.int64)
        self._ring_len = np.array([len(r) for r in rings], np.int64)
        for i, ring in enumerate(rings):
            for j, (dx, dy) in enumerate(ring):
                self._ring_dx[i, j], self._ring_dy[i, j] = dx, dy

        self._result = StepResult(
            rewards=np.zeros((B, K), np.float64),
            terminated=np.zeros(B, np.bool_),
            truncated=np.zeros(B, np.bool_),
            died=np.zeros((B, K), np.bool_),
            newly_contained=np.zeros(B, np.bool_),
            burnt_out=np.zeros(B, np.bool_),
        )
        self._stamp = np.zeros(N * N, np.int64)  # BFS visit marks, see _fire_reaches_border
        self._gen = np.zeros(1, np.int64)
        self._queue = np.zeros(N * N, np.int64)
        self._ignited = np.zeros(N * N, np.int64)
        self._no_starts = np.zeros((B, K, 2), np.int64)
        self._all = np.ones(B, np.bool_)
        self._has_reset = False

    # -- seeding and reset -------------------------------------------------------------
    def seed(self, seed: int | None = None, mask: np.ndarray | None = None) -> None:
        """Seed env b's stream with ``seed + b`` (or fresh OS entropy when seed is None)."""
        idx = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        if seed is None:
            seed = int(np.random.SeedSequence().entropy % (2**63))
        for i, b in enumerate(idx):
            self.rng_state[b] = seed_to_state(int(seed) + i)

    def seed_each(self, seeds) -> None:
        """Seed every env with its own seed (length B)."""
        seeds = list(seeds)
        if len(seeds) != self.num_envs:
            raise ValueError(f"seeds: expected {self.num_envs} seeds, got {len(seeds)}")
        for b, s in enumerate(seeds):
            self.rng_state[b] = seed_to_state(int(s))

    def reset(self, mask: np.ndarray | None = None, starts: np.ndarray | None = None) -> None:
        """Start a new episode in the envs where ``mask`` is True (all when None).

        ``starts``: optional (B, k, 2) int array of (x, y) start cells; rows of envs not in
        ``mask`` are ignored. Start cells must be on the grid and not on the fire.
        """
        B, K, N = self.num_envs, self.n_bulldozers, self.grid_size
        mask = self._all if mask is None else np.asarray(mask, dtype=np.bool_)
        if mask.shape != (B,):
            raise ValueError(f"mask: expected shape ({B},), got {mask.shape}")
        if starts is None:
            use_starts = np.zeros(B, np.bool_)
            starts = self._no_starts
        else:
            starts = np.asarray(starts, dtype=np.int64)
            if starts.shape != (B, K, 2):
                raise ValueError(f"starts: expected shape ({B}, {K}, 2), got {starts.shape}")
            sel = starts[mask]
            if np.any(sel < 0) or np.any(sel >= N):
                raise ValueError(f"starts: every (x, y) must lie in 0..{N - 1}, got {sel.tolist()}")
            ox, oy = self.config.fire_origin
            if np.any((sel[..., 0] == ox) & (sel[..., 1] == oy)):
                raise ValueError(f"starts: a bulldozer cannot start on the fire at {(ox, oy)}")
            use_starts = mask.copy()
        cfg = self.config
        ox, oy = cfg.fire_origin
        _reset_kernel(mask, self.cell, self.temperature, self.fuel, self.pos, self.alive,
                      self.n_burning, self.n_grass, self.contained, self.escaped, self.done,
                      self.steps, self.rng_state, float(cfg.fuel),
                      float(cfg.ignition_threshold) + 1.0, ox, oy,
                      self._ring_dx, self._ring_dy, self._ring_len, use_starts, starts)
        self._has_reset = True

    # -- checkpoints ---------------------------------------------------------------------
    def state_dict(self) -> dict[str, np.ndarray]:
        """Copies of every array the core holds (state, random streams, scratch)."""
        return {k: v.copy() for k, v in vars(self).items() if isinstance(v, np.ndarray)}

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        """Restore :meth:`state_dict` output of a core with the same config and batch size."""
        arrays = {k: v for k, v in vars(self).items() if isinstance(v, np.ndarray)}
        for k, v in state.items():
            if k not in arrays or arrays[k].shape != np.shape(v):
                raise ValueError(f"core state {k!r} does not fit this core "
                                 f"({self.num_envs} envs, {self.config.grid_size}x{self.config.grid_size})")
        for k, v in state.items():
            np.copyto(arrays[k], v)
        self._has_reset = True

    # -- stepping ----------------------------------------------------------------------
    def step(self, actions) -> StepResult:
        """Advance every env that is not done by one step.

        ``actions``: (B, k) ints in 0..3 (or (B,) when k = 1); entries of dead bulldozers
        and of finished envs are ignored. Finished envs stay finished until ``reset``.
        """
        if not self._has_reset:
            raise RuntimeError("FireCore.step before the first reset(): call reset() first")
        a = np.asarray(actions)
        B, K = self.num_envs, self.n_bulldozers
        if a.shape == (B,) and K == 1:
            a = a.reshape(B, 1)
        if a.shape != (B, K):
            raise ValueError(f"actions: expected shape ({B}, {K}), got {a.shape}")
        if a.dtype.kind not in "iu":
            raise ValueError(f"actions must be integers in 0..3 (N, S, E, W), got dtype {a.dtype}")
        a = a.astype(np.int64, copy=False)
        bad = self.alive & ~self.done[:, None] & ((a < 0) | (a >= N_ACTIONS))
        if bad.any():
            raise ValueError(f"actions must be in 0..3 (N, S, E, W), got {a[bad].tolist()}")
        cfg = self.config
        res = self._result
        _step_kernel(a, self.cell, self.temperature, self.fuel, self.pos, self.alive,
                     self.n_burning, self.n_grass, self.contained, self.escaped, self.done,
                     self.steps, cfg.heat_per_step, float(cfg.ignition_threshold),
                     0 if cfg.max_cycles is None else int(cfg.max_cycles),
                     cfg.reward_mode == "priority", cfg.reward_sharing == "team",
                     float(cfg.contained_reward), float(cfg.death_reward),
                     float(cfg.burnout_reward), float(cfg.step_reward),
                     res.rewards, res.died, res.terminated, res.truncated,
                     res.newly_contained, res.burnt_out,
                     self._stamp, self._gen, self._queue, self._ignited)
        return res

    # -- views -------------------------------------------------------------------------
    def observe(self, out: np.ndarray | None = None) -> np.ndarray:
        """Observation planes, shape (B, k, C, N, N) int8 (C = 3, or 4 when k > 1)."""
        B, K, N, C = self.num_envs, self.n_bulldozers, self.grid_size, self.config.n_planes
        if out is None:
            out = np.empty((B, K, C, N, N), np.int8)
        _observe_kernel(self.cell, self.pos, self.alive, self.config.invert_dug_plane, out)
        return out

    def action_masks(self, out: np.ndarray | None = None) -> np.ndarray:
        """(B, k, 4) int8: 1 where the move stays on the grid and does not enter fire."""
        if out is None:
            out = np.empty((self.num_envs, self.n_bulldozers, N_ACTIONS), np.int8)
        _action_mask_kernel(self.cell, self.pos, self.alive, out)
        return out

    @property
    def undamaged_fraction(self) -> np.ndarray:
        """(B,) p = cells never burnt and never dug, over N²."""
        return self.n_grass / float(self.grid_size**2)

    @property
    def burning(self) -> np.ndarray:
        return self.cell == BURNING

    @property
    def burnt(self) -> np.ndarray:
        return self.cell == BURNT

    @property
    def dug(self) -> np.ndarray:
        return self.cell == DUG
