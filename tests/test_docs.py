"""What the README and the docs promise: links that lead somewhere, a short front page whose
figures are all generated or linked, and generated blocks whose markers pair up."""

from __future__ import annotations

import re
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
PAGES = [README, *sorted((ROOT / "docs").rglob("*.md"))]  # the generated ones under results/ too
MAX_README_LINES = 120
# the pytest command of the README, which .ci/run runs verbatim
TEST_COMMAND = ".venv/bin/python -m pytest -q"

FENCE = re.compile(r"^(```|~~~).*?^\1[^\n]*$", re.M | re.S)
INLINE_CODE = re.compile(r"`[^`\n]*`")
LINK = re.compile(r"!?\[(?P<text>[^\]]*)\]\((?P<target>[^)\s]+)(?:\s+\"[^\"]*\")?\)")
HEADING = re.compile(r"^(#{1,6})[ \t]+(.*?)[ \t]*#*[ \t]*$", re.M)
HTML_ANCHOR = re.compile(r"<a\s+(?:id|name)=\"([^\"]+)\"", re.I)
COMMENT = re.compile(r"<!--.*?-->", re.S)
BLOCK_MARKER = re.compile(r"<!-- (begin|end) generated: (.+?) -->")


def _without_fences(text: str) -> str:
    """``text`` with its fenced blocks blanked, their lines kept (so that errors can name
    a line): a heading or link inside one is an example."""
    return FENCE.sub(lambda m: "\n" * m.group(0).count("\n"), text)


def _without_code(text: str) -> str:
    """``text`` with fenced blocks and inline code blanked."""
    return INLINE_CODE.sub("``", _without_fences(text))


def github_slug(heading: str) -> str:
    """The anchor GitHub gives a heading: its text, lower-cased, without punctuation
    (letters, digits, ``_`` and ``-`` stay), spaces as hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link's text only
    text = re.sub(r"<[^>]+>", "", text).replace("`", "").lower()
    kept = [c for c in text if c in " -" or unicodedata.category(c)[0] in "LMN" or c == "_"]
    return "".join(kept).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    """The anchors of a page: its headings' (``-1``, ``-2`` on repeats) and explicit
    ``<a id=...>`` ones."""
    text = page.read_text()
    found: set[str] = set(HTML_ANCHOR.findall(text))
    seen: dict[str, int] = {}
    for m in HEADING.finditer(_without_fences(text)):
        slug = github_slug(m.group(2))
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        found.add(slug if n == 0 else f"{slug}-{n}")
    return found


def relative_links(page: Path) -> list[tuple[int, str]]:
    """(line, target) of each link or image of ``page`` into the repository."""
    text = _without_code(COMMENT.sub(lambda m: "\n" * m.group(0).count("\n"), page.read_text()))
    out = []
    for m in LINK.finditer(text):
        target = m.group("target").strip("<>")
        if re.match(r"[a-z][a-z0-9+.-]*:", target, re.I):  # http:, https:, mailto:
            continue
        out.append((text.count("\n", 0, m.start()) + 1, target))
    return out


def broken_links(page: Path, root: Path = ROOT) -> list[str]:
    """Each link of ``page`` to a file that does not exist, or to an anchor that a
    Markdown file does not have, named by the page's path under ``root`` and its line."""
    problems = []
    for line, target in relative_links(page):
        path_part, _, anchor = target.partition("#")
        dest = (page.parent / path_part).resolve() if path_part else page
        where = f"{page.relative_to(root)}:{line}: {target}"
        if not dest.exists():
            problems.append(f"{where} (no such file)")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            problems.append(f"{where} (no such heading or anchor in {dest.name})")
    return problems


# -- the checkers, on hand-written cases ---------------------------------------------------

def test_slugs_follow_github():
    assert github_slug("The multi-bulldozer benchmark (`ffire benchmark`, "
                       "`baselines/experiments/multi/`)") == (
        "the-multi-bulldozer-benchmark-ffire-benchmark-baselinesexperimentsmulti")
    assert github_slug("Rewards for k > 1") == "rewards-for-k--1"
    assert github_slug("Vector env / autoreset") == "vector-env--autoreset"
    assert github_slug("Deaths: `dead_agents=\"remove\"` or `\"stay\"`") == (
        "deaths-dead_agentsremove-or-stay")
    assert github_slug("10×10, 1000 demonstrations, Dueling Q: 1035 [769, 1301]") == (
        "1010-1000-demonstrations-dueling-q-1035-769-1301")


def test_the_link_checker_finds_a_missing_file_a_missing_anchor_and_skips_code(tmp_path):
    (tmp_path / "other.md").write_text("# Top\n## Same\n## Same\n<a id=\"old-name\"></a>\n")
    page = tmp_path / "page.md"
    page.write_text(
        "[ok](other.md#top) [twice](other.md#same-1) [kept](other.md#old-name) [self](#here-ffire-x)\n"
        "## Here (`ffire x`)\n"
        "[gone](missing.md) [bad anchor](other.md#nowhere) ![img](figs/none.png)\n"
        "`[in code](nowhere.md)` [web](https://example.org/x.md)\n"
        "```\n[in a block](nowhere.md)\n# not a heading\n```\n"
        "<!-- [in a comment](nowhere.md) -->\n"
        "[not here](#not-a-heading)\n")
    assert broken_links(page, root=tmp_path) == [
        "page.md:3: missing.md (no such file)",
        "page.md:3: other.md#nowhere (no such heading or anchor in other.md)",
        "page.md:3: figs/none.png (no such file)",
        "page.md:10: #not-a-heading (no such heading or anchor in page.md)",
    ]


# -- the pages -------------------------------------------------------------------------

@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_leads_to_a_file_and_its_anchor(page):
    assert broken_links(page) == []


def test_the_readme_links_to_each_doc():
    linked = {target.partition("#")[0] for _, target in relative_links(README)}
    assert {f"docs/{p.name}" for p in DOCS} <= linked


def test_the_readme_is_a_front_page():
    lines = README.read_text().splitlines()
    assert len(lines) <= MAX_README_LINES, f"README.md has {len(lines)} lines"


def test_the_readme_starts_with_the_two_commands_and_ci_runs_its_test_command():
    text = README.read_text()
    first_block = FENCE.search(text).group(0).splitlines()
    assert any(line.endswith("ffire show --policy trained") for line in first_block)
    assert TEST_COMMAND in first_block
    assert TEST_COMMAND in (ROOT / ".ci" / "run").read_text().splitlines()


def _prose(text: str) -> str:
    """What a reader sees as the README's own words: no code, link targets, comments or
    generated blocks (their numbers are written by the command that measures them)."""
    text = re.sub(r"<!-- begin generated: ([\w-]+) -->.*?<!-- end generated: \1 -->", "",
                  text, flags=re.S)
    text = COMMENT.sub("", _without_code(text))
    return LINK.sub(lambda m: m.group("text"), text)


def test_the_readme_types_no_figure_by_hand():
    """Every figure on the front page is generated or linked: its prose holds no digit."""
    found = [line for line in _prose(README.read_text()).splitlines() if re.search(r"\d", line)]
    assert found == []
    assert re.search(r"\d", _prose("ran 71 cells `--seeds 5` [page](a_2.md)\n"))  # it can fail
    assert not re.search(r"\d", _prose("`--seeds 5` [page](a_2.md) <!-- 3 -->\n"))


def generated_blocks(text: str) -> list[str]:
    """The names of the well-formed generated blocks of ``text``; ValueError on markers
    that do not pair (an end without its begin, a block inside another, one left open)."""
    names, open_name = [], None
    for m in BLOCK_MARKER.finditer(text):
        kind, name = m.groups()
        if kind == "begin":
            if open_name is not None:
                raise ValueError(f"block {name!r} begins inside block {open_name!r}")
            open_name = name
        else:
            if name != open_name:
                raise ValueError(f"block {name!r} ends but {open_name!r} is open")
            names.append(name)
            open_name = None
    if open_name is not None:
        raise ValueError(f"block {open_name!r} is never ended")
    if len(set(names)) != len(names):
        raise ValueError(f"a block appears twice: {names}")
    return names


@pytest.mark.parametrize("text, problem", [
    ("<!-- begin generated: a -->\n", "never ended"),
    ("<!-- end generated: a -->\n", "ends but None"),
    ("<!-- begin generated: a -->\n<!-- begin generated: b -->\n", "inside"),
    ("<!-- begin generated: a -->\n<!-- end generated: b -->\n", "ends but 'a'"),
    ("<!-- begin generated: a -->\n<!-- end generated: a -->\n" * 2, "twice"),
])
def test_unpaired_markers_are_found(text, problem):
    with pytest.raises(ValueError, match=problem):
        generated_blocks(text)


def test_the_generated_blocks_are_paired():
    assert generated_blocks(README.read_text()) == ["benchmark-summary", "reproduction-summary"]
    for page in PAGES[1:]:
        generated_blocks(page.read_text())  # raises on a marker out of place
