"""Generated blocks in hand-written pages (baselines.experiments.generated)."""

from __future__ import annotations

from pathlib import Path

import pytest

from baselines.experiments import generated

PAGE = """# Title

text before
<!-- begin generated: summary -->
old line
<!-- end generated: summary -->
text after
"""


def test_write_block_replaces_only_the_body(tmp_path):
    page = tmp_path / "README.md"
    page.write_text(PAGE)
    generated.write_block(page, "summary", ["new line 1", "new line 2"])
    assert page.read_text() == PAGE.replace("old line", "new line 1\nnew line 2")
    assert generated.read_block(page, "summary") == generated.block_body(["new line 1", "new line 2"])
    generated.write_block(page, "summary", ["new line 1", "new line 2"])  # idempotent
    assert page.read_text() == PAGE.replace("old line", "new line 1\nnew line 2")


@pytest.mark.parametrize("text, problem", [
    (PAGE.replace("<!-- end generated: summary -->\n", ""), "found 1 and 0"),
    (PAGE + "<!-- begin generated: summary -->\n", "found 2 and 1"),
    ("<!-- end generated: summary -->\n<!-- begin generated: summary -->\n", "comes before"),
])
def test_a_page_without_one_well_formed_block_is_refused(tmp_path, text, problem):
    page = tmp_path / "README.md"
    page.write_text(text)
    with pytest.raises(ValueError, match=problem):
        generated.write_block(page, "summary", ["x"])
    assert page.read_text() == text  # nothing written


def test_another_blocks_name_is_not_this_block(tmp_path):
    page = tmp_path / "README.md"
    page.write_text(PAGE)
    with pytest.raises(ValueError, match="found 0 and 0"):
        generated.read_block(page, "speed")


def test_a_missing_page_is_named_not_created(tmp_path, capsys):
    from baselines import cli

    page = tmp_path / "nowhere.md"
    with pytest.raises(ValueError, match="no such page"):
        generated.write_block(page, "summary", ["x"])
    with pytest.raises(ValueError, match="no such page"):
        generated.read_block(page, "summary")
    assert not page.exists()
    ablations = Path(__file__).resolve().parents[1] / "docs/results/ablations/wind_k1_ds"
    assert cli.main(["report", str(ablations), "--suite", "ablations", "--page", str(page)]) == 2
    assert "nowhere.md: no such page" in capsys.readouterr().err
