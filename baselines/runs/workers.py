"""The processes of an ``ffire train`` run: split the seeds, train, merge the rows.

The runs are split into ``workers`` contiguous blocks of seeds, each trained by its own
process as one stack (:class:`baselines.learning.trainer.Trainer`); the parent merges
their episode rows. (Processes with one torch thread each beat one process with more
threads: the matrices are small.) Float
rounding of a batched matrix product can depend on how many runs are stacked, so the
number of workers is part of a run's identity (same seeds *and* same workers ->
byte-identical results). The folder they write is described in
:mod:`baselines.runs.folder`.

``--resume`` continues a killed run from the checkpoints: every checkpoint is read and
checked first, then each part CSV is cut back to its checkpoint's length, episodes.csv
is rebuilt from the parts, and training goes on; the results are identical to an
uninterrupted run.

SIGINT (Ctrl-C) and SIGTERM stop a run without losing its work: each training process
finishes its step, writes a checkpoint and raises ``KeyboardInterrupt``
(:mod:`baselines.runs.signals`). A kill that gives no chance (SIGKILL, power) loses the
steps since the last scheduled checkpoint.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from baselines.agents.demos import load_demos
from baselines.learning.adam import flush_denormals
from baselines.learning.config import LearnerConfig
from baselines.learning.trainer import Trainer, TrainerError, playing
from baselines.runs.checkpoint import (CHECKPOINT_FORMAT, CHECKPOINT_VERSION, CheckpointError,
                                       load_checkpoint, save_checkpoint, write_json_atomic)
from baselines.runs.config import RunConfig
from baselines.runs.folder import (CHECKPOINT, CONFIG, EPISODE_COLUMNS, EPISODES_CSV, PART,
                                   RunError, config_diff, identity, sha256_file, worker_dir,
                                   worker_seeds)
from baselines.runs.jobs import wait_or_kill
from baselines.runs.signals import set_parent_death_signal, sigterm_interrupts, stop_requests

CSV_HEADER = ",".join(EPISODE_COLUMNS) + "\n"


def progress_stats(episodes_done, env_steps, updates: int, lcfg: LearnerConfig, wall_s: float,
                   elapsed_s: float, finished: bool) -> dict:
    """A worker's progress report: its totals over its runs, this invocation's wall time
    and the run's elapsed time over all invocations."""
    episodes_done = np.asarray(episodes_done)
    return dict(episodes=int(episodes_done.sum()), env_steps=int(np.sum(env_steps)),
                updates=int(updates), eps=float(np.mean(lcfg.epsilon(
                    np.asarray(env_steps) if lcfg.epsilon_per_step else episodes_done))),
                wall_s=float(wall_s), elapsed_s=float(elapsed_s), finished=bool(finished))


def format_row(seed: int, episode: int, ret: float, length: int, died: bool, contained: bool) -> str:
    return f"{seed},{episode},{ret:.10g},{length},{int(died)},{int(contained)}\n"


def _load_demos(run: RunConfig):
    """The ``demos`` argument of the trainer: None, the episodes each run generates, or
    the transitions of the run's file (checked against the hash it started with)."""
    d = run.demos
    if d.source == "file":
        try:
            tr = load_demos(d.file, run.fire)
        except (ValueError, FileNotFoundError) as e:
            raise RunError(f"--demos-file: {e}") from None
        if sha256_file(d.file) != d.sha256:
            raise RunError(f"demonstrations file {d.file!r} changed since the run started "
                           f"(sha256 differs)")
        return tr
    if d.source == "generated":
        return d.episodes
    return None


@dataclass(frozen=True)
class WorkerMessage:
    """What a worker sends its parent: ``"rows"`` (progress) and ``"done"`` carry the
    rows of the steps up to ``horizon`` since the last message and the worker's
    :func:`progress_stats`; ``"error"`` the error's text; ``"interrupted"`` nothing (the
    worker was stopped by a signal, its checkpoint written)."""

    kind: str
    worker: int
    horizon: int = -1
    rows: list = field(default_factory=list)  # (step index, CSV line)
    stats: dict | None = None
    error: str | None = None

    @classmethod
    def failed(cls, worker: int, error: str) -> "WorkerMessage":
        return cls("error", worker, error=error)

    @classmethod
    def stopped(cls, worker: int) -> "WorkerMessage":
        return cls("interrupted", worker)


def _worker_checkpoint_ok(path: Path, cfg: dict, seeds: list[int]) -> dict:
    state = load_checkpoint(path)
    if identity(state["config"]) != identity(cfg):
        raise CheckpointError(f"{str(path)!r} belongs to another run configuration: "
                              + "; ".join(config_diff(identity(state["config"]), identity(cfg))))
    if list(state["trainer"]["seeds"]) != seeds:
        raise CheckpointError(f"{str(path)!r} holds seeds {list(state['trainer']['seeds'])}, "
                              f"expected {seeds}")
    return state


def _worker_loop(wdir: Path, cfg: dict, w: int, seeds: list[int], resume: bool, emit) -> None:
    """Train the runs ``seeds`` in folder ``wdir``; report rows and progress via ``emit``.

    ``wdir/part.csv`` holds ``iteration,seed,episode,...`` rows (the step index lets the
    parent merge workers in the order one process would have written them) and
    ``wdir/checkpoint.pt`` this worker's state.
    """
    wdir.mkdir(parents=True, exist_ok=True)
    run = RunConfig.from_dict(cfg)
    fire, lcfg, every = run.fire, run.learner, run.checkpoint_every
    ckpt_path, part_path = wdir / CHECKPOINT, wdir / PART
    state = None
    if resume and ckpt_path.exists():
        state = _worker_checkpoint_ok(ckpt_path, cfg, seeds)
    try:
        trainer = Trainer(fire, lcfg, seeds, run.episodes,
                          demos=None if state is not None else _load_demos(run),
                          demo_policy=run.demos.policy, max_env_steps=run.max_env_steps)
        if state is not None:
            trainer.load_state_dict(state["trainer"])
    except TrainerError as e:
        if state is not None:
            raise CheckpointError(f"{str(ckpt_path)!r}: {e}") from None
        raise RunError(str(e)) from None
    if state is not None:
        os.truncate(part_path, state["csv_bytes"])
        next_ckpt = int(state["next_checkpoint"])
        elapsed0 = float(state["elapsed"])
        del state  # the loaded copy is as large as the live replay (GBs on 14x14)
    else:
        with open(part_path, "w") as f:
            f.write("iteration," + CSV_HEADER)
        next_ckpt, elapsed0 = every, 0.0
    t0 = time.perf_counter()
    f = open(part_path, "a", buffering=1 << 16)
    pending: list[tuple[int, str]] = []
    last_emit = time.perf_counter()

    def report(kind="rows") -> None:
        nonlocal pending, last_emit
        wall = time.perf_counter() - t0
        emit(WorkerMessage(kind, w, trainer.iteration - 1, pending, progress_stats(
            trainer.episodes_done, trainer.env_steps, trainer.updates, lcfg, wall,
            elapsed0 + wall, trainer.finished)))
        pending = []
        last_emit = time.perf_counter()

    def checkpoint() -> None:
        f.flush()
        save_checkpoint(ckpt_path, dict(
            format=CHECKPOINT_FORMAT, format_version=CHECKPOINT_VERSION, config=cfg,
            trainer=trainer.state_dict(), csv_bytes=f.tell(), next_checkpoint=next_ckpt,
            elapsed=elapsed0 + time.perf_counter() - t0))

    try:
        with flush_denormals(), stop_requests() as stop:
            while not trainer.finished:
                if stop:
                    checkpoint()
                    raise KeyboardInterrupt(f"signal {stop[0]}: checkpoint written")
                it = trainer.iteration
                ended = trainer.step()
                for r, ep, ret, length, died, contained in ended:
                    line = format_row(trainer.seeds[r], ep, ret, length, died, contained)
                    f.write(f"{it},{line}")
                    pending.append((it, line))
                if ended and trainer.episodes_done.min() >= next_ckpt and not trainer.finished:
                    while next_ckpt <= trainer.episodes_done.min():
                        next_ckpt += every
                    checkpoint()
                if time.perf_counter() - last_emit > 0.25:
                    report()
            checkpoint()
    finally:
        f.close()
    report("done")


def _worker_entry(wdir, cfg, w, seeds, resume, conn, threads) -> None:  # pragma: no cover
    set_parent_death_signal()
    torch.set_num_threads(threads)
    try:
        _worker_loop(Path(wdir), cfg, w, seeds, resume, conn.send)
    except RunError as e:
        conn.send(WorkerMessage.failed(w, str(e)))
    except KeyboardInterrupt:  # stopped by a signal, with a checkpoint written
        conn.send(WorkerMessage.stopped(w))
    except BaseException:
        import traceback

        conn.send(WorkerMessage.failed(w, traceback.format_exc()))
    finally:
        conn.close()


class _Merger:
    """Writes the workers' rows to episodes.csv in (step, run) order as they arrive."""

    def __init__(self, path: Path, n_workers: int, progress_total: int, progress: bool,
                 desc: str):
        self.path = path
        self.W = n_workers
        self.pending: list[list[tuple[int, str]]] = [[] for _ in range(n_workers)]
        self.horizon = [-1] * n_workers
        self.stats: list[dict | None] = [None] * n_workers
        self.f = None
        self.bar = None
        self.recent: list[float] = []
        self._t0, self._steps0 = None, 0
        if progress:
            from tqdm import tqdm

            self.bar = tqdm(total=progress_total, unit="ep", desc=desc, dynamic_ncols=True,
                            file=sys.stderr)

    def open(self, rows: list[str]) -> None:
        with open(self.path, "w") as f:
            f.write(CSV_HEADER)
            f.writelines(rows)
        self.f = open(self.path, "a", buffering=1 << 16)

    def handle(self, msg: WorkerMessage) -> None:
        w = msg.worker
        if msg.kind == "error":
            raise RunError(f"worker {w} failed: {msg.error}")
        if msg.kind == "interrupted":
            raise KeyboardInterrupt(f"worker {w} was stopped by a signal")
        self.pending[w].extend(msg.rows)
        self.horizon[w] = math.inf if msg.kind == "done" else msg.horizon
        self.stats[w] = msg.stats
        for _, line in msg.rows:
            self.recent.append(float(line.split(",")[2]))
        self.recent = self.recent[-1000:]
        self.flush()
        self.progress()

    def flush(self) -> None:
        h = min(self.horizon)
        out = []
        for w in range(self.W):
            p = self.pending[w]
            k = 0
            while k < len(p) and p[k][0] <= h:
                k += 1
            out += [(it, w, i, line) for i, (it, line) in enumerate(p[:k])]
            self.pending[w] = p[k:]
        if out:
            out.sort()
            self.f.writelines(line for *_, line in out)
            self.f.flush()

    def progress(self) -> None:
        if self.bar is None or any(s is None for s in self.stats):
            return
        done = sum(s["episodes"] for s in self.stats)
        self.bar.update(done - self.bar.n)
        now = time.perf_counter()
        steps = sum(s["env_steps"] for s in self.stats)
        if self._t0 is None:
            self._t0, self._steps0 = now, steps
        sps = (steps - self._steps0) / max(now - self._t0, 1e-9)
        self.bar.set_postfix(eps=f"{np.mean([s['eps'] for s in self.stats]):.3f}",
                             ret=f"{np.mean(self.recent) if self.recent else float('nan'):.0f}",
                             steps_s=f"{sps:.0f}", refresh=False)

    def close(self) -> None:
        if self.f is not None:
            self.f.close()
        if self.bar is not None:
            self.bar.close()


def train_run(out: Path, cfg: dict, *, resume: bool = False, progress: bool = True) -> dict:
    """Run (or continue) the training described by ``cfg`` in folder ``out``.

    The runs are split over ``cfg``'s ``workers`` processes (1: in this process), each
    with its own folder ``out/workers/w<i>`` (part CSV and checkpoint); this process
    merges their rows into ``out/episodes.csv``. ``config.json`` must already be
    written. Returns a summary dict.
    """
    out = Path(out)
    blocks = worker_seeds(cfg)
    W = len(blocks)
    parts = _resume_parts(out, cfg, blocks) if resume else _Parts.empty(W)
    run = RunConfig.from_dict(cfg)
    merger = _Merger(out / EPISODES_CSV, W, len(run.seeds) * run.episodes, progress,
                     f"train {run.algo} x{len(run.seeds)}")
    merger.pending, merger.horizon, merger.stats = parts.pending, parts.horizons, parts.stats
    # rows up to the earliest checkpoint go to episodes.csv now; the rest stay pending
    h = min(parts.horizons)
    merged_rows = []
    for w in range(W):
        keep = [(it, w, i, line) for i, (it, line) in enumerate(parts.pending[w]) if it <= h]
        merger.pending[w] = parts.pending[w][len(keep):]
        merged_rows += keep
    merged_rows.sort()
    merger.open([line for *_, line in merged_rows])
    del merged_rows
    t0 = time.perf_counter()
    todo = [w for w in range(W) if not parts.finished[w]]
    try:
        if W == 1:
            if todo:
                _worker_loop(worker_dir(out, 0), cfg, 0, blocks[0], resume, merger.handle)
        else:
            _run_workers(out, cfg, blocks, todo, resume, merger)
        merger.flush()
    finally:
        merger.close()
    stats = [s for s in merger.stats if s is not None]
    wall = time.perf_counter() - t0
    return dict(already_complete=not todo, episodes=sum(s["episodes"] for s in stats),
                env_steps=sum(s["env_steps"] for s in stats),
                updates=sum(s["updates"] for s in stats), wall_s=wall,
                elapsed_s=max([s["elapsed_s"] for s in stats], default=wall), workers=W)


def train_or_resume(run_dir: Path, cfg: dict) -> dict:
    """Train the run ``cfg`` in ``run_dir``, continuing it if it was started there (a run
    there with other options is refused); returns ``train_run``'s summary."""
    run_dir = Path(run_dir)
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


class _Parts:
    """What the workers' folders hold when a run resumes: each worker's rows since the
    start (step index, line), the step of its checkpoint (inf once finished), whether
    it finished, and a finished worker's totals (it does not run again)."""

    def __init__(self, pending, horizons, finished, stats):
        self.pending, self.horizons, self.finished, self.stats = pending, horizons, finished, stats

    @classmethod
    def empty(cls, W: int) -> "_Parts":
        return cls([[] for _ in range(W)], [-1] * W, [False] * W, [None] * W)


def _resume_parts(out: Path, cfg: dict, blocks: list[list[int]]) -> _Parts:
    """Validate every checkpoint first, then cut each part file back to its checkpoint
    and read its rows."""
    parts = _Parts.empty(len(blocks))
    run = RunConfig.from_dict(cfg)
    states = []
    for w, seeds in enumerate(blocks):
        p = worker_dir(out, w) / CHECKPOINT
        states.append(_worker_checkpoint_ok(p, cfg, seeds) if p.exists() else None)
    for w, st in enumerate(states):
        part = worker_dir(out, w) / PART
        size = part.stat().st_size if part.exists() else -1
        if st is not None and size < st["csv_bytes"]:
            raise CheckpointError(f"{str(part)!r} is shorter than its checkpoint records "
                                  f"({size} < {st['csv_bytes']} bytes): cannot resume")
    for w, st in enumerate(states):
        if st is None:
            continue
        part = worker_dir(out, w) / PART
        os.truncate(part, st["csv_bytes"])
        with open(part) as f:
            next(f)
            for line in f:
                it, rest = line.split(",", 1)
                parts.pending[w].append((int(it), rest))
        tr = st["trainer"]
        done = not playing(tr["episodes_done"], tr["env_steps"], run.episodes,
                           run.max_env_steps).any()
        parts.finished[w] = done
        if done:
            parts.stats[w] = progress_stats(tr["episodes_done"], tr["env_steps"], tr["updates"],
                                            run.learner, 0.0, st["elapsed"], True)
        parts.horizons[w] = math.inf if done else int(tr["iteration"]) - 1
    return parts


def _run_workers(out: Path, cfg: dict, blocks, todo, resume: bool, merger: _Merger) -> None:
    import multiprocessing as mp
    from multiprocessing.connection import wait

    ctx = mp.get_context("spawn")
    threads = RunConfig.from_dict(cfg).threads
    procs, pipes, conns = {}, {}, {}
    for w in todo:
        parent_end, child_end = ctx.Pipe(duplex=False)
        p = ctx.Process(target=_worker_entry, daemon=True,
                        args=(str(worker_dir(out, w)), cfg, w, blocks[w], resume, child_end,
                              threads))
        p.start()
        child_end.close()
        procs[w], pipes[w], conns[parent_end] = p, parent_end, w
    try:
        with sigterm_interrupts():  # this process only merges
            while conns:
                for c in wait(list(conns), timeout=5.0):
                    w = conns[c]
                    try:
                        msg = c.recv()
                    except EOFError:
                        del conns[c]
                        procs[w].join(5)
                        if merger.horizon[w] != math.inf:
                            raise RunError(f"worker {w} exited unexpectedly "
                                           f"(exit code {procs[w].exitcode})") from None
                        continue
                    merger.handle(msg)
    finally:
        for p in procs.values():
            if p.is_alive():
                p.terminate()  # SIGTERM: the worker checkpoints, then exits
        # reading their pipes meanwhile: a worker blocked sending rows never checkpoints
        wait_or_kill([(procs[w], pipes[w]) for w in procs])
