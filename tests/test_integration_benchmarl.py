"""The BenchMARL task: BenchMARL's own algorithms train on it with no glue, survivors play on
after a death, copies are seeded apart, and a bad task config is named."""

from __future__ import annotations

import pytest

pytest.importorskip("benchmarl")

import torch  # noqa: E402
from benchmarl.algorithms import MappoConfig, QmixConfig  # noqa: E402
from benchmarl.experiment import Callback, Experiment, ExperimentConfig  # noqa: E402
from benchmarl.models import CnnConfig, MlpConfig  # noqa: E402

from ffire_marl import forest_fire_v0  # noqa: E402
from ffire_marl.integrations.benchmarl import GROUP, ForestFireTask  # noqa: E402

pytestmark = [pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested"),
              pytest.mark.filterwarnings("ignore:SyncDataCollector has been deprecated"),
              pytest.mark.filterwarnings("ignore:max_n_frames and max_n_iters")]

K2 = {"grid_size": 10, "n_bulldozers": 2, "max_cycles": 100}


class Batches(Callback):
    def __init__(self):
        super().__init__()
        self.batches = []

    def on_batch_collected(self, batch):
        self.batches.append(batch.clone())


def tiny_experiment_config(tmp_path) -> ExperimentConfig:
    """BenchMARL's yaml defaults, shrunk to two short iterations without logging."""
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_iters, cfg.loggers, cfg.evaluation, cfg.render = 2, [], False, False
    cfg.create_json, cfg.checkpoint_interval, cfg.checkpoint_at_end = False, 0, False
    cfg.save_folder = str(tmp_path)
    cfg.sampling_device = cfg.train_device = "cpu"
    cfg.on_policy_collected_frames_per_batch = cfg.off_policy_collected_frames_per_batch = 400
    cfg.on_policy_n_envs_per_worker = cfg.off_policy_n_envs_per_worker = 2
    cfg.on_policy_n_minibatch_iters, cfg.on_policy_minibatch_size = 1, 200
    cfg.off_policy_n_optimizer_steps, cfg.off_policy_train_batch_size = 2, 64
    cfg.off_policy_init_random_frames, cfg.off_policy_memory_size = 0, 1000
    return cfg


def train(algorithm, tmp_path, model=MlpConfig, **task_config):
    task = ForestFireTask.FOREST_FIRE.get_task(config={**K2, **task_config})
    rec = Batches()
    Experiment(task=task, algorithm_config=algorithm.get_from_yaml(),
               model_config=model.get_from_yaml(), critic_model_config=model.get_from_yaml(),
               seed=0, config=tiny_experiment_config(tmp_path), callbacks=[rec]).run()
    return rec.batches


def survivors_played_on(batch) -> int:
    """Steps after which a bulldozer is dead and the episode still goes on."""
    alive = batch["next", GROUP, "info", "alive"]  # (envs, T, k)
    done = batch["next", "done"][..., 0]  # (envs, T)
    return int(((alive == 0).any(-1) & ~done).sum())


@pytest.mark.parametrize("algorithm", [MappoConfig, QmixConfig], ids=["mappo", "qmix"])
def test_benchmarl_trains_unmasked_and_survivors_play_on(algorithm, tmp_path):
    batches = train(algorithm, tmp_path, action_mask=False)
    assert len(batches) == 2
    b = batches[0]
    assert b["next", GROUP, "observation"].dtype == torch.float32
    assert b["next", GROUP, "observation"].shape[-1] == 4 * 10 * 10
    assert b["next", "state"].shape[-1] == 4 * 10 * 10  # 2 bulldozers, burning, dug
    assert survivors_played_on(b) > 0
    assert torch.isfinite(b["next", GROUP, "reward"]).all()


def test_benchmarl_masked_policy_never_dies(tmp_path):
    (b, _) = train(QmixConfig, tmp_path)
    assert b[GROUP, "action_mask"].dtype == torch.bool
    assert not b[GROUP, "action_mask"].all()  # a mask with something in it
    assert (b["next", GROUP, "info", "alive"] == 1).all()


def test_benchmarl_image_layout_trains_a_cnn(tmp_path):
    (b, _) = train(MappoConfig, tmp_path, model=CnnConfig, action_mask=False,
                   observation_layout="image")
    assert b["next", GROUP, "observation"].shape[-3:] == (10, 10, 4)  # channels last
    assert b["next", "state"].shape[-3:] == (10, 10, 4)


def test_benchmarl_copies_are_seeded_apart_and_alike_per_seed():
    task = ForestFireTask.FOREST_FIRE.get_task(config=K2)
    first = [task.get_env_fun(3, False, seed, "cpu")().reset() for seed in (7, 7)]
    obs = [f[GROUP, "observation"] for f in first]
    assert torch.equal(obs[0], obs[1])
    assert not torch.equal(obs[0][0], obs[0][1])
    direct = forest_fire_v0.parallel_env(**K2, dead_agents="stay")
    direct.reset(seed=8)  # TorchRL resets once with the seed when it wraps the env
    assert torch.equal(obs[0][1, 0], torch.as_tensor(direct.reset()[0]["bulldozer_0"]))


def test_benchmarl_default_task_is_k2_with_a_step_limit():
    task = ForestFireTask.FOREST_FIRE.get_from_yaml()
    assert task.max_steps(None) == 100
    assert task.group_map(None) == {GROUP: ["bulldozer_0", "bulldozer_1"]}


@pytest.mark.parametrize("config, error, words", [
    ({"dead_agents": "remove"}, ValueError, "dead_agents='stay'"),
    ({"max_cycles": None}, ValueError, "max_cycles"),
    ({"observation_layout": "nhwc"}, ValueError, "observation_layout"),
    ({"grid_size": 3}, ValueError, "grid_size"),
    ({"wind": 2}, TypeError, "wind"),
])
def test_benchmarl_bad_task_config_is_named(config, error, words):
    with pytest.raises(error, match=words):
        ForestFireTask.FOREST_FIRE.get_task(config={**K2, **config})
