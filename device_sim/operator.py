"""Where along the course the subject is, and the handle positions for wanted velocities.

:class:`CourseTracker` is the subject's knowledge of the course: progress along the centreline
(robot_sim.course) of the robot it sees on the monitor, never jumping to another corridor (it
only searches a window ahead of the current progress), and the centreline point some metres
further on.  :func:`handle_targets` inverts eq. 7-8.  Pure math; time is an argument.
"""

from __future__ import annotations

import math

import numpy as np

SEARCH_WINDOW_M = 3.0  # the subject looks for itself this far ahead along the centreline
BACKSLIDE_M = 1.0  # ... and this far behind its progress (a robot that turned back or slid)


class CourseTracker:
    """Progress (m) along a polyline centreline; laps when the course loops.

    Parameters
    ----------
    centreline : array_like, shape (K, 2)
        The course's centreline in world coordinates, m, in driving order (K >= 2).
    """

    def __init__(self, centreline):
        pts = np.asarray(centreline, dtype=float)
        if pts.ndim != 2 or pts.shape[0] < 2 or pts.shape[1] != 2:
            raise ValueError("centreline must have at least two (x, y) points")
        self._pts = [tuple(p) for p in pts.tolist()]
        seg = np.diff(pts, axis=0)
        self._len = np.hypot(seg[:, 0], seg[:, 1]).tolist()
        self._s0 = np.concatenate(([0.0], np.cumsum(self._len))).tolist()
        self.total = self._s0[-1]
        self.progress = 0.0  # arc length of the robot's projection on the centreline
        self.laps = 0

    def update(self, x: float, y: float) -> float:
        """Progress of the closest centreline point within [progress, progress + window].

        Parameters
        ----------
        x, y : float
            The robot's position seen by the subject, world frame, m.

        Returns
        -------
        float
            Progress along the centreline, m (never less than before).
        """
        best_s, best_d = self.progress, math.inf
        for i, ((ax, ay), length) in enumerate(zip(self._pts[:-1], self._len)):
            s_a = self._s0[i]
            if s_a > self.progress + SEARCH_WINDOW_M or s_a + length < self.progress - BACKSLIDE_M or length == 0.0:
                continue
            bx, by = self._pts[i + 1]
            u = min(max(((x - ax) * (bx - ax) + (y - ay) * (by - ay)) / (length * length), 0.0), 1.0)
            d = math.hypot(ax + u * (bx - ax) - x, ay + u * (by - ay) - y)
            s = s_a + u * length
            if d < best_d and s >= self.progress - BACKSLIDE_M:
                best_s, best_d = s, d
        self.progress = max(self.progress, best_s)  # (a robot that backs a little stays where it was)
        return self.progress

    def at_end(self) -> bool:
        """Whether the progress has reached the end of the centreline."""
        return self.progress >= self.total - 1e-6

    def restart(self) -> None:
        """Start the next lap: progress 0, one lap more."""
        self.progress, self.laps = 0.0, self.laps + 1

    def point_at(self, s: float) -> tuple[float, float]:
        """The centreline point at arc length ``s``.

        Parameters
        ----------
        s : float
            Arc length along the centreline, m (clamped to [0, total]).

        Returns
        -------
        tuple of float
            (x, y), world frame, m.
        """
        s = min(max(s, 0.0), self.total)
        for i, length in enumerate(self._len):
            if s <= self._s0[i] + length or i == len(self._len) - 1:
                u = 0.0 if length == 0.0 else (s - self._s0[i]) / length
                (ax, ay), (bx, by) = self._pts[i], self._pts[i + 1]
                return ax + u * (bx - ax), ay + u * (by - ay)
        return self._pts[-1]


def handle_targets(v_des: float, omega_des: float, V_max: float, Omega_max: float, L_max: float) -> tuple[float, float]:
    """Invert eq. 7-8: the handle positions that command (v_des, omega_des), within the stroke.

    Parameters
    ----------
    v_des : float
        Wanted translational velocity, m/s.
    omega_des : float
        Wanted angular velocity, rad/s.
    V_max : float
        Translational velocity at full stroke, m/s (eq. 7).
    Omega_max : float
        Angular velocity at full stroke, rad/s (eq. 8).
    L_max : float
        Handle stroke, m.

    Returns
    -------
    tuple of float
        (x1, x2): handle positions, m, each in [-L_max, L_max].
    """
    x1 = L_max * v_des / V_max
    x2 = L_max * omega_des / Omega_max
    return max(-L_max, min(L_max, x1)), max(-L_max, min(L_max, x2))
