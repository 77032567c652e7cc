"""CSV and Markdown summary tables."""

import csv
import math
import re

from daemon.report.metrics import METRIC_KEYS
from daemon.report.stats import paired_tests
from daemon.report.tables import metrics_csv, summary_markdown

SUBJ = "ABCDEFGHIJ"


def make_rows():
    rows = []
    for k, s in enumerate(SUBJ):
        for j, m in enumerate(("proposed", "conventional", "none")):
            done = not (m == "none" and k == 3)
            rows.append(
                {
                    "subject": s,
                    "method": m,
                    "world": "course",
                    "T_th": 10.0,
                    "seed": k,
                    "latency_ms": None,
                    "completed": done,
                    "time_s": 60.0 + 5 * j + k if done else math.nan,
                    "reversals_cmd": (k % 3) + j,
                    "reversals_res": 0,
                    "collisions": j * (k % 2),
                    "contact_s": 0.1 * j,
                    "min_clearance_m": 0.2,
                    "case1_s": 3.0,
                    "case2_s": 1.0,
                    "mean_abs_f_v": 0.5,
                    "peak_abs_f_v": 2.0 + j,
                    "mean_abs_f_omega": 0.3,
                    "peak_abs_f_omega": 1.0 + 0.1 * k,
                    "effort_Ns": 100.0 + k,
                    "path_m": 20.0,
                }
            )
    return rows


def test_csv(tmp_path):
    rows = make_rows()
    p = metrics_csv(rows, tmp_path / "sub" / "metrics.csv")
    with open(p, newline="") as fh:
        got = list(csv.DictReader(fh))
    assert len(got) == len(rows)
    header = list(got[0])
    assert header[:6] == ["subject", "method", "world", "T_th", "seed", "latency_ms"]
    assert header.index("completed") < header.index("time_s")
    assert got[0]["subject"] == "A" and got[0]["completed"] == "true" and got[0]["latency_ms"] == ""
    bad = [g for g in got if g["subject"] == "D" and g["method"] == "none"][0]
    assert bad["time_s"] == "nan" and bad["completed"] == "false"
    assert float(got[1]["time_s"]) == rows[1]["time_s"]


def test_markdown_has_every_subject_method_and_tests():
    rows = make_rows()
    tests = paired_tests(rows, ["reversals_cmd", "time_s", "collisions"])
    md = summary_markdown(rows, tests)
    for s in SUBJ:
        assert f"| {s} | proposed |" in md and f"| {s} | conventional |" in md and f"| {s} | none |" in md
    for head in ("## Per subject", "## Per method", "## Paired tests: proposed vs conventional"):
        assert head in md
    assert "proposed (n = 10)" in md and "conventional (n = 10)" in md and "none (n = 10)" in md
    assert "9/10" in md and "10/10" in md  # completed k/n
    assert "(9 of 10)" in md  # time mean over finished runs only
    sig = md.split("## Paired tests")[1]
    assert "time start→finish [s]" in sig and "| 10 | 10 / 0 / 0 |" in sig and "| yes |" in sig
    # every table row has the same number of cells as its header
    for block in md.split("\n\n"):
        lines = [ln for ln in block.splitlines() if ln.startswith("|")]
        if lines:
            assert len({len(re.findall(r"(?<!\\)\|", ln)) for ln in lines}) == 1, block


def test_markdown_defaults_and_repeats():
    rows = make_rows()[:6] + [dict(make_rows()[0], seed=99)]
    md = summary_markdown(rows)  # tests computed
    assert "| Seed |" in md.replace("Subject | Method | Seed", "| Seed |")
    assert "reversals of v_cmd" in md
    assert set(METRIC_KEYS) >= {"time_s", "reversals_cmd"}
    assert "_no runs_" in summary_markdown([], {})
