"""The conventional assist (eq. 11-13) with obstacles as clusters of scan points."""

import math

import numpy as np
import pytest

from daemon.assist import ConventionalAssist, ConventionalParams, NoAssist
from daemon.assist.conventional import cluster_starts, predicted_pose
import scenes

DT = 0.025
K_P = ConventionalParams().K_p


def beam_scan(obstacle_fn, resolution_deg, fov_deg=270.0):
    """Points of a simulated LRF at the robot centre: beam angles every resolution_deg."""
    angles = np.deg2rad(np.arange(-fov_deg / 2, fov_deg / 2 + 1e-9, resolution_deg))
    ranges = obstacle_fn(angles)
    keep = np.isfinite(ranges)
    return np.column_stack([ranges[keep] * np.cos(angles[keep]), ranges[keep] * np.sin(angles[keep])])


def wall_at(distance):
    """Ranges to a wall x = distance, 4 m wide (|y| <= 2)."""

    def fn(angles):
        with np.errstate(divide="ignore"):
            r = distance / np.cos(angles)
        y = r * np.sin(angles)
        return np.where((np.cos(angles) > 0) & (np.abs(y) <= 2.0), r, np.inf)

    return fn


@pytest.mark.parametrize("d", [0.75, 0.9, 1.1, 1.3, 1.39])
def test_force_is_eq_11_for_a_wall_ahead(d):
    # predicted position 0.7 m ahead; wall at d: ds = d - 0.7; f = K_p L_p (D_p - ds)
    out = ConventionalAssist().step(scenes.scene(scenes.segment(d, -2, d, 2, spacing=0.005)), 0.4, 0.0, DT)
    assert out.f_v == pytest.approx(-K_P * 0.7 * (0.7 - (d - 0.7)), abs=1e-9)
    assert out.f_omega == 0.0 and out.case == 2


def test_force_grows_with_penetration_depth():
    forces = [
        ConventionalAssist().step(scenes.scene(scenes.segment(d, -2, d, 2)), 0.4, 0.0, DT).f_v
        for d in np.linspace(1.45, 0.75, 15)
    ]
    assert forces[0] == 0.0  # out of D_p: no force
    assert all(b < a for a, b in zip(forces[1:], forces[2:]))  # more negative as it nears


@pytest.mark.parametrize("d", [0.8, 1.0, 1.2])
def test_force_does_not_depend_on_lrf_resolution(d):
    coarse = ConventionalAssist().step(beam_scan(wall_at(d), 0.5), 0.4, 0.1, DT).f_v
    fine = ConventionalAssist().step(beam_scan(wall_at(d), 0.25), 0.4, 0.1, DT).f_v
    assert coarse < 0.0
    assert fine == pytest.approx(coarse, rel=0.01)


def test_two_separate_obstacles_add_up():
    one = scenes.scene(scenes.segment(1.0, 0.3, 1.0, 0.5))
    two = scenes.scene(scenes.segment(1.0, 0.3, 1.0, 0.5), scenes.segment(1.0, -0.5, 1.0, -0.3))
    f1 = ConventionalAssist().step(one, 0.4, 0.0, DT).f_v
    f2 = ConventionalAssist().step(two, 0.4, 0.0, DT).f_v
    assert f1 < 0 and f2 == pytest.approx(2 * f1)


def test_clusters_split_at_range_jumps():
    pts = scenes.scene(scenes.segment(1, 0, 1, 1, spacing=0.05), scenes.segment(3, 1, 3, 2, spacing=0.05))
    assert list(cluster_starts(pts, 0.15)) == [0, 21]


@pytest.mark.parametrize("v", [0.0, -0.2])
def test_no_force_unless_moving_forward(v):
    out = ConventionalAssist().step(scenes.scene(scenes.segment(0.8, -1, 0.8, 1)), v, 0.0, DT)
    assert out.f_v == 0.0 and out.case == 0


def test_obstacle_beside_and_behind_the_robot_does_not_push():
    # left arc of radius 1 m: predicted position (sin 0.7, 1 - cos 0.7) = (0.644, 0.235); the
    # point (-0.03, 0.3) is within D_p of it (0.677 m) but 95 deg off the robot's direction of
    # travel (> alpha = 90 deg); mirrored to the front, (0.03, 0.3), it pushes
    behind, ahead = np.array([[-0.03, 0.3]]), np.array([[0.03, 0.3]])
    assert ConventionalAssist().step(behind, 0.4, 0.4, DT).f_v == 0.0
    ds = math.hypot(0.03 - math.sin(0.7), 0.3 - (1 - math.cos(0.7)))
    assert ConventionalAssist().step(ahead, 0.4, 0.4, DT).f_v == pytest.approx(-K_P * 0.7 * (0.7 - ds))


def test_a_wall_the_predicted_position_has_passed_still_pushes():
    # wall 0.5 m ahead of the centre, predicted position 0.7 m ahead: ds = 0.2 m beyond it
    out = ConventionalAssist().step(scenes.scene(scenes.segment(0.5, -1, 0.5, 1)), 0.4, 0.0, DT)
    assert out.f_v == pytest.approx(-K_P * 0.7 * (0.7 - 0.2))


def test_prediction_follows_the_commanded_arc():
    x, y, heading = predicted_pose(0.4, 0.4, 0.7)  # radius 1 m, left
    assert (x, y, heading) == pytest.approx((math.sin(0.7), 1 - math.cos(0.7), 0.7))
    # an obstacle 0.1 m beyond the predicted point of a left arc: ds = 0.1; commanding the right
    # arc instead, the predicted point is (x, -y) and ds is the distance to that
    pt = np.array([[x + 0.1 * math.cos(0.7), y + 0.1 * math.sin(0.7)]])
    assert ConventionalAssist().step(pt, 0.4, 0.4, DT).f_v == pytest.approx(-K_P * 0.7 * 0.6)
    ds_right = math.hypot(pt[0, 0] - x, pt[0, 1] + y)
    assert ds_right > 0.5
    assert ConventionalAssist().step(pt, 0.4, -0.4, DT).f_v == pytest.approx(-K_P * 0.7 * (0.7 - ds_right))


def test_force_saturates_at_device_limit():
    many = scenes.scene(*[scenes.segment(0.8 + 0.3 * k, -2, 0.8 + 0.3 * k, 2) for k in range(3)])
    assert ConventionalAssist(f_max=1.0).step(many, 0.4, 0.0, DT).f_v == -1.0


def test_no_assist_reports_ttc_and_no_force():
    out = NoAssist().step(scenes.scene(scenes.segment(2.0, -1, 2.0, 1)), 0.5, 0.0, DT)
    assert (out.f_v, out.f_omega, out.case) == (0.0, 0.0, 0) and out.ttc == pytest.approx(4.0)


@pytest.mark.parametrize("bearing, pushes", [(1.2, True), (1.5, True), (1.65, False), (2.5, False)])
def test_detection_angle_alpha_around_the_robots_direction(bearing, pushes):
    # L_p = 0.3: predicted position (0.3, 0); a point 0.3 m from the robot at bearing b is
    # ds = 0.6 sin(b / 2) < D_p from it and pushes iff |b| <= alpha = pi/2 (eq. 11)
    for side in (1, -1):
        pt = np.array([[0.3 * math.cos(bearing), side * 0.3 * math.sin(bearing)]])
        f_v = ConventionalAssist(L_p=0.3).step(pt, 0.4, 0.0, DT).f_v
        ds = 0.6 * math.sin(bearing / 2)
        assert f_v == (pytest.approx(-K_P * 0.3 * (0.7 - ds)) if pushes else 0.0)


def test_each_obstacle_counts_once_at_its_closest_point():
    # one cluster (a 0.5 m wall segment, points 1 cm apart) whose closest point to the predicted
    # position (0.7, 0) is (1.0, 0.1): ds = hypot(0.3, 0.1), one force, not one per point
    pts = scenes.segment(1.0, 0.1, 1.0, 0.6)
    out = ConventionalAssist().step(pts, 0.4, 0.0, DT)
    assert out.f_v == pytest.approx(-K_P * 0.7 * (0.7 - math.hypot(0.3, 0.1)))


def test_angular_force_is_always_zero():
    rng = np.random.default_rng(4)
    law = ConventionalAssist()
    for _ in range(100):
        out = law.step(
            rng.uniform(-2, 2, size=(rng.integers(0, 100), 2)), rng.uniform(0, 0.45), rng.uniform(-1.5, 1.5), DT
        )
        assert out.f_omega == 0.0 and out.f_v <= 0.0  # eq. 13; eq. 12 opposes forward motion
