"""The batched TorchRL env: fire i of a batch is the ``dead_agents="stay"`` PettingZoo env
seeded ``s + i``, step by step and through partial resets; TorchRL's spec check passes;
bad input is named."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torchrl")

import torch  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from torchrl.envs.utils import check_env_specs, step_mdp  # noqa: E402

from ffire_marl import forest_fire_v0  # noqa: E402
from ffire_marl.integrations.torchrl import GROUP, LAYOUTS, ForestFireEnv, as_layout  # noqa: E402


def _as_layout(planes: np.ndarray, layout: str) -> np.ndarray:
    """One PettingZoo array of planes (C, N, N) as the TorchRL env lays it out."""
    return as_layout(np.ascontiguousarray(planes), layout).numpy()


def _check_fire(td, i: int, pz, obs: dict, infos: dict, layout: str, masks: bool) -> None:
    """Fire i of the TorchRL data ``td`` (a root or a "next" tensordict) shows what the
    PettingZoo env ``pz`` returned."""
    group = td[GROUP]
    for k, agent in enumerate(pz.possible_agents):
        np.testing.assert_array_equal(group["observation"][i, k].numpy(),
                                      _as_layout(obs[agent], layout))
        info = infos[agent]
        for key in ("alive", "died", "contained"):
            assert bool(group["info", key][i, k]) == info[key], (key, i, k)
        if masks:
            np.testing.assert_array_equal(group["action_mask"][i, k].numpy(),
                                          info["action_mask"].astype(bool))
    np.testing.assert_array_equal(td["state"][i].numpy(),
                                  _as_layout(pz.state().astype(np.float32), layout))


def _check_step(next_td, i: int, pz, out, layout: str, masks: bool) -> None:
    obs, rewards, terms, truncs, infos = out
    _check_fire(next_td, i, pz, obs, infos, layout, masks)
    group = next_td[GROUP]
    for k, agent in enumerate(pz.possible_agents):
        assert group["reward"][i, k, 0].item() == np.float32(rewards[agent])
        assert bool(group["terminated"][i, k, 0]) == terms[agent]
        assert bool(group["done"][i, k, 0]) == (terms[agent] or truncs[agent])
    agent = pz.possible_agents[0]
    assert bool(next_td["terminated"][i, 0]) == terms[agent]
    assert bool(next_td["truncated"][i, 0]) == truncs[agent]
    assert bool(next_td["done"][i, 0]) == (terms[agent] or truncs[agent])


def _actions(rng, masks: np.ndarray) -> np.ndarray:
    """Mostly legal moves (so fires last to the step limit), sometimes any move (so
    bulldozers die and the survivors play on)."""
    B, K, _ = masks.shape
    any_move = rng.integers(0, 4, (B, K))
    legal = masks | ~masks.any(-1, keepdims=True)
    pick = np.array([[rng.choice(np.flatnonzero(m)) for m in row] for row in legal])
    return np.where(rng.random((B, K)) < 0.8, pick, any_move)


CONFIGS = st.sampled_from([
    {},
    {"scenario": "wildland"},  # wind, terrain, random ignition, map planes
    {"scenario": "village", "observation_planes": ("house", "agent_id", "burnt"),
     "state_planes": ("temperature", "fuel_left")},
    {"wind_speed": 0.6, "wind_direction": 200.0, "diagonal_spread": True,
     "reward_sharing": "individual", "hide_after_offgrid_move": True},
])


@settings(max_examples=10, deadline=None)
@given(B=st.integers(1, 4), k=st.integers(1, 3), N=st.integers(7, 11), extra=CONFIGS,
       layout=st.sampled_from(LAYOUTS), masks=st.booleans(), seed=st.integers(0, 2**40),
       max_cycles=st.integers(3, 25))
def test_every_fire_is_the_stay_parallel_env_seeded_s_plus_i(B, k, N, extra, layout, masks,
                                                             seed, max_cycles):
    kw = dict(grid_size=N, n_bulldozers=k, max_cycles=max_cycles, **extra)
    env = ForestFireEnv(num_envs=B, observation_layout=layout, action_mask=masks, **kw)
    pzs = [forest_fire_v0.parallel_env(dead_agents="stay", **kw) for _ in range(B)]
    env.set_seed(seed)
    root = env.reset()
    for i, pz in enumerate(pzs):
        _check_fire(root, i, pz, *pz.reset(seed=seed + i), layout, masks)
    rng = np.random.default_rng(seed)
    resets = 0
    for _ in range(40):
        legal = np.stack([env.core.action_masks()[i].astype(bool) for i in range(B)])
        actions = _actions(rng, legal)
        root.set((GROUP, "action"), torch.as_tensor(actions))
        td, root = env.step_and_maybe_reset(root)  # partial resets through "_reset"
        for i, pz in enumerate(pzs):
            out = pz.step({a: int(actions[i, j]) for j, a in enumerate(pz.possible_agents)})
            _check_step(td["next"], i, pz, out, layout, masks)
            if not pz.agents:  # this fire ended: reset alike, the stream goes on
                _check_fire(root, i, pz, *pz.reset(), layout, masks)
                resets += 1
            else:
                _check_fire(root, i, pz, out[0], out[4], layout, masks)
    assert resets > 0 or max_cycles > 20


@pytest.mark.parametrize("kw", [
    {},
    {"observation_layout": "image", "n_bulldozers": 3, "state_planes": ("temperature",)},
    {"action_mask": False, "n_bulldozers": 1, "max_cycles": 4},
    {"scenario": "wildland", "grid_size": 12, "n_bulldozers": 2, "observation_layout": "image"},
])
def test_check_env_specs(kw):
    check_env_specs(ForestFireEnv(num_envs=3, **kw), seed=0)


def test_shapes_dtypes_and_the_channels_last_image():
    env = ForestFireEnv(num_envs=5, grid_size=14, n_bulldozers=2, observation_layout="image",
                        seed=0)
    td = env.reset()
    assert env.batch_size == torch.Size([5])
    assert td[GROUP, "observation"].shape == (5, 2, 14, 14, 4)
    assert td[GROUP, "observation"].dtype == torch.float32
    mask = td[GROUP, "action_mask"]
    assert mask.shape == (5, 2, 4) and mask.dtype == torch.bool
    assert td["state"].shape == (5, 14, 14, 4)  # bulldozer_0, bulldozer_1, burning, dug
    # [y, x, plane]: the fire burns at the centre (x, y) = (7, 7) in the burning plane
    assert td[GROUP, "observation"][0, 0, 7, 7, 1] == 1
    flat = ForestFireEnv(num_envs=5, grid_size=14, n_bulldozers=2, seed=0).reset()
    assert flat[GROUP, "observation"].shape == (5, 2, 4 * 14 * 14)
    assert torch.equal(flat[GROUP, "observation"],
                       td[GROUP, "observation"].movedim(-1, -3).flatten(-3))
    assert env.full_action_spec[GROUP, "action"].shape == (5, 2)
    assert env.full_reward_spec[GROUP, "reward"].shape == (5, 2, 1)
    assert set(env.done_keys) == {"done", "terminated", "truncated",
                                  (GROUP, "done"), (GROUP, "terminated")}


def test_step_data_does_not_alias_the_core_buffers():
    # the core overwrites its arrays every step and a rollout stacks its steps at the end,
    # so a tensor that aliased them would show the last step everywhere
    torch.manual_seed(0)  # rand_action's moves
    env = ForestFireEnv(num_envs=8, n_bulldozers=1, max_cycles=12, seed=3)
    rollout = env.rollout(30, break_when_any_done=False)
    again = ForestFireEnv(num_envs=8, n_bulldozers=1, max_cycles=12, seed=3)
    td, steps = again.reset(), []
    for t in range(30):
        td.set((GROUP, "action"), rollout[:, t][GROUP, "action"])
        out = again.step(td)
        steps.append(out["next"].clone())  # before a reset rewrites the core
        td = again.maybe_reset(step_mdp(out))
    assert (torch.stack(steps, 1) == rollout["next"]).all()
    assert rollout["next", "terminated"].any() and rollout["next", "truncated"].any()
    assert rollout["next", GROUP, "info", "died"].any()


def test_a_finished_fire_stays_done_until_reset():
    env = ForestFireEnv(num_envs=2, n_bulldozers=1, max_cycles=2, seed=0)
    td = env.reset()
    for _ in range(3):
        td.set((GROUP, "action"), torch.zeros(2, 1, dtype=torch.int64))
        td = env.step(td)
        done, reward = td["next", "done"].clone(), td["next", GROUP, "reward"].clone()
        td = step_mdp(td)
    assert done.all() and (reward == 0).all()  # the third step found both fires over
    mask = torch.tensor([[True], [False]])
    td.set("_reset", mask)
    td = env.reset(td)
    assert td["done"].squeeze(-1).tolist() == [False, True]
    # a group-level "_reset" resets the same fires
    td.set((GROUP, "_reset"), torch.tensor([[[False]], [[True]]]))
    assert not env.reset(td)["done"].any()


def test_set_seed_replays_and_fires_differ():
    env = ForestFireEnv(num_envs=6, grid_size=14, n_bulldozers=2)
    env.set_seed(11)
    first = env.reset()[GROUP, "observation"].clone()
    env.set_seed(11)
    assert torch.equal(env.reset()[GROUP, "observation"], first)
    assert len({tuple(x.flatten().tolist()) for x in first}) > 1
    seeded = ForestFireEnv(num_envs=6, grid_size=14, n_bulldozers=2, seed=11)
    assert torch.equal(seeded.reset()[GROUP, "observation"], first)


@pytest.mark.parametrize("kw, message", [
    ({"observation_layout": "pixels"}, "observation_layout"),
    ({"dead_agents": "remove"}, "dead_agents"),
    ({"dead_agents": "vanish"}, "dead_agents"),
    ({"num_envs": 0}, "num_envs"),
    ({"num_envs": -2}, "num_envs"),
    ({"num_envs": True}, "num_envs"),
    ({"num_envs": 2.0}, "num_envs"),
    ({"action_mask": 1}, "action_mask"),
    ({"render_mode": "human"}, "render"),
    ({"grid_size": 3}, "grid_size"),
    ({"scenario": "moon"}, "scenario"),
])
def test_bad_construction_is_named(kw, message):
    with pytest.raises(ValueError, match=message):
        ForestFireEnv(**{"num_envs": 2, **kw})


def test_unknown_keyword_is_a_type_error():
    with pytest.raises(TypeError, match="gridsize"):
        ForestFireEnv(num_envs=2, gridsize=10)


@pytest.mark.parametrize("action, message", [
    (torch.tensor([[0, 4], [1, 2]]), r"0\.\.3.*\[4\]"),
    (torch.tensor([[-1, 0], [1, 2]]), r"0\.\.3.*\[-1\]"),
    (torch.zeros(2, 2, 1, dtype=torch.int64), r"shape \(2, 2\).*\(2, 2, 1\)"),
    (torch.nn.functional.one_hot(torch.zeros(2, 2, dtype=torch.int64), 4), "shape"),
    (torch.zeros(2, 2, dtype=torch.float32), "dtype"),
    (torch.zeros(2, 2, dtype=torch.bool), "dtype"),
])
def test_bad_actions_are_named(action, message):
    env = ForestFireEnv(num_envs=2, n_bulldozers=2, seed=0)
    td = env.reset()
    td.set((GROUP, "action"), action)
    with pytest.raises(ValueError, match=r"\('bulldozers', 'action'\)") as err:
        env.step(td)
    assert err.match(message)


def test_a_missing_action_is_named():
    env = ForestFireEnv(num_envs=2, seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(env.reset())


def test_benchmarl_cnn_reads_the_image_layout_as_channels_last():
    benchmarl_models = pytest.importorskip("benchmarl.models")
    from torchrl.data import Composite, Unbounded

    env = ForestFireEnv(num_envs=3, grid_size=12, n_bulldozers=2, observation_layout="image",
                        scenario="wildland", seed=0)  # C = 6 planes
    spec = env.full_observation_spec_unbatched[GROUP, "observation"]
    model = benchmarl_models.CnnConfig.get_from_yaml().get_model(
        input_spec=Composite({GROUP: Composite({"observation": spec}, shape=(2,))}),
        output_spec=Composite({GROUP: Composite({"logits": Unbounded((2, 4))}, shape=(2,))}),
        agent_group=GROUP, input_has_agent_dim=True, n_agents=2, centralised=False,
        share_params=True, device="cpu", action_spec=env.full_action_spec_unbatched)
    convs = [m for m in model.modules() if isinstance(m, torch.nn.Conv2d)]
    assert convs[0].in_channels == len(env.plane_names) == 6
    assert (model.x, model.y) == (12, 12)
    assert model(env.reset())[GROUP, "logits"].shape == (3, 2, 4)
