"""Run an experiment grid, resumable: :func:`reproduce`, the paper's suite on the
skeleton of :func:`baselines.experiments.suite.run_suite`.

Each setting (:mod:`baselines.experiments.paper.protocol`) is one ``ffire train`` run of
``seeds`` stacked seeds in ``OUT/settings/<name>/``, plus the scripted baseline on each
grid size.

Resuming: started again with the same arguments, finished settings (those with a
result file) are skipped, an unfinished one continues from its checkpoint, and the
results are the same as an uninterrupted run's (``ffire train --resume`` guarantees it).
Different arguments for a setting that already exists are refused.

Execution (:mod:`baselines.runs.jobs`): the local backend runs ``jobs`` settings at once in separate processes, each
one torch thread and one process per setting (two settings of 10 stacked seeds keep two
cores busy with the least overhead). The Ray backend submits each setting as a Ray task
to a running cluster; the file layout is the same, so ``OUT`` must be a folder every
node can write (a shared file system).

Compact results, meant to be committed: ``OUT/results/<name>.json`` for every setting
(per-seed means of the last episodes, rates, downsampled curves, wall time) and
``OUT/results/baseline_N<n>.json``. ``ffire report OUT`` turns them into tables and
figures.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from baselines.agents.scripted import run_baseline
from baselines.experiments.paper.protocol import Setting, grid_fire_config, grid_options, setting_config
from baselines.experiments.suite import WORK_DIR, merge_spec, result_path, run_suite
from baselines.experiments.summaries import summarize_episodes, summarize_run_dir
from baselines.learning.config import LearnerConfig
from baselines.learning.trainer import Stream, stream_seed
from baselines.runs.checkpoint import write_json_atomic
from baselines.runs.folder import EPISODES_CSV, config_diff
from baselines.runs.workers import train_or_resume
from ffire_marl.config import FireConfig

GRID_FILE = "grid.json"
GRID_FORMAT = "ffire-reproduce-grid"
GRID_KEYS = ("seeds", "episodes", "last", "options")  # the grid file's arguments


# --------------------------------------------------------------------------------------
# one setting, one baseline
# --------------------------------------------------------------------------------------
def run_setting(root: str, setting: Setting, cfg: dict, last: int) -> dict:
    """Train one setting (resuming it if it was started) and write its compact result."""
    import torch

    torch.set_num_threads(1)
    root = Path(root)
    run_dir = root / WORK_DIR / setting.name
    path = result_path(root, setting.name)
    if path.exists():
        return json.loads(path.read_text())
    stats = train_or_resume(run_dir, cfg)
    summary = summarize_run_dir(run_dir, cfg, last)
    result = dict(kind="learner", setting=setting.name, grid_size=setting.grid_size,
                  demos=setting.demos, algo=setting.algo, episodes=cfg["episodes"],
                  fire_config=cfg["fire_config"], learner=cfg["learner"],
                  wall_s=float(stats["elapsed_s"]), workers=cfg["workers"], **summary)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, result)
    return result


def run_baseline_setting(root: Path, grid_size: int, seeds: int, episodes: int, last: int,
                         fire_options: dict | None = None) -> dict:
    """The scripted baseline under the learners' protocol: ``seeds`` runs of ``episodes``.

    (The scripted agent reads the simulator's state, not the observation, so options of
    the observation do not change its result.)"""
    path = result_path(root, f"baseline_N{grid_size}")
    if path.exists():
        return json.loads(path.read_text())
    config = grid_fire_config(fire_options or {}, grid_size)
    t0 = time.perf_counter()
    parts = []
    for s in range(seeds):
        # run_episodes seeds env b with seed + b: seeds 0, 1, ... would share envs, so
        # each baseline run gets an independent derived seed, as the learners' runs do
        log = run_baseline(config, episodes, seed=stream_seed(s, Stream.BASELINE))
        n = len(log.returns)
        parts.append((np.full(n, s), np.arange(n), log.returns, log.died, log.contained))
    cols = [np.concatenate(c) for c in zip(*parts)]
    result = dict(kind="baseline", setting=f"baseline_N{grid_size}", grid_size=grid_size,
                  episodes=episodes, fire_config=config.to_dict(),
                  wall_s=time.perf_counter() - t0, **summarize_episodes(*cols, episodes, last))
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, result)
    return result


# --------------------------------------------------------------------------------------
# checks before anything is written
# --------------------------------------------------------------------------------------
def _normalized(result: dict, keys) -> dict:
    """A result's configs as their dataclasses read them (a field a result written
    before the field existed lacks counts as its default)."""
    out = {k: result.get(k) for k in keys}
    if isinstance(out.get("fire_config"), dict):
        out["fire_config"] = FireConfig.from_dict(out["fire_config"]).to_dict()
    if isinstance(out.get("learner"), dict):
        out["learner"] = LearnerConfig.from_dict(out["learner"]).to_dict()
    return out


def _check_finished(root: Path, configs: dict, seeds: int, episodes: int, last: int,
                    fire_options: dict) -> None:
    """Refuse result files (say, copied in from another grid) that another protocol or
    other options produced: a finished setting is skipped, so it must be this grid's.
    ``configs``: the run config of every setting of the grid."""
    want = {s.name: dict(fire_config=cfg["fire_config"], learner=cfg["learner"])
            for s, cfg in configs.items()}
    for n in {s.grid_size for s in configs}:
        want[f"baseline_N{n}"] = dict(fire_config=grid_fire_config(fire_options, n).to_dict())
    for name, expected in want.items():
        path = result_path(root, name)
        if not path.exists():
            continue
        try:
            r = json.loads(path.read_text())
            got = _normalized(r, expected)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{path}: not a result file ({e}); delete it to rerun the setting") from None
        diff = config_diff(got, expected)
        protocol = (r.get("episodes"), len(r.get("final_mean", [])), r.get("last"))
        if protocol != (episodes, seeds, last):
            diff.append(f"(episodes, seeds, last) {protocol} != {(episodes, seeds, last)}")
        if diff:
            raise ValueError(f"{path} was produced with other options: " + "; ".join(diff)
                             + " (move it away to rerun the setting)")


# --------------------------------------------------------------------------------------
# the grid
# --------------------------------------------------------------------------------------
def reproduce(root: Path, settings: list[Setting], *, seeds: int, episodes: int, last: int = 2500,
              options: dict | None = None, backend: str = "local", jobs: int = 2,
              workers: int = 1, ray_address: str | None = "auto",
              progress: bool = True) -> list[dict]:
    """Run every setting not yet finished under ``root``; returns their results.

    ``options``: :func:`~baselines.experiments.paper.protocol.grid_options` (default: the
    implementation preset). ``workers``: processes per setting (its seeds split between
    them). It is part of each setting's identity, not the grid's: a setting started with
    other workers is refused, a finished one is kept whatever it used. An invocation
    that stops early (Ctrl-C, SIGTERM, or a setting's error) stops the running settings
    with it, each with a checkpoint written where it stopped, from which the next
    invocation resumes."""
    root = Path(root)
    options = grid_options() if options is None else options
    spec = dict(format=GRID_FORMAT, seeds=seeds, episodes=episodes, last=last, options=options,
                settings=[s.name for s in settings], started=time.time())
    configs = {s: setting_config(s, seeds, episodes, options, workers=workers) for s in settings}

    def baselines() -> None:
        for n in sorted({s.grid_size for s in settings}):
            run_baseline_setting(root, n, seeds, episodes, last, options["fire"])

    return run_suite(
        root, settings, spec, spec_file=GRID_FILE,
        merge=lambda saved, spec: merge_spec(root, saved, spec, GRID_KEYS, "settings", "grid"),
        check_finished=lambda: _check_finished(root, configs, seeds, episodes, last,
                                               options["fire"]),
        job=run_setting, job_args=lambda s: (str(root), s, configs[s], last),
        backend=backend, jobs=jobs, cpus=min(workers, seeds), ray_address=ray_address,
        progress=progress, before=baselines, unit="ep", units_per_item=seeds * episodes,
        units_running=lambda s: _episodes_done(root, s))


def _episodes_done(root: Path, setting: Setting) -> int:
    path = root / WORK_DIR / setting.name / EPISODES_CSV
    try:
        with open(path, "rb") as f:
            return max(0, sum(chunk.count(b"\n") for chunk in iter(lambda: f.read(1 << 20), b"")) - 1)
    except OSError:
        return 0
