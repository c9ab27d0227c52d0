# noqa: D212, D415
"""
# Forest Fire

| Import               | `from ffire_marl import forest_fire_v0`                      |
|----------------------|--------------------------------------------------------------|
| Actions              | Discrete                                                     |
| Parallel API         | Yes                                                          |
| Manual Control       | No                                                           |
| Agents               | `agents= ['bulldozer_0', ..., 'bulldozer_{k-1}']`            |
| Agents               | k = `n_bulldozers` (1 in the paper; bulldozers can die)      |
| Action Shape         | ()                                                           |
| Action Values        | Discrete(4)                                                  |
| Observation Shape    | (3, N, N) for k = 1, (4, N, N) for k > 1, + extra planes     |
| Observation Shape    | egocentric view: (C + 1, 2r + 1, 2r + 1)                     |
| Observation Values   | {0, 1} (int8); the ``fuel`` plane 0..100                     |
| State Shape          | (k + 2, N, N) + extra planes + state planes                  |
| State Values         | {0, 1} (int8); ``fuel`` 0..100; float32 with state planes    |

## Description

The forest-fire-control simulator of Hammond, Schaap, Sabatelli and Wiering, *Forest Fire
Control with Learning from Demonstration and Reinforcement Learning*. An N x N forest is
all grass (trees) except the centre cell ``(N//2, N//2)``, which burns. Burning cells heat
their four orthogonal neighbours; a cell whose temperature exceeds the ignition threshold
ignites, and a burning cell burns out when its fuel is spent. Bulldozers move one cell
per step and dig every cell they enter: dug cells never burn, so a closed line of dug
cells around the fire *contains* it. A bulldozer that drives into a burning cell dies.
Options beyond the paper (``docs/environment.md``, "Richer fires"): wind, diagonal
spread, maps of trees, water, rock and houses, fires anywhere and several of them,
extra observation planes, and named scenarios.

This module is a thin PettingZoo view of the batched simulator
:class:`ffire_marl.core.FireCore` (one environment, ``num_envs=1``): every rule
(moves, digging, death, the fire, containment, rewards, observations, action masks) is
computed there. See ``docs/environment.md`` for the rules in full and for the points where
the paper's text and the authors' implementation differ.

Coordinates: a cell is ``(x, y)`` = (column, row), ``y`` grows downward; observation
planes are indexed ``[plane, y, x]``.

## Action Space

``Discrete(4)`` per bulldozer: ``0`` = N (y - 1), ``1`` = S (y + 1), ``2`` = E (x + 1),
``3`` = W (x - 1). There is no idle action. A move off the grid, or into water or a house,
leaves the bulldozer where it is. ``infos[agent]["action_mask"]`` (int8, shape (4,)) is the
action mask (``docs/environment.md``, "Action mask"); masking is advisory (the env accepts
every action in 0..3).

Actions must be integers: Python ``int``, NumPy integer scalars and 0-d integer arrays are
accepted; ``bool``, floats (even ``1.0``), strings and arrays of other shapes raise
``ValueError``.

## Observation Space

``Box(0, 1, (C, N, N), int8)`` per bulldozer (``config.observation_shape``), in the
paper's plane order:

| plane | content |
|-------|---------|
| 0 | this bulldozer's cell (all zeros once it is dead) |
| 1 | burning cells |
| 2 | dug cells (1 = dug; 1 = *not* dug with ``invert_dug_plane=True``, as the authors' code fed it) |
| 3 | the other living bulldozers (only when k > 1) |

Then one plane per name of ``observation_planes`` (``non_burnable``, ``house``,
``burnt``, ``fuel``: percent of the cell's starting fuel; ``agent_id``: k planes, the
observer's own all ones). ``env.plane_names`` lists the
planes in order. Flattened, the paper's k = 1 observation has 3N² inputs (300 for
N = 10). With ``observation_view="egocentric"`` each bulldozer's planes are re-centred
on its own cell, with an ``outside`` plane last, shape ``(C + 1, 2r + 1, 2r + 1)``
(``view_radius`` r; N − 1 when None): see ``docs/environment.md``, "Observation view".
``state()`` is the centralised view (``env.state_space``,
``env.state_plane_names``): one plane per bulldozer in ``possible_agents`` order (its
true cell; zero once dead), burning, dug, the extra planes, then ``state_planes``
(``temperature``, ``fuel_left``: float32).

## Rewards

One reward per bulldozer per step. With the default ``reward_mode="priority"`` (the
authors' implementation) exactly one of, by priority:

1. ``contained_reward`` (+1000) the first time the fire is found contained (once per episode);
2. ``death_reward`` (-1000) if a bulldozer died on this step;
3. ``burnout_reward`` x p (+1000 p) when the fire has burnt out, p = fraction of cells never
   burnt and never dug;
4. ``step_reward`` (-1) otherwise.

``house_reward`` (0 in the paper) is added for each house that catches fire.
``reward_mode="sum"`` adds simultaneous rewards (the paper's text). For k > 1,
``reward_sharing="team"`` (default) gives every bulldozer the same reward, counting any
death; ``reward_sharing="individual"`` pays the death penalty only to the bulldozer that
died. For k > 1 a death is never free: on the containment step a bulldozer the death
penalty reaches gets ``contained_reward + death_reward`` (k = 1 keeps the paper's rule).

## Episode End

* A bulldozer that enters a burning cell dies. With ``dead_agents="remove"`` (default) it
  gets ``terminations[agent] = True`` on that step and leaves ``agents``. With
  ``dead_agents="stay"`` it stays in ``agents``, inert, until the episode ends: its plane
  0 is zero, its reward 0 after the death step, ``infos[agent]["alive"]`` False, its
  action mask all ones, its actions ignored; it terminates with everyone.
* Actions of known bulldozers that are no longer live are ignored (both modes); unknown
  names raise ``ValueError``.
* The episode *terminates* for every remaining bulldozer when no cell burns any more or
  when every bulldozer is dead. Containment does **not** end the episode.
* With ``max_cycles=M`` the episode is *truncated* for every remaining bulldozer after M
  steps. The paper has no step limit (``max_cycles=None``, the default).

After the episode is over (``agents == []``), ``step({})`` returns five empty dicts.

## Arguments

```python
from ffire_marl import forest_fire_v0

forest_fire_v0.parallel_env(grid_size=10, n_bulldozers=1, max_cycles=None, render_mode=None,
    dead_agents="remove", heat_potential=0.3, heat_factor=0.54, ignition_threshold=3.0,
    ignition_temperature=None, fuel=20.0, start_radii=(1, 2, 3), reward_mode="priority",
    reward_sharing="team", invert_dug_plane=False, hide_after_offgrid_move=False,
    contained_reward=1000.0, death_reward=-1000.0, burnout_reward=1000.0, step_reward=-1.0,
    wind_speed=0.0, wind_direction=0.0, diagonal_spread=False, terrain="uniform",
    terrain_map=None, ignition="center", n_fires=1, house_reward=0.0,
    observation_planes=(), state_planes=(), observation_view="global", view_radius=None)
# a named scenario, with overrides:
forest_fire_v0.parallel_env(scenario="wildland", grid_size=32, n_bulldozers=4)
# or, equivalently, with a prepared rule set (a preset, say):
forest_fire_v0.parallel_env(config=ffire_marl.preset("implementation"), render_mode=None)
```

Every keyword except ``render_mode``, ``dead_agents``, ``scenario`` and ``config`` is a field of
:class:`ffire_marl.config.FireConfig`, which validates it (``ValueError`` naming the field).
``config=`` and field keywords (or ``scenario``) are mutually exclusive. Unknown keywords raise ``TypeError``.

`grid_size`: N, the grid is N x N (N >= 5; the paper uses 10 and 14).

`n_bulldozers`: k, the number of bulldozers (1 in the paper).

`max_cycles`: step limit reported as truncation (``None`` = no limit).

`dead_agents`: ``"remove"`` (default) or ``"stay"`` (a constant agent set; see Episode
End). Not a ``FireConfig`` field: it is how the PettingZoo view reports deaths.

`state_planes`: continuous planes of ``state()`` (``"temperature"``, ``"fuel_left"``).

`render_mode`: ``None``, ``"human"`` (pygame window), ``"rgb_array"`` or ``"ansi"``.

`start_radii`: radii of the rings around the fire a bulldozer may start on.

`heat_potential`, `heat_factor`, `ignition_threshold`, `ignition_temperature`, `fuel`:
the fire model.

`reward_mode`, `reward_sharing`, `*_reward`: the reward (see Rewards).

`invert_dug_plane`: observation plane 2 as 1 = not dug (the authors' code; the
``implementation`` preset). The default, 1 = dug, is the paper's description (the
``paper`` preset).

`hide_after_offgrid_move`: a bulldozer that tried to leave the grid is missing from the
observations until its next move onto the grid, as the authors' code drew it.

`wind_speed`, `wind_direction`, `diagonal_spread`, `terrain`, `terrain_map`,
`ignition`, `n_fires`, `house_reward`, `observation_planes`: richer fires
(``docs/environment.md``); `scenario`: ``"paper"``, ``"windy"``, ``"wildland"`` or
``"village"``, a named set of them.

`observation_view`, `view_radius`: ``"global"`` (default) or ``"egocentric"`` (each
bulldozer's planes centred on it, cropped to radius r when given; see Observation Space).

``reset(seed=None, options=None)``: ``seed`` seeds the start-cell stream (the same seed
gives the same episode as the Gymnasium env and as ``FireCore(seed=seed)``);
``options={"starts": {"bulldozer_0": (x, y), ...}}`` places every bulldozer exactly
(all agents must be given). Other option keys are ignored.

## Version History

* v0: Initial release (ffire_marl 0.1.0)
* v0, ffire_marl 0.2.0: the ``paper`` and ``implementation`` presets, the
  ``ignition_temperature`` and ``hide_after_offgrid_move`` fields; every default gives the
  same episodes bit for bit.
* v0, ffire_marl 0.3.0: richer fires (wind, diagonal spread, cell kinds and maps, fires
  anywhere, extra planes, scenarios), ``plane_names``, ``info["houses_burnt"]``; every
  default gives the same episodes bit for bit.
* v0, ffire_marl 0.4.0: ``dead_agents="stay"``; actions of dead bulldozers are ignored
  (they raised); ``state()`` has a plane per bulldozer and optional ``state_planes``;
  ``infos[a]["alive"]``; the ``agent_id`` planes; for k > 1 a death on the containment
  step costs its penalty. k = 1 gives the same episodes and rewards bit for bit.
* v0, ffire_marl 0.5.0: ``observation_view="egocentric"`` (and ``view_radius``): each
  bulldozer's planes re-centred on it, with an ``outside`` plane; the global view gives
  the same episodes bit for bit.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium.spaces import Box, Discrete
from pettingzoo import ParallelEnv
from pettingzoo.utils import wrappers
from pettingzoo.utils.conversions import parallel_to_aec

from ffire_marl import render as _render
from ffire_marl.config import FireConfig
from ffire_marl.core import N_ACTIONS, FireCore
from ffire_marl.info import batch_info, bulldozer_info, make_dead_inert
from ffire_marl.spaces import global_state, observation_space, state_space
from ffire_marl.validate import (as_action, as_cell, as_seed, build_config, check_dead_agents,
                                 check_options, check_render_mode)

__all__ = ["ForestFireParallelEnv", "env", "parallel_env", "raw_env"]


# --------------------------------------------------------------------------------------
# the environment
# --------------------------------------------------------------------------------------
class ForestFireParallelEnv(ParallelEnv):
    """PettingZoo ``ParallelEnv`` over a ``FireCore(config, num_envs=1)``; see the module docstring."""

    metadata = {
        "name": "forest_fire_v0",
        "render_modes": ["human", "rgb_array", "ansi"],
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(self, config: FireConfig | None = None, render_mode: str | None = None,
                 dead_agents: str = "remove", **kwargs: Any):
        cfg = build_config(config, **kwargs)
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.dead_agents = check_dead_agents(dead_agents)
        self.config = cfg
        self._core = FireCore(cfg, num_envs=1)
        K = cfg.n_bulldozers
        self.possible_agents = [f"bulldozer_{k}" for k in range(K)]
        self.agent_name_mapping = {a: k for k, a in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        space = observation_space(cfg)
        self._observation_spaces = {a: space for a in self.possible_agents}
        self._action_spaces = {a: Discrete(N_ACTIONS) for a in self.possible_agents}
        self.state_space = state_space(cfg)
        self.plane_names = list(cfg.plane_names)
        self.state_plane_names = list(cfg.state_plane_names)
        self._actions = np.zeros((1, K), np.int64)
        self._live: dict[str, int] = {}
        self._has_reset = False
        self._renderer = _render.ModeRenderer(self.render_mode, fps=self.metadata["render_fps"],
                                              caption=self.metadata["name"],
                                              hint="forest_fire_v0.parallel_env(render_mode='rgb_array')")

    # -- spaces ---------------------------------------------------------------------------
    def observation_space(self, agent: str) -> Box:
        try:
            return self._observation_spaces[agent]
        except (KeyError, TypeError):
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}") from None

    def action_space(self, agent: str) -> Discrete:
        try:
            return self._action_spaces[agent]
        except (KeyError, TypeError):
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}") from None

    # -- properties -----------------------------------------------------------------------
    @property
    def core(self) -> FireCore:
        """The underlying one-environment :class:`FireCore` (read it, do not step it)."""
        return self._core

    @property
    def max_cycles(self) -> int | None:
        return self.config.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int | None) -> None:
        """Change the step limit (validated by FireConfig); takes effect on the next step."""
        self.config = self.config.replace(max_cycles=value)
        self._core.config = self.config

    @property
    def num_agents(self) -> int:
        return len(self.agents)

    @property
    def max_num_agents(self) -> int:
        return len(self.possible_agents)

    # -- API ------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        core = self._core
        options = check_options(options)
        if "start" in options and "starts" not in options:
            raise ValueError(
                "options: the PettingZoo env takes 'starts': {agent: (x, y)} "
                "(the Gymnasium env takes 'start')"
            )
        starts = None
        if options.get("starts") is not None:
            starts = self._parse_starts(options["starts"])
        if seed is not None:
            core.seed(as_seed(seed))
        core.reset(starts=starts)
        self._has_reset = True
        self.agents = self.possible_agents[:]
        self._live = dict(self.agent_name_mapping)
        observations, infos = self._observe(self.agents, None)
        if self.render_mode == "human":
            self.render()
        return observations, infos

    def _parse_starts(self, starts: Any) -> np.ndarray:
        if not isinstance(starts, Mapping):
            raise ValueError(
                f"options['starts'] must be a dict {{agent: (x, y)}}, got {type(starts).__name__}"
            )
        unknown = [a for a in starts if a not in self.agent_name_mapping]
        if unknown:
            raise ValueError(
                f"options['starts']: unknown agent(s) {unknown}; agents are {self.possible_agents}"
            )
        missing = [a for a in self.possible_agents if a not in starts]
        if missing:
            raise ValueError(f"options['starts']: no start for agent(s) {missing} (give every agent)")
        arr = np.zeros((1, len(self.possible_agents), 2), np.int64)
        N = self.config.grid_size
        for a, k in self.agent_name_mapping.items():
            arr[0, k] = as_cell(starts[a], a, N)
        return arr

    def step(self, actions: dict[str, Any]):
        agents = self.agents
        if not agents:
            if not self._has_reset:
                raise RuntimeError("call reset() before step()")
            if actions:
                raise ValueError(
                    f"the episode is over (agents == []); got actions for {sorted(map(str, actions))}; "
                    "call reset()"
                )
            return {}, {}, {}, {}, {}
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}")
        self._take_actions(actions)
        res = self._core.step(self._actions)
        term = bool(res.terminated[0])
        trunc = bool(res.truncated[0])
        died = res.died[0].tolist()
        rew = res.rewards[0].tolist()
        observations, infos = self._observe(agents, res.died)
        rewards, terminations, truncations = {}, {}, {}
        idx = self.agent_name_mapping
        stay = self.dead_agents == "stay"
        for a in agents:
            k = idx[a]
            rewards[a] = rew[k]  # 0 for a bulldozer dead before this step
            d = died[k] and not stay  # "stay": the dead terminate with the episode
            terminations[a] = d or term
            truncations[a] = trunc and not d
        alive = self._core.alive[0]
        self._live = {} if term or trunc else {a: idx[a] for a in agents if alive[idx[a]]}
        if term or trunc:
            self.agents = []
        elif not stay and len(self._live) != len(agents):
            self.agents = list(self._live)
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _take_actions(self, actions: Mapping) -> None:
        """Actions of the living bulldozers into the core's buffer. An action of a known
        bulldozer that is dead is ignored (as PettingZoo's ``aec_to_parallel`` does); an
        unknown name, a bad value or a missing living bulldozer raises ``ValueError``."""
        live, buf, given = self._live, self._actions, 0
        for agent, a in actions.items():
            k = live.get(agent)
            if k is None:
                if agent in self.agent_name_mapping:
                    continue
                raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
            if type(a) is not int or a < 0 or a >= N_ACTIONS:
                a = as_action(a, agent)
            buf[0, k] = a
            given += 1
        if given != len(live):
            missing = [a for a in live if a not in actions]
            raise ValueError(f"missing action for live bulldozer(s) {missing}")

    def _observe(self, agents: list[str], died: np.ndarray | None):
        """Observations and infos for ``agents`` from fresh core arrays (never reused)."""
        obs = self._core.observe()[0]  # (K,) + observation_shape, a new array every call
        batch = batch_info(self._core, died)
        if self.dead_agents == "stay":
            make_dead_inert(batch)
        idx = self.agent_name_mapping
        observations = {a: obs[idx[a]] for a in agents}
        infos = {a: bulldozer_info(batch, 0, idx[a]) for a in agents}
        return observations, infos

    def state(self) -> np.ndarray:
        """The centralised state (``state_plane_names``; :mod:`ffire_marl.spaces`)."""
        return global_state(self._core, 0)

    def render(self):
        return self._renderer(self._core, 0)

    def close(self) -> None:
        self._renderer.close()

    def __str__(self) -> str:
        return self.metadata["name"]


# --------------------------------------------------------------------------------------
# PettingZoo constructors
# --------------------------------------------------------------------------------------
def parallel_env(**kwargs: Any) -> ForestFireParallelEnv:
    """The parallel environment (see the module docstring for the keywords)."""
    return ForestFireParallelEnv(**kwargs)


def raw_env(**kwargs: Any):
    """The AEC environment: ``parallel_to_aec(parallel_env(**kwargs))``."""
    return parallel_to_aec(parallel_env(**kwargs))


def env(**kwargs: Any):
    """The AEC environment with PettingZoo's standard wrappers.

    ``AssertOutOfBoundsWrapper`` rejects an action outside ``Discrete(4)`` with an
    ``AssertionError`` on the offending agent's turn; ``OrderEnforcingWrapper`` requires
    ``reset()`` before ``step()``.
    """
    e = raw_env(**kwargs)
    e = wrappers.AssertOutOfBoundsWrapper(e)
    e = wrappers.OrderEnforcingWrapper(e)
    return e
