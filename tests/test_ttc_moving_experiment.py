"""The moving-obstacle experiment (daemon/moving_experiment.py): arms are methods plus overrides,
runs are labelled with their arm, the summary pairs them, bad arguments are one clear error."""

from __future__ import annotations

import csv

import pytest

from daemon.cli import main
from daemon.moving_experiment import ARMS, PAIRS, run_arms, summarise
from daemon.report.metrics import run_metrics


def test_two_arms_on_the_crossing_course():
    traces = run_arms(["proposed-static", "proposed-moving"], ["A"], workers=1, time_limit_s=6.0)
    assert [t.method for t in traces] == ["proposed-static", "proposed-moving"]
    assert {t.meta["world"] for t in traces} == {"crossing"}
    rows = [run_metrics(t) for t in traces]
    md, tests = summarise(rows)
    assert "proposed-moving vs proposed-static" in tests
    assert "proposed-moving" in md and "proposed-static" in md


def test_the_arms_differ_only_in_the_switch():
    assert ARMS["proposed-static"][0] == ARMS["proposed-moving"][0] == "proposed"
    assert ARMS["proposed-static"][1] == ("proposed.moving_obstacles=false",)
    assert ARMS["proposed-moving"][1] == ("proposed.moving_obstacles=true",)
    assert all(a in ARMS and b in ARMS for a, b in PAIRS)


@pytest.mark.parametrize(
    "args, word",
    [(["--arms", "proposed,fast"], "--arms"), (["--subjects", "Z-A"], "subjects"), (["--world", "nowhere"], "nowhere")],
)
def test_bad_arguments_are_one_line(tmp_path, capsys, args, word):
    assert main(["moving-experiment", *args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert word in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_the_command_writes_its_tables(tmp_path):
    args = ["--arms", "none,proposed-moving", "--subjects", "A", "--workers", "1", "--time-limit", "4"]
    assert main(["moving-experiment", *args, "--out", str(tmp_path)]) == 0
    with open(tmp_path / "metrics.csv") as fh:
        assert [row["method"] for row in csv.DictReader(fh)] == ["none", "proposed-moving"]
    assert "Paired tests: proposed-moving vs none" in (tmp_path / "summary.md").read_text()
