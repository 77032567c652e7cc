"""What the simulated operator wants: velocities from looking at the robot on the display.

A pure-pursuit route follower stands in for a person's visual steering: the operator aims at
the point ``lookahead`` metres ahead along the route, asks for the curvature of the arc that
reaches it (kappa = 2 sin(alpha) / lookahead) and slows down when the heading error is large.
The hand then turns the wanted velocities into handle positions by inverting eq. 7-8.  This is
a model standing in for a person, not a person.  Pure math; time is an argument.
"""

from __future__ import annotations

import math

import numpy as np

from .params import OperatorParams

MIN_SPEED_FRACTION = 0.2  # keeps the robot creeping through a sharp turn instead of stopping


class RouteFollower:
    """Progress along a polyline route; ``intent(pose)`` -> (v_des, omega_des)."""

    def __init__(self, route, params: OperatorParams, omega_max: float):
        pts = np.asarray(route, dtype=float)
        if pts.ndim != 2 or pts.shape[0] < 2 or pts.shape[1] != 2:
            raise ValueError("route must have at least two (x, y) waypoints")
        self.params = params
        self.omega_max = float(omega_max)
        self._pts = [tuple(p) for p in pts.tolist()]
        seg = np.diff(pts, axis=0)
        self._len = np.hypot(seg[:, 0], seg[:, 1]).tolist()
        self._s0 = np.concatenate(([0.0], np.cumsum(self._len))).tolist()
        self.total = self._s0[-1]
        self.progress = 0.0  # arc length along the route of the robot's projection
        self.laps = 0
        self.done = False

    def _project(self, x: float, y: float, window: float) -> float:
        """Arc length of the closest route point within [progress, progress + window]."""
        best_s, best_d = self.progress, math.inf
        for i, ((ax, ay), length) in enumerate(zip(self._pts[:-1], self._len)):
            s_a = self._s0[i]
            if s_a > self.progress + window or s_a + length < self.progress or length == 0.0:
                continue
            bx, by = self._pts[i + 1]
            u = ((x - ax) * (bx - ax) + (y - ay) * (by - ay)) / (length * length)
            u = min(max(u, 0.0), 1.0)
            d = math.hypot(ax + u * (bx - ax) - x, ay + u * (by - ay) - y)
            s = s_a + u * length
            if d < best_d and s >= self.progress:
                best_s, best_d = s, d
        return best_s

    def point_at(self, s: float) -> tuple[float, float]:
        s = min(max(s, 0.0), self.total)
        for i, length in enumerate(self._len):
            if s <= self._s0[i] + length or i == len(self._len) - 1:
                u = 0.0 if length == 0.0 else (s - self._s0[i]) / length
                (ax, ay), (bx, by) = self._pts[i], self._pts[i + 1]
                return ax + u * (bx - ax), ay + u * (by - ay)
        return self._pts[-1]

    def intent(self, x: float, y: float, theta: float) -> tuple[float, float]:
        p = self.params
        if self.done:
            return 0.0, 0.0
        self.progress = self._project(x, y, window=2.0 * p.lookahead)
        if self.progress >= self.total - 1e-6:
            if not p.loop:
                self.done = True
                return 0.0, 0.0
            self.progress, self.laps = 0.0, self.laps + 1
        tx, ty = self.point_at(self.progress + p.lookahead)
        alpha = math.atan2(ty - y, tx - x) - theta
        alpha = math.atan2(math.sin(alpha), math.cos(alpha))
        v = p.speed * max(MIN_SPEED_FRACTION, math.cos(alpha))
        omega = 2.0 * v * math.sin(alpha) / p.lookahead  # pure pursuit: omega = v * kappa
        return v, max(-self.omega_max, min(self.omega_max, omega))


def handle_targets(v_des: float, omega_des: float, V_max: float, Omega_max: float, L_max: float) -> tuple[float, float]:
    """Invert eq. 7-8: the handle positions that command (v_des, omega_des), within the stroke."""
    x1 = L_max * v_des / V_max
    x2 = L_max * omega_des / Omega_max
    return max(-L_max, min(L_max, x1)), max(-L_max, min(L_max, x2))
