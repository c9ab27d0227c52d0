"""Simulator speed: steps per second, every rule included (containment too).

    python benchmarks/env_speed.py [--seconds 2] [--json]

Measures, for N = 10 and 14, on one core:
  * the PettingZoo parallel env (B = 1) under random valid actions (fresh episodes on end);
  * the batched core at B = 1, 64, 1024 under random actions, resetting finished envs.
Prints steps/s and the ratio to the batched core at B = 1 measured in the same process,
and to the authors' simulator (about 4,100 steps/s on 10 x 10, docs/environment.md).
Never asserts.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from ffire_marl import FireConfig, FireCore, forest_fire_v0

AUTHORS_STEPS_PER_S = 4100.0  # their simulator on 10x10, single-threaded


def time_loop(step, seconds: float) -> tuple[int, float]:
    step(200)  # warm-up (numba compile is cached, but caches and branch predictors are not)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        n += step(500)
    return n, time.perf_counter() - t0


def core_speed(grid_size: int, num_envs: int, seconds: float) -> float:
    core = FireCore(FireConfig(grid_size=grid_size), num_envs=num_envs, seed=0)
    core.reset()
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 4, (64, num_envs, 1))

    def step(k: int) -> int:
        for i in range(k):
            core.step(actions[i % 64])
            if core.done.any():
                core.reset(core.done)
        return k * num_envs

    n, dt = time_loop(step, seconds)
    return n / dt


def parallel_env_speed(grid_size: int, seconds: float) -> float:
    env = forest_fire_v0.parallel_env(grid_size=grid_size)
    rng = np.random.default_rng(0)
    _, infos = env.reset(seed=0)

    def step(k: int) -> int:
        nonlocal infos
        for _ in range(k):
            if not env.agents:
                _, infos = env.reset()
            actions = {}
            for agent in env.agents:
                mask = infos[agent]["action_mask"]
                valid = np.flatnonzero(mask)
                actions[agent] = int(rng.choice(valid)) if len(valid) else int(rng.integers(4))
            _, _, _, _, infos = env.step(actions)
        return k

    n, dt = time_loop(step, seconds)
    return n / dt


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="time per measurement")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    args = parser.parse_args()

    rows = []
    for n in (10, 14):
        ref = core_speed(n, 1, args.seconds)
        rows.append(("parallel env, B=1", n, parallel_env_speed(n, args.seconds), ref))
        for b in (1, 64, 1024):
            rows.append((f"core, B={b}", n, ref if b == 1 else core_speed(n, b, args.seconds), ref))
    if args.json:
        print(json.dumps([{"what": w, "grid_size": n, "steps_per_s": s} for w, n, s, _ in rows]))
        return
    print(f"{'what':<20} {'N':>3} {'env-steps/s':>14} {'x core B=1':>11} {'x authors':>10}")
    for what, n, sps, ref in rows:
        print(f"{what:<20} {n:>3} {sps:>14,.0f} {sps / ref:>11.2f} {sps / AUTHORS_STEPS_PER_S:>10.1f}")


if __name__ == "__main__":
    main()
