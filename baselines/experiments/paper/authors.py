"""The authors' logged runs as compact results, and each of our settings held against them.

Their repository logs every episode of every run (``Logs/10-sized``, ``Logs/14-sized``:
:func:`~baselines.experiments.paper.early.read_authors_logs`). :func:`derive` turns them
into one small file per setting, ``N<n>_d<demos>_<algo>.json`` (format
``ffire-authors-runs``), in the compact form of our own results: each run's mean return
over its last 2500 episodes (``final_mean``) and its 50-episode block means (``curve``),
so the report and Fig. 4 read both alike and rebuild without their repository.

:func:`against_authors` compares our seeds' final means with their runs' by a two-sided
Mann–Whitney U test; :func:`printed_vs_logged` says whether the paper's printed mean is
their logs' mean (the paper drops the decimals: 221.x is printed 221, −40.x is −40).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from baselines.experiments.paper import published
from baselines.experiments.paper.early import compare, read_authors_logs
from baselines.experiments.suite import json_files

FORMAT = "ffire-authors-runs"
LOG_FOLDERS = {10: "10-sized", 14: "14-sized"}  # grid size -> the folder under their Logs/
CURVE_BLOCK = 50  # episodes per stored block mean, as our compact results


def setting_name(n: int, demos: int, algo: str) -> str:
    return f"N{n}_d{demos}_{algo}"


def compact(returns: list[np.ndarray], *, last: int = published.LAST,
            block: int = CURVE_BLOCK) -> dict:
    """One setting's runs (per-episode returns, one array per run) in compact form."""
    lengths = {len(r) for r in returns}
    if len(lengths) != 1:
        raise ValueError(f"the runs hold different numbers of episodes: {sorted(lengths)}")
    episodes = lengths.pop()
    if episodes < last or episodes % block:
        raise ValueError(f"runs of {episodes} episodes: need at least {last}, "
                         f"in whole blocks of {block}")
    runs = np.stack(returns)
    curve = runs.reshape(len(returns), -1, block).mean(axis=2)
    return dict(runs=len(returns), episodes=episodes, last=last, curve_block=block,
                final_mean=[round(float(x), 3) for x in runs[:, -last:].mean(axis=1)],
                curve=np.round(curve, 1).tolist())


def derive(logs_root, out) -> list[Path]:
    """Write the compact file of every setting their ``logs_root`` (their ``Logs/``)
    holds into ``out``; returns the paths written."""
    logs_root, out = Path(logs_root), Path(out)
    written = []
    for n, sub in LOG_FOLDERS.items():
        folder = logs_root / sub
        if not folder.is_dir():
            raise ValueError(f"{folder}: not found (pass the authors' Logs/ folder, which "
                             f"holds {', '.join(LOG_FOLDERS.values())})")
        for (grid, demos, algo), returns in sorted(read_authors_logs(folder).items()):
            name = setting_name(grid, demos, algo)
            result = dict(format=FORMAT, setting=name, grid_size=grid, demos=demos, algo=algo,
                          source=f"Logs/{sub}", **compact(returns))
            out.mkdir(parents=True, exist_ok=True)
            path = out / f"{name}.json"
            path.write_text(json.dumps(result, separators=(",", ":")) + "\n")
            written.append(path)
    return written


def load(folder) -> dict[str, dict]:
    """{setting: compact result} of a folder :func:`derive` wrote."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: no folder of the authors' runs (derive it with "
                         f"`ffire authors --logs THEIR_REPO/Logs --out {folder}`)")
    out = {}
    for path, r in json_files(folder, "N*_d*_*.json", "a file of the authors' runs"):
        if not isinstance(r, dict) or r.get("format") != FORMAT:
            raise ValueError(f"{path}: not a file of the authors' runs (format "
                             f"{r.get('format') if isinstance(r, dict) else None!r}, "
                             f"not {FORMAT!r})")
        out[r["setting"]] = r
    return out


def missing_settings(authors: dict[str, dict]) -> list[str]:
    """The settings of the paper's tables that the authors' logs lack."""
    return [setting_name(*c) for c in published.settings() if setting_name(*c) not in authors]


def against_authors(ours: dict, theirs: dict) -> dict:
    """Our seeds against their runs: both means, their sd, the two-sided Mann–Whitney p."""
    if ours["last"] != theirs["last"]:
        raise ValueError(f"{ours['setting']}: ours averages the last {ours['last']} episodes, "
                         f"theirs the last {theirs['last']}")
    c = compare(np.asarray(ours["final_mean"]), np.asarray(theirs["final_mean"]))
    return dict(c, sd_theirs=float(np.std(theirs["final_mean"], ddof=1)))


def printed_vs_logged(printed: float, logged: float) -> bool:
    """Whether the paper's printed mean is the logs' mean with its decimals dropped."""
    return printed == math.trunc(logged)
