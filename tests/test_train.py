"""Training loop, CLI, determinism, kill + resume, bad input, evaluate."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from baselines.agents.demos import generate_demos, save_demos
from baselines.learning.config import LearnerConfig
from baselines.runs.folder import CHECKPOINT, PART, worker_dir
from baselines.learning.trainer import Stream, Trainer, stream_seed
from reference import replay_contents, whole_stack
from waiting import descendants, holding, running, wait_for, wait_for_exit
from ffire_marl.config import FireConfig

ROOT = Path(__file__).resolve().parents[1]
FIRE = FireConfig()


def _cli(*args, check=True, timeout=120):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.run([sys.executable, "-m", "baselines.cli", *map(str, args)], cwd=ROOT,
                       env=env, capture_output=True, text=True, timeout=timeout)
    if check and p.returncode != 0:
        raise AssertionError(f"exit {p.returncode}\nstdout:{p.stdout}\nstderr:{p.stderr}")
    return p


def _in_process(argv):
    from baselines import cli

    return cli.main(argv)


# --------------------------------------------------------------------------------------
# the loop itself
# --------------------------------------------------------------------------------------
def test_target_refresh_every_20_steps_and_per_episode_option():
    tr = Trainer(FIRE, LearnerConfig.for_algo("q"), [0, 1], episodes=1000, demos=None)
    for _ in range(65):
        tr.step()
    assert list(tr.env_steps) == [65, 65]
    assert list(tr.learner.target_refreshes) == [3, 3]  # steps 20, 40, 60
    for _ in range(15):
        tr.step()
    assert list(tr.learner.target_refreshes) == [4, 4]
    tr2 = Trainer(FIRE, LearnerConfig.for_algo("q", target_update_unit="episodes", target_update=2),
                  [0], episodes=1000)
    while tr2.episodes_done[0] < 7:
        tr2.step()
    assert tr2.learner.target_refreshes[0] == 3  # after episodes 2, 4, 6


def test_target_equals_online_right_after_refresh():
    tr = Trainer(FIRE, LearnerConfig.for_algo("dueling-q"), [3], episodes=1000, demos=2)
    for _ in range(40):
        tr.step()
    assert tr.learner.target_refreshes[0] == 2
    assert torch.equal(tr.learner.target, tr.learner.online)
    tr.step()
    assert not torch.equal(tr.learner.target, tr.learner.online)


def test_demo_prefill_is_exactly_the_runs_demos():
    tr = Trainer(FIRE, LearnerConfig.for_algo("sarsa"), [0, 7], episodes=10, demos=3)
    for r, seed in enumerate([0, 7]):
        d = generate_demos(FIRE, 3, seed=stream_seed(seed, Stream.DEMOS))
        c = replay_contents(tr.replay, r)
        assert len(c["actions"]) == len(d.actions) == tr.demo_transitions[r]
        np.testing.assert_array_equal(c["obs"], d.obs.reshape(len(d.actions), -1))
        np.testing.assert_array_equal(c["next_obs"], d.next_obs.reshape(len(d.actions), -1))
        for k in ("actions", "rewards", "next_actions", "dones"):
            np.testing.assert_array_equal(c[k], getattr(d, k))
    assert tr.replay.unbounded.all()


def test_sarsa_stores_the_next_action_actually_taken():
    tr = Trainer(FIRE, LearnerConfig.for_algo("dueling-sarsa"), [1], episodes=1000)
    for _ in range(300):
        tr.step()
    c = replay_contents(tr.replay, 0)
    n = len(c["actions"])
    nonterm = np.flatnonzero(~c["dones"][:-1])
    assert len(nonterm) > 100
    # a' stored with transition i is the action of transition i + 1, and s' its s
    np.testing.assert_array_equal(c["next_actions"][nonterm], c["actions"][nonterm + 1])
    np.testing.assert_array_equal(c["next_obs"][nonterm], c["obs"][nonterm + 1])
    assert n == 300


def test_runs_stop_after_their_episodes():
    tr = Trainer(FIRE, LearnerConfig.for_algo("q"), [0, 1, 2], episodes=3)
    rows = []
    while not tr.finished:
        rows += tr.step()
    assert sorted((r, e) for r, e, *_ in rows) == [(r, e) for r in range(3) for e in range(3)]
    assert list(tr.episodes_done) == [3, 3, 3]
    steps = tr.env_steps.copy()
    assert np.all(steps == [sum(x[3] for x in rows if x[0] == r) for r in range(3)])


def test_training_only_the_runs_still_playing_changes_no_result(monkeypatch):
    """Runs end at different times; computing only their segments of the stack gives
    the same episodes and weights, bit for bit, as computing every run each step."""
    import baselines.learning.learner as learner_mod

    def train():
        tr = Trainer(FireConfig(invert_dug_plane=True), LearnerConfig.for_algo("dueling-q"),
                     [0, 1, 2, 3], episodes=4, demos=3)
        rows = []
        while not tr.finished:
            rows += tr.step()
        return rows, tr.learner.online.clone(), tr.env_steps.copy()

    rows, online, steps = train()
    assert len(set(steps)) > 1  # the runs did finish at different steps
    monkeypatch.setattr(learner_mod, "run_segments", whole_stack)
    full_rows, full_online, _ = train()
    assert rows == full_rows and torch.equal(online, full_online)


# --------------------------------------------------------------------------------------
# CLI: determinism, resume after SIGKILL
# --------------------------------------------------------------------------------------
TINY = ["--algo", "dueling-sarsa", "--demos", "3", "--seeds", "2", "--no-progress"]


def test_same_seeds_same_csv(tmp_path):
    for name in ("a", "b"):
        assert _in_process(["train", *TINY, "--episodes", "12", "--workers", "1",
                            "--out", str(tmp_path / name)]) == 0
    a = (tmp_path / "a" / "episodes.csv").read_bytes()
    assert a == (tmp_path / "b" / "episodes.csv").read_bytes()
    lines = a.decode().splitlines()
    assert lines[0] == "seed,episode,return,length,died,contained"
    assert len(lines) == 1 + 2 * 12
    cfg = json.loads((tmp_path / "a" / "config.json").read_text())
    assert cfg["algo"] == "dueling-sarsa" and cfg["seeds"] == [0, 1]
    assert cfg["fire_config"] == FIRE.to_dict() and cfg["learner"]["head"] == "dueling"


@pytest.mark.parametrize("workers,extra", [(1, []), (2, []), (1, ["--action-mask"])],
                         ids=["1", "2", "1-masked"])
def test_resume_after_sigkill_is_identical(tmp_path, workers, extra):
    args = ["--algo", "q", "--demos", "2", "--seeds", "2", "--episodes", "60",
            "--checkpoint-every", "5", "--workers", str(workers), "--no-progress", *extra]
    full, killed = tmp_path / "full", tmp_path / "killed"
    # killed as soon as episodes.csv holds rows past the last worker's checkpoint
    proc = subprocess.Popen([sys.executable, str(ROOT / "tests" / "kill_point.py"), str(workers - 1),
                             "train", *args, "--out", str(killed)], cwd=ROOT,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)), stdout=subprocess.DEVNULL)
    try:
        workers_started = wait_for_exit(proc, 120, "the run to be killed past the checkpoint")
    finally:  # a run that was not killed must not outlive the test
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL, "the run ended before rows passed a checkpoint"
    n_killed = len((killed / "episodes.csv").read_text().splitlines())
    assert n_killed < 1 + 2 * 60
    wait_for(lambda: not running(workers_started) and not holding(killed), 10,
             "the workers to die with their parent (PR_SET_PDEATHSIG)")
    _cli("train", "--resume", killed, "--no-progress")
    _cli("train", *args, "--out", full)
    assert (killed / "episodes.csv").read_bytes() == (full / "episodes.csv").read_bytes()
    for w in range(workers):
        assert (worker_dir(killed, w) / PART).read_bytes() == (worker_dir(full, w) / PART).read_bytes()
    # resuming a finished run is a no-op
    p = _cli("train", "--resume", killed, "--no-progress")
    assert "complete" in p.stdout


@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_a_signalled_run_checkpoints_where_it_stopped_and_resumes_identically(
        tmp_path, workers, sig, start_cli):
    # no checkpoint is scheduled before the end: one on disk is the stop's own
    args = ["--algo", "q", "--demos", "2", "--seeds", "2", "--episodes", "100",
            "--checkpoint-every", "1000", "--workers", str(workers), "--no-progress"]
    full, stopped = tmp_path / "full", tmp_path / "stopped"
    proc = start_cli("train", *args, "--out", stopped, own_group=True, stderr=subprocess.PIPE)
    csv = stopped / "episodes.csv"
    try:
        wait_for(lambda: (csv.exists() and len(csv.read_text().splitlines()) >= 11) or
                 proc.poll() is not None, 60, "ten rows of the run")
        assert proc.poll() is None, "run finished before it could be stopped"
        started = descendants(proc.pid)
        if sig == signal.SIGINT:
            os.killpg(proc.pid, sig)  # Ctrl-C: every process of the group
        else:
            proc.send_signal(sig)  # the parent alone: it must stop its workers
        started |= wait_for_exit(proc, 60, "the stopped run to exit")
    finally:  # a run that did not stop must not outlive the test
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    _, err = proc.communicate()
    assert proc.returncode == 130 and "--resume" in err.decode()
    wait_for(lambda: not running(started) and not holding(stopped), 10,
             "every process of the stopped run to exit")
    from baselines.runs.checkpoint import load_checkpoint

    for w in range(workers):
        state = load_checkpoint(worker_dir(stopped, w) / CHECKPOINT)
        assert state["csv_bytes"] == (worker_dir(stopped, w) / PART).stat().st_size  # no row lost
        assert 0 < min(state["trainer"]["episodes_done"]) and \
            max(state["trainer"]["episodes_done"]) < 100
    _cli("train", "--resume", stopped, "--no-progress")
    _cli("train", *args, "--out", full)
    assert (stopped / "episodes.csv").read_bytes() == (full / "episodes.csv").read_bytes()


@pytest.mark.parametrize("workers", [1, 2])
def test_resuming_a_finished_run_reports_its_recorded_totals(tmp_path, workers):
    # `ffire reproduce` killed between a setting's last episode and its result file
    # resumes it as already complete: its wall time must be the recorded one, not ~0
    from baselines.runs.checkpoint import load_checkpoint
    from baselines.runs.workers import train_run

    out = tmp_path / "run"
    assert _in_process(["train", *TINY, "--episodes", "8", "--workers", str(workers),
                        "--out", str(out)]) == 0
    cfg = json.loads((out / "config.json").read_text())
    summary = train_run(out, cfg, resume=True, progress=False)
    states = [load_checkpoint(worker_dir(out, w) / CHECKPOINT) for w in range(workers)]
    lengths = np.loadtxt(out / "episodes.csv", delimiter=",", skiprows=1)[:, 3]
    assert summary["already_complete"]
    assert summary["episodes"] == 2 * 8 and summary["env_steps"] == int(lengths.sum())
    assert summary["updates"] == sum(int(s["trainer"]["updates"]) for s in states) > 0
    assert summary["elapsed_s"] == max(float(s["elapsed"]) for s in states) > 0


def test_a_resumed_runs_rate_counts_all_its_invocations():
    from baselines.cli.train import describe_summary

    # 9000 updates over 100 s, of which this invocation ran the last 10 s
    summary = dict(episodes=20, env_steps=900, updates=9000, wall_s=10.0, elapsed_s=100.0,
                   workers=1)
    line = describe_summary(summary, resume=True)
    assert "(90 updates/s)" in line and "10.0 s this time, 100.0 s in all" in line
    fresh = describe_summary(dict(summary, wall_s=100.0), resume=False)
    assert "(90 updates/s)" in fresh and "in all" not in fresh


# --------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------
def test_unknown_algo_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as e:
        _in_process(["train", "--algo", "double-q", "--out", "x"])
    assert e.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_demos_file_for_another_grid(tmp_path, capsys):
    f = tmp_path / "d14.npz"
    save_demos(f, generate_demos(FIRE.replace(grid_size=14), 2, seed=0), FIRE.replace(grid_size=14), 0)
    out = tmp_path / "run"
    rc = _in_process(["train", *TINY, "--episodes", "3", "--demos-file", str(f), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "--demos-file" in err and "grid_size" in err
    assert not out.exists()
    # the right grid works and records the file's hash
    save_demos(tmp_path / "d10.npz", generate_demos(FIRE, 2, seed=0), FIRE, 0)
    assert _in_process(["train", "--algo", "q", "--seeds", "1", "--episodes", "2", "--no-progress",
                        "--demos-file", str(tmp_path / "d10.npz"), "--out", str(out)]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["demos"]["source"] == "file" and cfg["demos"]["episodes"] == 2


def test_out_dir_with_another_run_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    assert _in_process(["train", *TINY, "--episodes", "3", "--workers", "1", "--out", str(out)]) == 0
    before = (out / "episodes.csv").read_bytes()
    rc = _in_process(["train", *TINY, "--episodes", "5", "--workers", "1", "--out", str(out)])
    assert rc == 2 and "already holds another run" in capsys.readouterr().err
    rc = _in_process(["train", *TINY, "--episodes", "3", "--workers", "1", "--out", str(out)])
    assert rc == 2 and "--resume" in capsys.readouterr().err
    rc = _in_process(["train", "--resume", str(out), "--episodes", "5", "--no-progress"])
    assert rc == 2 and "episodes: 3 != 5" in capsys.readouterr().err
    assert (out / "episodes.csv").read_bytes() == before


def test_corrupt_or_truncated_checkpoint(tmp_path, capsys):
    out = tmp_path / "run"
    assert _in_process(["train", *TINY, "--episodes", "4", "--workers", "1",
                        "--checkpoint-every", "2", "--out", str(out)]) == 0
    ckpt = worker_dir(out, 0) / CHECKPOINT
    data = ckpt.read_bytes()
    csv_before = (out / "episodes.csv").read_bytes()
    for bad in (data[: len(data) // 2], b"garbage" * 10):
        ckpt.write_bytes(bad)
        rc = _in_process(["train", "--resume", str(out), "--no-progress"])
        err = capsys.readouterr().err
        assert rc == 2 and str(ckpt) in err and "corrupt or truncated" in err
        assert "Traceback" not in err
        assert (out / "episodes.csv").read_bytes() == csv_before
        rc = _in_process(["evaluate", str(out), "--episodes", "2", "--no-progress"])
        err = capsys.readouterr().err
        assert rc == 2 and str(ckpt) in err


def test_resume_without_a_run(tmp_path, capsys):
    rc = _in_process(["train", "--resume", str(tmp_path / "nothing"), "--no-progress"])
    assert rc == 2 and "holds no training run" in capsys.readouterr().err


# --------------------------------------------------------------------------------------
# evaluate
# --------------------------------------------------------------------------------------
def test_evaluate_prints_per_run_and_over_runs(tmp_path, capsys):
    out = tmp_path / "run"
    assert _in_process(["train", *TINY, "--episodes", "3", "--workers", "2", "--out", str(out)]) == 0
    capsys.readouterr()
    gif = tmp_path / "ep.gif"
    assert _in_process(["evaluate", str(out), "--episodes", "5", "--json", "--no-progress",
                        "--gif", str(gif)]) == 0
    res = json.loads(capsys.readouterr().out)
    assert [r["seed"] for r in res["runs"]] == [0, 1]
    assert all(r["episodes"] == 5 for r in res["runs"])
    assert res["over_runs"]["runs"] == 2 and gif.exists() and gif.stat().st_size > 0
    assert _in_process(["evaluate", str(out), "--episodes", "4", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "seed 0:" in text and "seed 1:" in text and "over 2 runs" in text


def test_a_run_whose_config_predates_a_field_resumes(tmp_path, capsys):
    out = tmp_path / "run"
    assert _in_process(["train", *TINY, "--episodes", "4", "--workers", "1",
                        "--checkpoint-every", "2", "--out", str(out)]) == 0
    full = (out / "episodes.csv").read_bytes()
    cfg = json.loads((out / "config.json").read_text())
    del cfg["fire_config"]["ignition_temperature"]
    (out / "config.json").write_text(json.dumps(cfg))
    capsys.readouterr()
    assert _in_process(["train", "--resume", str(out), "--no-progress"]) == 0
    assert "already complete" in capsys.readouterr().out
    assert (out / "episodes.csv").read_bytes() == full
