"""The batched forest-fire simulator: B environments stepped together.

:class:`FireCore` holds the state of B environments in arrays with a leading batch
axis and advances all of them in one call of the compiled kernels of
:mod:`ffire_marl.rules`, which implement every rule (``docs/environment.md``). Every
adapter (PettingZoo, Gymnasium, the vector env, the scripted agent, the learners) is a
view of it.

Randomness (start cells) comes from a per-environment counter-based stream
(splitmix64, :mod:`ffire_marl.rng`), so environment b of a batch behaves exactly as a
single environment seeded the same way, whatever the batch size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ffire_marl.config import EXTRA_PLANES, FireConfig, ring_cells
from ffire_marl.rng import stream_state
from ffire_marl.rules import (ACTION_DELTAS, BEARINGS, BLOCKED, BURNABLE, BURNING, BURNT,
                              DIAGONAL_HEAT, DUG, EAST, GRASS, N_ACTIONS, NORTH, PLANE_BURNING,
                              PLANE_DUG, PLANE_OTHERS, PLANE_SELF, SOUTH, TRAVERSABLE, WEST,
                              X_AGENT_0, Outcome, Rules, Scratch, State, action_mask_kernel,
                              observe_kernel, reset_kernel, step_kernel)
from ffire_marl.terrain import TERRAIN_CODES, lattice_size
from ffire_marl.views import recentre_kernel

__all__ = ["ACTION_DELTAS", "BLOCKED", "BURNING", "BURNT", "DUG", "EAST", "GRASS", "N_ACTIONS",
           "NORTH", "PLANE_BURNING", "PLANE_DUG", "PLANE_OTHERS", "PLANE_SELF", "SOUTH", "WEST",
           "FireCore", "StepResult"]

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
    houses: np.ndarray           # (B,) int64: houses that caught fire on this step


STATE_KEYS = State._fields
"""The arrays that are a core's whole state (:meth:`FireCore.state_dict`): the kernels'
``State``, field by field, under the names of the core's attributes."""
_OLD_KEYS = {"n_grass": "n_undamaged"}
"""State keys of checkpoints written before a rename, and their names now."""
_LATER_KEYS = ("kind", "fuel0", "threshold", "heat", "origins", "n_burnable", "houses_burnt",
               "hidden")
"""State a core of the paper's grass field can rebuild when a saved state lacks it."""


def wind_factors(config: FireConfig) -> np.ndarray:
    """(8,) heat multiplier per neighbour direction (rules.NEIGHBOURS): max(0, 1 + speed ·
    cos(bearing − wind direction)), diagonals x 1/√2; exactly 1 for every orthogonal
    direction without wind."""
    out = np.empty(8)
    for d, bearing in enumerate(BEARINGS):
        f = 1.0 + config.wind_speed * math.cos(math.radians(bearing - config.wind_direction))
        out[d] = max(0.0, f) * (DIAGONAL_HEAT if d >= 4 else 1.0)
    return out


def _rules(config: FireConfig) -> Rules:
    """The kernels' parameter struct for ``config``."""
    rings = [ring_cells(r) for r in config.start_radii]
    L = max(len(r) for r in rings)
    ring_dx = np.zeros((len(rings), L), np.int64)
    ring_dy = np.zeros((len(rings), L), np.int64)
    for i, ring in enumerate(rings):
        for j, (dx, dy) in enumerate(ring):
            ring_dx[i, j], ring_dy[i, j] = dx, dy
    N = config.grid_size
    fixed = config.terrain_map is not None
    t = config.ignition_temperature
    return Rules(
        kinds=config.kind_table(), burnable=BURNABLE, traversable=TRAVERSABLE,
        wind=wind_factors(config),
        n_dirs=8 if config.diagonal_spread else 4,
        start_temperature=math.nan if t is None else float(t),
        terrain=-1 if fixed else TERRAIN_CODES[config.terrain],
        fixed_map=np.asarray(config.terrain_map, np.int8) if fixed else np.zeros((N, N), np.int8),
        random_ignition=config.ignition == "random", n_fires=int(config.n_fires),
        margin=max(config.start_radii), ring_dx=ring_dx, ring_dy=ring_dy,
        ring_len=np.array([len(r) for r in rings], np.int64),
        max_cycles=0 if config.max_cycles is None else int(config.max_cycles),
        priority=config.reward_mode == "priority", team=config.reward_sharing == "team",
        several=config.n_bulldozers > 1,
        r_contained=float(config.contained_reward), r_death=float(config.death_reward),
        r_burnout=float(config.burnout_reward), r_step=float(config.step_reward),
        r_house=float(config.house_reward), invert_dug=bool(config.invert_dug_plane),
        hide_offgrid=bool(config.hide_after_offgrid_move),
        planes=_plane_codes(config),
    )


def _plane_codes(config: FireConfig) -> np.ndarray:
    """The kernel's code of every extra plane in order: ``EXTRA_PLANES``' index, and for
    the agent-id planes ``X_AGENT_0 + j`` (plane j is all ones in bulldozer j's view)."""
    codes = []
    for name in config.observation_planes:
        if name == "agent_id":
            codes += [X_AGENT_0 + j for j in range(config.n_bulldozers)]
        else:
            codes.append(EXTRA_PLANES.index(name))
    return np.array(codes, np.int64)


class FireCore:
    """B forest-fire environments with k bulldozers each, stepped together.

    Public state (read it, do not write it outside ``reset``/``step``):
    ``cell`` (B, N, N) int8 codes (``GRASS``: can burn and does not yet, ``BURNING``,
    ``BURNT``, ``DUG``, ``BLOCKED``: never burns), ``kind`` (B, N, N) int8 cell kinds
    (``config.KINDS``), ``temperature``, ``fuel``, ``fuel0`` (each cell's starting fuel),
    ``threshold`` and ``heat`` (B, N, N) float64, ``pos`` (B, k, 2) int64 (x, y),
    ``alive`` and ``hidden`` (B, k) bool (``hidden``: out of the observations, see
    ``FireConfig.hide_after_offgrid_move``), ``origins`` (B, fires, 2) the cells the fires
    started in, ``n_burning``, ``n_undamaged`` (cells that can burn and never burnt nor
    were dug; ``n_grass`` is its old name), ``n_burnable`` (cells that could burn at the
    start), ``houses_burnt``, ``steps`` (B,) int64, ``contained``
    (containment reward paid), ``escaped`` (a border cell has burned, so the fire can
    never be contained) and ``done`` (B,) bool.
    """

    def __init__(self, config: FireConfig, num_envs: int = 1, seed: int | None = None):
        if not isinstance(config, FireConfig):
            raise TypeError(f"config must be a FireConfig, got {type(config).__name__}")
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        B, N, K, F = int(num_envs), config.grid_size, config.n_bulldozers, config.n_fires
        self.num_envs, self.grid_size, self.n_bulldozers, self.n_fires = B, N, K, F
        self._config, self._rules = config, tuple(_rules(config))
        self._set_shapes()
        grid = lambda dtype: np.zeros((B, N, N), dtype)  # noqa: E731
        self.cell, self.kind = grid(np.int8), grid(np.int8)
        self.temperature, self.fuel, self.fuel0 = grid(np.float64), grid(np.float64), grid(np.float64)
        self.threshold, self.heat = grid(np.float64), grid(np.float64)
        self.pos = np.zeros((B, K, 2), np.int64)
        self.alive, self.hidden = np.zeros((B, K), np.bool_), np.zeros((B, K), np.bool_)
        self.origins = np.zeros((B, F, 2), np.int64)
        self.n_burning, self.n_undamaged = np.zeros(B, np.int64), np.zeros(B, np.int64)
        self.n_burnable, self.houses_burnt = np.zeros(B, np.int64), np.zeros(B, np.int64)
        self.contained, self.escaped = np.zeros(B, np.bool_), np.zeros(B, np.bool_)
        self.done = np.ones(B, np.bool_)  # nothing to step before the first reset
        self.steps = np.zeros(B, np.int64)
        self.rng_state = np.zeros(B, np.uint64)
        self.seed(seed)
        # the kernels' structs, as plain tuples of the same arrays (see rules.KERNEL)
        self._state = tuple(State(**{k: getattr(self, k) for k in State._fields}))
        self._result = StepResult(
            rewards=np.zeros((B, K), np.float64), terminated=np.zeros(B, np.bool_),
            truncated=np.zeros(B, np.bool_), died=np.zeros((B, K), np.bool_),
            newly_contained=np.zeros(B, np.bool_), houses=np.zeros(B, np.int64))
        self._outcome = tuple(Outcome(**{k: getattr(self._result, k) for k in Outcome._fields}))
        # search buffers and each env's last escape path (rules.update_containment), one
        # fire phase's ignitions and a generator's noise: scratch, not state
        cells = np.zeros(N * N, np.int64)
        self._scratch = Scratch(
            stamp=cells.copy(), gen=np.zeros(1, np.int64), queue=cells.copy(),
            parent=cells.copy(), escape=np.zeros((B, 4 * N), np.int64),
            escape_len=np.zeros(B, np.int64), ignited=cells.copy(), noise=np.zeros((N, N)),
            lattice=np.zeros(lattice_size(N)))
        self._scratch_tuple = tuple(self._scratch)
        self._no_starts = np.zeros((B, K, 2), np.int64)
        self._all = np.ones(B, np.bool_)
        self._has_reset = False

    @property
    def config(self) -> FireConfig:
        return self._config

    @config.setter
    def config(self, config: FireConfig) -> None:
        """Change the rules; the grid size, the bulldozers and the fires must stay."""
        shape = (config.grid_size, config.n_bulldozers, config.n_fires)
        if shape != (self.grid_size, self.n_bulldozers, self.n_fires):
            raise ValueError("a core's grid_size, n_bulldozers and n_fires cannot change")
        self._config = config
        self._rules = tuple(_rules(config))
        self._set_shapes()
        self._forget_searches()  # a kept escape may not hold under other rules

    def _set_shapes(self) -> None:
        """The shapes of the observations and of the global planes under the config."""
        cfg, B, K, N = self._config, self.num_envs, self.n_bulldozers, self.grid_size
        self._obs_shape = (B, K) + cfg.observation_shape
        self._grid_shape = (B, K, len(cfg.global_plane_names), N, N)
        self._radius = (cfg.view_size - 1) // 2
        self._grid_planes: np.ndarray | None = None  # the egocentric view's global planes

    def _forget_searches(self) -> None:
        self._scratch.stamp[:] = 0  # visit marks must lie below the search generation
        self._scratch.gen[0] = 0
        self._scratch.escape_len[:] = 0

    # -- seeding and reset -------------------------------------------------------------
    def seed(self, seed: int | None = None, mask: np.ndarray | None = None) -> None:
        """Seed env b's stream with ``seed + b`` (or fresh OS entropy when seed is None)."""
        idx = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        if seed is None:
            seed = int(np.random.SeedSequence().entropy % (2**63))
        for i, b in enumerate(idx):
            self.rng_state[b] = stream_state(int(seed) + i)

    def seed_each(self, seeds) -> None:
        """Seed every env with its own seed (length B)."""
        seeds = list(seeds)
        if len(seeds) != self.num_envs:
            raise ValueError(f"seeds: expected {self.num_envs} seeds, got {len(seeds)}")
        for b, s in enumerate(seeds):
            self.rng_state[b] = stream_state(int(s))

    def reset(self, mask: np.ndarray | None = None, starts: np.ndarray | None = None) -> None:
        """Start a new episode in the envs where ``mask`` is True (all when None).

        ``starts``: optional (B, k, 2) int array of (x, y) start cells; rows of envs not in
        ``mask`` are ignored. Start cells must be on the grid and not on the fire.
        """
        B = self.num_envs
        mask = self._all if mask is None else np.asarray(mask, dtype=np.bool_)
        if mask.shape != (B,):
            raise ValueError(f"mask: expected shape ({B},), got {mask.shape}")
        if starts is None:
            use_starts, starts = np.zeros(B, np.bool_), self._no_starts
        else:
            starts = self._check_starts(starts, mask)
            use_starts = mask.copy()
        reset_kernel(mask, self._state, self._rules, use_starts, starts, self._scratch_tuple)
        self._has_reset = True
        if use_starts.any():
            self._check_start_cells(use_starts)

    def _check_starts(self, starts, mask: np.ndarray) -> np.ndarray:
        B, K, N = self.num_envs, self.n_bulldozers, self.grid_size
        starts = np.asarray(starts, dtype=np.int64)
        if starts.shape != (B, K, 2):
            raise ValueError(f"starts: expected shape ({B}, {K}, 2), got {starts.shape}")
        sel = starts[mask]
        if np.any(sel < 0) or np.any(sel >= N):
            raise ValueError(f"starts: every (x, y) must lie in 0..{N - 1}, got {sel.tolist()}")
        ox, oy = self.config.fire_origin
        if self.config.ignition == "center" and np.any((sel[..., 0] == ox) & (sel[..., 1] == oy)):
            raise ValueError(f"starts: a bulldozer cannot start on the fire at {(ox, oy)}")
        return starts

    def _check_start_cells(self, envs: np.ndarray) -> None:
        """Given start cells must be enterable and not burn on the map just drawn."""
        b, k = np.nonzero(envs[:, None] & np.ones(self.n_bulldozers, np.bool_))
        x, y = self.pos[b, k, 0], self.pos[b, k, 1]
        bad = (self.cell[b, y, x] == BURNING) | ~TRAVERSABLE[self.kind[b, y, x]]
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"starts: env {int(b[i])}'s bulldozer {int(k[i])} cannot start at "
                             f"{(int(x[i]), int(y[i]))}: the cell burns or cannot be entered; "
                             f"reset again")

    # -- checkpoints ---------------------------------------------------------------------
    def state_dict(self) -> dict[str, np.ndarray]:
        """Copies of the arrays that are the core's state, random streams included."""
        return {k: getattr(self, k).copy() for k in STATE_KEYS}

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        """Restore :meth:`state_dict` output of a core with the same config and batch size.

        Keys that start with ``_`` (scratch buffers some checkpoints hold) are ignored; old
        key names (``n_grass``) are read as their new ones. A state saved before the
        terrain existed lacks the per-cell arrays: on the paper's grass field they are
        rebuilt (a grass map, the fire at the centre).
        """
        state = {_OLD_KEYS.get(k, k): v for k, v in state.items() if not k.startswith("_")}
        missing = [k for k in _LATER_KEYS if k not in state]
        if missing and set(state) | set(_LATER_KEYS) == set(STATE_KEYS):
            state = self._with_grass_field(state, missing)
        fits = set(state) == set(STATE_KEYS) and all(
            getattr(self, k).shape == np.shape(v) for k, v in state.items())
        if not fits:
            raise ValueError(f"core state with keys {sorted(state)} does not fit this core "
                             f"({self.num_envs} envs, {self.grid_size}x{self.grid_size}, "
                             f"{self.n_bulldozers} bulldozers)")
        for k, v in state.items():
            np.copyto(getattr(self, k), v)
        self._forget_searches()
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
        step_kernel(a, self._state, self._rules, self._outcome, self._scratch_tuple)
        return self._result

    # -- views -------------------------------------------------------------------------
    def observe(self, out: np.ndarray | None = None) -> np.ndarray:
        """Observations, shape (B, k) + ``config.observation_shape``, int8: the global
        planes (C, N, N) (C = 3, or 4 when k > 1, + extras), or with
        ``observation_view="egocentric"`` those re-centred on each bulldozer
        (:mod:`ffire_marl.views`)."""
        if self._config.observation_view == "global":
            return self.observe_global(out)
        out = self._out(out, self._obs_shape)
        if self._grid_planes is None:
            self._grid_planes = np.empty(self._grid_shape, np.int8)
        observe_kernel(self._state, self._rules, self._grid_planes)
        recentre_kernel(self._grid_planes, self.pos, self._radius, out)
        return out

    def observe_global(self, out: np.ndarray | None = None) -> np.ndarray:
        """The global view's planes, (B, k, C, N, N) int8 over ``config.global_plane_names``,
        whatever ``observation_view`` is (the centralised state reads its map from them)."""
        out = self._out(out, self._grid_shape)
        observe_kernel(self._state, self._rules, out)
        return out

    @staticmethod
    def _out(out: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
        """``out``, checked to be an int8 array of ``shape``, or a new one."""
        if out is None:
            return np.empty(shape, np.int8)
        if out.shape != shape or out.dtype != np.int8:
            raise ValueError(f"out: expected an int8 array of shape {shape}, got "
                             f"{out.dtype} {out.shape}")
        return out

    def action_masks(self, out: np.ndarray | None = None) -> np.ndarray:
        """(B, k, 4) int8: 1 for the moves the action mask allows (``docs/environment.md``,
        "Action mask")."""
        if out is None:
            out = np.empty((self.num_envs, self.n_bulldozers, N_ACTIONS), np.int8)
        action_mask_kernel(self._state, self._rules, out)
        return out

    @property
    def undamaged_fraction(self) -> np.ndarray:
        """(B,) p = cells that can burn and never burnt nor were dug, over the cells that
        could burn at the start (N² on the paper's grass field)."""
        return self.n_undamaged / self.n_burnable

    @property
    def n_grass(self) -> np.ndarray:
        """The old name of ``n_undamaged`` (it counts trees and houses too)."""
        return self.n_undamaged

    def _with_grass_field(self, state: dict, missing: list[str]) -> dict:
        cfg = self.config
        if cfg.terrain != "uniform" or cfg.terrain_map is not None or cfg.ignition != "center":
            raise ValueError(f"core state lacks {missing}, which a core of this terrain "
                             f"and ignition cannot rebuild")
        B, N = self.num_envs, self.grid_size
        fuel, thresh, heat = cfg.kind_table()[0]
        filled = dict(kind=np.zeros((B, N, N), np.int8), fuel0=np.full((B, N, N), fuel),
                      threshold=np.full((B, N, N), thresh), heat=np.full((B, N, N), heat),
                      origins=np.tile(np.array(cfg.fire_origin, np.int64), (B, 1, 1)),
                      n_burnable=np.full(B, N * N, np.int64), houses_burnt=np.zeros(B, np.int64),
                      hidden=np.zeros((B, self.n_bulldozers), np.bool_))
        return {**{k: filled[k] for k in missing}, **state}
