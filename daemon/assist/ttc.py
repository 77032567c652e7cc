"""Time to collision along circular arcs (paper Fig. 5, eq. 14-21), vectorised.

Frame: the robot frame Sigma_LC, origin at the robot centre, x forward, y left, angles CCW.
``points`` is an (M, 2) array of obstacle points in that frame.

The paper measures the distance ``l`` from the robot centre.  Two additions, both documented
in docs/interpretation.md:

* ``length`` (default 0, i.e. the paper) gives the footprint a length, centred on the robot
  centre: a point inside the rectangle |x| <= length/2, |y| <= D means the robot already
  touches it (TTC = 0), and ``l`` is measured from the front edge (``l - length/2``, exact for
  straight motion, an approximation on arcs).
* when the turning radius is smaller than the half width (|r| < D) the swept area is a disc of
  radius |r| + D, not the annulus of eq. 18-19 (whose inner radius would be D - |r|).

Pure numpy; nothing here reads a clock.  Runs once per scan (40 Hz), not in the 1 kHz path.
"""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi


def as_points(points) -> np.ndarray:
    """Return ``points`` as a float (M, 2) array; raise ValueError naming the problem."""
    pts = np.asarray(points, dtype=float)
    if pts.size == 0:
        return pts.reshape(0, 2)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must be an (M, 2) array, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite (drop no-return beams before calling)")
    return pts


def footprint_touched(points: np.ndarray, half_width: float, length: float) -> bool:
    """True when some point lies inside or on the footprint rectangle."""
    if points.shape[0] == 0:
        return False
    inside = (np.abs(points[:, 0]) <= 0.5 * length) & (np.abs(points[:, 1]) <= half_width)
    return bool(inside.any())


def straight_path_length(points: np.ndarray, half_width: float) -> float:
    """Eq. 14-16: l = min x over the points in the band |y| < D ahead of the robot (x > 0)."""
    in_band = (np.abs(points[:, 1]) < half_width) & (points[:, 0] > 0.0)
    if not in_band.any():
        return math.inf
    return float(points[in_band, 0].min())


def arc_path_lengths(points: np.ndarray, radii: np.ndarray, half_width: float) -> np.ndarray:
    """Eq. 17-20 for N signed radii at once: centre-path length to the first point, (N,).

    r > 0 turns left (centre at (0, r)), r < 0 turns right.  A point is a candidate when it
    lies in the annulus swept by the robot's width (eq. 18-19):
        (|r| - D)^2 < x^2 + (y - r)^2 < (|r| + D)^2      (inner radius 0 when |r| < D).
    Its swept angle around the centre, from the robot to the point in the direction of
    motion, is  theta = (sign(r) * atan2(y - r, x) + pi/2) mod 2 pi  in [0, 2 pi):
    the robot sits at angle -sign(r)*pi/2 seen from the centre and moves CCW for r > 0,
    CW for r < 0.  Then l = |r| * theta_min (eq. 20, with |r| so that l >= 0).
    """
    r = np.asarray(radii, dtype=float)[:, None]  # (N, 1)
    x = points[None, :, 0]  # (1, M)
    y = points[None, :, 1]
    d2 = x * x + (y - r) ** 2
    abs_r = np.abs(r)
    inner = np.maximum(abs_r - half_width, 0.0)
    swept = (d2 > inner * inner) & (d2 < (abs_r + half_width) ** 2)
    theta = np.mod(np.sign(r) * np.arctan2(y - r, x) + 0.5 * math.pi, TWO_PI)
    theta_min = np.where(swept, theta, np.inf).min(axis=1, initial=np.inf)
    return abs_r[:, 0] * theta_min


def arcs_time_to_collision(
    points,
    v: float,
    omegas,
    *,
    half_width: float = 0.19,
    omega_th: float = 0.01,
    length: float = 0.0,
    max_length=math.inf,
) -> np.ndarray:
    """TTC of N candidate motions (v, omega_i) against the same points, shape (N,).

    ``max_length`` (scalar or (N,)): points farther along a path than this centre-path
    length are ignored for that path (the "operating range" R_th of the candidate arcs).
    v <= 0 gives +inf for every path (stopped or reversing, with a forward-facing LRF).
    """
    omegas = np.atleast_1d(np.asarray(omegas, dtype=float))
    ttc = np.full(omegas.shape, math.inf)
    pts = as_points(points)
    if not v > 0.0 or pts.shape[0] == 0:
        return ttc
    if footprint_touched(pts, half_width, length):
        return np.zeros(omegas.shape)
    limit = np.broadcast_to(np.asarray(max_length, dtype=float), omegas.shape)
    # Step 1-1: |omega| < Omega_th is straight motion (Step 1-2A), otherwise an arc (1-2B).
    straight = np.abs(omegas) < omega_th
    lengths = np.full(omegas.shape, math.inf)
    if straight.any():
        lengths[straight] = straight_path_length(pts, half_width)
    if (~straight).any():
        radii = v / omegas[~straight]  # eq. 17
        lengths[~straight] = arc_path_lengths(pts, radii, half_width)
    lengths = np.where(lengths <= limit, lengths, math.inf)
    # Eq. 21, from the front edge of the footprint (length/2 ahead of the centre).
    np.divide(np.maximum(lengths - 0.5 * length, 0.0), v, out=ttc, where=np.isfinite(lengths))
    return ttc


def time_to_collision(
    points, v: float, omega: float, *, half_width: float = 0.19, omega_th: float = 0.01, length: float = 0.0
) -> float:
    """TTC (s) of the motion (v, omega) against ``points`` (M, 2) in the robot frame.

    ``math.inf`` when no point lies on the swept path, or when v <= 0: a robot that is
    stopped, turning on the spot or reversing is not approaching anything its forward-facing
    LRF sees (documented choice; the paper's eq. 21 divides by v).  0 when the footprint
    already touches a point and v > 0.
    """
    return float(
        arcs_time_to_collision(points, v, [omega], half_width=half_width, omega_th=omega_th, length=length)[0]
    )
