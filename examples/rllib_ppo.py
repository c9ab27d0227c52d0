"""Train one shared PPO policy for two bulldozers on a 10 x 10 forest with RLlib (new API stack).

Needs ``ray[rllib]`` and ``torch``. Sized to finish in a few minutes on two CPU cores:
sampling runs in the driver (no remote env runners) and the batches are small, so the
numbers show that training runs, not that it has converged.

    python examples/rllib_ppo.py --iterations 2 --seed 0

Two runs with the same ``--seed`` print the same lines (on the same machine and library
versions): the script runs itself with ``PYTHONHASHSEED`` fixed, because RLlib orders a
multi-agent episode's agents by their string hashes (see ``ffire_marl.integrations.rllib``).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import time

import ray

from ffire_marl.integrations import rllib

ENV_CONFIG = {"grid_size": 10, "n_bulldozers": 2, "max_cycles": 100}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=2, help="training iterations (default 2)")
    p.add_argument("--seed", type=int, default=0, help="seed of RLlib and the env (default 0)")
    return p.parse_args(argv)


def rerun_with_fixed_hash_seed() -> None:
    """Replace this process by the same command with ``PYTHONHASHSEED`` set to
    :data:`rllib.HASH_SEED`, unless it already is: Python reads the variable only at start-up."""
    if os.environ.get("PYTHONHASHSEED") != rllib.HASH_SEED:
        env = {**os.environ, "PYTHONHASHSEED": rllib.HASH_SEED}
        os.execve(sys.executable, [sys.executable, *sys.orig_argv[1:]], env)


def build(seed: int):
    """The algorithm: the integration's config plus small, quick training settings."""
    config = (
        rllib.ppo_config(ENV_CONFIG)
        .env_runners(num_env_runners=0)  # sample in the driver: no extra process
        .learners(num_learners=0)
        .training(train_batch_size=400, minibatch_size=100, num_epochs=2)
        .debugging(seed=seed)
    )
    return config.build_algo()


def episode_stats(result: dict) -> tuple[float, float, int]:
    """Mean episode return (summed over the bulldozers) and length, over RLlib's window of
    the last 100 episodes, and the number of episodes finished in this iteration."""
    runners = result.get("env_runners", {})
    nan = float("nan")  # no episode finished yet
    return (runners.get("episode_return_mean", nan), runners.get("episode_len_mean", nan),
            int(runners.get("num_episodes", 0)))


def weights_digest(algo) -> str:
    """The first 16 hex digits of a SHA-256 over the shared policy's weights: equal runs
    print equal digests."""
    state = algo.get_module(rllib.SHARED_POLICY).get_state()
    digest = hashlib.sha256()
    for name in sorted(state):
        digest.update(name.encode())
        digest.update(state[name].tobytes())
    return digest.hexdigest()[:16]


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        algo = build(args.seed)
        try:
            for i in range(1, args.iterations + 1):
                ret, length, n = episode_stats(algo.train())
                print(f"iteration {i}: episode_return_mean={ret:.1f} "
                      f"episode_len_mean={length:.1f} episodes={n}", flush=True)
            print(f"policy weights digest: {weights_digest(algo)}")
        finally:
            algo.stop()
    finally:
        ray.shutdown()


if __name__ == "__main__":
    rerun_with_fixed_hash_seed()
    t0 = time.perf_counter()
    main()
    print(f"done in {time.perf_counter() - t0:.0f} s")
