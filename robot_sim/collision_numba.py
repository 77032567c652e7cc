"""Compiled twin of :func:`robot_sim.collision.clearance` (numba), same signature.

Each obstacle goes through the readable version's operations in the same order (the pose's and
the boxes' cosines and sines are taken outside the kernel, with the same functions as there), so
the clearance agrees with the readable one (tests/test_robot_collision.py compares them on
random poses).  A pose that is not finite takes the readable path.  Chosen by
:mod:`robot_sim.kernels`.
"""

from __future__ import annotations

import math

import numpy as np

from . import collision
from .jit import available, njit

__all__ = ["available", "clearance"]


@njit
def _box_distance(px: float, py: float, hx: float, hy: float) -> float:
    return math.hypot(max(abs(px) - hx, 0.0), max(abs(py) - hy, 0.0))


@njit
def _point_segment(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    ex, ey = bx - ax, by - ay
    ee = ex * ex + ey * ey
    u = ((px - ax) * ex + (py - ay) * ey) / ee if ee > 0 else 0.0
    u = min(max(u, 0.0), 1.0)
    return math.hypot(px - (ax + u * ex), py - (ay + u * ey))


@njit
def _clearance(
    x: float,
    y: float,
    c: float,
    s: float,
    hx: float,
    hy: float,
    segments: np.ndarray,
    circles: np.ndarray,
    boxes: np.ndarray,
    box_cos: np.ndarray,
    box_sin: np.ndarray,
) -> float:
    for j in range(boxes.shape[0]):  # inside_box
        dx, dy = x - boxes[j, 0], y - boxes[j, 1]
        lx = box_cos[j] * dx + box_sin[j] * dy
        ly = -box_sin[j] * dx + box_cos[j] * dy
        if abs(lx) <= 0.5 * boxes[j, 2] and abs(ly) <= 0.5 * boxes[j, 3]:
            return 0.0
    best = np.inf
    for j in range(segments.shape[0]):
        # the segment in the robot frame (_to_local)
        dx, dy = segments[j, 0] - x, segments[j, 1] - y
        px, py = c * dx + s * dy, -s * dx + c * dy
        dx, dy = segments[j, 2] - x, segments[j, 3] - y
        qx, qy = c * dx + s * dy, -s * dx + c * dy
        # Liang-Barsky clip against the box (_segments_box_distance)
        t0, t1, out = 0.0, 1.0, False
        for p, d, h in ((px, qx - px, hx), (py, qy - py, hy)):
            if d == 0.0:
                out = out or abs(p) > h
            else:
                ta = (-h - p) / d
                tb = (h - p) / d
                t0 = max(t0, min(ta, tb))
                t1 = min(t1, max(ta, tb))
        if not out and t0 <= t1:
            return 0.0
        dist = min(_box_distance(px, py, hx, hy), _box_distance(qx, qy, hx, hy))
        for cx, cy in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy)):
            dist = min(dist, _point_segment(cx, cy, px, py, qx, qy))
        best = min(best, dist)
    for j in range(circles.shape[0]):
        dx, dy = circles[j, 0] - x, circles[j, 1] - y
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        best = min(best, max(_box_distance(lx, ly, hx, hy) - circles[j, 2], 0.0))
    return best


def clearance(world, pose, D: float, length: float) -> float:
    if not available():
        raise ImportError("numba is not installed: use robot_sim.collision.clearance")
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(th)):
        return collision.clearance(world, pose, D, length)
    boxes = np.ascontiguousarray(world.boxes, dtype=float).reshape(-1, 5)
    return float(
        _clearance(
            x,
            y,
            math.cos(th),
            math.sin(th),
            0.5 * length,
            float(D),
            np.ascontiguousarray(world.segments, dtype=float).reshape(-1, 4),
            np.ascontiguousarray(world.circles, dtype=float).reshape(-1, 3),
            boxes,
            np.cos(boxes[:, 4]),
            np.sin(boxes[:, 4]),
        )
    )


# The same contract as the readable function, so the same documentation.
clearance.__doc__ = collision.clearance.__doc__
