"""The multi-bulldozer benchmark as data: its scenarios, learners, cells and protocol.

A *cell* is (scenario, grid size N, bulldozers k, learner). A benchmark edition
(``docs/multi_bulldozer.md``; the first in ``docs/results/multi_v1/``) is every cell of
:func:`cells` for its learners (:data:`EDITIONS`): the two scenarios x k in {1, 2, 4} x
N in {14, 20} (32 for the heuristics and the egocentric CNN) x the learners, each on the
N and k it is defined on (:data:`LEARNERS`), less the cells the edition's budget cut,
under the edition's protocol. Each cell runs ``seeds`` seeds.

The rules of a cell (:func:`cell_fire_config`): the scenario's fields on N x N with k
bulldozers, ``max_cycles = 2 N^2`` (a step limit that no heuristic episode reached: the
clockwise agent's longest burn-outs are 1.5 N^2 on 14 x 14; a wandering learner's
episode still ends, and BenchMARL needs a limit), and for the learners the
binary planes only (the replay bit-packs observations) plus, for the first edition's
learners at k > 1, the agent-id planes, so that a shared network can tell the bulldozers
apart (``Learner.agent_id_planes``; the second edition's learners go without them).

The protocol (:class:`Protocol`): a value learner trains ``episodes`` episodes per seed
after ``demos`` team demonstrations (with ``value_budget="frames"``: ``frames`` env steps,
as every other learner); a library learner (BenchMARL, SB3) collects ``frames`` env
steps per seed. Every cell's return is the mean of the last ``last_fraction`` of each
seed's training episodes (a heuristic's: of its ``eval_episodes`` episodes), and the final policy
of every seed plays ``eval_episodes`` greedy episodes for the outcome columns
(containment, steps to containment, deaths, forest saved).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

from baselines.learning.config import LearnerConfig, learner_preset
from ffire_marl.config import FireConfig

BENCHMARK_SCENARIOS: dict[str, dict] = {
    # wind drives the fire, it spreads diagonally and ignites anywhere: k matters
    "wildland-wind": {"scenario": "wildland", "wind_speed": 3.0, "diagonal_spread": True,
                      "heat_factor": 1.0, "observation_planes": ("non_burnable",)},
    # the paper's fire: centred, no wind; one bulldozer already rings it in time
    "paper": {},
}
"""Each benchmark scenario as ``FireConfig`` fields (``scenario`` names a
:data:`ffire_marl.config.SCENARIOS` entry the rest override)."""


@dataclass(frozen=True)
class Learner:
    name: str          # short name in cell names and on the command line
    label: str         # as the report prints it
    kind: str          # "heuristic" | "value" | "benchmarl" | "sb3"
    options: tuple = ()  # (key, value) pairs: the LearnerConfig changes, the heuristic, ...
    fire: tuple = ()   # (key, value) pairs: the FireConfig changes the learner needs (its view)
    grid_sizes: tuple = (14, 20)  # the N it is defined on
    bulldozers: tuple = (1, 2, 4)  # the k it is defined on
    agent_id_planes: bool = True  # at k > 1 it sees the agent-id planes (the first edition's rule)

    def runs_on(self, scenario: str, grid_size: int, n_bulldozers: int) -> bool:
        return grid_size in self.grid_sizes and n_bulldozers in self.bulldozers

    def option(self, key: str, default=None):
        return dict(self.options).get(key, default)


# The first edition's learners, on the N and k its budget left them (docs/baselines.md,
# "The multi-bulldozer benchmark"): the CNN trains about 10x slower than the MLP on CPU,
# so it runs at k = 2 on 14 x 14 only; BenchMARL's learners collect about 200 frames/s, so
# they run on 14 x 14 only; the measured cells left room on 20 x 20 for one value
# learner, the shared Dueling-SARSA (and not on the paper's fire at k = 4: the edition's
# cut). The heuristics also run on 32 x 32, the reference for larger grids.
_FIRST = (
    Learner("team", "team heuristic", "heuristic", (("policy", "team"),), grid_sizes=(14, 20, 32)),
    Learner("clockwise", "k clockwise agents", "heuristic", (("policy", "clockwise"),),
            grid_sizes=(14, 20, 32)),
    Learner("ds", "shared Dueling-SARSA", "value", (("algo", "dueling-sarsa"),)),
    Learner("dq", "shared Dueling Q", "value", (("algo", "dueling-q"),), grid_sizes=(14,)),
    Learner("vdn-ds", "VDN Dueling-SARSA", "value", (("algo", "dueling-sarsa"), ("mixer", "vdn")),
            grid_sizes=(14,), bulldozers=(2, 4)),
    Learner("cnn-ds", "CNN Dueling-SARSA", "value", (("algo", "dueling-sarsa"), ("net", "cnn")),
            grid_sizes=(14,), bulldozers=(2,)),
    Learner("mappo", "MAPPO (BenchMARL)", "benchmarl", (("algorithm", "mappo"),), grid_sizes=(14,)),
    Learner("qmix", "QMIX (BenchMARL)", "benchmarl", (("algorithm", "qmix"),), grid_sizes=(14,)),
)

# issue 31's study (docs/baselines.md, "The modern preset"): masked, today's DQN practice,
# team demonstrations kept with DQfD's margin loss; the CNN on a 13 x 13 egocentric window,
# so one set of weights runs on any N
_MODERN = (("algo", "dueling-q"), ("preset", "modern"), ("demo_margin_weight", 1.0))
_CNN = (("net", "cnn-flat"), ("hidden", 256))
_EGOCENTRIC = (("observation_view", "egocentric"), ("view_radius", 6))
_VDN = (("mixer", "vdn"), ("target_mode", "full"))  # VDN's loss is on the taken actions already
# the second edition's CPU resize of the modern preset, as BenchMARL's CPU config resizes
# its learners: one update of 64 per 16 env steps (4 replayed samples per env step, twice
# the shipped CPU QMIX's 2; the preset's 0.25 would cost 3x the edition's budget)
_CPU = (("replay_ratio", 0.0625),)
_STUDY = (
    Learner("mdq", "modern Dueling Q (MLP)", "value", _MODERN, grid_sizes=(14,)),
    Learner("mdq-cnn", "modern Dueling Q (egocentric CNN)", "value", _MODERN + _CNN,
            fire=_EGOCENTRIC, grid_sizes=(14,)),
)

# The second edition (docs/baselines.md, "The second edition"): every learner on the same
# env steps, none sees the agent-id planes (they cost the paper's fire at k = 2 and 4 and
# did not help on wind, issue 31's ablations), the study's learners independent and with
# VDN (VDN at k = 1 is the independent learner), the library learners as their libraries
# ship them: BenchMARL on the batched env with the shipped CPU config, SB3's MaskablePPO
# with its defaults.
_SECOND = (
    Learner("modern-mlp", "masked Dueling Q (MLP)", "value", _MODERN + _CPU,
            agent_id_planes=False),
    Learner("modern-mlp-vdn", "VDN masked Dueling Q (MLP)", "value", _MODERN + _CPU + _VDN,
            bulldozers=(2, 4), agent_id_planes=False),
    Learner("modern-cnn", "masked Dueling Q (egocentric CNN)", "value", _MODERN + _CPU + _CNN,
            fire=_EGOCENTRIC, grid_sizes=(14, 20, 32), agent_id_planes=False),
    Learner("modern-cnn-vdn", "VDN masked Dueling Q (egocentric CNN)", "value",
            _MODERN + _CPU + _CNN + _VDN, fire=_EGOCENTRIC, grid_sizes=(14, 20, 32),
            bulldozers=(2, 4), agent_id_planes=False),
    Learner("mappo-cpu", "MAPPO (BenchMARL, CPU config)", "benchmarl",
            (("algorithm", "mappo"), ("route", "batched")), agent_id_planes=False),
    Learner("ippo-cpu", "IPPO (BenchMARL, CPU config)", "benchmarl",
            (("algorithm", "ippo"), ("route", "batched")), agent_id_planes=False),
    Learner("qmix-cpu", "QMIX (BenchMARL, CPU config)", "benchmarl",
            (("algorithm", "qmix"), ("route", "batched")), agent_id_planes=False),
    # the off-the-shelf single-agent library, one policy shared by the bulldozers
    # (baselines/experiments/multi/sb3_cell.py)
    Learner("sb3-ppo", "MaskablePPO (SB3, shared)", "sb3", agent_id_planes=False),
)
LEARNERS: dict[str, Learner] = {ln.name: ln for ln in _FIRST + _STUDY + _SECOND}

GRID_SIZES = (14, 20, 32)
BULLDOZERS = (1, 2, 4)


@dataclass(frozen=True)
class Cell:
    scenario: str
    grid_size: int
    n_bulldozers: int
    learner: str

    @property
    def name(self) -> str:
        return f"{self.scenario}_N{self.grid_size}_k{self.n_bulldozers}_{self.learner}"

    @classmethod
    def from_name(cls, name: str) -> "Cell":
        scenario, n, k, learner = name.rsplit("_", 3)
        return cls(scenario, int(n[1:]), int(k[1:]), learner)


VALUE_BUDGETS = ("episodes", "frames")


@dataclass(frozen=True)
class Protocol:
    """How long each kind of learner trains and how its cells are measured."""

    seeds: int = 5                 # seeds per cell
    episodes: int = 1000           # value learners: training episodes per seed
    demos: int = 1000              # value learners: team demonstration episodes per seed
    frames: int = 50_000           # BenchMARL and SB3 learners: env steps collected per seed
    eval_episodes: int = 200       # greedy episodes per seed (heuristics: their episodes)
    last_fraction: float = 0.2     # the share of training episodes the return averages
    value_budget: str = "episodes"  # value learners' budget: "episodes" or "frames" (env steps)

    def __post_init__(self):
        for f in ("seeds", "episodes", "frames", "eval_episodes"):
            if not isinstance(getattr(self, f), int) or getattr(self, f) < 1:
                raise ValueError(f"protocol {f} must be a positive integer, got {getattr(self, f)!r}")
        if not isinstance(self.demos, int) or self.demos < 0:
            raise ValueError(f"protocol demos must be an integer >= 0, got {self.demos!r}")
        if not 0 < self.last_fraction <= 1:
            raise ValueError(f"protocol last_fraction must be in (0, 1], got {self.last_fraction!r}")
        if self.value_budget not in VALUE_BUDGETS:
            raise ValueError(f"protocol value_budget must be one of {VALUE_BUDGETS}, "
                             f"got {self.value_budget!r}")

    def to_dict(self) -> dict:
        """The fields; ``value_budget`` only when not ``episodes``, so that the results of
        a benchmark run before it existed keep their identity."""
        out = dataclasses.asdict(self)
        if self.value_budget == "episodes":
            del out["value_budget"]
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "Protocol":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown protocol field(s) {sorted(unknown)}")
        return cls(**d)


@dataclass(frozen=True)
class Edition:
    """A benchmark edition: its learners (rows), its protocol, and the cells of its
    learners' N and k that its budget cut."""

    number: int
    learners: tuple
    protocol: Protocol
    cut: tuple = ()  # (learner, scenario, N, k)

    def runs(self, learner: str, scenario: str, grid_size: int, n_bulldozers: int) -> bool:
        return (learner, scenario, grid_size, n_bulldozers) not in self.cut


def _all_but(keep: dict[str, set]) -> tuple:
    """The cuts that leave each learner of ``keep`` only its (scenario, N, k) there."""
    return tuple((name, s, n, k) for name, kept in keep.items()
                 for s in BENCHMARK_SCENARIOS for n in LEARNERS[name].grid_sizes
                 for k in LEARNERS[name].bulldozers if (s, n, k) not in kept)


_WIND, _PAPER = "wildland-wind", "paper"
_WIND_14 = {(_WIND, 14, k) for k in BULLDOZERS}
EDITION_FRAMES = 500_000
EDITIONS: dict[int, Edition] = {
    1: Edition(1, ("team", "clockwise", "ds", "dq", "vdn-ds", "cnn-ds", "mappo", "qmix"),
               Protocol(), cut=(("ds", _PAPER, 20, 4),)),
    # the plan and its projection: docs/benchmark_notes.md, "The second edition's budget"
    2: Edition(2, ("team", "clockwise", "ds", "modern-mlp", "modern-mlp-vdn", "modern-cnn",
                   "modern-cnn-vdn", "mappo-cpu", "ippo-cpu", "qmix-cpu", "sb3-ppo"),
               Protocol(frames=EDITION_FRAMES, value_budget="frames"), cut=_all_but({
                   "ds": _WIND_14,
                   "modern-mlp": _WIND_14 | {(_PAPER, 14, k) for k in BULLDOZERS},
                   "modern-mlp-vdn": {(_WIND, 14, 2), (_WIND, 14, 4)},
                   "modern-cnn": _WIND_14 | {(_PAPER, 14, 2), (_WIND, 20, 2), (_WIND, 32, 2)},
                   "modern-cnn-vdn": {(_WIND, 14, 4)},
                   "mappo-cpu": _WIND_14, "ippo-cpu": _WIND_14, "qmix-cpu": _WIND_14,
                   "sb3-ppo": {(_WIND, 14, 4)}})),
}
"""The editions. The first: value learners 1000 episodes, library learners 50,000 frames
(docs/results/multi_v1/). The second: every learner ``EDITION_FRAMES`` env steps per seed
(10x the first's library budget), its cuts those of 24 process-hours."""
EDITION = 2  # the edition `ffire benchmark` runs by default


def edition(number: int = EDITION) -> Edition:
    if number not in EDITIONS:
        raise ValueError(f"unknown benchmark edition {number!r}; choose from {tuple(EDITIONS)}")
    return EDITIONS[number]


def cells(scenarios=tuple(BENCHMARK_SCENARIOS), grid_sizes=GRID_SIZES,
          bulldozers=BULLDOZERS, learners=None, edition_number: int = EDITION) -> list[Cell]:
    """The cells of an edition (each learner on its own N and k, :data:`LEARNERS`, less
    the edition's cuts; ``learners``: its learners by default, any others on all their
    N and k) in the order they run: the heuristics first (seconds), then the learners,
    small N and k before large."""
    ed = edition(edition_number)
    learners = ed.learners if learners is None else learners
    for name in learners:
        if name not in LEARNERS:
            raise ValueError(f"unknown learner {name!r}; choose from {tuple(LEARNERS)}")
    for s in scenarios:
        if s not in BENCHMARK_SCENARIOS:
            raise ValueError(f"unknown scenario {s!r}; "
                             f"choose from {tuple(BENCHMARK_SCENARIOS)}")
    heuristic = [n for n in learners if LEARNERS[n].kind == "heuristic"]
    learned = [n for n in learners if LEARNERS[n].kind != "heuristic"]
    return [Cell(s, n, k, name)
            for group in (heuristic, learned) for n in sorted(grid_sizes) for k in sorted(bulldozers)
            for s in scenarios for name in group
            if LEARNERS[name].runs_on(s, n, k) and ed.runs(name, s, n, k)]


def cell_fire_config(cell: Cell, changes: dict | None = None) -> FireConfig:
    """The rules of a cell (module docstring), with ``changes`` (``--set``) applied."""
    fields = dict(BENCHMARK_SCENARIOS[cell.scenario])
    scenario = fields.pop("scenario", "paper")
    learner = LEARNERS[cell.learner]
    if learner.kind != "heuristic" and learner.agent_id_planes and cell.n_bulldozers > 1:
        fields["observation_planes"] = tuple(fields.get("observation_planes", ())) + ("agent_id",)
    fields.update(grid_size=cell.grid_size, n_bulldozers=cell.n_bulldozers,
                  max_cycles=2 * cell.grid_size ** 2, **dict(learner.fire))
    fields.update(changes or {})
    return FireConfig.from_scenario(scenario, **fields)


def learner_config(cell: Cell, changes: dict | None = None) -> LearnerConfig:
    """A value learner's config: its algorithm under its learner preset (the paper's by
    default) with the learner's changes, then ``changes``."""
    learner = LEARNERS[cell.learner]
    if learner.kind != "value":
        raise ValueError(f"{cell.learner} is not a value learner")
    fields = {k: v for k, v in learner.options if k not in ("algo", "preset")}
    return learner_preset(learner.option("preset", "paper"), learner.option("algo"),
                          **{**fields, **(changes or {})})


def cell_identity(cell: Cell, protocol: Protocol, options: dict) -> dict:
    """What determines a cell's results: its rules, its learner and the protocol
    (``options``: ``{"fire": {...}, "learner": {...}}``, the ``--set`` changes)."""
    learner = LEARNERS[cell.learner]
    out = dict(cell=dataclasses.asdict(cell), fire_config=cell_fire_config(cell, options["fire"]).to_dict(),
               learner=dict(learner.options), protocol=protocol.to_dict())
    if learner.kind == "value":
        out["learner"] = learner_config(cell, options["learner"]).to_dict()
    return json.loads(json.dumps(out))  # tuples as lists, as a stored result reads back
