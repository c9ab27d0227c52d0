"""The paper's experiment grid as data: its settings, the options they run under, and
the ``ffire train`` run config of each.

A *setting* is (grid size, demonstration episodes, algorithm); the paper's grid is
4 algorithms x {0, 100, 1000} demonstrations x {10, 14}, 10 seeds x 10,000 episodes
(:mod:`baselines.experiments.paper.published`). The *options* are a preset of the rules
(:data:`ffire_marl.config.PRESETS`, by default ``"implementation"``, whose code
produced the published tables) plus any ``KEY=VALUE`` changes of ``FireConfig`` or
``LearnerConfig`` fields; they are part of a grid's identity.
"""

from __future__ import annotations

from dataclasses import dataclass

from baselines.experiments.suite import suite_options
from baselines.learning.config import LearnerConfig
from baselines.runs.config import DemoSource, run_config
from ffire_marl.config import PRESETS, FireConfig

DEFAULT_PRESET = "implementation"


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
    """The grid's options (:func:`baselines.experiments.suite.suite_options`): the
    fields of ``preset`` (default ``"implementation"``), then the ``KEY=VALUE`` changes."""
    return suite_options(assignments, preset, suite="grid")


def preset_of(fire_options: dict) -> tuple[str, dict]:
    """(the preset, the remaining changes) that give ``fire_options``: the preset whose
    fields it sets, and every other field as a change."""
    for name, fields in PRESETS.items():
        if all(fire_options.get(k, getattr(FireConfig(), k)) == v for k, v in fields.items()):
            return name, {k: v for k, v in fire_options.items() if k not in fields}
    return DEFAULT_PRESET, dict(fire_options)


def grid_fire_config(fire_options: dict, grid_size: int) -> FireConfig:
    """The grid's ``FireConfig`` on ``grid_size`` x ``grid_size`` (learners and baseline)."""
    return FireConfig.from_dict(dict(fire_options, grid_size=grid_size))


def setting_config(setting: Setting, seeds: int, episodes: int, options: dict | None = None,
                   checkpoint_every: int = 500, workers: int = 1) -> dict:
    """The ``ffire train`` run config of one setting under ``options`` (by default
    :func:`grid_options`), its seeds split over ``workers`` processes."""
    options = grid_options() if options is None else options
    return run_config(grid_fire_config(options["fire"], setting.grid_size),
                      LearnerConfig.for_algo(setting.algo, **options["learner"]),
                      list(range(seeds)), episodes, DemoSource.generated(setting.demos),
                      checkpoint_every=checkpoint_every,
                      threads=1, workers=workers, command=None)
