"""``ffire report``: Tables II-VII and Fig. 4 of the paper from a ``ffire reproduce`` folder.

Reads only the compact results (``DIR/results/*.json``), so a committed results folder
is enough to rebuild the report. Writes ``reproduction.md`` and ``figures/fig4.png``
into ``--docs`` (default ``docs/``), and copies the compact results to
``docs/results/`` so they can be committed with the report.

Statistics per setting: each seed's mean return over the last ``last`` episodes (2500
in the paper); over seeds their mean, standard deviation, best seed and a 95 %
Student-t confidence interval of the mean. The paper's published mean gets a mark where
it falls outside that interval.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np
from scipy import stats

ALGO_LABELS = {"q": "Q-Network", "sarsa": "SARSA", "dueling-q": "Dueling Q-Network",
               "dueling-sarsa": "Dueling SARSA"}
TABLE_NUMBERS = {(10, 0): "II", (10, 100): "III", (10, 1000): "IV",
                 (14, 0): "V", (14, 100): "VI", (14, 1000): "VII"}
# The paper's Tables II-VII: mean of the last 2500 episodes over 10 runs (SPEC §3).
PAPER_MEANS = {
    (10, 0): {"q": 221, "sarsa": 132, "dueling-q": 956, "dueling-sarsa": 241},
    (10, 100): {"q": 878, "sarsa": 776, "dueling-q": 521, "dueling-sarsa": 1031},
    (10, 1000): {"q": 907, "sarsa": 1607, "dueling-q": 1369, "dueling-sarsa": 1745},
    (14, 0): {"q": -550, "sarsa": -398, "dueling-q": -40, "dueling-sarsa": -455},
    (14, 100): {"q": 652, "sarsa": 670, "dueling-q": 667, "dueling-sarsa": 836},
    (14, 1000): {"q": -459, "sarsa": 1057, "dueling-q": 522, "dueling-sarsa": 1713},
}
PAPER_BASELINE = {10: 1129, 14: 1152}
# The cost target set for the reproduction: the whole grid within 2.5 h on a 2-core machine.
TARGET_HOURS, TARGET_CORES = 2.5, 2
# The tables' "Std. Dev." and "Best Reward": the standard deviation and maximum over the
# last 2500 episodes of the mean over runs of each episode (only that reading fits the
# baseline's 80 and 1387: see experiments.summarize_episodes). Table VI's Q-network
# "best" of 169 is below its own mean of 652; it is printed as published.
PAPER_CURVE_SD_BEST = {
    (10, 0): {"baseline": (80, 1387), "q": (283, 715), "sarsa": (240, 563),
              "dueling-q": (352, 1335), "dueling-sarsa": (296, 582)},
    (10, 100): {"baseline": (80, 1387), "q": (357, 1758), "sarsa": (237, 1292),
                "dueling-q": (378, 1535), "dueling-sarsa": (162, 1312)},
    (10, 1000): {"baseline": (80, 1387), "q": (343, 1696), "sarsa": (108, 1748),
                 "dueling-q": (276, 1826), "dueling-sarsa": (83, 1860)},
    (14, 0): {"baseline": (125, 1513), "q": (144, -139), "sarsa": (116, -92),
              "dueling-q": (335, 349), "dueling-sarsa": (134, -44)},
    (14, 100): {"baseline": (125, 1513), "q": (418, 169), "sarsa": (257, 1275),
                "dueling-q": (404, 1748), "dueling-sarsa": (224, 1249)},
    (14, 1000): {"baseline": (125, 1513), "q": (253, 411), "sarsa": (316, 1626),
                 "dueling-q": (406, 1534), "dueling-sarsa": (108, 1846)},
}
NOTES = "reproduction_notes.md"  # hand-written investigation, included when present


def seed_stats(final_means) -> dict:
    m = np.asarray(final_means, dtype=np.float64)
    n = len(m)
    sd = float(m.std(ddof=1)) if n > 1 else float("nan")
    half = float(stats.t.ppf(0.975, n - 1) * sd / np.sqrt(n)) if n > 1 else float("nan")
    return dict(n=n, mean=float(m.mean()), sd=sd, best=float(m.max()),
                ci_low=float(m.mean() - half), ci_high=float(m.mean() + half))


def load_results(root: Path) -> dict[str, dict]:
    folder = root / "results" if (root / "results").is_dir() else root
    out = {}
    for p in sorted(folder.glob("*.json")):
        try:
            r = json.loads(p.read_text())
        except ValueError as e:
            raise ValueError(f"{p}: not a result file ({e})") from None
        if r.get("kind") in ("learner", "baseline"):
            out[r["setting"]] = r
    if not out:
        raise ValueError(f"no result files in {folder} (run `ffire reproduce --out {root}` first)")
    return out


def _fmt(x: float) -> str:
    return "–" if x != x else f"{x:.0f}"


def table(results: dict, n: int, demos: int) -> tuple[str, list[str]]:
    """One paper table as Markdown; also the settings whose paper mean is outside our CI.

    Columns: our mean over seeds with its 95 % CI beside the paper's mean; the spread
    over seeds and the best seed (what the CI rests on); then the paper's own
    "Std. Dev." / "Best Reward" statistics of the mean curve, ours beside theirs.
    """
    rows = ["| Algorithm | ours: mean | 95 % CI | paper | paper in CI | sd over seeds | best seed "
            "| curve sd: ours / paper | curve best: ours / paper |",
            "|---|---|---|---|---|---|---|---|---|"]
    outside = []
    paper_curve = PAPER_CURVE_SD_BEST[(n, demos)]
    entries = [("baseline", "Baseline", results.get(f"baseline_N{n}"), PAPER_BASELINE[n])]
    entries += [(algo, label, results.get(f"N{n}_d{demos}_{algo}"), PAPER_MEANS[(n, demos)][algo])
                for algo, label in ALGO_LABELS.items()]
    for key, label, r, p in entries:
        sd_p, best_p = paper_curve[key]
        if r is None:
            rows.append(f"| {label} | not run | | {p} | | | | – / {sd_p} | – / {best_p} |")
            continue
        s = seed_stats(r["final_mean"])
        inside = s["ci_low"] <= p <= s["ci_high"]
        if not inside and key != "baseline":
            outside.append(r["setting"])
        mean = f"{s['mean']:.1f}" if key == "baseline" else f"{s['mean']:.0f}"
        rows.append(f"| {label} | {mean} | [{_fmt(s['ci_low'])}, {_fmt(s['ci_high'])}] | {p} | "
                    f"{'yes' if inside else '**no**'} | {_fmt(s['sd'])} | {s['best']:.0f} | "
                    f"{_fmt(r.get('curve_sd', float('nan')))} / {sd_p} | "
                    f"{_fmt(r.get('curve_best', float('nan')))} / {best_p} |")
    return "\n".join(rows), outside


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
            parts = [f"{ALGO_LABELS[on]} {a['mean']:.0f} vs {ALGO_LABELS[off]} {b['mean']:.0f}"
                     for on, off, a, b in got]
            ok = all(a["mean"] > b["mean"] for *_, a, b in got)
            lines.append(f"- With 1000 demonstrations the on-policy learners beat the off-policy "
                         f"ones on {n}×{n}: {'; '.join(parts)} — {'holds' if ok else 'does **not** hold'}.")
        else:
            lines.append(f"- On- vs off-policy with 1000 demonstrations on {n}×{n}: not run.")
    zero = [(a, mean(f"N14_d0_{a}")) for a in ALGO_LABELS]
    if all(s for _, s in zero):
        ok = all(s["mean"] < 0 for _, s in zero)
        parts = ", ".join(f"{ALGO_LABELS[a]} {s['mean']:.0f}" for a, s in zero)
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


def figure(results: dict, path: Path, smooth: int = 2) -> None:
    """Fig. 4: 2 rows (grid sizes) x 3 columns (demonstrations), mean ± sd over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(15, 8), sharex=True)
    for i, n in enumerate((10, 14)):
        base = results.get(f"baseline_N{n}")
        for j, demos in enumerate((0, 100, 1000)):
            ax = axes[i, j]
            for algo, label in ALGO_LABELS.items():
                r = results.get(f"N{n}_d{demos}_{algo}")
                if r is None:
                    continue
                c = np.asarray(r["curve"], dtype=np.float64)  # (seeds, blocks) block means
                if smooth > 1:  # moving average over blocks, as the paper smoothed episodes
                    k = np.ones(smooth) / smooth
                    c = np.stack([np.convolve(row, k, mode="valid") for row in c])
                x = (np.arange(c.shape[1]) + smooth / 2) * r["curve_block"]
                mu, sd = c.mean(0), c.std(0)
                ax.plot(x, mu, label=label, lw=1.2)
                ax.fill_between(x, mu - sd, mu + sd, alpha=0.2)
            if base:
                ax.axhline(np.mean(base["final_mean"]), color="k", ls="--", lw=1, label="Baseline")
            ax.set_title(f"{n}×{n}, {demos} demonstration episodes")
            ax.set_ylim(-1200, 2000)
            ax.grid(alpha=0.3)
            if i == 1:
                ax.set_xlabel("episode")
            if j == 0:
                ax.set_ylabel("return")
    legend = {}  # label -> handle, over every panel (a panel may lack some learners)
    for ax in axes.flat:
        for h, label in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(label, h)
    if legend:
        fig.legend(list(legend.values()), list(legend), loc="lower center", ncol=5)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# Each point where the paper's text and the authors' code differ (SPEC): the config
# section, field, the implementation's value, and what the value means.
SPEC_DIFFERENCES = [
    ("fire_config", "reward_mode", "priority", "rewards per step: one by priority (`priority`) or their sum (`sum`)"),
    ("fire_config", "invert_dug_plane", True, "dug plane of the observation fed as 1 = not dug (`true`, the code) or 1 = dug (`false`, the paper's text)"),
    ("learner", "target_update_unit", "steps", "target network refreshed every 20 environment `steps` or `episodes`"),
    ("learner", "target_mode", "full", "TD target: the full 4-vector Keras target (`full`) or masked TD (`masked`)"),
    ("learner", "epsilon_schedule", "implementation", "ε schedule: 0.01 + 0.99·exp(−0.005·e) (`implementation`) or the table's numbers (`table`)"),
    ("learner", "replay_mode", "implementation", "replay: unbounded once demonstrations are loaded (`implementation`) or a FIFO of 20,000 (`bounded`)"),
    ("learner", "adam_formula", "keras", "Adam's ε placement: Keras's (`keras`) or torch's (`torch`)"),
]


def _values_used(learners: list[dict], section: str, key: str) -> list[str]:
    """The distinct values (as JSON) the learner settings used for one option."""
    return sorted({json.dumps(r[section].get(key)) for r in learners})


def options_used(results: dict) -> list[str]:
    """One line per SPEC difference: the value(s) the learner settings used."""
    learners = [r for r in results.values() if r["kind"] == "learner"]
    if not learners:
        return ["No learner setting has run yet."]
    lines = ["| option | value used | the implementation's | meaning |", "|---|---|---|---|"]
    for section, key, impl, meaning in SPEC_DIFFERENCES:
        used = _values_used(learners, section, key)
        mark = "" if used == [json.dumps(impl)] else " **(differs)**"
        lines.append(f"| `{key}` | {', '.join(f'`{u}`' for u in used)}{mark} | `{json.dumps(impl)}` | {meaning} |")
    lines += ["", "Every run generates its own demonstrations from its seed."]
    return lines


def reproduce_flags(results: dict) -> str:
    """The ``--set`` flags that give ``ffire reproduce`` the options these results used."""
    learners = [r for r in results.values() if r["kind"] == "learner"]
    flags = []
    for section, key, impl, _ in SPEC_DIFFERENCES:
        used = _values_used(learners, section, key)
        if len(used) == 1 and used != [json.dumps(impl)]:
            flags.append(f" --set {key}={used[0]}")
    return "".join(flags)


def cost_against_target(learners: list[dict], process_s: float) -> str:
    """The grid's cost as wall time on the target machine's cores, against the target.

    Process time / cores is a lower bound: the cores kept busy from start to end.
    """
    cells = {(n, d, a) for (n, d), means in PAPER_MEANS.items() for a in means}
    done = {(r["grid_size"], r["demos"], r["algo"]) for r in learners}
    whole = cells <= done
    hours = process_s / 3600 / TARGET_CORES
    verdict = ("missed" if hours > TARGET_HOURS else
               "met" if whole else "not known until the whole grid has run")
    k = len(learners)
    what = "the whole grid" if whole else f"the {k} setting{'s' * (k != 1)} run so far"
    return (f"Training {what} takes at least {hours:.2f} h of wall time on {TARGET_CORES} cores "
            f"(process time / {TARGET_CORES}: both cores busy throughout); the target is "
            f"{TARGET_HOURS} h for the whole grid: {verdict}.")


def write_report(root: Path, docs: Path) -> Path:
    results = load_results(root)
    docs.mkdir(parents=True, exist_ok=True)
    copy_dir = docs / "results"
    src_dir = root / "results" if (root / "results").is_dir() else root
    grid_file = root / "grid.json"  # the invocations' wall times (ffire reproduce)
    if copy_dir.resolve() != src_dir.resolve():
        copy_dir.mkdir(exist_ok=True)
        for name in results:
            shutil.copy2(src_dir / f"{name}.json", copy_dir / f"{name}.json")
        if grid_file.exists():  # so that the wall times outlive the run folder
            shutil.copy2(grid_file, copy_dir / grid_file.name)
    figure(results, docs / "figures" / "fig4.png")
    any_r = next(iter(results.values()))
    learners = [r for r in results.values() if r["kind"] == "learner"]
    seeds = sorted({len(r["final_mean"]) for r in learners}) or [len(any_r["final_mean"])]
    episodes = sorted({r["episodes"] for r in results.values()})
    wall = sum(r.get("wall_s", 0.0) for r in learners)
    # a setting run with --workers k kept k processes busy for its wall time
    process_s = sum(r.get("wall_s", 0.0) * r.get("workers", 1) for r in learners)
    split = sorted(r["setting"] for r in learners if r.get("workers", 1) > 1)
    lines = [
        "# Reproduction of Hammond et al.: Tables II–VII and Fig. 4",
        "",
        f"Generated by `ffire report` from `{root}` ({len(learners)} learner settings; "
        f"seeds per setting {seeds}; episodes per run {episodes}; each number is a seed's "
        f"mean return over its last {any_r['last']} episodes, then mean / sd / best / 95 % "
        f"Student-t CI over seeds). Reproduce with `ffire reproduce --out {root}{reproduce_flags(results)}` then "
        f"`ffire report {root}`.",
        "",
        "## Options",
        "",
        *options_used(results),
        "",
        "## Headline claims",
        "",
        *headline_claims(results),
        "",
    ]
    lines += ["## How to read the tables", "",
              "Each table: our mean over seeds (each seed's mean of its last episodes) with "
              "its 95 % Student-t interval beside the paper's mean; the spread over seeds "
              "and the best seed; then the statistics the paper prints beside its means, "
              "ours computed its way: the mean over seeds of each of the last episodes is a "
              "curve, and the paper's \"Std. Dev.\" and \"Best Reward\" are that curve's "
              "standard deviation and maximum (the only reading that fits its baseline rows: "
              "80 and 1387 on 10×10, ours 91 and 1364).", ""]
    all_outside = []
    for (n, demos), num in TABLE_NUMBERS.items():
        md, outside = table(results, n, demos)
        all_outside += outside
        lines += [f"## Table {num}: {n}×{n}, {demos} demonstration episodes", "", md, ""]
    lines += ["## Fig. 4", "",
              "Mean ± sd over seeds of 50-episode means, smoothed over 100 episodes; the dashed "
              "line is the baseline. ![Fig. 4](figures/fig4.png)", ""]
    lines += ["## Learning curves in numbers", "",
              "The mean curve over seeds in blocks of "
              f"{any_r['curve_block']} episodes: its highest block, where it is, and how far "
              "the last-2500 mean lies below it (a large fall means a learner that decays "
              "late, so its table entry depends on when the run stops).", "",
              *curve_summary(results), ""]
    lines += ["## Where the paper's mean falls outside our 95 % interval", ""]
    if all_outside:
        lines.append("Settings: " + ", ".join(f"`{s}`" for s in all_outside) + ".")
    else:
        lines.append("None of the settings run.")
    notes = docs / NOTES
    if notes.exists():
        lines += ["", f"The investigation is in [{NOTES}]({NOTES})."]
    lines += ["", "## Cost", "",
              f"Training wall time summed over the settings: {wall / 3600:.2f} h; "
              f"process time {process_s / 3600:.2f} h (a setting trains its seeds stacked "
              f"in one process of one thread, or split over `--workers` processes; "
              f"`ffire reproduce` runs `--jobs` settings at once)."]
    if split:
        lines.append("Settings split over more than one process: "
                     + ", ".join(f"`{s}`" for s in split) + ".")
    lines.append(cost_against_target(learners, process_s))
    if grid_file.exists():
        g = json.loads(grid_file.read_text())
        if g.get("wall_s_sessions"):
            lines.append(f"Wall time recorded in `grid.json` by the `ffire reproduce` "
                         f"invocations: {sum(g['wall_s_sessions']) / 3600:.2f} h over "
                         f"{len(g['wall_s_sessions'])} invocation(s).")
    out = docs / "reproduction.md"
    out.write_text("\n".join(lines) + "\n")
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", metavar="DIR", help="a `ffire reproduce` folder (or a results folder)")
    parser.add_argument("--docs", default="docs", help="where reproduction.md and figures/ go")


def main(args: argparse.Namespace) -> int:
    try:
        out = write_report(Path(args.dir), Path(args.docs))
    except ValueError as e:
        print(f"ffire report: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {out} and {Path(args.docs) / 'figures' / 'fig4.png'}")
    return 0
