"""The ``ffire`` entry point: dispatch, and the ``show`` end-to-end run."""

from __future__ import annotations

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
