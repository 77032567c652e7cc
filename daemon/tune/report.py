"""What ``ttc-assist tune`` writes: trials and Pareto front (CSV, Markdown), the front's figure,
the recommended set as a TOML fragment, and the held-out check against the defaults.

The held-out check runs the recommended set and the declared defaults on seeds the study never
ran (``check_seed``: another noise and subject-seed draw) with the first ``check_population``
subjects (by default 10: the tuning subjects and more),
on the tuning course and on the other course, and compares them per subject with the paired
tests of daemon/report/stats.py (Wilcoxon signed-rank primary, paired t-test, bootstrap CI).
"""

from __future__ import annotations

import csv
from pathlib import Path

from daemon.tune import objectives as obj
from daemon.tune import space

CHECK_METRICS = (
    "collisions",
    "time_censored_s",
    "completed",
    "effort_Ns",
    "against_assist_Ns",
    "reversals_cmd",
    "min_clearance_m",
)


def write_trials_csv(rows: list[dict], path: Path) -> Path:
    keys = [d.key for d in space.SEARCH]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["trial", *keys, *obj.OBJECTIVES, "completed", "constraint", "feasible", "pareto"])
        for r in rows:
            s = r["scores"]
            w.writerow(
                [r["number"], *(r["params"][k] for k in keys), *(s[k] for k in obj.OBJECTIVES), s["completed"]]
                + [r["constraint"], r["feasible"], r["pareto"]]
            )
    return path


def _fmt(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def pareto_markdown(rows: list[dict], refs: dict, rec: dict | None) -> str:
    keys = [d.key.split(".", 1)[1] for d in space.SEARCH]
    head = ["set", *keys, *(obj.LABELS[k] for k in obj.OBJECTIVES), "completed"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    defaults = space.defaults()

    def line(label, params, scores):
        cells = [label, *(_fmt(params[k]) if params else "—" for k in defaults)]
        cells += [_fmt(scores[k]) for k in obj.OBJECTIVES] + [f"{scores['completed']:.0%}"]
        lines.append("| " + " | ".join(cells) + " |")

    line("no assist", None, refs["none"])
    line("defaults (Table 2)", defaults, refs["defaults"])
    for r in sorted((r for r in rows if r["pareto"]), key=lambda r: [r["scores"][k] for k in obj.OBJECTIVES]):
        line(
            f"trial {r['number']}{' **recommended**' if rec and r['number'] == rec['number'] else ''}",
            r["params"],
            r["scores"],
        )
    n_feasible = sum(r["feasible"] for r in rows)
    lines += [
        "",
        f"{len(rows)} complete trials, {n_feasible} feasible (no more collisions per run than no assist), "
        f"{sum(r['pareto'] for r in rows)} on the Pareto front of the feasible ones (all objectives minimised).",
    ]
    return "\n".join(lines) + "\n"


def plot_pareto(rows: list[dict], refs: dict, rec: dict | None, path: Path) -> Path:
    """Time against each other objective: every trial, the front, the references."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 4.2), layout="constrained")
    axes = fig.subplots(1, 3)
    for ax, key in zip(axes, ("collisions", "effort_Ns", "against_Ns")):
        for group, style in (
            ([r for r in rows if not r["feasible"]], dict(marker="x", color="0.6", label="infeasible trial")),
            (
                [r for r in rows if r["feasible"] and not r["pareto"]],
                dict(marker="o", color="0.5", label="feasible trial"),
            ),
            ([r for r in rows if r["pareto"]], dict(marker="o", color="tab:blue", label="Pareto front")),
        ):
            ax.scatter([r["scores"]["time_s"] for r in group], [r["scores"][key] for r in group], s=22, **style)
        for label, m in (("none", "^"), ("defaults", "s")):
            ax.scatter(refs[label]["time_s"], refs[label][key], marker=m, color="k", s=50, label=f"{label}")
        if rec:
            ax.scatter(
                rec["scores"]["time_s"], rec["scores"][key], marker="*", color="tab:red", s=180, label="recommended"
            )
        ax.set_xlabel(obj.LABELS["time_s"])
        ax.set_ylabel(obj.LABELS[key])
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.savefig(path, dpi=110)
    return path


def recommended_toml(rec: dict, study_name: str, setup) -> str:
    s = rec["scores"]
    header = (
        f"ttc-assist tune: study {study_name}, trial {rec['number']} (recommended: fewest collisions on the front)\n"
        f"world {setup.world}, {setup.population} subjects, seed {setup.seed}, {setup.time_limit_s:g} s runs\n"
        + ", ".join(f"{obj.LABELS[k]} {s[k]:.4g}" for k in obj.OBJECTIVES)
        + "\nuse: ttc-assist ... --config THIS_FILE"
    )
    return space.toml_fragment(rec["params"], header)


def heldout(setup, rec_params: dict, executor, progress, *, worlds: list[str], seed: int, population: int) -> dict:
    """``{world: rows}`` of the recommended set ("tuned") and the defaults ("default"), all the
    runs submitted at once."""
    from dataclasses import replace

    from daemon.tune.study import jobs, run_rows
    from device_sim.subjects import population as names

    subjects = names(population)
    labels = [
        (w, label, params) for w in worlds for label, params in (("default", space.defaults()), ("tuned", rec_params))
    ]
    job_list = [j for w, _, params in labels for j in jobs(replace(setup, world=w), subjects, "proposed", params, seed)]
    rows = iter(run_rows(executor, job_list, progress))
    by_world: dict[str, list[dict]] = {w: [] for w in worlds}
    for w, label, _ in labels:
        by_world[w] += [{**next(rows), "method": label, "check_world": w} for _ in subjects]
    return by_world


def heldout_markdown(rows_by_world: dict[str, list[dict]], seed: int) -> str:
    from daemon.report import stats, tables

    lines = [
        "## Held-out check: recommended set (tuned) vs defaults",
        "",
        f"Seed offset {seed} (the study never ran it); paired per subject. {stats.power_note(len({r['subject'] for rows in rows_by_world.values() for r in rows}))}.",
    ]
    for world, rows in rows_by_world.items():
        tests = stats.paired_tests(rows, CHECK_METRICS, "tuned", "default")
        lines += ["", f"### {world}", "", tables.significance_table(tests)]
    return "\n".join(lines) + "\n"
