"""BenchMARL end-to-end speed: frames per second of collection + training.

    python benchmarks/benchmarl_speed.py [--algorithm mappo] [--iterations 3]
        [--old-iterations 1] [--grid-size 10] [--bulldozers 2] [--scenario paper]

One torch thread, the same task config, seed and experiment config (the
shipped :func:`ffire_marl.integrations.benchmarl_cpu.cpu_experiment_config`: 64 envs,
6400 frames per batch), BenchMARL trains the algorithm on each backend of the task:

  * batched: the default, one ``ForestFireEnv(num_envs=64)`` stepped directly;
  * old route: ``backend="pettingzoo"``, a ``SerialEnv`` of 64 ``PettingZooWrapper``
    copies (slow to collect: one iteration, about a minute, by default).

Each backend trains in a fresh process, so neither inherits the other's state. The work
of training is the same on both routes (same config, same frames per batch), so on a
quiet machine the training seconds should match; where they do not, the machine was
busy (training is the part most sensitive to it).

Frames/s counts every iteration's frames over the time from the end of BenchMARL's setup
to the end of the last training (the first iteration's warm-up is a small part of it on
either route), split into collection and training. A frame is one env step of one fire
(TorchRL's count). Prints; never asserts.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context

import torch
from benchmarl.algorithms import MappoConfig, QmixConfig
from benchmarl.experiment import Callback, Experiment
from benchmarl.models import MlpConfig

from ffire_marl.integrations.benchmarl import ForestFireTask
from ffire_marl.integrations.benchmarl_cpu import cpu_experiment_config

ALGORITHMS = {"mappo": MappoConfig, "qmix": QmixConfig}


class Clock(Callback):
    """When each batch was collected and when its training ended."""

    def __init__(self):
        super().__init__()
        self.setup = 0.0
        self.collected: list[float] = []
        self.trained: list[float] = []
        self.frames: list[int] = []

    def on_setup(self):
        self.setup = time.perf_counter()

    def on_batch_collected(self, batch):
        self.collected.append(time.perf_counter())
        self.frames.append(batch.numel())

    def on_train_end(self, training_td, group):
        self.trained.append(time.perf_counter())  # one group: once per iteration


@dataclass
class Speed:
    frames_per_s: float
    collection_s: float  # per iteration
    training_s: float


def measure(algorithm: str, task_config: dict, iterations: int, seed: int) -> Speed:
    """BenchMARL trains ``iterations`` iterations; their speed."""
    warnings.filterwarnings("ignore", module="torchrl|benchmarl")
    torch.set_num_threads(1)
    clock = Clock()
    cfg = cpu_experiment_config(max_n_iters=iterations, max_n_frames=None, loggers=[],
                                evaluation=False, create_json=False,
                                save_folder=tempfile.mkdtemp(prefix="benchmarl_speed_"))
    task = ForestFireTask.FOREST_FIRE.get_task(config=task_config)
    Experiment(task=task, algorithm_config=ALGORITHMS[algorithm].get_from_yaml(),
               model_config=MlpConfig.get_from_yaml(),
               critic_model_config=MlpConfig.get_from_yaml(), seed=seed, config=cfg,
               callbacks=[clock]).run()
    starts = [clock.setup] + clock.trained[:-1]
    collection = sum(c - s for c, s in zip(clock.collected, starts))
    training = sum(t - c for t, c in zip(clock.trained, clock.collected))
    return Speed(sum(clock.frames) / (clock.trained[-1] - clock.setup),
                 collection / iterations, training / iterations)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algorithm", choices=sorted(ALGORITHMS), default="mappo")
    p.add_argument("--iterations", type=int, default=3, help="iterations on the batched env")
    p.add_argument("--old-iterations", type=int, default=1, help="iterations on the old route")
    p.add_argument("--grid-size", type=int, default=10)
    p.add_argument("--bulldozers", type=int, default=2)
    p.add_argument("--scenario", default="paper")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    if min(args.iterations, args.old_iterations) < 1:
        p.error("--iterations and --old-iterations must be >= 1")
    config = {"scenario": args.scenario, "grid_size": args.grid_size,
              "n_bulldozers": args.bulldozers, "max_cycles": 100}
    cfg = cpu_experiment_config()
    print(f"BenchMARL {args.algorithm}, {args.scenario}, N = {args.grid_size}, "
          f"k = {args.bulldozers}, max_cycles = 100; cpu_experiment_config "
          f"({cfg.on_policy_n_envs_per_worker} envs, {cfg.on_policy_collected_frames_per_batch} "
          f"frames per batch); seed {args.seed}; one torch thread")
    speeds = {}
    for backend, iterations in (("batched", args.iterations), ("pettingzoo", args.old_iterations)):
        with ProcessPoolExecutor(1, mp_context=get_context("spawn")) as fresh:
            speeds[backend] = s = fresh.submit(measure, args.algorithm,
                                               {**config, "backend": backend}, iterations,
                                               args.seed).result()
        print(f"  {backend:>10}: {s.frames_per_s:9,.0f} frames/s end to end "
              f"(per iteration: collection {s.collection_s:6.2f} s, training "
              f"{s.training_s:5.2f} s; {iterations} iterations)")
    ratio = speeds["batched"].frames_per_s / speeds["pettingzoo"].frames_per_s
    print(f"  batched / old route: {ratio:.1f}x")


if __name__ == "__main__":
    main()
