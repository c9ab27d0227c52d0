"""A training run's ``config.json``, typed: :class:`RunConfig` and its demonstrations,
:class:`DemoSource`.

The file keeps the keys it always had (:meth:`RunConfig.to_dict` writes them in the same
order); :meth:`RunConfig.from_dict` reads a file of any earlier version, a key it lacks
taking the value that version ran with. Every command builds its run's config through
:func:`run_config`; the workers read it back through :meth:`RunConfig.from_dict`.
"""

from __future__ import annotations

from dataclasses import dataclass

from baselines.learning.config import LEARNER_PRESETS, LearnerConfig
from baselines.runs.folder import RUN_FORMAT, RunError
from ffire_marl.config import FireConfig

DEMO_SOURCES = ("none", "generated", "file")


@dataclass(frozen=True)
class DemoSource:
    """Where a run's demonstrations come from: ``"none"``; ``"generated"``, ``episodes``
    per run from each run's own seed by ``policy`` (a heuristic's name, None: the
    default for k, :func:`baselines.agents.demos.default_policy`); or ``"file"``, one
    ``ffire demos`` file (``file``, its ``sha256`` and size) for every run."""

    source: str = "none"
    episodes: int = 0
    policy: str | None = None
    file: str | None = None
    sha256: str | None = None
    transitions: int | None = None

    def __post_init__(self):
        if self.source not in DEMO_SOURCES:
            raise RunError(f"demonstrations: unknown source {self.source!r}; "
                           f"choose from {DEMO_SOURCES}")
        if self.source == "file" and (self.file is None or self.sha256 is None):
            raise RunError("demonstrations from a file need its path and sha256")

    @classmethod
    def generated(cls, episodes: int, policy: str | None = None) -> "DemoSource":
        """``episodes`` generated per run (none at 0)."""
        return cls("generated", int(episodes), policy) if episodes > 0 else cls()

    @classmethod
    def from_file(cls, path: str, episodes: int, transitions: int, sha256: str) -> "DemoSource":
        return cls("file", int(episodes), file=str(path), sha256=sha256,
                   transitions=int(transitions))

    def to_dict(self) -> dict:
        """The ``demos`` entry of ``config.json``, as it has always been written."""
        if self.source == "generated":
            out = dict(source="generated", episodes=self.episodes, seeding="per run")
            return dict(out, policy=self.policy) if self.policy is not None else out
        if self.source == "file":
            return dict(source="file", episodes=self.episodes, transitions=self.transitions,
                        file=self.file, sha256=self.sha256)
        return dict(source="none", episodes=0)

    @classmethod
    def from_dict(cls, d: dict | None) -> "DemoSource":
        """Read a ``demos`` entry (a config without one ran without demonstrations)."""
        if not d:
            return cls()
        source = d.get("source", "none")
        if source == "generated" and d.get("seeding", "per run") != "per run":
            raise RunError(f"demonstrations: unknown seeding {d['seeding']!r}")
        return cls(source, int(d.get("episodes", 0)), d.get("policy"), d.get("file"),
                   d.get("sha256"), d.get("transitions"))


@dataclass(frozen=True)
class RunConfig:
    """Everything needed to reproduce a run (:mod:`baselines.runs.folder`)."""

    fire: FireConfig
    learner: LearnerConfig
    seeds: tuple[int, ...]
    episodes: int
    demos: DemoSource = DemoSource()
    workers: int = 1
    checkpoint_every: int = 500
    threads: int = 1
    command: tuple[str, ...] | None = None
    version: str | None = None
    learner_preset: str = "paper"
    """The ``LEARNER_PRESETS`` name the learner was built from (``ffire train
    --learner-preset``); written only when not ``paper``, so a paper run's file is as it
    always was and one without the key reads as ``paper``."""
    max_env_steps: int | None = None
    """Each run's limit in env steps beside ``episodes`` (``ffire train --max-env-steps``,
    :mod:`baselines.learning.trainer`); written only when set."""

    def __post_init__(self):
        if self.learner_preset not in LEARNER_PRESETS:
            raise RunError(f"learner_preset: unknown preset {self.learner_preset!r}; choose "
                           f"from {tuple(LEARNER_PRESETS)}")
        if self.max_env_steps is not None and (not isinstance(self.max_env_steps, int)
                                               or self.max_env_steps < 1):
            raise RunError(f"max_env_steps must be a positive integer, got {self.max_env_steps!r}")

    @property
    def algo(self) -> str:
        return self.learner.algo

    def to_dict(self) -> dict:
        """The ``config.json`` content (its keys in their order of old; ``learner_preset``
        after ``learner``, when not ``paper``; ``max_env_steps`` after ``episodes``, when
        set)."""
        preset = {} if self.learner_preset == "paper" else {"learner_preset": self.learner_preset}
        limit = {} if self.max_env_steps is None else {"max_env_steps": int(self.max_env_steps)}
        return {
            "format": RUN_FORMAT,
            "version": self.version,
            "algo": self.algo,
            "fire_config": self.fire.to_dict(),
            "learner": self.learner.to_dict(),
            **preset,
            "seeds": [int(s) for s in self.seeds],
            "episodes": int(self.episodes),
            **limit,
            "demos": self.demos.to_dict(),
            "workers": int(self.workers),
            "checkpoint_every": int(self.checkpoint_every),
            "threads": int(self.threads),
            "command": list(self.command) if self.command is not None else None,
        }

    @classmethod
    def from_dict(cls, d: dict) -> "RunConfig":
        """Read a ``config.json`` content of any version (``RunError`` saying why not):
        one without ``workers``, ``threads`` or ``checkpoint_every`` ran with 1, 1, 500."""
        try:
            return cls(FireConfig.from_dict(d["fire_config"]), LearnerConfig.from_dict(d["learner"]),
                       tuple(int(s) for s in d["seeds"]), int(d["episodes"]),
                       DemoSource.from_dict(d.get("demos")), int(d.get("workers", 1)),
                       int(d.get("checkpoint_every", 500)), int(d.get("threads", 1)),
                       tuple(d["command"]) if d.get("command") is not None else None,
                       d.get("version"), d.get("learner_preset", "paper"),
                       None if d.get("max_env_steps") is None else int(d["max_env_steps"]))
        except (KeyError, TypeError, ValueError) as e:
            raise RunError(f"a run config that cannot be read: {e!r}") from None


def run_config(fire: FireConfig, learner: LearnerConfig, seeds: list[int], episodes: int,
               demos: DemoSource, checkpoint_every: int = 500, threads: int = 1,
               workers: int = 1, command: list[str] | None = None,
               learner_preset: str = "paper", max_env_steps: int | None = None) -> dict:
    """The ``config.json`` content of a new training run (this version's)."""
    from ffire_marl import __version__

    return RunConfig(fire, learner, tuple(seeds), int(episodes), demos,
                     min(workers, len(seeds)), checkpoint_every, threads,
                     tuple(command) if command is not None else None, __version__,
                     learner_preset, max_env_steps).to_dict()
