"""The bench section "moving obstacles" (daemon/bench/moving.py) runs and reports every figure;
no time is asserted (benchmarks are not tests)."""

from __future__ import annotations

import math

from daemon.bench import moving
from daemon.bench.run import PARTS


def test_the_section_reports_every_crowd():
    section = moving.run(quick=True)
    names = [f.name for f in section.figures]
    for crowd in moving.CROWDS:
        for kind in ("CPU, median", "CPU, p99", "wall, median", "wall, p99"):
            assert f"{crowd} people: moving step {kind}" in names
    assert all(math.isfinite(f.value) and f.value >= 0 for f in section.figures)
    assert section.details[0]["movers_mean"] == 0.0  # nobody there: nothing predicted
    assert section.details[20]["movers_mean"] > section.details[5]["movers_mean"] > 0.0
    goal = [f for f in section.figures if f.goal]
    assert len(goal) == len(moving.CROWDS) and all(f.met in (True, False) for f in goal)
    assert "moving" in PARTS


def test_the_hall_is_seeded():
    a, b = moving.hall(5, seed=3), moving.hall(5, seed=3)
    assert [m.waypoints.tolist() for m in a.movers] == [m.waypoints.tolist() for m in b.movers]
    assert len(moving.hall(20).movers) == 20
