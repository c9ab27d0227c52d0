"""Demonstration episodes from the clockwise scripted agent (``docs/baselines.md``).

The scripted agent runs on a batch of environments; an episode is cut at the step
that pays the containment reward (``StepResult.newly_contained``) and that last
transition is stored as *not* terminal, so learners bootstrap from it. Only episodes
that reach containment are kept: "k demonstration episodes" means k successful ones.

Failed attempts are discarded: the bulldozer died, the fire burnt out, the step limit
truncated the episode, or (an early exit that changes nothing) the fire reached the
border so that containment has become impossible. An episode whose containment step is
also the step its bulldozer died on (rare: both on one step) is discarded too, since its
last transition could not honestly be stored as non-terminal.

Transitions are single-bulldozer (k = 1). ``next_actions[t]`` is the action the scripted
agent takes in ``next_obs[t]``; for the cut last transition it is the action it would
take from s' (decided by the same policy and random stream, then discarded).

File format: one ``.npz`` (``np.savez_compressed``) holding the arrays of
:class:`Transitions` plus ``metadata``, a JSON string: ``format``, ``format_version``,
``config`` (``FireConfig.to_dict()``), ``seed``, ``count`` (episodes) and ``transitions``.
"""

from __future__ import annotations

import json
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from baselines.agents.scripted import ClockwisePolicy
from baselines.formats import check_header
from ffire_marl.config import FireConfig
from ffire_marl.core import FireCore

FORMAT = "ffire_marl.demos"
FORMAT_VERSION = 1
_ARRAYS = ("obs", "actions", "rewards", "next_obs", "next_actions", "dones", "episode_lengths")


@dataclass
class Transitions:
    """Demonstration transitions of n episodes, T transitions in all, episode by episode."""

    obs: np.ndarray              # uint8 (T, C, N, N)
    actions: np.ndarray          # int64 (T,)
    rewards: np.ndarray          # float32 (T,)
    next_obs: np.ndarray         # uint8 (T, C, N, N)
    next_actions: np.ndarray     # int64 (T,)
    dones: np.ndarray            # bool (T,)
    episode_lengths: np.ndarray  # int64 (n,), sums to T
    stats: "DemoStats | None" = field(default=None, repr=False, compare=False)
    """How :func:`generate_demos` went (None for loaded files)."""

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def n_episodes(self) -> int:
        return len(self.episode_lengths)


@dataclass
class DemoStats:
    """How a :func:`generate_demos` call went (``Transitions.stats``)."""

    episodes: int
    transitions: int
    attempts: int
    seconds: float

    @property
    def success_rate(self) -> float:
        return self.episodes / self.attempts if self.attempts else float("nan")

    @property
    def mean_transitions(self) -> float:
        return self.transitions / self.episodes if self.episodes else float("nan")


def generate_demos(config: FireConfig, n_episodes: int, *, seed: int = 0, num_envs: int = 256,
                   max_attempts: int | None = None) -> Transitions:
    """``n_episodes`` successful scripted episodes, cut at containment, as transitions.

    Env b of the core is seeded with ``seed + b`` and the scripted policy with ``seed``;
    the result is deterministic for a given (config, seed, num_envs). The kept episodes
    are the first ``n_episodes`` successes in the order the attempts were *started*
    (attempts still running past that point are dropped), so the selection does not
    favour episodes that finish quickly. At most ``max_attempts`` episodes are started
    (default ``50 * n_episodes + 1000``); if fewer than ``n_episodes`` of them succeed a
    ``RuntimeError`` says so.
    """
    if config.n_bulldozers != 1:
        raise ValueError(f"demonstrations are single-bulldozer: n_bulldozers must be 1, "
                         f"got {config.n_bulldozers}")
    if not isinstance(n_episodes, (int, np.integer)) or isinstance(n_episodes, bool) or n_episodes < 1:
        raise ValueError(f"n_episodes must be a positive integer, got {n_episodes!r}")
    n_episodes = int(n_episodes)
    if max_attempts is None:
        max_attempts = 50 * n_episodes + 1000
    if not isinstance(max_attempts, (int, np.integer)) or max_attempts < 1:
        raise ValueError(f"max_attempts must be a positive integer, got {max_attempts!r}")
    t0 = time.perf_counter()
    collector = _Collector(config, int(min(num_envs, max_attempts)), seed, n_episodes,
                           int(max_attempts))
    kept, attempts = collector.run()
    if len(kept) < n_episodes:
        raise RuntimeError(
            f"only {len(kept)} of {n_episodes} demonstration episodes reached containment "
            f"in {attempts} attempts (max_attempts={max_attempts}); with this config the "
            f"scripted agent rarely or never contains the fire")
    lengths = np.array([len(r) for _, _, r in kept], np.int64)
    tr = Transitions(
        obs=np.concatenate([o[:-1] for o, _, _ in kept]),
        actions=np.concatenate([a[:-1] for _, a, _ in kept]),
        rewards=np.concatenate([r for _, _, r in kept]),
        next_obs=np.concatenate([o[1:] for o, _, _ in kept]),
        next_actions=np.concatenate([a[1:] for _, a, _ in kept]),
        dones=np.zeros(int(lengths.sum()), np.bool_),
        episode_lengths=lengths,
    )
    tr.stats = DemoStats(episodes=n_episodes, transitions=len(tr), attempts=attempts,
                         seconds=time.perf_counter() - t0)
    return tr


class _Collector:
    """Scripted attempts on a batch of B envs, each env's trajectory in its own buffer.

    An attempt's outcome is stored by its start order: its (obs, actions, rewards) on
    success, None on failure. The attempts ``0 .. prefix - 1`` are all resolved, and the
    run stops once they hold ``n_episodes`` successes (or no attempt may start).
    """

    def __init__(self, config: FireConfig, B: int, seed: int, n_episodes: int,
                 max_attempts: int):
        N, C = config.grid_size, config.n_planes
        self.core = FireCore(config, num_envs=B, seed=seed)
        self.policy = ClockwisePolicy(config, seed)
        self.n_episodes, self.max_attempts = n_episodes, max_attempts
        self.L = 64  # per-env trajectory buffers, grown on demand
        self.obs_buf = np.zeros((B, self.L + 1, C, N, N), np.uint8)
        self.act_buf = np.zeros((B, self.L + 1), np.int64)
        self.rew_buf = np.zeros((B, self.L), np.float32)
        self.t = np.zeros(B, np.int64)          # transitions so far in each env's episode
        self.active = np.ones(B, np.bool_)      # env runs an attempt
        self.attempt_id = np.arange(B)          # start order of the attempt each env runs
        self.started = B
        self.outcome: dict[int, tuple | None] = {}
        self.prefix = 0
        self.prefix_successes = 0

    def run(self) -> tuple[list[tuple], int]:
        """(the kept episodes in start order, the attempts that decided them)."""
        self.core.reset()
        self.obs = self.core.observe()
        self.obs_buf[:, 0] = self.obs[:, 0]
        while self.prefix_successes < self.n_episodes and self.active.any():
            success, failed = self._step()
            if not (success.any() or failed.any()):
                continue
            self._resolve(success, failed)
            if self.prefix_successes >= self.n_episodes:
                break
            self._restart(np.flatnonzero(success | failed))
        kept = [self.outcome[i] for i in range(self.prefix) if self.outcome[i] is not None]
        return kept, self.prefix

    def _step(self) -> tuple[np.ndarray, np.ndarray]:
        """One step of every env: (attempts that succeeded, attempts that failed).

        A failure: the bulldozer died, the fire burnt out, the step limit truncated the
        episode, the fire reached the border (containment has become impossible), or
        containment came on the step the bulldozer died, whose last transition could
        not honestly be stored as non-terminal.
        """
        if self.t.max() >= self.L:
            self.obs_buf = np.concatenate([self.obs_buf, np.zeros_like(self.obs_buf[:, 1:])], axis=1)
            self.act_buf = np.concatenate([self.act_buf, np.zeros_like(self.act_buf[:, 1:])], axis=1)
            self.rew_buf = np.concatenate([self.rew_buf, np.zeros_like(self.rew_buf)], axis=1)
            self.L *= 2
        core, ar, active = self.core, np.arange(len(self.t)), self.active
        act = self.policy(self.obs, core)
        self.act_buf[ar, self.t] = act[:, 0]
        res = core.step(act)
        self.rew_buf[ar, self.t] = res.rewards[:, 0]
        self.t += active
        self.obs = core.observe()
        self.obs_buf[ar, self.t] = self.obs[:, 0]
        success = active & res.newly_contained & ~res.terminated
        failed = active & ~success & (res.terminated | res.truncated | core.escaped
                                      | res.newly_contained)
        return success, failed

    def _resolve(self, success: np.ndarray, failed: np.ndarray) -> None:
        if success.any():
            idx = np.flatnonzero(success)
            nxt = self.policy(self.obs[idx], positions=(self.core.pos[idx], self.core.alive[idx]),
                              origins=self.core.origins[idx])
            self.act_buf[idx, self.t[idx]] = nxt[:, 0]  # the action it would take from s'
            for b in idx:
                n = int(self.t[b])
                self.outcome[int(self.attempt_id[b])] = (
                    self.obs_buf[b, :n + 1].copy(), self.act_buf[b, :n + 1].copy(),
                    self.rew_buf[b, :n].copy())
        for b in np.flatnonzero(failed):
            self.outcome[int(self.attempt_id[b])] = None
        while self.prefix in self.outcome and self.prefix_successes < self.n_episodes:
            self.prefix_successes += self.outcome[self.prefix] is not None
            self.prefix += 1

    def _restart(self, finished: np.ndarray) -> None:
        """New attempts in the finished envs, as many as may still start."""
        n_new = min(len(finished), self.max_attempts - self.started)
        self.active[finished[n_new:]] = False
        if n_new <= 0:
            return
        mask = np.zeros(len(self.t), np.bool_)
        mask[finished[:n_new]] = True
        self.core.reset(mask)
        self.attempt_id[finished[:n_new]] = np.arange(self.started, self.started + n_new)
        self.started += n_new
        self.t[mask] = 0
        self.obs = self.core.observe()
        self.obs_buf[mask, 0] = self.obs[mask, 0]


# --------------------------------------------------------------------------------------
# file format
# --------------------------------------------------------------------------------------
def save_demos(path, transitions: Transitions, config: FireConfig, seed: int) -> Path:
    """Write ``transitions`` and their metadata to one compressed ``.npz`` file."""
    path = Path(path)
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "config": config.to_dict(),
        "seed": int(seed),
        "count": int(transitions.n_episodes),
        "transitions": int(len(transitions)),
    }
    if path.parent and not path.parent.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:  # a file object: np.savez adds no ".npz" to the name
        np.savez_compressed(f, metadata=np.array(json.dumps(meta)),
                            **{k: getattr(transitions, k) for k in _ARRAYS})
    return path


def read_metadata(path) -> dict:
    """The metadata of a demonstrations file (raises like :func:`load_demos`)."""
    return _open(path)[0]


def _open(path):
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"demonstrations file {str(path)!r} does not exist")
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["metadata"][()]))
            arrays = {k: z[k] for k in _ARRAYS}
    except (zipfile.BadZipFile, OSError, KeyError, ValueError, EOFError) as e:
        raise ValueError(f"{str(path)!r} is not a readable ffire demonstrations file "
                         f"({type(e).__name__}: {e})") from e
    check_header(meta, path, FORMAT, FORMAT_VERSION, "demonstrations file")
    return meta, arrays


def load_demos(path, config: FireConfig) -> Transitions:
    """Read a demonstrations file, refusing one made under a different config.

    Every field of the config (grid size, dug-plane encoding and every rule) must equal
    the file's; otherwise ``ValueError`` names the differing fields. A field the file
    does not record has its default.
    """
    meta, arrays = _open(path)
    try:
        have = FireConfig.from_dict(meta.get("config", {})).to_dict()
    except (TypeError, ValueError) as e:
        raise ValueError(f"{str(path)!r}: its config cannot be read ({e})") from None
    want = config.to_dict()
    diff = sorted(k for k in want if want[k] != have[k])
    if diff:
        detail = ", ".join(f"{k}: file {have[k]!r} != requested {want[k]!r}" for k in diff)
        raise ValueError(f"{str(path)!r} was made with a different config ({detail}); "
                         f"regenerate it with `ffire demos`")
    tr = Transitions(**arrays)
    T, n = len(tr.actions), config.grid_size
    ok = (tr.obs.shape == (T, config.n_planes, n, n) and tr.next_obs.shape == tr.obs.shape
          and all(len(getattr(tr, k)) == T for k in ("rewards", "next_actions", "dones"))
          and int(tr.episode_lengths.sum()) == T and meta.get("transitions") == T)
    if not ok:
        raise ValueError(f"{str(path)!r}: inconsistent array shapes for a {n}x{n} grid "
                         f"(corrupt demonstrations file?)")
    return tr
