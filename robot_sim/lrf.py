"""Simulated 2-D laser range finder: a ray caster vectorised over the (beam, obstacle) pairs
that can meet (segments culled by their angular extent, :func:`candidate_pairs`).

The sensor pose is the robot pose composed with the mount offset (``LrfParams.mount_*``).  Beam
angles are in the sensor frame, evenly spaced over the FOV centred on the sensor's x axis,
including both ends (1081 beams over 270 deg = 0.25 deg steps, like a Hokuyo UTM-30LX; a 360 deg
FOV does not repeat the end point).  A beam's range is the distance to the nearest intersection
with a world segment or circle, plus Gaussian noise N(0, noise_sigma^2) drawn from the generator
passed in (one draw per beam per scan, hit or not, so the noise stream does not depend on the
scene).  Beams with no hit, or whose (noisy) range is outside [range_min, range_max], are
dropped: a :class:`Scan` holds only valid returns, never zeros or infinities.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import LrfParams
from .world import World


@dataclass(frozen=True, eq=False)
class Scan:
    """Valid returns of one scan, in the sensor frame.

    Parameters
    ----------
    angles : numpy.ndarray
        (M,) beam angles, rad, ascending.
    ranges : numpy.ndarray
        (M,) ranges, m, within [range_min, range_max].
    index : numpy.ndarray
        (M,) beam numbers of the returns (int).
    """

    angles: np.ndarray
    ranges: np.ndarray
    index: np.ndarray

    def __len__(self) -> int:
        return int(self.ranges.size)


def beam_angles(params: LrfParams) -> np.ndarray:
    """All beam angles in the sensor frame, ascending (right to left).

    Parameters
    ----------
    params : LrfParams
        ``beams`` and ``fov_deg`` are used.

    Returns
    -------
    numpy.ndarray
        (beams,) angles, rad.
    """
    n = params.beams
    if n == 1:
        return np.zeros(1)
    fov = math.radians(params.fov_deg)
    if params.fov_deg >= 360.0:
        return -math.pi + fov * np.arange(n) / n
    return np.linspace(-0.5 * fov, 0.5 * fov, n)


def sensor_pose(pose, params: LrfParams) -> tuple[float, float, float]:
    """Global pose of the sensor: the robot pose composed with the mount offset.

    Parameters
    ----------
    pose : sequence of float
        Robot pose (x m, y m, theta rad) in Sigma_GL.
    params : LrfParams
        ``mount_x``, ``mount_y`` (m) and ``mount_yaw`` (rad) are used.

    Returns
    -------
    tuple of float
        Sensor pose (x m, y m, theta rad).
    """
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(th), math.sin(th)
    return (
        x + c * params.mount_x - s * params.mount_y,
        y + s * params.mount_x + c * params.mount_y,
        th + params.mount_yaw,
    )


# Angular slack of the culling (rad): far above the rounding of a hit test near a segment's end
# (~1e-16 rad), far below a beam step (4.4e-3 rad), so culling never drops a pair that hits.
CULL_MARGIN = 1e-6


def candidate_pairs(origin, directions: np.ndarray, segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ray, segment) pairs that can meet: the ray's direction lies within the segment's angular
    extent as seen from the origin, widened by :data:`CULL_MARGIN`.

    A segment seen from a point not on its line subtends less than pi: from the end-point
    bearings ``phi_a``, ``phi_b`` its extent is the shorter arc between them.  The rays are
    sorted by bearing once and each segment's arc (and its copies shifted by +-2 pi) is cut out
    of them with a binary search, so the dense test of :func:`ray_ranges` runs on about K x
    (walls behind one another) pairs instead of K x S.  A segment whose arc is near pi (the
    origin on or almost on it) keeps every ray.

    Parameters
    ----------
    origin : sequence of float
        Ray origin (x, y), m.
    directions : numpy.ndarray
        (K,) global ray directions, rad, in any order.
    segments : numpy.ndarray
        (S, 4) rows [ax, ay, bx, by], m.

    Returns
    -------
    rays, segs : numpy.ndarray
        (P,) ray and segment indices (int) of the candidate pairs; a pair may repeat.
    """
    two_pi = 2.0 * math.pi
    ox, oy = float(origin[0]), float(origin[1])
    ref = float(directions[0])
    rel = np.mod(directions - ref, two_pi)  # bearings in [0, 2 pi)
    order = rel.argsort(kind="stable")
    rel = rel[order]
    phi_a = np.arctan2(segments[:, 1] - oy, segments[:, 0] - ox)
    phi_b = np.arctan2(segments[:, 3] - oy, segments[:, 2] - ox)
    span = np.mod(phi_b - phi_a, two_pi)  # arc a -> b, CCW
    start = np.mod(np.where(span <= math.pi, phi_a, phi_b) - ref, two_pi)
    width = np.minimum(span, two_pi - span)  # the shorter arc
    everything = width > math.pi - CULL_MARGIN
    lo = np.where(everything, -1.0, start - CULL_MARGIN)
    hi = np.where(everything, two_pi + 1.0, start + width + CULL_MARGIN)
    shift = np.array([-two_pi, 0.0, two_pi])[:, None]  # arcs across the 0 / 2 pi seam
    first = rel.searchsorted((lo + shift).ravel(), side="left")
    count = rel.searchsorted((hi + shift).ravel(), side="right") - first
    segs = (np.arange(3 * segments.shape[0]) % segments.shape[0]).repeat(count)  # segment of each arc copy
    within = np.arange(segs.size) - (count.cumsum() - count).repeat(count)
    return order[first.repeat(count) + within], segs


def ray_ranges(origin, directions: np.ndarray, segments: np.ndarray, circles: np.ndarray) -> np.ndarray:
    """Distance along each ray to the first hit; inf if none.

    Segments: the pairs of :func:`candidate_pairs` (the others cannot meet); circles: all K x C
    pairs.  Hits at distance 0 (the origin on an obstacle) are not counted; a ray starting
    inside a circle hits its far side.  A ray ``o + t·d`` meets the segment ``a + u·(b − a)`` at
    ``t = (w × e)/(d × e)``, ``u = (w × d)/(d × e)`` with ``w = a − o``, ``e = b − a`` (a hit:
    t > 0, 0 <= u <= 1); a circle at the smaller positive root of
    ``t² + 2(d·w')t + |w'|² − r² = 0``, ``w' = o − c``.

    Parameters
    ----------
    origin : sequence of float
        Ray origin (x, y), m.
    directions : numpy.ndarray
        (K,) global ray directions, rad.
    segments : numpy.ndarray
        (S, 4) rows [ax, ay, bx, by], m.
    circles : numpy.ndarray
        (C, 3) rows [cx, cy, r], m.

    Returns
    -------
    numpy.ndarray
        (K,) distances, m (inf: no hit).
    """
    ox, oy = float(origin[0]), float(origin[1])
    dx = np.cos(directions)
    dy = np.sin(directions)
    best = np.full(directions.shape[0], np.inf)
    if segments.shape[0] and directions.shape[0]:
        k, j = candidate_pairs(origin, directions, segments)
        wx = segments[:, 0] - ox
        wy = segments[:, 1] - oy
        ex = segments[:, 2] - segments[:, 0]
        ey = segments[:, 3] - segments[:, 1]
        num_t = (wx * ey - wy * ex)[j]  # w x e           (P,)
        dxk, dyk, wx, wy, ex, ey = dx[k], dy[k], wx[j], wy[j], ex[j], ey[j]
        denom = dxk * ey - dyk * ex  # d x e           (P,)
        num_u = wx * dyk - wy * dxk  # w x d           (P,)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num_t / denom
            u = num_u / denom
        hit = (denom != 0.0) & (t > 0.0) & (u >= 0.0) & (u <= 1.0)
        np.minimum.at(best, k[hit], t[hit])
    if circles.shape[0]:
        wx = ox - circles[:, 0]
        wy = oy - circles[:, 1]
        c = wx * wx + wy * wy - circles[:, 2] ** 2  # (C,)
        b = dx[:, None] * wx + dy[:, None] * wy  # d . w           (K, C)
        disc = b * b - c
        with np.errstate(invalid="ignore"):
            sq = np.sqrt(disc)
        t1 = -b - sq
        t2 = -b + sq
        t = np.where(t1 > 0.0, t1, np.where(t2 > 0.0, t2, np.inf))
        t = np.where(disc >= 0.0, t, np.inf)
        best = np.minimum(best, t.min(axis=1))
    return best


def cast(
    world: World, pose_xytheta, params: LrfParams, rng: np.random.Generator | None, angles: np.ndarray | None = None
) -> Scan:
    """One scan of ``world`` from a robot pose; see the module doc.

    Parameters
    ----------
    world : World
        The obstacles.
    pose_xytheta : sequence of float
        Robot pose (x m, y m, theta rad) in Sigma_GL.
    params : LrfParams
        The scanner; ``params.compiled`` casts with :func:`robot_sim.lrf_numba.ray_ranges`
        (bit-identical) when numba imports.
    rng : numpy.random.Generator or None
        Draws the range noise, one N(0, noise_sigma²) value per beam; None only when
        ``params.noise_sigma == 0``.
    angles : numpy.ndarray, optional
        (beams,) ``beam_angles(params)``, rad, when the caller computed them once for many
        scans (None: computed here).

    Returns
    -------
    Scan
        The valid returns (M <= beams).
    """
    if angles is None:
        angles = beam_angles(params)
    sx, sy, sth = sensor_pose(pose_xytheta, params)
    ranges = caster(params)((sx, sy), sth + angles, world.segments, world.circles)
    if params.noise_sigma > 0.0:
        if rng is None:
            raise ValueError("cast: an rng is required when noise_sigma > 0")
        ranges = ranges + rng.normal(0.0, params.noise_sigma, ranges.shape[0])
    valid = ranges >= params.range_min
    valid &= ranges <= params.range_max
    keep = valid.nonzero()[0]
    return Scan(angles=angles[keep], ranges=ranges[keep], index=keep)


def caster(params: LrfParams):
    """The ray caster :func:`cast` uses: :func:`robot_sim.lrf_numba.ray_ranges` when
    ``params.compiled`` and numba imports, else :func:`ray_ranges` (the same signature).

    Parameters
    ----------
    params : LrfParams
        ``compiled`` is used.

    Returns
    -------
    callable
        ``(origin, directions, segments, circles) -> (K,) ranges``.
    """
    if params.compiled:
        from . import lrf_numba  # imports this module: not at the top

        if lrf_numba.available():
            return lrf_numba.ray_ranges
    return ray_ranges


def make_rng(params: LrfParams) -> np.random.Generator:
    """The noise generator for a run.

    Parameters
    ----------
    params : LrfParams
        ``seed`` is used.

    Returns
    -------
    numpy.random.Generator
        Seeded from ``params.seed``.
    """
    return np.random.default_rng(params.seed)


def scan_to_points(angles, ranges, mount_x: float = 0.0, mount_y: float = 0.0, mount_yaw: float = 0.0) -> np.ndarray:
    """Sensor-frame returns -> points in the robot frame Sigma_LC (x forward, y left).

    Parameters
    ----------
    angles : array_like
        (M,) beam angles in the sensor frame, rad.
    ranges : array_like
        (M,) ranges, m.
    mount_x, mount_y : float, optional
        Sensor position in the robot frame, m.
    mount_yaw : float, optional
        Sensor yaw in the robot frame, rad.

    Returns
    -------
    numpy.ndarray
        (M, 2) points [x, y], m.
    """
    r = np.asarray(ranges, dtype=float)
    a = np.asarray(angles, dtype=float) + mount_yaw
    return np.column_stack([mount_x + r * np.cos(a), mount_y + r * np.sin(a)])
