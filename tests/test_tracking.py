"""The scan tracker (daemon/assist/tracking.py): segmentation, ego-motion, the Kalman filter,
the birth/confirmation/deletion rules, and accuracy against the simulator's ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from daemon.assist.tracking import Tracker, TrackerParams, ego_transform, segment
from daemon.params import ParamError, check
from daemon.tracking_eval import Drive, corridor_drive, evaluate, person, turning_drive
from robot_sim import lrf as lrf_mod
from robot_sim.kinematics import integrate_arc
from robot_sim.movers import to_robot_frame
from robot_sim.params import LrfParams
from robot_sim.world import World

EXACT = LrfParams(compiled=False, noise_sigma=0.0)


def scan_points(world: World, pose, lrf: LrfParams = EXACT) -> np.ndarray:
    scan = lrf_mod.cast(world, pose, lrf, None)
    return lrf_mod.scan_to_points(scan.angles, scan.ranges, lrf.mount_x, lrf.mount_y, lrf.mount_yaw)


def blob(centre, n: int = 7, radius: float = 0.15) -> np.ndarray:
    """Points on the near half of a circle around ``centre`` (robot at the origin), in beam order."""
    c = np.asarray(centre, dtype=float)
    facing = math.atan2(-c[1], -c[0])
    a = facing + np.linspace(-1.2, 1.2, n)
    pts = c + radius * np.column_stack([np.cos(a), np.sin(a)])
    return pts[np.argsort(np.arctan2(pts[:, 1], pts[:, 0]))]


def test_segment_keeps_a_person_and_drops_a_wall():
    walls = [(3.0, -4.0, 3.0, 4.0)]
    world = World.from_arrays(walls, circles=[(1.5, 0.4, 0.15)])
    clusters = segment(scan_points(world, (0.0, 0.0, 0.0)), TrackerParams())
    assert clusters.centres.shape == (1, 2)  # the wall (8 m chord) is static structure
    assert np.linalg.norm(clusters.centres[0] - (1.5, 0.4)) < 0.03  # mean + (pi/4) rho recovers the centre
    assert 0.12 <= clusters.radii[0] <= 0.17


def test_segment_limits_points_and_range():
    p = TrackerParams(min_points=3, max_range=2.0)
    two = np.array([[1.0, 0.0], [1.0, 0.01]])
    far = blob((3.0, 0.0))
    clusters = segment(np.vstack([two, far]), p)
    assert clusters.centres.shape[0] == 0


def test_ego_transform_keeps_a_world_point_where_it_is():
    pose0 = np.array([1.0, 2.0, 0.3])
    v, omega, dt = 0.4, 0.5, 0.2
    pose1 = integrate_arc(*pose0, v, omega, dt)
    world_point = np.array([[3.0, 2.5, 0.7, -0.2]])  # x, y, vx, vy
    before, after = to_robot_frame(world_point, pose0)[0], to_robot_frame(world_point, pose1)[0]
    rot, shift = ego_transform(v, omega, dt)
    assert np.allclose(rot @ (before[:2] - shift), after[:2], atol=1e-12)
    assert np.allclose(rot @ before[2:], after[2:], atol=1e-12)


def drive_blobs(tracker: Tracker, centres_at, v: float, omega: float, dt: float, steps: int):
    """Feed ``steps`` scans of blobs whose world positions are ``centres_at(t)`` (a robot starting
    at the origin of the world); return the tracks of the last step and the last truth."""
    pose = (0.0, 0.0, 0.0)
    for k in range(steps):
        t = k * dt
        if k:
            pose = integrate_arc(*pose, v, omega, dt)
        truth = to_robot_frame(centres_at(t), pose)
        pts = np.vstack([blob(row[:2]) for row in truth]) if len(truth) else np.zeros((0, 2))
        tracks, _ = tracker.step(pts, v, omega, dt if k else 0.0)
    return tracks, truth


def test_constant_velocity_is_estimated_over_the_ground_while_the_robot_turns():
    u = np.array([0.5, -0.3])
    tracks, truth = drive_blobs(
        Tracker(), lambda t: np.array([[3.0 + u[0] * t, 1.0 + u[1] * t, *u]]), v=0.3, omega=0.25, dt=0.025, steps=80
    )
    assert tracks.state.shape[0] == 1 and tracks.confirmed[0] and tracks.mover[0]
    assert np.linalg.norm(tracks.state[0, :2] - truth[0, :2]) < 0.02
    assert np.linalg.norm(tracks.state[0, 2:] - truth[0, 2:]) < 0.05  # world velocity in the robot frame


def test_a_standing_obstacle_is_tracked_but_is_no_mover():
    tracks, _ = drive_blobs(Tracker(), lambda t: np.array([[3.0, 1.0, 0.0, 0.0]]), v=0.3, omega=0.1, dt=0.025, steps=80)
    assert tracks.confirmed[0] and not tracks.mover[0]
    assert np.hypot(*tracks.state[0, 2:]) < 0.05


def test_confirmation_after_three_hits_in_five_scans():
    tracker = Tracker(TrackerParams(confirm_hits=3, confirm_window=5))
    seen = blob((2.0, 0.0))
    confirmed = []
    for pts in (seen, seen, np.zeros((0, 2)), seen):
        tracks, _ = tracker.step(pts, 0.0, 0.0, 0.025)
        confirmed.append(bool(tracks.confirmed.any()))
    assert confirmed == [False, False, False, True]


def test_a_tentative_track_is_deleted_when_not_confirmed_in_its_window():
    tracker = Tracker(TrackerParams(confirm_hits=3, confirm_window=5, delete_after=10.0))
    counts = []
    for pts in [blob((2.0, 0.0))] + [np.zeros((0, 2))] * 5:
        tracks, _ = tracker.step(pts, 0.0, 0.0, 0.025)
        counts.append(tracks.state.shape[0])
    assert counts == [1, 1, 1, 1, 0, 0]


def test_a_confirmed_track_is_deleted_after_delete_after_unseen():
    tracker = Tracker(TrackerParams(delete_after=0.5))
    for _ in range(5):
        tracker.step(blob((2.0, 0.0)), 0.0, 0.0, 0.025)
    alive = []
    for _ in range(24):  # 0.6 s unseen at 25 ms
        tracks, _ = tracker.step(np.zeros((0, 2)), 0.0, 0.0, 0.025)
        alive.append(tracks.state.shape[0])
    assert alive[18] == 1  # 0.475 s unseen: kept
    assert alive[20] == 0  # 0.525 s: deleted


def test_a_coasting_mover_is_no_longer_predicted():
    tracker = Tracker(TrackerParams(mover_unseen=0.09, delete_after=0.5))
    tracks, _ = drive_blobs(tracker, lambda t: np.array([[2.0, -1.0 + 0.8 * t, 0.0, 0.8]]), 0.0, 0.0, 0.025, 40)
    assert tracks.mover[0]
    flags = [bool(tracker.step(np.zeros((0, 2)), 0.0, 0.0, 0.025)[0].mover[0]) for _ in range(6)]
    assert flags == [True, True, True, False, False, False]  # unseen 0.075 s: still a mover; 0.1 s: not


def test_a_gap_in_the_scans_deletes_every_track():
    tracker = Tracker(TrackerParams(max_dt=0.5))
    for _ in range(5):
        tracker.step(blob((2.0, 0.0)), 0.0, 0.0, 0.025)
    tracks, _ = tracker.step(blob((2.0, 0.0)), 0.0, 0.0, 0.6)
    assert tracks.state.shape[0] == 1 and not tracks.confirmed[0]  # a new track, born again


def test_the_gate_refuses_a_jump():
    tracker = Tracker()
    for _ in range(5):
        tracks, _ = tracker.step(blob((2.0, 0.0)), 0.0, 0.0, 0.025)
    first = tracks.ident[0]
    tracks, _ = tracker.step(blob((2.0, 2.0)), 0.0, 0.0, 0.025)
    assert sorted(tracks.cluster.tolist()) == [-1, 0]
    assert tracks.cluster[tracks.ident == first][0] == -1  # the old track coasts, the blob is a new one


def test_two_people_passing_side_by_side_keep_their_identities():
    def centres(t):
        return np.array([[2.0 + 0.6 * t, -0.5, 0.6, 0.0], [4.0 - 0.6 * t, 0.5, -0.6, 0.0]])

    tracker = Tracker()
    tracks, _ = drive_blobs(tracker, centres, v=0.0, omega=0.0, dt=0.025, steps=10)
    ids = {round(y): i for i, y in zip(tracks.ident, tracks.state[:, 1])}
    tracks, _ = drive_blobs(tracker, lambda t: centres(t + 0.25), v=0.0, omega=0.0, dt=0.025, steps=120)
    assert {round(y): i for i, y in zip(tracks.ident, tracks.state[:, 1])} == ids
    assert np.allclose(tracks.state[np.argsort(tracks.state[:, 1]), 2], [0.6, -0.6], atol=0.05)


def test_max_tracks_bounds_the_births():
    pts = np.vstack([blob((2.0, y)) for y in np.linspace(-3.0, 3.0, 9)])
    tracks, _ = Tracker(TrackerParams(max_tracks=4)).step(pts, 0.0, 0.0, 0.025)
    assert tracks.state.shape[0] == 4
    assert np.all(np.abs(tracks.state[:, 1]) <= 1.6)  # the nearest four


@pytest.mark.parametrize(
    "changes, key",
    [
        (dict(radius_min=0.3, radius_max=0.2), "radius_max"),
        (dict(confirm_hits=6, confirm_window=5), "confirm_hits"),
        (dict(horizon=30.0, step=0.01), "step"),
        (dict(gate=-1.0), "gate"),
        (dict(mover_speed=float("nan")), "mover_speed"),
    ],
)
def test_bad_parameters_are_named(changes, key):
    with pytest.raises(ParamError) as err:
        check(TrackerParams(**changes), "tracking")
    assert err.value.key == f"tracking.{key}"


def test_ground_truth_room_drive():
    score = evaluate(turning_drive())
    assert score.due > 1000
    assert score.missed <= 0.05 * score.due_moving  # 3 % measured
    assert score.false == 0
    assert score.pos_median < 0.03 and score.vel_median < 0.08


def test_ground_truth_corridor_drive():
    score = evaluate(corridor_drive(2))
    assert score.due > 1000
    assert score.missed <= 0.3 * score.due_moving  # 23 % measured
    assert score.false <= 0.15 * score.scans  # 44 mover-scans in 480 scans measured (docs/moving.md)
    assert score.pos_median < 0.05 and score.vel_median < 0.1


def test_static_world_gives_no_false_mover():
    walls = [(-1.0, 2.5, 16.0, 2.5), (-1.0, -2.5, 16.0, -2.5)]
    circles = [(4.0, 1.0, 0.15), (6.0, -0.8, 0.2), (9.0, 0.3, 0.15)]
    drive = Drive(
        "static",
        World.from_arrays(walls, circles=circles, movers=[person("far", [(30, 0), (31, 0)], 0.5)]),
        0.35,
        0.0,
        8.0,
    )
    score = evaluate(drive, lrf=LrfParams(compiled=False))
    assert score.false == 0
