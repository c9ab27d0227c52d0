"""The ``ffire`` entry point: dispatch, and the ``show`` end-to-end run."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from baselines import cli


def test_show_writes_gif_and_png_and_reports_the_episode(tmp_path, capsys):
    gif, png = tmp_path / "ep.gif", tmp_path / "ep.png"
    assert cli.main(["show", "--seed", "3", "--gif", str(gif), "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert "episode over after" in out and "contained=" in out
    with Image.open(gif) as im:
        n_frames = im.n_frames
    steps = int(out.split("episode over after ")[1].split(" steps")[0])
    # the reset frame plus one per step; Pillow merges identical consecutive frames
    assert steps // 2 < n_frames <= steps + 1
    assert Image.open(png).size == Image.open(gif).size


def test_show_is_deterministic_under_a_seed(tmp_path, capsys):
    outs = []
    for _ in range(2):
        cli.main(["show", "--seed", "5", "--policy", "random", "--gif", "", "--png", ""])
        outs.append(capsys.readouterr().out)
    assert outs[0] == outs[1]


def test_show_draws_a_scenario_and_the_frame_asked_for(tmp_path, capsys):
    png = tmp_path / "f.png"
    args = ["show", "--scenario", "village", "--grid-size", "16", "--seed", "1", "--gif", "",
            "--png", str(png), "--png-step", "0"]
    assert cli.main(args) == 0
    assert "contained=" in capsys.readouterr().out
    picture = np.asarray(Image.open(png))
    assert picture.shape == (16 * 32, 16 * 32, 3)
    assert (picture == (205, 150, 50)).all(axis=2).any()  # the village's houses, in ochre
    assert (picture[::32, ::32] == (220, 30, 30)).all(axis=2).sum() == 1  # step 0: one fire


def test_unknown_command_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["fly"])
    assert e.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_every_command_builds_its_parser():
    parser = cli.build_parser()
    for name in cli.COMMANDS:
        with pytest.raises(SystemExit) as e:
            parser.parse_args([name, "--help"])
        assert e.value.code == 0


def test_python_dash_m_runs_the_same_command():
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    p = subprocess.run([sys.executable, "-m", "baselines.cli", "--help"], cwd=root,
                       capture_output=True, text=True)
    assert p.returncode == 0 and all(name in p.stdout for name in cli.COMMANDS)


@pytest.mark.parametrize("preset, inverted", [(None, False), ("paper", False),
                                              ("implementation", True)])
def test_baseline_and_train_choose_the_preset_by_name(preset, inverted, tmp_path, capsys):
    import json

    flag = [] if preset is None else ["--preset", preset]
    assert cli.main(["baseline", "--episodes", "3", "--num-envs", "3", "--no-progress",
                     "--json", *flag]) == 0
    assert json.loads(capsys.readouterr().out)["config"]["invert_dug_plane"] is inverted
    out = tmp_path / "run"
    assert cli.main(["train", "--algo", "q", "--seeds", "1", "--episodes", "2", "--no-progress",
                     "--out", str(out), *flag]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["fire_config"]["invert_dug_plane"] is inverted
    assert cfg["fire_config"]["hide_after_offgrid_move"] is inverted
    capsys.readouterr()
    # the old flag spelling still works, and gives the implementation preset
    assert cli.main(["baseline", "--episodes", "3", "--num-envs", "3", "--no-progress",
                     "--json", "--invert-dug-plane"]) == 0
    assert json.loads(capsys.readouterr().out)["config"]["invert_dug_plane"] is True


def test_resuming_under_another_preset_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["train", "--algo", "q", "--seeds", "1", "--episodes", "2", "--no-progress",
                     "--out", str(out)]) == 0
    capsys.readouterr()
    assert cli.main(["train", "--resume", str(out), "--preset", "implementation",
                     "--no-progress"]) == 2
    assert "invert_dug_plane: False != True" in capsys.readouterr().err
    assert cli.main(["train", "--resume", str(out), "--preset", "paper", "--no-progress"]) == 0


def test_an_impossible_rule_is_a_clear_error(capsys):
    assert cli.main(["baseline", "--grid-size", "3", "--episodes", "2", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "grid_size must be an integer >= 5" in err and "Traceback" not in err


def test_plot_writes_the_learning_curve_and_its_statistics(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["train", "--algo", "sarsa", "--seeds", "3", "--episodes", "4",
                     "--no-progress", "--out", str(out)]) == 0
    capsys.readouterr()
    png = tmp_path / "curve.png"
    assert cli.main(["plot", str(out), "--out", str(png), "--smooth", "2", "--last", "2"]) == 0
    text = capsys.readouterr().out
    assert Image.open(png).size[0] > 300
    rows = np.loadtxt(out / "episodes.csv", delimiter=",", skiprows=1)
    per_seed = [rows[rows[:, 0] == s][:, 2][-2:].mean() for s in range(3)]
    assert f"last 2 episodes: mean {np.mean(per_seed):.1f}" in text
    # the interval is Student-t with 2 degrees of freedom (4.303), not the normal 1.96
    half = 4.302653 * np.std(per_seed, ddof=1) / np.sqrt(3)
    assert f"[{np.mean(per_seed) - half:.1f}, {np.mean(per_seed) + half:.1f}]" in text


def test_a_missing_baselines_extra_is_named(monkeypatch, capsys):
    import importlib

    real = importlib.import_module

    def without_torch(name, *args):
        if name == "baselines.cli.train":
            raise ModuleNotFoundError("No module named 'torch'", name="torch")
        return real(name, *args)

    monkeypatch.setattr(importlib, "import_module", without_torch)
    assert cli.main(["train", "--algo", "q", "--out", "x"]) == 2
    assert "pip install 'ffire_marl[baselines]'" in capsys.readouterr().err
