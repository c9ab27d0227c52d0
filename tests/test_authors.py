"""The authors' logged runs as compact results (baselines.experiments.paper.authors) and
``ffire authors``: small logs written here, in their file naming."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from baselines.cli import main as ffire
from baselines.experiments.paper import authors

REPO = Path(__file__).resolve().parent.parent


def _write_logs(root, n_episodes=3000, runs=3):
    """Logs/10-sized with `runs` Dueling-SARSA runs of 1000 demonstrations (35,000
    starting memories) and Logs/14-sized with one Q-network run without; returns the
    per-run returns written."""
    rng = np.random.default_rng(0)
    written = {}
    for sub, algo, memories, k in (("10-sized", "BOTH", 35000, runs), ("14-sized", "DQN", 0, 1)):
        (root / sub).mkdir(parents=True)
        for run in range(k):
            returns = rng.normal(500, 300, n_episodes).round(1)
            name = f"{algo}{run}-{sub[:2]}s-10k-{memories}m-06-21-1649"
            (root / sub / name).write_text(json.dumps({"total_rewards": returns.tolist()}))
            written.setdefault(sub, []).append(returns)
    (root / "10-sized" / "README.txt").write_text("not a log")  # skipped by name
    return written


def test_derive_writes_the_compact_form_of_each_setting(tmp_path):
    written = _write_logs(tmp_path / "Logs")
    paths = authors.derive(tmp_path / "Logs", tmp_path / "out")
    assert sorted(p.name for p in paths) == ["N10_d1000_dueling-sarsa.json", "N14_d0_q.json"]
    got = authors.load(tmp_path / "out")
    r = got["N10_d1000_dueling-sarsa"]
    runs = written["10-sized"]
    assert (r["runs"], r["episodes"], r["last"], r["curve_block"]) == (3, 3000, 2500, 50)
    np.testing.assert_allclose(r["final_mean"], [x[-2500:].mean() for x in runs], atol=5e-4)
    np.testing.assert_allclose(r["curve"][1][2], runs[1][100:150].mean(), atol=0.05)
    assert np.shape(r["curve"]) == (3, 60)
    assert got["N14_d0_q"]["runs"] == 1
    assert "N10_d0_q" in authors.missing_settings(got)
    assert "N10_d1000_dueling-sarsa" not in authors.missing_settings(got)


def test_runs_of_unequal_length_are_refused():
    with pytest.raises(ValueError, match="different numbers of episodes"):
        authors.compact([np.zeros(3000), np.zeros(2950)])
    with pytest.raises(ValueError, match="at least 2500"):
        authors.compact([np.zeros(2000)])


def test_load_refuses_files_of_another_kind(tmp_path):
    (tmp_path / "N10_d0_q.json").write_text(json.dumps({"kind": "learner", "setting": "N10_d0_q"}))
    with pytest.raises(ValueError, match="not a file of the authors' runs"):
        authors.load(tmp_path)
    (tmp_path / "N10_d0_q.json").write_text("{not json")
    with pytest.raises(ValueError, match="not a file of the authors' runs"):
        authors.load(tmp_path)
    with pytest.raises(ValueError, match="ffire authors --logs"):
        authors.load(tmp_path / "absent")


def test_against_authors_is_the_rank_test_of_the_final_means():
    ours = dict(setting="s", last=2500, final_mean=[1.0, 2.0, 3.0])
    theirs = dict(setting="s", last=2500, final_mean=[10.0, 11.0, 12.0, 13.0])
    c = authors.against_authors(ours, theirs)
    # every one of ours below every one of theirs: exact two-sided p = 2 / C(7, 3)
    assert c["p"] == pytest.approx(2 / 35)
    assert (c["ours"], c["theirs"], c["n_ours"], c["n_theirs"]) == (2.0, 11.5, 3, 4)
    assert c["sd_theirs"] == pytest.approx(np.std([10, 11, 12, 13], ddof=1))
    with pytest.raises(ValueError, match="last 1000"):
        authors.against_authors(dict(ours, last=1000), theirs)


@pytest.mark.parametrize("printed, logged, same", [(221, 221.79, True), (-40, -40.9, True),
                                                    (222, 221.79, False), (-41, -40.9, False)])
def test_the_paper_drops_the_decimals(printed, logged, same):
    assert authors.printed_vs_logged(printed, logged) is same


def test_the_command_writes_the_folder_and_names_a_wrong_one(tmp_path, capsys):
    _write_logs(tmp_path / "Logs")
    assert ffire(["authors", "--logs", str(tmp_path / "Logs"), "--out", str(tmp_path / "o")]) == 0
    assert len(list((tmp_path / "o").glob("*.json"))) == 2
    assert ffire(["authors", "--logs", str(tmp_path / "Logs" / "10-sized"),
                  "--out", str(tmp_path / "q")]) == 2
    assert "10-sized/10-sized: not found" in capsys.readouterr().err
    assert ffire(["authors", "--logs", str(tmp_path / "nowhere"), "--out", str(tmp_path / "p")]) == 2
    assert "nowhere/10-sized: not found" in capsys.readouterr().err


def test_the_committed_authors_files_hold_every_setting_of_ten_runs():
    got = authors.load(REPO / "docs" / "results" / "authors")
    assert authors.missing_settings(got) == []
    assert {r["runs"] for r in got.values()} == {10}
