"""``ffire reproduce``: the paper's experiment grid, resumable (SPEC §3 protocol).

A *setting* is (grid size, demonstration episodes, algorithm); each is one
``ffire train`` run of ``--seeds`` stacked seeds in ``OUT/settings/<name>/``. The grid
defaults to the paper's: 4 algorithms x {0, 100, 1000} demonstrations x {10, 14}, 10
seeds x 10,000 episodes, plus the scripted baseline on each grid size.

Resuming: started again with the same arguments, finished settings (those with a
``summary``) are skipped, an unfinished one continues from its checkpoint, and the
results are the same as an uninterrupted run's (``ffire train --resume`` guarantees it).
Different arguments for a setting that already exists are refused.

Execution: ``--backend local`` runs ``--jobs`` settings at once in separate processes,
each one torch thread and one process per setting (on the 2-core machine, two settings
of 10 stacked seeds each keep both cores busy with the least overhead). ``--backend
ray`` submits each setting as a Ray task (1 CPU) to a running cluster
(``--ray-address``, default ``auto``); the file layout is the same, so ``OUT`` must be
a folder every node can write (a shared file system).

Options: the grid runs the paper preset with the *implementation's* behaviour at every
point where the paper's text and the authors' code differ (SPEC: the code produced the
tables). For the simulator that means one change from ``FireConfig``'s defaults: the
observation's dug plane is fed inverted (1 = *not* dug, ``invert_dug_plane=True``), as
the authors' code fed it; the learner defaults already are the implementation's.
``--set KEY=VALUE`` changes any ``FireConfig`` or ``LearnerConfig`` field for the whole
grid (e.g. ``--set invert_dug_plane=false`` for the paper's described plane,
``--set target_mode=masked``); the options are part of the grid's identity.

Compact results, meant to be committed: ``OUT/results/<name>.json`` for every setting
(per-seed means of the last episodes, rates, downsampled curves, wall time) and
``OUT/results/baseline_N<n>.json``. ``ffire report OUT`` turns them into tables and
figures.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import multiprocessing
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from baselines.rollout import int_at_least, positive_int

ALGOS = ("q", "sarsa", "dueling-q", "dueling-sarsa")
RESULTS = "results"
SETTINGS = "settings"
CURVE_POINTS = 200  # points per seed in the stored learning curves
GRID_FORMAT = "ffire-reproduce-grid"
WALL_RECORD_EVERY_S = 60.0  # how often grid.json's wall time of this invocation is updated
_BASELINE = 5  # derive_seed tag of the baseline runs (train.py uses 1-4)


@dataclass(frozen=True)
class Setting:
    grid_size: int
    demos: int
    algo: str

    @property
    def name(self) -> str:
        return f"N{self.grid_size}_d{self.demos}_{self.algo}"


def grid(grid_sizes, demos, algos) -> list[Setting]:
    """Every setting, in the order the demonstration amounts are given, then grid size.

    The default order, 1000 then 100 then 0 demonstrations, runs the cheapest settings
    first: learners without demonstrations wander until the fire burns out, 4-5x more
    steps per episode.
    """
    return [Setting(n, d, a) for d in demos for n in grid_sizes for a in algos]


# the implementation's behaviour where it differs from FireConfig's defaults (SPEC §1)
IMPLEMENTATION_OPTIONS = {"invert_dug_plane": True}
_GRID_FIELDS = ("grid_size", "n_bulldozers", "target_rule", "head")  # set by the grid itself


def grid_options(assignments: list[str] | None = None) -> dict:
    """``{"fire": {...}, "learner": {...}}``: the implementation's options, then each
    ``KEY=VALUE`` of ``assignments`` (VALUE read as JSON when it parses, e.g. ``false``,
    ``0.01``; as a string otherwise). Unknown keys and bad values raise ``ValueError``."""
    import dataclasses

    from baselines.learner import LearnerConfig
    from ffire_marl.config import FireConfig

    fire_fields = {f.name for f in dataclasses.fields(FireConfig)}
    learner_fields = {f.name for f in dataclasses.fields(LearnerConfig)}
    fire, learner = dict(IMPLEMENTATION_OPTIONS), {}
    for item in assignments or []:
        key, sep, raw = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not key:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        if key in _GRID_FIELDS:
            raise ValueError(f"--set {key}: the grid sets {key} itself (see --grid-sizes, --algos)")
        try:
            value = json.loads(raw)
        except ValueError:
            value = raw
        if key in fire_fields:
            fire[key] = value
        elif key in learner_fields:
            learner[key] = value
        else:
            raise ValueError(f"--set {key}: not a FireConfig or LearnerConfig field")
    try:  # validate now: the error names the field
        FireConfig.from_dict(fire)
        LearnerConfig.from_dict(learner)
    except (TypeError, ValueError) as e:
        raise ValueError(f"--set: {e}") from None
    return {"fire": fire, "learner": learner}


def fire_config(fire_options: dict, grid_size: int):
    """The grid's ``FireConfig`` on ``grid_size`` x ``grid_size`` (learners and baseline)."""
    from ffire_marl.config import FireConfig

    return FireConfig.from_dict(dict(fire_options, grid_size=grid_size))


def setting_config(setting: Setting, seeds: int, episodes: int, options: dict | None = None,
                   checkpoint_every: int = 500, workers: int = 1) -> dict:
    """The ``ffire train`` run config of one setting (paper preset + ``options``, by
    default :func:`grid_options`: the implementation's behaviour), its seeds split over
    ``workers`` processes."""
    from baselines.learner import LearnerConfig
    from baselines.runs import run_config

    options = grid_options() if options is None else options
    demos = (dict(source="generated", episodes=setting.demos, seeding="per run")
             if setting.demos > 0 else dict(source="none", episodes=0))
    return run_config(fire_config(options["fire"], setting.grid_size),
                      LearnerConfig.for_algo(setting.algo, **options["learner"]),
                      list(range(seeds)), episodes, demos, checkpoint_every=checkpoint_every,
                      threads=1, workers=workers, command=None)


# --------------------------------------------------------------------------------------
# summaries (what the report reads)
# --------------------------------------------------------------------------------------
def summarize_episodes(seeds: np.ndarray, episode: np.ndarray, returns: np.ndarray,
                       died: np.ndarray, contained: np.ndarray, episodes: int,
                       last: int = 2500) -> dict:
    """Per-seed means of the last ``last`` episodes and downsampled curves.

    Also the statistics the paper's tables print beside the mean (their "Std. Dev." and
    "Best Reward", which fit the baseline only this way): the mean over seeds of each of
    the last ``last`` episodes is a curve; ``curve_sd`` is its standard deviation over
    those episodes and ``curve_best`` its maximum.
    """
    last = min(last, episodes)
    block = max(1, episodes // CURVE_POINTS)
    out = dict(last=last, curve_block=block, seeds=[], final_mean=[], final_death_rate=[],
               final_containment_rate=[], curve=[])
    tails = []
    for s in np.unique(seeds):
        sel = seeds == s
        order = np.argsort(episode[sel], kind="stable")
        r, d, c = returns[sel][order], died[sel][order], contained[sel][order]
        if len(r) != episodes:
            raise ValueError(f"seed {int(s)} has {len(r)} episodes, expected {episodes}")
        out["seeds"].append(int(s))
        out["final_mean"].append(float(r[-last:].mean()))
        tails.append(r[-last:])
        out["final_death_rate"].append(float(d[-last:].mean()))
        out["final_containment_rate"].append(float(c[-last:].mean()))
        n_blocks = episodes // block
        out["curve"].append([round(float(x), 2) for x in r[: n_blocks * block].reshape(n_blocks, block).mean(1)])
    mean_curve = np.mean(tails, axis=0)
    out["curve_sd"] = float(mean_curve.std())
    out["curve_best"] = float(mean_curve.max())
    return out


def summarize_run_dir(run_dir: Path, cfg: dict, last: int) -> dict:
    # columns: seed,episode,return,length,died,contained (see baselines.runs)
    d = np.loadtxt(run_dir / "episodes.csv", delimiter=",", skiprows=1, ndmin=2)
    out = summarize_episodes(d[:, 0].astype(int), d[:, 1].astype(int), d[:, 2],
                             d[:, 4].astype(bool), d[:, 5].astype(bool), cfg["episodes"], last)
    return dict(out, env_steps=int(d[:, 3].sum()))


def run_setting(root: str, setting: Setting, cfg: dict, last: int) -> dict:
    """Train one setting (resuming it if it was started) and write its compact result."""
    import torch

    from baselines.checkpoint import write_json_atomic
    from baselines.runs import CONFIG, config_diff, identity
    from baselines.workers import train_run

    torch.set_num_threads(1)
    root = Path(root)
    run_dir = root / SETTINGS / setting.name
    result_path = root / RESULTS / f"{setting.name}.json"
    if result_path.exists():
        return json.loads(result_path.read_text())
    resume = (run_dir / CONFIG).exists()
    if resume:
        saved = json.loads((run_dir / CONFIG).read_text())
        diff = config_diff(identity(saved), identity(cfg))
        if diff:
            raise ValueError(f"{run_dir} holds a run with other options: " + "; ".join(diff))
    else:
        run_dir.mkdir(parents=True, exist_ok=True)
        write_json_atomic(run_dir / CONFIG, cfg)
    stats = train_run(run_dir, cfg, resume=resume, progress=False)
    summary = summarize_run_dir(run_dir, cfg, last)
    result = dict(kind="learner", setting=setting.name, grid_size=setting.grid_size,
                  demos=setting.demos, algo=setting.algo, episodes=cfg["episodes"],
                  fire_config=cfg["fire_config"], learner=cfg["learner"],
                  wall_s=float(stats["elapsed_s"]), workers=cfg["workers"], **summary)
    result_path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(result_path, result)
    return result


def run_baseline_setting(root: Path, grid_size: int, seeds: int, episodes: int, last: int,
                         fire_options: dict | None = None) -> dict:
    """The scripted baseline under the learners' protocol: ``seeds`` runs of ``episodes``.

    (The scripted agent reads the simulator's state, not the observation, so options of
    the observation do not change its result.)"""
    from baselines.baseline import run_baseline
    from baselines.train import derive_seed
    from baselines.checkpoint import write_json_atomic

    path = Path(root) / RESULTS / f"baseline_N{grid_size}.json"
    if path.exists():
        return json.loads(path.read_text())
    config = fire_config(fire_options or {}, grid_size)
    t0 = time.perf_counter()
    parts = []
    for s in range(seeds):
        # run_episodes seeds env b with seed + b: seeds 0, 1, ... would share envs, so
        # each baseline run gets an independent derived seed, as the learners' runs do
        log = run_baseline(config, episodes, seed=derive_seed(s, _BASELINE))
        n = len(log.returns)
        parts.append((np.full(n, s), np.arange(n), log.returns, log.died, log.contained))
    cols = [np.concatenate(c) for c in zip(*parts)]
    result = dict(kind="baseline", setting=f"baseline_N{grid_size}", grid_size=grid_size,
                  episodes=episodes, fire_config=config.to_dict(),
                  wall_s=time.perf_counter() - t0, **summarize_episodes(*cols, episodes, last))
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, result)
    return result


# --------------------------------------------------------------------------------------
# running the grid
# --------------------------------------------------------------------------------------
def _episodes_done(root: Path, setting: Setting) -> int:
    path = root / SETTINGS / setting.name / "episodes.csv"
    try:
        with open(path, "rb") as f:
            return max(0, sum(chunk.count(b"\n") for chunk in iter(lambda: f.read(1 << 20), b"")) - 1)
    except OSError:
        return 0


# grid folders written before options were recorded ran FireConfig's defaults
_OPTIONS_BEFORE_V2 = {"fire": {}, "learner": {}}


def _check_grid_file(root: Path, spec: dict) -> dict:
    """The grid file's content after this invocation; refuses another protocol/options."""
    path = root / "grid.json"
    if path.exists():
        saved = json.loads(path.read_text())
        keys = ("seeds", "episodes", "last", "options")
        same = {k: saved.get(k, _OPTIONS_BEFORE_V2 if k == "options" else None) for k in keys}
        want = {k: spec[k] for k in keys}
        if same != want:
            raise ValueError(f"{root} holds a grid run with {same}, not {want}; use another --out")
        spec = dict(saved, settings=sorted(set(saved["settings"]) | set(spec["settings"])),
                    started=saved.get("started"))
    return spec


def _check_finished(root: Path, configs: dict, seeds: int, episodes: int, last: int,
                    fire_options: dict) -> None:
    """Refuse result files (say, copied in from another grid) that another protocol or
    other options produced: a finished setting is skipped, so it must be this grid's.
    ``configs``: the run config of every setting of the grid."""
    from baselines.runs import config_diff

    want = {s.name: dict(fire_config=cfg["fire_config"], learner=cfg["learner"])
            for s, cfg in configs.items()}
    for n in {s.grid_size for s in configs}:
        want[f"baseline_N{n}"] = dict(fire_config=fire_config(fire_options, n).to_dict())
    for name, expected in want.items():
        path = root / RESULTS / f"{name}.json"
        if not path.exists():
            continue
        try:
            r = json.loads(path.read_text())
        except ValueError as e:
            raise ValueError(f"{path}: not a result file ({e}); delete it to rerun the setting") from None
        got = {k: r.get(k) for k in expected}
        diff = config_diff(got, expected)
        protocol = (r.get("episodes"), len(r.get("final_mean", [])), r.get("last"))
        if protocol != (episodes, seeds, last):
            diff.append(f"(episodes, seeds, last) {protocol} != {(episodes, seeds, last)}")
        if diff:
            raise ValueError(f"{path} was produced with other options: " + "; ".join(diff)
                             + " (move it away to rerun the setting)")


def reproduce(root: Path, settings: list[Setting], *, seeds: int, episodes: int, last: int = 2500,
              options: dict | None = None, backend: str = "local", jobs: int = 2,
              workers: int = 1, ray_address: str | None = "auto",
              progress: bool = True) -> list[dict]:
    """Run every setting not yet finished under ``root``; returns their results.

    ``options``: :func:`grid_options` (default: the implementation's behaviour).
    ``workers``: processes per setting (its seeds split between them). It is part of
    each setting's identity, not the grid's: a setting started with other workers is
    refused, a finished one is kept whatever it used. An invocation that stops early
    (Ctrl-C, SIGTERM, or a setting's error) stops the running settings with it, each
    with a checkpoint written where it stopped, from which the next invocation resumes."""
    from tqdm import tqdm

    from baselines.checkpoint import write_json_atomic
    from baselines.workers import sigterm_interrupts

    root = Path(root)
    options = grid_options() if options is None else options
    spec = dict(format=GRID_FORMAT, seeds=seeds, episodes=episodes, last=last, options=options,
                settings=[s.name for s in settings], started=time.time())
    spec = _check_grid_file(root, spec)
    configs = {s: setting_config(s, seeds, episodes, options, workers=workers) for s in settings}
    _check_finished(root, configs, seeds, episodes, last, options["fire"])
    root.mkdir(parents=True, exist_ok=True)
    grid_path = root / "grid.json"
    write_json_atomic(grid_path, spec)  # only once every check has passed
    t0 = time.perf_counter()
    earlier = spec.get("wall_s_sessions", [])  # the invocations before this one

    def record_wall() -> None:
        # rewritten as the grid goes, so that a killed invocation still counts
        write_json_atomic(grid_path, dict(spec, wall_s_sessions=earlier + [
            round(time.perf_counter() - t0, 1)]))

    for n in sorted({s.grid_size for s in settings}):
        run_baseline_setting(root, n, seeds, episodes, last, options["fire"])
    todo = [s for s in settings if not (root / RESULTS / f"{s.name}.json").exists()]
    results: dict[str, dict] = {}
    total = len(todo) * seeds * episodes
    bar = tqdm(total=total, disable=not progress, unit="ep", dynamic_ncols=True,
               desc=f"{len(settings) - len(todo)}/{len(settings)} settings done")
    if backend == "ray":
        import ray

        if not ray.is_initialized():
            ray.init(address=ray_address)
        remote = ray.remote(num_cpus=min(workers, seeds))(run_setting)
        queue: list[Setting] = []  # all submitted at once: Ray schedules them by their CPUs
        running = {remote.remote(str(root), s, configs[s], last): s for s in todo}

        def wait(timeout):
            ready, _ = ray.wait(list(running), num_returns=len(running), timeout=timeout)
            return [(running.pop(r), ray.get(r)) for r in ready]

        def stop():
            for ref in running:
                ray.cancel(ref, force=True)
    else:
        ctx = multiprocessing.get_context("spawn")  # torch and numba do not like fork
        # the settings die with this process: a killed grid must not leave trainers
        # behind that a restarted grid would race for the same run folders
        from baselines.workers import set_parent_death_signal

        pool = cf.ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=ctx,
                                      initializer=set_parent_death_signal)
        queue = list(todo)
        running = {}

        def wait(timeout):
            # submitted only as a process frees: the pool would otherwise hand one more to
            # a worker whose setting a Ctrl-C just stopped, and start it
            while queue and len(running) < max(1, jobs):
                s = queue.pop(0)
                running[pool.submit(run_setting, str(root), s, configs[s], last)] = s
            done, _ = cf.wait(list(running), timeout=timeout, return_when=cf.FIRST_COMPLETED)
            return [(running.pop(f), f.result()) for f in done]

        def stop():
            _terminate_pool(pool)
    last_record = time.perf_counter()
    try:
        with sigterm_interrupts():
            while running or queue:
                for s, result in wait(timeout=2.0):
                    results[s.name] = result
                if time.perf_counter() - last_record >= WALL_RECORD_EVERY_S:
                    record_wall()
                    last_record = time.perf_counter()
                finished = len(settings) - len(todo) + len(results)
                bar.set_description(f"{finished}/{len(settings)} settings done")
                done_eps = len(results) * seeds * episodes + sum(
                    _episodes_done(root, s) for s in running.values())
                bar.update(max(0, done_eps - bar.n))
                bar.set_postfix_str(", ".join(s.name for s in running.values()))
    except BaseException:
        # Ctrl-C, SIGTERM, or a setting failed: stop the others now rather than wait hours
        # for them; each writes a checkpoint and resumes from it when the grid runs again
        stop()
        raise
    finally:
        bar.close()
        if backend != "ray":
            pool.shutdown(wait=True, cancel_futures=True)
        record_wall()
    return [json.loads((root / RESULTS / f"{s.name}.json").read_text()) for s in settings]


def _terminate_pool(pool: cf.ProcessPoolExecutor) -> None:
    """SIGTERM to the pool's processes: a running setting checkpoints where it is and
    stops (:func:`baselines.workers.stop_requests`), an idle process exits."""
    if hasattr(pool, "terminate_workers"):  # Python >= 3.14
        pool.terminate_workers()
        return
    for proc in list((pool._processes or {}).values()):  # the same, before 3.14
        proc.terminate()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR", help="folder of the grid run")
    parser.add_argument("--grid-sizes", type=positive_int, nargs="+", default=[10, 14])
    parser.add_argument("--demos", type=int_at_least(0), nargs="+", default=[1000, 100, 0],
                        help="demonstration episodes per run, run in this order "
                             "(default 1000 100 0: cheapest first)")
    parser.add_argument("--algos", nargs="+", choices=ALGOS, default=list(ALGOS))
    parser.add_argument("--seeds", type=positive_int, default=10, help="runs per setting (default 10)")
    parser.add_argument("--episodes", type=positive_int, default=10000, help="episodes per run")
    parser.add_argument("--last", type=positive_int, default=2500,
                        help="episodes at the end of each run that the tables average (default 2500)")
    parser.add_argument("--set", dest="assignments", action="append", default=[],
                        metavar="KEY=VALUE",
                        help="change a FireConfig or LearnerConfig field for every setting "
                             "(repeatable); the default is the implementation's behaviour, "
                             "invert_dug_plane=true (e.g. --set invert_dug_plane=false)")
    parser.add_argument("--backend", choices=("local", "ray"), default="local")
    parser.add_argument("--jobs", type=positive_int, default=None,
                        help="local backend: settings trained at once (default: CPU count "
                             "divided by --workers)")
    parser.add_argument("--workers", type=positive_int, default=1,
                        help="processes per setting, its seeds split between them (default 1; "
                             "2 with --jobs 1 halves a setting's wall time on 2 cores, for "
                             "settings too long for one sitting; changes float rounding)")
    parser.add_argument("--ray-address", default="auto", help="ray backend: cluster address")
    parser.add_argument("--no-progress", action="store_true")


def main(args: argparse.Namespace) -> int:
    settings = grid(args.grid_sizes, args.demos, args.algos)
    try:
        options = grid_options(args.assignments)
        jobs = args.jobs or max(1, (os.cpu_count() or 1) // args.workers)
        results = reproduce(Path(args.out), settings, seeds=args.seeds, episodes=args.episodes,
                            last=args.last, options=options, backend=args.backend, jobs=jobs,
                            workers=args.workers,
                            ray_address=args.ray_address, progress=not args.no_progress)
    except ValueError as e:
        print(f"ffire reproduce: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"ffire reproduce: interrupted; the same command resumes the grid from the "
              f"settings' last checkpoints", file=sys.stderr)
        return 130
    for r in results:
        m = np.asarray(r["final_mean"])
        print(f"{r['setting']:<24} mean of last {r['last']}: {m.mean():8.1f} (sd {m.std(ddof=1) if len(m) > 1 else 0:.1f})")
    print(f"results in {Path(args.out) / RESULTS}; tables and figures: ffire report {args.out}")
    return 0
