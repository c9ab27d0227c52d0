"""Train a BenchMARL algorithm on two bulldozers, 10 x 10, on one batched env.

    pip install -c constraints.txt -e ".[benchmarl]"
    python examples/benchmarl_train.py --algorithm mappo --iterations 5

The task runs on ONE batched TorchRL env of 64 fires (``backend="batched"``, the
default), which BenchMARL steps directly; ``--backend pettingzoo`` runs 64 PettingZoo
copies in a ``SerialEnv`` instead, for comparison. The experiment is the shipped CPU
config (``ffire_marl.integrations.benchmarl_cpu.cpu_experiment_config``: 6400 frames per
batch, 4 passes of 4 minibatches, 50 off-policy optimizer steps; the learning settings
are BenchMARL's yaml defaults), the algorithm and the MLP or CNN are BenchMARL's yaml
defaults. ``--unmasked`` trains without the action mask, so bulldozers can die and the
survivors play on. See ``docs/environment.md``, "Integrations".
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import torch
from benchmarl.algorithms import IppoConfig, MappoConfig, QmixConfig, VdnConfig
from benchmarl.experiment import Experiment
from benchmarl.models import CnnConfig, MlpConfig

from ffire_marl.integrations.benchmarl import BACKENDS, ForestFireTask
from ffire_marl.integrations.benchmarl_cpu import FRAMES_PER_BATCH, cpu_experiment_config

ALGORITHMS = {"mappo": MappoConfig, "ippo": IppoConfig, "qmix": QmixConfig, "vdn": VdnConfig}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algorithm", choices=sorted(ALGORITHMS), default="mappo")
    p.add_argument("--iterations", type=int, default=5, help="collection-training iterations")
    p.add_argument("--frames-per-batch", type=int, default=FRAMES_PER_BATCH,
                   help="env steps per iteration (a multiple of the 64 envs)")
    p.add_argument("--backend", choices=BACKENDS, default="batched")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--unmasked", action="store_true", help="train without the action mask")
    p.add_argument("--cnn", action="store_true", help="image observations and BenchMARL's CNN")
    p.add_argument("--out", default=None,
                   help="folder of BenchMARL's csv logs (default: a temp dir)")
    args = p.parse_args()
    torch.set_num_threads(args.threads)

    task = ForestFireTask.FOREST_FIRE.get_task(config={
        "grid_size": 10, "n_bulldozers": 2, "max_cycles": 100, "backend": args.backend,
        "action_mask": not args.unmasked, "observation_layout": "image" if args.cnn else "flat"})
    model = CnnConfig if args.cnn else MlpConfig
    frames = args.frames_per_batch
    out = Path(args.out or tempfile.mkdtemp(prefix="benchmarl_"))
    out.mkdir(parents=True, exist_ok=True)  # BenchMARL writes into it, never makes it
    cfg = cpu_experiment_config(
        max_n_iters=args.iterations, max_n_frames=None,
        on_policy_collected_frames_per_batch=frames, off_policy_collected_frames_per_batch=frames,
        on_policy_minibatch_size=min(frames, cpu_experiment_config().on_policy_minibatch_size),
        evaluation_interval=frames * args.iterations,  # evaluate after the first and last batch
        save_folder=str(out))
    experiment = Experiment(task=task, algorithm_config=ALGORITHMS[args.algorithm].get_from_yaml(),
                            model_config=model.get_from_yaml(),
                            critic_model_config=model.get_from_yaml(), seed=args.seed, config=cfg)
    experiment.run()
    print(f"logs in {experiment.folder_name}")


if __name__ == "__main__":
    main()
