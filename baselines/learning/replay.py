"""Per-run experience replay for R stacked runs, with demonstration prefill.

Each run has its own buffer of transitions ``(s, a, r, s', a', done)``; ``a'`` is the
action actually taken in ``s'`` (SARSA's target needs it; Q-learning ignores it).
All R buffers live in shared arrays with a leading run axis, so adding one transition
per run and gathering one minibatch per run are single vectorised calls.

Capacity (the implementation's behaviour is the default, ``mode="implementation"``):

* without demonstrations, a FIFO of ``capacity`` (20,000) transitions;
* with demonstrations, the authors' code replaced the buffer by an *unbounded* deque
  before prefilling it, so nothing is ever evicted: the buffer starts with every demo
  transition (~35k for 1000 demos on 10x10) and grows by one transition per step;
* ``mode="bounded"``: always a FIFO of ``capacity`` (a prefill larger than the
  capacity keeps its newest ``capacity`` transitions; later steps evict the oldest,
  demonstrations first);
* ``mode="demos-kept"`` (DQfD's replay): the prefilled demonstrations stay for good, and
  the run's own transitions are a FIFO of ``capacity`` beside them; sampling draws
  uniformly over all of them, demonstrations and own.

Demonstrations: the transitions a run was prefilled with are its oldest, so the ones
still held are always the first :meth:`StackedReplay.held_demos` of its logical order
(0 = oldest; in every mode), and a batch built with ``demo_flags=True`` learns which of
its rows they are (``Batch.demo``, for DQfD's large-margin loss).

n-step transitions (``n_step`` = n > 1, a learner with ``LearnerConfig.n_step`` n): a
transition ``(s_t, a_t, R, s_{t+j}, a_{t+j}, done)`` spans j <= n env steps, R =
Σ_{i<j} γ^i r_{t+i} the discounted reward over them (the caller sums it), s', a' and the
s' mask those of step t + j, done whether its last step was terminal; ``add``
and ``prefill`` take each transition's j (``boot_steps``, 1..n) and a batch built with
``n_step`` n gathers it (``Batch.boot_steps``), for the target r + (1 − done) γ^j boot.
With n = 1 nothing more is stored (and ``boot_steps``, when given, must be all 1).

Storage: observations are binary planes, stored bit-packed (``np.packbits`` over the
flattened 3N² values, 38 bytes instead of 300 on 10x10), which keeps the unbounded
buffers of 10 runs (several hundred thousand transitions each) in a few hundred MB and
makes checkpoints cheap. Minibatches are drawn *without replacement* (the authors used
``random.sample``) by Floyd's algorithm, and gathered and unpacked by one compiled
kernel straight into preallocated float32 tensors.

Joint transitions (``agents`` = K > 1, the VDN learner's): one transition per env step
per run holds the K bulldozers' observations (each bit-packed on its own), actions and
next actions, the team's reward and done, and two alive masks (whose step it is; who
still plays in s'). The same sampling draws m joint transitions per run and unpacks
them into mK per-bulldozer rows.

Action masks (``masks=True``, a masked learner's): every transition also keeps the
mask of s' (each agent's 4 bits packed into one byte, like the planes), which
Q-learning's masked target maximises over; a minibatch gathers it by the indices the
sampling kernel drew, so an unmasked replay draws and stores exactly what it always did.

Randomness: :class:`RunStreams` gives every run its own counter-based stream
(:mod:`ffire_marl.rng`, one 64-bit state per run), so run r's draws never depend on the others.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import torch

from baselines.learning.config import REPLAY_MODES
from ffire_marl.core import N_ACTIONS
from ffire_marl.rng import randbelow, stream_state, uniform


# --------------------------------------------------------------------------------------
# per-run random streams
# --------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _eps_greedy_kernel(state, eps, greedy, mask, n_actions, out):
    for r in range(state.shape[0]):
        if not mask[r]:
            continue
        # the authors: greedy if uniform(0, 1) > eps, else a uniformly random action
        if uniform(state, r) > eps[r]:
            out[r] = greedy[r]
        else:
            out[r] = randbelow(state, r, n_actions)


@numba.njit(cache=True)
def _masked_eps_greedy_kernel(state, eps, greedy, mask, allowed, out):
    """As ``_eps_greedy_kernel``, exploring uniformly among the moves ``allowed[r]``
    allows (all of them when it allows none); ``greedy`` is already the best allowed."""
    n_actions = allowed.shape[1]
    for r in range(state.shape[0]):
        if not mask[r]:
            continue
        if uniform(state, r) > eps[r]:
            out[r] = greedy[r]
            continue
        n = 0
        for a in range(n_actions):
            if allowed[r, a]:
                n += 1
        if n == 0:
            out[r] = randbelow(state, r, n_actions)
            continue
        j = randbelow(state, r, n)
        for a in range(n_actions):
            if allowed[r, a]:
                if j == 0:
                    out[r] = a
                    break
                j -= 1


class RunStreams:
    """One splitmix64 stream per run; ``state`` (R,) uint64 is the whole RNG state."""

    def __init__(self, seeds):
        self.state = np.array([stream_state(s) for s in seeds], dtype=np.uint64)

    def eps_greedy(self, greedy: np.ndarray, eps: np.ndarray, mask: np.ndarray,
                   out: np.ndarray, n_actions: int = N_ACTIONS,
                   allowed: np.ndarray | None = None) -> np.ndarray:
        """ε-greedy over runs: ``out[r]`` for runs in ``mask`` (others untouched); with
        ``allowed`` (R, n_actions) bool, the action masks, exploring among the allowed
        moves only (any move in a row that allows none)."""
        eps = np.ascontiguousarray(eps, np.float64)
        greedy = np.ascontiguousarray(greedy, np.int64)
        if allowed is None:
            _eps_greedy_kernel(self.state, eps, greedy, mask, n_actions, out)
        else:
            allowed = np.ascontiguousarray(allowed, np.bool_)
            if allowed.shape != (len(self.state), n_actions):
                raise ValueError(f"allowed must be ({len(self.state)}, {n_actions}), got "
                                 f"{allowed.shape}")
            _masked_eps_greedy_kernel(self.state, eps, greedy, mask, allowed, out)
        return out


# --------------------------------------------------------------------------------------
# sampling kernel
# --------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _floyd(state, r, n, m, out_idx):
    """out_idx[r, :m] = a uniform m-subset of range(n), drawn from run r's stream
    (Floyd's algorithm: m draws, no rejection)."""
    k = 0
    for j in range(n - m, n):
        t = randbelow(state, r, j + 1)
        dup = False
        for q in range(k):
            if out_idx[r, q] == t:
                dup = True
                break
        out_idx[r, k] = j if dup else t
        k += 1


@numba.njit(cache=True)
def _unpack_rows(scratch, out_x, r):
    """out_x[r, q] = the D bits of packed row scratch[q], as float 0/1."""
    D = out_x.shape[2]
    full = D >> 3
    for q in range(scratch.shape[0]):
        for j in range(full):
            b = scratch[q, j]
            base = j << 3
            for k in range(8):
                out_x[r, q, base + k] = np.float32((b >> (7 - k)) & 1)
        for i in range(full << 3, D):
            out_x[r, q, i] = np.float32((scratch[q, i >> 3] >> (7 - (i & 7))) & 1)


@numba.njit(cache=True)
def _slot(i, fixed, start, mod):
    """The slot of logical transition i (0 = oldest): the first ``fixed`` (demonstrations
    kept for good, ``demos-kept``) at slots 0.., the rest a ring of ``mod`` slots after
    them whose oldest is at offset ``start`` (fixed = 0: slot (start + i) % mod)."""
    if i < fixed:
        return i
    return fixed + (start + i - fixed) % mod


@numba.njit(cache=True)
def _sample_kernel(state, sizes, starts, mods, fixed, mask, m, s_bits, s2_bits, act, rew, act2,
                   done, alive, alive2, out_x, out_a, out_r, out_a2, out_nd, out_alive,
                   out_alive2, out_idx):
    """For every run in ``mask``: m distinct uniform indices (Floyd), gathered/unpacked.

    Logical transition i of run r (0 = oldest) is stored at slot
    ``_slot(i, fixed[r], starts[r], mods[r])``.
    A transition holds K = s_bits.shape[2] agents' rows (K = 1: one bulldozer's);
    agent j of sampled transition q is row q·K + j: out_x[r, :mK] = s, out_x[r, mK:] = s'
    (float 0/1), out_a, out_a2 and (when ``alive`` has slots) the alive masks likewise.
    """
    R = state.shape[0]
    K, nb = s_bits.shape[2], s_bits.shape[3]
    masks = alive.shape[1] > 0
    rows = m * K
    scratch = np.empty((2 * rows, nb), np.uint8)
    for r in range(R):
        if not mask[r]:
            continue
        _floyd(state, r, sizes[r], m, out_idx)
        # first touch every sampled row (independent loads: the cache misses overlap),
        # then unpack from the small contiguous copy
        for q in range(m):
            slot = _slot(out_idx[r, q], fixed[r], starts[r], mods[r])
            out_r[r, q] = rew[r, slot]
            out_nd[r, q] = 0.0 if done[r, slot] else 1.0
            for i in range(K):
                row = q * K + i
                out_a[r, row] = act[r, slot, i]
                out_a2[r, row] = act2[r, slot, i]
                if masks:
                    out_alive[r, row] = 1.0 if alive[r, slot, i] else 0.0
                    out_alive2[r, row] = 1.0 if alive2[r, slot, i] else 0.0
                for j in range(nb):
                    scratch[row, j] = s_bits[r, slot, i, j]
                    scratch[rows + row, j] = s2_bits[r, slot, i, j]
        _unpack_rows(scratch, out_x, r)


@numba.njit(cache=True)
def _gather_masks_kernel(starts, mods, fixed, mask, idx, m2_bits, out):
    """out[r, q·K + i, a] = bit a of the packed s' mask of agent i of the transition
    ``idx[r, q]`` drew, for every run in ``mask`` (the slots as in ``_sample_kernel``)."""
    K, A = m2_bits.shape[2], out.shape[2]
    for r in range(idx.shape[0]):
        if not mask[r]:
            continue
        for q in range(idx.shape[1]):
            slot = _slot(idx[r, q], fixed[r], starts[r], mods[r])
            for i in range(K):
                b = m2_bits[r, slot, i]
                for a in range(A):
                    out[r, q * K + i, a] = (b >> (7 - a)) & 1 == 1


_NO_MASK = np.zeros((0, 0, 1), np.bool_)
_NO_MASK_OUT = np.zeros((0, 0), np.float32)


class StackedReplay:
    """R replay buffers (one per run) of transitions over ``obs_dim`` binary inputs.

    Storage is shared: ``slots >= capacity`` rows per run. A bounded run is a ring over
    the first ``capacity`` slots; an unbounded run uses slots 0, 1, 2, ... and the
    storage grows (for all runs) when one of them needs more. A ``demos-kept`` run holds
    its ``demos[r]`` demonstrations at slots ``[0, demos[r])`` and a ring of ``capacity``
    slots after them.

    ``agents`` > 1 makes every transition a *joint* one (VDN): the K agents'
    observations, actions and next actions (an agent axis after the slot axis), one
    reward and one done for the team, and two alive masks, ``alive`` (the agents whose
    step it is) and ``alive2`` (those still playing in s'). ``agents=1`` is the
    per-bulldozer buffer, with no agent axis and no masks.

    ``masks=True`` keeps the action mask of s' too (``m2``, one packed byte per agent).

    ``n_step`` = n > 1 keeps each transition's bootstrap distance j in 1..n too
    (``steps``, one byte per transition; module doc, "n-step transitions").
    """

    def __init__(self, n_runs: int, obs_dim: int, capacity: int = 20000,
                 mode: str = "implementation", agents: int = 1, masks: bool = False,
                 n_step: int = 1):
        if mode not in REPLAY_MODES:
            raise ValueError(f"replay mode must be one of {REPLAY_MODES}, got {mode!r}")
        if capacity < 1:
            raise ValueError(f"replay capacity must be >= 1, got {capacity}")
        if agents < 1:
            raise ValueError(f"agents must be >= 1, got {agents}")
        if not 1 <= int(n_step) <= 255:  # j is stored in one byte
            raise ValueError(f"n_step must be in 1..255, got {n_step}")
        self.n_runs, self.obs_dim, self.capacity, self.mode = n_runs, obs_dim, capacity, mode
        self.agents = int(agents)
        self.masks = bool(masks)
        self.n_step = int(n_step)
        self.n_bytes = (obs_dim + 7) // 8
        self.unbounded = np.zeros(n_runs, np.bool_)  # set by prefill (implementation mode)
        self.count = np.zeros(n_runs, np.int64)      # transitions ever added
        self.demos = np.zeros(n_runs, np.int64)      # of them, prefilled (and kept) demos
        self._alloc(capacity)

    # -- storage -------------------------------------------------------------------------
    @property
    def joint(self) -> bool:
        return self.agents > 1

    @property
    def _KEYS(self) -> tuple[str, ...]:
        keys = ("s", "s2", "a", "r", "a2", "done")
        keys += ("alive", "alive2") if self.joint else ()
        keys += ("m2",) if self.masks else ()
        return keys + ("steps",) if self.n_step > 1 else keys

    def _alloc(self, slots: int) -> None:
        R, nb = self.n_runs, self.n_bytes
        per = (self.agents,) if self.joint else ()  # the agent axis, joint buffers only
        self.s = np.zeros((R, slots, *per, nb), np.uint8)
        self.s2 = np.zeros((R, slots, *per, nb), np.uint8)
        self.a = np.zeros((R, slots, *per), np.int64)
        self.r = np.zeros((R, slots), np.float32)
        self.a2 = np.zeros((R, slots, *per), np.int64)
        self.done = np.zeros((R, slots), np.bool_)
        if self.joint:
            self.alive = np.zeros((R, slots, *per), np.bool_)
            self.alive2 = np.zeros((R, slots, *per), np.bool_)
        if self.masks:  # s' mask, bit-packed: one byte per agent
            self.m2 = np.zeros((R, slots, *per), np.uint8)
        if self.n_step > 1:  # the bootstrap distance j of an n-step transition
            self.steps = np.zeros((R, slots), np.uint8)
        # the sampling kernel's layout, an agent axis always: views, cut once per storage
        K = self.agents
        self._kernel_arrays = (self.s.reshape(R, slots, K, nb), self.s2.reshape(R, slots, K, nb),
                               self.a.reshape(R, slots, K), self.r, self.a2.reshape(R, slots, K),
                               self.done) + ((self.alive, self.alive2) if self.joint
                                             else (_NO_MASK, _NO_MASK))
        if self.masks:
            self._m2_kernel = self.m2.reshape(R, slots, K)

    @property
    def slots(self) -> int:
        return self.s.shape[1]

    def _grow(self, need: int) -> None:
        old = self.slots
        if need <= old:
            return
        arrays = {k: getattr(self, k) for k in self._KEYS}
        grown = int(old * 1.5)
        if self.mode == "demos-kept":  # no run ever needs more than its demos + capacity
            grown = min(grown, int(self.demos.max()) + self.capacity)
        self._alloc(max(need, grown))
        for k, v in arrays.items():
            getattr(self, k)[:, :old] = v

    def sizes(self) -> np.ndarray:
        """(R,) transitions currently held per run."""
        if self.mode == "demos-kept":
            return self.demos + np.minimum(self.count - self.demos, self.capacity)
        return np.where(self.unbounded, self.count, np.minimum(self.count, self.capacity))

    def held_demos(self) -> np.ndarray:
        """(R,) demonstrations still held per run: logical transitions ``[0, n)``.

        They are a run's oldest transitions: never evicted when unbounded or kept
        (``demos-kept``), evicted first in a FIFO (``bounded``)."""
        if self.mode == "demos-kept":
            return self.demos.copy()
        return np.maximum(self.demos - (self.count - self.sizes()), 0)

    def _fixed(self) -> np.ndarray:
        """(R,) leading slots outside the ring (the kept demonstrations of ``demos-kept``)."""
        return self.demos if self.mode == "demos-kept" else np.zeros(self.n_runs, np.int64)

    def _starts(self) -> np.ndarray:
        """(R,) offset of each run's oldest transition in its ring."""
        if self.mode == "demos-kept":
            own = self.count - self.demos
            return np.where(own > self.capacity, own % self.capacity, 0).astype(np.int64)
        wrapped = ~self.unbounded & (self.count > self.capacity)
        return np.where(wrapped, self.count % self.capacity, 0).astype(np.int64)

    def _mods(self) -> np.ndarray:
        """(R,) ring length per run (bounded, demos-kept: capacity; unbounded: all slots)."""
        return np.where(self.unbounded, self.slots, self.capacity).astype(np.int64)

    def logical_slots(self, run: int, idx=None) -> np.ndarray:
        """The storage slots of run ``run``'s logical transitions ``idx`` (default: all it
        holds, oldest first; demos-kept: the demonstrations, then its own)."""
        idx = np.arange(int(self.sizes()[run])) if idx is None else np.asarray(idx, np.int64)
        fixed, start, mod = self._fixed()[run], self._starts()[run], self._mods()[run]
        return np.where(idx < fixed, idx, fixed + (start + idx - fixed) % mod)

    def _next_slots(self, runs: np.ndarray) -> np.ndarray:
        """The slot the next transition of each of ``runs`` goes to."""
        if self.mode == "demos-kept":
            d = self.demos[runs]
            return d + (self.count[runs] - d) % self.capacity
        return np.where(self.unbounded, self.count, self.count % self.capacity)[runs]

    # -- filling -------------------------------------------------------------------------
    @staticmethod
    def pack(obs: np.ndarray) -> np.ndarray:
        """(..., obs_dim) 0/1 values -> (..., n_bytes) packed bits."""
        return np.packbits(np.asarray(obs).astype(np.bool_, copy=False), axis=-1)

    def _rows(self, obs, n: int) -> np.ndarray:
        """``n`` transitions' observations as (n, obs_dim), or (n, K, obs_dim) joint."""
        return np.asarray(obs).reshape((n, self.agents, -1) if self.joint else (n, -1))

    @staticmethod
    def pack_masks(masks: np.ndarray) -> np.ndarray:
        """(..., 4) action masks -> (...,) one byte each (bit 7 - a: move a allowed)."""
        return np.packbits(np.asarray(masks).astype(np.bool_, copy=False), axis=-1)[..., 0]

    def _next_masks(self, next_masks) -> tuple:
        """The s' masks a masked replay needs (and an unmasked one refuses)."""
        if self.masks != (next_masks is not None):
            raise ValueError("a masked replay (masks=True) stores the action mask of s' with "
                             "every transition, an unmasked one none")
        return () if next_masks is None else (np.asarray(next_masks),)

    def _masks(self, alive, alive2) -> tuple:
        """The alive masks a joint buffer needs (and a per-bulldozer one refuses)."""
        if self.joint != (alive is not None and alive2 is not None):
            raise ValueError("a joint replay (agents > 1) stores alive masks with every "
                             "transition, a per-bulldozer one none")
        return () if alive is None else (np.asarray(alive), np.asarray(alive2))

    def _boot_steps(self, boot_steps, n: int) -> tuple:
        """The bootstrap distances an n-step replay stores (module doc): required and
        checked (1..n_step) for ``n_step`` > 1; at n_step 1 optional, all 1, not stored."""
        if boot_steps is None:
            if self.n_step > 1:
                raise ValueError(f"an n-step replay (n_step={self.n_step}) stores every "
                                 "transition's bootstrap distance: pass boot_steps (1..n)")
            return ()
        j = np.asarray(boot_steps)
        if j.shape != (n,) or not np.issubdtype(j.dtype, np.integer):
            raise ValueError(f"boot_steps must be {n} integers, got {j.dtype} {j.shape}")
        if n and (j.min() < 1 or j.max() > self.n_step):
            raise ValueError(f"boot_steps must lie in 1..{self.n_step} (the replay's n_step), "
                             f"got {int(j.min())}..{int(j.max())}")
        return (j.astype(np.uint8),) if self.n_step > 1 else ()

    def prefill(self, run: int, obs, actions, rewards, next_obs, next_actions, dones,
                alive=None, alive2=None, next_masks=None, boot_steps=None) -> None:
        """Put demonstration transitions into run ``run``'s (empty) buffer (joint ones,
        with their masks, for ``agents`` > 1; with ``next_masks`` (T, [K,] 4), the s'
        action masks of a masked replay; with ``boot_steps`` (T,) ints in 1..n, each
        n-step transition's bootstrap distance j, an ``n_step`` > 1 replay's).

        In ``implementation`` mode the run's buffer becomes unbounded (the authors'
        ``deque()`` without ``maxlen``); in ``bounded`` mode only the newest
        ``capacity`` transitions are kept; in ``demos-kept`` mode all are, for good.
        The run's :meth:`held_demos` counts them.
        """
        if self.count[run] != 0:
            raise ValueError(f"run {run}: prefill needs an empty buffer")
        masks = self._masks(alive, alive2) + self._next_masks(next_masks)
        T = len(actions)
        masks += self._boot_steps(boot_steps, T)
        if T == 0:
            return
        obs, next_obs = self._rows(obs, T), self._rows(next_obs, T)
        if obs.shape[-1] != self.obs_dim:
            raise ValueError(f"demonstration observations have {obs.shape[-1]} values, "
                             f"the network expects {self.obs_dim}")
        first = 0
        if self.mode == "implementation":
            self.unbounded[run] = True
            self._grow(T + 1)
        elif self.mode == "demos-kept":
            self._grow(T + 1)
        elif T > self.capacity:
            first = T - self.capacity
        n = T - first
        sl = slice(first, T)
        values = (obs, next_obs, actions, rewards, next_actions, dones) + masks
        for key, v in zip(self._KEYS, values):
            v = np.asarray(v)[sl]
            if key in ("s", "s2"):
                v = self.pack(v)
            elif key == "m2":
                v = self.pack_masks(v)
            getattr(self, key)[run, :n] = v
        self.count[run] = self.demos[run] = n

    def add(self, mask: np.ndarray, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray,
            next_obs: np.ndarray, next_actions: np.ndarray, dones: np.ndarray,
            alive: np.ndarray | None = None, alive2: np.ndarray | None = None,
            next_masks: np.ndarray | None = None, boot_steps: np.ndarray | None = None) -> None:
        """One transition for every run in ``mask``; arrays have a leading run axis R
        (joint: observations (R, K, ...), actions and masks (R, K), reward and done (R,);
        ``next_masks`` (R, [K,] 4), a masked replay's; ``boot_steps`` (R,) ints in 1..n,
        the bootstrap distance j of each n-step transition, an ``n_step`` > 1 replay's:
        module doc)."""
        masks = self._masks(alive, alive2)
        nm = self._next_masks(next_masks)
        runs = np.flatnonzero(mask)
        steps = self._boot_steps(None if boot_steps is None else np.asarray(boot_steps)[runs],
                                 len(runs))
        if len(runs) == 0:
            return
        slot = self._next_slots(runs)
        need = int(slot.max()) + 1
        if need > self.slots:
            self._grow(need)
        values = (self.pack(self._rows(obs[runs], len(runs))),
                  self.pack(self._rows(next_obs[runs], len(runs))),
                  actions[runs], rewards[runs], next_actions[runs], dones[runs])
        values += tuple(m[runs] for m in masks) + tuple(self.pack_masks(m[runs]) for m in nm)
        values += steps
        for key, v in zip(self._KEYS, values):
            getattr(self, key)[runs, slot] = v
        self.count[runs] += 1

    # -- sampling ------------------------------------------------------------------------
    def sample_into(self, streams: RunStreams, mask: np.ndarray, batch: "Batch") -> None:
        """Draw ``batch.size`` distinct transitions for every run in ``mask`` into ``batch``
        (with the s' masks, bootstrap distances and demonstration flags it has room for)."""
        sizes = self.sizes()
        if np.any(sizes[mask] < batch.size):
            raise ValueError("a run in the mask holds fewer transitions than the batch size")
        if batch.agents != self.agents:
            raise ValueError(f"a batch of {batch.agents} agent(s) per transition cannot be "
                             f"drawn from a replay of {self.agents}")
        if (self.n_step > 1) != (batch.boot_steps is not None):
            raise ValueError(f"an n-step replay needs a batch of the same n_step and a one-step "
                             f"one a one-step batch (replay n_step={self.n_step}, the batch "
                             f"{'has' if batch.boot_steps is not None else 'has no'} boot_steps)")
        out_masks = ((batch.alive_np, batch.alive2_np) if self.joint
                     else (_NO_MASK_OUT, _NO_MASK_OUT))
        starts, mods, fixed = self._starts(), self._mods(), self._fixed()
        _sample_kernel(streams.state, sizes, starts, mods, fixed, mask, batch.size,
                       *self._kernel_arrays, batch.x_np, batch.a_np, batch.r_np, batch.a2_np,
                       batch.nd_np, *out_masks, batch.idx)
        if self.masks != (batch.m2 is not None):
            raise ValueError("a masked replay needs a masked batch (Batch(masks=True)), and "
                             "an unmasked one an unmasked batch")
        if self.masks:
            _gather_masks_kernel(starts, mods, fixed, mask, batch.idx, self._m2_kernel,
                                 batch.m2_np)
        if batch.boot_steps is not None or batch.demo is not None:
            self._gather_extras(mask, batch)

    def _gather_extras(self, mask: np.ndarray, batch: "Batch") -> None:
        """The sampled rows' bootstrap distances and demonstration flags (runs in ``mask``)."""
        runs = np.flatnonzero(mask)
        idx = batch.idx[runs]
        if batch.demo is not None:  # the held demos are each run's first logical indices
            batch.demo_np[runs] = idx < self.held_demos()[runs, None]
        if batch.boot_steps is not None:
            fixed, start, mod = (v[runs, None] for v in (self._fixed(), self._starts(),
                                                          self._mods()))
            slots = np.where(idx < fixed, idx, fixed + (start + idx - fixed) % mod)
            batch.boot_steps_np[runs] = self.steps[runs[:, None], slots]

    # -- state ---------------------------------------------------------------------------
    def state_dict(self) -> dict:
        used = int(min(self.slots, max(int(self.sizes().max(initial=0)), 1)))
        d = dict(capacity=self.capacity, mode=self.mode, obs_dim=self.obs_dim,
                 unbounded=self.unbounded.copy(), count=self.count.copy(), slots=self.slots)
        if self.joint:  # (per-bulldozer states stay as they were)
            d["agents"] = self.agents
        if self.masks:  # (unmasked states stay as they were)
            d["masks"] = True
        if self.n_step > 1:  # (one-step states stay as they were)
            d["n_step"] = self.n_step
        if self.demos.any():  # (states without demonstrations stay as they were)
            d["demos"] = self.demos.copy()
        for k in self._KEYS:
            d[k] = getattr(self, k)[:, :used].copy()
        return d

    def check_state(self, d: dict) -> None:
        """ValueError unless state ``d`` fits this replay (capacity, mode, observation size,
        agents per transition, masks, n_step)."""
        if (int(d["capacity"]), d["mode"], int(d["obs_dim"])) != (self.capacity, self.mode,
                                                                  self.obs_dim):
            raise ValueError("replay state was saved with another capacity/mode/obs size")
        if int(d.get("agents", 1)) != self.agents:
            raise ValueError(f"replay state was saved with {int(d.get('agents', 1))} agent(s) "
                             f"per transition, this replay has {self.agents} (another mixer)")
        if bool(d.get("masks", False)) != self.masks:
            have = "with" if d.get("masks", False) else "without"
            raise ValueError(f"replay state was saved {have} action masks, this replay "
                             f"{'keeps' if self.masks else 'keeps no'} masks (another "
                             "action_mask)")
        if int(d.get("n_step", 1)) != self.n_step:
            raise ValueError(f"replay state was saved with n_step={int(d.get('n_step', 1))}, "
                             f"this replay has n_step={self.n_step} (another n_step)")

    def load_state_dict(self, d: dict) -> None:
        self.check_state(d)
        self.unbounded[:] = np.asarray(d["unbounded"])
        self.count[:] = np.asarray(d["count"])
        # states before demonstration counts were kept: none known (no demo flags)
        self.demos[:] = np.asarray(d.get("demos", np.zeros(self.n_runs, np.int64)))
        self._alloc(int(d["slots"]))
        for k in self._KEYS:
            v = np.asarray(d[k])
            getattr(self, k)[:, :v.shape[1]] = v


@dataclass
class BatchRows:
    """The rows of runs ``[lo, hi)`` of a :class:`Batch`: views, no copies."""

    size: int
    x: torch.Tensor
    s: torch.Tensor
    s2: torch.Tensor
    a: torch.Tensor
    r: torch.Tensor
    a2: torch.Tensor
    nd: torch.Tensor
    agents: int = 1
    alive: torch.Tensor | None = None
    alive2: torch.Tensor | None = None
    m2: torch.Tensor | None = None
    boot_steps: torch.Tensor | None = None
    demo: torch.Tensor | None = None


class Batch:
    """Preallocated minibatch tensors for R runs (numpy views share the memory).

    ``x`` is ``(R, 2m, obs_dim)``: rows ``:m`` are the states s, rows ``m:`` the next
    states s' (one target-network pass covers both).

    ``agents`` = K > 1: m joint transitions per run, one row per agent: ``x`` is
    ``(R, 2mK, obs_dim)``, agent j of transition q at row q·K + j of ``s`` (and of
    ``s2``), ``a``, ``a2`` and the alive masks ``alive``/``alive2`` (float 0/1) are
    ``(R, mK)`` in the same order, ``r`` and ``nd`` ``(R, m)``, the team's.

    ``masks=True``: ``m2`` ``(R, mK, 4)`` bool, the action masks of s' (None otherwise).

    ``n_step`` > 1 (an n-step replay's batch): ``boot_steps`` ``(R, m)`` int64, each
    transition's bootstrap distance j in 1..n (None otherwise).

    ``demo_flags=True`` (DQfD's large-margin loss): ``demo`` ``(R, m)`` bool, whether each
    transition is a demonstration (None otherwise).
    """

    def __init__(self, n_runs: int, size: int, obs_dim: int, agents: int = 1,
                 masks: bool = False, n_step: int = 1, demo_flags: bool = False):
        self.size, self.agents = size, int(agents)
        rows = size * self.agents
        self.x_np = np.zeros((n_runs, 2 * rows, obs_dim), np.float32)
        self.a_np = np.zeros((n_runs, rows), np.int64)
        self.r_np = np.zeros((n_runs, size), np.float32)
        self.a2_np = np.zeros((n_runs, rows), np.int64)
        self.nd_np = np.zeros((n_runs, size), np.float32)  # 0.0 on terminal transitions, else 1.0
        self.idx = np.zeros((n_runs, size), np.int64)
        self.x = torch.from_numpy(self.x_np)
        self.s = self.x[:, :rows]
        self.s2 = self.x[:, rows:]
        self.a = torch.from_numpy(self.a_np)
        self.r = torch.from_numpy(self.r_np)
        self.a2 = torch.from_numpy(self.a2_np)
        self.nd = torch.from_numpy(self.nd_np)
        self.alive_np = self.alive2_np = self.alive = self.alive2 = None
        if self.agents > 1:
            self.alive_np = np.zeros((n_runs, rows), np.float32)
            self.alive2_np = np.zeros((n_runs, rows), np.float32)
            self.alive = torch.from_numpy(self.alive_np)
            self.alive2 = torch.from_numpy(self.alive2_np)
        self.m2_np = self.m2 = None
        if masks:
            self.m2_np = np.zeros((n_runs, rows, N_ACTIONS), np.bool_)
            self.m2 = torch.from_numpy(self.m2_np)
        self.boot_steps_np = self.boot_steps = None
        if n_step > 1:
            self.boot_steps_np = np.ones((n_runs, size), np.int64)
            self.boot_steps = torch.from_numpy(self.boot_steps_np)
        self.demo_np = self.demo = None
        if demo_flags:
            self.demo_np = np.zeros((n_runs, size), np.bool_)
            self.demo = torch.from_numpy(self.demo_np)

    def rows(self, lo: int, hi: int) -> "Batch | BatchRows":
        """Runs ``[lo, hi)`` of this batch (the batch itself when that is all of it)."""
        if lo == 0 and hi == self.x.shape[0]:
            return self
        sl = slice(lo, hi)
        masks = (None, None) if self.alive is None else (self.alive[sl], self.alive2[sl])
        cut = lambda t: None if t is None else t[sl]  # noqa: E731
        return BatchRows(self.size, self.x[sl], self.s[sl], self.s2[sl], self.a[sl], self.r[sl],
                         self.a2[sl], self.nd[sl], self.agents, *masks, cut(self.m2),
                         cut(self.boot_steps), cut(self.demo))
