"""Policy files (one run's network on its own) and ``ffire show`` of a learned team."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from baselines import cli
from baselines.cli.show import SHIPPED_POLICY
from baselines.experiments.evaluate import TrainedRuns
from baselines.runs.policy_file import PolicyFileError, load_policy

TRAIN = ["train", "--algo", "dueling-q", "--n-bulldozers", "2", "--episodes", "4", "--seeds", "2",
         "--workers", "1", "--no-progress"]


@pytest.fixture(scope="module")
def team_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("team") / "run"
    assert cli.main(TRAIN + ["--out", str(out)]) == 0
    return out


def test_a_saved_policy_plays_as_its_run(team_run, tmp_path):
    path = tmp_path / "p.pt"
    assert cli.main(["evaluate", str(team_run), "--episodes", "3", "--gif-run", "1",
                     "--save-policy", str(path), "--no-progress"]) == 0
    saved, runs = load_policy(path), TrainedRuns(team_run)
    assert saved.seed == 1 and saved.fire == runs.fire and saved.provenance["seed"] == 1
    assert saved.provenance["evaluation"]["episodes"] == 3
    obs = np.random.default_rng(0).integers(0, 2, (5, 2, 4, 10, 10)).astype(np.int8)
    np.testing.assert_array_equal(saved.policy()(obs), runs.policy(1)(obs))
    assert torch.equal(saved.online[0], runs.params[1]) and not torch.equal(saved.online[0],
                                                                           runs.params[0])


def test_show_plays_a_checkpoint_under_its_rules(team_run, tmp_path, capsys):
    gif = tmp_path / "team.gif"
    assert cli.main(["show", "--checkpoint", str(team_run), "--gif", str(gif), "--png", "",
                     "--every", "1000"]) == 0
    out = capsys.readouterr().out
    assert "bulldozer_1" in out and gif.stat().st_size > 0
    assert cli.main(["show", "--checkpoint", str(team_run), "--grid-size", "14", "--gif", "",
                     "--png", ""]) == 2
    assert "trained with 10" in capsys.readouterr().err
    assert cli.main(["show", "--checkpoint", str(team_run), "--policy", "team", "--gif", "",
                     "--png", ""]) == 2


def test_show_runs_the_team_heuristic(tmp_path, capsys):
    assert cli.main(["show", "--policy", "team", "--n-bulldozers", "2", "--grid-size", "14",
                     "--gif", "", "--png", "", "--every", "1000"]) == 0
    assert "contained=True" in capsys.readouterr().out


def test_a_bad_policy_file_is_named(tmp_path):
    with pytest.raises(PolicyFileError, match="does not exist"):
        load_policy(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(PolicyFileError, match="corrupt"):
        load_policy(tmp_path / "junk.pt")
    torch.save({"format": "ffire-train-checkpoint", "format_version": 1}, tmp_path / "ck.pt")
    with pytest.raises(PolicyFileError, match="not an ffire policy file"):
        load_policy(tmp_path / "ck.pt")


def test_the_shipped_policy_is_the_papers_learner_and_says_where_it_came_from():
    p = load_policy(SHIPPED_POLICY)
    assert p.fire.grid_size == 10 and p.fire.n_bulldozers == 1
    assert p.learner.head == "dueling" and p.learner.target_rule == "sarsa"
    provenance = json.loads(SHIPPED_POLICY.with_suffix(".json").read_text())
    assert provenance["train_command"].startswith("ffire train --algo dueling-sarsa")
    assert provenance["evaluation"]["mean_return"] == pytest.approx(
        p.provenance["evaluation"]["mean_return"])
    assert SHIPPED_POLICY.stat().st_size < 500_000
