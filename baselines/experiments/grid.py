"""Run an experiment grid, resumable: :func:`reproduce`.

Each setting (:mod:`baselines.experiments.protocol`) is one ``ffire train`` run of
``seeds`` stacked seeds in ``OUT/settings/<name>/``, plus the scripted baseline on each
grid size.

Resuming: started again with the same arguments, finished settings (those with a
result file) are skipped, an unfinished one continues from its checkpoint, and the
results are the same as an uninterrupted run's (``ffire train --resume`` guarantees it).
Different arguments for a setting that already exists are refused.

Execution: the local backend runs ``jobs`` settings at once in separate processes, each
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
import multiprocessing
import time
import traceback
from multiprocessing import connection as mp_connection
from pathlib import Path

import numpy as np

from baselines.agents.scripted import run_baseline
from baselines.experiments.protocol import Setting, fire_config, grid_options, setting_config
from baselines.experiments.summaries import summarize_episodes, summarize_run_dir
from baselines.learning.config import LearnerConfig
from baselines.learning.trainer import Stream, stream_seed
from baselines.runs.checkpoint import write_json_atomic
from baselines.runs.folder import CONFIG, config_diff, identity
from baselines.runs.signals import set_parent_death_signal, sigterm_interrupts
from baselines.runs.workers import CHECKPOINT_WAIT_S, train_run
from ffire_marl.config import FireConfig

RESULTS = "results"
SETTINGS = "settings"
GRID_FILE = "grid.json"
GRID_FORMAT = "ffire-reproduce-grid"
WALL_RECORD_EVERY_S = 60.0  # how often grid.json's wall time of this invocation is updated


# --------------------------------------------------------------------------------------
# one setting, one baseline
# --------------------------------------------------------------------------------------
def run_setting(root: str, setting: Setting, cfg: dict, last: int) -> dict:
    """Train one setting (resuming it if it was started) and write its compact result."""
    import torch

    torch.set_num_threads(1)
    root = Path(root)
    run_dir = root / SETTINGS / setting.name
    result_path = root / RESULTS / f"{setting.name}.json"
    if result_path.exists():
        return json.loads(result_path.read_text())
    stats = train_or_resume(run_dir, cfg)
    summary = summarize_run_dir(run_dir, cfg, last)
    result = dict(kind="learner", setting=setting.name, grid_size=setting.grid_size,
                  demos=setting.demos, algo=setting.algo, episodes=cfg["episodes"],
                  fire_config=cfg["fire_config"], learner=cfg["learner"],
                  wall_s=float(stats["elapsed_s"]), workers=cfg["workers"], **summary)
    result_path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(result_path, result)
    return result


def train_or_resume(run_dir: Path, cfg: dict) -> dict:
    """Train the run ``cfg`` in ``run_dir``, continuing it if it was started there (a run
    there with other options is refused); returns ``train_run``'s summary."""
    resume = (run_dir / CONFIG).exists()
    if resume:
        saved = json.loads((run_dir / CONFIG).read_text())
        diff = config_diff(identity(saved), identity(cfg))
        if diff:
            raise ValueError(f"{run_dir} holds a run with other options: " + "; ".join(diff))
    else:
        run_dir.mkdir(parents=True, exist_ok=True)
        write_json_atomic(run_dir / CONFIG, cfg)
    return train_run(run_dir, cfg, resume=resume, progress=False)


def run_baseline_setting(root: Path, grid_size: int, seeds: int, episodes: int, last: int,
                         fire_options: dict | None = None) -> dict:
    """The scripted baseline under the learners' protocol: ``seeds`` runs of ``episodes``.

    (The scripted agent reads the simulator's state, not the observation, so options of
    the observation do not change its result.)"""
    path = Path(root) / RESULTS / f"baseline_N{grid_size}.json"
    if path.exists():
        return json.loads(path.read_text())
    config = fire_config(fire_options or {}, grid_size)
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
def _check_grid_file(root: Path, spec: dict) -> dict:
    """The grid file's content after this invocation; refuses another protocol/options."""
    path = root / GRID_FILE
    if path.exists():
        saved = json.loads(path.read_text())
        keys = ("seeds", "episodes", "last", "options")
        same = {k: saved.get(k) for k in keys}
        want = {k: spec[k] for k in keys}
        if same != want:
            raise ValueError(f"{root} holds a grid run with {same}, not {want}; use another --out")
        spec = dict(saved, settings=sorted(set(saved["settings"]) | set(spec["settings"])),
                    started=saved.get("started"))
    return spec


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
        want[f"baseline_N{n}"] = dict(fire_config=fire_config(fire_options, n).to_dict())
    for name, expected in want.items():
        path = root / RESULTS / f"{name}.json"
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
# backends: where the settings run
# --------------------------------------------------------------------------------------
class LocalBackend:
    """``jobs`` settings at once, each in a fresh process of its own that dies with this
    one (a killed grid must not leave trainers behind that a restarted grid would race
    for the same run folders).

    Not a process pool: stopping a pool means signalling its idle workers too, and an
    idle worker waits for work holding the pool's queue lock; killed, it takes the lock
    with it, and the stopped settings' workers then hang on it instead of exiting."""

    def __init__(self, job, todo: list, args, jobs: int):
        """``job(*args(item))`` runs each item of ``todo`` (``job`` and the arguments
        must pickle)."""
        self.ctx = multiprocessing.get_context("spawn")  # torch and numba do not like fork
        self.job, self.args, self.jobs = job, args, max(1, jobs)
        self.queue = list(todo)
        self.running: dict = {}  # the reply pipe of each item's process -> the item
        self.procs: dict = {}  # the same pipe -> the process

    @property
    def busy(self) -> bool:
        return bool(self.running or self.queue)

    def wait(self, timeout: float) -> list[tuple[object, dict]]:
        while self.queue and len(self.running) < self.jobs:
            self._start(self.queue.pop(0))
        done = []
        for conn in mp_connection.wait(list(self.running), timeout=timeout):
            item, proc = self.running.pop(conn), self.procs.pop(conn)
            try:
                result, error, trace = conn.recv()
            except EOFError:
                proc.join()
                raise RuntimeError(f"{getattr(item, 'name', item)}: its process exited "
                                   f"(code {proc.exitcode}) without a result") from None
            finally:
                conn.close()
            proc.join()
            if error is not None:
                raise error from _ChildTraceback(trace)
            done.append((item, result))
        return done

    def _start(self, item) -> None:
        conn, child_end = self.ctx.Pipe(duplex=False)
        # not a daemon: a setting may start its own worker processes; it dies with this
        # process all the same (set_parent_death_signal)
        proc = self.ctx.Process(target=_run_job, args=(child_end, self.job, self.args(item)))
        proc.start()
        child_end.close()
        self.running[conn], self.procs[conn] = item, proc

    def stop(self) -> None:
        """SIGTERM to the running settings: each checkpoints where it is and stops
        (:func:`baselines.runs.signals.stop_requests`)."""
        for proc in self.procs.values():
            if proc.is_alive():
                proc.terminate()

    def close(self) -> None:
        """Wait for the processes left (stopped ones write their checkpoints first)."""
        deadline = time.monotonic() + CHECKPOINT_WAIT_S
        for conn, proc in self.procs.items():
            while proc.exitcode is None and time.monotonic() < deadline:
                _discard_replies(conn)  # a reply left unread would block its sender
                proc.join(0.2)
            if proc.exitcode is None:
                proc.kill()
                proc.join()
            conn.close()
        self.running.clear()
        self.procs.clear()


def _run_job(conn, job, args) -> None:  # pragma: no cover - runs in the child
    """A setting's process: ``job(*args)``, its result or its error sent back."""
    set_parent_death_signal()
    try:
        reply = (job(*args), None, None)
    except BaseException as e:  # a stopped setting's KeyboardInterrupt too
        reply = (None, e, traceback.format_exc())
    try:
        conn.send(reply)
    except Exception as e:  # an error that does not pickle still reaches the parent
        conn.send((None, RuntimeError(f"{reply[1]!r} (unpicklable: {e})"), reply[2]))


def _discard_replies(conn) -> None:
    try:
        while conn.poll():
            conn.recv()
    except (EOFError, OSError):
        pass


class _ChildTraceback(Exception):
    """The traceback of an error raised in a setting's process, chained to it."""

    def __str__(self) -> str:
        return "\n" + self.args[0]


class RayBackend:
    """Every setting submitted at once as a Ray task; Ray schedules them by their CPUs."""

    def __init__(self, job, todo: list, args, cpus: int, address: str | None):
        import ray

        if not ray.is_initialized():
            ray.init(address=address)
        self.ray = ray
        remote = ray.remote(num_cpus=cpus)(job)
        self.running = {remote.remote(*args(s)): s for s in todo}

    @property
    def busy(self) -> bool:
        return bool(self.running)

    def wait(self, timeout: float) -> list[tuple[object, dict]]:
        ready, _ = self.ray.wait(list(self.running), num_returns=len(self.running),
                                 timeout=timeout)
        return [(self.running.pop(r), self.ray.get(r)) for r in ready]

    def stop(self) -> None:
        for ref in self.running:
            self.ray.cancel(ref, force=True)

    def close(self) -> None:
        pass


# --------------------------------------------------------------------------------------
# the grid
# --------------------------------------------------------------------------------------
def reproduce(root: Path, settings: list[Setting], *, seeds: int, episodes: int, last: int = 2500,
              options: dict | None = None, backend: str = "local", jobs: int = 2,
              workers: int = 1, ray_address: str | None = "auto",
              progress: bool = True) -> list[dict]:
    """Run every setting not yet finished under ``root``; returns their results.

    ``options``: :func:`~baselines.experiments.protocol.grid_options` (default: the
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
    spec = _check_grid_file(root, spec)
    configs = {s: setting_config(s, seeds, episodes, options, workers=workers) for s in settings}
    _check_finished(root, configs, seeds, episodes, last, options["fire"])
    root.mkdir(parents=True, exist_ok=True)
    clock = _WallClock(root / GRID_FILE, spec)  # writes grid.json: every check has passed
    for n in sorted({s.grid_size for s in settings}):
        run_baseline_setting(root, n, seeds, episodes, last, options["fire"])
    todo = [s for s in settings if not (root / RESULTS / f"{s.name}.json").exists()]
    args = lambda s: (str(root), s, configs[s], last)  # noqa: E731
    if backend == "ray":
        runner = RayBackend(run_setting, todo, args, min(workers, seeds), ray_address)
    else:
        runner = LocalBackend(run_setting, todo, args, jobs)
    try:
        _run(runner, root, settings, todo, seeds * episodes, clock, progress)
    finally:
        runner.close()
        clock.record()
    return [json.loads((root / RESULTS / f"{s.name}.json").read_text()) for s in settings]


class _WallClock:
    """This invocation's wall time in grid.json, rewritten as the grid goes so that a
    killed invocation still counts (``wall_s_sessions``: one entry per invocation)."""

    def __init__(self, path: Path, spec: dict):
        self.path, self.spec = path, spec
        self.earlier = spec.get("wall_s_sessions", [])
        self.t0 = self.last = time.perf_counter()
        write_json_atomic(path, spec)

    def record(self) -> None:
        write_json_atomic(self.path, dict(self.spec, wall_s_sessions=self.earlier + [
            round(time.perf_counter() - self.t0, 1)]))
        self.last = time.perf_counter()

    def tick(self) -> None:
        if time.perf_counter() - self.last >= WALL_RECORD_EVERY_S:
            self.record()


def _run(runner, root: Path, settings: list[Setting], todo: list[Setting],
         episodes_per_setting: int, clock: _WallClock, progress: bool) -> None:
    """Wait for the runner's settings, with a progress bar over their episodes."""
    drive(runner, clock, progress, unit="ep", total=len(todo) * episodes_per_setting,
          items=len(settings), finished_before=len(settings) - len(todo),
          units_done=lambda done, running: len(done) * episodes_per_setting + sum(
              _episodes_done(root, s) for s in running))


def drive(runner, clock: _WallClock, progress: bool, *, unit: str, total: int, items: int,
          finished_before: int, units_done) -> None:
    """Wait for every job of ``runner``, with a progress bar of ``total`` units
    (``units_done(finished results, running items)``).
    Ctrl-C, SIGTERM or a job's error stops the running jobs (each checkpoints)."""
    from tqdm import tqdm

    results: dict = {}
    bar = tqdm(total=total, disable=not progress, unit=unit, dynamic_ncols=True)
    try:
        with sigterm_interrupts():
            while runner.busy:
                for item, result in runner.wait(timeout=2.0):
                    results[item] = result
                clock.tick()
                running = list(runner.running.values())
                bar.set_description(f"{finished_before + len(results)}/{items} done")
                bar.update(max(0, units_done(results, running) - bar.n))
                bar.set_postfix_str(", ".join(s.name for s in running))
    except BaseException:
        # Ctrl-C, SIGTERM, or a job failed: stop the others now rather than wait hours
        # for them; each writes a checkpoint and resumes from it when the grid runs again
        runner.stop()
        raise
    finally:
        bar.close()


def _episodes_done(root: Path, setting: Setting) -> int:
    path = root / SETTINGS / setting.name / "episodes.csv"
    try:
        with open(path, "rb") as f:
            return max(0, sum(chunk.count(b"\n") for chunk in iter(lambda: f.read(1 << 20), b"")) - 1)
    except OSError:
        return 0
