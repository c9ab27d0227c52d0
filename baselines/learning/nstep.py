"""n-step transitions (``LearnerConfig.n_step`` n > 1): :class:`NStepQueues` online and
:func:`nstep_demos` for demonstrations.

A one-step sequence (s_t, a_t, r_t, s_{t+1}, a_{t+1}, done_t), t = 0, 1, ... of one slot
(one bulldozer of one env; VDN: one env's team) becomes the n-step transitions

    (s_t, a_t, R_t = Σ_{i<j} γ^i r_{t+i}, s_{t+j}, a_{t+j}, done, j)

with j = n, or j < n for the last n − 1 steps of the slot's sequence: its episode ended
(or the bulldozer died) first. ``done`` is the last step's: True when the sequence
ended terminally (the bulldozer died, the episode terminated), so the target is R_t
alone; after a truncation (the step limit, a demonstration cut at containment) it is
False and the target bootstraps from the last s' with γ^j. s', a' (SARSA's: the action
taken at s_{t+j}), the s' action mask and VDN's alive-after mask are the last step's;
s, a and VDN's alive-before mask are step t's own. Every one-step transition starts one
n-step transition, so a sequence of T steps gives T of them.

The online queues and the demonstration conversion sum R_t by the same
:func:`discounted`, so the two give the same transitions, bit for bit, on the same
episodes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ffire_marl.core import N_ACTIONS


def discounted(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """Σ_i γ^i ``rewards[..., i]`` over the last axis, in float64 (a window shorter than
    the axis is zero-padded), summed in order i = 0, 1, ..."""
    rewards = np.asarray(rewards, np.float64)
    out = np.zeros(rewards.shape[:-1], np.float64)
    g = 1.0
    for i in range(rewards.shape[-1]):
        out += g * rewards[..., i]
        g *= gamma
    return out


# --------------------------------------------------------------------------------------
# online: one queue per slot
# --------------------------------------------------------------------------------------
@dataclass
class NStepBatch:
    """At most one n-step transition per run (those in ``mask``), shaped like the
    arguments of :meth:`baselines.learning.replay.StackedReplay.add`."""

    mask: np.ndarray          # (R,) bool: the runs that emit one
    obs: np.ndarray           # (R, [K,] *obs) s_t
    actions: np.ndarray       # (R, [K]) a_t
    rewards: np.ndarray       # (R,) float32 R_t
    next_obs: np.ndarray      # (R, [K,] *obs) s_{t+j}
    next_actions: np.ndarray  # (R, [K]) a_{t+j}
    dones: np.ndarray         # (R,) bool
    boot_steps: np.ndarray    # (R,) int64 j
    alive: np.ndarray | None = None       # (R, K) joint: the bulldozers whose step t is
    alive2: np.ndarray | None = None      # (R, K) joint: those still playing at s_{t+j}
    next_masks: np.ndarray | None = None  # (R, [K,] A) the action masks of s_{t+j}


class NStepQueues:
    """R × W queues of up to n one-step transitions: run r's slot w (the trainer's
    column w: bulldozer i of env e, w = e·k + i; VDN: env e's team, joint transitions of
    ``agents`` = K bulldozers). Each slot's queue holds the steps whose n-step
    transition is not out yet, and the newest step's s' side, which all of them
    bootstrap from."""

    def __init__(self, n_runs: int, columns: int, n: int, gamma: float,
                 obs_shape: tuple[int, ...], agents: int = 1, masks: bool = False):
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        self.R, self.W, self.n, self.gamma = int(n_runs), int(columns), int(n), float(gamma)
        self.joint, self.masks = agents > 1, bool(masks)
        per = (int(agents),) if self.joint else ()
        R, W = self.R, self.W
        self.length = np.zeros((R, W), np.int64)
        # step t's own, per queued step
        self.obs = np.zeros((R, W, n, *per, *obs_shape), np.int8)
        self.actions = np.zeros((R, W, n, *per), np.int64)
        self.rewards = np.zeros((R, W, n), np.float32)
        self.alive = np.zeros((R, W, n, *per), np.bool_) if self.joint else None
        # the newest step's s' side
        self.next_obs = np.zeros((R, W, *per, *obs_shape), np.int8)
        self.next_actions = np.zeros((R, W, *per), np.int64)
        self.alive2 = np.zeros((R, W, *per), np.bool_) if self.joint else None
        self.next_masks = np.zeros((R, W, *per, N_ACTIONS), np.bool_) if self.masks else None

    _HEAD = ("obs", "actions", "rewards", "alive")
    _TAIL = ("next_obs", "next_actions", "alive2", "next_masks")

    def push(self, w: int, mask: np.ndarray, obs, actions, rewards, next_obs, next_actions,
             final: np.ndarray, ended: np.ndarray, alive=None, alive2=None,
             next_masks=None) -> list[NStepBatch]:
        """One step of slot ``w`` for the runs in ``mask``; returns the n-step
        transitions it completes, oldest first (one batch per rank in the queue).
        ``final`` (R,): the step is terminal (the bulldozer died, the episode
        terminated); ``ended`` (R,): the slot's sequence ends with it (``final``, or a
        truncation), which flushes the queue. Arrays have a leading run axis R."""
        rows = np.flatnonzero(mask)
        if len(rows) == 0:
            return []
        if self.joint != (alive is not None) or self.masks != (next_masks is not None):
            raise ValueError("joint queues take alive masks and masked ones next_masks, "
                             "the others neither")
        pos = self.length[rows, w]
        head = dict(obs=obs, actions=actions, rewards=rewards, alive=alive)
        tail = dict(next_obs=next_obs, next_actions=next_actions, alive2=alive2,
                    next_masks=next_masks)
        for name, v in head.items():
            if v is not None:
                getattr(self, name)[rows, w, pos] = np.asarray(v)[rows]
        for name, v in tail.items():
            if v is not None:
                getattr(self, name)[rows, w] = np.asarray(v)[rows]
        self.length[rows, w] += 1
        length = self.length[:, w].copy()
        flush = mask & np.asarray(ended, np.bool_)
        full = mask & ~flush & (length == self.n)
        done = mask & np.asarray(final, np.bool_)
        out = []
        for p in range(self.n):
            emit = (flush & (length > p)) | (full if p == 0 else False)
            if not emit.any():
                break
            out.append(self._emit(w, p, emit, length, done))
        self.length[flush, w] = 0
        if full.any():  # the oldest is out: the others move up one
            for name in self._HEAD:
                a = getattr(self, name)
                if a is not None:
                    a[full, w, :-1] = a[full, w, 1:]
            self.length[full, w] -= 1
        return out

    def _emit(self, w: int, p: int, emit: np.ndarray, length: np.ndarray,
              done: np.ndarray) -> NStepBatch:
        """The transitions of rank ``p`` (0 = oldest) of slot ``w``'s queues in ``emit``."""
        j = np.where(emit, length - p, 0)
        window = np.zeros((self.R, self.n), np.float32)
        for i in range(self.n - p):
            take = emit & (p + i < length)
            window[take, i] = self.rewards[take, w, p + i]
        copy = lambda a: None if a is None else a[:, w].copy()  # noqa: E731
        return NStepBatch(
            mask=emit, obs=self.obs[:, w, p].copy(), actions=self.actions[:, w, p].copy(),
            rewards=discounted(window, self.gamma).astype(np.float32),
            next_obs=copy(self.next_obs), next_actions=copy(self.next_actions),
            dones=done.copy(), boot_steps=j.astype(np.int64),
            alive=None if self.alive is None else self.alive[:, w, p].copy(),
            alive2=copy(self.alive2), next_masks=copy(self.next_masks))

    def clear(self, runs: np.ndarray) -> None:
        """Drop the queued steps of ``runs`` (R,) bool (a run that has finished)."""
        self.length[runs] = 0

    # -- state -----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        names = ("length",) + self._HEAD + self._TAIL
        return {k: getattr(self, k).copy() for k in names if getattr(self, k) is not None}

    def load_state_dict(self, d: dict) -> None:
        for k, v in d.items():
            have = getattr(self, k, None)
            if have is None or np.shape(v) != have.shape:
                raise ValueError(f"n-step queue state {k!r} does not fit these queues "
                                 f"({np.shape(v)} vs {None if have is None else have.shape})")
        for k, v in d.items():
            getattr(self, k)[:] = v


# --------------------------------------------------------------------------------------
# demonstrations: a pure function of the one-step rows
# --------------------------------------------------------------------------------------
def nstep_rows(sequence: np.ndarray, rewards: np.ndarray, n: int,
               gamma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every row t of one-step transitions, rows of one sequence (``sequence[t]``,
    its id) being in time order but possibly interleaved with others': (the row of its
    n-step transition's last step, R_t float32, j int64)."""
    sequence = np.asarray(sequence)
    T = len(sequence)
    order = np.argsort(sequence, kind="stable")  # each sequence contiguous, in time order
    ends = np.append(np.flatnonzero(np.diff(sequence[order])) + 1, T)
    p = np.arange(T)
    end = ends[np.searchsorted(ends, p, side="right")] if T else p
    j = np.minimum(n, end - p)
    r_sorted = np.asarray(rewards, np.float32)[order]
    window = np.zeros((T, n), np.float32)
    for i in range(n):
        take = i < j
        window[take, i] = r_sorted[p[take] + i]
    last, ret, steps = (np.empty(T, np.int64), np.empty(T, np.float32),
                        np.empty(T, np.int64))
    last[order] = order[p + j - 1]
    ret[order] = discounted(window, gamma).astype(np.float32)
    steps[order] = j
    return last, ret, steps


def nstep_demos(demos, sequence: np.ndarray, n: int, gamma: float):
    """Demonstrations ``demos`` (``baselines.agents.demos.Transitions`` or the
    trainer's ``JointDemos``: any dataclass with their fields) as n-step transitions,
    one per row, rows in the same order: returns (the demonstrations with the n-step
    rewards and the last step's next_obs, next_actions, dones, alive2 and next_masks,
    boot_steps (T,) int64). ``sequence`` (T,): each row's sequence
    (:func:`demo_sequences`, :func:`joint_demo_sequences`)."""
    last, ret, steps = nstep_rows(sequence, demos.rewards, n, gamma)
    changes = dict(rewards=ret)
    for name in ("next_obs", "next_actions", "dones", "alive2", "next_masks"):
        v = getattr(demos, name, None)
        if v is not None:
            changes[name] = np.asarray(v)[last]
    return dataclasses.replace(demos, **changes), steps


def demo_sequences(tr) -> np.ndarray:
    """Each row's sequence in per-bulldozer demonstrations ``tr``: (episode, bulldozer)."""
    episode = np.repeat(np.arange(tr.n_episodes), tr.episode_lengths)
    agents = np.asarray(tr.agents, np.int64)
    k = int(agents.max()) + 1 if len(agents) else 1
    return episode * k + agents


def joint_demo_sequences(episode_steps) -> np.ndarray:
    """Each joint transition's sequence (its episode) for episodes of ``episode_steps``."""
    return np.repeat(np.arange(len(episode_steps)), np.asarray(episode_steps, np.int64))
