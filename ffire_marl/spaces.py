"""The observation and state spaces of every adapter, and the centralised state, built
in one place from a config and a core (``docs/environment.md``, "Multi-agent API").

* :func:`observation_space` -- ``Box(0, high, config.observation_shape, int8)`` over
  ``config.plane_names``: high is 1 on a binary plane, 100 on the ``fuel`` percent. The
  shape is (C, N, N) in the global view, (C + 1, 2r + 1, 2r + 1) in the egocentric one
  (``docs/environment.md``, "Observation view").
* :func:`state_space`, :func:`global_state` and :func:`global_states` -- the centralised
  state over ``config.state_plane_names``: one plane per bulldozer (its cell; zero once it is
  dead), burning, dug (encoded as in the observations), the extra observation planes,
  then the continuous ``state_planes`` (temperature, fuel left). It is int8 unless
  continuous planes are asked for, float32 then. The bulldozers' planes show where they
  are, whether or not the observations hide them: a centralised critic sees the truth.
  The state is of the whole grid whatever the observation view.
"""

from __future__ import annotations

import numpy as np
from gymnasium.spaces import Box

from ffire_marl.config import FireConfig
from ffire_marl.core import FireCore


def _box(names: tuple[str, ...], size: int, dtype) -> Box:
    high = np.stack([np.full((size, size), FireConfig.plane_high(n), dtype) for n in names])
    return Box(np.zeros_like(high), high, dtype=dtype)


def observation_space(config: FireConfig) -> Box:
    """One bulldozer's observation space, of shape ``config.observation_shape``."""
    return _box(config.plane_names, config.observation_shape[-1], np.int8)


def state_dtype(config: FireConfig) -> type:
    return np.float32 if config.state_planes else np.int8


def state_space(config: FireConfig) -> Box:
    """The centralised state's space."""
    return _box(config.state_plane_names, config.grid_size, state_dtype(config))


def global_states(core: FireCore, planes: np.ndarray | None = None) -> np.ndarray:
    """The centralised state of every env of ``core``, ``(B, S, N, N)``: a fresh array.
    ``planes``: ``core.observe()`` if the caller has it already; it is not used in the
    egocentric view, whose planes are not the grid's (the state reads the global ones)."""
    cfg = core.config
    K, maps = core.n_bulldozers, cfg.map_plane_names
    n_extra = len(maps)
    if planes is None or cfg.observation_view != "global":
        planes = core.observe_global()
    obs = planes[:, 0]  # the map is in every view
    st = np.zeros((core.num_envs,) + state_space(cfg).shape, state_dtype(cfg))
    b, k = np.nonzero(core.alive)  # a bulldozer's true cell, hidden or not
    st[b, k, core.pos[b, k, 1], core.pos[b, k, 0]] = 1
    st[:, K:K + 2] = obs[:, 1:3]
    names = cfg.global_plane_names
    for i, name in enumerate(maps):  # the agent-id planes are the observer's, not the map's
        st[:, K + 2 + i] = obs[:, names.index(name)]
    arrays = {"temperature": core.temperature, "fuel_left": core.fuel}
    for i, name in enumerate(cfg.state_planes):
        st[:, K + 2 + n_extra + i] = arrays[name]
    return st


def global_state(core: FireCore, b: int = 0) -> np.ndarray:
    """The centralised state of env ``b`` of ``core``: a fresh array."""
    return global_states(core)[b]
