"""TTC with relative motion (daemon/assist/ttc_moving.py): the paper's TTC as its zero-velocity
case, hand-derived crossings, a brute-force check on arcs, and the tracker-fed scene."""

from __future__ import annotations

import math

import numpy as np
import pytest

from daemon.assist import ttc
from daemon.assist.ttc_moving import MovingObstacles, arrival_times, moving_arcs_time_to_collision

D, L = 0.19, 0.45
OMEGAS = np.append(np.linspace(-1.5, 1.5, 21), [0.0, 0.005, -0.3])
KW = dict(half_width=D, omega_th=0.01)


def moving(c, u, rho, v, omegas, length=L, horizon=3.0, step=0.1):
    return moving_arcs_time_to_collision(c, u, rho, v, omegas, **KW, length=length, horizon=horizon, step=step)


@pytest.mark.parametrize("length", [0.0, L])
@pytest.mark.parametrize("v", [0.05, 0.3, 0.45, 0.0, -0.2])
@pytest.mark.parametrize("seed", [0, 1])
def test_zero_velocity_is_the_static_ttc_bit_for_bit(length, v, seed):
    rng = np.random.default_rng(seed)
    pts = rng.uniform([0.3, -4.0], [8.0, 4.0], size=(200, 2))
    static = ttc.arcs_time_to_collision(pts, v, OMEGAS, **KW, length=length)
    assert np.isfinite(static).any() or v <= 0.0
    assert (static > 3.0).any() or v <= 0.0  # beyond the horizon too: the held position
    got = moving(pts, np.zeros_like(pts), 0.0, v, OMEGAS, length=length)
    assert np.array_equal(got, static)
    assert np.array_equal(arrival_times(pts, v, OMEGAS, **KW, length=length).min(axis=1), static)


def test_zero_velocity_inside_the_footprint_is_zero():
    pts = np.array([[0.1, 0.05], [3.0, 0.0]])
    assert np.array_equal(moving(pts, np.zeros_like(pts), 0.0, 0.3, OMEGAS), np.zeros(OMEGAS.size))


def test_head_on_closed_form():
    # front at L/2 + rho' meets the centre x0 - w t: t = (x0 - L/2 - rho') / (v + w), with rho
    # grown by half a step's walk, rho' = 0.15 + 0.5 * 0.1 * 0.5
    got = moving([[3.0, 0.0]], [[-0.5, 0.0]], 0.15, 0.3, [0.0], horizon=10.0)
    assert got[0] == pytest.approx((3.0 - 0.225 - 0.175) / 0.8, abs=1e-9)


def test_a_crossing_timed_to_meet_the_robot():
    # centre at x = 2 crosses y from 1.5 at 0.5 m/s: inside |y| < D + rho during [2.32, 3.68] s;
    # the front (L/2 + rho = 0.375 ahead) reaches x = 2 at (2 - 0.375) / 0.45 = 3.611 s
    got = moving([[2.0, 1.5]], [[0.0, -0.5]], 0.15, 0.45, [0.0], horizon=5.0)
    assert got[0] == pytest.approx(1.625 / 0.45, abs=0.1)  # rho grown by 0.5 step |u| = 0.025 m
    assert ttc.time_to_collision([[2.0, 1.5]], 0.45, 0.0, **KW, length=L) == math.inf  # the paper sees nothing


def test_a_crossing_that_passes_before_the_robot_arrives():
    # in the band during [1.66, 2.34] s, the front reaches x = 3 at 8.75 s: no collision
    assert moving([[3.0, 2.0]], [[0.0, -1.0]], 0.15, 0.3, [0.0])[0] == math.inf
    assert ttc.time_to_collision([[3.0, 0.0]], 0.3, 0.0, **KW, length=L) < 10.0  # a static snapshot would brake


def test_walking_into_the_side_is_a_collision_within_a_step():
    # centre at x = 0.6 walks into the band at t = (1 - 0.34 - 0.025) / 1 = 0.635 s (rho grown by
    # 0.5 step |u|), when the inflated footprint (front at 0.45 t + 0.4) already covers x = 0.6
    got = moving([[0.6, 1.0]], [[0.0, -1.0]], 0.15, 0.45, [0.0], step=0.05)
    assert 0.635 - 0.05 <= got[0] <= 0.635 + 1e-9


def test_crossing_behind_the_rear_is_not_a_collision():
    # the rear edge (0.45 t - 0.375) has passed x = 0.6 when it enters the band at 3.66 s
    assert moving([[0.6, 4.0]], [[0.0, -1.0]], 0.15, 0.45, [0.0], horizon=5.0)[0] == math.inf


def test_beyond_the_horizon_the_obstacle_is_held():
    # walking away at 0.1 m/s: at the 3 s horizon at x = 5.3, then held: (5.3 - 0.38) / 0.3
    got = moving([[5.0, 0.0]], [[0.1, 0.0]], 0.15, 0.3, [0.0], horizon=3.0)
    assert got[0] == pytest.approx((5.3 - 0.225 - 0.155) / 0.3, rel=1e-12)


def brute_force(c, u, rho, v, omega, t_max=8.0, dt=1e-3):
    """First time the disc centre lies in the footprint inflated by rho, length 0 (|x| <= rho,
    |y| <= D + rho in the moving robot frame), by fine time stepping along the exact arc."""
    for t in np.arange(0.0, t_max, dt):
        th = omega * t
        px, py = (v / omega) * math.sin(th), (v / omega) * (1.0 - math.cos(th))
        qx, qy = c[0] + u[0] * t - px, c[1] + u[1] * t - py
        x = math.cos(th) * qx + math.sin(th) * qy
        y = -math.sin(th) * qx + math.cos(th) * qy
        if abs(x) <= rho and abs(y) <= D + rho:
            return t
    return math.inf


@pytest.mark.parametrize(
    "meet, u, omega",
    [(2.0, (0.0, -0.4), 0.3), (3.0, (-0.2, 0.5), -0.2), (2.5, (0.3, -0.6), 0.5), (3.0, (-0.6, 0.0), 0.4)],
)
def test_arcs_against_brute_force(meet, u, omega):
    """The disc is placed to be at the robot's centre at t = meet; the first contact is earlier."""
    v, rho = 0.4, 0.15
    th = omega * meet
    at = np.array([(v / omega) * math.sin(th), (v / omega) * (1.0 - math.cos(th))])
    c = at - np.asarray(u) * meet
    expected = brute_force(c, u, rho, v, omega)
    assert math.isfinite(expected)
    got = moving([c], [u], rho, v, [omega], length=0.0, horizon=8.0, step=0.05)[0]
    assert got == pytest.approx(expected, abs=0.1)  # the paper's front-edge arc length, rho along the arc


def test_overtaking_from_behind_is_reported_no_later_than_the_contact():
    """An obstacle catching the robot up from behind (beyond what a front LRF judges): the rear
    rule reports it no later than the brute-force contact."""
    v, rho, omega, meet, u = 0.4, 0.15, 0.15, 4.0, np.array([0.5, 0.2])
    at = np.array([(v / omega) * math.sin(omega * meet), (v / omega) * (1.0 - math.cos(omega * meet))])
    c = at - u * meet
    expected = brute_force(c, u, rho, v, omega)
    assert math.isfinite(expected)
    assert moving([c], [u], rho, v, [omega], length=0.0, horizon=8.0, step=0.05)[0] <= expected


def blob(centre, n=7, radius=0.15):
    c = np.asarray(centre, dtype=float)
    a = math.atan2(-c[1], -c[0]) + np.linspace(-1.2, 1.2, n)
    pts = c + radius * np.column_stack([np.cos(a), np.sin(a)])
    return pts[np.argsort(np.arctan2(pts[:, 1], pts[:, 0]))]


def test_the_scene_only_adds_to_the_paper_ttc():
    """A person walking slowly into the robot's path from the side (in the band from 2.8 s, met
    by the front at ~3.7 s): the scene's TTC is never longer than the paper's over the same
    points, and shorter once the person is a mover (the paper sees nothing in the band yet)."""
    obs = MovingObstacles()
    wall = np.column_stack([np.full(80, 6.0), np.linspace(-4.0, 4.0, 80)])
    shorter = 0
    for k in range(60):
        t = k * 0.025
        person = blob((1.5, 1.2 - 0.3 * t))
        bearing = np.arctan2(person[:, 1], person[:, 0])
        wall_bearing = np.arctan2(wall[:, 1], wall[:, 0])
        seen = wall[(wall_bearing < bearing.min() - 0.01) | (wall_bearing > bearing.max() + 0.01)]  # occluded
        pts = np.vstack([person, seen])
        pts = pts[np.argsort(np.arctan2(pts[:, 1], pts[:, 0]))]
        scene = obs.scene(pts, 0.0, 0.0, 0.025 if k else 0.0, ttc)
        paper = ttc.arcs_time_to_collision(pts, 0.3, OMEGAS, **KW, length=L)
        got = scene.arcs_time_to_collision(pts, 0.3, OMEGAS, **KW, length=L)
        assert np.all(got <= paper)
        shorter += bool(np.any(got < paper))
    assert obs.tracks.mover.sum() == 1
    assert shorter > 20
