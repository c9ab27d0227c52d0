"""Run the multi-bulldozer benchmark, resumable: :func:`benchmark`.

The multi-bulldozer suite on the skeleton of :func:`baselines.experiments.suite.run_suite`.
Each cell (:mod:`baselines.experiments.multi.cells`) runs in its own process and writes
``OUT/results/<cell>.json``; its working files (a value learner's ``ffire train`` folder,
a library learner's (BenchMARL, SB3) finished seeds, the GIF of its best seed) go to
``OUT/settings/<cell>/``. Started again with the same arguments, finished cells are
skipped and an unfinished one continues: a value learner from its last checkpoint
(with the results of an uninterrupted run), a library learner from its last finished
seed. Other arguments for a benchmark that exists are refused. The processes are the
same backends as ``ffire reproduce``'s (:mod:`baselines.runs.jobs`).

What a cell measures is in :mod:`baselines.experiments.multi.cells`; the compact result of a
cell holds, per seed, the training fields of
:func:`~baselines.experiments.multi.results.training_summary` and the greedy fields of
:func:`~baselines.experiments.multi.results.greedy_summary`, and its cost (``wall_s``:
the cell's process over all invocations; every process runs one torch thread).
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import numpy as np

from baselines.agents.heuristics import make_heuristic
from baselines.agents.rollout import run_episodes
from baselines.experiments.evaluate import TrainedRuns, record_gif
from baselines.experiments.multi.cells import (EDITION, LEARNERS, Cell, Protocol,
                                               cell_fire_config, cell_identity, edition,
                                               learner_config)
from baselines.experiments.multi.results import (CellRun, SeedResult, greedy_summary,
                                                 training_summary)
from baselines.experiments.suite import WORK_DIR, merge_spec, result_path, run_suite
from baselines.experiments.summaries import read_episodes
from baselines.learning.trainer import Stream, stream_seed
from baselines.runs.checkpoint import write_json_atomic
from baselines.runs.config import DemoSource, run_config
from baselines.runs.folder import config_diff
from baselines.runs.workers import train_or_resume

BENCHMARK_FILE = "benchmark.json"
BENCHMARK_FORMAT = "ffire-benchmark"
BENCHMARK_KEYS = ("edition", "protocol", "options", "workers")  # the benchmark file's arguments
RESULT_KIND = "multi-cell"
GIF = "best.gif"


def eval_seed(seed: int) -> int:
    """The env seed of seed ``seed``'s greedy episodes: the same for every learner of a
    cell, so that they play the same fires."""
    return stream_seed(seed, Stream.EVAL)


GIF_SEED = 0  # the GIF plays the first greedy episode of seed 0 (eval_seed(0))


# --------------------------------------------------------------------------------------
# one cell
# --------------------------------------------------------------------------------------
def run_cell(root: str, cell: Cell, protocol: dict, options: dict, workers: int = 1) -> dict:
    """Run one cell (continuing it if it was started) and write its compact result."""
    import torch

    torch.set_num_threads(1)
    root, protocol = Path(root), Protocol.from_dict(protocol)
    path = result_path(root, cell.name)
    if path.exists():
        return json.loads(path.read_text())
    cell_dir = root / WORK_DIR / cell.name
    cell_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    kind = LEARNERS[cell.learner].kind
    run = {"heuristic": _heuristic_cell, "value": _value_cell, "benchmarl": _benchmarl_cell,
           "sb3": _sb3_cell}[kind]
    done = run(cell, protocol, options, cell_dir, workers)
    result = dict(kind=RESULT_KIND, name=cell.name, scenario=cell.scenario,
                  grid_size=cell.grid_size, n_bulldozers=cell.n_bulldozers,
                  learner=cell.learner, learner_kind=kind, seeds=list(range(protocol.seeds)),
                  identity=cell_identity(cell, protocol, options),
                  wall_s=round(done.earlier_s + time.perf_counter() - t0, 1), **done.rows())
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, result)
    return result


def _heuristic_cell(cell, protocol, options, cell_dir, workers):
    fire = cell_fire_config(cell, options["fire"])
    done, policies = CellRun(), []
    for s in range(protocol.seeds):
        policy = make_heuristic(LEARNERS[cell.learner].option("policy"), fire, eval_seed(s))
        log = run_episodes(policy, fire, protocol.eval_episodes, seed=eval_seed(s))
        done.seeds.append(SeedResult(training_summary(log.returns, log.lengths, 1.0),
                                     greedy_summary(log)))
        policies.append(policy)
    record_gif(policies[done.best_seed()], fire, cell_dir / GIF, seed=eval_seed(GIF_SEED))
    return done


def _value_cell(cell, protocol, options, cell_dir, workers):
    fire = cell_fire_config(cell, options["fire"])
    demos = DemoSource.generated(protocol.demos, policy="team")
    episodes, budget = value_budget(cell, protocol)
    cfg = run_config(fire, learner_config(cell, options["learner"]), list(range(protocol.seeds)),
                     episodes, demos, threads=1, workers=workers, command=None, **budget)
    stats = train_or_resume(cell_dir, cfg)
    d = read_episodes(cell_dir)
    runs = TrainedRuns(cell_dir)
    # the training's time in earlier invocations (a resumed cell)
    done = CellRun(earlier_s=max(0.0, float(stats["elapsed_s"]) - float(stats["wall_s"])))
    for r, s in enumerate(runs.seeds):
        rows = d.of_seed(s)
        log = run_episodes(runs.policy(r), fire, protocol.eval_episodes, seed=eval_seed(s))
        done.seeds.append(SeedResult(
            training_summary(rows.returns, rows.length, protocol.last_fraction),
            greedy_summary(log)))
    record_gif(runs.policy(done.best_seed()), fire, cell_dir / GIF, seed=eval_seed(GIF_SEED))
    return done


def value_budget(cell: Cell, protocol: Protocol) -> tuple[int, dict]:
    """A value learner's (episodes, run options) under ``protocol``: its episodes with a
    checkpoint every tenth of them, or ``frames`` env steps (the episode count then never
    binds: an episode takes a step at least) with a checkpoint about every tenth of them
    if the episodes take N^2 steps, half the step limit."""
    if protocol.value_budget == "episodes":
        return protocol.episodes, dict(checkpoint_every=max(50, protocol.episodes // 10))
    every = max(50, protocol.frames // (10 * cell.grid_size ** 2))
    return protocol.frames, dict(checkpoint_every=every, max_env_steps=protocol.frames)


def _benchmarl_cell(cell, protocol, options, cell_dir, workers):
    from baselines.experiments.multi.benchmarl_cell import train_seed

    learner = LEARNERS[cell.learner]
    algorithm, route = learner.option("algorithm"), learner.option("route", "pettingzoo")
    return _library_cell(cell, protocol, options, cell_dir, lambda fire, seed, frames, work:
                         train_seed(fire, algorithm, seed, frames, work, route))


def _sb3_cell(cell, protocol, options, cell_dir, workers):
    from baselines.experiments.multi.sb3_cell import train_seed

    return _library_cell(cell, protocol, options, cell_dir, lambda fire, seed, frames, work:
                         train_seed(fire, seed, frames))


def _library_cell(cell, protocol, options, cell_dir, train_seed):
    """A library's learner (BenchMARL, SB3), seed by seed: ``train_seed(fire, seed,
    frames, work folder)`` gives (training episodes as rows, greedy policy). A finished
    seed's rows and greedy summary are kept in ``seed_<s>.json`` (with its GIF), so a
    stopped cell restarts at the seed it was on."""
    fire = cell_fire_config(cell, options["fire"])
    identity = cell_identity(cell, protocol, options)
    done = CellRun()
    for s in range(protocol.seeds):
        path = cell_dir / f"seed_{s}.json"
        if path.exists():
            saved = SeedResult.from_dict(json.loads(path.read_text()))
            if saved.identity != identity:
                raise ValueError(f"{path} was written by another benchmark; move it away")
            done.earlier_s += saved.wall_s
            done.seeds.append(saved)
            continue
        t0 = time.perf_counter()
        work = cell_dir / f"library_{s}"
        rows, policy = train_seed(fire, library_seed(s), protocol.frames, work)
        shutil.rmtree(work, ignore_errors=True)  # the library's own folder: nothing we read
        r = np.array([row[0] for row in rows])
        lengths = np.array([row[1] for row in rows])
        log = run_episodes(policy, fire, protocol.eval_episodes, seed=eval_seed(s))
        record_gif(policy, fire, cell_dir / f"seed_{s}.gif", seed=eval_seed(GIF_SEED))
        saved = SeedResult(training_summary(r, lengths, protocol.last_fraction),
                           greedy_summary(log), time.perf_counter() - t0, identity)
        write_json_atomic(path, saved.to_dict())
        done.seeds.append(saved)
    shutil.copyfile(cell_dir / f"seed_{done.best_seed()}.gif", cell_dir / GIF)
    return done


def library_seed(seed: int) -> int:
    """A library's seed for seed ``seed``: from its own stream (BenchMARL seeds its env
    copies ``seed + i``, SB3 its grids, so seeds 0, 1, ... would share envs); below 2^31,
    as numpy's global seeding needs."""
    return stream_seed(seed, Stream.ENV) % 2**31


# --------------------------------------------------------------------------------------
# the benchmark
# --------------------------------------------------------------------------------------
def _check_finished(root: Path, cells: list[Cell], protocol: Protocol, options: dict) -> None:
    """Refuse result files (copied in from elsewhere, say) of another protocol or rules:
    a finished cell is skipped, so it must be this benchmark's."""
    for cell in cells:
        path = result_path(root, cell.name)
        if not path.exists():
            continue
        try:
            got = json.loads(path.read_text())["identity"]
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{path}: not a benchmark result ({e}); delete it to rerun the cell") from None
        diff = config_diff(got, cell_identity(cell, protocol, options))
        if diff:
            raise ValueError(f"{path} was produced with other arguments: " + "; ".join(diff)
                             + " (move it away to rerun the cell)")


def benchmark(root: Path, cells: list[Cell], protocol: Protocol, *, options: dict | None = None,
              backend: str = "local", jobs: int = 2, workers: int = 1,
              ray_address: str | None = "auto", progress: bool = True,
              edition_number: int = EDITION) -> list[dict]:
    """Run every cell not yet finished under ``root``; returns the results of ``cells``.

    ``options``: ``{"fire": {...}, "learner": {...}}`` changes for every cell (``--set``).
    ``workers``: processes per value-learner cell, its seeds split between them.
    ``edition_number``: the edition the cells are of (the report names its cuts)."""
    root = Path(root)
    options = options or {"fire": {}, "learner": {}}
    edition(edition_number)  # an unknown edition fails here
    spec = dict(format=BENCHMARK_FORMAT, edition=edition_number, protocol=protocol.to_dict(),
                options=options,
                workers=workers, cells=[c.name for c in cells], started=time.time())
    for c in cells:  # a bad --set fails here, naming the field, before anything is written
        cell_identity(c, protocol, options)
    return run_suite(
        root, cells, spec, spec_file=BENCHMARK_FILE,
        merge=lambda saved, spec: merge_spec(root, saved, spec, BENCHMARK_KEYS, "cells",
                                             "benchmark"),
        check_finished=lambda: _check_finished(root, cells, protocol, options),
        job=run_cell, job_args=lambda c: (str(root), c, protocol.to_dict(), options, workers),
        backend=backend, jobs=jobs, cpus=workers, ray_address=ray_address, progress=progress,
        unit="cell")
