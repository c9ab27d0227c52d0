"""Simulator speed: steps per second, every rule included (containment too).

    python benchmarks/env_speed.py [--seconds 2] [--reference DIR] [--json]

Measures on one core, under random actions, resetting finished episodes:
  * for N = 10 and 14 (the paper preset): the PettingZoo parallel env (B = 1, random
    valid actions) and the batched core at B = 1, 64, 1024, each also as a ratio to the
    core at B = 1 in the same process and to the authors' simulator (about 4,100
    steps/s on 10 x 10, docs/environment.md);
  * richer fires: the core on 32 x 32, k = 4, the ``wildland`` scenario (wind, trees,
    water, fires anywhere) at B = 1024, in env-steps and agent-steps per second, and the
    PettingZoo parallel env of the same setting at B = 1;
  * with ``--reference DIR`` (a checkout of another version, e.g. made by
    ``git worktree add DIR <commit>``): the paper preset's core at B = 1024, N = 10, of
    this code and of DIR's imported into the same process, alternately, best of rounds,
    as the ratio of their step times (this / reference; below 1 is faster).
Never asserts.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from types import ModuleType

import numpy as np

import ffire_marl
from ffire_marl import FireConfig, FireCore, forest_fire_v0

AUTHORS_STEPS_PER_S = 4100.0  # their simulator on 10x10, single-threaded
RICH = dict(grid_size=32, n_bulldozers=4)  # the richer-fires setting, wildland scenario


def time_loop(step, seconds: float) -> tuple[int, float]:
    step(200)  # warm-up (numba compile is cached, but caches and branch predictors are not)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        n += step(500)
    return n, time.perf_counter() - t0


def core_stepper(core, seed: int = 0):
    """``step(k)``: k batched steps under random actions; returns the env-steps taken."""
    core.reset()
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 4, (64, core.num_envs, core.n_bulldozers))

    def step(k: int) -> int:
        for i in range(k):
            core.step(actions[i % 64])
            if core.done.any():
                core.reset(core.done)
        return k * core.num_envs

    return step


def core_speed(config: FireConfig, num_envs: int, seconds: float) -> float:
    n, dt = time_loop(core_stepper(FireCore(config, num_envs=num_envs, seed=0)), seconds)
    return n / dt


def parallel_env_speed(seconds: float, **kwargs) -> float:
    env = forest_fire_v0.parallel_env(**kwargs)
    draws = np.random.default_rng(0).integers(0, 12, 4096).tolist()  # 12: any count of 1..4
    _, infos = env.reset(seed=0)

    def step(k: int) -> int:
        nonlocal infos
        for i in range(k):
            if not env.agents:
                _, infos = env.reset()
            actions = {}
            for j, agent in enumerate(env.agents):
                valid = np.flatnonzero(infos[agent]["action_mask"])
                r = draws[(i * 4 + j) % 4096]
                actions[agent] = int(valid[r % len(valid)]) if len(valid) else r % 4
            _, _, _, _, infos = env.step(actions)
        return k

    n, dt = time_loop(step, seconds)
    return n / dt


def import_reference(directory: str) -> ModuleType:
    """DIR's ``ffire_marl``, imported beside this one: its modules are loaded with DIR
    first on the path, then both copies' entries in ``sys.modules`` are put back so
    each keeps running its own code."""
    ours = {k: v for k, v in sys.modules.items() if k.split(".")[0] == "ffire_marl"}
    for k in ours:
        del sys.modules[k]
    sys.path.insert(0, directory)
    try:
        ref = importlib.import_module("ffire_marl")
        importlib.import_module("ffire_marl.core")
    finally:
        sys.path.remove(directory)
        for k in [k for k in sys.modules if k.split(".")[0] == "ffire_marl"]:
            del sys.modules[k]
        sys.modules.update(ours)
    if ref.__file__ == ffire_marl.__file__:
        raise ValueError(f"{directory} holds no ffire_marl package of its own")
    return ref


def paper_ratio(reference: ModuleType, rounds: int = 6, steps: int = 20) -> tuple[float, float]:
    """(this code's, the reference's) best time per batched step at B = 1024, N = 10,
    from the same states: both cores step the same actions from a snapshot taken after
    10 steps, alternately."""
    B = 1024
    actions = np.random.default_rng(0).integers(0, 4, (10 + steps, B, 1))
    cores = [FireCore(FireConfig(), num_envs=B, seed=0),
             reference.core.FireCore(reference.FireConfig(), num_envs=B, seed=0)]
    snaps = []
    for core in cores:
        core.reset()
        for a in actions[:10]:
            core.step(a)
        snaps.append(core.state_dict())
    best = [np.inf, np.inf]
    for _ in range(rounds):
        for i, (core, snap) in enumerate(zip(cores, snaps)):
            for _ in range(5):
                core.load_state_dict(snap)
                t0 = time.perf_counter()
                for a in actions[10:]:
                    core.step(a)
                best[i] = min(best[i], (time.perf_counter() - t0) / steps)
    return best[0], best[1]


def measure(seconds: float) -> list[dict]:
    rows = []
    for n in (10, 14):
        paper = FireConfig(grid_size=n)
        ref = core_speed(paper, 1, seconds)
        rows.append(dict(what="parallel env, B=1", setting=f"paper {n}x{n}", ref=ref,
                         steps_per_s=parallel_env_speed(seconds, grid_size=n)))
        for b in (1, 64, 1024):
            rows.append(dict(what=f"core, B={b}", setting=f"paper {n}x{n}", ref=ref,
                             steps_per_s=ref if b == 1 else core_speed(paper, b, seconds)))
    rich = FireConfig.from_scenario("wildland", **RICH)
    ref = core_speed(rich, 1, seconds)
    setting = "wildland 32x32 k=4"
    rows.append(dict(what="parallel env, B=1", setting=setting, ref=ref,
                     steps_per_s=parallel_env_speed(seconds, scenario="wildland", **RICH)))
    for b in (1, 1024):
        rows.append(dict(what=f"core, B={b}", setting=setting, ref=ref,
                         steps_per_s=ref if b == 1 else core_speed(rich, b, seconds)))
    for row in rows:
        k = 4 if row["setting"] == setting else 1
        row["agent_steps_per_s"] = row["steps_per_s"] * k
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="time per measurement")
    parser.add_argument("--reference", metavar="DIR",
                        help="a checkout of another version to time the paper preset against")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    args = parser.parse_args()

    compare = None
    if args.reference:
        this, ref = paper_ratio(import_reference(args.reference))
        compare = dict(this_us=this * 1e6, reference_us=ref * 1e6, ratio=this / ref)
    rows = measure(args.seconds)
    if args.json:
        print(json.dumps({"rows": rows, "paper_vs_reference": compare}))
        return
    print(f"{'what':<18} {'setting':<19} {'env-steps/s':>12} {'agent-steps/s':>14} "
          f"{'x core B=1':>10} {'x authors':>9}")
    for r in rows:
        authors = f"{r['steps_per_s'] / AUTHORS_STEPS_PER_S:>9.1f}" if r["setting"] == "paper 10x10" else ""
        print(f"{r['what']:<18} {r['setting']:<19} {r['steps_per_s']:>12,.0f} "
              f"{r['agent_steps_per_s']:>14,.0f} {r['steps_per_s'] / r['ref']:>10.2f} {authors}")
    if compare:
        print(f"\npaper preset, core B=1024 N=10, per step: this {compare['this_us']:.0f} us, "
              f"reference {compare['reference_us']:.0f} us, ratio {compare['ratio']:.3f}")


if __name__ == "__main__":
    main()
