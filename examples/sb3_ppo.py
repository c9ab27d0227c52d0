"""PPO (Stable-Baselines3) on two bulldozers through SuperSuit, without ``black_death``.

Route: ``forest_fire_v0.parallel_env(dead_agents="stay")`` ->
``ss.pettingzoo_env_to_vec_env_v1`` (one vector slot per bulldozer, one shared policy) ->
``ss.concat_vec_envs_v1(..., base_class="stable_baselines3")`` -> ``VecMonitor`` (episode
returns per slot) -> ``PPO("MlpPolicy")``. With ``dead_agents="stay"`` a dead bulldozer
keeps its slot (inert, reward 0) until the episode ends, so no ``black_death_v3`` is needed
and the vector env's done comes on the episode's real last step.

Seeding: ``PPO(seed=s)`` raises ``AttributeError: 'ConcatVecEnv' object has no attribute
'seed'``. SB3's ``BaseAlgorithm.set_random_seed`` calls ``env.seed(s)``; the
``VecEnvWrapper.seed`` that SuperSuit's ``SB3VecEnvWrapper`` inherits forwards it to
SuperSuit's ``ConcatVecEnv``, a Gymnasium ``VectorEnv`` without ``seed()``
(``SB3VecEnvWrapper.reset(seed=s)`` calls the same ``seed()``). So build PPO with
``seed=None`` and seed by hand: SB3's ``set_random_seed(s)`` (Python, NumPy, torch) and the
inner ``ConcatVecEnv.reset(seed=s)`` (env copy i gets ``s + i``). ``learn()``'s own
unseeded reset then continues the seeded streams. Unseeded, the copies are cloudpickle
clones with one random state and start their episodes alike.
Needs ``stable-baselines3`` and ``supersuit``; seconds on two CPU cores:

    python examples/sb3_ppo.py --timesteps 2048 --seed 0 --n-envs 4
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
import supersuit as ss
from stable_baselines3 import PPO
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecMonitor

from ffire_marl import forest_fire_v0

ENV_KWARGS = dict(grid_size=10, n_bulldozers=2, max_cycles=100, dead_agents="stay")


def make_vec_env(n_envs: int):
    """``n_envs`` copies of the env, one SB3 vector slot per bulldozer (2 per copy)."""
    vec = ss.pettingzoo_env_to_vec_env_v1(forest_fire_v0.parallel_env(**ENV_KWARGS))
    return ss.concat_vec_envs_v1(vec, n_envs, num_cpus=0, base_class="stable_baselines3")


def seed_run(vec_env, seed: int) -> np.ndarray:
    """Seed Python, NumPy, torch and every env copy; the seeded first observations.

    ``vec_env.seed`` and ``vec_env.reset(seed=...)`` fail (module docstring), so the
    seed goes to the Gymnasium ``ConcatVecEnv`` inside SuperSuit's SB3 wrapper.
    """
    set_random_seed(seed)
    obs, _ = vec_env.venv.reset(seed=seed)
    return obs


def train(timesteps: int, seed: int, n_envs: int) -> PPO:
    """A short PPO run; one rollout is ``n_steps`` steps of every bulldozer slot."""
    vec_env = make_vec_env(n_envs)
    seed_run(vec_env, seed)
    # VecMonitor asks for render_mode through SuperSuit's get_attr, which ConcatVecEnv lacks
    warnings.filterwarnings("ignore", "The `render_mode` attribute is not defined")
    model = PPO("MlpPolicy", VecMonitor(vec_env), n_steps=128, batch_size=256, n_epochs=4,
                seed=None, device="cpu", verbose=0)  # seed=None: PPO's own seeding fails
    model.set_logger(Logger(None, []))  # SB3's default logger makes a folder in the temp dir
    model.learn(total_timesteps=timesteps)
    return model


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--timesteps", type=int, default=2048, help="bulldozer-steps to train for")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-envs", type=int, default=4, help="env copies (2 bulldozer slots each)")
    args = p.parse_args(argv)
    model = train(args.timesteps, args.seed, args.n_envs)
    print(f"seed {args.seed}: set_random_seed({args.seed}) for python/numpy/torch; "
          f"ConcatVecEnv.reset(seed={args.seed}) for the envs (copy i: {args.seed} + i); "
          "PPO(seed=None)")
    print(f"timesteps {model.num_timesteps} ({model.n_envs} bulldozer slots)")
    episodes = list(model.ep_info_buffer)  # VecMonitor's last <= 100 slot-episodes
    if episodes:
        print(f"episodes {len(episodes)}: mean reward {np.mean([e['r'] for e in episodes]):.1f}, "
              f"mean length {np.mean([e['l'] for e in episodes]):.1f} (per bulldozer slot)")
    else:
        print("no episode finished yet")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
