"""Latency compensation (beyond the paper): look at the scan from where the robot will be.

The paper evaluates TTC on the latest scan as if it were current.  A scan that is ``age``
seconds old, and a force that will reach the hand ``force_delay`` seconds from now, describe
the world as seen from a pose the robot has already left.  As PX4's collision prevention
(CP_DELAY) and Nav2's collision monitor do, propagate the robot forward along its current arc
by tau = age + force_delay and express the scan points in that predicted robot frame before
evaluating the arcs.  Pure numpy; time is an argument.
"""

from __future__ import annotations

import math

import numpy as np

STRAIGHT_OMEGA = 1e-9  # rad/s; below it the arc is integrated as a straight line


def predicted_motion(v: float, omega: float, tau: float) -> tuple[float, float, float]:
    """Pose change (dx, dy, dtheta) in the current robot frame after tau s at constant (v, omega).

    Parameters
    ----------
    v : float
        Translational velocity, m/s.
    omega : float
        Angular velocity, rad/s (below ``STRAIGHT_OMEGA`` in magnitude: a straight line).
    tau : float
        Prediction horizon, s.

    Returns
    -------
    tuple of float
        (dx m, dy m, dtheta rad): the pose after tau on the arc of radius v / omega.
    """
    dth = omega * tau
    if abs(omega) < STRAIGHT_OMEGA:
        return v * tau, 0.0, 0.0
    r = v / omega
    return r * math.sin(dth), r * (1.0 - math.cos(dth)), dth


def propagate_points(points, v: float, omega: float, tau: float) -> np.ndarray:
    """The (M, 2) robot-frame points as seen from the robot's pose tau seconds ahead.

    Parameters
    ----------
    points : array_like, shape (M, 2)
        Scan points (x forward, y left) in the current robot frame, m.
    v : float
        Translational velocity, m/s.
    omega : float
        Angular velocity, rad/s.
    tau : float
        Prediction horizon, s (<= 0: the points unchanged).

    Returns
    -------
    numpy.ndarray, shape (M, 2)
        The points in the predicted robot frame, m: ``R(-dtheta) (p - (dx, dy))``.
    """
    pts = np.asarray(points, dtype=float)
    if tau <= 0.0 or pts.size == 0 or (v == 0.0 and omega == 0.0):
        return pts
    dx, dy, dth = predicted_motion(v, omega, tau)
    c, s = math.cos(dth), math.sin(dth)
    rel = pts - (dx, dy)
    # rotate by -dtheta: p' = R(-dth) (p - d)
    return np.column_stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]])


def compensation_horizon(scan_latency_s: float | None, force_delay_s: float, max_scan_age_s: float) -> float:
    """The prediction horizon tau (s): the scan's age plus the expected force-link delay.

    ``scan_latency_s`` is the scan's measured transport latency (arrival - stamp), or None when
    the scan was stamped on another clock than the receiver's (another host or time namespace):
    stamps of two clocks are never compared, so an unknown age counts as 0 and only the
    configured ``force_delay_s`` is compensated.  The age is clamped to ``[0, max_scan_age_s]``:
    a scan older than that is stale and not used anyway, so no stamp can push tau beyond it.

    Parameters
    ----------
    scan_latency_s : float or None
        The scan's measured latency (arrival - stamp), s; None when stamped on another clock.
    force_delay_s : float
        Configured delay of the force link, s (negative counts as 0).
    max_scan_age_s : float
        The oldest scan still used, s: the bound on the age term.

    Returns
    -------
    float
        tau, s, in ``[0, max_scan_age_s + max(0, force_delay_s)]``.
    """
    age = 0.0 if scan_latency_s is None else min(max(0.0, scan_latency_s), max_scan_age_s)
    return age + max(0.0, force_delay_s)
