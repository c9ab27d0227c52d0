"""A training run on disk: its folder layout and its ``config.json``.

An ``ffire train --out DIR`` folder holds:

* ``config.json``: everything needed to reproduce the run (rules, learner config,
  seeds, demonstrations, workers, version, command line),
  :class:`baselines.runs.config.RunConfig`;
* ``episodes.csv``: one row per episode of every run, ``seed,episode,return,length,died,contained``,
  in the order the episodes ended (within one environment step, by seed), whatever
  the number of workers;
* ``workers/w<i>/checkpoint.pt``: worker i's whole training state (networks, target
  networks, Adam moments and step counts, replay contents, random streams, every
  FireCore array incl. its rng state, counters, and the length of its part CSV),
  written atomically (temporary file + ``os.replace``) every ``--checkpoint-every``
  episodes of its slowest run and at the end; ``workers/w<i>/part.csv``: its rows,
  with the step index in front (the parent merges the parts in step order).

Worker i trains the i-th contiguous block of the run's seeds (:func:`worker_seeds`);
:mod:`baselines.runs.workers` writes the folder, :mod:`baselines.experiments.evaluate`
reads it.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from baselines.learning.config import LearnerConfig
from ffire_marl.config import FireConfig

CHECKPOINT = "checkpoint.pt"
PART = "part.csv"
CONFIG = "config.json"
EPISODES_CSV = "episodes.csv"  # the file (not a count of episodes)
EPISODE_COLUMNS = ("seed", "episode", "return", "length", "died", "contained")  # episodes.csv's
RUN_FORMAT = "ffire-train-run"
# config.json keys that do not change the results (ignored when comparing runs)
NON_IDENTITY_KEYS = ("checkpoint_every", "threads", "command", "version")


class RunError(Exception):
    """A user-facing error of a training run: bad input, an unusable output folder, run
    config or checkpoint. (:class:`baselines.learning.trainer.TrainerError` is the
    trainer's own: options it cannot train with; the run turns it into this.)"""


def identity(cfg: dict) -> dict:
    """The part of a run config that determines the results. The rule and learner
    configs are read back through their dataclasses, so a field that a config written
    before the field existed lacks counts as its default."""
    out = {k: v for k, v in cfg.items() if k not in NON_IDENTITY_KEYS}
    if isinstance(out.get("demos"), dict):
        out["demos"] = {k: v for k, v in out["demos"].items() if k != "file"}
    try:
        if "fire_config" in out:
            out["fire_config"] = FireConfig.from_dict(out["fire_config"]).to_dict()
        if "learner" in out:
            out["learner"] = LearnerConfig.from_dict(out["learner"]).to_dict()
    except (TypeError, ValueError) as e:
        raise RunError(f"a run config that cannot be read: {e}") from None
    return out


def config_diff(a: dict, b: dict, prefix: str = "") -> list[str]:
    """Human-readable differences between two (nested) config dicts."""
    diffs = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k, "<missing>"), b.get(k, "<missing>")
        if isinstance(va, dict) and isinstance(vb, dict):
            diffs += config_diff(va, vb, f"{prefix}{k}.")
        elif va != vb:
            diffs.append(f"{prefix}{k}: {va!r} != {vb!r}")
    return diffs


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def read_run_config(run_dir: Path, context: str = "") -> dict:
    """The ``config.json`` of the training run in ``run_dir``, or RunError saying why not."""
    cfg_path = Path(run_dir) / CONFIG
    if not cfg_path.exists():
        raise RunError(f"{context}{str(run_dir)!r} holds no training run ({CONFIG} missing)")
    try:
        cfg = json.loads(cfg_path.read_text())
        if cfg.get("format") != RUN_FORMAT:
            raise ValueError("not an ffire training run config")
    except (ValueError, OSError) as e:
        raise RunError(f"{str(cfg_path)!r} is unreadable: {e}") from None
    return cfg


def worker_seeds(cfg: dict) -> list[list[int]]:
    """The seeds of each worker process: contiguous blocks of the run's seeds."""
    seeds = list(cfg["seeds"])
    return [list(map(int, b)) for b in np.array_split(np.array(seeds, np.int64), cfg["workers"])
            if len(b)]


def worker_dir(out: Path, w: int) -> Path:
    return Path(out) / "workers" / f"w{w}"
