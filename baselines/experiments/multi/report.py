"""``ffire report DIR --suite multi``: ``docs/multi_bulldozer.md`` from a benchmark's
compact results (``DIR/results/*.json``, or a folder of them such as
``docs/results/multi``), so that the committed results rebuild the report.

Per scenario and grid size, a table of learners x k: the return (each seed's mean over
the last 20 % of its training episodes; a heuristic's over its episodes) with its 95 %
Student-t interval over seeds (:func:`baselines.experiments.statistics.seed_stats`), then
the outcomes of the final policies' greedy episodes. Then per cell the best learner's
margin over the team heuristic on the test fires with its verdict, the edition's goals
(both from :mod:`baselines.experiments.multi.verdicts`), the figures, the GIF of the
best learned team beside the team heuristic's on the same fire, and the cost.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path

import numpy as np

from baselines.experiments.multi.benchmark import BENCHMARK_FILE, GIF, RESULT_KIND
from baselines.experiments.multi.cells import (BENCHMARK_SCENARIOS, LEARNERS, Cell, Protocol, cells,
                                               edition)
from baselines.experiments.multi.figures import learning_curves, return_vs_k
from baselines.experiments.multi.results import read_cell_result
from baselines.experiments.multi.verdicts import (PAPER_GAP, TREND_WINDOW, Goal, best_against,
                                                  goals, known, trend, trend_reading, verdict)
from baselines.experiments.statistics import seed_stats
from baselines.experiments.suite import WORK_DIR, copy_results, json_files, results_folder
from baselines.runs.jobs import wall_times

REPORT = "multi_bulldozer.md"
GIF_DIR = "gifs"  # in the results folder: the GIFs the report shows


def load_cells(root: Path) -> tuple[list[dict], Path]:
    """(the benchmark's cell results, the folder they are in)."""
    folder = results_folder(root)
    out = []
    for _, r in json_files(folder):
        if isinstance(r, dict) and r.get("kind") == RESULT_KIND:
            out.append(read_cell_result(r))
    if not out:
        raise ValueError(f"no benchmark results in {folder} (run `ffire benchmark --out {root}` first)")
    order = {ln: i for i, ln in enumerate(LEARNERS)}
    out.sort(key=lambda r: (r["scenario"], r["grid_size"], order[r["learner"]], r["n_bulldozers"]))
    return out, folder


def format_number(x, fmt="{:.1f}") -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else fmt.format(x)


def mean_of_known(values) -> float:
    v = known(values)
    return float(np.mean(v)) if v else math.nan


def format_ci(values) -> str:
    st = seed_stats(values)
    ci = "" if math.isnan(st["ci_low"]) else f" [{st['ci_low']:.0f}, {st['ci_high']:.0f}]"
    return f"{st['mean']:.0f}{ci}"


def cell_row(r: dict) -> str:
    return (f"| {LEARNERS[r['learner']].label} | {r['n_bulldozers']} | {format_ci(r['final_mean'])} "
            f"| {format_number(mean_of_known(r['eval_return']), '{:.0f}')} "
            f"| {format_number(mean_of_known(r['containment_rate']), '{:.0%}')} "
            f"| {format_number(mean_of_known(r['steps_to_containment']))} "
            f"| {format_number(mean_of_known(r['death_rate']), '{:.0%}')} "
            f"| {format_number(mean_of_known(r['undamaged_fraction']), '{:.0%}')} | {r['wall_s'] / 60:.1f} |")


def tables(results: list[dict]) -> list[str]:
    head = ["| learner | k | return [95 % CI] | greedy return | contained | steps to containment "
            "| deaths | forest saved | minutes |", "|---|---|---|---|---|---|---|---|---|"]
    lines = []
    for scenario in BENCHMARK_SCENARIOS:
        for n in sorted({r["grid_size"] for r in results if r["scenario"] == scenario}):
            rows = [r for r in results if r["scenario"] == scenario and r["grid_size"] == n]
            lines += [f"### {scenario}, {n}×{n}", "", *head, *map(cell_row, rows), ""]
    return lines


def headline(results: list[dict], scenario: str, n: int) -> list[str]:
    """Learners x k on one scenario and grid size: the return with its 95 % interval."""
    rows = [r for r in results if r["scenario"] == scenario and r["grid_size"] == n]
    ks = sorted({r["n_bulldozers"] for r in rows})
    if not rows:
        return []
    lines = [f"| {scenario}, {n}×{n} | " + " | ".join(f"k = {k}" for k in ks) + " |",
             "|---|" + "---|" * len(ks)]
    for name, learner in LEARNERS.items():
        by_k = {r["n_bulldozers"]: r for r in rows if r["learner"] == name}
        if by_k:
            lines.append(f"| {learner.label} | " + " | ".join(
                format_ci(by_k[k]["final_mean"]) if k in by_k else "–" for k in ks) + " |")
    return lines + [""]


def _headline_n(results: list[dict], scenario: str) -> int | None:
    """The smallest N of ``scenario`` with a learned cell (every learner runs there)."""
    sizes = [r["grid_size"] for r in results
             if r["scenario"] == scenario and r["learner_kind"] != "heuristic"]
    return min(sizes) if sizes else None


def format_margin(d: dict) -> str:
    return f"{d['diff']:.0f}" + ("" if math.isnan(d["ci_low"])
                                 else f" [{d['ci_low']:.0f}, {d['ci_high']:.0f}]")


def _team_cell(r: dict) -> str:
    """The name of the team heuristic's cell beside result ``r``."""
    return Cell(r["scenario"], r["grid_size"], r["n_bulldozers"], "team").name


def _cell_name(r: dict) -> str:
    return f"{r['scenario']}, {r['grid_size']}×{r['grid_size']}, k = {r['n_bulldozers']}"


def beats_team(results: list[dict]) -> list[str]:
    """Per cell with a learner: its best learner against the team heuristic on the test
    fires, the margin with its 95 % Welch interval and the verdict, and beside them the
    margin of the training returns (:func:`~baselines.experiments.multi.verdicts.best_against`)."""
    comparisons = best_against(results)
    if not comparisons:
        return ["No cell with a learner has run yet."]
    rows = [f"| {_cell_name(c.learned)} | {LEARNERS[c.learned['learner']].label} "
            f"| {format_ci(known(c.learned['eval_return']))} "
            f"| {format_ci(known(c.reference['eval_return']))} "
            f"| {format_margin(c.test)} | {c.verdict} "
            f"| {format_margin(c.train)} | {verdict(c.train)} |" for c in comparisons]
    lines = ["Each seed's final policy, greedy, on the cell's 200 test fires (the team "
             "heuristic's are the same fires); the margin of the training returns beside it.", "",
             "| cell | best learner | its greedy return [95 % CI] | team heuristic "
             "| margin [95 % CI] | verdict | training-return margin [95 % CI] | on training returns |",
             "|---|---|---|---|---|---|---|---|", *rows]
    if not any(c.verdict == "beats" for c in comparisons):
        lines = ["**No learner beats the team heuristic on the test fires in any cell that has run.**",
                 "", *lines]
    return lines


def goal_rows(results: list[dict], complete: bool) -> list[tuple[Goal, str, str]]:
    """Each of the benchmark's goals (:func:`~baselines.experiments.multi.verdicts.goals`)
    with its status (``complete``: every cell of the edition has run) and what it was
    read from."""
    first, second, third = goals(results)
    return [(g, g.status(complete), evidence) for g, evidence in
            ((first, _beaten(first)), (second, _not_beating(second)), (third, _largest_gap(third)))]


def goal_lines(results: list[dict], complete: bool, guide: str) -> list[str]:
    rows = [f"| {g.text} | {'**missed**' if status == 'missed' else status} | {evidence} |"
            for g, status, evidence in goal_rows(results, complete)]
    return [f"The goals set for the second edition ([the guide]({guide}), \"Goals\"), on the "
            "test fires, from the cells that have run.", "",
            "| goal | | read from |", "|---|---|---|", *rows]


def summary_lines(root: Path, docs: Path, where: Path) -> list[str]:
    """The front page's summary of the report that :func:`write_multi_report` wrote into
    ``docs`` from ``root``, for a page in ``where``: how much has run, each goal's status,
    the best learned team on a wind-driven fire beside the team heuristic (when the report
    showed their GIFs), and the link to the report."""
    def rel(path: Path) -> str:
        return Path(os.path.relpath(path, where)).as_posix()

    results, folder = load_cells(Path(root))
    expected = _expected_cells(_read_spec(_spec_path(Path(root), folder)))
    page, figures = Path(docs) / REPORT, Path(docs) / "figures" / "multi"
    learned = sum(r["learner_kind"] != "heuristic" for r in results)
    lines = [f"{len(results)} of {expected} cells have run, {learned} of them with a learner; "
             "on the test fires:"]
    lines += [f"- {g.text}: **{status}**" + ("" if evidence == "–" else f"; {evidence}") + "."
              for g, status, evidence in goal_rows(results, len(results) >= expected)]
    link = f"The tables, each cell's verdict, the curves and the cost: [{rel(page)}]({rel(page)})."
    best = _best_learned(results, "wildland-wind")
    if best is not None:
        team = _team_cell(best)
        gifs = [figures / f"{name}.gif" for name in (best["name"], team)]
        if all(g.exists() for g in gifs):
            lines += ["", f"![{best['name']}]({rel(gifs[0])}) ![{team}]({rel(gifs[1])})",
                      f"{LEARNERS[best['learner']].label} (left) and the team heuristic (right) "
                      f"on one wind-driven fire, {best['grid_size']}×{best['grid_size']}, "
                      f"k = {best['n_bulldozers']}. {link}"]
            return lines
    return lines + ["", link]


def _beaten(goal: Goal) -> str:
    if not goal.comparisons:
        return "–"
    top = max(goal.comparisons, key=lambda c: c.test["diff"])
    return (f"{sum(c.verdict == 'beats' for c in goal.comparisons)} of {len(goal.comparisons)} "
            f"cells beaten; the best margin {format_margin(top.test)} "
            f"({LEARNERS[top.learned['learner']].label}, {_cell_name(top.learned)})")


def _not_beating(goal: Goal) -> str:
    if not goal.comparisons:
        return "–"
    short = [c for c in goal.comparisons if c.verdict != "beats"]
    out = f"{len(goal.comparisons) - len(short)} of {len(goal.comparisons)} learner cells beat them"
    return out + "".join(f"; {LEARNERS[c.learned['learner']].label} on {c.learned['grid_size']}×"
                         f"{c.learned['grid_size']} {c.verdict}, {format_margin(c.test)}" for c in short)


def _largest_gap(goal: Goal) -> str:
    if not goal.comparisons:
        return "–"
    worst = max(goal.comparisons, key=lambda c: c.gap)
    within = sum(c.gap <= PAPER_GAP for c in goal.comparisons)
    return (f"{within} of {len(goal.comparisons)} cells within; the largest gap {worst.gap:.1%} "
            f"({LEARNERS[worst.learned['learner']].label}, {_cell_name(worst.learned)})")


def trend_lines(results: list[dict]) -> list[str]:
    """Per learned cell, whether its training return was still rising at the end of its
    budget (:func:`~baselines.experiments.multi.verdicts.trend`)."""
    rows = []
    for r in results:
        if r["learner_kind"] == "heuristic":
            continue
        st = trend(r)
        change = "–" if st is None else format_margin(
            dict(diff=st["mean"], ci_low=st["ci_low"], ci_high=st["ci_high"]))
        rows.append(f"| {_cell_name(r)} | {LEARNERS[r['learner']].label} | {change} "
                    f"| {trend_reading(st)} |")
    if not rows:
        return ["No cell with a learner has run yet."]
    return [f"Each seed's mean training return over the last {TREND_WINDOW:.0%} of its env steps "
            f"minus the {TREND_WINDOW:.0%} before, then the mean over seeds with its 95 % "
            "interval: still rising when the interval lies above zero.", "",
            "| cell | learner | change [95 % CI] | reading |", "|---|---|---|---|", *rows]


GIF_BULLDOZERS = {"wildland-wind": (1, 4)}
"""The k at which a scenario's GIFs also show the best learned team of the cell (the
wind's fire is where k matters), beside each scenario's best learned cell overall."""


def _best_learned(results: list[dict], scenario: str, k: int | None = None) -> dict | None:
    """The learned cell of ``scenario`` (at ``k`` bulldozers, on the smallest N with a
    learner, if given) closest to (or furthest above) the team heuristic of its (N, k),
    by greedy return."""
    team = {(r["grid_size"], r["n_bulldozers"]): mean_of_known(r["eval_return"]) for r in results
            if r["scenario"] == scenario and r["learner"] == "team"}
    learned = [r for r in results if r["scenario"] == scenario and r["learner_kind"] != "heuristic"
               and (r["grid_size"], r["n_bulldozers"]) in team]
    if k is not None:
        n = _headline_n(results, scenario)
        learned = [r for r in learned if (r["grid_size"], r["n_bulldozers"]) == (n, k)]
    if not learned:
        return None
    return max(learned, key=lambda r: mean_of_known(r["eval_return"]) - team[(r["grid_size"], r["n_bulldozers"])])


def gifs(results: list[dict], root: Path, folder: Path, copy_to: Path, figures: Path) -> list[str]:
    """Per scenario, the best learned team's GIF beside the team heuristic's, on the same
    fire; for the scenarios of :data:`GIF_BULLDOZERS` also the best at each of their k. A
    GIF comes from the run folder (``settings/<cell>/best.gif``) or, when the report is
    rebuilt from a results folder, from its ``gifs/``. A GIF the page no longer shows (an
    earlier best learner's) is removed from both folders it is copied into."""
    lines, done = [], set()
    for scenario in BENCHMARK_SCENARIOS:
        picks = [_best_learned(results, scenario)]
        picks += [_best_learned(results, scenario, k) for k in GIF_BULLDOZERS.get(scenario, ())]
        for best in picks:
            if best is None or best["name"] in done:
                continue
            done |= {best["name"], _team_cell(best)}
            lines += _gif_pair(best, root, folder, copy_to, figures)
    for gif in [*figures.glob("*.gif"), *(copy_to / GIF_DIR).glob("*.gif")]:
        if gif.stem not in done:
            gif.unlink()
    return lines


def _gif_pair(best: dict, root: Path, folder: Path, copy_to: Path, figures: Path) -> list[str]:
    team = _team_cell(best)
    shown = []
    for name in (best["name"], team):
        src = next((p for p in (root / WORK_DIR / name / GIF, folder / GIF_DIR / f"{name}.gif")
                    if p.exists()), None)
        if src is None:
            continue
        (copy_to / GIF_DIR).mkdir(parents=True, exist_ok=True)
        if src.resolve() != (copy_to / GIF_DIR / f"{name}.gif").resolve():
            shutil.copyfile(src, copy_to / GIF_DIR / f"{name}.gif")
        figures.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, figures / f"{name}.gif")
        shown.append(f"![{name}](figures/multi/{name}.gif)")
    if not shown:
        return []
    label = LEARNERS[best["learner"]].label
    where = (f"**{best['scenario']}**: {label}, {best['grid_size']}×{best['grid_size']}, "
             f"k = {best['n_bulldozers']}")
    said = (f"{where} (left), and the team heuristic (right), on the first greedy fire of "
            f"seed 0" if len(shown) == 2 else
            f"{where}, on the first greedy fire of seed 0 (the other GIF was not kept)")
    return [f"{said}; each shows its cell's best seed.", "",
            " ".join(shown), ""]


def cost(results: list[dict], spec: dict | None, expected: int) -> list[str]:
    by_kind: dict[str, float] = {}
    for r in results:
        by_kind[r["learner_kind"]] = by_kind.get(r["learner_kind"], 0.0) + r["wall_s"]
    total = sum(by_kind.values())
    parts = ", ".join(f"{k} {v / 3600:.2f}" for k, v in sorted(by_kind.items()))
    ran = (f"All {expected} cells of the benchmark have run" if len(results) == expected
           else f"{len(results)} of the benchmark's {expected} cells have run")
    lines = [f"{ran}, at "
             f"{total / 3600:.2f} process-hours ({parts}). Each cell is one process of one "
             f"torch thread; its minutes are in the tables."]
    w = wall_times(spec) if spec else []
    if w:
        lines.append(f"Wall time of the `ffire benchmark` invocations: {sum(w) / 3600:.2f} h "
                     f"over {len(w)} invocation(s).")
    return lines


def cost_by_learner(results: list[dict]) -> list[str]:
    """Per learner: its cells, their process-hours, the env steps a seed trained on (mean
    over its cells) and the rate of its cells (training env steps over the cells' wall
    time, greedy play and GIF included). Heuristics do not train: no rate."""
    lines = ["| learner | cells | process-hours | env steps per seed | env steps/s |",
             "|---|---|---|---|---|"]
    for name, learner in LEARNERS.items():
        mine = [r for r in results if r["learner"] == name]
        if not mine:
            continue
        wall = sum(r["wall_s"] for r in mine)
        trained = learner.kind != "heuristic"
        per_seed = (f"{np.mean([np.mean(r['env_steps']) for r in mine]):,.0f}" if trained else "–")
        rate = sum(sum(r["env_steps"]) for r in mine) / wall if trained and wall > 0 else math.nan
        lines.append(f"| {learner.label} | {len(mine)} | {wall / 3600:.2f} | {per_seed} "
                     f"| {format_number(rate, '{:,.0f}')} |")
    return lines + ["", "Env steps count the training episodes' steps; the team demonstrations "
                        "a value learner starts from are not counted."]


GUIDE_SECTION = "#the-multi-bulldozer-benchmark-ffire-benchmark-baselinesexperimentsmultipy"


def guide_link(docs: Path) -> str:
    """The benchmark's section of the guide (``baselines.md``), from a page in ``docs``."""
    return _from_top(docs, Path("baselines.md")) + GUIDE_SECTION


def _from_top(docs: Path, path: Path) -> str:
    """The link from a page in ``docs`` to ``path`` below the top docs folder (the one
    with the guide; none: the page reads as if written to the top docs folder)."""
    top = _guide_folder(docs)
    return (path if top is None else Path(os.path.relpath(top / path, docs))).as_posix()


def _spec_edition(spec: dict | None) -> int:
    """A benchmark file's edition (one without the field is of the first, which predates it)."""
    return spec.get("edition", 1) if spec else 1


def cut_cells(results: list[dict], spec: dict | None,
              guide: str = "baselines.md" + GUIDE_SECTION) -> list[str]:
    """Per learner of ``results``, the cells of its N and k that its edition's budget cut
    (:func:`_spec_edition`); ``guide``: the link to the guide's section that says why."""
    ed = edition(_spec_edition(spec))
    ran = {r["learner"] for r in results}
    lines = []
    for name in (n for n in LEARNERS if n in ran):
        cut = [f"{s} {n}×{n} k = {k}" for ln, s, n, k in ed.cut if ln == name]
        if cut:
            lines.append(f"* {LEARNERS[name].label}: " + ", ".join(cut))
    if not lines:
        return []
    return [f"Cells of the learners' N and k that the edition's budget cut (edition "
            f"{ed.number}; why: [the guide]({guide}), \"Budget\"):", "", *lines, ""]


def write_multi_report(root: Path, docs: Path) -> Path:
    """Write ``docs/multi_bulldozer.md`` and its figures from the results in ``root``; the
    compact results (and the GIFs shown) are copied to ``docs/results/multi``."""
    root, docs = Path(root), Path(docs)
    results, folder = load_cells(root)
    copy_to, figures = docs / "results" / "multi", docs / "figures" / "multi"
    spec_path = _spec_path(root, folder)
    spec = _read_spec(spec_path)
    copy_results([r["name"] for r in results], folder, spec_path, copy_to)
    protocol = Protocol.from_dict(spec["protocol"]) if spec else Protocol()
    expected = _expected_cells(spec)
    lines = _header(protocol, docs, copy_to) + _first_edition(spec, docs) + ["## Headline", "",
                                 *[x for sc in BENCHMARK_SCENARIOS
                                   for x in headline(results, sc, _headline_n(results, sc))],
                                 "## Results", "", *tables(results),
                                 "## Does a learner beat the team heuristic?", "",
                                 *beats_team(results), "", "## The benchmark's goals", "",
                                 *goal_lines(results, len(results) >= expected, guide_link(docs)),
                                 "", "## Had each learner finished learning?", "",
                                 *trend_lines(results), "", "## Figures", ""]
    for scenario in BENCHMARK_SCENARIOS:
        if not any(r["scenario"] == scenario for r in results):
            continue
        return_vs_k(results, scenario, figures / f"return_vs_k_{scenario}.png")
        learning_curves(results, scenario, figures / f"curves_{scenario}.png")
        lines += [f"![return against k, {scenario}](figures/multi/return_vs_k_{scenario}.png)", ""]
        if (figures / f"curves_{scenario}.png").exists():
            lines += [f"![learning curves, {scenario}](figures/multi/curves_{scenario}.png)", ""]
    lines += ["## The best learned team beside the team heuristic", "",
              *gifs(results, root, folder, copy_to, figures),
              "## Cost", "", *cost(results, spec, expected),
              "", *cost_by_learner(results), "", *cut_cells(results, spec, guide_link(docs))]
    out = docs / REPORT
    out.write_text("\n".join(lines) + "\n")
    return out


def _spec_path(root: Path, folder: Path) -> Path | None:
    """The benchmark's ``benchmark.json``: in the run folder, or beside committed results."""
    return next((p for p in (root / BENCHMARK_FILE, folder / BENCHMARK_FILE) if p.exists()), None)


def _read_spec(path: Path | None) -> dict | None:
    return json.loads(path.read_text()) if path else None


def _expected_cells(spec: dict | None) -> int:
    """The cells of the benchmark that ran (its file's), or of today's edition without one."""
    return len(spec["cells"]) if spec else len(cells())


def _guide_folder(docs: Path) -> Path | None:
    """The docs folder that holds the guide (``baselines.md``): ``docs`` or the nearest
    folder above it with one (a page may be written below the top docs folder)."""
    return next((up for up in (docs, *docs.parents) if (up / "baselines.md").exists()), None)


def _budget(p: Protocol) -> str:
    if p.value_budget == "frames":
        return (f"Every learner trains on {p.frames:,} env steps per seed, the value learners "
                f"after {p.demos} team-heuristic demonstration episodes.")
    return (f"Value learners train {p.episodes} episodes per seed after {p.demos} "
            f"team-heuristic demonstration episodes; BenchMARL and SB3 learners collect "
            f"{p.frames:,} env steps per seed.")


FIRST_EDITION_PAGE = Path("results") / "multi_v1" / REPORT  # below the top docs folder


def _first_edition(spec: dict | None, docs: Path) -> list[str]:
    """A later edition's link to the first edition's page, so the protocol's difference
    shows cell by cell."""
    number = _spec_edition(spec)
    if number == 1:
        return []
    first = edition(1).protocol
    return [f"This is edition {number}. The first edition, whose value learners "
            f"trained {first.episodes} episodes and its BenchMARL learners {first.frames:,} "
            f"frames per seed: [its page]({_from_top(docs, FIRST_EDITION_PAGE)}).", ""]


def _header(p: Protocol, docs: Path, copy_to: Path) -> list[str]:
    top = _guide_folder(docs)
    # as the repository names them: docs/... (a page written elsewhere, as the tests do,
    # reads as if it were written to the top docs folder)
    results = (Path("docs") / copy_to.relative_to(docs) if top is None
               else Path(top.name) / copy_to.relative_to(top)).as_posix()
    below = top is not None and docs != top  # a page of its own, below the top docs folder
    flag = f" --docs {(Path(top.name) / docs.relative_to(top)).as_posix()}" if below else ""
    return [
        "# The multi-bulldozer benchmark",
        "",
        "Generated by `ffire report DIR --suite multi` from the compact results of "
        f"`ffire benchmark --out DIR` (committed in `{results}`, from which "
        f"`ffire report {results} --suite multi{flag}` rebuilds this page). The cells, "
        f"the rules and the protocol are described in [baselines.md]({guide_link(docs)}).",
        "",
        f"Protocol: {p.seeds} seeds per cell. {_budget(p)} **Return**: each seed's mean over the last "
        f"{p.last_fraction:.0%} of its training episodes (a heuristic's: over its "
        f"{p.eval_episodes} episodes), then the mean over seeds with its 95 % Student-t "
        f"interval. **Greedy return, contained, steps to containment, deaths, forest saved**: "
        f"the final policy of each seed plays {p.eval_episodes} greedy episodes on the same "
        f"fires for every learner of a cell; means over seeds. Forest saved is the undamaged "
        f"fraction of the forest at the end.",
        "",
    ]
