"""Signals: how a run stops without losing its work, and dies with its parent.

SIGINT (Ctrl-C) and SIGTERM stop a training process between two steps
(:func:`stop_requests`), so that it can write a checkpoint first; a process that only
supervises trainers turns SIGTERM into ``KeyboardInterrupt`` (:func:`sigterm_interrupts`)
so that its cleanup stops them the same way. :func:`set_parent_death_signal` makes a
worker die with its parent, even when the parent is killed outright.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager


def set_parent_death_signal() -> None:
    """Linux: have the kernel kill this worker when its parent dies (even by SIGKILL)."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except Exception:  # pragma: no cover - not Linux
        pass


@contextmanager
def stop_requests():
    """Within: SIGINT and SIGTERM are recorded in the yielded list instead of acting.

    The training loop looks at the list between steps: a signal that interrupted a step
    would leave no consistent state to checkpoint. A signal the process was told to
    ignore (a shell's background job ignores SIGINT) stays ignored; off the main thread,
    where Python cannot take signals, nothing changes.
    """
    requested: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield requested
        return
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(sig) is not signal.SIG_IGN:
            previous[sig] = signal.signal(sig, lambda signum, frame: requested.append(signum))
    try:
        yield requested
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextmanager
def sigterm_interrupts():
    """Within: SIGTERM raises ``KeyboardInterrupt`` as Ctrl-C does.

    For a process that only supervises trainers: its cleanup then asks them to
    checkpoint and waits for them, where SIGTERM's default would kill it at once and its
    trainers with it (they die with their parent). Off the main thread: no change.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
