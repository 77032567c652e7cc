"""Simulated 2-D laser range finder: a ray caster vectorised over beams x obstacles.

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
from bisect import bisect_left, bisect_right
from dataclasses import dataclass

import numpy as np

from .params import LrfParams
from .world import World


@dataclass(frozen=True, eq=False)
class Scan:
    """Valid returns of one scan, sensor frame: angles [rad], ranges [m], index = beam numbers."""

    angles: np.ndarray
    ranges: np.ndarray
    index: np.ndarray

    def __len__(self) -> int:
        return int(self.ranges.size)


def beam_angles(params: LrfParams) -> np.ndarray:
    """All beam angles (beams,) in the sensor frame [rad], ascending (right to left)."""
    n = params.beams
    if n == 1:
        return np.zeros(1)
    fov = math.radians(params.fov_deg)
    if params.fov_deg >= 360.0:
        return -math.pi + fov * np.arange(n) / n
    return np.linspace(-0.5 * fov, 0.5 * fov, n)


def sensor_pose(pose, params: LrfParams) -> tuple[float, float, float]:
    """Global pose of the sensor: the robot pose (x, y, theta) composed with the mount offset."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(th), math.sin(th)
    return (x + c * params.mount_x - s * params.mount_y,
            y + s * params.mount_x + c * params.mount_y,
            th + params.mount_yaw)


def ray_ranges(origin, directions: np.ndarray, segments: np.ndarray,
               circles: np.ndarray) -> np.ndarray:
    """Distance along each ray (global direction angles, (K,)) to the first hit; inf if none.

    Vectorised over all K rays x S segments and K rays x C circles.  Hits at distance 0 (the
    origin on an obstacle) are not counted; a ray starting inside a circle hits its far side.
    """
    ox, oy = float(origin[0]), float(origin[1])
    dx = np.cos(directions)[:, None]
    dy = np.sin(directions)[:, None]
    best = np.full(directions.shape[0], np.inf)
    if segments.shape[0]:
        wx = segments[:, 0] - ox
        wy = segments[:, 1] - oy
        ex = segments[:, 2] - segments[:, 0]
        ey = segments[:, 3] - segments[:, 1]
        denom = dx * ey - dy * ex                      # d x e           (K, S)
        num_t = wx * ey - wy * ex                      # w x e           (S,)
        num_u = wx * dy - wy * dx                      # w x d           (K, S)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num_t / denom
            u = num_u / denom
        hit = (denom != 0.0) & (t > 0.0) & (u >= 0.0) & (u <= 1.0)
        best = np.minimum(best, np.where(hit, t, np.inf).min(axis=1))
    if circles.shape[0]:
        wx = ox - circles[:, 0]
        wy = oy - circles[:, 1]
        c = wx * wx + wy * wy - circles[:, 2] ** 2     # (C,)
        b = dx * wx + dy * wy                          # d . w           (K, C)
        disc = b * b - c
        with np.errstate(invalid="ignore"):
            sq = np.sqrt(disc)
        t1 = -b - sq
        t2 = -b + sq
        t = np.where(t1 > 0.0, t1, np.where(t2 > 0.0, t2, np.inf))
        t = np.where(disc >= 0.0, t, np.inf)
        best = np.minimum(best, t.min(axis=1))
    return best


def cast(world: World, pose_xytheta, params: LrfParams,
         rng: np.random.Generator | None) -> Scan:
    """One scan of ``world`` from robot pose (x, y, theta) in Sigma_GL; see the module doc.

    ``rng`` draws the range noise; it may be None only when ``params.noise_sigma == 0``.
    """
    angles = _beam_angles_cached(params)
    sx, sy, sth = sensor_pose(pose_xytheta, params)
    ranges = _cast_ranges((sx, sy), sth, angles, world.segments, world.circles)
    if params.noise_sigma > 0.0:
        if rng is None:
            raise ValueError("cast: an rng is required when noise_sigma > 0")
        ranges = ranges + rng.normal(0.0, params.noise_sigma, ranges.shape[0])
    valid = ranges >= params.range_min
    valid &= ranges <= params.range_max
    keep = valid.nonzero()[0]  # np.flatnonzero without its Python wrapper
    if keep.shape[0] == ranges.shape[0]:  # every beam returned: angles[keep], ranges[keep] without the gathers
        return Scan(angles=angles.copy(), ranges=ranges, index=keep)
    return Scan(angles=angles[keep], ranges=ranges[keep], index=keep)


# ---- fast path of cast(): only (beam, obstacle) pairs that can hit ------------------------------
# An obstacle seen from the sensor subtends an angular wedge (a segment: between its end points;
# a circle: its tangent cone).  Only the beams inside the wedge (plus _WEDGE_MARGIN on each side)
# are tested, with exactly the arithmetic of ray_ranges() on exactly the same operands, so every
# range is bit-identical to ray_ranges(); a beam outside the wedge cannot pass ray_ranges' hit
# test (its u, or its discriminant, is off by far more than rounding).  Ill-conditioned cases
# test every beam: the sensor within _NEAR_M of a segment's line or of a circle, or a wedge of
# almost pi.  Few circles are cast exactly as in ray_ranges (the pair bookkeeping costs more).
_WEDGE_MARGIN = 1e-6  # rad; float error of the wedge angles is ~1e-15 rad at these distances
_max_reduce = np.maximum.reduce


def _const(x: float) -> np.ndarray:
    """A read-only 0-d float64 array: as an operand of a float64 array operation it gives the
    same result as the Python float, without numpy's per-call conversion of a Python scalar."""
    a = np.array(x, dtype=np.float64)
    a.flags.writeable = False
    return a


_ZERO, _ONE, _INF = _const(0.0), _const(1.0), _const(math.inf)
_NEAR_M = 1e-3  # m
_WIDE = math.pi - 1e-3  # rad
_angles_cache: dict = {}


def _beam_angles_cached(params: LrfParams) -> np.ndarray:
    key = (params.beams, params.fov_deg)
    a = _angles_cache.get(key)
    if a is None:
        a = beam_angles(params)
        a.flags.writeable = False
        if len(_angles_cache) > 64:
            _angles_cache.clear()
        _angles_cache[key] = a
    return a


_ext_cache: list = [None, None]  # [angles array, extension] of the last call


def _extended(angles: np.ndarray):
    """(angles - 2 pi ++ angles ++ angles + 2 pi as a list, beam index of each, the same angles
    as an array) for wrap-free interval search, or None when the angles are not sorted within
    [-pi, pi] (then the plain caster is used).  Sorted angles in [-pi, pi] give a sorted
    extension (rounding is monotone), where np.searchsorted finds what bisect finds."""
    if _ext_cache[0] is angles:
        return _ext_cache[1]
    K = angles.shape[0]
    ok = K >= 2 and bool(np.all(angles[1:] >= angles[:-1])) and angles[0] >= -math.pi and angles[-1] <= math.pi
    out = None
    if ok:
        two_pi = 2.0 * math.pi
        ext = np.concatenate([angles - two_pi, angles, angles + two_pi])
        ext.flags.writeable = False
        out = (ext.tolist(), np.tile(np.arange(K), 3), ext)
    if not angles.flags.writeable:  # only a read-only array can be recognised again by identity
        _ext_cache[0], _ext_cache[1] = angles, out
    return out


_seg_cache: list = [None, None]  # [segments array, derived arrays] of the last call


def _segment_terms(segments: np.ndarray):
    """Per-world constants of the segments: ex, ey and the near-line thresholds (a list)."""
    if _seg_cache[0] is segments:
        return _seg_cache[1]
    ex = segments[:, 2] - segments[:, 0]
    ey = segments[:, 3] - segments[:, 1]
    out = (ex, ey, ((ex * ex + ey * ey) * (_NEAR_M * _NEAR_M)).tolist())
    if not segments.flags.writeable:
        _seg_cache[0], _seg_cache[1] = segments, out
    return out


_arange_cache: dict = {}


def _segment_index(n: int) -> np.ndarray:
    """np.arange(n), read-only, cached."""
    a = _arange_cache.get(n)
    if a is None:
        a = np.arange(n)
        a.flags.writeable = False
        if len(_arange_cache) > 64:
            _arange_cache.clear()
        _arange_cache[n] = a
    return a


_circ_cache: list = [None, None]


def _circle_rows(circles: np.ndarray) -> list:
    """The circles as a list of (cx, cy, r) floats (cached for a read-only array)."""
    if _circ_cache[0] is circles:
        return _circ_cache[1]
    rows = [tuple(r) for r in circles.tolist()]
    if not circles.flags.writeable:
        _circ_cache[0], _circ_cache[1] = circles, rows
    return rows


_dir_cache: list = [None]  # (sth, sign of sth, angles, cos, sin) of the last call


def _directions(sth: float, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(cos, sin) of the global beam directions ``sth + angles`` (read-only); the last ones are
    reused while the sensor heading stays the same (a robot driving straight)."""
    c = _dir_cache[0]
    sign = math.copysign(1.0, sth)
    if c is not None and c[0] == sth and c[1] == sign and c[2] is angles:
        return c[3], c[4]
    directions = sth + angles
    cos_d = np.cos(directions)
    sin_d = np.sin(directions)
    cos_d.flags.writeable = sin_d.flags.writeable = False
    if not angles.flags.writeable:  # only a read-only array can be recognised again by identity
        _dir_cache[0] = (sth, sign, angles, cos_d, sin_d)
    return cos_d, sin_d


def _beam_range(ext_list: list, K: int, lo: float, width: float, full: bool) -> tuple[int, int]:
    """[first, last) in the extended beam list of the beams whose angle lies in the wedge
    [lo, lo + width] (+- margin) modulo 2 pi; ``lo`` relative to the sensor heading in
    [-pi, pi], ``width`` < pi.  Every beam once for ``full``."""
    if full:
        return K, 2 * K
    s0 = lo - _WEDGE_MARGIN
    return bisect_left(ext_list, s0), bisect_right(ext_list, s0 + width + 2.0 * _WEDGE_MARGIN)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _cast_ranges(origin, sth: float, angles: np.ndarray, segments: np.ndarray,
                 circles: np.ndarray) -> np.ndarray:
    """``ray_ranges(origin, sth + angles, segments, circles)``, bit for bit, testing only the
    (beam, obstacle) pairs that can hit.  ``angles``: sensor-frame beam angles."""
    ext = _extended(angles)
    ox, oy = float(origin[0]), float(origin[1])
    if ext is None or not (math.isfinite(ox) and math.isfinite(oy) and math.isfinite(sth)):
        return ray_ranges(origin, sth + angles, segments, circles)
    ext_list, ext_beam, ext_arr = ext
    K = angles.shape[0]
    cos_d, sin_d = _directions(sth, angles)
    best = np.empty(K)
    best.fill(np.inf)  # np.full(K, inf) without its Python wrapper
    with np.errstate(divide="ignore", invalid="ignore"):
        S = segments.shape[0]
        if S:
            ex, ey, near2 = _segment_terms(segments)
            w = segments - (ox, oy, ox, oy)  # columns: wx, wy (end a), then end b
            wx = w[:, 0]
            wy = w[:, 1]
            num_t_s = wx * ey - wy * ex
            ang = np.arctan2(w[:, 1::2], w[:, 0::2]).tolist()
            pi, two_pi, margin, wide = math.pi, 2.0 * math.pi, _WEDGE_MARGIN, _WIDE
            lo, hi, every = [], [], []
            for j, ((aa, ab), nt, n2) in enumerate(zip(ang, num_t_s.tolist(), near2)):
                # wedge between the end points, relative to the sensor heading
                delta = (ab - aa + pi) % two_pi - pi
                width = delta if delta >= 0.0 else -delta
                if nt * nt >= n2 and width < wide:
                    s0 = (aa - sth + (delta if delta < 0.0 else 0.0) + pi) % two_pi - pi - margin
                    lo.append(s0)
                    hi.append(s0 + width + 2.0 * margin)
                else:  # within _NEAR_M of the segment's line, or a wide wedge: every beam
                    lo.append(0.0)
                    hi.append(0.0)
                    every.append(j)
            # [first, last) in the extended list: bisect_left(ext, lo), bisect_right(ext, hi),
            # all segments in one search each
            firsts = ext_arr.searchsorted(lo, "left").tolist()
            lasts = ext_arr.searchsorted(hi, "right").tolist()
            for j in every:
                firsts[j], lasts[j] = K, 2 * K
            counts = [last - first for first, last in zip(firsts, lasts)]
            bk = np.concatenate([ext_beam[first:last] for first, last in zip(firsts, lasts)])
            if bk.shape[0]:
                si = _segment_index(S).repeat(np.array(counts))  # np.repeat(np.arange(S), counts)
                dx = cos_d.take(bk)
                dy = sin_d.take(bk)
                denom = dx * ey.take(si) - dy * ex.take(si)
                t = num_t_s.take(si) / denom
                u = (wx.take(si) * dy - wy.take(si) * dx) / denom
                # ray_ranges also asks denom != 0; 0 <= u <= 1 implies it (x / 0 is inf or nan)
                hit = t > _ZERO
                hit &= u >= _ZERO
                hit &= u <= _ONE
                np.minimum.at(best, bk, np.where(hit, t, _INF))
        if circles.shape[0]:  # ray_ranges' circle arithmetic, one circle and its beams at a time
            for cx, cy, rad in _circle_rows(circles):
                wx = ox - cx
                wy = oy - cy
                c = wx * wx + wy * wy - rad * rad  # as numpy: (wx*wx + wy*wy) - r**2, r**2 = r*r
                rad = abs(rad)
                rho = math.hypot(wx, wy)
                outside = rho - rad >= _NEAR_M
                if not outside:
                    first, last = K, 2 * K
                else:
                    half = math.asin(min(rad / rho, 1.0))
                    first, last = _beam_range(ext_list, K, _wrap(math.atan2(-wy, -wx) - half - sth), 2.0 * half,
                                              not (2.0 * half < _WIDE))
                # the range is contiguous in the extended list: at most two runs of beams
                split = (first // K + 1) * K
                runs = [(f % K, f % K + (l - f)) for f, l in ((first, min(last, split)), (split, last)) if l > f]
                if outside:
                    # Hidden behind nearer obstacles: from outside, no ray meets the circle before
                    # rho - rad (computed within ~1e-7 rho of it even for grazing rays), so when
                    # every beam of the wedge already has a nearer hit the circle changes nothing.
                    hidden = rho - rad - 1e-6 * (rho + rad) - 1e-9
                    for k0, k1 in runs:
                        if not _max_reduce(best[k0:k1]) < hidden:
                            break
                    else:
                        continue
                for k0, k1 in runs:
                    nb = cos_d[k0:k1] * wx
                    nb += sin_d[k0:k1] * wy  # b = dx * wx + dy * wy
                    disc = nb * nb - c
                    sq = np.sqrt(disc)  # nan where disc < 0: both tests below fail, as ray_ranges' mask
                    np.negative(nb, out=nb)  # -b
                    t1 = nb - sq
                    t2 = nb + sq
                    t = np.where(t1 > _ZERO, t1, np.where(t2 > _ZERO, t2, _INF))
                    np.minimum(best[k0:k1], t, out=best[k0:k1])
    return best


def make_rng(params: LrfParams) -> np.random.Generator:
    """The noise generator for a run, seeded from ``params.seed``."""
    return np.random.default_rng(params.seed)


def scan_to_points(angles, ranges, mount_x: float = 0.0, mount_y: float = 0.0,
                   mount_yaw: float = 0.0) -> np.ndarray:
    """Sensor-frame returns -> (M, 2) points in the robot frame Sigma_LC (x forward, y left)."""
    r = np.asarray(ranges, dtype=float)
    trig = _beam_trig(angles, mount_yaw) if r.ndim == 1 else None
    if trig is not None and trig[0].shape == r.shape:
        cos_a, sin_a = trig
    else:
        a = np.asarray(angles, dtype=float) + mount_yaw
        if not (a.ndim <= 1 and r.ndim <= 1 and a.shape == r.shape):  # unusual shapes: the general (broadcasting) form
            return np.column_stack([mount_x + r * np.cos(a), mount_y + r * np.sin(a)])
        cos_a, sin_a = np.cos(a), np.sin(a)
    out = np.empty((r.shape[0] if r.ndim else 1, 2))
    np.multiply(r, cos_a, out=out[:, 0])
    out[:, 0] += mount_x
    np.multiply(r, sin_a, out=out[:, 1])
    out[:, 1] += mount_y
    return out


# Consecutive scans usually return the same beams, so the same angle array: its cos and sin
# (of ``float64(angles) + mount_yaw``, exactly as computed above) are kept for the last angle
# array seen, recognised by its bytes, dtype and the mount yaw (with the sign of a zero yaw).
_trig_cache: list = [None]  # (angle bytes, dtype, yaw, sign of yaw, cos, sin)


def _beam_trig(angles, mount_yaw):
    """(cos, sin) of ``float64(angles) + mount_yaw`` for a 1-D angle array (read-only arrays,
    cached for the last angles), or None for other input."""
    if type(angles) is not np.ndarray or angles.ndim != 1 or angles.dtype.kind not in "fiu" or type(mount_yaw) is not float:
        return None
    key = angles.tobytes()
    c = _trig_cache[0]
    sign = math.copysign(1.0, mount_yaw)
    if c is not None and c[0] == key and c[1] == angles.dtype and c[2] == mount_yaw and c[3] == sign:
        return c[4], c[5]
    a = np.asarray(angles, dtype=float) + mount_yaw
    cos_a, sin_a = np.cos(a), np.sin(a)
    cos_a.flags.writeable = sin_a.flags.writeable = False
    _trig_cache[0] = (key, angles.dtype, mount_yaw, sign, cos_a, sin_a)
    return cos_a, sin_a
