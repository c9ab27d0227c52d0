"""The job runner of both suites (``ffire reproduce``, ``ffire benchmark``): where the
jobs run (:class:`LocalBackend`, :class:`RayBackend`), the wall clock of an invocation
(:class:`WallClock`) and the loop that waits for them (:func:`drive`); and
:func:`wait_or_kill`, how a parent waits for its child processes, shared with the
trainer's workers (:mod:`baselines.runs.workers`).

A job is a picklable function of picklable arguments that returns a result dict; an
item of a runner is anything with a ``name`` (a paper setting, a benchmark cell).
"""

from __future__ import annotations

import multiprocessing
import time
import traceback
from multiprocessing import connection as mp_connection
from pathlib import Path

from baselines.runs.checkpoint import write_json_atomic
from baselines.runs.signals import set_parent_death_signal, sigterm_interrupts

CHECKPOINT_WAIT_S = 300.0  # a stopped trainer's last checkpoint (14x14: ~2 GB of replay)
WALL_RECORD_EVERY_S = 60.0  # how often the spec file's wall time of this invocation is updated
WALL_KEY = "wall_s_invocations"  # the spec file's wall times, one entry per invocation
OLD_WALL_KEYS = ("wall_s_sessions",)  # its name in files written before


# --------------------------------------------------------------------------------------
# child processes
# --------------------------------------------------------------------------------------
def wait_or_kill(children, timeout_s: float = CHECKPOINT_WAIT_S) -> None:
    """Wait for each ``(process, its pipe to this one)`` of ``children`` to exit, up to
    ``timeout_s`` for all of them together, then kill those left; closes the pipes.

    What a child still sends meanwhile is read and discarded: a child blocked writing
    to a full pipe that nobody reads would never reach its exit (a stopped trainer's
    last rows, before its checkpoint)."""
    deadline = time.monotonic() + timeout_s
    for proc, conn in children:
        open_conn = conn
        while proc.exitcode is None:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            waitables = [proc.sentinel] + ([open_conn] if open_conn is not None else [])
            if open_conn is not None and open_conn in mp_connection.wait(waitables, left):
                if not _discard_messages(open_conn):
                    open_conn = None  # the child closed its end: wait for its exit alone
            proc.join(0)
        if proc.exitcode is None:
            proc.kill()
        proc.join()
        if conn is not None:
            conn.close()


def _discard_messages(conn) -> bool:
    """Read what ``conn`` holds; False once its other end is closed."""
    try:
        while conn.poll():
            conn.recv()
    except (EOFError, OSError):
        return False
    return True


# --------------------------------------------------------------------------------------
# backends: where the jobs run
# --------------------------------------------------------------------------------------
class LocalBackend:
    """``jobs`` jobs at once, each in a fresh process of its own that dies with this
    one (a killed suite must not leave trainers behind that a restarted suite would race
    for the same run folders).

    Not a process pool: stopping a pool means signalling its idle workers too, and an
    idle worker waits for work holding the pool's queue lock; killed, it takes the lock
    with it, and the stopped jobs' workers then hang on it instead of exiting."""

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
        # not a daemon: a job may start its own worker processes; it dies with this
        # process all the same (set_parent_death_signal)
        proc = self.ctx.Process(target=_run_job, args=(child_end, self.job, self.args(item)))
        proc.start()
        child_end.close()
        self.running[conn], self.procs[conn] = item, proc

    def stop(self) -> None:
        """SIGTERM to the running jobs: each checkpoints where it is and stops
        (:func:`baselines.runs.signals.stop_requests`)."""
        for proc in self.procs.values():
            if proc.is_alive():
                proc.terminate()

    def close(self) -> None:
        """Wait for the processes left (stopped ones write their checkpoints first)."""
        wait_or_kill([(proc, conn) for conn, proc in self.procs.items()])
        self.running.clear()
        self.procs.clear()


def _run_job(conn, job, args) -> None:  # pragma: no cover - runs in the child
    """A job's process: ``job(*args)``, its result or its error sent back."""
    set_parent_death_signal()
    try:
        reply = (job(*args), None, None)
    except BaseException as e:  # a stopped job's KeyboardInterrupt too
        reply = (None, e, traceback.format_exc())
    try:
        conn.send(reply)
    except Exception as e:  # an error that does not pickle still reaches the parent
        conn.send((None, RuntimeError(f"{reply[1]!r} (unpicklable: {e})"), reply[2]))


class _ChildTraceback(Exception):
    """The traceback of an error raised in a job's process, chained to it."""

    def __str__(self) -> str:
        return "\n" + self.args[0]


class RayBackend:
    """Every job submitted at once as a Ray task; Ray schedules them by their CPUs."""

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


def make_backend(backend: str, job, todo: list, args, *, jobs: int, cpus: int,
                 ray_address: str | None):
    """The runner of ``todo``: ``"local"`` (``jobs`` processes at once) or ``"ray"``
    (each task asking for ``cpus`` CPUs)."""
    if backend == "ray":
        return RayBackend(job, todo, args, cpus, ray_address)
    if backend == "local":
        return LocalBackend(job, todo, args, jobs)
    raise ValueError(f"unknown backend {backend!r}; choose from ('local', 'ray')")


# --------------------------------------------------------------------------------------
# the wall clock and the loop
# --------------------------------------------------------------------------------------
def wall_times(spec: dict) -> list[float]:
    """The wall time of every invocation a spec file records (either key's spelling)."""
    for key in (WALL_KEY, *OLD_WALL_KEYS):
        if spec.get(key):
            return list(spec[key])
    return []


class WallClock:
    """This invocation's wall time in the spec file (grid.json, benchmark.json),
    rewritten as the jobs go so that a killed invocation still counts (:data:`WALL_KEY`:
    one entry per invocation)."""

    def __init__(self, path: Path, spec: dict):
        self.path = path
        self.earlier = wall_times(spec)
        self.spec = {k: v for k, v in spec.items() if k not in (WALL_KEY, *OLD_WALL_KEYS)}
        self.t0 = self.last = time.perf_counter()
        write_json_atomic(path, dict(self.spec, **({WALL_KEY: self.earlier} if self.earlier else {})))

    def record(self) -> None:
        write_json_atomic(self.path, dict(self.spec, **{WALL_KEY: self.earlier + [
            round(time.perf_counter() - self.t0, 1)]}))
        self.last = time.perf_counter()

    def tick(self) -> None:
        if time.perf_counter() - self.last >= WALL_RECORD_EVERY_S:
            self.record()


def drive(runner, clock: WallClock, progress: bool, *, unit: str, total: int, items: int,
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
        # for them; each writes a checkpoint and resumes from it when the suite runs again
        runner.stop()
        raise
    finally:
        bar.close()
