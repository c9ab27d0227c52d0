"""Demonstration episodes from the clockwise scripted agent (SPEC §2).

The scripted agent runs on a batch of environments; an episode is cut at the step
that pays the containment reward (``StepResult.newly_contained``) and that last
transition is stored as *not* terminal, so learners bootstrap from it. Only episodes
that reach containment are kept: "k demonstration episodes" means k successful ones.

Failed attempts are discarded: the bulldozer died, the fire burnt out, the step limit
truncated the episode, or (an early exit that changes nothing) the fire reached the
border so that containment has become impossible. An episode whose containment step is
also the step its bulldozer died on (rare: both on one step) is discarded too, since its
last transition could not honestly be stored as non-terminal; ``DemoStats`` counts them.

Transitions are single-bulldozer (k = 1). ``next_actions[t]`` is the action the scripted
agent takes in ``next_obs[t]``; for the cut last transition it is the action it would
take from s' (decided by the same policy and random stream, then discarded).

File format: one ``.npz`` (``np.savez_compressed``) holding the arrays of
:class:`Transitions` plus ``metadata``, a JSON string: ``format``, ``format_version``,
``config`` (``FireConfig.to_dict()``), ``seed``, ``count`` (episodes) and ``transitions``.
"""

from __future__ import annotations

import argparse
import json
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from baselines.rollout import add_config_arguments, config_from_args, positive_int
from baselines.scripted import ClockwisePolicy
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
    died_on_containment: int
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
    B = int(min(num_envs, max_attempts))
    N, C = config.grid_size, config.n_planes
    core = FireCore(config, num_envs=B, seed=seed)
    policy = ClockwisePolicy(config, seed)
    ar = np.arange(B)

    L = 64  # per-env trajectory buffers, grown on demand
    buf_obs = np.zeros((B, L + 1, C, N, N), np.uint8)
    buf_act = np.zeros((B, L + 1), np.int64)
    buf_rew = np.zeros((B, L), np.float32)
    t = np.zeros(B, np.int64)           # transitions so far in each env's episode
    active = np.ones(B, np.bool_)       # env runs an attempt
    attempt_id = np.arange(B)           # start order of the attempt each env runs
    started = B
    # Outcome by start order: an episode's data (success), or None (failure). The kept
    # episodes are the first n successes *in start order*, not in finishing order, so
    # that short episodes (which finish first) are not favoured.
    outcome: dict[int, tuple | None] = {}
    prefix = 0            # attempts 0..prefix-1 are all resolved
    prefix_successes = 0
    died_on_containment = 0

    core.reset()
    obs = core.observe()
    buf_obs[:, 0] = obs[:, 0]
    while prefix_successes < n_episodes and active.any():
        if t.max() >= L:  # grow the buffers
            buf_obs = np.concatenate([buf_obs, np.zeros_like(buf_obs[:, 1:])], axis=1)
            buf_act = np.concatenate([buf_act, np.zeros_like(buf_act[:, 1:])], axis=1)
            buf_rew = np.concatenate([buf_rew, np.zeros_like(buf_rew)], axis=1)
            L *= 2
        act = policy(obs, core)
        buf_act[ar, t] = act[:, 0]
        res = core.step(act)
        buf_rew[ar, t] = res.rewards[:, 0]
        t += active
        obs = core.observe()
        buf_obs[ar, t] = obs[:, 0]

        success = active & res.newly_contained & ~res.terminated
        died_on_containment += int((active & res.newly_contained & res.terminated).sum())
        failed = active & ~success & (res.terminated | res.truncated | core.escaped
                                      | res.newly_contained)
        finished = success | failed
        if not finished.any():
            continue
        if success.any():
            idx = np.flatnonzero(success)
            nxt = policy(obs[idx], core)  # the action it would take from s'
            buf_act[idx, t[idx]] = nxt[:, 0]
            for b in idx:
                n = int(t[b])
                outcome[int(attempt_id[b])] = (buf_obs[b, :n + 1].copy(),
                                               buf_act[b, :n + 1].copy(), buf_rew[b, :n].copy())
        for b in np.flatnonzero(failed):
            outcome[int(attempt_id[b])] = None
        while prefix in outcome and prefix_successes < n_episodes:
            prefix_successes += outcome[prefix] is not None
            prefix += 1
        if prefix_successes >= n_episodes:
            break
        idx = np.flatnonzero(finished)
        n_new = min(len(idx), max_attempts - started)
        active[idx[n_new:]] = False
        if n_new > 0:
            mask = np.zeros(B, np.bool_)
            mask[idx[:n_new]] = True
            core.reset(mask)
            attempt_id[idx[:n_new]] = np.arange(started, started + n_new)
            started += n_new
            t[mask] = 0
            obs = core.observe()
            buf_obs[mask, 0] = obs[mask, 0]

    attempts = prefix  # the attempts that decided the result (later ones are dropped)
    kept = [outcome[i] for i in range(prefix) if outcome[i] is not None]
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
                         died_on_containment=died_on_containment,
                         seconds=time.perf_counter() - t0)
    return tr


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
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ValueError(f"{str(path)!r} is not an ffire demonstrations file (no '{FORMAT}' metadata)")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{str(path)!r}: demonstrations format version "
                         f"{meta.get('format_version')!r}, this code reads {FORMAT_VERSION}")
    return meta, arrays


def load_demos(path, config: FireConfig) -> Transitions:
    """Read a demonstrations file, refusing one made under a different config.

    Every field of the config (grid size, dug-plane encoding and every rule) must equal
    the file's; otherwise ``ValueError`` names the differing fields.
    """
    meta, arrays = _open(path)
    want = config.to_dict()
    have = meta.get("config", {})
    diff = sorted(k for k in set(want) | set(have) if want.get(k, "<missing>") != have.get(k, "<missing>"))
    if diff:
        detail = ", ".join(f"{k}: file {have.get(k, '<missing>')!r} != requested "
                           f"{want.get(k, '<missing>')!r}" for k in diff)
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


# --------------------------------------------------------------------------------------
# CLI: ffire demos
# --------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--count", type=positive_int, default=1000,
                        help="successful demonstration episodes to keep (default 1000)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--out", required=True, help="output .npz file")
    parser.add_argument("--num-envs", type=positive_int, default=256,
                        help="environments run in parallel (default 256)")
    parser.add_argument("--max-attempts", type=positive_int, default=None,
                        help="episodes to try at most (default 50 * count + 1000)")
    add_config_arguments(parser, multi_agent=False)


def main(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    tr = generate_demos(config, args.count, seed=args.seed, num_envs=args.num_envs,
                        max_attempts=args.max_attempts)
    path = save_demos(args.out, tr, config, args.seed)
    s = tr.stats
    print(f"demonstrations: {s.episodes} episodes, {s.transitions} transitions "
          f"({s.mean_transitions:.2f} per episode) on {config.grid_size}x{config.grid_size}")
    print(f"attempts: {s.attempts} (success rate {s.success_rate:.1%}), "
          f"{s.seconds:.2f} s, written to {path}")
    return 0
