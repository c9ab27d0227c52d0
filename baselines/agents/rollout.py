"""Batched episode runner and episode statistics.

Shared by the scripted baseline and the greedy evaluation of trained policies. A
*policy* is any callable ``policy(obs, core) -> actions`` with ``obs`` the (B, k) +
``config.observation_shape`` int8 array of ``core.observe()`` and ``core`` the :class:`FireCore`
(a policy may read ``core.done`` and the like); it returns (B, k) integer actions.
Actions of finished envs and dead bulldozers are ignored by the core.
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ffire_marl.config import FireConfig
from ffire_marl.core import FireCore

Policy = Callable[[np.ndarray, FireCore], np.ndarray]


@dataclass
class EpisodeLog:
    """One row per finished episode, in the order the episodes finished."""

    returns: np.ndarray    # float64
    lengths: np.ndarray    # int64, steps
    died: np.ndarray       # bool: some bulldozer died
    contained: np.ndarray  # bool: the containment reward was paid
    wall_s: float = 0.0
    total_steps: int = 0   # environment steps (sum of lengths)
    contained_step: np.ndarray | None = None  # int64: the step that paid containment, -1 if none
    undamaged_fraction: np.ndarray | None = None  # float64: p at the end (core.undamaged_fraction)

    def __len__(self) -> int:
        return len(self.returns)

    def summary(self) -> dict:
        n = len(self.returns)
        r = self.returns
        std = float(r.std(ddof=1)) if n > 1 else 0.0
        return {
            "mean_return": float(r.mean()) if n else math.nan,
            "std_return": std,
            "stderr_return": std / math.sqrt(n) if n else math.nan,
            "min_return": float(r.min()) if n else math.nan,
            "max_return": float(r.max()) if n else math.nan,
            "death_rate": float(self.died.mean()) if n else math.nan,
            "containment_rate": float(self.contained.mean()) if n else math.nan,
            "mean_length": float(self.lengths.mean()) if n else math.nan,
            "episodes": int(n),
            "steps_per_s": self.total_steps / self.wall_s if self.wall_s > 0 else math.nan,
        }

    def outcomes(self) -> dict:
        """Statistics beyond :meth:`summary`: the mean step that paid the containment
        reward (over the contained episodes) and the mean undamaged fraction at the end."""
        contained = self.contained_step[self.contained] if self.contained_step is not None else []
        return {
            "mean_steps_to_containment": float(np.mean(contained)) if len(contained) else math.nan,
            "forest_saved": (float(self.undamaged_fraction.mean())
                             if self.undamaged_fraction is not None and len(self.undamaged_fraction)
                             else math.nan),
        }

    def to_csv(self, path) -> None:
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["episode", "return", "length", "died", "contained"])
            for i in range(len(self.returns)):
                w.writerow([i, repr(float(self.returns[i])), int(self.lengths[i]),
                            int(bool(self.died[i])), int(bool(self.contained[i]))])


def run_episodes(policy: Policy, config: FireConfig, episodes: int, *, num_envs: int = 256,
                 seed: int = 0, progress: bool = False, desc: str = "") -> EpisodeLog:
    """Run exactly ``episodes`` episodes of ``policy`` over a batch of environments.

    Env b of the core is seeded with ``seed + b``; the batch holds
    ``min(num_envs, episodes)`` envs. Finished envs are reset (and their episode
    recorded) while fewer than ``episodes`` episodes have been started, so the result is
    deterministic for a given (policy, seed, num_envs).

    ``obs`` handed to the policy is one buffer, refilled every step: copy what you keep.

    Episode return: for k = 1 the bulldozer's return; for k > 1 the sum over steps of
    the mean reward over the bulldozers alive at the start of the step (the team reward
    in team mode).
    """
    for name, v in (("episodes", episodes), ("num_envs", num_envs)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v!r}")
    episodes = int(episodes)
    B = min(int(num_envs), episodes)
    core = FireCore(config, num_envs=B, seed=seed)
    log = _Recorder(episodes, B)
    obs = np.empty((B, config.n_bulldozers) + config.observation_shape, np.int8)
    started = B
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=episodes, desc=desc or "episodes", unit="ep", leave=False)
    t0 = time.perf_counter()
    core.reset()
    try:
        while log.n_done < episodes:
            core.observe(out=obs)
            ended = log.step(core, np.asarray(policy(obs, core)))
            if len(ended):
                if bar is not None:
                    bar.update(len(ended))
                n_new = min(len(ended), episodes - started)
                if n_new > 0:  # restart as many as are still to be started
                    mask = np.zeros(B, np.bool_)
                    mask[ended[:n_new]] = True
                    core.reset(mask)
                    started += n_new
    finally:
        if bar is not None:
            bar.close()
    return log.result(time.perf_counter() - t0)


def team_reward(rewards: np.ndarray, alive_before: np.ndarray) -> np.ndarray:
    """(B,) a step's team reward from the bulldozers' rewards (B, k): the mean over those
    alive at its start (the team reward itself under ``reward_sharing="team"``; at k = 1
    the bulldozer's reward). An episode's return is the sum of these, for every k."""
    if rewards.shape[1] == 1:
        return rewards[:, 0]
    return (rewards * alive_before).sum(axis=1) / np.maximum(alive_before.sum(axis=1), 1)


class RunningEpisodes:
    """The running episode of each of n envs (or runs): its return, its length in steps
    and whether a bulldozer died in it."""

    def __init__(self, n: int):
        self.ret = np.zeros(n, np.float64)
        self.length = np.zeros(n, np.int64)
        self.died = np.zeros(n, np.bool_)

    def add(self, mask: np.ndarray, rewards: np.ndarray, died: np.ndarray) -> None:
        """One step of the envs in ``mask``: their reward and whether one died."""
        self.ret[mask] += rewards[mask]
        self.length[mask] += 1
        self.died[mask] |= died[mask]

    def clear(self, idx) -> None:
        self.ret[idx] = 0.0
        self.length[idx] = 0
        self.died[idx] = False


class TeamEpisodeCounter:
    """Training episodes counted from another library's steps as :func:`run_episodes`
    counts them (:func:`team_reward`: per step, the mean reward of the bulldozers alive
    at its start): ``rows`` of (return, length, whether a bulldozer died, whether the
    fire was contained), in the order they end, env by env within a step. A mixin for
    the libraries' callbacks: :meth:`start_counting`, then :meth:`count_step` per step."""

    def start_counting(self, n_envs: int, k: int) -> None:
        self.rows: list[tuple[float, int, bool, bool]] = []
        self.running = RunningEpisodes(n_envs)
        self.alive_before = np.ones((n_envs, k), np.bool_)

    def count_step(self, rewards: np.ndarray, alive: np.ndarray, died: np.ndarray,
                   done: np.ndarray, contained: np.ndarray) -> None:
        """One step of every env: the bulldozers' (E, k) rewards, alive and died after
        it, and the envs' (E,) done and contained."""
        self.running.add(np.ones(len(done), np.bool_), team_reward(rewards, self.alive_before),
                         died.any(axis=1))
        self.alive_before = np.array(alive, np.bool_)
        for e in np.flatnonzero(done):
            r = self.running
            self.rows.append((float(r.ret[e]), int(r.length[e]), bool(r.died[e]),
                              bool(contained[e])))
            r.clear(e)
            self.alive_before[e] = True


class _Recorder:
    """The running episodes of a batch and the rows of the episodes that ended."""

    def __init__(self, episodes: int, num_envs: int):
        self.log = EpisodeLog(returns=np.empty(episodes, np.float64),
                              lengths=np.empty(episodes, np.int64),
                              died=np.empty(episodes, np.bool_),
                              contained=np.empty(episodes, np.bool_),
                              contained_step=np.empty(episodes, np.int64),
                              undamaged_fraction=np.empty(episodes, np.float64))
        self.running = RunningEpisodes(num_envs)
        self.contained_step = np.full(num_envs, -1, np.int64)
        self.n_done = 0

    def step(self, core: FireCore, actions: np.ndarray) -> np.ndarray:
        """Step ``core``; returns the envs whose episode ended, their rows recorded."""
        running = ~core.done
        alive0 = core.alive.copy()
        res = core.step(actions)
        self.running.add(running, team_reward(res.rewards, alive0), res.died.any(axis=1))
        self.contained_step[res.newly_contained] = self.running.length[res.newly_contained]
        self.log.total_steps += int(running.sum())
        idx = np.flatnonzero(res.terminated | res.truncated)
        if len(idx):
            j, log = slice(self.n_done, self.n_done + len(idx)), self.log
            log.returns[j] = self.running.ret[idx]
            log.lengths[j] = self.running.length[idx]
            log.died[j] = self.running.died[idx]
            log.contained[j] = core.contained[idx]
            log.contained_step[j] = self.contained_step[idx]
            log.undamaged_fraction[j] = core.undamaged_fraction[idx]
            self.n_done += len(idx)
            self.running.clear(idx)
            self.contained_step[idx] = -1
        return idx

    def result(self, wall_s: float) -> EpisodeLog:
        self.log.wall_s = wall_s
        return self.log
