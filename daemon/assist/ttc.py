"""Time to collision along circular arcs (paper Fig. 5, eq. 14-21), vectorised over arcs x points.

Frame: the robot frame Sigma_LC, origin at the robot centre, x forward, y left, angles CCW.
``points`` is an (M, 2) array of obstacle points in that frame (m).

Two additions to the paper, both in docs/interpretation.md:

* ``length`` (default 0, i.e. the paper) gives the footprint a length, centred on the robot
  centre: a point inside the rectangle |x| <= length/2, |y| <= D means the robot already
  touches it (TTC = 0), and ``l`` is measured from the front edge (``l - length/2``, exact for
  straight motion, an approximation on arcs).
* when the turning radius is smaller than the half width (|r| < D) the swept area is a disc of
  radius |r| + D, not the annulus of eq. 18-19 (whose inner radius would be D - |r|).

Pure numpy; nothing here reads a clock.  :mod:`daemon.assist.ttc_numba` holds the same
functions compiled point by point (optional); this module is its reference.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "as_points",
    "footprint_touched",
    "straight_path_length",
    "arc_path_lengths",
    "swept_angle_min",
    "arcs_time_to_collision",
    "time_to_collision",
]


def as_points(points) -> np.ndarray:
    """Validate obstacle points.

    Parameters
    ----------
    points : array_like, shape (M, 2)
        Obstacle points (x, y) in the robot frame, m.  An empty sequence is M = 0.

    Returns
    -------
    numpy.ndarray, shape (M, 2)
        The points as float64.

    Raises
    ------
    ValueError
        When the shape is not (M, 2) or a coordinate is not finite.
    """
    pts = np.asarray(points, dtype=float)
    if pts.size == 0:
        return pts.reshape(0, 2)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must be an (M, 2) array, got shape {pts.shape}")
    if not np.isfinite(pts).all():
        raise ValueError("points must be finite (drop no-return beams before calling)")
    return pts


def footprint_touched(points: np.ndarray, half_width: float, length: float) -> bool:
    """Whether a point lies inside or on the footprint rectangle |x| <= length/2, |y| <= D.

    Parameters
    ----------
    points : numpy.ndarray, shape (M, 2)
        Obstacle points in the robot frame, m.
    half_width : float
        Half width D of the robot, m.
    length : float
        Footprint length along x, m, centred on the robot centre.

    Returns
    -------
    bool
    """
    inside = (np.abs(points[:, 0]) <= 0.5 * length) & (np.abs(points[:, 1]) <= half_width)
    return bool(inside.any())


def straight_path_length(points: np.ndarray, half_width: float) -> float:
    """Centre-path length to the first point hit going straight (eq. 14-16).

    Parameters
    ----------
    points : numpy.ndarray, shape (M, 2)
        Obstacle points in the robot frame, m.
    half_width : float
        Half width D of the robot, m.

    Returns
    -------
    float
        l = min x over the points in the band -D < y < D ahead of the robot (x > 0), m;
        ``inf`` when the band is empty.
    """
    x, y = points[:, 0], points[:, 1]
    in_band = (y > -half_width) & (y < half_width) & (x > 0.0)  # eq. 14, eq. 15 (and ahead)
    return float(x.min(where=in_band, initial=math.inf))  # eq. 16: l = x_min


PAIRS_PER_CHUNK = 32768  # (arc, point) pairs evaluated at once: temporaries of <= 256 KiB stay in cache


def arc_path_lengths(points: np.ndarray, radii, half_width: float) -> np.ndarray:
    """Centre-path lengths to the first point hit along N arcs (eq. 17-20).

    Parameters
    ----------
    points : numpy.ndarray, shape (M, 2)
        Obstacle points in the robot frame, m.
    radii : array_like, shape (N,)
        Signed turning radii r = v / omega, m: r > 0 turns left (centre (0, r)), r < 0 right.
    half_width : float
        Half width D of the robot, m.

    Returns
    -------
    numpy.ndarray, shape (N,)
        l_i = |r_i| theta_min, m (``inf`` when no point is swept).

    Notes
    -----
    The arcs are taken in chunks of at most ``PAIRS_PER_CHUNK`` (arc, point) pairs, so that the
    (arcs, points) temporaries stay small whatever N and M (the result does not depend on it).
    """
    r = np.asarray(radii, dtype=float)
    theta_min = np.full(r.shape, math.inf)
    per_chunk = max(PAIRS_PER_CHUNK // max(points.shape[0], 1), 1)
    for start in range(0, r.shape[0], per_chunk):
        chunk = slice(start, start + per_chunk)
        theta_min[chunk] = swept_angle_min(points, r[chunk], half_width)
    return np.abs(r) * theta_min  # eq. 20: l = |r| theta_min


def swept_angle_min(points: np.ndarray, radii: np.ndarray, half_width: float) -> np.ndarray:
    """Smallest angle, around each arc's centre, from the robot to a point its width sweeps (eq. 18-20).

    Parameters
    ----------
    points : numpy.ndarray, shape (M, 2)
        Obstacle points in the robot frame, m.
    radii : numpy.ndarray, shape (N,)
        Signed turning radii r, m (r > 0 turns left), none zero.
    half_width : float
        Half width D of the robot, m.

    Returns
    -------
    numpy.ndarray, shape (N,)
        theta_min in [0, 2 pi), rad; ``inf`` for an arc that sweeps no point.

    Notes
    -----
    A point is swept when it lies in the annulus covered by the robot's width (eq. 18-19),
    (|r| - D)^2 < x^2 + (y - r)^2 < (|r| + D)^2, with inner radius 0 when |r| < D.  Its angle
    around the centre, from the robot to the point in the direction of motion, is
    theta = (sign(r) atan2(y - r, x) + pi/2) mod 2 pi in [0, 2 pi): seen from the centre the
    robot sits at angle -sign(r) pi/2 and moves CCW for r > 0, CW for r < 0.
    """
    x, y = points[:, 0], points[:, 1]
    r = radii[:, None]  # (N, 1) against the (M,) point columns
    dy = y - r  # (N, M)
    dist2 = dy * dy
    dist2 += x * x  # squared distance from the arc's centre (0, r)
    inner = np.maximum(np.abs(r) - half_width, 0.0)
    outer = np.abs(r) + half_width
    swept = (dist2 > inner * inner) & (dist2 < outer * outer)  # eq. 18, eq. 19
    # the angle only for the swept (arc, point) pairs (~10x fewer than all pairs); the flat index
    # and divmod give what np.nonzero(swept) gives, several times faster
    pair = swept.ravel().nonzero()[0]
    arc, point = np.divmod(pair, swept.shape[1])
    theta = np.sign(radii)[arc] * np.arctan2(dy.take(pair), x[point]) + 0.5 * math.pi
    theta[theta < 0.0] += 2.0 * math.pi  # mod 2 pi: the sum lies in [-pi/2, 3 pi/2]
    theta_min = np.full(radii.shape, math.inf)
    np.minimum.at(theta_min, arc, theta)  # theta_min of every arc
    return theta_min


def arcs_time_to_collision(
    points, v: float, omegas, *, half_width: float = 0.19, omega_th: float = 0.01, length: float = 0.0
) -> np.ndarray:
    """TTC of N motions (v, omega_i) against the same points (Fig. 5, eq. 14-21).

    Parameters
    ----------
    points : array_like, shape (M, 2)
        Obstacle points in the robot frame, m.
    v : float
        Translational velocity, m/s, the same for every motion.
    omegas : array_like, shape (N,)
        Angular velocities omega_i, rad/s.
    half_width : float, optional
        Half width D of the robot, m.
    omega_th : float, optional
        Straight-motion threshold Omega_th on |omega|, rad/s (Fig. 5, Step 1-1).
    length : float, optional
        Footprint length along x, m; 0 is the paper's distance from the centre.

    Returns
    -------
    numpy.ndarray, shape (N,)
        TTC_i in s: ``inf`` when nothing lies on the swept path or when v <= 0 (stopped,
        turning on the spot or reversing with a forward-facing LRF); 0 when the footprint
        already touches a point and v > 0.
    """
    pts = as_points(points)
    omegas = np.atleast_1d(np.asarray(omegas, dtype=float))
    if not v > 0.0:
        return np.full(omegas.shape, math.inf)
    if footprint_touched(pts, half_width, length):
        return np.zeros(omegas.shape)
    straight = np.abs(omegas) < omega_th  # Fig. 5, Step 1-1
    lengths = np.full(omegas.shape, math.inf)
    if straight.any():
        lengths[straight] = straight_path_length(pts, half_width)  # Step 1-2A
    if not straight.all():
        lengths[~straight] = arc_path_lengths(pts, v / omegas[~straight], half_width)  # Step 1-2B, eq. 17
    return np.maximum(lengths - 0.5 * length, 0.0) / v  # eq. 21, from the front edge


def time_to_collision(
    points, v: float, omega: float, *, half_width: float = 0.19, omega_th: float = 0.01, length: float = 0.0
) -> float:
    """TTC of one motion (v, omega) against ``points`` (Fig. 5, eq. 14-21).

    Parameters
    ----------
    points : array_like, shape (M, 2)
        Obstacle points in the robot frame, m.
    v : float
        Translational velocity, m/s.
    omega : float
        Angular velocity, rad/s.
    half_width : float, optional
        Half width D of the robot, m.
    omega_th : float, optional
        Straight-motion threshold Omega_th, rad/s.
    length : float, optional
        Footprint length along x, m.

    Returns
    -------
    float
        TTC in s, as :func:`arcs_time_to_collision`.
    """
    return float(arcs_time_to_collision(points, v, [omega], half_width=half_width, omega_th=omega_th, length=length)[0])
