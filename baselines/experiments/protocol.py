"""The paper's experiment grid as data: its settings, the options they run under, and
the ``ffire train`` run config of each.

A *setting* is (grid size, demonstration episodes, algorithm); the paper's grid is
4 algorithms x {0, 100, 1000} demonstrations x {10, 14}, 10 seeds x 10,000 episodes
(:mod:`baselines.experiments.paper`). The *options* are a preset of the rules
(:data:`ffire_marl.config.PRESETS`, by default ``"implementation"``, whose code
produced the published tables) plus any ``KEY=VALUE`` changes of ``FireConfig`` or
``LearnerConfig`` fields; they are part of a grid's identity.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

from baselines.learning.config import LearnerConfig
from baselines.runs.folder import run_config
from ffire_marl.config import PRESETS, FireConfig

DEFAULT_PRESET = "implementation"
GRID_FIELDS = ("grid_size", "n_bulldozers", "target_rule", "head")  # set by the grid itself


@dataclass(frozen=True)
class Setting:
    grid_size: int
    demos: int
    algo: str

    @property
    def name(self) -> str:
        return f"N{self.grid_size}_d{self.demos}_{self.algo}"


def grid(grid_sizes, demos, algos) -> list[Setting]:
    """Every setting, in the order the demonstration amounts are given, then grid size.

    The default order, 1000 then 100 then 0 demonstrations, runs the cheapest settings
    first: learners without demonstrations wander until the fire burns out, and their
    episodes are long.
    """
    return [Setting(n, d, a) for d in demos for n in grid_sizes for a in algos]


def grid_options(assignments: list[str] | None = None, preset: str = DEFAULT_PRESET) -> dict:
    """``{"fire": {...}, "learner": {...}}``: the fields ``preset`` sets, then each
    ``KEY=VALUE`` of ``assignments`` (VALUE read as JSON when it parses, e.g. ``false``,
    ``0.01``; as a string otherwise). Unknown keys and bad values raise ``ValueError``."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose from {tuple(PRESETS)}")
    fire_fields = {f.name for f in dataclasses.fields(FireConfig)}
    learner_fields = {f.name for f in dataclasses.fields(LearnerConfig)}
    fire, learner = dict(PRESETS[preset]), {}
    for item in assignments or []:
        key, sep, raw = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not key:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        if key in GRID_FIELDS:
            raise ValueError(f"--set {key}: the grid sets {key} itself (see --grid-sizes, --algos)")
        try:
            value = json.loads(raw)
        except ValueError:
            value = raw
        if key in fire_fields:
            fire[key] = value
        elif key in learner_fields:
            learner[key] = value
        else:
            raise ValueError(f"--set {key}: not a FireConfig or LearnerConfig field")
    try:  # validate now: the error names the field
        FireConfig.from_dict(fire)
        LearnerConfig.from_dict(learner)
    except (TypeError, ValueError) as e:
        raise ValueError(f"--set: {e}") from None
    return {"fire": fire, "learner": learner}


def preset_of(fire_options: dict) -> tuple[str, dict]:
    """(the preset, the remaining changes) that give ``fire_options``: the preset whose
    fields it sets, and every other field as a change."""
    for name, fields in PRESETS.items():
        if all(fire_options.get(k, getattr(FireConfig(), k)) == v for k, v in fields.items()):
            return name, {k: v for k, v in fire_options.items() if k not in fields}
    return DEFAULT_PRESET, dict(fire_options)


def fire_config(fire_options: dict, grid_size: int) -> FireConfig:
    """The grid's ``FireConfig`` on ``grid_size`` x ``grid_size`` (learners and baseline)."""
    return FireConfig.from_dict(dict(fire_options, grid_size=grid_size))


def setting_config(setting: Setting, seeds: int, episodes: int, options: dict | None = None,
                   checkpoint_every: int = 500, workers: int = 1) -> dict:
    """The ``ffire train`` run config of one setting under ``options`` (by default
    :func:`grid_options`), its seeds split over ``workers`` processes."""
    options = grid_options() if options is None else options
    demos = (dict(source="generated", episodes=setting.demos, seeding="per run")
             if setting.demos > 0 else dict(source="none", episodes=0))
    return run_config(fire_config(options["fire"], setting.grid_size),
                      LearnerConfig.for_algo(setting.algo, **options["learner"]),
                      list(range(seeds)), episodes, demos, checkpoint_every=checkpoint_every,
                      threads=1, workers=workers, command=None)
