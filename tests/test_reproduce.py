"""``ffire reproduce`` + ``ffire report`` on a CI-sized grid."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from baselines import cli
from baselines.experiments.generated import block_body, read_block
from baselines.experiments.paper.authors import load as load_authors
from baselines.experiments.paper.compare import comparison_lines
from baselines.experiments.paper.grid import reproduce
from baselines.experiments.paper.protocol import Setting, grid, grid_options, setting_config
from baselines.experiments.paper.published import MEANS as PAPER_MEANS
from baselines.experiments.paper.report import NOTES, load_results, write_report
from baselines.experiments.statistics import seed_stats, welch_difference
from baselines.experiments.suite import RESULTS
from baselines.experiments.summaries import summarize_episodes
from baselines.learning.config import LearnerConfig
from baselines.runs.jobs import LocalBackend
from ffire_marl.config import FireConfig
from waiting import descendants, holding, running, wait_for, wait_for_exit

TINY = dict(seeds=2, episodes=12, last=5)
DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.fixture(scope="module")
def tiny_grid(tmp_path_factory):
    root = tmp_path_factory.mktemp("grid")
    settings = grid([10], [0, 3], ["q", "dueling-sarsa"])
    results = reproduce(root, settings, backend="local", jobs=2, progress=False, **TINY)
    return root, settings, results


def test_summary_takes_per_seed_means_of_the_last_episodes():
    seeds = np.repeat([0, 1], 4)
    episode = np.tile([3, 2, 1, 0], 2)  # out of order on purpose
    returns = np.array([4.0, 3.0, 2.0, 1.0, 40.0, 30.0, 20.0, 10.0])
    flags = np.zeros(8, bool)
    s = summarize_episodes(seeds, episode, returns, flags, flags, episodes=4, last=2)
    assert s["final_mean"] == [3.5, 35.0]  # episodes 2 and 3 of each seed
    # the paper's statistics: the mean over seeds of episodes 2 and 3 is [16.5, 22]
    assert s["curve_sd"] == pytest.approx(2.75) and s["curve_best"] == 22.0
    with pytest.raises(ValueError, match="seed 0 has 4 episodes, expected 5"):
        summarize_episodes(seeds, episode, returns, flags, flags, episodes=5, last=2)


def test_seed_stats_confidence_interval():
    s = seed_stats([1.0, 2.0, 3.0])
    assert s["mean"] == 2.0 and s["sd"] == 1.0 and s["best"] == 3.0
    # t(0.975, 2) = 4.302653; half width = 4.302653 / sqrt(3)
    assert s["ci_high"] - 2.0 == pytest.approx(4.302653 / np.sqrt(3), rel=1e-5)


def test_welch_difference_by_hand():
    # a: mean 2, var 1, n 3; b: mean 5, var 20/3, n 4. se^2 = 1/3 + 5/3 = 2, Welch df
    # = 2^2 / ((1/3)^2 / 2 + (5/3)^2 / 3) = 4.0755, t(0.975, 4.0755) = 2.7563
    d = welch_difference([1.0, 2.0, 3.0], [2.0, 4.0, 6.0, 8.0])
    assert d["diff"] == -3.0
    assert d["ci_high"] - d["diff"] == pytest.approx(2.7563 * np.sqrt(2), rel=1e-4)
    assert (d["ci_low"], d["ci_high"]) == pytest.approx(stats.ttest_ind(
        [1.0, 2.0, 3.0], [2.0, 4.0, 6.0, 8.0], equal_var=False).confidence_interval(0.95))
    assert welch_difference([3.0, 3.0], [1.0, 1.0]) == dict(diff=2.0, ci_low=2.0, ci_high=2.0)
    assert np.isnan(welch_difference([3.0], [1.0, 2.0])["ci_low"])


def test_grid_writes_one_result_per_setting_and_a_baseline(tiny_grid):
    root, settings, results = tiny_grid
    assert [r["setting"] for r in results] == [s.name for s in settings]
    for r in results:
        assert len(r["final_mean"]) == 2 and len(r["curve"]) == 2
        rows = np.loadtxt(root / "settings" / r["setting"] / "episodes.csv", delimiter=",",
                          skiprows=1)
        assert rows.shape == (2 * 12, 6)
        for seed, m in zip(r["seeds"], r["final_mean"]):  # consistent with the CSV
            sel = rows[:, 0] == seed
            mine = rows[sel][np.argsort(rows[sel, 1]), 2][-5:]
            assert m == pytest.approx(mine.mean())
    base = json.loads((root / RESULTS / "baseline_N10.json").read_text())
    assert base["kind"] == "baseline" and len(base["final_mean"]) == 2


def test_rerun_skips_finished_settings_and_refuses_other_options(tiny_grid):
    root, settings, results = tiny_grid
    before = {p.name: p.stat().st_mtime_ns for p in (root / RESULTS).glob("*.json")}
    again = reproduce(root, settings, backend="local", jobs=1, progress=False, **TINY)
    assert again == results
    assert {p.name: p.stat().st_mtime_ns for p in (root / RESULTS).glob("*.json")} == before
    with pytest.raises(ValueError, match="grid run"):
        reproduce(root, settings, backend="local", progress=False, seeds=3, episodes=12, last=5)


def test_wall_time_is_recorded_while_the_grid_runs(tmp_path, monkeypatch):
    # a long grid may end by being killed: grid.json must already hold the invocation's
    # wall time, and a later invocation adds its own entry
    from baselines.experiments.paper import grid as experiments

    root = tmp_path / "grid"
    settings = grid([10], [0], ["q"])
    monkeypatch.setattr("baselines.runs.jobs.WALL_RECORD_EVERY_S", 0.0)
    seen = []
    real = experiments._episodes_done

    def episodes_done(*args):  # called by the parent's progress loop while a setting runs
        seen.append(json.loads((root / "grid.json").read_text()).get("wall_s_invocations"))
        raise KeyboardInterrupt  # the invocation is stopped

    monkeypatch.setattr(experiments, "_episodes_done", episodes_done)
    protocol = dict(seeds=2, episodes=60, last=5)  # long enough to be running at 2 s
    with pytest.raises(KeyboardInterrupt):
        reproduce(root, settings, backend="local", jobs=1, progress=False, **protocol)
    assert len(seen) == 1 and len(seen[0]) == 1 and seen[0][0] >= 2.0  # written while running
    first = json.loads((root / "grid.json").read_text())["wall_s_invocations"]
    assert len(first) == 1 and first[0] >= seen[0][0]
    monkeypatch.setattr(experiments, "_episodes_done", real)
    reproduce(root, settings, backend="local", jobs=1, progress=False, **protocol)
    sessions = json.loads((root / "grid.json").read_text())["wall_s_invocations"]
    assert len(sessions) == 2 and sessions[0] == first[0] and sessions[1] > 0


def test_an_interrupted_grid_stops_its_running_setting(tmp_path, monkeypatch):
    # the parent alone is interrupted: it must not wait for the setting to finish
    from baselines.experiments.paper import grid as experiments

    root = tmp_path / "grid"
    csv = root / "settings" / "N10_d0_q" / "episodes.csv"
    real = experiments._episodes_done
    writing = set()  # the processes writing the setting when the grid is interrupted

    def episodes_done(*args):  # the parent's progress loop, while the setting runs
        if csv.exists() and csv.stat().st_size > 2000:
            writing.update(holding(csv.parent))
            raise KeyboardInterrupt
        return real(*args)

    monkeypatch.setattr(experiments, "_episodes_done", episodes_done)
    with pytest.raises(KeyboardInterrupt):
        reproduce(root, grid([10], [0], ["q"]), backend="local", jobs=1, progress=False,
                  seeds=2, episodes=3000, last=5)
    assert writing, "no process was seen writing the setting"
    # a setting left running would still be writing rows
    wait_for(lambda: not running(writing) and not holding(root), 10, "the stopped setting to exit")
    assert not (root / RESULTS / "N10_d0_q.json").exists()
    _assert_checkpointed_where_it_stopped(csv.parent)


def _wait_for_rows(csv: Path, size: int = 2000) -> None:
    wait_for(lambda: csv.exists() and csv.stat().st_size >= size, 60, f"{size} bytes of {csv.name}")


def _assert_checkpointed_where_it_stopped(run_dir):
    # the stop wrote a checkpoint (none is scheduled this early) that holds every row
    from baselines.runs.checkpoint import load_checkpoint

    state = load_checkpoint(run_dir / "workers" / "w0" / "checkpoint.pt")
    assert state["csv_bytes"] == (run_dir / "workers" / "w0" / "part.csv").stat().st_size
    assert 0 < min(state["trainer"]["episodes_done"]) < 500  # the first scheduled one


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl_c", "sigterm"])
def test_a_stopped_grid_checkpoints_its_setting_and_starts_no_other(tmp_path, start_cli, sig):
    # Ctrl-C reaches the whole process group: a process pool would hand the next setting
    # to the worker whose setting had just stopped. SIGTERM (how a background grid is
    # stopped) reaches the parent alone, whose default would be to die and take its
    # settings with it, without their checkpoints.
    root = tmp_path / "grid"
    csv = root / "settings" / "N10_d0_q" / "episodes.csv"
    proc = start_cli("reproduce", "--out", root, "--grid-sizes", "10", "--demos", "0",
                     "--algos", "q", "sarsa", "--seeds", "2", "--episodes", "3000",
                     "--jobs", "1", "--no-progress", own_group=True, stderr=subprocess.PIPE)
    try:
        _wait_for_rows(csv)
        started = descendants(proc.pid)
        if sig == signal.SIGINT:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        started |= wait_for_exit(proc, 60, "the stopped grid to exit")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    _, err = proc.communicate()
    assert proc.returncode == 130 and "interrupted" in err.decode()
    # a setting left running, or started after the stop, would still be writing
    wait_for(lambda: not running(started) and not holding(root), 10,
             "every process of the stopped grid to exit")
    assert not (root / "settings" / "N10_d0_sarsa").exists()
    _assert_checkpointed_where_it_stopped(csv.parent)


def _backend_job(kind: str, marker: str):
    """A setting for the local backend: ``quick`` returns, ``fail`` raises, ``die``
    exits without a reply, ``long`` runs until it is stopped, as a trainer does."""
    if kind == "quick":
        return {"kind": kind}
    if kind == "fail":
        raise ValueError("a bad setting")
    if kind == "die":
        os._exit(3)
    from baselines.runs.signals import stop_requests

    with stop_requests() as stop:
        Path(marker).write_text("running")
        wait_for(lambda: stop, 60, "a stop request")
    Path(marker).write_text("stopped")
    raise KeyboardInterrupt("checkpoint written")


def _in_thread(fn, timeout: float = 60.0) -> None:
    t = threading.Thread(target=fn, daemon=True)
    t.start()
    t.join(timeout)
    assert not t.is_alive(), f"{fn.__name__} hung"


def test_a_grid_stopped_at_its_tail_stops_its_setting_and_exits(tmp_path):
    # one setting has finished, the other runs: a process pool would have an idle
    # worker here, and stopping it (it holds the pool's queue lock) hung the grid
    marker = tmp_path / "marker"
    runner = LocalBackend(_backend_job, ["quick", "long"], lambda k: (k, str(marker)), jobs=2)
    done = []
    while not done:
        done += runner.wait(timeout=1.0)
    assert done == [("quick", {"kind": "quick"})] and list(runner.running.values()) == ["long"]
    wait_for(marker.exists, 60, "the long setting to start")

    def stop_and_close():
        runner.stop()
        runner.close()

    _in_thread(stop_and_close)
    assert marker.read_text() == "stopped" and not runner.busy


def test_a_settings_error_reaches_the_grid_with_its_traceback(tmp_path):
    runner = LocalBackend(_backend_job, ["fail"], lambda k: (k, ""), jobs=1)
    with pytest.raises(ValueError, match="a bad setting") as info:
        while runner.busy:
            runner.wait(timeout=1.0)
    assert "_backend_job" in str(info.value.__cause__)  # where in the setting it failed
    runner = LocalBackend(_backend_job, ["die"], lambda k: (k, ""), jobs=1)
    with pytest.raises(RuntimeError, match=r"die: its process exited \(code 3\) without a result"):
        while runner.busy:
            runner.wait(timeout=1.0)
    runner.close()


def test_settings_die_with_a_killed_grid(tmp_path, start_cli):
    root = tmp_path / "grid"
    csv = root / "settings" / "N10_d0_q" / "episodes.csv"
    proc = start_cli("reproduce", "--out", root, "--grid-sizes", "10", "--demos", "0",
                     "--algos", "q", "--seeds", "2", "--episodes", "3000", "--no-progress")
    try:
        _wait_for_rows(csv)
        started = descendants(proc.pid)
        assert holding(csv.parent) & started, "no process of the grid is seen writing"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    # an orphaned trainer would still be writing rows
    wait_for(lambda: not running(started) and not holding(root), 10,
             "the settings to die with the killed grid")
    assert csv.stat().st_size >= 2000


def test_killed_setting_resumes_to_the_same_result(tiny_grid, tmp_path):
    root, settings, results = tiny_grid
    # simulate a kill after the first setting: its compact result is gone, its run folder
    # remains with a finished checkpoint -> the rerun rebuilds the identical result
    name = settings[0].name
    other = tmp_path / "copy"
    import shutil

    shutil.copytree(root, other)
    (other / RESULTS / f"{name}.json").unlink()
    again = reproduce(other, settings, backend="local", jobs=1, progress=False, **TINY)
    strip = lambda r: {k: v for k, v in r.items() if k != "wall_s"}  # noqa: E731
    assert strip(again[0]) == strip(results[0])


def test_report_has_every_table_the_paper_values_and_the_figure(tiny_grid, tmp_path):
    root, settings, _ = tiny_grid
    docs = tmp_path / "docs"
    out = write_report(root, docs)
    text = out.read_text()
    for num in ("II", "III", "IV", "V", "VI", "VII"):
        assert f"## Table {num}:" in text
    # our value and the paper's stand side by side in the rows that were run
    results = load_results(root)
    q = seed_stats(results["N10_d0_q"]["final_mean"])
    assert f"| Q-Network | {q['mean']:.0f} |" in text and f"| {PAPER_MEANS[(10, 0)]['q']} |" in text
    assert "| Q-Network | not run |" in text  # 14x14 was not in the tiny grid
    base = results["baseline_N10"]  # the paper's curve statistics beside ours
    assert f"| {base['curve_sd']:.0f} / 80 | {base['curve_best']:.0f} / 1387 |" in text
    assert (docs / "figures" / "fig4.png").stat().st_size > 10_000
    assert sorted(p.name for p in (docs / "results").glob("*.json")) == sorted(
        [f"{n}.json" for n in results] + ["grid.json"])
    # the report can be rebuilt from the copied compact results alone, wall times included
    rebuilt = write_report(docs / "results", tmp_path / "docs2").read_text()
    assert rebuilt.count("## Table") == 6
    wall_line = next(line for line in text.splitlines() if "recorded in `grid.json`" in line)
    assert wall_line in rebuilt


def test_cli_report_on_an_empty_folder_is_a_clear_error(tmp_path, capsys):
    assert cli.main(["report", str(tmp_path)]) == 2
    assert "no result files" in capsys.readouterr().err


def test_setting_names_are_stable():
    assert Setting(14, 1000, "dueling-sarsa").name == "N14_d1000_dueling-sarsa"


def test_ray_backend_writes_the_same_results_as_local(tiny_grid, tmp_path):
    ray = pytest.importorskip("ray")
    root, settings, results = tiny_grid
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        got = reproduce(tmp_path / "ray", settings[:2], backend="ray", progress=False, **TINY)
    finally:
        ray.shutdown()
    strip = lambda r: {k: v for k, v in r.items() if k != "wall_s"}  # noqa: E731
    assert [strip(r) for r in got] == [strip(r) for r in results[:2]]


def test_grid_options_default_to_the_implementation_and_take_assignments():
    assert grid_options() == {"fire": {"invert_dug_plane": True, "hide_after_offgrid_move": True},
                              "learner": {}}
    got = grid_options(["invert_dug_plane=false", "target-mode=masked", "lr=0.01"])
    assert got == {"fire": {"invert_dug_plane": False, "hide_after_offgrid_move": True},
                   "learner": {"target_mode": "masked", "lr": 0.01}}
    cfg = setting_config(Setting(14, 100, "sarsa"), seeds=3, episodes=7, options=got)
    assert cfg["fire_config"]["grid_size"] == 14 and not cfg["fire_config"]["invert_dug_plane"]
    assert cfg["learner"]["target_mode"] == "masked" and cfg["learner"]["target_rule"] == "sarsa"


@pytest.mark.parametrize("item, message", [
    ("bogus=1", "bogus: not a FireConfig or LearnerConfig field"),
    ("grid_size=12", "the grid sets grid_size itself"),
    ("target_mode=sideways", "target_mode must be one of"),
    ("lr", "KEY=VALUE"),
])
def test_grid_options_name_the_bad_assignment(item, message):
    with pytest.raises(ValueError, match=message):
        grid_options([item])


def test_cli_reproduce_refuses_a_bad_option_before_writing(tmp_path, capsys):
    out = tmp_path / "g"
    assert cli.main(["reproduce", "--out", str(out), "--set", "bogus=1", "--no-progress"]) == 2
    assert "bogus" in capsys.readouterr().err and not out.exists()


def test_grid_with_other_options_is_refused_and_reported(tiny_grid, tmp_path):
    root, settings, _ = tiny_grid
    described = grid_options(preset="paper")
    assert described == grid_options(["invert_dug_plane=false", "hide_after_offgrid_move=false"])
    with pytest.raises(ValueError, match="grid run"):
        reproduce(root, settings, options=described, backend="local", progress=False, **TINY)
    other = tmp_path / "described"
    reproduce(other, settings[:1], options=described, backend="local", jobs=1, progress=False,
              **TINY)
    text = write_report(other, tmp_path / "docs").read_text()
    assert "| `invert_dug_plane` | `false` **(differs)** | `true` |" in text
    assert "Rerun with `ffire reproduce --out DIR --preset paper`" in text
    # the default grid used the implementation's plane, and says so
    text = write_report(root, tmp_path / "docs_default").read_text()
    assert "| `invert_dug_plane` | `true` | `true` |" in text
    assert "Rerun with `ffire reproduce --out DIR`," in text
    masked = grid_options(["target_mode=masked"])
    reproduce(tmp_path / "masked", settings[:1], options=masked, backend="local", jobs=1,
              progress=False, **TINY)
    text = write_report(tmp_path / "masked", tmp_path / "docs_masked").read_text()
    assert "Rerun with `ffire reproduce --out DIR --set target_mode=\"masked\"`," in text


def test_the_report_names_the_folder_as_given(tiny_grid, tmp_path, monkeypatch):
    root, _, _ = tiny_grid
    monkeypatch.chdir(root.parent)
    text = write_report(Path(root.name), tmp_path / "docs").read_text()
    assert f"Generated by `ffire report {root.name}` from" in text
    assert str(root.parent) not in text and str(tmp_path) not in text


def test_grid_runs_demonstration_amounts_in_the_order_given():
    names = [s.name for s in grid([10, 14], [1000, 0], ["q"])]
    assert names == ["N10_d1000_q", "N14_d1000_q", "N10_d0_q", "N14_d0_q"]


def test_a_setting_can_use_two_worker_processes(tmp_path):
    settings = grid([10], [3], ["sarsa"])
    root = tmp_path / "w2"
    (r,) = reproduce(root, settings, workers=2, jobs=1, backend="local", progress=False, **TINY)
    cfg = json.loads((root / "settings" / r["setting"] / "config.json").read_text())
    assert cfg["workers"] == 2 and r["workers"] == 2 and len(r["final_mean"]) == 2
    # a finished setting is kept whatever workers a later invocation asks for
    assert reproduce(root, settings, workers=1, jobs=1, backend="local", progress=False,
                     **TINY) == [r]
    # the report counts its process time twice over its wall time and names it
    path = root / RESULTS / f"{r['setting']}.json"
    path.write_text(json.dumps(dict(r, wall_s=5400.0)))
    text = write_report(root, tmp_path / "docs").read_text()
    assert ("Training the 1 setting run: 3.00 process-hours; wall time summed over the "
            "settings 1.50 h") in text
    assert f"more than one process: `{r['setting']}`." in text
    assert "target" not in text.split("## Cost")[1]  # the report judges no project target


def _fake_grid(folder: Path, template: dict, seeds: int, episodes: int, last: int) -> None:
    """A result file for every cell of the paper's tables, copies of ``template``."""
    folder.mkdir(exist_ok=True)
    for n, d, a in [(n, d, a) for (n, d), means in PAPER_MEANS.items() for a in means]:
        name = f"N{n}_d{d}_{a}"
        (folder / f"{name}.json").write_text(json.dumps(dict(
            template, setting=name, grid_size=n, demos=d, algo=a, wall_s=360.0, workers=1,
            final_mean=[template["final_mean"][0]] * seeds, episodes=episodes, last=last)))


def test_the_report_calls_the_grid_whole_only_under_the_papers_protocol(tmp_path):
    (r,) = reproduce(tmp_path / "run", grid([10], [0], ["q"]), jobs=1, backend="local",
                     progress=False, **TINY)
    whole, short = tmp_path / "whole", tmp_path / "short"
    _fake_grid(whole, r, seeds=10, episodes=10000, last=2500)  # 24 x 6 process-minutes
    _fake_grid(short, r, seeds=2, episodes=10000, last=2500)
    text = write_report(whole, tmp_path / "docs").read_text()
    assert "from the whole grid of the paper's protocol (24 learner settings" in text
    assert "Training the whole grid (24 settings): 2.40 process-hours" in text
    text = write_report(short, tmp_path / "docs2").read_text()
    assert "whole" not in text and "Training the 24 settings run: 2.40 process-hours" in text
    assert "from 24 of the 24 settings of the paper's tables" in text


def test_curve_summary_finds_the_peak_and_the_fall():
    from baselines.experiments.paper.report import curve_summary

    r = dict(kind="learner", curve_block=10, final_mean=[100.0, -50.0],
             curve=[[0.0, 300.0, 100.0], [0.0, 100.0, -50.0]])
    (header, rule, row) = curve_summary({"N10_d0_q": r})
    # mean curve [0, 200, 25]: peak 200 in the 2nd block (episode 20), final 25
    assert row == "| `N10_d0_q` | 200 | 20 | 25 | 175 | 1 of 2 |"


def test_a_result_copied_in_from_another_variant_is_refused(tiny_grid, tmp_path):
    import shutil

    root, settings, _ = tiny_grid
    other = tmp_path / "mixed"
    (other / RESULTS).mkdir(parents=True)
    shutil.copy2(root / RESULTS / f"{settings[0].name}.json", other / RESULTS)
    described = grid_options(["invert_dug_plane=false"])
    with pytest.raises(ValueError, match="invert_dug_plane: True != False"):
        reproduce(other, settings, options=described, backend="local", progress=False, **TINY)
    with pytest.raises(ValueError, match=r"\(episodes, seeds, last\)"):
        reproduce(other, settings, backend="local", progress=False, seeds=2, episodes=12, last=4)


def test_results_written_before_a_config_field_existed_still_count_as_finished(tiny_grid,
                                                                               tmp_path):
    import shutil

    root, settings, results = tiny_grid
    old = tmp_path / "old"
    shutil.copytree(root, old)
    for path in (old / RESULTS).glob("*.json"):
        r = json.loads(path.read_text())
        del r["fire_config"]["ignition_temperature"]
        path.write_text(json.dumps(r))
    before = {p.name: p.read_bytes() for p in (old / RESULTS).glob("*.json")}
    again = reproduce(old, settings, backend="local", jobs=1, progress=False, **TINY)
    assert [r["final_mean"] for r in again] == [r["final_mean"] for r in results]
    assert {p.name: p.read_bytes() for p in (old / RESULTS).glob("*.json")} == before


def test_the_committed_report_regenerates_from_the_committed_results(tmp_path, monkeypatch):
    (tmp_path / NOTES).write_text("")  # the report links the notes beside it
    monkeypatch.chdir(DOCS.parent)  # the page names its folder as given
    authors = Path("docs/results/authors")
    page = write_report(Path("docs/results"), tmp_path, authors).read_text()
    assert page == (DOCS / "reproduction.md").read_text()


def test_the_grid_without_the_offgrid_rule_keeps_a_report_that_rebuilds(tmp_path, monkeypatch):
    """The grid run before the preset hid the bulldozer after an off-grid move
    (docs/results/drawn_after_offgrid/): its report rebuilds from its committed results,
    a whole grid that says which drawing it ran."""
    monkeypatch.chdir(DOCS.parent)
    page = write_report(Path("docs/results/drawn_after_offgrid"), tmp_path,
                        Path("docs/results/authors")).read_text()
    assert "`ffire report docs/results/drawn_after_offgrid` from the whole grid" in page
    assert "| `hide_after_offgrid_move` | `false` **(differs)** |" in page


def test_the_readme_summary_is_the_one_ffire_report_writes(tmp_path, monkeypatch):
    """The README's generated block is what `ffire report docs/results --readme README.md`
    writes from the committed results and the authors' runs."""
    readme = DOCS.parent / "README.md"
    copy = tmp_path / "README.md"
    copy.write_text(readme.read_text())
    monkeypatch.chdir(DOCS.parent)
    assert cli.main(["report", "docs/results", "--docs", str(tmp_path / "docs"),
                     "--readme", str(copy)]) == 0
    body = read_block(copy, "reproduction-summary")
    assert "interval in" in body and "authors' own logged runs" in body
    assert body == read_block(readme, "reproduction-summary")  # the link is relative alike
    assert copy.read_text().replace(body, "") == readme.read_text().replace(body, "")


def test_the_report_holds_each_setting_against_the_authors_runs(tmp_path):
    """With the authors' runs, each table has their mean (sd) and our p against them,
    and a section counts the settings that differ."""
    authors = DOCS / "results" / "authors"
    page = write_report(DOCS / "results", tmp_path, authors).read_text()
    theirs = load_authors(authors)["N10_d1000_dueling-sarsa"]
    mean, sd = np.mean(theirs["final_mean"]), np.std(theirs["final_mean"], ddof=1)
    row = next(line for line in page.splitlines()
               if line.startswith("| Dueling SARSA |") and f"| {mean:.0f} ({sd:.0f}) |" in line)
    assert "p, ours vs theirs" in page and row
    assert "## Against the authors' logged runs" in page
    run = [r for r in load_results(DOCS / "results").values() if r["kind"] == "learner"]
    assert f"Of the {len(run)} settings run here that they logged" in page
    assert "authors' runs" not in write_report(DOCS / "results", tmp_path / "plain").read_text()


COMPARISON = re.compile(r"<!-- begin generated: (comparison: (\S+) vs (\S+)) -->")


def test_the_committed_grid_comparisons_regenerate_from_the_committed_results(monkeypatch):
    """Every 'comparison: A vs B' block of the docs is what `ffire report A --compare B
    --page PAGE` writes from the committed results."""
    monkeypatch.chdir(DOCS.parent)  # the block names its folders from the repository root
    found = 0
    for page in sorted(DOCS.rglob("*.md")):
        for name, grid_dir, other_dir in COMPARISON.findall(page.read_text()):
            lines = comparison_lines(load_results(Path(grid_dir)), load_results(Path(other_dir)))
            assert read_block(page, name) == block_body(lines), (page, name)
            found += 1
    assert found >= 1


def test_two_grids_side_by_side_by_hand(tmp_path):
    def result(setting, means, hide):
        return dict(kind="learner", setting=setting, final_mean=means,
                    fire_config=FireConfig(hide_after_offgrid_move=hide).to_dict(),
                    learner=LearnerConfig().to_dict())
    # the paper: 10x10 1000-demo SARSA 1607, Q-network 907
    grid_ = {"N10_d1000_sarsa": result("N10_d1000_sarsa", [1600.0, 1610.0, 1620.0], True)}
    other = {"N10_d1000_sarsa": result("N10_d1000_sarsa", [1000.0, 1010.0, 1020.0], False),
             "N10_d1000_q": result("N10_d1000_q", [950.0, 960.0, 970.0], False)}
    lines = comparison_lines(grid_, other)
    assert lines[0] == ("| setting | `hide_after_offgrid_move=true` | `hide_after_offgrid_move=false` "
                        "| paper | paper inside: left / right |")
    assert lines[2] == ("| 10×10, 1000 demos, Q-Network | not run | 960 (10) [935, 985] | 907 "
                        "| – / no, above |")
    assert lines[3].startswith("| 10×10, 1000 demos, SARSA | 1610 (10) [1585, 1635] | 1010 (10)")
    assert lines[3].endswith("| 1607 | yes / no, below |")
    assert lines[-1] == ("The paper's mean inside the 95 % interval: 1 of 1 settings with "
                         "`hide_after_offgrid_move=true`, 0 of 2 with `hide_after_offgrid_move=false`.")
    with pytest.raises(ValueError, match="same options"):
        comparison_lines(grid_, grid_)


def test_report_compare_refuses_without_a_page(capsys):
    assert cli.main(["report", "docs/results", "--compare", "docs/results"]) == 2
    assert "--compare OTHER needs the paper suite and --page FILE" in capsys.readouterr().err
