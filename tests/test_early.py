"""``ffire early``: the authors' logs read by name, windows of episodes, the rank test."""

from __future__ import annotations

import json

import numpy as np
import pytest

from baselines import cli
from baselines.experiments.paper.early import (compare, curve_window_means, demos_of_memories,
                                         read_authors_logs, window_means)


def _log(folder, name, returns):
    (folder / name).write_text(json.dumps({"total_rewards": list(returns), "n_episodes": len(returns)}))


@pytest.fixture
def logs(tmp_path):
    folder = tmp_path / "Logs"
    folder.mkdir()
    for run in range(3):  # returns 100 + run in episodes 0..9, then 500 + run
        _log(folder, f"DDQN{run}-10s-10k-36229m-06-20-1658",
             [100.0 + run] * 10 + [500.0 + run] * 10)
        _log(folder, f"DQN{run}-10s-10k-3496m-06-20-1159", [-900.0] * 20)
    _log(folder, "BOTH0-14s-10k-0m-06-26-0014", [1.0] * 20)
    (folder / "README.md").write_text("not a log")
    return folder


def test_logs_are_read_by_their_names(logs):
    got = read_authors_logs(logs)
    assert sorted(got) == [(10, 100, "q"), (10, 1000, "dueling-q"), (14, 0, "dueling-sarsa")]
    assert len(got[(10, 1000, "dueling-q")]) == 3
    assert [demos_of_memories(m) for m in (0, 3496, 36229, 48708)] == [0, 100, 1000, 1000]
    (logs / "DQN9-10s-10k-0m-06-20-1159").write_bytes(b"\x89HDF")
    with pytest.raises(ValueError, match="DQN9-10s-10k-0m"):
        read_authors_logs(logs)


def test_windows_of_runs_and_of_stored_curves():
    runs = [np.arange(20.0), np.arange(20.0) + 1]
    np.testing.assert_allclose(window_means(runs, 0, 10), [4.5, 5.5])
    with pytest.raises(ValueError, match="fewer than 30"):
        window_means(runs, 10, 30)
    result = {"curve_block": 5, "curve": [[0.0, 2.0, 4.0, 6.0], [1.0, 1.0, 1.0, 1.0]]}
    np.testing.assert_allclose(curve_window_means(result, 5, 15), [3.0, 1.0])
    with pytest.raises(ValueError, match="blocks"):
        curve_window_means(result, 0, 7)


def test_the_rank_test_is_two_sided_and_exact_for_small_samples():
    # every one of ours below every one of theirs, 3 and 3: p = 2 / C(6, 3) = 0.1
    c = compare(np.array([1.0, 2.0, 3.0]), np.array([4.0, 5.0, 6.0]))
    assert c["p"] == pytest.approx(0.1) and c["ours"] == 2.0 and c["theirs"] == 5.0
    assert compare(np.array([4.0, 5.0, 6.0]), np.array([1.0, 2.0, 3.0]))["p"] == pytest.approx(0.1)


def test_the_command_prints_ours_beside_theirs(logs, tmp_path, capsys):
    results = tmp_path / "results"
    results.mkdir()
    (results / "N10_d1000_dueling-q.json").write_text(json.dumps(
        {"curve_block": 5, "curve": [[s, s, 7.0 + s, 7.0 + s] for s in range(4)]}))
    assert cli.main(["early", "--logs", str(logs), "--grid-size", "10", "--demos", "1000",
                     "--results", str(results), "--windows", "0:10", "10:20"]) == 0
    row = [line for line in capsys.readouterr().out.splitlines() if "| dueling-q |" in line]
    # ours 0..3 and 7..10 (means 2 and 8), theirs 100..102 and 500..502; 4 runs all
    # below 3, no ties: the exact two-sided p = 2 / C(7, 3)
    assert row == [f"| dueling-q | `{results}` | 4, 3 | 2 | 101 | {2 / 35:.3f} | 8 | 501 | "
                   f"{2 / 35:.3f} |"]
    assert cli.main(["early", "--logs", str(tmp_path / "nowhere")]) == 2
