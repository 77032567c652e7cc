"""The conventional force assist (Kuiper et al.; paper section III, eq. 11-13).

The robot's position is predicted L_p ahead along the currently commanded arc.  Every
obstacle within D_p of that predicted position and within +-alpha of the robot's direction of
travel pushes back with K_p * L_p * (D_p - ds_i) (eq. 11); the forces add up (eq. 12) and
oppose forward motion; no angular force (eq. 13).

Interpretations (docs/interpretation.md):

* Obstacles are clusters of scan points, split where consecutive points (in beam order) are
  farther apart than ``cluster_gap``; ds_i is the distance from the predicted position to the
  closest point of cluster i.  Summing over raw points would make the force grow with the
  LRF's angular resolution.
* theta_pp_i is the angle, seen from the robot, between its direction of travel (x) and that
  closest point ("when the obstacle is located within a detection angle alpha of the mobile
  robot"): with alpha = pi/2 obstacles behind the robot do not push, and a wall the predicted
  position has already passed still does.
* Only while the commanded v > 0 ("only when the mobile robot tends to move toward
  obstacles"); reversing or turning on the spot gets no force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from daemon.params import check, param

from .output import AssistOutput
from .ttc import as_points, time_to_collision

STRAIGHT_CURVATURE = 1e-9  # 1/m; below it sin(k L)/k is evaluated as its limit L


@dataclass(frozen=True)
class ConventionalParams:
    """Table 2, conventional-method rows."""

    L_p: float = param(0.7, unit="m", lo=0.0, doc="prediction distance along the commanded arc (= R_th)")
    K_p: float = param(
        6.9,
        unit="N/m^2",
        lo=0.0,
        doc="force gain of eq. 11: K_p*L_p*D_p = 3.4 N per obstacle at most, the proposed K_v*V_max (half the stroke against a relaxed arm)",
    )
    D_p: float = param(0.7, unit="m", lo=0.0, lo_open=True, doc="detection distance of obstacles")
    alpha: float = param(
        math.pi / 2, unit="rad", lo=0.0, hi=math.pi, doc="detection angle around the predicted direction"
    )
    cluster_gap: float = param(
        0.15, unit="m", lo=0.0, lo_open=True, doc="consecutive scan points farther apart start a new obstacle"
    )


def predicted_pose(v: float, omega: float, distance: float) -> tuple[float, float, float]:
    """Pose after travelling ``distance`` along the arc of curvature omega / v (section III).

    Parameters
    ----------
    v : float
        Commanded translational velocity, m/s (> 0).
    omega : float
        Commanded angular velocity, rad/s.
    distance : float
        Path length L_p travelled along the arc, m.

    Returns
    -------
    x, y : float
        Predicted position in the robot frame, m.
    heading : float
        Predicted direction of travel, rad (CCW from x).
    """
    k = omega / v
    if abs(k) < STRAIGHT_CURVATURE:
        return distance, 0.0, 0.0
    heading = k * distance
    return math.sin(heading) / k, (1.0 - math.cos(heading)) / k, heading


def cluster_starts(points: np.ndarray, gap: float) -> np.ndarray:
    """Indices where a new obstacle (cluster) starts.

    Parameters
    ----------
    points : numpy.ndarray, shape (M, 2)
        Scan points in beam order, m.
    gap : float
        Consecutive points farther apart than this start a new cluster, m.

    Returns
    -------
    numpy.ndarray of int, shape (n,)
        Index of the first point of every cluster (0 first; empty when M = 0).
    """
    if points.shape[0] == 0:
        return np.zeros(0, dtype=int)
    jumps = np.linalg.norm(np.diff(points, axis=0), axis=1) > gap
    return np.concatenate(([0], np.flatnonzero(jumps) + 1))


def obstacle_forces(points: np.ndarray, v: float, omega: float, p: ConventionalParams) -> np.ndarray:
    """Force of every obstacle (cluster) on the handle (eq. 11).

    Parameters
    ----------
    points : numpy.ndarray, shape (M, 2)
        Scan points in beam order in the robot frame, m.
    v : float
        Commanded translational velocity, m/s; no force unless > 0.
    omega : float
        Commanded angular velocity, rad/s.
    p : ConventionalParams
        L_p, K_p, D_p, alpha and the cluster gap.

    Returns
    -------
    numpy.ndarray, shape (n,)
        f_i = K_p L_p (D_p - ds_i) >= 0, N, for the obstacles with ds_i <= D_p and
        |theta_pp_i| <= alpha, else 0 (empty when v <= 0 or M = 0).
    """
    if not v > 0.0 or points.shape[0] == 0:
        return np.zeros(0)
    px, py, _heading = predicted_pose(v, omega, p.L_p)
    rel = points - (px, py)
    ds = np.hypot(rel[:, 0], rel[:, 1])
    starts = cluster_starts(points, p.cluster_gap)
    cluster_of = np.cumsum(np.isin(np.arange(points.shape[0]), starts)) - 1
    ds_min = np.minimum.reduceat(ds, starts)  # ds_i: closest point of obstacle i
    # Closest point of each cluster: the first point whose ds equals its cluster's minimum.
    is_closest = ds == ds_min[cluster_of]
    closest = np.zeros(starts.shape[0], dtype=int)
    closest[cluster_of[is_closest][::-1]] = np.flatnonzero(is_closest)[::-1]
    theta_pp = np.abs(np.arctan2(points[closest, 1], points[closest, 0]))  # from the robot's x axis
    active = (ds_min <= p.D_p) & (theta_pp <= p.alpha)  # eq. 11, its condition
    return np.where(active, p.K_p * p.L_p * (p.D_p - ds_min), 0.0)  # eq. 11


class ConventionalAssist:
    """Conventional assist (eq. 11-13); stateless apart from its parameters.

    Parameters
    ----------
    half_width : float, optional
        Half width D of the robot, m (only for the reported TTC).
    length : float, optional
        Footprint length along x, m (only for the reported TTC).
    f_max : float, optional
        Device force limit, N.
    omega_th : float, optional
        Straight-motion threshold of the reported TTC, rad/s.
    **params
        :class:`ConventionalParams` fields.
    """

    def __init__(
        self,
        *,
        half_width: float = 0.19,
        length: float = 0.0,
        f_max: float = math.inf,
        omega_th: float = 0.01,
        **params,
    ):
        self.half_width = float(half_width)
        self.length = float(length)
        self.f_max = float(f_max)
        self.omega_th = float(omega_th)
        self.params = ConventionalParams(**params)
        self.case = 0

    def update_params(self, params: ConventionalParams) -> None:
        """Apply new (validated) parameters.

        Parameters
        ----------
        params : ConventionalParams
        """
        check(params)
        self.params = params

    def reset(self) -> None:
        """Back to case 0 (there is no filter)."""
        self.case = 0

    def step(self, points, v: float, omega: float, dt: float) -> AssistOutput:
        """One scan of the conventional method.

        Parameters
        ----------
        points : array_like, shape (M, 2)
            Scan points in beam order in the robot frame, m.
        v : float
            COMMANDED translational velocity, m/s (the paper's "current input direction of
            the control device").
        omega : float
            Commanded angular velocity, rad/s.
        dt : float
            Time since the previous step, s (unused: the law has no dynamics).

        Returns
        -------
        AssistOutput
            f_v = -min(sum f_i, f_max) N (eq. 12, opposing forward motion), f_omega = 0
            (eq. 13), case 2 while it pushes else 0, and the TTC of the commanded motion (s).
        """
        pts = as_points(points)
        ttc = time_to_collision(pts, v, omega, half_width=self.half_width, omega_th=self.omega_th, length=self.length)
        total = float(obstacle_forces(pts, v, omega, self.params).sum())  # eq. 12: sum over obstacles
        f_v = -min(total, self.f_max)  # opposes forward motion
        self.case = 2 if total > 0.0 else 0
        return AssistOutput(f_v, 0.0, self.case, ttc)  # eq. 13: f_omega = 0


class NoAssist:
    """No force at all; reports the TTC of the current motion for comparison.

    Parameters
    ----------
    half_width : float, optional
        Half width D of the robot, m.
    length : float, optional
        Footprint length along x, m.
    omega_th : float, optional
        Straight-motion threshold of the reported TTC, rad/s.
    """

    def __init__(self, *, half_width: float = 0.19, length: float = 0.0, omega_th: float = 0.01):
        self.half_width, self.length, self.omega_th = float(half_width), float(length), float(omega_th)
        self.case = 0

    def reset(self) -> None:
        """Nothing to reset."""

    def update_params(self, params=None) -> None:
        """Nothing to update: the law has no parameters.

        Parameters
        ----------
        params : object, optional
            Ignored.
        """

    def step(self, points, v: float, omega: float, dt: float) -> AssistOutput:
        """One scan: zero forces and the TTC of the motion.

        Parameters
        ----------
        points : array_like, shape (M, 2)
            Obstacle points in the robot frame, m.
        v : float
            Translational velocity, m/s.
        omega : float
            Angular velocity, rad/s.
        dt : float
            Time since the previous step, s (unused).

        Returns
        -------
        AssistOutput
            f_v = f_omega = 0, case 0, the TTC in s.
        """
        ttc = time_to_collision(
            as_points(points), v, omega, half_width=self.half_width, omega_th=self.omega_th, length=self.length
        )
        return AssistOutput(0.0, 0.0, 0, ttc)
