"""Virtual-time runs of simulated subjects, metrics, the experiment command."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from daemon import config
from daemon.experiment import RunSpec, simulate
from daemon.report.metrics import run_metrics
from daemon.virtual import VirtualSystem

ROOT = Path(__file__).resolve().parent.parent
DEADEND = str(ROOT / "tests" / "data" / "deadend.toml")


def same(a: dict, b: dict) -> bool:
    """Equal metrics (NaN equals NaN); the wall-clock time of the run is not a result."""
    return all(
        (a[k] == b[k]) or (isinstance(a[k], float) and math.isnan(a[k]) and math.isnan(b[k]))
        for k in a
        if k != "wall_s"
    )


def test_same_seed_gives_identical_metrics_and_another_seed_does_not():
    m1 = run_metrics(simulate(RunSpec("E", "proposed", seed=0, time_limit_s=12.0)))
    m2 = run_metrics(simulate(RunSpec("E", "proposed", seed=0, time_limit_s=12.0)))
    m3 = run_metrics(simulate(RunSpec("E", "proposed", seed=1, time_limit_s=12.0)))
    assert same(m1, m2)
    assert not same({k: v for k, v in m1.items() if k != "seed"}, {k: v for k, v in m3.items() if k != "seed"})


def dead_end_overrides(method: str = "proposed", yield_gain: float = 2.0) -> list[str]:
    """A subject holding 0.3 m/s into the dead-end corridor, yielding to the force (no LRF noise)."""
    return [
        f"robot.world={DEADEND}",
        "operator.intent=hold",
        "operator.hold_v=0.3",
        f"operator.yield_gain={yield_gain}",
        "operator.force_threshold=0.2",
        f"assist.method={method}",
        "lrf.noise_sigma=0.0",
    ]


def drive_at_the_dead_end(method: str, yield_gain: float, seconds: float = 25.0):
    cfg = config.load(None, dead_end_overrides(method, yield_gain))
    system = VirtualSystem(cfg, seed=0)
    rec = system.recorder(0.01)
    system.run(seconds)
    return system, rec.data()


def impact(system, data):
    """(time, speed) of the first contact."""
    i = int(np.flatnonzero(data["in_contact"] > 0.5)[0])
    return float(data["t"][i]), float(data["v"][i - 5])


def test_at_a_dead_end_the_proposed_assist_slows_a_yielding_hand_but_cannot_stop_a_held_intent():
    """A subject who holds 0.3 m/s toward a wall and never changes its mind: without assist it
    hits the wall at 0.3 m/s; the proposed assist's Case 2 force pushes the handle back through
    the hand's admittance (impact later and slower), more so when the subject goes with the
    force (yield_gain 2) — but the force is proportional to v and vanishes as the robot slows,
    so it cannot stop a hand whose intent stays "forward": that is what the assist cannot do."""
    none = impact(*drive_at_the_dead_end("none", 0.0))
    passive = impact(*drive_at_the_dead_end("proposed", 0.0))
    yielding_sys, data = drive_at_the_dead_end("proposed", 2.0)
    yielding = impact(yielding_sys, data)
    assert none[1] == pytest.approx(0.3, abs=0.01)
    assert none[0] < passive[0] < yielding[0]
    assert none[1] > passive[1] + 0.03 > yielding[1] + 0.06
    assert yielding_sys.robot.collisions == 1
    assert 2 in set(data["case"].astype(int))  # the dead end is Case 2: slow down


def test_metrics_of_a_hand_checkable_run():
    # no assist, hold 0.3 m/s straight down the corridor: start line x = 0.5, finish x = 3.5,
    # wall at 4.0 (bumper 0.225 ahead of the centre): one collision at x = 3.775
    system, data = drive_at_the_dead_end("none", 0.0, seconds=20.0)
    from daemon.experiment import events_from
    from daemon.report.trace import RunTrace

    cols = {
        **data,
        "collided": data["in_contact"] > 0.5,
        "clearance": np.full(data["t"].shape, np.nan),
        "case": data["case"].astype(int),
    }
    m = run_metrics(
        RunTrace.from_columns(
            {"subject": "X", "method": "none", "world": "deadend", "T_th": 10.0, "seed": 0}, cols, events_from(data)
        )
    )
    v = float(np.median(data["v"][(data["x"] > 1.0) & (data["x"] < 3.0)]))  # cruise speed
    assert m["completed"] and m["time_s"] == pytest.approx(3.0 / v, abs=0.03)
    assert m["collisions"] == 1 and m["contact_s"] > 0.0
    assert m["path_m"] == pytest.approx(3.775, abs=0.01)
    assert m["reversals_cmd"] == 0 and m["case1_s"] == 0.0 and m["peak_abs_f_v"] == 0.0


def test_the_experiment_command_writes_csv_table_and_figures(tmp_path):
    out = tmp_path / "exp"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "daemon",
            "experiment",
            "--subjects",
            "B,C",
            "--methods",
            "conventional,proposed",
            "--time-limit",
            "8",
            "--workers",
            "2",
            "--record",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    csv_text = (out / "metrics.csv").read_text()
    assert csv_text.count("\n") == 5 and "reversals_cmd" in csv_text
    summary = (out / "summary.md").read_text()
    assert "| B |" in summary and "Wilcoxon" in summary
    pngs = sorted(out.glob("fig*.png"))
    assert {p.name[:5] for p in pngs} == {"fig09", "fig10", "fig11", "fig12", "fig13"}
    import matplotlib.image as mpimg

    for p in pngs:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert np.var(mpimg.imread(p)) > 0.0, p.name
    assert len(list((out / "runs").glob("*.npz"))) == 4
    from mcap.reader import make_reader

    mcaps = sorted((out / "mcap").glob("*.mcap"))
    assert len(mcaps) == 4
    with open(mcaps[0], "rb") as fh:
        topics = {ch.topic for ch in make_reader(fh).get_summary().channels.values()}
    assert {"/scan", "/tf", "/assist/force", "/device/state"} <= topics


def test_bad_experiment_arguments_are_one_line():
    for args in (["--subjects", "a"], ["--methods", "magic"], ["--latency-sweep", "abc"]):
        proc = subprocess.run(
            [sys.executable, "-m", "daemon", "experiment", *args], capture_output=True, text=True, cwd=ROOT
        )
        assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr


def test_virtual_and_real_time_agree_on_the_dead_end(make_system):
    from system import wait_for

    overrides = dead_end_overrides()
    virtual, data = drive_at_the_dead_end("proposed", 2.0)
    virtual_cases = {int(c) for c in np.unique(data["case"])}
    sut = make_system(*overrides)
    sut.run_nodes()
    wait_for(lambda: sut.node("robot")["distance_m"] > 3.0, timeout_s=60, what="robot near the wall")
    wait_for(
        lambda: (r := sut.node("robot"))["v"] < 0.005 and r["distance_m"] > 3.0,
        timeout_s=60,
        what="robot stopped before the wall",
    )
    robot = sut.node("robot")
    assist = sut.node("assist")
    real_cases = {int(c) for c, t in assist["case_time_s"].items() if t > 0.0}
    assert robot["collisions"] == virtual.robot.collisions == 1
    assert robot["pose"][0] == pytest.approx(virtual.robot.state_xy.x, abs=0.1)
    assert real_cases == virtual_cases and 2 in real_cases, (real_cases, virtual_cases)


def test_latency_compensation_at_400_ms_makes_the_dead_end_contact_later_and_slower():
    """One-way 400 ms on the scan and the force links, a yielding hand at the dead end: with
    compensation the proposed assist's contact comes later and slower than without."""
    results = {}
    for comp in (False, True):
        cfg = config.load(
            None,
            [
                *dead_end_overrides(),
                "latency.robot/scan.delay_ms=400",
                "latency.assist/force.delay_ms=400",
                f"assist.latency_compensation={'true' if comp else 'false'}",
                "assist.force_delay_ms=400",
            ],
        )
        system = VirtualSystem(cfg, seed=0)
        rec = system.recorder(0.01)
        system.run(30.0)
        results[comp] = impact(system, rec.data())
    assert results[True][0] > results[False][0] and results[True][1] < results[False][1]


CORNER = """
name = "corner"
description = "an L-shaped 1.2 m corridor, east then south, a pillar just past the corner on the outer side"
start_pose = [0.6, 3.0, 0.0]
start_line = [[1.0, 2.4], [1.0, 3.6]]
finish_line = [[3.0, 0.0], [4.2, 0.0]]
centreline = [[0.6, 3.0], [3.6, 3.0], [3.6, -0.5]]
[[polylines]]
points = [[0.0, 3.6], [4.2, 3.6], [4.2, -1.0]]
[[polylines]]
points = [[0.0, 2.4], [3.0, 2.4], [3.0, -1.0]]
[[segments]]
a = [0.0, 2.4]
b = [0.0, 3.6]
[[circles]]
center = [3.95, 2.0]
radius = 0.2
"""


def corner_collisions(tmp_path, subject: str) -> dict:
    """Collisions of one population subject in the corner scene within 30 s, per method."""
    from device_sim.subjects import subject_overrides
    from robot_sim.course import load_course

    world = tmp_path / "corner.toml"
    world.write_text(CORNER)
    load_course(world)
    out = {}
    for method in ("none", "proposed"):
        cfg = config.load(None, [*subject_overrides(subject), f"robot.world={world}", f"assist.method={method}"])
        system = VirtualSystem(cfg, seed=0)
        system.run(30.0, stop=lambda s: s.robot.collisions > 0)
        out[method] = system.robot.collisions
    return out


def test_a_camera_subject_collides_at_a_corner_without_assist_and_not_with_the_proposed_one(tmp_path):
    """Scripted scene: subject C of the population drives a 1.2 m corridor toward a right-angle
    corner.  Without assist it cuts the inner corner within 30 s; with the proposed assist (the
    LRF sees the corner the camera no longer shows) it does not touch anything in those 30 s.
    One subject and one scene, a regression of the current models, not a population result
    (the README has those)."""
    assert corner_collisions(tmp_path, "C") == {"none": 1, "proposed": 0}


def test_a_camera_subject_the_proposed_assist_cannot_keep_off_the_inner_corner(tmp_path):
    """The same scene, subject A: the proposed assist slows it (Case 1/2 from ~7 s) to a creep of
    0.04-0.1 m/s, but the subject keeps turning right into the inner corner, which is beside the
    robot; the angular force against the turn (< 1 N) comes late and the held turn intent wins,
    so the robot's side touches the corner at ~0.1 m/s with or without the assist."""
    assert corner_collisions(tmp_path, "A") == {"none": 1, "proposed": 1}
