"""The skeleton of a resumable suite of jobs, shared by the paper's grid
(:func:`baselines.experiments.paper.grid.reproduce`) and the multi-bulldozer benchmark
(:func:`baselines.experiments.multi.benchmark.benchmark`): :func:`run_suite`.

A suite's folder ``OUT`` holds its spec file (the arguments it runs under and the wall
time of each invocation), ``OUT/results/<item>.json`` for each finished item (a paper
setting, a benchmark cell) and ``OUT/settings/<item>/`` (:data:`WORK_DIR`) for each
item's working files.
Started again with the same arguments, finished items are skipped and unfinished ones
continue; other arguments are refused before anything is written.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

from baselines.learning.config import LearnerConfig
from baselines.runs.folder import config_diff
from baselines.runs.jobs import WallClock, drive, make_backend
from ffire_marl.config import PRESETS, FireConfig

RESULTS = "results"  # OUT/results/<item>.json: the compact results, meant to be committed
# OUT/settings/<item>/: each item's working files (a training run, ...); the folder's
# name dates from when the paper's settings were the only items, kept so that suite
# folders written before still resume
WORK_DIR = "settings"
SUITE_FIELDS = ("grid_size", "n_bulldozers", "target_rule", "head")  # set by the suites themselves


def result_path(root: Path, name: str) -> Path:
    return Path(root) / RESULTS / f"{name}.json"


def results_folder(root: Path) -> Path:
    """Where the compact results of a suite folder are: ``root/results``, or ``root``
    itself when it is a results folder (a committed copy)."""
    root = Path(root)
    return root / RESULTS if (root / RESULTS).is_dir() else root


def json_files(folder: Path, pattern: str = "*.json", what: str = "a result file"):
    """``(path, content)`` of each JSON file of ``folder`` matching ``pattern``, by name;
    a file that does not parse is a ``ValueError`` naming it as not ``what``."""
    for path in sorted(Path(folder).glob(pattern)):
        try:
            yield path, json.loads(path.read_text())
        except ValueError as e:
            raise ValueError(f"{path}: not {what} ({e})") from None


def read_result(root: Path, name: str) -> dict:
    return json.loads(result_path(root, name).read_text())


def merge_spec(root: Path, saved: dict, spec: dict, keys: tuple, items_key: str,
               what: str) -> dict:
    """The spec of this invocation of a suite whose folder ``root`` holds ``saved``: the
    same ``keys`` are required (else ``ValueError``, naming the differences), and the
    items are those of both."""
    diff = config_diff({k: saved.get(k) for k in keys}, {k: spec[k] for k in keys})
    if diff:
        raise ValueError(f"{root} holds a {what} run with other arguments: " + "; ".join(diff)
                         + "; use another --out")
    return dict(saved, **{items_key: sorted(set(saved[items_key]) | set(spec[items_key]))})


def run_suite(root: Path, items: list, spec: dict, *, spec_file: str, merge, check_finished,
              job, job_args, backend: str, jobs: int, cpus: int, ray_address: str | None,
              progress: bool, before=None, unit: str = "job", units_per_item: int = 1,
              units_running=lambda item: 0) -> list[dict]:
    """Run every item of ``items`` not finished under ``root``; returns their results.

    In order: ``merge(saved spec, spec)`` when ``root`` holds a spec file (it refuses
    other arguments); ``check_finished()`` (it refuses result files of other arguments:
    a finished item is skipped, so it must be this suite's); only then is anything
    written: the spec file with this invocation's wall clock; ``before()``, work done in
    this process first; then ``job(*job_args(item))`` for every unfinished item, on the
    ``"local"`` backend (``jobs`` processes at once) or ``"ray"`` (``cpus`` per task),
    with a progress bar of ``units_per_item`` units per item (``units_running(item)``:
    those a running item has done). An invocation that stops early (Ctrl-C, SIGTERM,
    a job's error) stops the running jobs with it, each checkpointing where it was."""
    root = Path(root)
    path = root / spec_file
    if path.exists():
        spec = merge(json.loads(path.read_text()), spec)
    check_finished()
    root.mkdir(parents=True, exist_ok=True)
    clock = WallClock(path, spec)  # writes the spec file: every check has passed
    if before is not None:
        before()
    todo = [i for i in items if not result_path(root, i.name).exists()]
    runner = make_backend(backend, job, todo, job_args, jobs=jobs, cpus=cpus,
                          ray_address=ray_address)
    try:
        drive(runner, clock, progress, unit=unit, total=len(todo) * units_per_item,
              items=len(items), finished_before=len(items) - len(todo),
              units_done=lambda done, running: len(done) * units_per_item + sum(
                  units_running(i) for i in running))
    finally:
        runner.close()
        clock.record()
    return [read_result(root, i.name) for i in items]


def suite_options(assignments: list[str] | None, preset: str, suite: str) -> dict:
    """``{"fire": {...}, "learner": {...}}`` of every item of ``suite`` (its name, for the
    errors): the fields ``preset`` sets, then each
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
        if key in SUITE_FIELDS:
            raise ValueError(f"--set {key}: the {suite} sets {key} itself (see --grid-sizes)")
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


def copy_results(names, src_dir: Path, spec: Path | None, copy_dir: Path) -> None:
    """Copy the compact results ``<name>.json`` of ``src_dir`` and the run's ``spec``
    file (when there is one; it keeps the wall times once the run folder is gone) into
    ``copy_dir``, unless they are already there."""
    if copy_dir.resolve() == src_dir.resolve():
        return
    copy_dir.mkdir(parents=True, exist_ok=True)
    for name in names:
        shutil.copy2(src_dir / f"{name}.json", copy_dir / f"{name}.json")
    if spec is not None and spec.exists():
        shutil.copy2(spec, copy_dir / spec.name)
