"""Every rule parameter of the simulator in one frozen dataclass, and the two presets.

``FireConfig()`` is the **paper** preset: the simulator with the numbers of the
authors' implementation and the observation as the paper describes it (plane 2:
1 = dug). The **implementation** preset draws the observation as the authors' code did,
which is what produced the paper's tables: plane 2 as 1 = *not* dug, and a bulldozer
that tried to leave the grid missing from it until its next move. Both score a step
with the implementation's one reward by priority; the paper's text's summed rewards
are ``reward_mode="sum"``. ``docs/environment.md`` lists every rule and every
point where the text and the implementation differ.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

RewardMode = Literal["priority", "sum"]
RewardSharing = Literal["team", "individual"]

REWARD_MODES = ("priority", "sum")
REWARD_SHARINGS = ("team", "individual")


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


@dataclass(frozen=True)
class FireConfig:
    """The simulator's rules. Frozen: build a new one with :meth:`replace`."""

    grid_size: int = 10
    """N: the grid is N x N cells (the paper uses 10 and 14; any N >= 5 works)."""
    n_bulldozers: int = 1
    """k: number of bulldozers (1 is the paper's setup)."""
    heat_potential: float = 0.3
    """Heat a burning cell gives off."""
    heat_factor: float = 0.54
    """Multiplies the heat ("wind speed"); 0.54 x 0.3 = 0.162 per neighbour per step."""
    ignition_threshold: float = 3.0
    """A cell ignites when its temperature is strictly greater than this."""
    ignition_temperature: float | None = None
    """Temperature of the cell the fire starts in; None = ignition_threshold + 1 (the
    implementation). A burning cell's temperature is never read again."""
    fuel: float = 20.0
    """Fuel of every cell; a burning cell loses 1 per step and burns out at <= 0."""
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
    """True: a bulldozer that tried to move off the grid is missing from every observation
    until its next move onto the grid, as the authors' code drew it (a bug there);
    False: always observed."""
    contained_reward: float = 1000.0
    """Paid the first time the fire is found contained (once per episode)."""
    death_reward: float = -1000.0
    """Paid when a bulldozer dies (enters a burning cell)."""
    burnout_reward: float = 1000.0
    """Multiplied by the undamaged fraction p when the fire has burnt out."""
    step_reward: float = -1.0
    """Paid on every other step."""

    def __post_init__(self) -> None:
        self.validate()

    # -- derived ---------------------------------------------------------------------
    @property
    def fire_origin(self) -> tuple[int, int]:
        """(x, y) = (column, row) of the cell the fire starts in."""
        m = self.grid_size // 2
        return (m, m)

    @property
    def start_temperature(self) -> float:
        """Temperature the fire's first cell starts at (see ``ignition_temperature``)."""
        if self.ignition_temperature is None:
            return float(self.ignition_threshold) + 1.0
        return float(self.ignition_temperature)

    @property
    def heat_per_step(self) -> float:
        """Heat one burning cell adds to each burnable orthogonal neighbour per step."""
        return self.heat_potential * self.heat_factor

    @property
    def n_planes(self) -> int:
        """Observation planes: self, burning, dug (+ other bulldozers when k > 1)."""
        return 3 if self.n_bulldozers == 1 else 4

    @property
    def start_cells(self) -> list[tuple[int, int]]:
        """Every (x, y) a bulldozer may start on, over all start radii."""
        mx, my = self.fire_origin
        return [(mx + dx, my + dy) for r in self.start_radii for dx, dy in ring_cells(r)]

    def replace(self, **changes: Any) -> "FireConfig":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["start_radii"] = list(self.start_radii)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "FireConfig":
        """The config of ``to_dict`` output; a missing field takes its default, so a dict
        written before a field existed still reads as the rules it ran under."""
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown FireConfig field(s): {sorted(unknown)}")
        d = dict(d)
        if "start_radii" in d:
            d["start_radii"] = tuple(d["start_radii"])
        return cls(**d)

    # -- validation ------------------------------------------------------------------
    def validate(self) -> None:
        """Raise ValueError naming the first impossible field."""

        def is_int(v: Any) -> bool:
            return isinstance(v, int) and not isinstance(v, bool)

        if not is_int(self.grid_size) or self.grid_size < 5:
            raise ValueError(f"grid_size must be an integer >= 5, got {self.grid_size!r}")
        if not is_int(self.n_bulldozers) or self.n_bulldozers < 1:
            raise ValueError(f"n_bulldozers must be an integer >= 1, got {self.n_bulldozers!r}")
        for name in ("heat_potential", "heat_factor"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not v >= 0:
                raise ValueError(f"{name} must be a number >= 0, got {v!r}")
        if not isinstance(self.ignition_threshold, (int, float)) or not self.ignition_threshold >= 0:
            raise ValueError(f"ignition_threshold must be a number >= 0, got {self.ignition_threshold!r}")
        t = self.ignition_temperature
        if t is not None and (not isinstance(t, (int, float)) or isinstance(t, bool)
                              or not t > self.ignition_threshold):
            raise ValueError(f"ignition_temperature must be None or a number above "
                             f"ignition_threshold ({self.ignition_threshold}), got {t!r}")
        if not isinstance(self.fuel, (int, float)) or not self.fuel > 0:
            raise ValueError(f"fuel must be a number > 0, got {self.fuel!r}")
        radii = tuple(self.start_radii)
        if not radii or not all(is_int(r) for r in radii) or len(set(radii)) != len(radii):
            raise ValueError(f"start_radii must be distinct positive integers, got {self.start_radii!r}")
        max_radius = self.grid_size - 1 - self.grid_size // 2  # the fire sits at N//2
        for r in radii:
            if r < 1 or r > max_radius:
                raise ValueError(
                    f"start_radii: radius {r} leaves the {self.grid_size}x{self.grid_size} grid "
                    f"(allowed 1..{max_radius})"
                )
        n_start = sum(len(ring_cells(r)) for r in radii)
        if self.n_bulldozers > n_start:
            raise ValueError(
                f"n_bulldozers={self.n_bulldozers} is larger than the {n_start} start cells "
                f"on the rings of radii {radii}"
            )
        if self.max_cycles is not None and (not is_int(self.max_cycles) or self.max_cycles < 1):
            raise ValueError(f"max_cycles must be None or an integer >= 1, got {self.max_cycles!r}")
        if self.reward_mode not in REWARD_MODES:
            raise ValueError(f"reward_mode must be one of {REWARD_MODES}, got {self.reward_mode!r}")
        if self.reward_sharing not in REWARD_SHARINGS:
            raise ValueError(f"reward_sharing must be one of {REWARD_SHARINGS}, got {self.reward_sharing!r}")
        for name in ("invert_dug_plane", "hide_after_offgrid_move"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")


PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"invert_dug_plane": False, "hide_after_offgrid_move": False},
    "implementation": {"invert_dug_plane": True, "hide_after_offgrid_move": True},
}
"""The fields each named preset sets; every other field keeps its default."""


def preset(name: str, **changes: Any) -> FireConfig:
    """The named preset (``"paper"`` or ``"implementation"``) with ``changes`` applied."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {tuple(PRESETS)}")
    return FireConfig(**{**PRESETS[name], **changes})


PAPER = preset("paper")
"""The paper preset on 10 x 10, ``FireConfig()`` (``PAPER.replace(grid_size=14)`` for 14 x 14)."""
IMPLEMENTATION = preset("implementation")
"""The implementation preset on 10 x 10: the observation as the authors' code drew it."""
