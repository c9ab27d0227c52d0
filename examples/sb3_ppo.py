"""PPO (Stable-Baselines3) on two bulldozers per grid through the native SB3 VecEnv.

Route: ``ffire_marl.integrations.sb3.ForestFireVecEnv(num_envs=B, ...)``, SB3's ``VecEnv``
over one batched ``ForestFireVectorEnv`` (B grids step in one kernel call; every bulldozer
is a sub-env, so B·k sub-envs share one policy) -> ``VecMonitor`` (episode returns per
sub-env) -> ``PPO("MlpPolicy", seed=s)``, or sb3-contrib's ``MaskablePPO`` with
``--masked`` (the VecEnv has ``action_masks()``). ``seed=s`` works: SB3's
``set_random_seed`` calls ``env.seed(s)``, which gives grid b the seed ``s + b``. A dead
bulldozer keeps its sub-env, inert (reward 0), until its grid's episode ends
(``dead_agents="stay"``). Needs the ``sb3`` extra; seconds on two CPU cores:

    python examples/sb3_ppo.py --timesteps 2048 --seed 0 --n-envs 4
    python examples/sb3_ppo.py --timesteps 2048 --seed 0 --n-envs 4 --masked

The general route, for any PettingZoo env, is SuperSuit (``tests/test_integration_sb3.py``
runs it): ``forest_fire_v0.parallel_env(dead_agents="stay")`` ->
``ss.pettingzoo_env_to_vec_env_v1`` (one vector slot per bulldozer) ->
``ss.concat_vec_envs_v1(vec, n_envs, num_cpus=0, base_class="stable_baselines3")`` ->
``VecMonitor`` -> ``PPO("MlpPolicy", seed=None)``. With ``"stay"`` no ``black_death_v3``
is needed and the done comes on the episode's real last step. There ``PPO(seed=s)``
raises ``AttributeError: 'ConcatVecEnv' object has no attribute 'seed'`` (the
``VecEnvWrapper.seed`` of SuperSuit's ``SB3VecEnvWrapper`` forwards to SuperSuit's
``ConcatVecEnv``, a Gymnasium ``VectorEnv`` without ``seed()``), so seed by hand: SB3's
``set_random_seed(s)`` (Python, NumPy, torch), then the inner
``vec_env.venv.reset(seed=s)`` (env copy i gets ``s + i``), and ``PPO(seed=None)``;
``learn()``'s own unseeded reset continues the seeded streams. Unseeded, the copies are
cloudpickle clones with one random state and start their episodes alike.
"""

from __future__ import annotations

import argparse

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import VecMonitor

from ffire_marl.integrations.sb3 import ForestFireVecEnv

ENV_KWARGS = dict(grid_size=10, n_bulldozers=2, max_cycles=100)


def make_vec_env(n_grids: int) -> VecMonitor:
    """``n_grids`` grids in one batched env, one SB3 sub-env per bulldozer (2 per grid)."""
    return VecMonitor(ForestFireVecEnv(num_envs=n_grids, **ENV_KWARGS))


def train(timesteps: int, seed: int, n_grids: int, masked: bool = False):
    """A short run; one rollout is ``n_steps`` steps of every bulldozer sub-env."""
    if masked:
        from sb3_contrib import MaskablePPO as algo  # the sb3 extra installs sb3-contrib
    else:
        algo = PPO
    model = algo("MlpPolicy", make_vec_env(n_grids), n_steps=128, batch_size=256, n_epochs=4,
                 seed=seed, device="cpu", verbose=0)
    model.set_logger(Logger(None, []))  # SB3's default logger makes a folder in the temp dir
    model.learn(total_timesteps=timesteps)
    return model


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--timesteps", type=int, default=2048, help="bulldozer-steps to train for")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-envs", type=int, default=4, help="grids (2 bulldozer sub-envs each)")
    p.add_argument("--masked", action="store_true",
                   help="sb3-contrib's MaskablePPO with the env's action masks")
    args = p.parse_args(argv)
    model = train(args.timesteps, args.seed, args.n_envs, args.masked)
    print(f"{type(model).__name__}(seed={args.seed}): grid b seeded {args.seed} + b")
    print(f"timesteps {model.num_timesteps} ({model.n_envs} bulldozer sub-envs)")
    episodes = list(model.ep_info_buffer)  # VecMonitor's last <= 100 sub-env episodes
    if episodes:
        print(f"episodes {len(episodes)}: mean reward {np.mean([e['r'] for e in episodes]):.1f}, "
              f"mean length {np.mean([e['l'] for e in episodes]):.1f} (per bulldozer sub-env)")
    else:
        print("no episode finished yet")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
