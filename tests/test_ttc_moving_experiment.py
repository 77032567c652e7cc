"""The moving-obstacle experiment (daemon/moving_experiment.py): arms are methods plus overrides,
runs are labelled with their arm, the summary pairs them, bad arguments are one clear error."""

from __future__ import annotations

import csv
from types import SimpleNamespace

import pytest

from daemon.cli import main
from daemon.moving_experiment import ARMS, PAIRS, contact_kinds, run_arms, summarise
from daemon.report.metrics import run_metrics
from robot_sim.world import load_world


def test_a_contact_is_a_movers_when_one_is_at_the_robot():
    world = load_world("crossing")
    m = world.movers[0]
    x, y = m.position(3.0)
    trace = SimpleNamespace(
        events=[
            {"t": 3.0, "kind": "collision", "x": x + 0.3, "y": y},
            {"t": 3.0, "kind": "collision", "x": x + 3.0, "y": y},
        ]
    )
    assert contact_kinds(trace, world, 0.29) == (1, 1)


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
    [
        (["--arms", "proposed,fast"], "--arms"),
        (["--subjects", "Z-A"], "subjects"),
        (["--world", "nowhere"], "nowhere"),
        (["--workers", "0"], "--workers"),
        (["--executor", "pool", "--address", "tcp://h:8786"], "--address"),
    ],
)
def test_bad_arguments_are_one_line(tmp_path, capsys, args, word):
    assert main(["moving-experiment", *args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert word in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_the_command_writes_its_tables(tmp_path):
    args = ["--arms", "none,proposed-moving", "--subjects", "A", "--executor", "serial", "--time-limit", "4"]
    assert main(["moving-experiment", *args, "--out", str(tmp_path)]) == 0
    with open(tmp_path / "metrics.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [row["method"] for row in rows] == ["none", "proposed-moving"]
    for row in rows:  # every contact onset is either a mover's or the static world's
        assert int(row["mover_collisions"]) + int(row["static_collisions"]) == int(row["collisions"])
    assert "Paired tests: proposed-moving vs none" in (tmp_path / "summary.md").read_text()
