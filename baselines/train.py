"""``ffire train``: train one of the four learners over R seeds at once (SPEC §3).

The R runs of a setting are stacked: one ``FireCore`` with R environments (env r is
run r's), one stacked network/target/Adam (:mod:`baselines.learner`), one stacked
replay (:mod:`baselines.replay`, one buffer per run) and one random stream per run. All
runs step together; a run whose episode ends is reset alone, and a run that has played
all its episodes stops (stops stepping, training and drawing random numbers) while the
others go on. Every run draws only from its own streams, all derived from its seed, so
run r's episodes do not depend on which other runs share the stack.

Per step, for every playing run: act (ε-greedy, batched over runs) -> env step ->
(SARSA: choose a' in s' now, with the same ε-greedy policy; it is the action taken
next) -> store (s, a, r, s', a', terminal) -> one minibatch update once the run's buffer
holds more than ``batch_size`` transitions -> target refresh every 20 steps.

Demonstrations: with ``--demos K`` each run generates its own K successful scripted
episodes (``baselines.demos.generate_demos``, seeded from the run seed), as the
authors' runs each collected their own; ``--demos-file F`` loads one file and prefills
every run with the same transitions.

Processes: the runs are split into ``--workers`` contiguous blocks of seeds (default
min(CPUs, 2): on this 2-core machine two processes with one torch thread each beat one
process with two threads), each trained by its own process as one stack; the parent
merges their episode rows. Float rounding of a batched matrix product can depend on
how many runs are stacked, so the number of workers is part of a run's identity (same
seeds *and* same workers -> byte-identical results).

Outputs in ``--out DIR``:

* ``config.json``: everything needed to reproduce the run (rules, learner config,
  seeds, demonstrations, workers, version, command line);
* ``episodes.csv``: one row per episode of every run, ``seed,episode,return,length,died,contained``,
  in the order the episodes ended (within one environment step, by seed), whatever
  the number of workers;
* ``workers/w<i>/checkpoint.pt``: worker i's whole training state (networks, target
  networks, Adam moments and step counts, replay contents, random streams, every
  FireCore array incl. its rng state, counters, and the length of its part CSV),
  written atomically (temporary file + ``os.replace``) every ``--checkpoint-every``
  episodes of its slowest run and at the end; ``workers/w<i>/part.csv``: its rows,
  with the step index in front (the parent merges the parts in step order).

``--resume`` continues a killed run from the checkpoints: every checkpoint is read and
checked first, then each part CSV is cut back to its checkpoint's length, episodes.csv
is rebuilt from the parts, and training goes on; the results are identical to an
uninterrupted run.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from baselines.learner import (ADAM_FORMULAS, ALGOS, EPSILON_SCHEDULES, TARGET_MODES,
                               TARGET_UNITS, LearnerConfig, StackedLearner)
from baselines.networks import N_ACTIONS
from baselines.replay import REPLAY_MODES, Batch, RunStreams, StackedReplay
from ffire_marl.config import FireConfig
from ffire_marl.core import FireCore

CSV_HEADER = "seed,episode,return,length,died,contained\n"
CHECKPOINT = "checkpoint.pt"
PART = "part.csv"
CONFIG = "config.json"
EPISODES = "episodes.csv"
CHECKPOINT_FORMAT = "ffire-train-checkpoint"
CHECKPOINT_VERSION = 1
RUN_FORMAT = "ffire-train-run"
# config.json keys that do not change the results (ignored when comparing runs)
NON_IDENTITY_KEYS = ("checkpoint_every", "threads", "command", "version")

# sub-stream tags: each run's seed is expanded into independent streams
_ENV, _AGENT, _INIT, _DEMOS = 1, 2, 3, 4


class TrainError(Exception):
    """A user-facing error (bad input, unusable output folder or checkpoint)."""


class CheckpointError(TrainError):
    pass


def derive_seed(seed: int, tag: int) -> int:
    """A 63-bit seed for sub-stream ``tag`` of run seed ``seed``."""
    ss = np.random.SeedSequence([int(seed) & (2**63 - 1), tag])
    return int(ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


# --------------------------------------------------------------------------------------
# run configuration
# --------------------------------------------------------------------------------------
def run_config(fire: FireConfig, learner: LearnerConfig, seeds: list[int], episodes: int,
               demos: dict, checkpoint_every: int = 500, threads: int = 1, workers: int = 1,
               command: list[str] | None = None) -> dict:
    """The ``config.json`` content of a training run."""
    from ffire_marl import __version__

    return {
        "format": RUN_FORMAT,
        "version": __version__,
        "algo": learner.algo,
        "fire_config": fire.to_dict(),
        "learner": learner.to_dict(),
        "seeds": [int(s) for s in seeds],
        "episodes": int(episodes),
        "demos": demos,
        "workers": int(min(workers, len(seeds))),
        "checkpoint_every": int(checkpoint_every),
        "threads": int(threads),
        "command": list(command) if command is not None else None,
    }


def identity(cfg: dict) -> dict:
    """The part of a run config that determines the results."""
    out = {k: v for k, v in cfg.items() if k not in NON_IDENTITY_KEYS}
    if isinstance(out.get("demos"), dict):
        out["demos"] = {k: v for k, v in out["demos"].items() if k != "file"}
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


# --------------------------------------------------------------------------------------
# checkpoint (de)serialisation: numpy arrays travel as tensors (safe weights_only load)
# --------------------------------------------------------------------------------------
def _pack(obj):
    if isinstance(obj, np.ndarray):
        arr = np.ascontiguousarray(obj)
        dt = arr.dtype.str
        if arr.dtype == np.uint64:
            arr = arr.view(np.int64)
        return {"__ndarray__": torch.from_numpy(arr.copy()), "dtype": dt}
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
    if not isinstance(raw, dict) or raw.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{str(path)!r} is not an ffire training checkpoint")
    if raw.get("format_version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{str(path)!r}: checkpoint format version "
                              f"{raw.get('format_version')!r}, this code reads {CHECKPOINT_VERSION}")
    try:
        return _unpack(raw)
    except Exception as e:
        raise CheckpointError(f"checkpoint {str(path)!r} is corrupt ({type(e).__name__}: {e})") from None


def _core_arrays(core: FireCore) -> dict[str, np.ndarray]:
    """Every numpy array a FireCore holds (its whole state, rng included)."""
    return {k: v for k, v in vars(core).items() if isinstance(v, np.ndarray)}


# --------------------------------------------------------------------------------------
# the trainer
# --------------------------------------------------------------------------------------
class Trainer:
    """R stacked runs of one learner configuration; see the module docstring."""

    def __init__(self, fire: FireConfig, learner: LearnerConfig, seeds: list[int], episodes: int,
                 demos=None):
        """``demos``: None, an int (episodes generated per run), or a Transitions object
        (the same transitions prefilled into every run)."""
        if fire.n_bulldozers != 1:
            raise TrainError("the learners are single-agent: n_bulldozers must be 1")
        self.fire, self.lcfg = fire, learner
        self.seeds = [int(s) for s in seeds]
        self.R = R = len(self.seeds)
        if R < 1:
            raise TrainError("at least one seed is needed")
        self.episodes = int(episodes)
        N, C = fire.grid_size, fire.n_planes
        self.D = C * N * N
        self.sarsa = learner.target_rule == "sarsa"

        self.core = FireCore(fire, num_envs=R)
        self.core.seed_each([derive_seed(s, _ENV) for s in self.seeds])
        self.learner = StackedLearner(learner, R, self.D,
                                      init_seeds=[[s & (2**63 - 1), _INIT] for s in self.seeds])
        self.replay = StackedReplay(R, self.D, learner.replay_capacity, learner.replay_mode)
        self.streams = RunStreams([[s & (2**63 - 1), _AGENT] for s in self.seeds])
        self.batch = Batch(R, learner.batch_size, self.D)
        self._prefill(demos)

        self.iteration = 0
        self.episodes_done = np.zeros(R, np.int64)
        self.env_steps = np.zeros(R, np.int64)
        self.ep_return = np.zeros(R, np.float64)
        self.ep_len = np.zeros(R, np.int64)
        self.ep_died = np.zeros(R, np.bool_)
        self.act = np.zeros(R, np.int64)
        self.started = False
        self.updates = 0
        self._obs = np.zeros((R, 1, C, N, N), np.int8)
        self._next_obs = np.zeros((R, 1, C, N, N), np.int8)
        self._a2 = np.zeros(R, np.int64)
        self._x = torch.zeros(R, 1, self.D)

    def _prefill(self, demos) -> None:
        self.demo_transitions = np.zeros(self.R, np.int64)
        if demos is None or (isinstance(demos, (int, np.integer)) and demos == 0):
            return
        if isinstance(demos, (int, np.integer)):
            from baselines.demos import generate_demos

            for r, s in enumerate(self.seeds):
                tr = generate_demos(self.fire, int(demos), seed=derive_seed(s, _DEMOS))
                self._prefill_run(r, tr)
        else:
            for r in range(self.R):
                self._prefill_run(r, demos)

    def _prefill_run(self, r: int, tr) -> None:
        self.replay.prefill(r, tr.obs, tr.actions, tr.rewards, tr.next_obs, tr.next_actions,
                            tr.dones)
        self.demo_transitions[r] = len(tr.actions)

    # -- acting ----------------------------------------------------------------------------
    def _select(self, obs: np.ndarray, mask: np.ndarray, out: np.ndarray) -> np.ndarray:
        """ε-greedy actions of the runs in ``mask`` for observations ``obs`` (R,1,C,N,N)."""
        self._x.copy_(torch.from_numpy(obs.reshape(self.R, 1, self.D)))
        greedy = self.learner.greedy(self._x)[:, 0]
        eps = self.lcfg.epsilon(self.episodes_done)
        return self.streams.eps_greedy(greedy, eps, mask, out, N_ACTIONS)

    def start(self) -> None:
        self.core.reset()
        self.core.observe(self._obs)
        self._select(self._obs, self.active, self.act)
        self.started = True

    @property
    def active(self) -> np.ndarray:
        return self.episodes_done < self.episodes

    @property
    def finished(self) -> bool:
        return bool(np.all(self.episodes_done >= self.episodes))

    def step(self) -> list[tuple[int, int, float, int, bool, bool]]:
        """One environment step of every playing run; returns the episodes that ended
        as (run, episode, return, length, died, contained)."""
        if not self.started:
            self.start()
        cfg = self.lcfg
        active = self.active
        core = self.core
        res = core.step(self.act.reshape(self.R, 1))
        rew = res.rewards[:, 0]
        self.ep_return[active] += rew[active]
        self.ep_len[active] += 1
        self.env_steps[active] += 1
        self.ep_died[active] |= res.died[active, 0]
        core.observe(self._next_obs)
        term = res.terminated
        done = term | res.truncated
        a2 = self._a2
        a2[:] = 0
        if self.sarsa:  # a' is chosen now (before this step's update), as the authors did
            self._select(self._next_obs, active & ~term, a2)
        self.replay.add(active, self._obs, self.act, rew.astype(np.float32), self._next_obs,
                        a2, term)
        train = active & (self.replay.sizes() > cfg.batch_size)
        if train.any():
            self.replay.sample_into(self.streams, train, self.batch)
            self.learner.update(self.batch, train)
            self.updates += int(train.sum())
        if cfg.target_update_unit == "steps":
            refresh = active & (self.env_steps % cfg.target_update == 0)
            if refresh.any():
                self.learner.refresh_target(refresh)

        ended_runs = np.flatnonzero(active & done)
        ended = []
        for r in ended_runs:
            ended.append((int(r), int(self.episodes_done[r]), float(self.ep_return[r]),
                          int(self.ep_len[r]), bool(self.ep_died[r]), bool(core.contained[r])))
        reset = np.zeros(self.R, np.bool_)
        if len(ended_runs):
            self.episodes_done[ended_runs] += 1
            self.ep_return[ended_runs] = 0.0
            self.ep_len[ended_runs] = 0
            self.ep_died[ended_runs] = False
            if cfg.target_update_unit == "episodes":
                refresh = np.zeros(self.R, np.bool_)
                refresh[ended_runs] = self.episodes_done[ended_runs] % cfg.target_update == 0
                if refresh.any():
                    self.learner.refresh_target(refresh)
            reset[ended_runs] = self.episodes_done[ended_runs] < self.episodes
            if reset.any():
                core.reset(reset)
            core.observe(self._obs)
        else:
            self._obs, self._next_obs = self._next_obs, self._obs
        playing = self.active
        if self.sarsa:
            self.act[:] = a2
            if reset.any():
                self._select(self._obs, reset, self.act)
        else:
            self._select(self._obs, playing, self.act)
        self.iteration += 1
        return ended

    # -- state -----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return dict(
            seeds=list(self.seeds), episodes=self.episodes, iteration=self.iteration,
            started=self.started, updates=self.updates,
            episodes_done=self.episodes_done.copy(), env_steps=self.env_steps.copy(),
            ep_return=self.ep_return.copy(), ep_len=self.ep_len.copy(),
            ep_died=self.ep_died.copy(), act=self.act.copy(), obs=self._obs.copy(),
            demo_transitions=self.demo_transitions.copy(),
            learner=self.learner.state_dict(), replay=self.replay.state_dict(),
            streams=self.streams.state.copy(),
            core={k: v.copy() for k, v in _core_arrays(self.core).items()},
        )

    def load_state_dict(self, d: dict) -> None:
        if list(d["seeds"]) != self.seeds or int(d["episodes"]) != self.episodes:
            raise CheckpointError("checkpoint was written for other seeds or episode count")
        self.iteration = int(d["iteration"])
        self.started = bool(d["started"])
        self.updates = int(d["updates"])
        for k in ("episodes_done", "env_steps", "ep_return", "ep_len", "ep_died", "act",
                  "demo_transitions"):
            getattr(self, k)[:] = d[k]
        self._obs[:] = d["obs"]
        self.learner.load_state_dict(d["learner"])
        self.replay.load_state_dict(d["replay"])
        self.streams.state[:] = d["streams"]
        arrays = _core_arrays(self.core)
        for k, v in d["core"].items():
            if k not in arrays or arrays[k].shape != v.shape:
                raise CheckpointError(f"checkpoint core array {k!r} does not fit this core")
            np.copyto(arrays[k], v)


# --------------------------------------------------------------------------------------
# a training run on disk
# --------------------------------------------------------------------------------------
def format_row(seed: int, episode: int, ret: float, length: int, died: bool, contained: bool) -> str:
    return f"{seed},{episode},{ret:.10g},{length},{int(died)},{int(contained)}\n"


def _load_demos_arg(cfg: dict, fire: FireConfig):
    d = cfg["demos"]
    if d["source"] == "file":
        from baselines.demos import load_demos

        path = d["file"]
        try:
            tr = load_demos(path, fire)
        except (ValueError, FileNotFoundError) as e:
            raise TrainError(f"--demos-file: {e}") from None
        if sha256_file(path) != d["sha256"]:
            raise TrainError(f"demonstrations file {path!r} changed since the run started "
                             f"(sha256 differs)")
        return tr
    if d["source"] == "generated":
        return int(d["episodes"])
    return None


def worker_seeds(cfg: dict) -> list[list[int]]:
    """The seeds of each worker process: contiguous blocks of the run's seeds."""
    seeds = list(cfg["seeds"])
    return [list(map(int, b)) for b in np.array_split(np.array(seeds, np.int64), cfg["workers"])
            if len(b)]


def worker_dir(out: Path, w: int) -> Path:
    return Path(out) / "workers" / f"w{w}"


def _worker_checkpoint_ok(path: Path, cfg: dict, seeds: list[int]) -> dict:
    state = load_checkpoint(path)
    if identity(state["config"]) != identity(cfg):
        raise CheckpointError(f"{str(path)!r} belongs to another run configuration: "
                              + "; ".join(config_diff(identity(state["config"]), identity(cfg))))
    if list(state["trainer"]["seeds"]) != seeds:
        raise CheckpointError(f"{str(path)!r} holds seeds {list(state['trainer']['seeds'])}, "
                              f"expected {seeds}")
    return state


def _set_parent_death_signal() -> None:
    """Linux: have the kernel kill this worker when its parent dies (even by SIGKILL)."""
    try:
        import ctypes
        import signal

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except Exception:  # pragma: no cover - not Linux
        pass


def _worker_loop(wdir: Path, cfg: dict, w: int, seeds: list[int], resume: bool, emit) -> None:
    """Train the runs ``seeds`` in folder ``wdir``; report rows and progress via ``emit``.

    ``wdir/part.csv`` holds ``iteration,seed,episode,...`` rows (the step index lets the
    parent merge workers in the order one process would have written them) and
    ``wdir/checkpoint.pt`` this worker's state.
    """
    wdir.mkdir(parents=True, exist_ok=True)
    fire = FireConfig.from_dict(cfg["fire_config"])
    lcfg = LearnerConfig.from_dict(cfg["learner"])
    every = int(cfg["checkpoint_every"])
    ckpt_path, part_path = wdir / CHECKPOINT, wdir / PART
    state = None
    if resume and ckpt_path.exists():
        state = _worker_checkpoint_ok(ckpt_path, cfg, seeds)
    trainer = Trainer(fire, lcfg, seeds, cfg["episodes"],
                      demos=None if state is not None else _load_demos_arg(cfg, fire))
    if state is not None:
        trainer.load_state_dict(state["trainer"])
        os.truncate(part_path, state["csv_bytes"])
        next_ckpt = int(state["next_checkpoint"])
        elapsed0 = float(state["elapsed"])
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
        emit((kind, w, trainer.iteration - 1, pending,
              dict(episodes=int(trainer.episodes_done.sum()),
                   env_steps=int(trainer.env_steps.sum()), updates=trainer.updates,
                   eps=float(np.mean(lcfg.epsilon(trainer.episodes_done))),
                   wall_s=time.perf_counter() - t0, elapsed_s=elapsed0 + time.perf_counter() - t0,
                   finished=trainer.finished)))
        pending = []
        last_emit = time.perf_counter()

    def checkpoint() -> None:
        f.flush()
        save_checkpoint(ckpt_path, dict(
            format=CHECKPOINT_FORMAT, format_version=CHECKPOINT_VERSION, config=cfg,
            trainer=trainer.state_dict(), csv_bytes=f.tell(), next_checkpoint=next_ckpt,
            elapsed=elapsed0 + time.perf_counter() - t0))

    try:
        while not trainer.finished:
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
    _set_parent_death_signal()
    torch.set_num_threads(threads)
    try:
        _worker_loop(Path(wdir), cfg, w, seeds, resume, conn.send)
    except TrainError as e:
        conn.send(("error", w, str(e), None, None))
    except BaseException:
        import traceback

        conn.send(("error", w, traceback.format_exc(), None, None))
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

    def handle(self, msg) -> None:
        kind, w, horizon, rows, stats = msg
        if kind == "error":
            raise TrainError(f"worker {w} failed: {horizon}")
        self.pending[w].extend(rows)
        self.horizon[w] = math.inf if kind == "done" else horizon
        self.stats[w] = stats
        for _, line in rows:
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

    The runs are split over ``cfg["workers"]`` processes (1: in this process), each
    with its own folder ``out/workers/w<i>`` (part CSV and checkpoint); this process
    merges their rows into ``out/episodes.csv``. ``config.json`` must already be
    written. Returns a summary dict.
    """
    out = Path(out)
    blocks = worker_seeds(cfg)
    W = len(blocks)
    # resume: validate every checkpoint first, then cut the part files back and rebuild
    # episodes.csv from them (rows up to the earliest checkpoint; the rest are pending)
    merged_rows: list[str] = []
    pend: list[list[tuple[int, str]]] = [[] for _ in range(W)]
    horizons = [-1] * W
    finished = [False] * W
    if resume:
        states = []
        for w, seeds in enumerate(blocks):
            p = worker_dir(out, w) / CHECKPOINT
            states.append(_worker_checkpoint_ok(p, cfg, seeds) if p.exists() else None)
        for w, st in enumerate(states):
            if st is None:
                continue
            part = worker_dir(out, w) / PART
            size = part.stat().st_size if part.exists() else -1
            if size < st["csv_bytes"]:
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
                    pend[w].append((int(it), rest))
            done = bool(np.all(np.asarray(st["trainer"]["episodes_done"]) >= cfg["episodes"]))
            finished[w] = done
            horizons[w] = math.inf if done else int(st["trainer"]["iteration"]) - 1
        del states
    merger = _Merger(out / EPISODES, W, len(cfg["seeds"]) * cfg["episodes"], progress,
                     f"train {cfg['algo']} x{len(cfg['seeds'])}")
    merger.pending, merger.horizon = pend, horizons
    h = min(horizons)
    for w in range(W):
        keep = [(it, w, i, line) for i, (it, line) in enumerate(pend[w]) if it <= h]
        merger.pending[w] = pend[w][len(keep):]
        merged_rows += [x for x in keep]
    merged_rows.sort()
    merger.open([line for *_, line in merged_rows])
    del merged_rows
    t0 = time.perf_counter()
    try:
        todo = [w for w in range(W) if not finished[w]]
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
    return dict(already_complete=not todo,episodes=sum(s["episodes"] for s in stats),
                env_steps=sum(s["env_steps"] for s in stats),
                updates=sum(s["updates"] for s in stats), wall_s=wall,
                elapsed_s=max([s["elapsed_s"] for s in stats], default=wall), workers=W)


def _run_workers(out: Path, cfg: dict, blocks, todo, resume: bool, merger: _Merger) -> None:
    import multiprocessing as mp
    from multiprocessing.connection import wait

    ctx = mp.get_context("spawn")
    procs, conns = {}, {}
    for w in todo:
        parent_end, child_end = ctx.Pipe(duplex=False)
        p = ctx.Process(target=_worker_entry, daemon=True,
                        args=(str(worker_dir(out, w)), cfg, w, blocks[w], resume, child_end,
                              int(cfg.get("threads", 1))))
        p.start()
        child_end.close()
        procs[w], conns[parent_end] = p, w
    try:
        while conns:
            for c in wait(list(conns), timeout=5.0):
                w = conns[c]
                try:
                    msg = c.recv()
                except EOFError:
                    del conns[c]
                    procs[w].join(5)
                    if merger.horizon[w] != math.inf:
                        raise TrainError(f"worker {w} exited unexpectedly "
                                         f"(exit code {procs[w].exitcode})") from None
                    continue
                merger.handle(msg)
    finally:
        for p in procs.values():
            if p.is_alive():
                p.terminate()
            p.join(5)


# --------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    from baselines.rollout import add_config_arguments, int_at_least, positive_int

    parser.add_argument("--algo", choices=tuple(ALGOS), default=None,
                        help="learner: q, sarsa, dueling-q or dueling-sarsa (required for a new run)")
    parser.add_argument("--demos", type=int_at_least(0), default=None,
                        help="demonstration episodes generated per run and prefilled (default 0)")
    parser.add_argument("--demos-file", default=None, metavar="F",
                        help="prefill every run with this `ffire demos` file instead")
    parser.add_argument("--episodes", type=positive_int, default=None,
                        help="episodes per run (default 10000)")
    parser.add_argument("--seeds", type=positive_int, default=None,
                        help="number of runs (seeds), trained together (default 10)")
    parser.add_argument("--seed0", type=int, default=None,
                        help="first seed; runs use seed0, seed0+1, ... (default 0)")
    parser.add_argument("--out", default=None, metavar="DIR", help="output folder")
    parser.add_argument("--resume", nargs="?", const=True, default=None, metavar="DIR",
                        help="continue the run in DIR (or in --out) from its checkpoint")
    parser.add_argument("--checkpoint-every", type=positive_int, default=500, metavar="N",
                        help="checkpoint every N episodes of the slowest run (default 500)")
    parser.add_argument("--threads", type=positive_int, default=1,
                        help="torch threads per process (default 1: processes beat threads here)")
    parser.add_argument("--workers", type=positive_int, default=None,
                        help="processes the seeds are split over (default: min(CPUs, seeds, 2)); "
                             "part of the run's identity (the stacking changes float rounding)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    g = parser.add_argument_group("learner options (defaults: the implementation, SPEC §3)")
    g.add_argument("--target-update-unit", choices=TARGET_UNITS, default=None,
                   help="refresh the target network every 20 'steps' (default) or 'episodes'")
    g.add_argument("--target-mode", choices=TARGET_MODES, default=None,
                   help="'full' 4-vector target (default) or 'masked' TD on the taken action")
    g.add_argument("--epsilon-schedule", choices=tuple(EPSILON_SCHEDULES), default=None,
                   help="'implementation' (default): 0.01+0.99exp(-0.005e); "
                        "'table': 0.005+0.995exp(-0.01e)")
    g.add_argument("--replay-mode", choices=REPLAY_MODES, default=None,
                   help="'implementation' (default): unbounded with demos; 'bounded': FIFO")
    g.add_argument("--replay-capacity", type=positive_int, default=None, help="default 20000")
    g.add_argument("--adam-formula", choices=ADAM_FORMULAS, default=None,
                   help="'keras' (default) or 'torch' placement of Adam's epsilon")
    g.add_argument("--lr", type=float, default=None, help="Adam learning rate (default 0.005)")
    g.add_argument("--gamma", type=float, default=None, help="discount (default 0.999)")
    g.add_argument("--batch-size", type=positive_int, default=None, help="default 32")
    g.add_argument("--target-update", type=positive_int, default=None, help="default 20")
    g.add_argument("--hidden", type=positive_int, default=None, help="hidden units (default 50)")
    add_config_arguments(parser, multi_agent=False)
    # None = "not given", so --resume can tell explicit flags from defaults
    parser.set_defaults(grid_size=None, reward_mode=None, max_cycles=None, invert_dug_plane=None)


_LEARNER_FLAGS = ("target_update_unit", "target_mode", "epsilon_schedule", "replay_mode",
                  "replay_capacity", "adam_formula", "lr", "gamma", "batch_size",
                  "target_update", "hidden")
_FIRE_FLAGS = ("grid_size", "reward_mode", "max_cycles", "invert_dug_plane")


def _requested_config(args, base: dict | None) -> dict:
    """The run config the command line asks for; ``base`` (a saved config) fills in
    everything not given explicitly."""
    if base is None:
        if args.algo is None:
            raise TrainError("--algo is required for a new run")
        fire_kw = {}
        learner = LearnerConfig.for_algo(args.algo).to_dict()
        seeds_n, seed0, episodes = 10, 0, 10000
    else:
        fire_kw = dict(base["fire_config"])
        learner = dict(base["learner"])
        seeds_n, seed0, episodes = len(base["seeds"]), base["seeds"][0], base["episodes"]
        if args.algo is not None:
            rule, head = ALGOS[args.algo]
            learner.update(target_rule=rule, head=head)
    for k in _FIRE_FLAGS:
        v = getattr(args, k, None)
        if v is not None:
            fire_kw[k] = v
    for k in _LEARNER_FLAGS:
        v = getattr(args, k, None)
        if v is not None:
            learner[k] = v
    try:
        fire = FireConfig.from_dict(fire_kw) if fire_kw else FireConfig()
        lcfg = LearnerConfig.from_dict(learner)
    except (ValueError, TypeError) as e:
        raise TrainError(str(e)) from None
    if fire.n_bulldozers != 1:
        raise TrainError("the learners are single-agent (n_bulldozers must be 1)")
    seeds_n = args.seeds if args.seeds is not None else seeds_n
    seed0 = args.seed0 if args.seed0 is not None else seed0
    episodes = args.episodes if args.episodes is not None else episodes
    if args.workers is not None:
        workers = args.workers
    elif base is not None:
        workers = base.get("workers", 1)
    else:
        workers = min(os.cpu_count() or 1, 2)
    workers = min(workers, seeds_n)

    if args.demos_file is not None:
        from baselines.demos import load_demos

        try:
            tr = load_demos(args.demos_file, fire)
        except (ValueError, FileNotFoundError) as e:
            raise TrainError(f"--demos-file: {e}") from None
        if args.demos is not None and args.demos != tr.n_episodes:
            raise TrainError(f"--demos {args.demos} but {args.demos_file!r} holds "
                             f"{tr.n_episodes} demonstration episodes")
        demos = dict(source="file", episodes=int(tr.n_episodes), transitions=int(len(tr)),
                     file=str(Path(args.demos_file).resolve()), sha256=sha256_file(args.demos_file))
    elif args.demos is not None:
        demos = (dict(source="generated", episodes=int(args.demos), seeding="per run")
                 if args.demos > 0 else dict(source="none", episodes=0))
    elif base is not None:
        demos = base["demos"]
    else:
        demos = dict(source="none", episodes=0)
    return run_config(fire, lcfg, list(range(seed0, seed0 + seeds_n)), episodes, demos,
                      checkpoint_every=args.checkpoint_every, threads=args.threads,
                      workers=workers,
                      command=["ffire", "train"] + sys.argv[2:] if sys.argv[1:2] == ["train"] else None)


def _write_json_atomic(path: Path, obj: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2) + "\n")
    os.replace(tmp, path)


def prepare_run(args) -> tuple[Path, dict, bool]:
    """Validate the command line against the output folder; returns (dir, config, resume).

    Nothing is written before every check has passed.
    """
    resume = args.resume is not None
    out = args.resume if isinstance(args.resume, str) else args.out
    if out is None:
        raise TrainError("--out DIR is required (or --resume DIR)")
    if isinstance(args.resume, str) and args.out is not None and \
            Path(args.out).resolve() != Path(args.resume).resolve():
        raise TrainError(f"--resume {args.resume!r} and --out {args.out!r} name different folders")
    out = Path(out)
    if resume:
        saved = read_run_config(out, "--resume: ")
        cfg = _requested_config(args, saved)
        diff = config_diff(identity(saved), identity(cfg))
        if diff:
            raise TrainError(f"--resume: the options given differ from the run in {str(out)!r}: "
                             + "; ".join(diff))
        cfg = dict(saved, checkpoint_every=cfg["checkpoint_every"], threads=cfg["threads"])
        return out, cfg, True
    cfg = _requested_config(args, None)
    if out.exists():
        held = [n for n in (CONFIG, EPISODES, "workers") if (out / n).exists()]
        if held:
            what = "another run" if (out / CONFIG).exists() and \
                _differs(out / CONFIG, cfg) else "a run"
            raise TrainError(f"{str(out)!r} already holds {what} ({', '.join(held)}); pass --resume "
                             f"to continue it (same options) or choose another --out")
    return out, cfg, False


def read_run_config(run_dir: Path, context: str = "") -> dict:
    """The ``config.json`` of the training run in ``run_dir``, or TrainError saying why not."""
    cfg_path = Path(run_dir) / CONFIG
    if not cfg_path.exists():
        raise TrainError(f"{context}{str(run_dir)!r} holds no training run ({CONFIG} missing)")
    try:
        cfg = json.loads(cfg_path.read_text())
        if cfg.get("format") != RUN_FORMAT:
            raise ValueError("not an ffire training run config")
    except (ValueError, OSError) as e:
        raise TrainError(f"{str(cfg_path)!r} is unreadable: {e}") from None
    return cfg


def _differs(path: Path, cfg: dict) -> bool:
    try:
        return bool(config_diff(identity(json.loads(path.read_text())), identity(cfg)))
    except (ValueError, OSError):
        return True


def main(args: argparse.Namespace) -> int:
    torch.set_num_threads(args.threads)
    try:
        out, cfg, resume = prepare_run(args)
        out.mkdir(parents=True, exist_ok=True)
        if not resume:
            _write_json_atomic(out / CONFIG, cfg)
        summary = train_run(out, cfg, resume=resume, progress=not args.no_progress)
    except TrainError as e:
        print(f"ffire train: error: {e}", file=sys.stderr)
        return 2
    if summary["already_complete"]:
        print(f"{out}: the run is already complete")
        return 0
    print(f"{out}: {summary['episodes']} episodes, {summary['env_steps']} steps, "
          f"{summary['updates']} updates in {summary['wall_s']:.1f} s with "
          f"{summary['workers']} worker(s) "
          f"({summary['updates'] / max(summary['wall_s'], 1e-9):.0f} updates/s)"
          + (f"; {summary['elapsed_s']:.1f} s in all" if resume else ""))
    return 0
