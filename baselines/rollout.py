"""Batched episode runner and episode statistics.

Shared by ``ffire baseline`` (the scripted agent) and the greedy evaluation of trained
policies. A *policy* is any callable ``policy(obs, core) -> actions`` with ``obs`` the
(B, k, C, N, N) int8 array of ``core.observe()`` and ``core`` the :class:`FireCore`
(a policy may read ``core.done`` and the like); it returns (B, k) integer actions.
Actions of finished envs and dead bulldozers are ignored by the core.
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ffire_marl.config import FireConfig, REWARD_MODES, REWARD_SHARINGS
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
    if not isinstance(episodes, (int, np.integer)) or isinstance(episodes, bool) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
    episodes = int(episodes)
    B = min(int(num_envs), episodes)
    K = config.n_bulldozers
    core = FireCore(config, num_envs=B, seed=seed)
    returns = np.empty(episodes, np.float64)
    lengths = np.empty(episodes, np.int64)
    died = np.empty(episodes, np.bool_)
    contained = np.empty(episodes, np.bool_)
    ep_ret = np.zeros(B, np.float64)
    ep_died = np.zeros(B, np.bool_)
    n_done = 0
    started = B
    total_steps = 0
    obs = np.empty((B, K, config.n_planes, config.grid_size, config.grid_size), np.int8)

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=episodes, desc=desc or "episodes", unit="ep", leave=False)
    t0 = time.perf_counter()
    core.reset()
    try:
        while n_done < episodes:
            core.observe(out=obs)
            actions = np.asarray(policy(obs, core))
            running = ~core.done
            if K == 1:
                res = core.step(actions)
                ep_ret += res.rewards[:, 0]
            else:
                alive0 = core.alive.copy()
                res = core.step(actions)
                n_alive = alive0.sum(axis=1)
                r = (res.rewards * alive0).sum(axis=1) / np.maximum(n_alive, 1)
                ep_ret += np.where(running, r, 0.0)
            total_steps += int(running.sum())
            ep_died |= res.died.any(axis=1)
            fin = res.terminated | res.truncated
            if fin.any():
                idx = np.flatnonzero(fin)
                j = slice(n_done, n_done + len(idx))
                returns[j] = ep_ret[idx]
                lengths[j] = core.steps[idx]
                died[j] = ep_died[idx]
                contained[j] = core.contained[idx]
                n_done += len(idx)
                if bar is not None:
                    bar.update(len(idx))
                ep_ret[idx] = 0.0
                ep_died[idx] = False
                n_new = min(len(idx), episodes - started)
                if n_new > 0:
                    mask = np.zeros(B, np.bool_)
                    mask[idx[:n_new]] = True
                    core.reset(mask)
                    started += n_new
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    return EpisodeLog(returns=returns, lengths=lengths, died=died, contained=contained,
                      wall_s=wall, total_steps=total_steps)


# --------------------------------------------------------------------------------------
# command-line helpers shared by the baseline and demos commands
# --------------------------------------------------------------------------------------
def int_at_least(minimum: int):
    """An argparse type: an integer >= ``minimum``."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {v}")
        return v

    parse.__name__ = f"int>={minimum}"
    return parse


positive_int = int_at_least(1)
"""argparse type: an integer >= 1."""


def add_config_arguments(parser: argparse.ArgumentParser, *, multi_agent: bool = True) -> None:
    """Options for the rule config (the paper preset unless changed)."""
    g = parser.add_argument_group("simulator (defaults: the paper preset)")
    g.add_argument("--grid-size", type=int, default=10, help="N of the N x N grid (default 10)")
    g.add_argument("--reward-mode", choices=REWARD_MODES, default="priority",
                   help="'priority': one reward per step (implementation, default); "
                        "'sum': simultaneous rewards added (paper's text)")
    g.add_argument("--max-cycles", type=positive_int, default=None,
                   help="step limit, reported as truncation (default: none)")
    g.add_argument("--invert-dug-plane", action="store_true",
                   help="observation plane 2 as the implementation fed it (1 = not dug)")
    if multi_agent:
        g.add_argument("--n-bulldozers", type=positive_int, default=1,
                       help="bulldozers per environment (default 1, the paper)")
        g.add_argument("--reward-sharing", choices=REWARD_SHARINGS, default="team",
                       help="k > 1: 'team' (default) or 'individual' death penalty")


def config_from_args(args: argparse.Namespace) -> FireConfig:
    kw = dict(grid_size=args.grid_size, reward_mode=args.reward_mode,
              max_cycles=args.max_cycles, invert_dug_plane=args.invert_dug_plane)
    if hasattr(args, "n_bulldozers"):
        kw["n_bulldozers"] = args.n_bulldozers
        kw["reward_sharing"] = args.reward_sharing
    return FireConfig(**kw)
