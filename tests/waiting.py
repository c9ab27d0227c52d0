"""Waiting in tests: for the event a test means, with a deadline, never for a fixed time.

A test that sleeps and then looks passes or fails by the machine's speed; one that
waits fails only when the event never comes, and says which. "Nothing more happens"
is made observable the same way: wait until every process that could still act has
exited (:func:`descendants`, :func:`running`) and none holds the folder it would write
(:func:`holding`). Processes are read from ``/proc`` (Linux) and told apart by pid and
start time, since a pid can be reused.
"""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path
from typing import Callable, NamedTuple

POLL_S = 0.02


def wait_for(condition: Callable[[], object], timeout: float, what: str) -> None:
    """Return as soon as ``condition()`` is true; fail after ``timeout`` seconds saying
    that ``what`` never happened."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(POLL_S)


class Proc(NamedTuple):
    """A process: its pid and its start time (clock ticks after boot)."""

    pid: int
    start: int


def _stat(pid: int | str) -> list[str] | None:
    """``/proc/PID/stat`` from its third field (the state) on; None once it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text[text.rindex(")") + 2:].split()  # the name, in parentheses, may hold spaces


def _live(fields: list[str] | None) -> bool:
    return fields is not None and fields[0] not in ("Z", "X")  # a zombie runs no code


def _start(fields: list[str]) -> int:
    return int(fields[19])  # field 22 of proc(5)


def alive(proc: Proc) -> bool:
    fields = _stat(proc.pid)
    return _live(fields) and _start(fields) == proc.start


def running(procs: set[Proc]) -> set[Proc]:
    """Those of ``procs`` still running."""
    return {p for p in procs if alive(p)}


def _pids() -> list[int]:
    return [int(entry) for entry in os.listdir("/proc") if entry.isdigit()]


def descendants(pid: int) -> set[Proc]:
    """Every live process below ``pid`` (children, theirs, ...)."""
    children: dict[int, list[Proc]] = {}
    for child in _pids():
        fields = _stat(child)
        if _live(fields):
            children.setdefault(int(fields[1]), []).append(Proc(child, _start(fields)))
    found, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.add(child)
            todo.append(child.pid)
    return found


def holding(folder: Path) -> set[Proc]:
    """The live processes with a file under ``folder`` open (or it as their working
    directory): those that could still write there."""
    inside = str(Path(folder).resolve()) + os.sep
    found = set()
    for pid in _pids():
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:  # gone meanwhile, or not ours to read
            continue
        links = [_readlink(f"/proc/{pid}/cwd")] + [_readlink(f"/proc/{pid}/fd/{fd}") for fd in fds]
        fields = _stat(pid)
        if _live(fields) and any((link + os.sep).startswith(inside) for link in links):
            found.add(Proc(pid, _start(fields)))
    return found


def _readlink(path: str) -> str:
    try:
        return os.readlink(path)
    except OSError:  # a file closed meanwhile
        return ""


def wait_for_exit(proc: subprocess.Popen, timeout: float, what: str) -> set[Proc]:
    """Wait for ``proc`` to exit; returns the processes below it seen meanwhile (a child
    started after a stop was asked for is one of them)."""
    seen: set[Proc] = set()

    def exited() -> bool:
        seen.update(descendants(proc.pid))
        return proc.poll() is not None

    wait_for(exited, timeout, what)
    return seen
