"""Replay of the real CARMEN laser logs (Intel Research Lab, UT Austin ACES)."""

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from daemon import config, replay
from daemon.assist import arcs_time_to_collision, ttc_numba
from daemon.assist.proposed import candidate_curvatures
from daemon.laws import make_assist

DATA = Path(__file__).resolve().parents[1] / "data" / "carmen"  # shipped with the repository
LOGS = ["intel-corrected.log.gz", "aces-corrected.log.gz"]
CFG = config.load()


@pytest.fixture(scope="module", params=LOGS)
def scans(request):
    return replay.read_carmen(DATA / request.param)


def test_logs_parse_with_the_documented_shape(scans):
    assert len(scans) in (910, 440)
    assert all(s.ranges.shape == (180,) and s.angles[0] == pytest.approx(-math.pi / 2) for s in scans)


def test_max_range_readings_create_no_obstacle(scans):
    max_range = replay.log_max_range(scans)
    n_max = sum(int((s.ranges >= max_range).sum()) for s in scans)
    assert n_max > 0  # the logs do contain "nothing hit" readings
    for s in scans:
        pts = replay.scan_points(s, max_range)
        assert np.all(np.hypot(pts[:, 0], pts[:, 1]) < 0.999 * max_range)
        assert pts.shape[0] == int(((s.ranges > 0) & (s.ranges < 0.999 * max_range)).sum())


def test_a_scan_of_only_max_range_readings_gives_no_force(scans):
    empty = replay.LogScan(0.0, (0, 0, 0), scans[0].angles, np.full(180, replay.log_max_range(scans)))
    pts = replay.scan_points(empty, replay.log_max_range(scans))
    out = make_assist(CFG, "proposed").step(pts, 0.45, 0.0, 0.025)
    assert pts.shape == (0, 2) and out.case == 0 and out.f_v == out.f_omega == 0.0


def test_compiled_ttc_equals_the_readable_one_on_every_scan(scans):
    import numba  # noqa: F401  (a test dependency: without it this test errors, it does not skip)

    max_range = replay.log_max_range(scans)
    vel = replay.pose_velocities(scans)
    p = CFG.proposed
    curv = candidate_curvatures(p.N, p.R_th)
    # tests every scan: the current motion and the N candidate arcs
    for s, (v, omega) in zip(scans, vel):
        v = max(v, 0.05)  # the logs contain stops; force a forward motion so every scan is checked
        pts = replay.scan_points(s, max_range)
        omegas = np.concatenate(([omega], v * curv))
        kw = dict(half_width=CFG.robot.D, omega_th=p.Omega_th, length=CFG.robot.length)
        got = ttc_numba.arcs_time_to_collision(pts, v, omegas, **kw)
        np.testing.assert_allclose(got, arcs_time_to_collision(pts, v, omegas, **kw), rtol=1e-12, atol=0.0)


def test_replay_runs_and_forces_stay_within_the_device_limit(scans, tmp_path):
    rows = replay.replay(scans, lambda m: make_assist(CFG, m))
    f_max = CFG.device.f_max
    for m in replay.REPLAY_METHODS:
        assert max(abs(r[f"{m}_f_v"]) for r in rows) <= f_max
        assert max(abs(r[f"{m}_f_omega"]) for r in rows) <= f_max
    summary = replay.summarise(rows)
    for m, s in summary["methods"].items():
        assert sum(s["time_share_case"].values()) == pytest.approx(1.0)
        assert sum(s["scans_case"].values()) == len(scans)
    # the real corridors do trigger the assist, and the conventional method never turns
    assert summary["methods"]["proposed"]["scans_case"]["1"] > 0
    assert summary["methods"]["conventional"]["peak_abs_f_omega"] == 0.0
    out = tmp_path / "timeline.csv"
    replay.write_csv(rows, out)
    with open(out) as fh:
        read = list(csv.DictReader(fh))
    assert len(read) == len(scans) and "proposed_case" in read[0]


def test_velocities_from_consecutive_poses():
    a = replay.LogScan(0.0, (0.0, 0.0, 0.0), np.zeros(1), np.ones(1))
    b = replay.LogScan(2.0, (1.0, 0.0, 0.2), np.zeros(1), np.ones(1))
    vel = replay.pose_velocities([a, b])
    assert vel[1] == pytest.approx([math.cos(0.1) / 2.0, 0.1])
    assert list(vel[0]) == list(vel[1])


def test_malformed_log_names_the_line(tmp_path):
    path = tmp_path / "bad.log"
    path.write_text("# comment\nFLASER 3 1.0 2.0\n")
    with pytest.raises(replay.LogError, match="bad.log:2"):
        replay.read_carmen(path)
