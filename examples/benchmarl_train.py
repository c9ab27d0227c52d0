"""Train a BenchMARL algorithm on two bulldozers, 10 x 10, with BenchMARL's own defaults.

    pip install -c constraints.txt -e ".[benchmarl]"
    python examples/benchmarl_train.py --algorithm mappo --iterations 5

Everything but the run's length and logging comes from BenchMARL's yaml defaults (the
algorithm, the MLP or CNN, the experiment). ``--unmasked`` trains without the action mask,
so bulldozers can die and the survivors play on. See ``docs/environment.md``,
"Integrations".
"""

from __future__ import annotations

import argparse
import tempfile

from benchmarl.algorithms import IppoConfig, MappoConfig, QmixConfig, VdnConfig
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models import CnnConfig, MlpConfig

from ffire_marl.integrations.benchmarl import ForestFireTask

ALGORITHMS = {"mappo": MappoConfig, "ippo": IppoConfig, "qmix": QmixConfig, "vdn": VdnConfig}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algorithm", choices=sorted(ALGORITHMS), default="mappo")
    p.add_argument("--iterations", type=int, default=5, help="collection-training iterations")
    p.add_argument("--frames-per-batch", type=int, default=2000, help="env steps per iteration")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--unmasked", action="store_true", help="train without the action mask")
    p.add_argument("--cnn", action="store_true", help="image observations and BenchMARL's CNN")
    p.add_argument("--out", default=None, help="folder of BenchMARL's csv logs (default: a temp dir)")
    args = p.parse_args()

    task = ForestFireTask.FOREST_FIRE.get_task(config={
        "grid_size": 10, "n_bulldozers": 2, "max_cycles": 100, "action_mask": not args.unmasked,
        "observation_layout": "image" if args.cnn else "flat"})
    model = CnnConfig if args.cnn else MlpConfig
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_iters, cfg.max_n_frames = args.iterations, None
    cfg.on_policy_collected_frames_per_batch = args.frames_per_batch
    cfg.off_policy_collected_frames_per_batch = args.frames_per_batch
    cfg.loggers, cfg.render, cfg.evaluation_interval = ["csv"], False, args.frames_per_batch
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    # the yaml's 10^6-frame replay buffer would preallocate about 10 GB at 10 x 10
    cfg.off_policy_memory_size = 100_000
    cfg.save_folder = args.out or tempfile.mkdtemp(prefix="benchmarl_")
    experiment = Experiment(task=task, algorithm_config=ALGORITHMS[args.algorithm].get_from_yaml(),
                            model_config=model.get_from_yaml(),
                            critic_model_config=model.get_from_yaml(), seed=args.seed, config=cfg)
    experiment.run()
    print(f"logs in {experiment.folder_name}")


if __name__ == "__main__":
    main()
