"""Run the multi-bulldozer benchmark, resumable: :func:`benchmark`.

Each cell (:mod:`baselines.experiments.multi`) runs in its own process and writes
``OUT/results/<cell>.json``; its working files (a value learner's ``ffire train`` folder,
a BenchMARL learner's finished seeds, the GIF of its best seed) go to
``OUT/settings/<cell>/``. Started again with the same arguments, finished cells are
skipped and an unfinished one continues: a value learner from its last checkpoint
(with the results of an uninterrupted run), a BenchMARL learner from its last finished
seed. Other arguments for a benchmark that exists are refused. The processes are the
same backends as ``ffire reproduce``'s (:mod:`baselines.experiments.grid`).

What a cell measures is in :mod:`baselines.experiments.multi`; the compact result of a
cell holds, per seed, the training fields of
:func:`~baselines.experiments.cell_results.training_summary` and the greedy fields of
:func:`~baselines.experiments.cell_results.greedy_summary`, and its cost (``wall_s``:
the cell's process over all invocations; every process runs one torch thread).
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import numpy as np

from baselines.agents.rollout import run_episodes
from baselines.agents.scripted import ClockwisePolicy
from baselines.agents.team import TeamPolicy
from baselines.experiments.cell_results import greedy_summary, seed_rows, training_summary
from baselines.experiments.evaluate import TrainedRuns, record_gif
from baselines.experiments.grid import (RESULTS, SETTINGS, LocalBackend, RayBackend, _WallClock,
                                        drive, train_or_resume)
from baselines.experiments.multi import (LEARNERS, Cell, Protocol, cell_identity, fire_config,
                                         learner_config)
from baselines.experiments.summaries import read_episodes
from baselines.learning.trainer import Stream, stream_seed
from baselines.runs.checkpoint import write_json_atomic
from baselines.runs.folder import config_diff, run_config

BENCHMARK_FILE = "benchmark.json"
BENCHMARK_FORMAT = "ffire-benchmark"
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
    result_path = root / RESULTS / f"{cell.name}.json"
    if result_path.exists():
        return json.loads(result_path.read_text())
    cell_dir = root / SETTINGS / cell.name
    cell_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    kind = LEARNERS[cell.learner].kind
    run = {"heuristic": _heuristic_cell, "value": _value_cell, "benchmarl": _benchmarl_cell}[kind]
    training, greedy, earlier_s = run(cell, protocol, options, cell_dir, workers)
    result = dict(kind=RESULT_KIND, name=cell.name, scenario=cell.scenario,
                  grid_size=cell.grid_size, n_bulldozers=cell.n_bulldozers,
                  learner=cell.learner, learner_kind=kind, seeds=list(range(protocol.seeds)),
                  identity=cell_identity(cell, protocol, options),
                  wall_s=round(earlier_s + time.perf_counter() - t0, 1),
                  **seed_rows(training, greedy))
    result_path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(result_path, result)
    return result


def _best(greedy: list[dict]) -> int:
    return int(np.argmax([g["eval_return"] for g in greedy]))


def _heuristic_cell(cell, protocol, options, cell_dir, workers):
    fire = fire_config(cell, options["fire"])
    training, greedy, policies = [], [], []
    for s in range(protocol.seeds):
        policy = (TeamPolicy(fire) if LEARNERS[cell.learner].option("policy") == "team"
                  else ClockwisePolicy(fire, eval_seed(s)))
        log = run_episodes(policy, fire, protocol.eval_episodes, seed=eval_seed(s))
        training.append(training_summary(log.returns, log.lengths, 1.0))
        greedy.append(greedy_summary(log))
        policies.append(policy)
    record_gif(policies[_best(greedy)], fire, cell_dir / GIF, seed=eval_seed(GIF_SEED))
    return training, greedy, 0.0


def _value_cell(cell, protocol, options, cell_dir, workers):
    fire = fire_config(cell, options["fire"])
    demos = (dict(source="generated", episodes=protocol.demos, seeding="per run", policy="team")
             if protocol.demos else dict(source="none", episodes=0))
    cfg = run_config(fire, learner_config(cell, options["learner"]), list(range(protocol.seeds)),
                     protocol.episodes, demos, checkpoint_every=max(50, protocol.episodes // 10),
                     threads=1, workers=workers, command=None)
    stats = train_or_resume(cell_dir, cfg)
    d = read_episodes(cell_dir)
    runs = TrainedRuns(cell_dir)
    training, greedy = [], []
    for r, s in enumerate(runs.seeds):
        rows = d[d[:, 0] == s]
        rows = rows[np.argsort(rows[:, 1], kind="stable")]
        training.append(training_summary(rows[:, 2], rows[:, 3], protocol.last_fraction))
        log = run_episodes(runs.policy(r), fire, protocol.eval_episodes, seed=eval_seed(s))
        greedy.append(greedy_summary(log))
    record_gif(runs.policy(_best(greedy)), fire, cell_dir / GIF, seed=eval_seed(GIF_SEED))
    # the training's time in earlier invocations (a resumed cell)
    return training, greedy, max(0.0, float(stats["elapsed_s"]) - float(stats["wall_s"]))


def _benchmarl_cell(cell, protocol, options, cell_dir, workers):
    """Seed by seed; a finished seed's rows and greedy summary are kept in
    ``seed_<s>.json`` (with its GIF), so a stopped cell restarts at the seed it was on."""
    from baselines.experiments.benchmarl_cell import train_seed

    fire = fire_config(cell, options["fire"])
    algorithm = LEARNERS[cell.learner].option("algorithm")
    earlier = 0.0
    done = []
    for s in range(protocol.seeds):
        path = cell_dir / f"seed_{s}.json"
        if path.exists():
            saved = json.loads(path.read_text())
            if saved["identity"] != cell_identity(cell, protocol, options):
                raise ValueError(f"{path} was written by another benchmark; move it away")
            earlier += saved["wall_s"]
            done.append(saved)
            continue
        t0 = time.perf_counter()
        work = cell_dir / f"benchmarl_{s}"
        rows, policy = train_seed(fire, algorithm, benchmarl_seed(s), protocol.frames, work)
        shutil.rmtree(work, ignore_errors=True)  # BenchMARL's own folder: nothing we read
        r = np.array([row[0] for row in rows])
        lengths = np.array([row[1] for row in rows])
        log = run_episodes(policy, fire, protocol.eval_episodes, seed=eval_seed(s))
        record_gif(policy, fire, cell_dir / f"seed_{s}.gif", seed=eval_seed(GIF_SEED))
        saved = dict(identity=cell_identity(cell, protocol, options),
                     training=training_summary(r, lengths, protocol.last_fraction),
                     greedy=greedy_summary(log), wall_s=time.perf_counter() - t0)
        write_json_atomic(path, saved)
        done.append(saved)
    greedy = [x["greedy"] for x in done]
    shutil.copyfile(cell_dir / f"seed_{_best(greedy)}.gif", cell_dir / GIF)
    return [x["training"] for x in done], greedy, earlier


def benchmarl_seed(seed: int) -> int:
    """BenchMARL's seed for seed ``seed``: from its own stream (BenchMARL seeds its env
    copies ``seed + i``, so seeds 0, 1, ... would share envs); below 2^31, as numpy's
    global seeding needs."""
    return stream_seed(seed, Stream.ENV) % 2**31


# --------------------------------------------------------------------------------------
# the benchmark
# --------------------------------------------------------------------------------------
def _check_spec(root: Path, spec: dict) -> dict:
    path = root / BENCHMARK_FILE
    if not path.exists():
        return spec
    saved = json.loads(path.read_text())
    keys = ("protocol", "options", "workers")
    diff = config_diff({k: saved.get(k) for k in keys}, {k: spec[k] for k in keys})
    if diff:
        raise ValueError(f"{root} holds a benchmark run with other arguments: " + "; ".join(diff)
                         + "; use another --out")
    return dict(saved, cells=sorted(set(saved["cells"]) | set(spec["cells"])))


def _check_finished(root: Path, cells: list[Cell], protocol: Protocol, options: dict) -> None:
    """Refuse result files (copied in from elsewhere, say) of another protocol or rules:
    a finished cell is skipped, so it must be this benchmark's."""
    for cell in cells:
        path = root / RESULTS / f"{cell.name}.json"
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
              ray_address: str | None = "auto", progress: bool = True) -> list[dict]:
    """Run every cell not yet finished under ``root``; returns the results of ``cells``.

    ``options``: ``{"fire": {...}, "learner": {...}}`` changes for every cell (``--set``).
    ``workers``: processes per value-learner cell, its seeds split between them."""
    root = Path(root)
    options = options or {"fire": {}, "learner": {}}
    spec = dict(format=BENCHMARK_FORMAT, protocol=protocol.to_dict(), options=options,
                workers=workers, cells=[c.name for c in cells], started=time.time())
    spec = _check_spec(root, spec)
    for c in cells:  # a bad --set fails here, naming the field, before anything is written
        cell_identity(c, protocol, options)
    _check_finished(root, cells, protocol, options)
    root.mkdir(parents=True, exist_ok=True)
    clock = _WallClock(root / BENCHMARK_FILE, spec)
    todo = [c for c in cells if not (root / RESULTS / f"{c.name}.json").exists()]
    args = lambda c: (str(root), c, protocol.to_dict(), options, workers)  # noqa: E731
    if backend == "ray":
        runner = RayBackend(run_cell, todo, args, workers, ray_address)
    else:
        runner = LocalBackend(run_cell, todo, args, jobs)
    try:
        drive(runner, clock, progress, unit="cell", total=len(todo), items=len(cells),
              finished_before=len(cells) - len(todo),
              units_done=lambda done, running: len(done))
    finally:
        runner.close()
        clock.record()
    return [json.loads((root / RESULTS / f"{c.name}.json").read_text()) for c in cells]
