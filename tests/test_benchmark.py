"""``ffire benchmark`` and ``ffire report --suite multi``: the cells, what a cell measures,
resuming, refusals, and the committed report rebuilt from ``docs/results/multi``."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from baselines.agents.rollout import EpisodeLog, run_episodes
from baselines.agents.team import TeamPolicy
from baselines.cli import main as cli
from baselines.experiments.multi import figures as multi_figures
from baselines.experiments.generated import block_body, read_block
from baselines.experiments.multi.ablations import table as ablation_table
from baselines.experiments.multi.ablations import variants as ablation_variants
from baselines.experiments.multi.benchmark import benchmark, eval_seed, run_cell
from baselines.experiments.multi.cells import (EDITIONS, LEARNERS, Cell, Protocol,
                                               cell_fire_config, cells)
from baselines.experiments.multi.report import (REPORT, beats_team, cost, cost_by_learner,
                                               write_multi_report)
from baselines.experiments.multi.results import greedy_summary, training_summary
from baselines.experiments.plotting import pyplot
from baselines.experiments.suite import RESULTS, WORK_DIR

DOCS = Path(__file__).resolve().parent.parent / "docs"
TINY = Protocol(seeds=2, episodes=12, demos=4, frames=400, eval_episodes=6)


def check_cells(all_cells, number):
    for c in all_cells:
        ln = LEARNERS[c.learner]
        assert c.grid_size in ln.grid_sizes and c.n_bulldozers in ln.bulldozers
        assert (c.learner, c.scenario, c.grid_size, c.n_bulldozers) not in EDITIONS[number].cut
        assert Cell.from_name(c.name) == c
    kinds = [LEARNERS[c.learner].kind for c in all_cells]
    assert kinds.index("value") > len(kinds) - 1 - kinds[::-1].index("heuristic")  # heuristics first
    assert len({c.name for c in all_cells}) == len(all_cells)


def test_the_first_editions_cells():
    all_cells = cells(edition_number=1)
    check_cells(all_cells, 1)
    names = {c.name for c in all_cells}
    assert not any(c.learner == "vdn-ds" and c.n_bulldozers == 1 for c in all_cells)
    assert {c.grid_size for c in all_cells if c.learner in ("mappo", "dq", "vdn-ds")} == {14}
    assert {c.grid_size for c in all_cells if c.learner == "ds"} == {14, 20}
    assert "wildland-wind_N20_k4_ds" in names and "paper_N20_k4_ds" not in names  # the cut
    assert len(all_cells) == 71


def test_the_second_editions_cells():
    all_cells = cells()
    check_cells(all_cells, 2)
    learners = {c.learner for c in all_cells}
    assert set(EDITIONS[2].learners) == learners and not learners & {"mappo", "qmix", "mdq"}
    # every learner plays the wind fire at k = 4 (the edition's goal against k clockwise agents)
    assert {c.learner for c in all_cells if (c.scenario, c.grid_size, c.n_bulldozers)
            == ("wildland-wind", 14, 4)} == learners
    # a learner named outside its edition runs on all its N and k
    assert len(cells(learners=("mdq",))) == 6 and len(cells(learners=("ds",), edition_number=1)) == 11
    assert not any(LEARNERS[c.learner].option("mixer") == "vdn" and c.n_bulldozers == 1
                   for c in all_cells)  # VDN of one agent is the independent learner
    assert {c.grid_size for c in all_cells if c.learner == "modern-cnn"} <= {14, 20, 32}
    assert {c.grid_size for c in all_cells if c.learner == "modern-mlp"} <= {14, 20}


def test_the_second_editions_learners_see_no_agent_id_planes():
    for name in EDITIONS[2].learners:
        planes = cell_fire_config(Cell("wildland-wind", 14, 4, name)).observation_planes
        assert planes == ("non_burnable",) if name != "ds" else planes == ("non_burnable", "agent_id")
    assert cell_fire_config(Cell("paper", 14, 2, "modern-cnn")).observation_view == "egocentric"
    assert cell_fire_config(Cell("paper", 14, 2, "mdq")).observation_planes == ("agent_id",)


def test_a_cells_rules():
    team = cell_fire_config(Cell("wildland-wind", 14, 2, "team"))
    ds = cell_fire_config(Cell("wildland-wind", 14, 2, "ds"))
    assert team.max_cycles == 392 and team.wind_speed == 3.0 and team.terrain == "wildland"
    assert team.observation_planes == ("non_burnable",)
    assert ds.observation_planes == ("non_burnable", "agent_id")  # shared nets tell them apart
    assert cell_fire_config(Cell("paper", 14, 1, "ds")).observation_planes == ()
    assert cell_fire_config(Cell("paper", 14, 2, "ds"), {"max_cycles": 50}).max_cycles == 50


def test_unknown_learner_or_scenario_is_named():
    with pytest.raises(ValueError, match="unknown learner 'ppo'"):
        cells(learners=("ppo",))
    with pytest.raises(ValueError, match="unknown scenario 'moon'"):
        cells(scenarios=("moon",))


def test_training_summary_by_hand():
    s = training_summary([1, 2, 3, 4, 10], [2, 3, 4, 5, 6], 0.4)
    assert s["final_mean"] == 7.0 and s["last"] == 2 and s["env_steps"] == 20
    assert s["curve_steps"] == [2, 5, 9, 14, 20] and s["curve_return"] == [1, 2, 3, 4, 10]


def test_greedy_summary_reads_the_outcomes():
    log = EpisodeLog(returns=np.array([10.0, 20.0]), lengths=np.array([5, 7]),
                     died=np.array([False, True]), contained=np.array([True, False]),
                     contained_step=np.array([4, -1]),
                     undamaged_fraction=np.array([0.5, 0.25]))
    g = greedy_summary(log)
    assert (g["eval_return"], g["containment_rate"], g["death_rate"]) == (15.0, 0.5, 0.5)
    assert g["steps_to_containment"] == 4.0 and g["undamaged_fraction"] == 0.375


@pytest.fixture(scope="module")
def tiny_benchmark(tmp_path_factory):
    root = tmp_path_factory.mktemp("bench")
    todo = cells(scenarios=("wildland-wind",), grid_sizes=(14,), bulldozers=(2,),
                 learners=("team", "clockwise", "ds", "vdn-ds"))
    return root, todo, benchmark(root, todo, TINY, jobs=2, progress=False)


def test_a_benchmark_writes_every_cell_and_its_gif(tiny_benchmark):
    root, todo, results = tiny_benchmark
    assert [r["name"] for r in results] == [c.name for c in todo]
    for r in results:
        assert len(r["final_mean"]) == len(r["eval_return"]) == TINY.seeds
        assert (root / WORK_DIR / r["name"] / "best.gif").stat().st_size > 0
    ds = next(r for r in results if r["learner"] == "ds")
    assert ds["episodes"] == [TINY.episodes] * TINY.seeds


def test_a_heuristic_cell_is_its_policy_on_the_eval_seeds(tiny_benchmark):
    _, _, results = tiny_benchmark
    team = next(r for r in results if r["learner"] == "team")
    fire = cell_fire_config(Cell("wildland-wind", 14, 2, "team"))
    log = run_episodes(TeamPolicy(fire), fire, TINY.eval_episodes, seed=eval_seed(1))
    assert team["eval_return"][1] == pytest.approx(log.summary()["mean_return"])
    assert team["final_mean"] == team["eval_return"]


def test_rerun_skips_finished_cells_and_refuses_another_protocol(tiny_benchmark):
    root, todo, results = tiny_benchmark
    again = benchmark(root, todo, TINY, jobs=1, progress=False)
    assert again == results
    with pytest.raises(ValueError, match="protocol.episodes: 12 != 13"):
        benchmark(root, todo, Protocol(**{**TINY.to_dict(), "episodes": 13}), progress=False)


def test_value_learners_on_the_frames_budget_train_that_many_env_steps(tmp_path):
    protocol = Protocol(**{**TINY.to_dict(), "value_budget": "frames", "frames": 600})
    assert "value_budget" not in TINY.to_dict()  # the first edition's identities hold
    cell = Cell("paper", 14, 1, "ds")
    r = run_cell(str(tmp_path), cell, protocol.to_dict(), {"fire": {}, "learner": {}})
    assert r["identity"]["protocol"]["value_budget"] == "frames"
    assert all(1 <= e < protocol.frames for e in r["env_steps"])  # the last episode dropped
    run = json.loads((tmp_path / WORK_DIR / cell.name / "config.json").read_text())
    assert run["max_env_steps"] == protocol.frames
    with pytest.raises(ValueError, match="value_budget"):
        Protocol(value_budget="steps")


def test_a_result_of_other_rules_copied_in_is_refused(tiny_benchmark, tmp_path):
    root, todo, _ = tiny_benchmark
    shutil.copytree(root / RESULTS, tmp_path / RESULTS)
    with pytest.raises(ValueError, match="max_cycles"):
        benchmark(tmp_path, todo, TINY, options={"fire": {"max_cycles": 50}, "learner": {}},
                  progress=False)


def test_a_cell_without_its_result_is_rebuilt_from_its_run_to_the_same_result(tiny_benchmark,
                                                                                tmp_path):
    root, todo, results = tiny_benchmark
    ds = next(c for c in todo if c.learner == "ds")
    shutil.copytree(root / WORK_DIR / ds.name, tmp_path / WORK_DIR / ds.name)
    (tmp_path / WORK_DIR / ds.name / "episodes.csv").unlink()  # rebuilt from the workers' parts
    again = benchmark(tmp_path, [ds], TINY, progress=False)[0]
    want = next(r for r in results if r["name"] == ds.name)
    for key in ("final_mean", "curve_return", "eval_return", "undamaged_fraction"):
        assert again[key] == want[key]


def test_report_has_a_table_per_scenario_and_size_the_figures_and_gifs(tiny_benchmark, tmp_path):
    root, _, results = tiny_benchmark
    stale = [tmp_path / "figures" / "multi" / "old_best.gif",
             tmp_path / "results" / "multi" / "gifs" / "old_best.gif"]
    for gif in stale:  # an earlier report's best learner
        gif.parent.mkdir(parents=True)
        gif.write_bytes(b"GIF89a")
    out = write_multi_report(root, tmp_path)
    text = out.read_text()
    assert not any(gif.exists() for gif in stale)
    assert "### wildland-wind, 14×14" in text
    for r in results:
        assert LEARNERS[r["learner"]].label in text
    for f in ("return_vs_k_wildland-wind.png", "curves_wildland-wind.png"):
        assert (tmp_path / "figures" / "multi" / f).stat().st_size > 0
    assert len(list((tmp_path / "results" / "multi" / "gifs").glob("*.gif"))) == 2
    # the copied results rebuild the same page
    text_again = write_multi_report(tmp_path / "results" / "multi", tmp_path / "again").read_text()
    assert text_again == text


def test_the_committed_report_regenerates_from_the_committed_results(tmp_path):
    """The current edition's page (docs/multi_bulldozer.md), from docs/results/multi."""
    out = write_multi_report(DOCS / "results" / "multi", tmp_path)
    assert out.read_text() == (DOCS / REPORT).read_text()
    shown = [line for line in out.read_text().splitlines() if "](figures/multi/" in line]
    assert shown
    for line in shown:
        for part in line.split("](")[1:]:
            assert (tmp_path / part.split(")")[0]).exists()


def test_the_readme_benchmark_summary_is_the_one_ffire_report_writes(tmp_path, monkeypatch):
    """The README's block is what `ffire report docs/results/multi --suite multi --readme
    README.md` writes; its GIFs and its link resolve from the README."""
    readme = DOCS.parent / "README.md"
    copy = tmp_path / "README.md"
    copy.write_text(readme.read_text())
    monkeypatch.chdir(DOCS.parent)
    assert cli(["report", "docs/results/multi", "--suite", "multi", "--docs",
                     str(tmp_path / "docs"), "--readme", str(copy)]) == 0
    body = read_block(copy, "benchmark-summary")
    assert body == read_block(readme, "benchmark-summary")  # links relative to the README alike
    assert "cells have run" in body and body.count("\n- ") == 3
    for target in re.findall(r"\]\(([^)]+)\)", read_block(readme, "benchmark-summary")):
        assert (DOCS.parent / target).exists(), target
    assert copy.read_text().replace(body, "") == readme.read_text().replace(body, "")


@pytest.mark.parametrize("page", ["multi_v1", "modern_learners"])
def test_a_committed_page_regenerates_from_its_committed_results_and_says_how(page, tmp_path):
    """The first edition's page and the modern learners' (issue 31) live below docs/:
    each rebuilds byte for byte from its committed results, its header names its own
    results and --docs, its link to the guide climbs to it, and its GIFs are there."""
    committed = DOCS / "results" / page
    docs = tmp_path / "docs"
    shutil.copytree(committed, docs / "results" / page)
    (docs / "baselines.md").write_text("# the guide\n")
    out = write_multi_report(docs / "results" / page / "results" / "multi", docs / "results" / page)
    text = out.read_text()
    assert text == (committed / REPORT).read_text()
    assert (f"`ffire report docs/results/{page}/results/multi --suite multi --docs "
            f"docs/results/{page}`") in text
    assert "](../../baselines.md#" in text
    shown = [line for line in text.splitlines() if "](figures/multi/" in line]
    assert shown
    for line in shown:
        for part in line.split("](")[1:]:
            assert (out.parent / part.split(")")[0]).exists()


def test_the_readme_links_the_report_and_copies_none_of_its_rows():
    """Pasted tables drifted from the page: the README links it instead (tests/test_docs.py
    checks its links and that it types no figure by hand)."""
    readme = (DOCS.parent / "README.md").read_text()
    for page in (DOCS / REPORT, DOCS / "results" / "multi_v1" / REPORT):
        headline = page.read_text().split("## Headline\n", 1)[1].split("\n## ", 1)[0].strip()
        rows = [row for row in headline.splitlines() if row.startswith("| team heuristic |")]
        assert rows and not any(row in readme for row in rows)
        assert f"({page.relative_to(DOCS.parent).as_posix()})" in readme


def test_return_against_k_names_every_learner_when_the_last_panel_has_only_heuristics(
        tmp_path, monkeypatch):
    figs = []
    monkeypatch.setattr(multi_figures, "_save", lambda fig, path, plt: figs.append(fig))
    results = [dict(scenario="paper", grid_size=n, n_bulldozers=1, learner=name,
                    final_mean=[1.0, 2.0])
               for n, name in ((14, "team"), (14, "ds"), (32, "team"))]
    multi_figures.return_vs_k(results, "paper", tmp_path / "k.png")
    legends = [ax.get_legend() for ax in figs[0].axes if ax.get_legend()]
    pyplot().close(figs[0])
    assert [[t.get_text() for t in lg.get_texts()] for lg in legends] == [
        ["team heuristic", "shared Dueling-SARSA"]]


def test_curves_are_read_on_one_grid_of_env_steps_where_every_seed_has_them():
    # seed 0: returns 0 at step 10, 10 at step 30; seed 1: 20 at step 20, 20 at step 40
    x, mean, low, high = multi_figures.curve_band([[10, 30], [20, 40]], [[0.0, 10.0], [20.0, 20.0]])
    assert x[0] == 20 and x[-1] == 30 and len(x) == multi_figures.CURVE_GRID
    assert mean[0] == pytest.approx((5.0 + 20.0) / 2) and mean[-1] == pytest.approx(15.0)
    assert low[0] < mean[0] < high[0]
    one = multi_figures.curve_band([[10, 30]], [[0.0, 10.0]])
    assert one[1][-1] == 10.0 and np.isnan(one[2]).all()


def test_the_committed_ablation_tables_regenerate_from_the_committed_results():
    for root in sorted(p for p in (DOCS / "results" / "ablations").iterdir() if p.is_dir()):
        block = read_block(DOCS / "baselines.md", f"ablations: {root.name}")
        assert block == block_body(ablation_table(root.relative_to(DOCS.parent)))


def test_an_ablation_is_named_by_the_options_only_it_changed(tmp_path):
    src = DOCS / "results" / "ablations" / "wind_k1_ds"
    for name in ("control", "bounded"):
        shutil.copytree(src / name, tmp_path / name)
    labels = [label for label, _ in ablation_variants(tmp_path)]
    assert labels == ["none (control)", '`replay_mode="bounded"`']
    rows = ablation_table(tmp_path)[2:4]
    assert rows[0].startswith("| none (control) | wildland-wind 14×14, k = 1, shared Dueling-SARSA |")
    with pytest.raises(ValueError, match="no variant folders"):
        ablation_variants(tmp_path / "control" / "results")


def test_cli_report_ablations_needs_a_page(capsys):
    assert cli(["report", str(DOCS / "results" / "ablations" / "wind_k1_ds"),
                "--suite", "ablations"]) == 2
    assert "--page" in capsys.readouterr().err


def test_the_cost_line_by_hand():
    results = [{"learner_kind": "value", "wall_s": 5400.0},
               {"learner_kind": "heuristic", "wall_s": 1800.0}]
    assert cost(results, None, 3) == [
        "2 of the benchmark's 3 cells have run, at 2.00 process-hours (heuristic 0.50, value 1.50). "
        "Each cell is one process of one torch thread; its minutes are in the tables."]
    spec = {"wall_s_sessions": [3600.0, 1800.0]}
    assert cost(results, spec, 2)[0].startswith("All 2 cells of the benchmark have run, at 2.00")
    assert cost(results, spec, 2)[1] == ("Wall time of the `ffire benchmark` invocations: "
                                         "1.50 h over 2 invocation(s).")


def test_the_verdict_against_the_team_heuristic_by_hand():
    def cell(learner, kind, greedy, training=None):
        return dict(scenario="paper", grid_size=14, n_bulldozers=2, learner=learner,
                    learner_kind=kind, eval_return=greedy,
                    final_mean=greedy if training is None else training)
    team = cell("team", "heuristic", [10.0, 11.0, 12.0])
    # mdq (greedy mean 20) is the best learner though ds trains higher: 20 - 11 = 9 on the
    # test fires, above zero; its training return ties (11 - 11 = 0)
    out = beats_team([team, cell("mdq", "value", [19.0, 20.0, 21.0], [10.0, 11.0, 12.0]),
                      cell("ds", "value", [4.0, 5.0, 6.0], [30.0, 31.0, 32.0])])
    assert out[-1].startswith(f"| paper, 14×14, k = 2 | {LEARNERS['mdq'].label} | 20 [18, 22] "
                              "| 11 [9, 13] | 9 [")
    assert out[-1].endswith("| beats | 0 [-2, 2] | ties |")
    assert not out[0].startswith("**No learner")
    assert "| ties | 10 [" in beats_team([team, cell("ds", "value", [1.0, 11.0, 22.0],
                                                     [20.0, 21.0, 22.0])])[-1]
    lost = beats_team([team, cell("ds", "value", [4.0, 5.0, 6.0])])
    assert lost[-1].endswith("| loses | -6 [-8, -4] | loses |")
    assert lost[0].startswith("**No learner beats the team heuristic on the test fires")
    # a seed without a greedy evaluation is left out of its side, not counted as zero
    gap = beats_team([team, cell("ds", "value", [4.0, None, 6.0, 5.0])])[-1]
    assert "| 5 [" in gap and "| -6 [" in gap
    assert beats_team([team]) == ["No cell with a learner has run yet."]


def test_the_cost_per_learner_by_hand():
    results = [dict(learner="mdq", learner_kind="value", wall_s=100.0, env_steps=[1000, 3000]),
               dict(learner="mdq", learner_kind="value", wall_s=300.0, env_steps=[2000, 2000]),
               dict(learner="team", learner_kind="heuristic", wall_s=36.0, env_steps=[50, 50])]
    lines = cost_by_learner(results)
    # mdq: 2 cells, 400 s; 2000 steps per seed in each cell; 8000 steps / 400 s = 20/s
    assert lines[2:4] == ["| team heuristic | 1 | 0.01 | – | – |",
                          f"| {LEARNERS['mdq'].label} | 2 | 0.11 | 2,000 | 20 |"]


def test_cli_benchmark_names_bad_input(tmp_path, capsys):
    assert cli(["benchmark", "--out", str(tmp_path / "b"), "--set", "foo=1"]) == 2
    assert "foo" in capsys.readouterr().err
    assert cli(["benchmark", "--out", str(tmp_path / "b"), "--learners", "mappo",
                "--grid-sizes", "20"]) == 2
    assert "no cell" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()


def test_cli_report_multi_on_an_empty_folder_is_a_clear_error(tmp_path, capsys):
    assert cli(["report", str(tmp_path), "--suite", "multi"]) == 2
    assert "no benchmark results" in capsys.readouterr().err


def test_protocol_refuses_nonsense():
    with pytest.raises(ValueError, match="seeds"):
        Protocol(seeds=0)
    with pytest.raises(ValueError, match="unknown protocol field"):
        Protocol.from_dict({"seeds": 2, "speed": 3})
    assert json.loads(json.dumps(TINY.to_dict())) == TINY.to_dict()


def test_the_command_line_takes_an_editions_protocol_and_learners():
    import argparse

    from baselines.cli import benchmark as cli_benchmark
    parser = argparse.ArgumentParser()
    cli_benchmark.add_arguments(parser)
    parse = lambda *a: parser.parse_args(["--out", "x", *a])  # noqa: E731
    assert cli_benchmark.edition_protocol(parse("--edition", "1")) == Protocol()
    second = cli_benchmark.edition_protocol(parse())
    assert second == EDITIONS[2].protocol and second.value_budget == "frames"
    assert cli_benchmark.edition_protocol(parse("--frames", "1000")).frames == 1000
    assert cli_benchmark.edition_protocol(parse("--edition", "1", "--value-budget",
                                                "frames")).episodes == Protocol().episodes
    with pytest.raises(SystemExit):
        parse("--edition", "3")


def test_the_report_names_each_learners_cut_cells_by_its_edition():
    from baselines.experiments.multi.report import cut_cells

    results = [dict(learner="sb3-ppo"), dict(learner="team")]
    lines = cut_cells(results, {"edition": 2})
    sb3 = [line for line in lines if LEARNERS["sb3-ppo"].label in line]
    assert len(sb3) == 1 and "paper 14×14 k = 1" in sb3[0] and "wildland-wind 14×14 k = 4" not in sb3[0]
    assert sb3[0].count("k = ") == 11  # its 12 cells less the one it runs
    assert not any(LEARNERS["team"].label in line for line in lines)  # heuristics: every cell
    assert cut_cells(results, None) == []  # no edition: the first, where SB3 is no row
    with pytest.raises(ValueError, match="unknown benchmark edition 7"):
        cut_cells(results, {"edition": 7})


def test_a_later_editions_page_links_the_first_editions(tiny_benchmark, tmp_path):
    root, _, _ = tiny_benchmark
    assert json.loads((root / "benchmark.json").read_text())["edition"] == 2
    docs = tmp_path / "docs"
    (docs / "results" / "multi_v1").mkdir(parents=True)
    (docs / "baselines.md").write_text("# the guide\n")
    text = write_multi_report(root, docs).read_text()
    assert "This is edition 2." in text and "](results/multi_v1/multi_bulldozer.md)" in text
    # the first edition's own page has no such line
    assert "This is edition" not in (DOCS / "results" / "multi_v1" / REPORT).read_text()


def test_a_benchmark_folder_holds_one_edition(tiny_benchmark):
    root, todo, _ = tiny_benchmark
    with pytest.raises(ValueError, match="edition"):
        benchmark(root, todo, TINY, progress=False, edition_number=1)


def test_every_learner_of_a_page_has_its_own_colour():
    from baselines.experiments.multi.figures import _palette

    results = [dict(learner=name) for name in reversed(LEARNERS)]  # every learner there is
    colours = _palette(results)
    assert list(colours) == list(LEARNERS) and len(set(colours.values())) == len(LEARNERS)
    assert _palette(results[:1]) == {results[0]["learner"]: colours[list(LEARNERS)[0]]}
