"""Test-wide settings and fixtures."""

import pytest
import torch

# One torch thread, as `ffire train` runs (--threads 1): the learners' matrices are too
# small for threads to pay, and in-process runs then round as the command-line ones do.
torch.set_num_threads(1)


@pytest.fixture
def start_cli():
    """The :func:`start_cli_process` function."""
    return start_cli_process


def start_cli_process(*args, own_group: bool = False, stderr=None):
    """``python -m baselines.cli ARGS`` as a child process (stdout discarded).

    ``own_group``: in a process group of its own with SIGINT at its default, as a
    terminal runs a command, so that ``os.killpg(proc.pid, SIGINT)`` is a Ctrl-C.
    """
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    extra = dict(start_new_session=True,
                 preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL)) \
        if own_group else {}
    return subprocess.Popen([sys.executable, "-m", "baselines.cli", *map(str, args)], cwd=root,
                            env=dict(os.environ, PYTHONPATH=str(root)),
                            stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL if stderr is None else stderr, **extra)
