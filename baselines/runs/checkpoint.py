"""Training checkpoints: atomic save, load with clear errors.

A checkpoint is one ``torch.save`` file of a nested dict (its ``format`` and
``format_version`` say what it is); numpy arrays travel as tensors with their dtype,
so loading needs no pickle (``weights_only=True``). A missing, truncated, corrupt or
foreign file raises :class:`CheckpointError`, a :class:`~baselines.runs.folder.RunError`
that names the file. :func:`write_json_atomic` replaces a JSON file atomically too
(temporary file + ``os.replace``, without the fsync): ``config.json``, the experiments'
results.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch

from baselines.formats import check_header
from baselines.runs.folder import RunError

CHECKPOINT_FORMAT = "ffire-train-checkpoint"
CHECKPOINT_VERSION = 1


class CheckpointError(RunError):
    pass


def _pack(obj):
    # no copies: the packed tree is saved at once, and a copy of a 14x14 run's unbounded
    # replay (GBs) on top of the state's own snapshot is what runs out of memory
    if isinstance(obj, np.ndarray):
        arr = np.ascontiguousarray(obj)
        dt = arr.dtype.str
        if arr.dtype == np.uint64:
            arr = arr.view(np.int64)
        if not arr.flags.writeable:  # torch.from_numpy wants a writable array
            arr = arr.copy()
        return {"__ndarray__": torch.from_numpy(arr), "dtype": dt}
    if isinstance(obj, dict):
        return {k: _pack(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_pack(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _unpack(obj):
    if isinstance(obj, dict):
        if "__ndarray__" in obj:
            arr = obj["__ndarray__"].numpy()
            dt = np.dtype(obj["dtype"])
            return arr.view(dt) if dt == np.uint64 else arr.astype(dt, copy=False)
        return {k: _unpack(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_unpack(v) for v in obj]
    return obj


def save_checkpoint(path: Path, state: dict) -> None:
    """Write ``state`` to ``path`` atomically (temporary file, fsync, ``os.replace``)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        torch.save(_pack(state), f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load_checkpoint(path: Path) -> dict:
    """Read a checkpoint; a missing, truncated or corrupt file raises CheckpointError."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist")
    try:
        raw = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch/zip/pickle internals: report the file, not the trace
        raise CheckpointError(f"checkpoint {str(path)!r} is corrupt or truncated and cannot be "
                              f"read ({type(e).__name__}: {str(e).splitlines()[0][:200]})") from None
    check_header(raw, path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, "training checkpoint",
                 CheckpointError)
    try:
        return _unpack(raw)
    except Exception as e:
        raise CheckpointError(f"checkpoint {str(path)!r} is corrupt ({type(e).__name__}: {e})") from None


def write_json_atomic(path: Path, obj: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2) + "\n")
    os.replace(tmp, path)
