"""The pieces between the layers: the job runner's process helper and wall clock
(``baselines.runs.jobs``), the typed run config (``baselines.runs.config``), the workers'
messages, the one reader of ``episodes.csv`` and the one registry of heuristics."""

from __future__ import annotations

import json
import multiprocessing
from pathlib import Path

import numpy as np
import pytest

from baselines.agents.heuristics import HEURISTICS, heuristic, make_heuristic
from baselines.agents.scripted import ClockwisePolicy
from baselines.agents.team import TeamPolicy
from baselines.experiments.multi.results import SeedResult, read_cell_result
from baselines.experiments.summaries import read_episodes, read_returns
from baselines.learning.config import LearnerConfig
from baselines.runs.config import DemoSource, RunConfig, run_config
from baselines.runs.folder import RunError
from baselines.runs.jobs import WALL_KEY, WallClock, wait_or_kill, wall_times
from baselines.runs.workers import CSV_HEADER, WorkerMessage, _Merger
from ffire_marl.config import FireConfig


# -- wait_or_kill -------------------------------------------------------------------------
def _chatty(conn, chunks: int) -> None:  # runs in the child
    for _ in range(chunks):
        conn.send(b"x" * (1 << 20))  # far more than a pipe holds: blocks until read
    conn.close()


def test_wait_or_kill_reads_a_blocked_child_until_it_exits_by_itself():
    ctx = multiprocessing.get_context("spawn")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_chatty, args=(child, 5))
    proc.start()
    child.close()
    wait_or_kill([(proc, parent)], timeout_s=120)  # nobody else reads the pipe
    assert proc.exitcode == 0  # it finished its sends: not killed (-9)
    assert parent.closed


def test_wait_or_kill_kills_a_child_that_does_not_exit_in_time():
    ctx = multiprocessing.get_context("spawn")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_chatty, args=(child, 10**6))
    proc.start()
    child.close()
    wait_or_kill([(proc, parent)], timeout_s=0.0)
    assert proc.exitcode == -9


# -- the wall clock -----------------------------------------------------------------------
def test_the_wall_clock_reads_the_old_key_and_writes_the_new_one(tmp_path):
    path = tmp_path / "grid.json"
    old = {"format": "x", "settings": ["a"], "wall_s_sessions": [3.0, 4.5]}
    assert wall_times(old) == [3.0, 4.5] and wall_times({"format": "x"}) == []
    clock = WallClock(path, old)
    clock.record()
    saved = json.loads(path.read_text())
    assert "wall_s_sessions" not in saved and saved["settings"] == ["a"]
    assert saved[WALL_KEY][:2] == [3.0, 4.5] and len(saved[WALL_KEY]) == 3


# -- the run config -----------------------------------------------------------------------
def test_demo_sources_write_the_entries_of_old():
    assert DemoSource.generated(0).to_dict() == {"source": "none", "episodes": 0}
    assert DemoSource.generated(50).to_dict() == {"source": "generated", "episodes": 50,
                                                  "seeding": "per run"}
    assert DemoSource.generated(5, "team").to_dict() == {
        "source": "generated", "episodes": 5, "seeding": "per run", "policy": "team"}
    f = DemoSource.from_file("/x.npz", 3, 40, "ab")
    assert list(f.to_dict()) == ["source", "episodes", "transitions", "file", "sha256"]
    for d in (DemoSource(), DemoSource.generated(7, "team"), f):
        assert DemoSource.from_dict(d.to_dict()) == d
    with pytest.raises(RunError, match="unknown source 'disk'"):
        DemoSource.from_dict({"source": "disk"})


def test_a_run_config_round_trips_and_an_old_one_reads_with_its_defaults():
    fire, learner = FireConfig(grid_size=10), LearnerConfig.for_algo("dueling-sarsa")
    cfg = run_config(fire, learner, [0, 1], 150, DemoSource.generated(50), workers=4)
    assert list(cfg) == ["format", "version", "algo", "fire_config", "learner", "seeds",
                         "episodes", "demos", "workers", "checkpoint_every", "threads",
                         "command"]
    assert cfg["workers"] == 2 and cfg["algo"] == "dueling-sarsa"
    run = RunConfig.from_dict(cfg)
    assert run.to_dict() == cfg and run.fire == fire and run.demos.episodes == 50
    old = {k: v for k, v in cfg.items() if k not in ("workers", "threads", "checkpoint_every")}
    old_run = RunConfig.from_dict(old)
    assert (old_run.workers, old_run.threads, old_run.checkpoint_every) == (1, 1, 500)
    with pytest.raises(RunError, match="cannot be read"):
        RunConfig.from_dict({"seeds": [0]})


# -- the workers' messages ----------------------------------------------------------------
def test_the_merger_writes_rows_in_step_order_from_typed_messages(tmp_path):
    m = _Merger(tmp_path / "episodes.csv", 2, 4, progress=False, desc="")
    m.open([])
    m.handle(WorkerMessage("rows", 1, 5, [(3, "1,0,2,3,0,1\n")], {"episodes": 1}))
    m.handle(WorkerMessage("done", 0, 9, [(1, "0,0,1,3,0,1\n"), (4, "0,1,1,3,0,1\n")], {}))
    m.handle(WorkerMessage("done", 1, 9, [], {}))
    m.close()
    assert (tmp_path / "episodes.csv").read_text().splitlines()[1:] == [
        "0,0,1,3,0,1", "1,0,2,3,0,1", "0,1,1,3,0,1"]
    with pytest.raises(RunError, match="worker 1 failed: boom"):
        m.handle(WorkerMessage.failed(1, "boom"))
    with pytest.raises(KeyboardInterrupt):
        m.handle(WorkerMessage.stopped(0))


# -- episodes.csv, read by column name ----------------------------------------------------
def test_episodes_are_read_by_column_name_whatever_their_order(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "episodes.csv").write_text(CSV_HEADER + "1,1,5.5,7,0,1\n0,0,-1,3,1,0\n1,0,2,4,0,0\n")
    d = read_episodes(run)
    assert d.seed.tolist() == [1, 0, 1] and d.returns.tolist() == [5.5, -1.0, 2.0]
    assert d.of_seed(1).episode.tolist() == [0, 1] and d.of_seed(1).length.tolist() == [4, 7]
    assert d.died.dtype == bool and d.contained.tolist() == [True, False, False]
    shuffled = tmp_path / "shuffled.csv"
    shuffled.write_text("contained,died,length,return,episode,seed\n1,0,7,5.5,1,1\n")
    assert read_episodes(shuffled).returns.tolist() == [5.5]
    seeds, returns = read_returns(run)
    assert seeds == [0, 1] and returns.tolist() == [[-1.0], [2.0]]  # cut to the common length
    (tmp_path / "bad.csv").write_text("seed,episode,reward\n0,0,1\n")
    with pytest.raises(ValueError, match="no column"):
        read_episodes(tmp_path / "bad.csv")


# -- heuristics by name, and cell results of before ---------------------------------------
def test_one_registry_names_the_heuristics():
    config = FireConfig(grid_size=10, n_bulldozers=2)
    assert tuple(HEURISTICS) == ("clockwise", "team")
    assert isinstance(make_heuristic("clockwise", config, 3), ClockwisePolicy)
    assert isinstance(make_heuristic("team", config), TeamPolicy)
    with pytest.raises(ValueError, match="unknown heuristic 'greedy'"):
        heuristic("greedy")


def test_cell_results_written_before_the_rename_read_the_same():
    old = {"kind": "multi-cell", "forest_saved": [0.5, None], "eval_return": [1.0, 2.0]}
    assert read_cell_result(old) == {"kind": "multi-cell", "undamaged_fraction": [0.5, None],
                                     "eval_return": [1.0, 2.0]}
    seed = SeedResult.from_dict({"identity": {"a": 1}, "training": {}, "wall_s": 2,
                                 "greedy": {"forest_saved": 0.25}})
    assert seed.greedy == {"undamaged_fraction": 0.25} and seed.wall_s == 2.0
    assert SeedResult.from_dict(seed.to_dict()) == seed


def test_every_committed_benchmark_result_loads():
    root = Path(__file__).resolve().parents[1] / "docs" / "results" / "multi"
    for p in sorted(root.glob("*.json")):
        r = json.loads(p.read_text())
        if r.get("kind") == "multi-cell":
            assert "undamaged_fraction" in read_cell_result(r), p
            assert np.isfinite(np.mean([x for x in read_cell_result(r)["undamaged_fraction"]
                                        if x is not None]))
