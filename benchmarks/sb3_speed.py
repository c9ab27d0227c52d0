"""Stable-Baselines3 speed: ``ForestFireVecEnv`` against ``DummyVecEnv`` of the Gymnasium env.

    python benchmarks/sb3_speed.py [--num-envs 64] [--grid-size 14] [--n-steps 32]
        [--rollouts 2] [--seconds 2]

In one process, one torch thread, one bulldozer per grid (the Gymnasium env has one), the
``paper`` rules on N x N with ``max_cycles=100``; the two routes:

  * native: ``ffire_marl.integrations.sb3.ForestFireVecEnv(num_envs=B)``, B grids in one
    batched core, masks from its ``action_masks()``;
  * copies: SB3's ``DummyVecEnv`` of B ``gym.make("ffire_marl/ForestFire-v0")`` envs,
    masks through sb3-contrib's ``ActionMasker`` wrapper.

For each: env frames/s of a uniform random allowed move (``get_action_masks`` and
``step``, as ``MaskablePPO`` collects), then end-to-end ``MaskablePPO`` frames/s
(collection and training) with the same hyperparameters and seed, after one warm-up
rollout. A frame is one step of one sub-env. Prints, never asserts.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch
from sb3_contrib import MaskablePPO
from sb3_contrib.common.maskable.utils import get_action_masks
from sb3_contrib.common.wrappers import ActionMasker
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from ffire_marl import ENV_ID
from ffire_marl.integrations.sb3 import ForestFireVecEnv


def gym_mask(env: gym.Env) -> np.ndarray:
    return env.unwrapped.core.action_masks()[0, 0].astype(bool)


def make_routes(B: int, kw: dict) -> dict[str, VecEnv]:
    native = ForestFireVecEnv(num_envs=B, **kw)
    copies = DummyVecEnv([lambda: ActionMasker(gym.make(ENV_ID, **kw), gym_mask)
                          for _ in range(B)])
    return {"native ForestFireVecEnv": native, "DummyVecEnv of gym.make": copies}


def env_speed(env: VecEnv, seconds: float) -> float:
    """Frames/s of a uniform random allowed move through the VecEnv API."""
    rng = np.random.default_rng(0)
    env.seed(0)
    env.reset()

    def steps(n: int) -> None:
        for _ in range(n):
            weights = get_action_masks(env) * rng.random((env.num_envs, 4))
            env.step(weights.argmax(-1))

    steps(5)  # warm-up
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        steps(10)
        n += 10
    return n * env.num_envs / (time.perf_counter() - t0)


def ppo_speed(env: VecEnv, n_steps: int, rollouts: int) -> float:
    """Frames/s of ``MaskablePPO.learn`` over ``rollouts`` rollouts (after one warm-up)."""
    model = MaskablePPO("MlpPolicy", env, n_steps=n_steps,
                        batch_size=min(512, n_steps * env.num_envs), n_epochs=4, seed=0,
                        device="cpu", verbose=0)
    model.set_logger(Logger(None, []))
    model.learn(total_timesteps=n_steps * env.num_envs)  # warm-up: compile, allocate
    frames = rollouts * n_steps * env.num_envs
    t0 = time.perf_counter()
    model.learn(total_timesteps=frames, reset_num_timesteps=False)
    return frames / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--num-envs", type=int, default=64, help="B: grids, one bulldozer each")
    p.add_argument("--grid-size", type=int, default=14)
    p.add_argument("--n-steps", type=int, default=32, help="MaskablePPO's n_steps per sub-env")
    p.add_argument("--rollouts", type=int, default=2, help="timed MaskablePPO rollouts")
    p.add_argument("--seconds", type=float, default=2.0, help="env-only time per route")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    kw = dict(grid_size=args.grid_size, max_cycles=100)
    print(f"B = {args.num_envs}, N = {args.grid_size}, k = 1, max_cycles = 100; MaskablePPO "
          f"n_steps={args.n_steps}, n_epochs=4, one torch thread")
    results = {}
    for name, env in make_routes(args.num_envs, kw).items():
        results[name] = (env_speed(env, args.seconds), ppo_speed(env, args.n_steps, args.rollouts))
        print(f"  {name:<26} env {results[name][0]:>10,.0f} frames/s   "
              f"MaskablePPO {results[name][1]:>8,.0f} frames/s")
        env.close()
    (env_n, ppo_n), (env_c, ppo_c) = results.values()
    print(f"  ratio native / copies: env {env_n / env_c:.1f}x, MaskablePPO {ppo_n / ppo_c:.1f}x")


if __name__ == "__main__":
    main()
