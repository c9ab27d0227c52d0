"""BenchMARL's experiment config for the forest-fire task on a CPU (``docs/environment.md``,
"Integrations").

BenchMARL's yaml defaults are sized for simulators that are slow to step next to a GPU
learner: 6000 frames per batch from 10 envs, then 45 passes of 400-frame minibatches over
each batch (675 optimizer steps) for on-policy learners, and 1000 optimizer steps of 128
per batch (each frame replayed about 21 times) for off-policy ones. The batched env
steps tens of thousands of frames/s, and BenchMARL collects 6400 frames from it with
MAPPO's policy in about a second on one thread, while 45 passes over them would take
about half a minute (the 4 passes here take about 2.5 s): on a CPU the passes, not the
env, take nearly all the time.
:func:`cpu_experiment_config` keeps the yaml's learning settings (learning rates, gamma,
clipping, target updates, exploration) and resizes the rest:

* collection: 64 fires x 100 steps = 6400 frames per batch, one ``max_cycles=100``
  episode per fire (the task's default limit), batched in one env so the policy runs
  once per step for all 64;
* on-policy (MAPPO, IPPO): 4 passes of 4 minibatches of 1600 frames (16 optimizer steps
  per batch), the epochs and minibatches of CleanRL's PPO and within the MAPPO paper's
  advice of few passes;
* off-policy (QMIX, VDN, ...): 50 optimizer steps of 256 frames per batch (each frame
  replayed about twice), a 100,000-frame replay buffer (the yaml's 10^6 preallocates GBs
  at 10 x 10) and no random warm-up frames;
* devices: all "cpu"; evaluation every 20 batches (128,000 frames, the yaml's 120,000 is
  no multiple of the batch) on 10 episodes; csv logs only; no render.

Frames are TorchRL's count: one step of one fire (k bulldozer transitions).
"""

from __future__ import annotations

from typing import Any

from benchmarl.experiment import ExperimentConfig

N_ENVS = 64
FRAMES_PER_BATCH = 6400
MINIBATCH_SIZE = 1600
MINIBATCH_ITERS = 4
OPTIMIZER_STEPS = 50
TRAIN_BATCH_SIZE = 256
MEMORY_SIZE = 100_000
EVALUATION_INTERVAL = 20 * FRAMES_PER_BATCH


def cpu_experiment_config(**overrides: Any) -> ExperimentConfig:
    """BenchMARL's yaml experiment config resized for a CPU (module docstring), then
    ``overrides`` (``ExperimentConfig`` fields, e.g. ``max_n_frames=10**6``)."""
    cfg = ExperimentConfig.get_from_yaml()
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    cfg.on_policy_collected_frames_per_batch = FRAMES_PER_BATCH
    cfg.off_policy_collected_frames_per_batch = FRAMES_PER_BATCH
    cfg.on_policy_n_envs_per_worker = cfg.off_policy_n_envs_per_worker = N_ENVS
    cfg.on_policy_minibatch_size = MINIBATCH_SIZE
    cfg.on_policy_n_minibatch_iters = MINIBATCH_ITERS
    cfg.off_policy_n_optimizer_steps = OPTIMIZER_STEPS
    cfg.off_policy_train_batch_size = TRAIN_BATCH_SIZE
    cfg.off_policy_memory_size = MEMORY_SIZE
    cfg.off_policy_init_random_frames = 0
    cfg.evaluation_interval = EVALUATION_INTERVAL
    cfg.loggers, cfg.render = ["csv"], False
    for key, value in overrides.items():
        if not hasattr(cfg, key):
            raise ValueError(f"ExperimentConfig has no field {key!r}")
        setattr(cfg, key, value)
    return cfg
