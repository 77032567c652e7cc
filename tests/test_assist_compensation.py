"""Latency compensation: scan points seen from the predicted pose."""

import math

import numpy as np
import pytest

from daemon.assist import time_to_collision
from daemon.assist.compensation import predicted_motion, propagate_points


def test_straight_motion_brings_a_wall_closer_by_v_tau():
    pts = np.array([[2.0, 0.0], [2.0, 0.1]])
    moved = propagate_points(pts, 0.4, 0.0, 0.5)
    np.testing.assert_allclose(moved, [[1.8, 0.0], [1.8, 0.1]])
    assert time_to_collision(moved, 0.4, 0.0) == pytest.approx(time_to_collision(pts, 0.4, 0.0) - 0.5)


def test_arc_motion_matches_the_analytic_pose():
    dx, dy, dth = predicted_motion(0.5, 0.5, math.pi / 2)  # radius 1, quarter... of pi/4 rad
    assert (dx, dy, dth) == pytest.approx((math.sin(math.pi / 4), 1 - math.cos(math.pi / 4), math.pi / 4))
    # a point at the predicted position, expressed in the predicted frame, is the origin
    moved = propagate_points(np.array([[dx, dy]]), 0.5, 0.5, math.pi / 2)
    np.testing.assert_allclose(moved, [[0.0, 0.0]], atol=1e-12)
    # a point 1 m ahead of the predicted pose along its heading
    ahead = np.array([[dx + math.cos(dth), dy + math.sin(dth)]])
    np.testing.assert_allclose(propagate_points(ahead, 0.5, 0.5, math.pi / 2), [[1.0, 0.0]], atol=1e-12)


@pytest.mark.parametrize("tau, v, w", [(0.0, 0.4, 0.2), (0.3, 0.0, 0.0)])
def test_no_motion_or_no_delay_changes_nothing(tau, v, w):
    pts = np.random.default_rng(0).uniform(-2, 2, (20, 2))
    np.testing.assert_array_equal(propagate_points(pts, v, w, tau), pts)
