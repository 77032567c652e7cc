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
import threading

import numpy as np

TWO_PI = 2.0 * math.pi


def _const(x: float) -> np.ndarray:
    """A read-only 0-d float64 array: as an operand of a float64 array operation it gives the
    same result as the Python float, without numpy's per-call conversion of a Python scalar."""
    a = np.array(x, dtype=np.float64)
    a.flags.writeable = False
    return a


_ZERO, _INF, _HALF_PI, _TWO_PI = _const(0.0), _const(math.inf), _const(0.5 * math.pi), _const(TWO_PI)


def as_points(points) -> np.ndarray:
    """Return ``points`` as a float (M, 2) array; raise ValueError naming the problem."""
    pts = np.asarray(points, dtype=float)
    if pts.size == 0:
        return pts.reshape(0, 2)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must be an (M, 2) array, got shape {pts.shape}")
    if not np.logical_and.reduce(np.isfinite(pts), axis=None):  # np.all without its Python wrapper
        raise ValueError("points must be finite (drop no-return beams before calling)")
    return pts


def footprint_touched(points: np.ndarray, half_width: float, length: float) -> bool:
    """True when some point lies inside or on the footprint rectangle."""
    if points.shape[0] == 0:
        return False
    return _touched(points[:, 0], points[:, 1], half_width, length)


def straight_path_length(points: np.ndarray, half_width: float) -> float:
    """Eq. 14-16: l = min x over the points in the band |y| < D ahead of the robot (x > 0)."""
    return _straight(points[:, 0], points[:, 1], half_width)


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
    px, py = _columns(points)
    return _arc_lengths(px, py, np.asarray(radii, dtype=float)[:, None], half_width)


# ---- implementation on contiguous coordinate columns ------------------------------------------
# The public functions above and below evaluate exactly these formulas.  Speed-ups that keep
# every result bit-identical to evaluating them on all N x M (arc, point) pairs:
# * x and y are contiguous copies of the point columns (numpy's broadcast loops are much
#   faster on them than on the strided columns of an (M, 2) array);
# * the annulus test runs on all pairs, the angle (atan2, mod) only on the pairs inside it;
# * with a finite max_length, pairs whose point is provably out of range are skipped (see
#   _arcs_ttc);
# * the points are validated once per scan (PreparedPoints) when several TTCs are wanted;
# * reductions and index searches call the ufunc / ndarray methods directly (ufunc.reduce for
#   .min() / .any(), a.nonzero()[0] for np.flatnonzero, a.take(a.nonzero()[0]) for a[mask]):
#   the same results without numpy's Python-level wrappers, which cost as much as the work on
#   these array sizes.
def _columns(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cols = points.T.copy()  # both columns, each contiguous, in one copy
    return cols[0], cols[1]


def _touched(px: np.ndarray, py: np.ndarray, half_width: float, length: float) -> bool:
    if px.shape[0] == 0:
        return False
    inside = np.abs(px) <= 0.5 * length
    inside &= np.abs(py) <= half_width
    return bool(np.logical_or.reduce(inside))


def _straight(px: np.ndarray, py: np.ndarray, half_width: float) -> float:
    if px.shape[0] == 0:
        return math.inf
    # min of x over the band (points are finite, so inf means an empty band)
    band = np.abs(py) < half_width
    band &= px > _ZERO
    return float(np.minimum.reduce(np.where(band, px, _INF)))


def _swept_angles(sgn, ymr_s: np.ndarray, px_s: np.ndarray) -> np.ndarray:
    """theta = (sign(r) * atan2(y - r, x) + pi/2) mod 2 pi for swept pairs.

    The sum lies in [-pi/2, 3pi/2] and is never -0.0, where numpy's float mod is exactly
    ``sum + 2 pi if sum < 0 else sum`` (fmod is exact there): that form is used.
    """
    theta = sgn * np.arctan2(ymr_s, px_s)
    theta += _HALF_PI  # (0-d constants: see _const)
    np.add(theta, _TWO_PI, out=theta, where=theta < _ZERO)
    return theta


def _arc_lengths(px: np.ndarray, py: np.ndarray, r: np.ndarray, half_width: float, reach=None,
                 px2=None, dist2=None, x_min=None, pair_reach: bool = True) -> np.ndarray:
    """Centre-path lengths for radii ``r`` (N, 1).  ``reach`` (N,) or None: a point farther
    than ``reach[i]`` from the robot centre is skipped for arc i; ``x_min`` or None: points
    with x < x_min are skipped for every arc (the caller guarantees that such points cannot
    be the first one within an arc's range).  ``px2`` = px * px and ``dist2`` = px * px +
    py * py may be passed in (precomputed).

    ``pair_reach=False`` skips the per-arc reach test (points beyond every reach are still
    skipped): an arc's length is then the same whenever it is within the arc's limit (a swept
    point beyond reach[i] is farther along arc i than any point within its limit, so it is never
    the first one when such a point exists) and stays beyond the limit otherwise, which is all
    the TTC reads.  The caller allows it only for |r| <= _PAIR_REACH_FREE_R, where the 1e-9
    margins of the reach cover the rounding of the computed length (~1e-15 |r|)."""
    n = r.shape[0]
    if px2 is None:
        px2 = px * px
    if reach is not None:
        if dist2 is None:
            dist2 = px2 + py * py
        reach2 = reach * reach
        near = dist2 <= np.maximum.reduce(reach2, initial=-np.inf)
        if x_min is not None:
            near &= px >= x_min
        keep = near.nonzero()[0]
        if keep.shape[0] != near.shape[0]:
            px, py, px2 = px.take(keep), py.take(keep), px2.take(keep)
            dist2 = dist2.take(keep) if pair_reach else None
    pair_reach2 = reach2 if reach is not None and pair_reach else None
    m = px.shape[0]
    if n > 1 and n * m > _PAIR_BLOCK:
        # The arcs are independent: evaluated in blocks of arcs whose (arc, point) temporaries
        # stay in the CPU cache (and in reused work arrays, see _Scratch), the same numbers come
        # out (every operation is per pair or per arc), faster once N x M outgrows the cache.
        blocks = -(-n * m // _PAIR_BLOCK)  # ceil: even blocks, no small remainder
        rows = -(-n // blocks)
        return np.concatenate([
            _swept_lengths(px, py, px2, dist2, r[i:i + rows], half_width,
                           None if pair_reach2 is None else pair_reach2[i:i + rows])
            for i in range(0, n, rows)])
    return _swept_lengths(px, py, px2, dist2, r, half_width, pair_reach2)


_PAIR_BLOCK = 65536  # (arc, point) pairs per block of _arc_lengths: 512 KiB per float64 temporary


class _Scratch(threading.local):
    """Per-thread work arrays for the (arc, point) temporaries of _swept_lengths, reused from
    call to call, for blocks of at least _SCRATCH_MIN pairs.  Fresh temporaries this large come
    from the OS page by page (a minor page fault per 4 KiB, each time the allocator has mapped
    them anew or trimmed its heap), which costs more than the arithmetic; reused ones stay
    mapped and in cache.  Bounded by the block size (about 1.2 MB per thread; more only for a
    single arc over more than _PAIR_BLOCK points)."""

    def __init__(self):
        self.size = 0
        self.arrays = (np.empty(0), np.empty(0), np.empty(0, dtype=bool), np.empty(0, dtype=bool))

    def views(self, n: int, m: int):
        """Two float64 and two bool (n, m) arrays (uninitialised)."""
        k = n * m
        if k > self.size:
            self.arrays = (np.empty(k), np.empty(k), np.empty(k, dtype=bool), np.empty(k, dtype=bool))
            self.size = k
        f1, f2, b1, b2 = self.arrays
        shape = (n, m)
        return f1[:k].reshape(shape), f2[:k].reshape(shape), b1[:k].reshape(shape), b2[:k].reshape(shape)


_SCRATCH = _Scratch()
_SCRATCH_MIN = 16384  # pairs: from 128 KiB per float64 temporary on (glibc's initial mmap threshold)


def _swept_lengths(px, py, px2, dist2, r, half_width, reach2) -> np.ndarray:
    """The (arc, point) pair part of :func:`_arc_lengths` for radii ``r`` (n, 1); ``reach2``
    (n,) or None: the per-arc reach test on ``dist2``.  (The same ufuncs as the expressions in
    the comments, written into reused work arrays.)"""
    n, m = r.shape[0], px.shape[0]
    # small temporaries come from the heap anyway (out=None: numpy allocates, as before)
    f1, f2, b1, b2 = _SCRATCH.views(n, m) if n * m >= _SCRATCH_MIN else (None, None, None, None)
    ymr = np.subtract(py, r, out=f1)  # (N, M): y - r
    d2 = np.multiply(ymr, ymr, out=f2)  # ymr * ymr (numpy's ymr ** 2 is this square)
    d2 += px2  # x * x + (y - r) ** 2
    abs_r = np.abs(r)
    inner = np.maximum(abs_r - half_width, 0.0)
    swept = np.greater(d2, inner * inner, out=b1)  # d2 > inner ** 2
    swept &= np.less(d2, (abs_r + half_width) ** 2, out=b2)
    if reach2 is not None:
        swept &= np.less_equal(dist2, reach2[:, None], out=b2)
    idx = swept.ravel().nonzero()[0]
    theta_min = np.empty(n)
    theta_min.fill(np.inf)  # np.full(n, inf) without its Python wrapper
    if idx.size:
        ai = idx // m
        theta = _swept_angles(np.sign(r[:, 0]).take(ai), ymr.ravel().take(idx), px.take(idx - ai * m))
        np.minimum.at(theta_min, ai, theta)
    return abs_r[:, 0] * theta_min


def _arc_length_one(prep: "PreparedPoints", r: float, half_width: float) -> float:
    """``float(_arc_lengths(px, py, [[r]], half_width)[0])`` for one arc, on 1-D arrays."""
    ymr = prep.py - r
    d2 = ymr * ymr
    d2 += prep.px2()
    abs_r = abs(r)
    inner = max(abs_r - half_width, 0.0)
    outer = abs_r + half_width
    swept = d2 > inner * inner
    swept &= d2 < outer * outer
    idx = swept.nonzero()[0]
    if not idx.size:
        return abs_r * math.inf
    sgn = 1.0 if r > 0.0 else -1.0 if r < 0.0 else float(np.sign(r))
    return abs_r * float(np.minimum.reduce(_swept_angles(sgn, ymr.take(idx), prep.px.take(idx))))


class PreparedPoints:
    """Scan points validated once (:func:`as_points`) and split into contiguous columns, for
    several TTC evaluations against the same scan (the proposed assist does two per scan)."""

    __slots__ = ("points", "px", "py", "_touched", "_px2", "_dist2")

    def __init__(self, points):
        self.points = as_points(points)
        self.px, self.py = _columns(self.points)
        self._touched: dict = {}
        self._px2 = self._dist2 = None

    def __len__(self) -> int:
        return self.px.shape[0]

    def touched(self, half_width: float, length: float) -> bool:
        key = (half_width, length)
        t = self._touched.get(key)
        if t is None:
            # A point in the rectangle |x| <= L/2, |y| <= D has x*x + y*y <= (L/2)^2 + D^2 in
            # floats too (rounding is monotone), so when every point is farther (one reduction
            # over dist2, which the arcs use anyway) none touches; otherwise the rectangle test.
            hl = 0.5 * length
            if len(self) and np.minimum.reduce(self.dist2()) > hl * hl + half_width * half_width:
                t = False
            else:
                t = _touched(self.px, self.py, half_width, length)
            self._touched[key] = t
        return t

    def px2(self) -> np.ndarray:
        if self._px2 is None:
            self._px2 = self.px * self.px
        return self._px2

    def dist2(self) -> np.ndarray:
        if self._dist2 is None:
            self._dist2 = self.px2() + self.py * self.py
        return self._dist2


def _arcs_ttc(prep: PreparedPoints, v: float, omegas: np.ndarray, half_width: float, omega_th: float,
              length: float, max_length) -> np.ndarray:
    """:func:`arcs_time_to_collision` on prepared points; ``omegas`` a float array."""
    n = omegas.shape[0]
    if not v > 0.0 or len(prep) == 0:
        return np.full(omegas.shape, math.inf)
    if prep.touched(half_width, length):
        return np.zeros(omegas.shape)
    limit = np.asarray(max_length, dtype=float)
    if limit.ndim == 0:
        limit = np.full(omegas.shape, limit)
    elif limit.shape != omegas.shape:
        limit = np.broadcast_to(limit, omegas.shape)
    if n > 64:  # the array form
        return _arcs_ttc_arrays(prep, v, omegas, half_width, omega_th, length, limit)
    # Per-arc bookkeeping with Python floats (the same IEEE double operations as the array
    # form below, fewer numpy calls for the usual few tens of arcs).  One pass gathers the
    # arcs, their radii (eq. 17), limits, reaches and the "behind" bound: a point with x below
    # it cannot be the first point within range of any arc.  A point in arc i's annulus at swept
    # angle theta lies at x = rho sin theta, rho < |r| + D; within range means theta <= limit/|r|
    # =: T (plus a 1e-9 margin), so x >= (|r| + D) * min(sin over [0, T]): 0 for T <= pi (the
    # candidate arcs reach exactly T = 2 |theta_i| <= pi), sin T up to 3 pi / 2; no bound beyond
    # that, or when a limit is infinite.
    oms = omegas.tolist()
    lims = limit.tolist()
    vf = float(v)
    lengths = [math.inf] * n
    straight, arcs, radii, lim, reach = [], [], [], [], []
    any_finite = False
    behind = True  # the bound exists (every limit finite, T < 3 pi / 2)
    lowest = 0.0
    isfinite, pi, sin = math.isfinite, math.pi, math.sin
    for i, w in enumerate(oms):
        # Step 1-1: |omega| < Omega_th is straight motion (Step 1-2A), otherwise an arc (1-2B).
        if abs(w) < omega_th:
            straight.append(i)
            continue
        r = vf / w  # eq. 17
        x = lims[i]
        arcs.append(i)
        radii.append(r)
        lim.append(x)
        if isfinite(x):
            any_finite = True
            reach.append((x + half_width) * (1.0 + 1e-9) + 1e-9)
            if behind:
                ar = abs(r)
                if not ar > 0.0:
                    behind = False
                else:
                    t = x / ar * (1.0 + 1e-9) + 1e-9
                    if t >= 1.5 * pi:
                        behind = False
                    elif t > pi:
                        lowest = min(lowest, (ar + half_width) * sin(t))
        else:
            reach.append(math.inf)
            behind = False
    if straight:
        sl = _straight(prep.px, prep.py, half_width)
        for i in straight:
            lengths[i] = sl
    if arcs:
        # A point in arc i's annulus whose centre-path length l is within the arc's limit lies
        # within l + D of the robot centre (|P| <= l for the centre-path point P at the same
        # angle, |Q - P| < D), so farther points are skipped for that arc: the result is the
        # same (a 1e-9 relative margin covers rounding).
        if any_finite:
            r_max = max(map(abs, radii))
            x_min = lowest - (1e-6 * (r_max + half_width) + 1e-12) if behind else None
            rows = _arc_lengths(prep.px, prep.py, np.array(radii)[:, None], half_width, np.array(reach),
                                prep.px2(), prep.dist2(), x_min, pair_reach=not r_max <= _PAIR_REACH_FREE_R).tolist()
        else:
            rows = _arc_lengths(prep.px, prep.py, np.array(radii)[:, None], half_width, None, prep.px2()).tolist()
        for i, l in zip(arcs, rows):
            lengths[i] = l
    out = [math.inf] * n
    half_len = 0.5 * length
    for i, l in enumerate(lengths):
        if l <= lims[i] and isfinite(l):
            # Eq. 21, from the front edge of the footprint (length/2 ahead of the centre).
            out[i] = max(l - half_len, 0.0) / vf
    return np.array(out, dtype=float).reshape(omegas.shape)


_PAIR_REACH_FREE_R = 1e4  # m; see _arc_lengths(pair_reach=False)


def _arcs_ttc_arrays(prep, v, omegas, half_width, omega_th, length, limit) -> np.ndarray:
    ttc = np.full(omegas.shape, math.inf)
    straight = np.abs(omegas) < omega_th
    lengths = np.full(omegas.shape, math.inf)
    n_straight = int(np.count_nonzero(straight))
    if n_straight:
        lengths[straight] = _straight(prep.px, prep.py, half_width)
    if n_straight < omegas.shape[0]:
        arcs = ~straight
        radii = v / omegas[arcs]  # eq. 17
        lim = limit[arcs]
        finite = np.isfinite(lim)
        reach = np.where(finite, (lim + half_width) * (1.0 + 1e-9) + 1e-9, np.inf) if finite.any() else None
        lengths[arcs] = _arc_lengths(prep.px, prep.py, radii[:, None], half_width, reach)
    lengths = np.where(lengths <= limit, lengths, math.inf)
    np.divide(np.maximum(lengths - 0.5 * length, 0.0), v, out=ttc, where=np.isfinite(lengths))
    return ttc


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
    ``points`` may also be a :class:`PreparedPoints`.
    """
    if not (type(omegas) is np.ndarray and omegas.dtype == np.float64 and omegas.ndim == 1):  # (else: as is)
        omegas = np.atleast_1d(np.asarray(omegas, dtype=float))
    prep = points if isinstance(points, PreparedPoints) else PreparedPoints(points)
    return _arcs_ttc(prep, v, omegas, half_width, omega_th, length, max_length)


def time_to_collision(
    points, v: float, omega: float, *, half_width: float = 0.19, omega_th: float = 0.01, length: float = 0.0
) -> float:
    """TTC (s) of the motion (v, omega) against ``points`` (M, 2) in the robot frame.

    ``math.inf`` when no point lies on the swept path, or when v <= 0: a robot that is
    stopped, turning on the spot or reversing is not approaching anything its forward-facing
    LRF sees (documented choice; the paper's eq. 21 divides by v).  0 when the footprint
    already touches a point and v > 0.  ``points`` may also be a :class:`PreparedPoints`.
    """
    prep = points if isinstance(points, PreparedPoints) else PreparedPoints(points)
    return _ttc_one(prep, v, float(omega), half_width, omega_th, length)


def _ttc_one(prep: PreparedPoints, v, omega: float, half_width, omega_th, length) -> float:
    """``float(_arcs_ttc(prep, v, [omega], ...)[0])`` with scalars around the array core: the
    same IEEE double operations in the same order, so the same result."""
    if not v > 0.0 or len(prep) == 0:
        return math.inf
    if prep.touched(half_width, length):
        return 0.0
    if abs(omega) < omega_th:
        lengths = _straight(prep.px, prep.py, half_width)
    else:
        lengths = _arc_length_one(prep, float(v) / omega, half_width)  # eq. 17: r = v / omega
    if not lengths <= math.inf:  # np.where(lengths <= limit, lengths, inf) with limit = inf
        lengths = math.inf
    if not math.isfinite(lengths):
        return math.inf
    return max(lengths - 0.5 * length, 0.0) / float(v)  # eq. 21
