"""Every rule parameter of the simulator in one frozen dataclass, the presets and the
scenarios.

``FireConfig()`` is the **paper** preset: the simulator with the numbers of the
authors' implementation and the observation as the paper describes it (plane 2:
1 = dug). The **implementation** preset draws the observation as the authors' code did,
which is what produced the paper's tables: plane 2 as 1 = *not* dug, and a bulldozer
that tried to leave the grid missing from it until its next move. Both score a step
with the implementation's one reward by priority; the paper's text's summed rewards
are ``reward_mode="sum"``.

Beyond the paper: wind, diagonal spread, cell kinds with their own fuel (terrain maps,
drawn by a generator each episode or given), fires that start anywhere, houses to
protect and extra observation planes; :data:`SCENARIOS` names sets of them.
``docs/environment.md`` states every rule and every point where the text and the
implementation differ.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

RewardMode = Literal["priority", "sum"]
RewardSharing = Literal["team", "individual"]

REWARD_MODES = ("priority", "sum")
REWARD_SHARINGS = ("team", "individual")
TERRAINS = ("uniform", "patches", "wildland", "river", "village")
"""Map generators, drawn afresh each episode (``uniform``: all grass, the paper)."""
IGNITIONS = ("center", "random")
EXTRA_PLANES = ("non_burnable", "house", "burnt", "fuel", "agent_id")
"""Observation planes beyond the paper's, chosen by name (``observation_planes``);
``agent_id`` is k planes, ``agent_0 .. agent_{k-1}``: all ones on the observer's own."""
STATE_PLANES = ("temperature", "fuel_left")
"""Continuous planes a centralised state may add (``state_planes``): float32 values."""
OBSERVATION_VIEWS = ("global", "egocentric")
"""How a bulldozer's planes are laid out (``observation_view``): the grid as it is, or
re-centred on the bulldozer (``docs/environment.md``, "Observation view")."""
OUTSIDE_PLANE = "outside"
"""The egocentric view's last plane: 1 on the view's cells that lie outside the grid."""

# cell kinds: code -> (name, burnable, traversable, fuel, ignition threshold, heat
# potential); grass takes the config's own fuel, threshold and heat potential
GRASS_KIND, TREES, WATER, ROCK, HOUSE = 0, 1, 2, 3, 4
KINDS = {
    GRASS_KIND: ("grass", True, True, None, None, None),
    TREES: ("trees", True, True, 40.0, 4.0, 0.45),
    WATER: ("water", False, False, 0.0, math.inf, 0.0),
    ROCK: ("rock", False, True, 0.0, math.inf, 0.0),
    HOUSE: ("house", True, False, 60.0, 5.0, 0.5),
}
KIND_NAMES = tuple(v[0] for v in KINDS.values())


def ring_cells(radius: int) -> list[tuple[int, int]]:
    """Offsets (dx, dy) of the midpoint-circle ring of ``radius`` around the origin.

    This is the midpoint circle algorithm as the authors used it to place the
    bulldozer: 8, 12 and 16 cells for radius 1, 2 and 3 (radius 1 includes the
    four diagonal neighbours). Order is the algorithm's; every cell appears once.
    """
    if radius < 1:
        raise ValueError(f"start radius must be >= 1, got {radius}")
    x, y = radius, 0
    cells = [(x, y), (-x, -y), (y, -x), (-y, x)]
    p = 1 - radius
    while x > y:
        y += 1
        if p <= 0:
            p += 2 * y + 1
        else:
            x -= 1
            p += 2 * y - 2 * x + 1
        if x < y:
            break
        cells += [(x, y), (-x, y), (x, -y), (-x, -y)]
        if x != y:
            cells += [(y, x), (-y, x), (y, -x), (-y, -x)]
    return cells


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


@dataclass(frozen=True)
class FireConfig:
    """The simulator's rules. Frozen: build a new one with :meth:`replace`."""

    grid_size: int = 10
    """N: the grid is N x N cells (the paper uses 10 and 14; any N >= 5 works)."""
    n_bulldozers: int = 1
    """k: number of bulldozers (1 is the paper's setup)."""
    heat_potential: float = 0.3
    """Heat a burning grass cell gives off."""
    heat_factor: float = 0.54
    """Multiplies every cell's heat; 0.54 x 0.3 = 0.162 per grass neighbour per step."""
    ignition_threshold: float = 3.0
    """A grass cell ignites when its temperature is strictly greater than this."""
    ignition_temperature: float | None = None
    """Temperature of a cell a fire starts in; None = its ignition threshold + 1 (the
    implementation). A burning cell's temperature is never read again."""
    fuel: float = 20.0
    """Fuel of a grass cell; a burning cell loses 1 per step and burns out at <= 0."""
    start_radii: tuple[int, ...] = (1, 2, 3)
    """Radii of the midpoint-circle rings a bulldozer may start on (uniform radius, then uniform cell)."""
    max_cycles: int | None = None
    """Step limit, reported as truncation; None = no limit (the paper)."""
    reward_mode: RewardMode = "priority"
    """'priority': one reward per step, contained > died > burnt out > step (implementation);
    'sum': simultaneous rewards are added (paper's text)."""
    reward_sharing: RewardSharing = "team"
    """k > 1 only. 'team': every bulldozer gets the same reward, counting any death;
    'individual': the death penalty goes only to the bulldozer that died."""
    invert_dug_plane: bool = False
    """Observation plane 2 as the implementation fed it, 1 = *not* dug (the
    implementation preset); False = 1 = dug, as the paper describes it (the default)."""
    hide_after_offgrid_move: bool = False
    """True: a bulldozer whose move failed (off the grid, or into a cell it cannot enter)
    is missing from every observation until its next move succeeds, as the authors' code
    drew it (the implementation preset); False: always observed."""
    contained_reward: float = 1000.0
    """Paid the first time the fire is found contained (once per episode)."""
    death_reward: float = -1000.0
    """Paid when a bulldozer dies (enters a burning cell)."""
    burnout_reward: float = 1000.0
    """Multiplied by the undamaged fraction p when the fire has burnt out."""
    step_reward: float = -1.0
    """Paid on every other step."""
    wind_speed: float = 0.0
    """>= 0; a neighbour in direction θ gets heat x max(0, 1 + speed·cos(θ − direction))."""
    wind_direction: float = 0.0
    """Degrees the wind blows *toward*: 0 = north (row − 1), 90 = east (column + 1)."""
    diagonal_spread: bool = False
    """Heat also reaches the 4 diagonal neighbours, x 1/√2 (and the containment test
    follows diagonal steps too)."""
    terrain: str = "uniform"
    """Map generator, drawn each episode: 'uniform' (all grass, the paper), 'patches'
    (trees and grass), 'wildland' (patches and lakes), 'river', 'village'."""
    terrain_map: tuple[tuple[int, ...], ...] | None = None
    """A fixed (N, N) map of cell kinds [row][column] instead of a generator (an array
    or a .npy path is accepted and stored as nested tuples)."""
    ignition: str = "center"
    """'center': the first fire at (N//2, N//2) (the paper); 'random': anywhere burnable
    far enough from the border for the start rings."""
    n_fires: int = 1
    """Fires at the start; the ones after the first always start at random."""
    house_reward: float = 0.0
    """Added to the step's reward for each house that catches fire (a penalty: < 0)."""
    observation_planes: tuple[str, ...] = ()
    """Extra observation planes after the paper's, by name: 'non_burnable', 'house',
    'burnt', 'fuel' (percent of the cell's starting fuel, 0..100)."""
    state_planes: tuple[str, ...] = ()
    """Continuous planes after the centralised state's others: 'temperature', 'fuel_left'
    (each cell's value, as float32; the state is then float32 throughout)."""
    observation_view: str = "global"
    """'global': the planes of the whole grid, as the paper has them; 'egocentric': each
    bulldozer's planes re-centred on its own cell, plus an 'outside' plane
    (``docs/environment.md``, "Observation view"). The state stays global."""
    view_radius: int | None = None
    """Egocentric view only: r >= 1 crops the view to (2r + 1) x (2r + 1) cells around the
    bulldozer; None shows the whole grid from every cell, r = N − 1 ("Observation view")."""

    def __post_init__(self) -> None:
        if self.terrain_map is not None and not isinstance(self.terrain_map, tuple):
            object.__setattr__(self, "terrain_map", _as_map(self.terrain_map))
        for name in ("start_radii", "observation_planes", "state_planes"):
            if isinstance(getattr(self, name), (list, np.ndarray)):
                object.__setattr__(self, name, tuple(getattr(self, name)))
        if isinstance(self.view_radius, np.integer):  # a plain int, as JSON writes it
            object.__setattr__(self, "view_radius", int(self.view_radius))
        self.validate()

    # -- derived ---------------------------------------------------------------------
    @property
    def fire_origin(self) -> tuple[int, int]:
        """(x, y) = (column, row) of the centre, where ``ignition="center"`` starts the fire."""
        m = self.grid_size // 2
        return (m, m)

    @property
    def start_temperature(self) -> float:
        """Temperature a grass cell starts burning at (see ``ignition_temperature``)."""
        if self.ignition_temperature is None:
            return float(self.ignition_threshold) + 1.0
        return float(self.ignition_temperature)

    @property
    def heat_per_step(self) -> float:
        """Heat one burning grass cell adds to each grass orthogonal neighbour per step
        without wind."""
        return self.heat_potential * self.heat_factor

    @property
    def n_planes(self) -> int:
        """Observation planes: self, burning, dug (+ other bulldozers when k > 1), extras
        (+ ``outside`` in the egocentric view)."""
        return len(self.plane_names)

    @property
    def view_size(self) -> int:
        """The side of an observation's planes: N in the global view, 2r + 1 in the
        egocentric one (r = ``view_radius``, N − 1 when it is None)."""
        if self.observation_view == "global":
            return self.grid_size
        r = self.grid_size - 1 if self.view_radius is None else self.view_radius
        return 2 * r + 1

    @property
    def observation_shape(self) -> tuple[int, int, int]:
        """One bulldozer's observation, (planes, rows, columns): (C, N, N) in the global
        view, (C + 1, 2r + 1, 2r + 1) in the egocentric one. Every adapter's space and
        every buffer of observations takes its shape from here."""
        V = self.view_size
        return (self.n_planes, V, V)

    @property
    def extra_plane_names(self) -> tuple[str, ...]:
        """The extra observation planes, ``agent_id`` spelt out as its k planes."""
        out: tuple[str, ...] = ()
        for name in self.observation_planes:
            out += (tuple(f"agent_{j}" for j in range(self.n_bulldozers))
                    if name == "agent_id" else (name,))
        return out

    @property
    def global_plane_names(self) -> tuple[str, ...]:
        """The planes of the global view, in order: what the simulator draws on the grid
        before an egocentric view re-centres it."""
        own = ("self", "burning", "dug") + (("others",) if self.n_bulldozers > 1 else ())
        return own + self.extra_plane_names

    @property
    def plane_names(self) -> tuple[str, ...]:
        """The observation's planes, in order: the global view's, then ``outside`` in
        the egocentric view."""
        if self.observation_view == "egocentric":
            return self.global_plane_names + (OUTSIDE_PLANE,)
        return self.global_plane_names

    @property
    def map_plane_names(self) -> tuple[str, ...]:
        """The extra planes that show the map (the same in every bulldozer's view): all
        but the agent-id planes."""
        return tuple(n for n in self.observation_planes if n != "agent_id")

    @property
    def state_plane_names(self) -> tuple[str, ...]:
        """The centralised state's planes (``state()`` of the PettingZoo env), in order:
        one per bulldozer, burning, dug, the map's extra planes, the state planes."""
        own = tuple(f"bulldozer_{k}" for k in range(self.n_bulldozers)) + ("burning", "dug")
        return own + self.map_plane_names + self.state_planes

    @staticmethod
    def plane_high(name: str) -> float:
        """The largest value of a plane: 1, 100 for ``fuel`` (percent), unbounded for
        the continuous state planes."""
        return math.inf if name in STATE_PLANES else 100 if name == "fuel" else 1

    @property
    def start_cells(self) -> list[tuple[int, int]]:
        """Every (x, y) a bulldozer may start on around the centre, over all start radii."""
        mx, my = self.fire_origin
        return [(mx + dx, my + dy) for r in self.start_radii for dx, dy in ring_cells(r)]

    @property
    def terrain_hash(self) -> str | None:
        """SHA-256 of the fixed map's kinds (None without one): the map in short."""
        if self.terrain_map is None:
            return None
        return hashlib.sha256(np.asarray(self.terrain_map, np.int8).tobytes()).hexdigest()

    def kind_table(self) -> np.ndarray:
        """(kinds, 3) float64: fuel, ignition threshold and heat (potential x heat factor)
        of each kind; grass has this config's own."""
        out = np.zeros((len(KINDS), 3))
        for code, (_, _, _, fuel, thresh, hp) in KINDS.items():
            if code == GRASS_KIND:
                fuel, thresh, hp = self.fuel, self.ignition_threshold, self.heat_potential
            out[code] = (fuel, thresh, 0.0 if hp == 0.0 else hp * self.heat_factor)
        return out

    def replace(self, **changes: Any) -> "FireConfig":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["start_radii"] = list(self.start_radii)
        d["observation_planes"] = list(self.observation_planes)
        d["state_planes"] = list(self.state_planes)
        if self.terrain_map is not None:
            d["terrain_map"] = [list(row) for row in self.terrain_map]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "FireConfig":
        """The config of ``to_dict`` output; a missing field takes its default, so a dict
        written before a field existed still reads as the rules it ran under."""
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown FireConfig field(s): {sorted(unknown)}")
        d = dict(d)
        for name in ("start_radii", "observation_planes", "state_planes"):
            if name in d:
                d[name] = tuple(d[name])
        return cls(**d)

    @classmethod
    def from_scenario(cls, name: str, **overrides: Any) -> "FireConfig":
        """The named scenario (:data:`SCENARIOS`) with ``overrides`` applied."""
        if name not in SCENARIOS:
            raise ValueError(f"unknown scenario {name!r}; choose from {tuple(SCENARIOS)}")
        return cls(**{**SCENARIOS[name], **overrides})

    # -- validation ------------------------------------------------------------------
    def validate(self) -> None:
        """Raise ValueError naming the first impossible field."""
        _check_sizes(self)
        _check_fire(self)
        _check_choices(self)
        _check_view(self)
        _check_rings(self)
        _check_map(self)


def _as_map(value: Any) -> tuple[tuple[int, ...], ...]:
    """A map given as an array or a .npy path, as nested tuples of kind codes."""
    if isinstance(value, str) or hasattr(value, "__fspath__"):
        value = np.load(value, allow_pickle=False)
    arr = np.asarray(value)
    if arr.ndim != 2 or arr.dtype.kind not in "iu":
        raise ValueError(f"terrain_map must be a 2-D array of integer cell kinds, got "
                         f"{arr.dtype} {arr.shape}")
    return tuple(tuple(int(v) for v in row) for row in arr)


def _check_sizes(c: FireConfig) -> None:
    if not _is_int(c.grid_size) or c.grid_size < 5:
        raise ValueError(f"grid_size must be an integer >= 5, got {c.grid_size!r}")
    if not _is_int(c.n_bulldozers) or c.n_bulldozers < 1:
        raise ValueError(f"n_bulldozers must be an integer >= 1, got {c.n_bulldozers!r}")
    if c.max_cycles is not None and (not _is_int(c.max_cycles) or c.max_cycles < 1):
        raise ValueError(f"max_cycles must be None or an integer >= 1, got {c.max_cycles!r}")
    if not _is_int(c.n_fires) or c.n_fires < 1:
        raise ValueError(f"n_fires must be an integer >= 1, got {c.n_fires!r}")


def _check_fire(c: FireConfig) -> None:
    for name in ("heat_potential", "heat_factor", "wind_speed", "ignition_threshold"):
        v = getattr(c, name)
        if not _is_number(v) or not math.isfinite(v) or v < 0:
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    if not _is_number(c.fuel) or not math.isfinite(c.fuel) or not c.fuel > 0:
        raise ValueError(f"fuel must be a finite number > 0, got {c.fuel!r}")
    if not _is_number(c.wind_direction) or not math.isfinite(c.wind_direction):
        raise ValueError(f"wind_direction must be a finite number of degrees, got {c.wind_direction!r}")
    t = c.ignition_temperature
    if t is not None and (not _is_number(t) or not t > c.ignition_threshold):
        raise ValueError(f"ignition_temperature must be None or a number above "
                         f"ignition_threshold ({c.ignition_threshold}), got {t!r}")
    for name in ("contained_reward", "death_reward", "burnout_reward", "step_reward",
                 "house_reward"):
        v = getattr(c, name)
        if not _is_number(v) or not math.isfinite(v):
            raise ValueError(f"{name} must be a finite number, got {v!r}")


def _check_choices(c: FireConfig) -> None:
    for name, allowed in (("reward_mode", REWARD_MODES), ("reward_sharing", REWARD_SHARINGS),
                          ("terrain", TERRAINS), ("ignition", IGNITIONS)):
        if getattr(c, name) not in allowed:
            raise ValueError(f"{name} must be one of {allowed}, got {getattr(c, name)!r}")
    for name in ("invert_dug_plane", "hide_after_offgrid_move", "diagonal_spread"):
        if not isinstance(getattr(c, name), bool):
            raise ValueError(f"{name} must be a bool, got {getattr(c, name)!r}")
    for name, allowed in (("observation_planes", EXTRA_PLANES), ("state_planes", STATE_PLANES)):
        planes = getattr(c, name)
        if not isinstance(planes, tuple) or any(p not in allowed for p in planes) \
                or len(set(planes)) != len(planes):
            raise ValueError(f"{name} must be distinct names from {allowed}, got {planes!r}")


def _check_view(c: FireConfig) -> None:
    if c.observation_view not in OBSERVATION_VIEWS:
        raise ValueError(f"observation_view must be one of {OBSERVATION_VIEWS}, "
                         f"got {c.observation_view!r}")
    r = c.view_radius
    if r is None:
        return
    if not _is_int(r) or r < 1:
        raise ValueError(f"view_radius must be None or an integer >= 1, got {r!r}")
    if c.observation_view != "egocentric":
        raise ValueError(f"view_radius={r} crops the egocentric view only; give "
                         f"observation_view='egocentric' or leave view_radius None")


def _check_rings(c: FireConfig) -> None:
    radii = tuple(c.start_radii)
    if not radii or not all(_is_int(r) for r in radii) or len(set(radii)) != len(radii):
        raise ValueError(f"start_radii must be distinct positive integers, got {c.start_radii!r}")
    max_radius = c.grid_size - 1 - c.grid_size // 2  # the centre is N//2
    if c.ignition == "random":
        max_radius = (c.grid_size - 1) // 2  # a fire at least max(radii) from the border
    for r in radii:
        if r < 1 or r > max_radius:
            raise ValueError(
                f"start_radii: radius {r} leaves the {c.grid_size}x{c.grid_size} grid "
                f"(allowed 1..{max_radius} with ignition={c.ignition!r})")
    n_start = sum(len(ring_cells(r)) for r in radii)
    if c.n_bulldozers > n_start * c.n_fires:
        raise ValueError(f"n_bulldozers={c.n_bulldozers} is larger than the {n_start} start "
                         f"cells on the rings of radii {radii} around each of {c.n_fires} fire(s)")
    margin = max(radii)
    if c.n_fires > (c.grid_size - 2 * margin) ** 2:
        raise ValueError(f"n_fires={c.n_fires}: more fires than cells at least {margin} from "
                         f"the border of the {c.grid_size}x{c.grid_size} grid")


def _check_map(c: FireConfig) -> None:
    if c.terrain_map is None:
        return
    arr = np.asarray(c.terrain_map)
    N = c.grid_size
    if arr.shape != (N, N):
        raise ValueError(f"terrain_map must be {N}x{N} (grid_size), got shape {arr.shape}")
    unknown = sorted(set(np.unique(arr).tolist()) - set(KINDS))
    if unknown:
        raise ValueError(f"terrain_map holds unknown cell kinds {unknown}; kinds are "
                         f"{dict(zip(KINDS, KIND_NAMES))}")
    if c.terrain != "uniform":
        raise ValueError(f"give terrain_map or a terrain generator, not both "
                         f"(terrain={c.terrain!r})")
    burnable = np.isin(arr, [k for k, v in KINDS.items() if v[1]])
    if c.ignition == "center" and not burnable[N // 2, N // 2]:
        raise ValueError(f"terrain_map: the fire's first cell (the centre, {(N // 2, N // 2)}) "
                         f"is {KIND_NAMES[arr[N // 2, N // 2]]}, which cannot burn")
    margin = max(c.start_radii)
    if c.ignition == "random" and not burnable[margin:N - margin, margin:N - margin].any():
        raise ValueError(f"terrain_map: no burnable cell at least {margin} from the border "
                         f"for a fire to start on")
    if int(burnable.sum()) < c.n_fires:
        raise ValueError(f"terrain_map holds {int(burnable.sum())} burnable cells, fewer than "
                         f"n_fires={c.n_fires}")


PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"invert_dug_plane": False, "hide_after_offgrid_move": False},
    "implementation": {"invert_dug_plane": True, "hide_after_offgrid_move": True},
}
"""The fields each named preset sets; every other field keeps its default."""

SCENARIOS: dict[str, dict[str, Any]] = {
    "paper": {},
    "windy": {"wind_speed": 0.8, "wind_direction": 90.0},
    "wildland": {"terrain": "wildland", "wind_speed": 0.5, "wind_direction": 45.0,
                 "ignition": "random", "observation_planes": ("non_burnable", "fuel")},
    "village": {"terrain": "village", "house_reward": -200.0, "wind_speed": 0.3,
                "wind_direction": 135.0, "observation_planes": ("non_burnable", "house")},
}
"""Named sets of fields for richer fires (``FireConfig.from_scenario``); ``paper`` is
``FireConfig()``."""


def preset(name: str, **changes: Any) -> FireConfig:
    """The named preset (``"paper"`` or ``"implementation"``) with ``changes`` applied."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {tuple(PRESETS)}")
    return FireConfig(**{**PRESETS[name], **changes})


PAPER = preset("paper")
"""The paper preset on 10 x 10, ``FireConfig()`` (``PAPER.replace(grid_size=14)`` for 14 x 14)."""
IMPLEMENTATION = preset("implementation")
"""The implementation preset on 10 x 10: the observation as the authors' code drew it."""
