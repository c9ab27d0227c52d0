"""A training run killed at an exact point: past a worker's checkpoint.

``python tests/kill_point.py W ffire-args...`` runs ``ffire train ...`` and SIGKILLs
its own process as soon as ``episodes.csv`` holds a row of worker ``W`` that ``W``'s
checkpoint does not: the rows a resume must cut back. The check runs in the process
that writes the rows, right after each write, so the kill cannot come too late; a test
that polls for the point from outside misses it when the run outpaces the poll (a
loaded machine). If the point never comes the run ends normally, with exit status 0.
"""

from __future__ import annotations

import functools
import os
import signal
import sys
from pathlib import Path

from baselines.runs.folder import CHECKPOINT, EPISODES_CSV, worker_dir


def past_the_checkpoint(run: Path, w: int) -> bool:
    """Whether ``run``'s episodes.csv holds a row of worker ``w`` that the worker's
    checkpoint does not (resuming must cut it back)."""
    ckpt = worker_dir(run, w) / CHECKPOINT
    if not ckpt.exists():
        return False
    state = _checkpointed(ckpt, ckpt.stat().st_mtime_ns)
    seeds = {str(s) for s in state["seeds"]}
    rows = (run / EPISODES_CSV).read_text().splitlines()[1:]
    return sum(row.split(",")[0] in seeds for row in rows) > sum(state["episodes_done"])


@functools.lru_cache(maxsize=1)  # the latest version only: a state holds the replay
def _checkpointed(ckpt: Path, mtime_ns: int) -> dict:
    """The trainer's state in ``ckpt`` as of ``mtime_ns`` (read once per version)."""
    from baselines.runs.checkpoint import load_checkpoint

    return load_checkpoint(ckpt)["trainer"]


def main(argv: list[str]) -> int:
    from baselines import cli
    from baselines.runs import workers

    w, args = int(argv[0]), argv[1:]
    run = Path(args[args.index("--out") + 1])
    write = workers._Merger.flush

    def write_then_check(merger) -> None:
        write(merger)
        if past_the_checkpoint(run, w):
            os.kill(os.getpid(), signal.SIGKILL)

    workers._Merger.flush = write_then_check
    return cli.main(args)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
