"""``ffire report``'s document: Tables II–VII and Fig. 4 of the paper beside ours.

Reads only the compact results (``DIR/results/*.json``, or a folder of them), so a
committed results folder is enough to rebuild the report. :func:`write_report` writes
``reproduction.md`` and ``figures/fig4.png`` into a docs folder and copies the compact
results to its ``results/`` so that they can be committed with the report.

Statistics per setting: each seed's mean return over the last ``last`` episodes (2500
in the paper); over seeds their mean, standard deviation, best seed and a 95 %
Student-t confidence interval of the mean
(:func:`baselines.experiments.statistics.seed_stats`). The paper's published mean gets a
mark where it falls outside that interval. Given the authors' logged runs
(:mod:`baselines.experiments.paper.authors`), each setting is also held against them:
their mean and sd over runs, and a two-sided Mann–Whitney U test of our seeds' final
means against their runs'.
"""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np

from baselines.experiments.paper import authors as authors_runs
from baselines.experiments.paper import published
from baselines.experiments.paper.figures import fig4
from baselines.experiments.paper.protocol import DEFAULT_PRESET, preset_of
from baselines.experiments.statistics import seed_stats
from baselines.experiments.suite import copy_results, json_files, results_folder
from baselines.learning.config import LearnerConfig
from baselines.runs.jobs import wall_times
from ffire_marl.config import PRESETS, FireConfig

NOTES = "reproduction_notes.md"  # the hand-written findings, linked when present
ALPHA = 0.05  # a setting "differs from the authors' runs" below this Mann–Whitney p

# Each option the learners see where our choice can differ from the authors' code (the
# paper's text, or our default): the config section, the field, the code's value, and
# what the value means.
TEXT_VS_IMPLEMENTATION = [
    ("fire_config", "reward_mode", "priority", "rewards per step: one by priority (`priority`) or their sum (`sum`)"),
    ("fire_config", "invert_dug_plane", True, "dug plane of the observation fed as 1 = not dug (`true`, the code) or 1 = dug (`false`, the paper's text)"),
    ("fire_config", "hide_after_offgrid_move", True, "a bulldozer that tried to leave the grid is missing from the observations until its next move (`true`, the code's drawing) or always observed (`false`)"),
    ("learner", "target_update_unit", "steps", "target network refreshed every 20 environment `steps` or `episodes`"),
    ("learner", "target_mode", "full", "TD target: the full 4-vector Keras target (`full`) or masked TD (`masked`)"),
    ("learner", "epsilon_schedule", "implementation", "ε schedule: 0.01 + 0.99·exp(−0.005·e) (`implementation`) or the table's numbers (`table`)"),
    ("learner", "epsilon_lag", 1, "episode e runs with ε(e − lag): the code decayed ε after each episode (`1`); `0` is one episode ahead"),
    ("learner", "replay_mode", "implementation", "replay: unbounded once demonstrations are loaded (`implementation`) or a FIFO of 20,000 (`bounded`)"),
    ("learner", "adam_formula", "keras", "Adam's ε placement: Keras's (`keras`) or torch's (`torch`)"),
]


def load_results(root: Path) -> dict[str, dict]:
    folder = results_folder(root)
    out = {}
    for _, r in json_files(folder):
        if isinstance(r, dict) and r.get("kind") in ("learner", "baseline"):
            out[r["setting"]] = r
    if not out:
        raise ValueError(f"no result files in {folder} (run `ffire reproduce --out {root}` first)")
    return out


def _fmt(x: float) -> str:
    return "–" if x != x else f"{x:.0f}"


def table(results: dict, n: int, demos: int,
          authors: dict | None = None) -> tuple[str, list[str]]:
    """One paper table as Markdown; also the settings whose paper mean is outside our CI.

    Columns: our mean over seeds with its 95 % CI beside the paper's mean; the spread
    over seeds and the best seed (what the CI rests on); with ``authors`` (their logged
    runs), their mean (sd) over runs and the Mann–Whitney p of ours against theirs; then
    the paper's own "Std. Dev." / "Best Reward" statistics of the mean curve, ours beside
    theirs.
    """
    theirs_head = ("| authors' runs: mean (sd) | p, ours vs theirs " if authors is not None else "")
    rows = ["| Algorithm | ours: mean | 95 % CI | paper | paper in CI | sd over seeds | best seed "
            f"{theirs_head}| curve sd: ours / paper | curve best: ours / paper |",
            "|---|---|---|---|---|---|---|" + ("---|---|" if authors is not None else "")
            + "---|---|"]
    outside = []
    paper_curve = published.CURVE_SD_BEST[(n, demos)]
    entries = [("baseline", "Baseline", results.get(f"baseline_N{n}"), published.BASELINE[n])]
    entries += [(algo, label, results.get(f"N{n}_d{demos}_{algo}"), published.MEANS[(n, demos)][algo])
                for algo, label in published.LABELS.items()]
    for key, label, r, p in entries:
        sd_p, best_p = paper_curve[key]
        theirs = "" if authors is None else _against_cells(r, authors.get(f"N{n}_d{demos}_{key}"))
        if r is None:
            rows.append(f"| {label} | not run | | {p} | | | {theirs}| – / {sd_p} | – / {best_p} |")
            continue
        s = seed_stats(r["final_mean"])
        inside = paper_inside(s, p)
        if not inside and key != "baseline":
            outside.append(r["setting"])
        mean = f"{s['mean']:.1f}" if key == "baseline" else f"{s['mean']:.0f}"
        rows.append(f"| {label} | {mean} | [{_fmt(s['ci_low'])}, {_fmt(s['ci_high'])}] | {p} | "
                    f"{'yes' if inside else '**no**'} | {_fmt(s['sd'])} | {s['best']:.0f} | "
                    f"{theirs}"
                    f"{_fmt(r.get('curve_sd', float('nan')))} / {sd_p} | "
                    f"{_fmt(r.get('curve_best', float('nan')))} / {best_p} |")
    return "\n".join(rows), outside


def paper_inside(stats: dict, paper: float) -> bool:
    """Whether the paper's mean lies inside our 95 % interval (:func:`seed_stats`)."""
    return stats["ci_low"] <= paper <= stats["ci_high"]


def _against_cells(ours: dict | None, theirs: dict | None) -> str:
    """The two table cells of the authors' runs: their mean (sd) and our p against them."""
    if theirs is None:
        return "– | – | "
    spread = f"{np.mean(theirs['final_mean']):.0f} ({np.std(theirs['final_mean'], ddof=1):.0f})"
    if ours is None:
        return f"{spread} | | "
    c = authors_runs.against_authors(ours, theirs)
    return f"{spread} | {c['p']:.3f}{'' if c['p'] >= ALPHA else ' *'} | "


def against_authors_counts(results: dict, authors: dict) -> tuple[list[str], list[str]]:
    """(the settings run that the authors logged, those of them where p < ALPHA)."""
    compared, differ = [], []
    for name in (authors_runs.setting_name(*c) for c in published.settings()):
        if name in results and name in authors:
            compared.append(name)
            if authors_runs.against_authors(results[name], authors[name])["p"] < ALPHA:
                differ.append(name)
    return compared, differ


def headline_claims(results: dict) -> list[str]:
    """The paper's three headline claims, each checked on our numbers (or 'not run')."""
    def mean(name):
        r = results.get(name)
        return seed_stats(r["final_mean"]) if r else None

    lines = []
    for n in (10, 14):
        ds, base = mean(f"N{n}_d1000_dueling-sarsa"), mean(f"baseline_N{n}")
        if ds and base:
            verdict = "holds" if ds["ci_low"] > base["mean"] else (
                "holds on the mean only" if ds["mean"] > base["mean"] else "does **not** hold")
            lines.append(f"- Dueling-SARSA with 1000 demonstrations beats the baseline on {n}×{n}: "
                         f"{ds['mean']:.0f} [{ds['ci_low']:.0f}, {ds['ci_high']:.0f}] vs "
                         f"{base['mean']:.0f} — {verdict}.")
        else:
            lines.append(f"- Dueling-SARSA with 1000 demonstrations vs baseline on {n}×{n}: not run.")
    for n in (10, 14):
        pairs = [("sarsa", "q"), ("dueling-sarsa", "dueling-q")]
        got = [(on, off, mean(f"N{n}_d1000_{on}"), mean(f"N{n}_d1000_{off}")) for on, off in pairs]
        if all(a and b for *_, a, b in got):
            parts = [f"{published.LABELS[on]} {a['mean']:.0f} vs {published.LABELS[off]} {b['mean']:.0f}"
                     for on, off, a, b in got]
            ok = all(a["mean"] > b["mean"] for *_, a, b in got)
            lines.append(f"- With 1000 demonstrations the on-policy learners beat the off-policy "
                         f"ones on {n}×{n}: {'; '.join(parts)} — {'holds' if ok else 'does **not** hold'}.")
        else:
            lines.append(f"- On- vs off-policy with 1000 demonstrations on {n}×{n}: not run.")
    zero = [(a, mean(f"N14_d0_{a}")) for a in published.LABELS]
    if all(s for _, s in zero):
        ok = all(s["mean"] < 0 for _, s in zero)
        parts = ", ".join(f"{published.LABELS[a]} {s['mean']:.0f}" for a, s in zero)
        lines.append(f"- Without demonstrations every learner is negative on 14×14: {parts} — "
                     f"{'holds' if ok else 'does **not** hold'}.")
    else:
        lines.append("- Without demonstrations on 14×14: not run.")
    return lines


def curve_summary(results: dict) -> list[str]:
    """Per learner setting: where the mean curve peaks and how far it falls after.

    A mean over the last 2500 episodes hides whether a learner is still improving,
    stable, or decaying from an earlier peak, which the investigation needs to know.
    Uses the stored block means (``curve_block`` episodes each), averaged over seeds.
    """
    rows = ["| setting | peak of the mean curve | at episode | last 2500 episodes | "
            "fall from the peak | seeds below 0 at the end |", "|---|---|---|---|---|---|"]
    for name, r in sorted(results.items()):
        if r["kind"] != "learner":
            continue
        c = np.asarray(r["curve"], dtype=np.float64).mean(0)
        k = int(np.argmax(c))
        final = float(np.mean(r["final_mean"]))
        below = sum(m < 0 for m in r["final_mean"])
        rows.append(f"| `{name}` | {c[k]:.0f} | {(k + 1) * r['curve_block']} | {final:.0f} | "
                    f"{c[k] - final:.0f} | {below} of {len(r['final_mean'])} |")
    return rows if len(rows) > 2 else ["No learner setting has run yet."]


def _config(result: dict, section: str) -> dict:
    """A result's rule or learner config as its dataclass reads it (a field the result
    predates has its default)."""
    cls = FireConfig if section == "fire_config" else LearnerConfig
    return cls.from_dict(result[section]).to_dict()


def values_used(learners: list[dict], section: str, key: str) -> list[str]:
    """The distinct values (as JSON) the learner settings used for one option."""
    return sorted({json.dumps(_config(r, section)[key]) for r in learners})


def options_used(results: dict) -> list[str]:
    """One line per point where text and implementation differ: the value(s) used."""
    learners = [r for r in results.values() if r["kind"] == "learner"]
    if not learners:
        return ["No learner setting has run yet."]
    lines = ["| option | value used | the implementation's | meaning |", "|---|---|---|---|"]
    for section, key, impl, meaning in TEXT_VS_IMPLEMENTATION:
        used = values_used(learners, section, key)
        mark = "" if used == [json.dumps(impl)] else " **(differs)**"
        lines.append(f"| `{key}` | {', '.join(f'`{u}`' for u in used)}{mark} | `{json.dumps(impl)}` | {meaning} |")
    lines += ["", "Every run generates its own demonstrations from its seed."]
    return lines


def reproduce_command(results: dict) -> str:
    """The ``ffire reproduce`` options that give the options these results used: the
    preset they match, and ``--set`` for each listed option that differs from it."""
    learners = [r for r in results.values() if r["kind"] == "learner"]
    if not learners:
        return ""
    preset, _ = preset_of(_config(learners[0], "fire_config"))
    defaults = {"fire_config": {**FireConfig().to_dict(), **PRESETS[preset]},
                "learner": LearnerConfig().to_dict()}
    flags = [] if preset == DEFAULT_PRESET else [f" --preset {preset}"]
    for section, key, _, _ in TEXT_VS_IMPLEMENTATION:
        used = values_used(learners, section, key)
        if len(used) == 1 and used != [json.dumps(defaults[section][key])]:
            flags.append(f" --set {key}={used[0]}")
    return "".join(flags)


def protocol_complete(results: dict) -> bool:
    """Every setting of the paper's tables ran its protocol: 10 seeds x 10,000 episodes,
    judged on the last 2500."""
    for n, d, a in published.settings():
        r = results.get(f"N{n}_d{d}_{a}")
        if r is None or (len(r["final_mean"]), r["episodes"], r["last"]) != (
                published.SEEDS, published.EPISODES_PER_RUN, published.LAST):
            return False
    return True


def cost_lines(results: dict, grid_file: Path) -> list[str]:
    """The measured cost: training wall time and process time over the settings, and the
    wall time the ``ffire reproduce`` invocations recorded."""
    learners = [r for r in results.values() if r["kind"] == "learner"]
    wall = sum(r.get("wall_s", 0.0) for r in learners)
    # a setting run with --workers k kept k processes busy for its wall time
    process_s = sum(r.get("wall_s", 0.0) * r.get("workers", 1) for r in learners)
    k = len(learners)
    what = (f"the whole grid ({k} settings)" if protocol_complete(results)
            else f"the {k} setting{'s' * (k != 1)} run")
    lines = [f"Training {what}: {process_s / 3600:.2f} process-hours; wall time summed over "
             f"the settings {wall / 3600:.2f} h (a setting trains its seeds stacked in one "
             f"process of one thread, or split over `--workers` processes; `ffire reproduce` "
             f"runs `--jobs` settings at once)."]
    split = sorted(r["setting"] for r in learners if r.get("workers", 1) > 1)
    if split:
        lines.append("Settings split over more than one process: "
                     + ", ".join(f"`{s}`" for s in split) + ".")
    if grid_file.exists():
        w = wall_times(json.loads(grid_file.read_text()))
        if w:
            lines.append(f"Wall time recorded in `grid.json` by the `ffire reproduce` "
                         f"invocations: {sum(w) / 3600:.2f} h over {len(w)} invocation(s).")
    return lines


def write_report(root: Path, docs: Path, authors_dir: Path | None = None) -> Path:
    """Write ``docs/reproduction.md`` and ``docs/figures/fig4.png`` from the results in
    ``root`` (named in the report as given); with ``authors_dir`` (``ffire authors``'s
    folder), every setting beside the authors' logged runs too."""
    root, docs = Path(root), Path(docs)
    results = load_results(root)
    authors = None if authors_dir is None else authors_runs.load(authors_dir)
    docs.mkdir(parents=True, exist_ok=True)
    src_dir = results_folder(root)
    copy_results(results, src_dir, root / "grid.json", docs / "results")
    fig4(results, docs / "figures" / "fig4.png", authors=authors)
    lines = _header(results, root, authors_dir) + [
        "## Options", "", *options_used(results), "",
        "## Headline claims", "", *headline_claims(results), ""]
    lines += _tables(results, authors)
    theirs = "; dashed, the authors' logged runs, smoothed alike" if authors else ""
    lines += ["## Fig. 4", "",
              "Mean ± sd over seeds of 50-episode means, smoothed over 100 episodes"
              f"{theirs}; the dashed black line is the baseline. ![Fig. 4](figures/fig4.png)", ""]
    any_r = next(iter(results.values()))
    lines += ["## Learning curves in numbers", "",
              "The mean curve over seeds in blocks of "
              f"{any_r['curve_block']} episodes: its highest block, where it is, and how far "
              "the last-2500 mean lies below it (a large fall means a learner that decays "
              "late, so its table entry depends on when the run stops).", "",
              *curve_summary(results), ""]
    lines += _outside(results, docs)
    if authors is not None:
        lines += ["", *_against_authors(results, authors)]
    lines += ["", "## Cost", "", *cost_lines(results, root / "grid.json")]
    out = docs / "reproduction.md"
    out.write_text("\n".join(lines) + "\n")
    return out


def summary_lines(results: dict, authors: dict, page: str) -> list[str]:
    """The reproduction in a few lines, for the README's generated block: the paper's
    means inside our intervals, the settings indistinguishable from the authors' runs,
    the headline claims; ``page``: the link to the full report."""
    outside = [s for (n, d) in published.TABLE_NUMBERS for s in table(results, n, d)[1]]
    learners = [r for r in results.values() if r["kind"] == "learner"]
    compared, differ = against_authors_counts(results, authors)
    claims = headline_claims(results)
    held = sum(line.endswith("— holds.") for line in claims)
    return textwrap.wrap(f"Of the {len(learners)} settings run, the paper's mean lies inside our 95 % "
            f"interval in {len(learners) - len(outside)}, and {len(compared) - len(differ)} "
            f"of {len(compared)} are indistinguishable from the authors' own logged runs "
            f"(two-sided Mann–Whitney p ≥ {ALPHA}); {held} of the {len(claims)} checks of "
            f"the paper's three headline claims hold on our numbers. The tables, the tests and Fig. 4 with "
            f"both sets of curves: [{page}]({page}).", width=90)


def _header(results: dict, root: Path, authors_dir: Path | None) -> list[str]:
    any_r = next(iter(results.values()))
    learners = [r for r in results.values() if r["kind"] == "learner"]
    seeds = sorted({len(r["final_mean"]) for r in learners}) or [len(any_r["final_mean"])]
    episodes = sorted({r["episodes"] for r in results.values()})
    scope = ("the whole grid of the paper's protocol" if protocol_complete(results) else
             f"{len(learners)} of the {len(published.settings())} settings of the paper's tables")
    return [
        "# Reproduction of Hammond et al.: Tables II–VII and Fig. 4",
        "",
        f"Generated by `ffire report {root}` from {scope} ({len(learners)} learner "
        f"settings; seeds per setting {seeds}; episodes per run {episodes}; each number is "
        f"a seed's mean return over its last {any_r['last']} episodes, then mean / sd / "
        f"best / 95 % Student-t CI over seeds). Rerun with `ffire reproduce --out "
        f"DIR{reproduce_command(results)}`, then `ffire report DIR`"
        + (f" (the authors' logged runs from `{authors_dir}`, which `ffire authors` derives "
           "from their logs)." if authors_dir is not None else "."),
        "",
    ]


def _tables(results: dict, authors: dict | None) -> list[str]:
    lines = ["## How to read the tables", "",
             "Each table: our mean over seeds (each seed's mean of its last episodes) with "
             "its 95 % Student-t interval beside the paper's mean; the spread over seeds "
             "and the best seed; then the statistics the paper prints beside its means, "
             "ours computed its way: the mean over seeds of each of the last episodes is a "
             "curve, and the paper's \"Std. Dev.\" and \"Best Reward\" are that curve's "
             "standard deviation and maximum (the only reading that fits its baseline rows: "
             "80 and 1387 on 10×10)."
             + (" The authors' runs: their mean and sd over their logged runs (each run's "
                "mean of its last episodes, as ours), and the p-value of a two-sided "
                f"Mann–Whitney U test of our seeds against their runs (* below {ALPHA})."
                if authors is not None else ""), ""]
    for (n, demos), num in published.TABLE_NUMBERS.items():
        md, _ = table(results, n, demos, authors)
        lines += [f"## Table {num}: {n}×{n}, {demos} demonstration episodes", "", md, ""]
    return lines


def _outside(results: dict, docs: Path) -> list[str]:
    outside = [s for (n, d) in published.TABLE_NUMBERS for s in table(results, n, d)[1]]
    lines = ["## Where the paper's mean falls outside our 95 % interval", ""]
    if outside:
        lines.append("Settings: " + ", ".join(f"`{s}`" for s in outside) + ".")
    else:
        lines.append("None of the settings run.")
    if (docs / NOTES).exists():
        lines += ["", f"The findings behind each are in [{NOTES}]({NOTES})."]
    return lines


def _against_authors(results: dict, authors: dict) -> list[str]:
    """How many settings match the authors' runs, what their logs hold, and whether the
    paper printed their logs' means."""
    compared, differ = against_authors_counts(results, authors)
    runs = sorted({r["runs"] for r in authors.values()})
    missing = authors_runs.missing_settings(authors)
    named = [(authors_runs.setting_name(n, d, a), published.MEANS[(n, d)][a])
             for (n, d, a) in published.settings()]
    printed = [name for name, mean in named if name in authors
               and not authors_runs.printed_vs_logged(
                   mean, float(np.mean(authors[name]["final_mean"])))]
    lines = ["## Against the authors' logged runs", "",
             f"Their logs hold {len(authors)} of the {len(published.settings())} settings, "
             f"with {' or '.join(map(str, runs))} runs each"
             + (f"; they lack {', '.join(f'`{m}`' for m in missing)}." if missing else
                "; none is missing."),
             "",
             f"Of the {len(compared)} settings run here that they logged, "
             f"{len(compared) - len(differ)} are indistinguishable from their runs "
             f"(p ≥ {ALPHA})"
             + (": all." if not differ else
                "; these differ: " + ", ".join(f"`{d}`" for d in differ) + "."),
             ""]
    if printed:
        lines.append("The paper's printed mean is not their logs' mean (decimals dropped) in: "
                     + ", ".join(f"`{p}`" for p in printed) + ".")
    else:
        lines.append("The paper's printed mean is their logs' mean with the decimals dropped "
                     "in every setting they logged.")
    return lines
