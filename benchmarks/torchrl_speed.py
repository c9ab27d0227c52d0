"""TorchRL collection speed: frames per second of a random masked policy.

    python benchmarks/torchrl_speed.py [--num-envs 256] [--copies 8] [--seconds 3]
        [--grid-size 14] [--bulldozers 2] [--scenario paper]

In one process, one torch thread, the same setting (default: the ``paper`` scenario on
14 x 14, k = 2, ``max_cycles=100``, the BenchMARL task's default limit), each route
stepped with ``step_and_maybe_reset`` as TorchRL's collectors do:

  * batched: ``ffire_marl.integrations.torchrl.ForestFireEnv(num_envs=B)``;
  * old route: the BenchMARL task's env today, a ``SerialEnv`` of ``--copies``
    ``PettingZooWrapper`` copies with the task's transforms (it is slow, so few copies);
  * core: ``FireCore(num_envs=B)`` replaying the batched env's recorded actions, with
    observations and action masks each step and finished fires reset: the same work
    without TorchRL.

A frame is one env step of one fire (TorchRL's count; k bulldozer-steps each). Prints
frames/s and the ratios; never asserts.
"""

from __future__ import annotations

import argparse
import time

import torch

from ffire_marl import FireCore
from ffire_marl.integrations.torchrl import GROUP, ForestFireEnv

MAX_CYCLES = 100


def masked_random(td, gen: torch.Generator) -> torch.Tensor:
    """A uniform legal move per bulldozer (any move where none is legal)."""
    mask = td[GROUP, "action_mask"]
    weights = (mask | ~mask.any(-1, keepdim=True)).to(torch.float32)
    return torch.multinomial(weights.reshape(-1, 4), 1, generator=gen).reshape(mask.shape[:-1])


def rollout_speed(env, seconds: float, record: list | None = None) -> float:
    """Frames/s of the random masked policy through ``env`` for about ``seconds``."""
    gen = torch.Generator().manual_seed(0)
    td = env.reset()

    def steps(n: int) -> None:
        nonlocal td
        for _ in range(n):
            action = masked_random(td, gen)
            if record is not None:
                record.append(action.numpy().copy())
            td.set((GROUP, "action"), action)
            _, td = env.step_and_maybe_reset(td)

    steps(5)  # warm-up (recorded too: the core replays from the same reset)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        steps(20)
        n += 20
    return n * env.batch_size.numel() / (time.perf_counter() - t0)


def core_speed(env: ForestFireEnv, actions: list) -> float:
    """Frames/s of a ``FireCore`` like ``env``'s, seeded alike, replaying ``actions``."""
    warm = FireCore(env.config, num_envs=env.num_envs, seed=0)
    warm.reset()
    for a in actions[:5]:
        warm.step(a)
    core = FireCore(env.config, num_envs=env.num_envs, seed=0)
    core.reset()
    t0 = time.perf_counter()
    for a in actions:
        core.step(a)
        core.observe()
        core.action_masks()
        if core.done.any():
            core.reset(core.done)
    return len(actions) * core.num_envs / (time.perf_counter() - t0)


def old_route(config: dict, copies: int):
    """The BenchMARL task's env as BenchMARL builds it (``SerialEnv`` + transforms)."""
    from torchrl.envs import Compose, TransformedEnv

    from ffire_marl.integrations.benchmarl import ForestFireTask

    task = ForestFireTask.FOREST_FIRE.get_task(config={**config, "backend": "pettingzoo"})
    env = task.get_env_fun(copies, False, 0, "cpu")()
    return TransformedEnv(env, Compose(*task.get_env_transforms(env)))


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--num-envs", type=int, default=256, help="B of the batched env and the core")
    p.add_argument("--copies", type=int, default=8, help="PettingZoo copies of the old route")
    p.add_argument("--seconds", type=float, default=3.0, help="time per route")
    p.add_argument("--grid-size", type=int, default=14)
    p.add_argument("--bulldozers", type=int, default=2)
    p.add_argument("--scenario", default="paper")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    config = {"scenario": args.scenario, "grid_size": args.grid_size,
              "n_bulldozers": args.bulldozers, "max_cycles": MAX_CYCLES}
    print(f"{args.scenario}, N = {args.grid_size}, k = {args.bulldozers}, "
          f"max_cycles = {MAX_CYCLES}; one torch thread")
    batched = ForestFireEnv(num_envs=args.num_envs, seed=0, **config)
    actions: list = []
    fast = rollout_speed(batched, args.seconds, record=actions)
    core = core_speed(batched, actions)
    old = rollout_speed(old_route(config, args.copies), args.seconds)
    print(f"  batched TorchRL env, B = {args.num_envs}: {fast:12,.0f} frames/s")
    print(f"  FireCore, same actions, B = {args.num_envs}: {core:9,.0f} frames/s")
    print(f"  old route, SerialEnv of {args.copies} PettingZooWrapper: {old:8,.0f} frames/s")
    print(f"  batched / old route: {fast / old:8.1f}x")
    print(f"  FireCore / batched:  {core / fast:8.2f}x")


if __name__ == "__main__":
    main()
