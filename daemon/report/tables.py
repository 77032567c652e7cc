"""CSV and Markdown tables of per-run metrics and paired tests.

- :func:`metrics_csv` writes one row per run (meta columns first, then the metrics of
  :data:`daemon.report.metrics.METRIC_KEYS`, then any other keys, sorted).
- :func:`summary_markdown` returns plain Markdown with three sections: a per-subject table
  (subject × method for the key metrics), a per-method mean ± sd table and the significance
  table of :func:`daemon.report.stats.paired_tests`.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from .metrics import META_KEYS, METRIC_KEYS, METRIC_LABELS
from .stats import paired_tests
from .trace import METHODS

#: Columns of the per-subject table.
SUBJECT_TABLE_METRICS: tuple[str, ...] = (
    "completed",
    "time_s",
    "reversals_cmd",
    "reversals_res",
    "collisions",
    "peak_abs_f_v",
    "peak_abs_f_omega",
)
#: Rows of the per-method table.
METHOD_TABLE_METRICS: tuple[str, ...] = (
    "completed",
    "time_s",
    "reversals_cmd",
    "reversals_res",
    "collisions",
    "contact_s",
    "min_clearance_m",
    "case1_s",
    "case2_s",
    "mean_abs_f_v",
    "peak_abs_f_v",
    "mean_abs_f_omega",
    "peak_abs_f_omega",
    "effort_Ns",
    "path_m",
)
#: Metrics tested by default (when ``summary_markdown`` gets ``tests=None``).
DEFAULT_TEST_METRICS: tuple[str, ...] = (
    "reversals_cmd",
    "reversals_res",
    "time_s",
    "collisions",
    "contact_s",
    "peak_abs_f_v",
    "peak_abs_f_omega",
    "mean_abs_f_v",
    "mean_abs_f_omega",
    "effort_Ns",
)


def method_order(methods: Iterable[str]) -> list[str]:
    """Known methods in :data:`METHODS` order, then any others sorted."""
    ms = set(map(str, methods))
    return [m for m in METHODS if m in ms] + sorted(ms - set(METHODS))


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, np.generic):
        return str(v.item())
    return str(v)


def metrics_csv(rows: Sequence[Mapping], path: str | Path) -> Path:
    """Write the rows as CSV (NaN as ``nan``, None as empty, booleans true/false); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    keys = set().union(*(r.keys() for r in rows)) if rows else set()
    cols = [k for k in (*META_KEYS, *METRIC_KEYS) if k in keys] + sorted(keys - set(META_KEYS) - set(METRIC_KEYS))
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow([_cell(r.get(k)) for k in cols])
    return path


def fmt(v, metric: str = "") -> str:
    """A value for a Markdown cell: counts as integers, times/forces with 2–3 decimals."""
    if v is None:
        return "–"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if math.isnan(f):
        return "–"
    if math.isinf(f):
        return "∞" if f > 0 else "−∞"
    if metric in ("reversals_cmd", "reversals_res", "collisions", "collision_events", "n_samples") and f == int(f):
        return str(int(f))
    if abs(f) >= 100:
        return f"{f:.1f}"
    if abs(f) >= 1:
        return f"{f:.2f}"
    return f"{f:.3f}"


def fmt_pm(mu, sd) -> str:
    """``mean ± sd`` with both at the mean's precision (``–`` for a NaN sd)."""
    if mu is None or not math.isfinite(float(mu)):
        return "–"
    ref = abs(float(mu)) or (abs(float(sd)) if sd is not None and math.isfinite(float(sd)) else 0.0)
    d = 1 if ref >= 100 else 2 if ref >= 1 else 3
    s = f"{float(mu):.{d}f}"
    if sd is not None and math.isfinite(float(sd)):
        s += f" ± {float(sd):.{d}f}"
    return s


def fmt_p(p) -> str:
    if p is None or not math.isfinite(float(p)):
        return "–"
    p = float(p)
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def _table(header: Sequence[str], body: Iterable[Sequence[str]], align: str | None = None) -> str:
    header = list(header)
    al = align or ("l" + "r" * (len(header) - 1))
    sep = ["---:" if a == "r" else ":---" for a in al]
    esc = lambda c: str(c).replace("|", "\\|")  # noqa: E731
    lines = ["| " + " | ".join(map(esc, header)) + " |", "| " + " | ".join(sep) + " |"]
    for row in body:
        lines.append("| " + " | ".join(map(esc, row)) + " |")
    return "\n".join(lines)


def _mean_sd(vals: list[float]) -> tuple[float, float, int]:
    f = np.array([v for v in vals if math.isfinite(v)], dtype=float)
    if f.size == 0:
        return math.nan, math.nan, 0
    return float(f.mean()), (float(f.std(ddof=1)) if f.size > 1 else math.nan), int(f.size)


def _num(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def per_subject_table(rows: Sequence[Mapping], metrics: Sequence[str] = SUBJECT_TABLE_METRICS) -> str:
    """Subject × method rows (sorted by subject, then method); a Seed column when repeated."""
    methods = method_order(r["method"] for r in rows)
    order = {m: i for i, m in enumerate(methods)}
    srt = sorted(rows, key=lambda r: (str(r["subject"]), order[str(r["method"])], _num(r.get("seed"))))
    pairs = [(str(r["subject"]), str(r["method"])) for r in rows]
    repeated = len(set(pairs)) < len(pairs)
    header = ["Subject", "Method"] + (["Seed"] if repeated else []) + [METRIC_LABELS.get(m, m) for m in metrics]
    body = []
    for r in srt:
        body.append(
            [str(r["subject"]), str(r["method"])]
            + ([fmt(r.get("seed"))] if repeated else [])
            + [fmt(r.get(m), m) for m in metrics]
        )
    return _table(header, body, "ll" + ("r" if repeated else "") + "r" * len(metrics))


def per_method_table(rows: Sequence[Mapping], metrics: Sequence[str] = METHOD_TABLE_METRICS) -> str:
    """Metric × method, each cell mean ± sd over the runs with a finite value (NaN skipped).

    ``completed`` is shown as k/n (runs that crossed start and finish).
    """
    methods = method_order(r["method"] for r in rows)
    by = {m: [r for r in rows if str(r["method"]) == m] for m in methods}
    header = ["Metric"] + [f"{m} (n = {len(by[m])})" for m in methods]
    body = []
    for met in metrics:
        cells = [METRIC_LABELS.get(met, met)]
        for m in methods:
            vals = [_num(r.get(met)) for r in by[m]]
            if met == "completed":
                cells.append(f"{int(sum(v == 1 for v in vals))}/{len(vals)}")
                continue
            mu, sd, k = _mean_sd(vals)
            if k == 0:
                cells.append("–")
                continue
            c = fmt_pm(mu, sd)
            if k < len(vals):
                c += f" ({k} of {len(vals)})"
            cells.append(c)
        body.append(cells)
    return _table(header, body)


def significance_table(tests: Mapping[str, Mapping]) -> str:
    """Metric | n | a better / equal / worse | Wilcoxon p | t-test p | significant | notes."""
    if not tests:
        return "_no paired tests_"
    first = next(iter(tests.values()))
    a, b = first.get("a", "proposed"), first.get("b", "conventional")
    alpha = first.get("alpha", 0.05)
    header = [
        "Metric",
        "n",
        f"{a} better / equal / worse",
        f"mean {a}",
        f"mean {b}",
        f"mean {a} − {b} [95 % bootstrap CI]",
        "dz",
        "rank-biserial r",
        "Wilcoxon p",
        "t-test p",
        f"significant (p < {alpha:g})",
        "notes",
    ]
    body = []
    for met, r in tests.items():
        body.append(
            [
                METRIC_LABELS.get(met, met),
                str(r["n"]),
                f"{r['a_better']} / {r['a_eq_b']} / {r['a_worse']}",
                fmt_pm(r["mean_a"], r["sd_a"]),
                fmt_pm(r["mean_b"], r["sd_b"]),
                f"{fmt(r['mean_diff'])} [{fmt(r.get('ci_low', math.nan))}, {fmt(r.get('ci_high', math.nan))}]",
                fmt(r.get("dz", math.nan)),
                fmt(r.get("rank_biserial", math.nan)),
                fmt_p(r["wilcoxon_p"]),
                fmt_p(r["ttest_p"]),
                "yes" if r["significant"] else "no",
                "; ".join(r.get("notes", []))
                + (
                    f"{'; ' if r.get('notes') else ''}dropped (NaN): {', '.join(r['dropped'])}"
                    if r.get("dropped")
                    else ""
                ),
            ]
        )
    return _table(header, body, "lrrrrrrrrrll")


def summary_markdown(
    rows: Sequence[Mapping], tests: Mapping[str, Mapping] | None = None, *, title: str = "Experiment summary"
) -> str:
    """Markdown: per-subject table, per-method mean ± sd table, significance table.

    ``tests=None`` computes :func:`~daemon.report.stats.paired_tests` (proposed vs conventional)
    over :data:`DEFAULT_TEST_METRICS`.
    """
    rows = list(rows)
    if tests is None:
        tests = paired_tests(rows, DEFAULT_TEST_METRICS)
    first = next(iter(tests.values()), {}) if tests else {}
    a, b = first.get("a", "proposed"), first.get("b", "conventional")
    subjects = sorted({str(r["subject"]) for r in rows})
    methods = method_order(r["method"] for r in rows)
    parts = [
        f"# {title}",
        "",
        f"{len(rows)} runs, subjects {', '.join(subjects) or '–'}, methods {', '.join(methods) or '–'}.",
        "Reversals: hysteresis count of v < −ε with re-arming at v > +ε; collisions: contact onsets; "
        "time: first start-line crossing → first finish-line crossing after it ('–' = not finished).",
        "",
        "## Per subject",
        "",
        per_subject_table(rows) if rows else "_no runs_",
        "",
        "## Per method (mean ± sd over runs)",
        "",
        per_method_table(rows) if rows else "_no runs_",
        "",
        f"## Paired tests: {a} vs {b} (per subject)",
        "",
        "Better = lower, except for completed, min clearance and min TTC. Wilcoxon signed-rank "
        "(scipy defaults, zero differences dropped) is the primary test; paired t-test alongside.",
        "",
        significance_table(tests),
        "",
    ]
    return "\n".join(parts)
