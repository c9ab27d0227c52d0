"""The BenchMARL task: BenchMARL's own algorithms train on ONE batched env (never a
``SerialEnv``) or, on request, on PettingZoo copies; survivors play on after a death;
fires are seeded apart and a seed reproduces; a bad task config is named."""

from __future__ import annotations

import pytest

pytest.importorskip("benchmarl")

import torch  # noqa: E402
from benchmarl.algorithms import MappoConfig, QmixConfig  # noqa: E402
from benchmarl.experiment import Callback, Experiment, ExperimentConfig  # noqa: E402
from benchmarl.models import CnnConfig, MlpConfig  # noqa: E402
from torchrl.envs import Compose, SerialEnv, TransformedEnv  # noqa: E402

from ffire_marl import forest_fire_v0  # noqa: E402
from ffire_marl.integrations.benchmarl import BACKENDS, GROUP, ForestFireTask  # noqa: E402
from ffire_marl.integrations.benchmarl_cpu import cpu_experiment_config  # noqa: E402
from ffire_marl.integrations.torchrl import ForestFireEnv  # noqa: E402

pytestmark = [pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested"),
              pytest.mark.filterwarnings("ignore:SyncDataCollector has been deprecated"),
              pytest.mark.filterwarnings("ignore:max_n_frames and max_n_iters")]

K2 = {"grid_size": 10, "n_bulldozers": 2, "max_cycles": 100}
N_ENVS = 4


class Batches(Callback):
    """The collected batches, and the env the collector steps."""

    def __init__(self):
        super().__init__()
        self.batches = []

    def on_batch_collected(self, batch):
        self.batches.append(batch.clone())
        self.env = self.experiment.collector.env


def tiny_experiment_config(tmp_path) -> ExperimentConfig:
    """The shipped CPU config, shrunk to two short iterations without logging."""
    return cpu_experiment_config(
        max_n_iters=2, max_n_frames=None, loggers=[], evaluation=False, create_json=False,
        checkpoint_interval=0, checkpoint_at_end=False, save_folder=str(tmp_path),
        on_policy_collected_frames_per_batch=400, off_policy_collected_frames_per_batch=400,
        on_policy_n_envs_per_worker=N_ENVS, off_policy_n_envs_per_worker=N_ENVS,
        on_policy_n_minibatch_iters=1, on_policy_minibatch_size=200,
        off_policy_n_optimizer_steps=2, off_policy_train_batch_size=64,
        off_policy_memory_size=1000)


def train(algorithm, tmp_path, model=MlpConfig, seed=0, **task_config) -> Batches:
    task = ForestFireTask.FOREST_FIRE.get_task(config={**K2, **task_config})
    rec = Batches()
    tmp_path.mkdir(parents=True, exist_ok=True)  # BenchMARL writes into it, never makes it
    Experiment(task=task, algorithm_config=algorithm.get_from_yaml(),
               model_config=model.get_from_yaml(), critic_model_config=model.get_from_yaml(),
               seed=seed, config=tiny_experiment_config(tmp_path), callbacks=[rec]).run()
    return rec


def survivors_played_on(batch) -> int:
    """Steps after which a bulldozer is dead and the episode still goes on."""
    alive = batch["next", GROUP, "info", "alive"]  # (envs, T, k)
    done = batch["next", "done"][..., 0]  # (envs, T)
    return int(((alive == 0).any(-1) & ~done).sum())


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("algorithm", [MappoConfig, QmixConfig], ids=["mappo", "qmix"])
def test_benchmarl_trains_unmasked_and_survivors_play_on(algorithm, backend, tmp_path):
    rec = train(algorithm, tmp_path, action_mask=False, backend=backend)
    assert len(rec.batches) == 2
    b = rec.batches[0]
    assert b.batch_size == (N_ENVS, 100)
    assert b["next", GROUP, "observation"].dtype == torch.float32
    assert b["next", GROUP, "observation"].shape[-1] == 4 * 10 * 10
    assert b["next", "state"].shape[-1] == 4 * 10 * 10  # 2 bulldozers, burning, dug
    assert survivors_played_on(b) > 0
    assert torch.isfinite(b["next", GROUP, "reward"]).all()
    assert rec.env.batch_size == (N_ENVS,)
    if backend == "batched":  # BenchMARL steps the one batched env itself
        assert isinstance(rec.env.base_env, ForestFireEnv)
        assert not isinstance(rec.env.base_env, SerialEnv)
    else:
        assert isinstance(rec.env.base_env, SerialEnv)


def test_benchmarl_masked_policy_never_dies(tmp_path):
    (b, _) = train(QmixConfig, tmp_path).batches
    assert b[GROUP, "action_mask"].dtype == torch.bool
    assert not b[GROUP, "action_mask"].all()  # a mask with something in it
    assert (b["next", GROUP, "info", "alive"] == 1).all()


def test_benchmarl_image_layout_trains_a_cnn(tmp_path):
    (b, _) = train(MappoConfig, tmp_path, model=CnnConfig, action_mask=False,
                   observation_layout="image").batches
    assert b["next", GROUP, "observation"].shape[-3:] == (10, 10, 4)  # channels last
    assert b["next", "state"].shape[-3:] == (10, 10, 4)


def test_benchmarl_same_seed_same_first_batch(tmp_path):
    first = [train(MappoConfig, tmp_path / str(i), seed=s).batches[0]
             for i, s in enumerate((5, 5, 6))]
    assert (first[0] == first[1]).all()
    assert not torch.equal(first[0][GROUP, "observation"], first[2][GROUP, "observation"])


def task_env(config: dict, num_envs: int, seed: int):
    """The env BenchMARL builds from the task (its transforms applied)."""
    task = ForestFireTask.FOREST_FIRE.get_task(config=config)
    env = task.get_env_fun(num_envs, False, seed, "cpu")()
    return task, TransformedEnv(env, Compose(*task.get_env_transforms(env)))


@pytest.mark.parametrize("layout", ["flat", "image"])
@pytest.mark.parametrize("mask", [True, False])
def test_benchmarl_backends_show_the_same_layout(layout, mask):
    shown = []
    for backend in BACKENDS:
        task, env = task_env({**K2, "backend": backend, "observation_layout": layout,
                              "action_mask": mask}, 2, 0)
        td = env.rand_step(env.reset())
        shown.append({key: (td[key].shape, td[key].dtype)
                      for key in td.keys(include_nested=True, leaves_only=True)})
        specs = (task.observation_spec(env), task.state_spec(env), task.info_spec(env))
        assert [s.shape for s in specs] == [torch.Size([])] * 3
        assert (task.action_mask_spec(env) is not None) == mask
    batched, pettingzoo = shown
    # what a learner reads is laid out alike; the PettingZoo route's infos are float and
    # hold every info of the PettingZoo env (and a group "truncated"), the batched env's
    # are bool: alive, died, contained
    learned = {key: v for key, v in batched.items() if "info" not in key}
    assert learned == {key: v for key, v in pettingzoo.items()
                       if "info" not in key and key[-2:] != (GROUP, "truncated")}
    assert {key: shape for key, (shape, _) in batched.items() if "info" in key}.items() <= {
        key: shape for key, (shape, _) in pettingzoo.items()}.items()


def test_benchmarl_fires_are_seeded_apart_and_alike_per_seed():
    obs = {}
    for backend in BACKENDS:
        first = [task_env({**K2, "backend": backend}, 3, seed)[1].reset() for seed in (7, 7)]
        obs[backend] = [f[GROUP, "observation"] for f in first]
        assert torch.equal(obs[backend][0], obs[backend][1])
        assert not torch.equal(obs[backend][0][0], obs[backend][0][1])
    direct = forest_fire_v0.parallel_env(**K2, dead_agents="stay")
    first_episode = direct.reset(seed=8)[0]["bulldozer_0"]
    assert torch.equal(obs["batched"][0][1, 0], torch.as_tensor(first_episode).flatten().float())
    # TorchRL's PettingZoo wrapper spends the seeded reset when it wraps a copy
    assert torch.equal(obs["pettingzoo"][0][1, 0],
                       torch.as_tensor(direct.reset()[0]["bulldozer_0"]).flatten().float())


def test_benchmarl_default_task_is_k2_batched_with_a_step_limit():
    task = ForestFireTask.FOREST_FIRE.get_from_yaml()
    assert task.max_steps(None) == 100
    assert task.group_map(None) == {GROUP: ["bulldozer_0", "bulldozer_1"]}
    assert task.backend == "batched"


def test_cpu_config_is_valid_for_both_kinds_of_learner():
    cfg = cpu_experiment_config()
    for on_policy in (True, False):
        cfg.validate(on_policy)
        frames = cfg.collected_frames_per_batch(on_policy)
        assert frames % cfg.n_envs_per_worker(on_policy) == 0
    assert cfg.on_policy_collected_frames_per_batch % cfg.on_policy_minibatch_size == 0
    yaml = ExperimentConfig.get_from_yaml()
    assert cfg.on_policy_n_minibatch_iters < yaml.on_policy_n_minibatch_iters
    assert cpu_experiment_config(lr=1e-3).lr == 1e-3
    with pytest.raises(ValueError, match="no_such_field"):
        cpu_experiment_config(no_such_field=1)


@pytest.mark.parametrize("config, error, words", [
    ({"dead_agents": "remove"}, ValueError, "dead_agents='stay'"),
    ({"max_cycles": None}, ValueError, "max_cycles"),
    ({"observation_layout": "nhwc"}, ValueError, "observation_layout"),
    ({"backend": "vmas"}, ValueError, "backend.*'vmas'"),
    ({"action_mask": "yes"}, ValueError, "action_mask"),
    ({"grid_size": 3}, ValueError, "grid_size"),
    ({"wind": 2}, TypeError, "wind"),
])
def test_benchmarl_bad_task_config_is_named(config, error, words):
    with pytest.raises(error, match=words):
        ForestFireTask.FOREST_FIRE.get_task(config={**K2, **config})
