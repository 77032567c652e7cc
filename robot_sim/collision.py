"""Footprint collision and clearance against the world's segments and circles.

The footprint is a rectangle of length ``length`` (along the robot's x axis) and width ``2*D``,
centred on the robot centre, at the robot pose (x, y, theta).  Everything is computed in the
robot frame, where the footprint is the axis-aligned box [-length/2, length/2] x [-D, D].

``clearance`` is the minimum Euclidean distance from the footprint to any obstacle (0 when an
obstacle touches or penetrates it; +inf in an empty world).  Circles and boxes are solid (a
footprint wholly inside a box is a collision); segments and polylines are walls.  ``collides`` is
``clearance <= tol`` with ``tol = 1e-9`` m, so an obstacle exactly at the bumper counts as a
collision despite rounding in the pose transform.
"""

from __future__ import annotations

import math
import weakref

import numpy as np

from .world import World

TOUCH_TOL = 1e-9  # m


def footprint_corners(pose, D: float, length: float) -> np.ndarray:
    """(4, 2) global corners of the footprint, CCW from front-left."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(th), math.sin(th)
    hx, hy = 0.5 * length, D
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    return np.column_stack([x + c * local[:, 0] - s * local[:, 1],
                            y + s * local[:, 0] + c * local[:, 1]])


def _to_local(px, py, pose):
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(th), math.sin(th)
    dx, dy = px - x, py - y
    return c * dx + s * dy, -s * dx + c * dy


def _point_box_distance(px, py, hx, hy):
    return np.hypot(np.maximum(np.abs(px) - hx, 0.0), np.maximum(np.abs(py) - hy, 0.0))


def point_segment_distance(px, py, segments: np.ndarray) -> np.ndarray:
    """Distance from point(s) (broadcastable against (S,)) to each segment row [ax, ay, bx, by]."""
    ax, ay, bx, by = segments[:, 0], segments[:, 1], segments[:, 2], segments[:, 3]
    ex, ey = bx - ax, by - ay
    ee = ex * ex + ey * ey
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(ee > 0, ((px - ax) * ex + (py - ay) * ey) / ee, 0.0)
    u = np.clip(u, 0.0, 1.0)
    return np.hypot(px - (ax + u * ex), py - (ay + u * ey))


def _segments_box_distance(seg_local: np.ndarray, hx: float, hy: float) -> np.ndarray:
    """Distance (S,) from each local-frame segment to the box [-hx, hx] x [-hy, hy]."""
    px, py, qx, qy = seg_local[:, 0], seg_local[:, 1], seg_local[:, 2], seg_local[:, 3]
    # Liang-Barsky clip of p + t (q - p), t in [0, 1], against the box: does it touch the box?
    t0 = np.zeros(px.shape)
    t1 = np.ones(px.shape)
    out = np.zeros(px.shape, dtype=bool)
    for p, d, h in ((px, qx - px, hx), (py, qy - py, hy)):
        par = d == 0.0
        out |= par & (np.abs(p) > h)
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (-h - p) / d
            tb = (h - p) / d
        t0 = np.where(par, t0, np.maximum(t0, np.minimum(ta, tb)))
        t1 = np.where(par, t1, np.minimum(t1, np.maximum(ta, tb)))
    touching = ~out & (t0 <= t1)
    # otherwise the closest pair involves an end point of the segment or a corner of the box
    dist = np.minimum(_point_box_distance(px, py, hx, hy), _point_box_distance(qx, qy, hx, hy))
    for cx, cy in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy)):
        dist = np.minimum(dist, point_segment_distance(cx, cy, seg_local))
    return np.where(touching, 0.0, dist)


def obstacle_distances(world: World, pose, D: float, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Footprint-to-obstacle distances: ((S,) per segment, (C,) per circle), 0 when touching.

    Segments are treated as lines here (a footprint inside a box is not seen; see clearance).
    """
    hx, hy = 0.5 * length, D
    seg = world.segments
    if seg.shape[0]:
        ax, ay = _to_local(seg[:, 0], seg[:, 1], pose)
        bx, by = _to_local(seg[:, 2], seg[:, 3], pose)
        d_seg = _segments_box_distance(np.column_stack([ax, ay, bx, by]), hx, hy)
    else:
        d_seg = np.zeros(0)
    cir = world.circles
    if cir.shape[0]:
        cx, cy = _to_local(cir[:, 0], cir[:, 1], pose)
        d_cir = np.maximum(_point_box_distance(cx, cy, hx, hy) - cir[:, 2], 0.0)
    else:
        d_cir = np.zeros(0)
    return d_seg, d_cir


def inside_box(world: World, x: float, y: float) -> bool:
    """Whether the point (x, y) lies in (or on) one of the world's boxes."""
    b = world.boxes
    if not b.shape[0]:
        return False
    c, s = np.cos(b[:, 4]), np.sin(b[:, 4])
    dx, dy = x - b[:, 0], y - b[:, 1]
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    return bool(np.any((np.abs(lx) <= 0.5 * b[:, 2]) & (np.abs(ly) <= 0.5 * b[:, 3])))


def clearance(world: World, pose, D: float, length: float) -> float:
    """Minimum distance [m] from the footprint at ``pose`` to any obstacle; 0 if touching."""
    if inside_box(world, float(pose[0]), float(pose[1])):
        return 0.0
    d_seg, d_cir = obstacle_distances(world, pose, D, length)
    d = np.concatenate([d_seg, d_cir])
    return float(d.min()) if d.size else math.inf


def collides(world: World, pose, D: float, length: float, tol: float = TOUCH_TOL) -> bool:
    """Whether the footprint at ``pose`` touches or overlaps an obstacle (within ``tol`` m).

    Same result as ``clearance(world, pose, D, length) <= tol``, computed that way whenever an
    obstacle may be near; a conservative prefilter (:class:`_NearIndex`) answers False at once
    when every obstacle is provably farther than ``tol`` (plus a 1 µm margin).
    """
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    if math.isfinite(x) and math.isfinite(y) and math.isfinite(th):  # else: the exact path only
        index = _near_index(world, D, length, tol)
        if index is not None and index.surely_clear(x, y, math.cos(th), math.sin(th)):
            return False
    return clearance(world, pose, D, length) <= tol


# ---- prefilter for collides() -------------------------------------------------------------------
_PREFILTER_MARGIN = 1e-6  # m: lower bounds must exceed tol by this much (float error is ~1e-15 m)
_GRID_CELL = 0.25  # m
_GRID_MAX_CELLS = 1 << 20  # larger worlds: no grid, every obstacle is a candidate
_near_cache: "weakref.WeakKeyDictionary[World, dict]" = weakref.WeakKeyDictionary()


class _NearIndex:
    """Which obstacles may come within ``tol`` of the footprint, for robot centres in each grid
    cell, and a cheap lower bound on the footprint-to-obstacle distance.

    The footprint (a box of half sizes hx, hy) is covered by ``k`` discs of radius ``rho``
    centred on its x axis, so dist(footprint, obstacle) >= min_j dist(disc centre j, obstacle)
    - rho.  A robot centre inside a box (grown by the margin) always goes to the exact path
    (a footprint inside a box is a collision the edges do not show).  ``surely_clear`` is True
    only when every candidate's lower bound exceeds ``tol + margin``; otherwise the caller runs
    the exact computation, so the result never differs from it.
    """

    def __init__(self, world: World, D: float, length: float, tol: float):
        hx, hy = 0.5 * abs(float(length)), abs(float(D))
        k = max(1, math.ceil(2.0 * hx / hy)) if hy > 0 else max(1, math.ceil(hx / 1e-3))
        k = min(k, 16)
        self.offsets = tuple(-hx + (2 * j + 1) * hx / k for j in range(k))
        self.rho = math.hypot(hx / k, hy)
        self.limit = float(tol) + _PREFILTER_MARGIN
        reach = math.hypot(hx, hy) + self.limit + _PREFILTER_MARGIN  # no obstacle farther matters
        seg = np.asarray(world.segments, dtype=float).reshape(-1, 4)
        cir = np.asarray(world.circles, dtype=float).reshape(-1, 3)
        box = np.asarray(world.boxes, dtype=float).reshape(-1, 5)
        # (kind, data) candidates: kind 0 segment (ax, ay, ex, ey, ee), 1 circle (cx, cy, r),
        # 2 box (cx, cy, cos yaw, sin yaw, half size x, half size y); for the grid, a box is
        # its circumscribed circle (cx, cy, half diagonal)
        objs = []
        for ax, ay, bx, by in seg.tolist():
            ex, ey = bx - ax, by - ay
            objs.append((0, (ax, ay, ex, ey, ex * ex + ey * ey)))
        for cx, cy, r in cir.tolist():
            objs.append((1, (cx, cy, r)))
        for cx, cy, sx, sy, yaw in box.tolist():
            o = (2, (cx, cy, math.cos(yaw), math.sin(yaw), 0.5 * abs(sx), 0.5 * abs(sy)))
            objs.append(o)
        self.objs = objs
        self.all = tuple(objs)
        self.grid = None
        if not objs:
            return
        # extent of what can matter, per object: a bounding box grown by reach
        lo_x, lo_y, hi_x, hi_y = [], [], [], []
        for kind, d in objs:
            if kind == 0:
                ax, ay, ex, ey, _ = d
                xs, ys = (ax, ax + ex), (ay, ay + ey)
                lo_x.append(min(xs)); hi_x.append(max(xs)); lo_y.append(min(ys)); hi_y.append(max(ys))
            else:
                cx, cy, r = _circle_of(kind, d)
                lo_x.append(cx - r); hi_x.append(cx + r); lo_y.append(cy - r); hi_y.append(cy + r)
        if not all(map(math.isfinite, lo_x + lo_y + hi_x + hi_y)):
            return  # no grid: every object is a candidate
        h = _GRID_CELL
        x0, y0 = min(lo_x) - reach - h, min(lo_y) - reach - h
        nx = int(math.ceil((max(hi_x) + reach + h - x0) / h)) + 1
        ny = int(math.ceil((max(hi_y) + reach + h - y0) / h)) + 1
        if nx * ny > _GRID_MAX_CELLS:
            return
        # a cell lists an object when its distance from the cell centre <= reach + half diagonal
        cxs = x0 + (np.arange(nx) + 0.5) * h
        cys = y0 + (np.arange(ny) + 0.5) * h
        gx, gy = np.meshgrid(cxs, cys)  # (ny, nx)
        gx, gy = gx.ravel(), gy.ravel()
        grow = reach + math.sqrt(0.5) * h + _PREFILTER_MARGIN
        near = np.zeros((len(objs), gx.size), dtype=bool)
        for i, (kind, d) in enumerate(objs):
            if kind == 0:
                ax, ay, ex, ey, ee = d
                u = np.clip(((gx - ax) * ex + (gy - ay) * ey) / ee, 0.0, 1.0) if ee > 0 else 0.0
                dist = np.hypot(gx - (ax + u * ex), gy - (ay + u * ey))
            else:
                cx, cy, r = _circle_of(kind, d)
                dist = np.hypot(gx - cx, gy - cy) - r
            near[i] = dist <= grow
        cells: list = [()] * gx.size
        for j in np.flatnonzero(near.any(axis=0)).tolist():
            cells[j] = tuple(objs[i] for i in np.flatnonzero(near[:, j]).tolist())
        self.grid = (x0, y0, 1.0 / h, nx, ny, cells)

    def candidates(self, x: float, y: float):
        g = self.grid
        if g is None:
            return self.all
        x0, y0, inv_h, nx, ny, cells = g
        fx = (x - x0) * inv_h
        fy = (y - y0) * inv_h
        if not (0.0 <= fx < nx and 0.0 <= fy < ny):
            return ()  # outside the grid (or NaN): nothing within reach
        return cells[int(fy) * nx + int(fx)]

    def surely_clear(self, x: float, y: float, c: float, s: float) -> bool:
        cand = self.candidates(x, y)
        if not cand:
            return True
        rho, limit = self.rho, self.limit
        discs = [(x + c * o, y + s * o) for o in self.offsets]
        for kind, d in cand:
            if kind == 0:
                ax, ay, ex, ey, ee = d
                for px, py in discs:
                    if ee > 0.0:
                        u = ((px - ax) * ex + (py - ay) * ey) / ee
                        u = 0.0 if u < 0.0 else 1.0 if u > 1.0 else u
                    else:
                        u = 0.0
                    if not math.hypot(px - (ax + u * ex), py - (ay + u * ey)) - rho > limit:
                        return False
            elif kind == 1:
                cx, cy, r = d
                for px, py in discs:
                    if not math.hypot(px - cx, py - cy) - r - rho > limit:
                        return False
            else:
                cx, cy, cb, sb, hbx, hby = d
                dx, dy = x - cx, y - cy
                if not (abs(cb * dx + sb * dy) > hbx + limit or abs(-sb * dx + cb * dy) > hby + limit):
                    return False  # the centre may be inside the box
        return True


def _circle_of(kind: int, d: tuple) -> tuple[float, float, float]:
    """A circle (cx, cy, r) enclosing a circle or a box candidate."""
    if kind == 1:
        return d
    cx, cy, _c, _s, hx, hy = d
    return cx, cy, math.hypot(hx, hy)


_near_last: list = [None]  # (weak reference to the world, D, length, tol, index) of the last lookup


def _near_index(world: World, D: float, length: float, tol: float) -> "_NearIndex | None":
    """The cached prefilter for (world, D, length, tol); None when it cannot be used.  The last
    one found is kept aside (every motion step asks for the same one)."""
    last = _near_last[0]
    if last is not None and last[0]() is world and last[1] == D and last[2] == length and last[3] == tol:
        return last[4]
    index = _near_index_lookup(world, D, length, tol)
    try:
        _near_last[0] = (weakref.ref(world), D, length, tol, index)
    except TypeError:  # not weak-referenceable: no shortcut
        _near_last[0] = None
    return index


def _near_index_lookup(world: World, D: float, length: float, tol: float) -> "_NearIndex | None":
    try:
        per_world = _near_cache.get(world)
    except TypeError:  # not weak-referenceable / hashable: no cache, no prefilter
        return None
    if per_world is None:
        per_world = {}
        try:
            _near_cache[world] = per_world
        except TypeError:
            return None
    key = (float(D), float(length), float(tol))
    index = per_world.get(key, False)
    if index is False:
        arrays = (world.segments, world.circles, world.boxes)
        ok = all(isinstance(a, np.ndarray) and not a.flags.writeable for a in arrays) and all(
            map(math.isfinite, key))
        # worlds are immutable (read-only arrays); a world with writable arrays is never cached
        index = _shared_index(world, key) if ok else None
        per_world[key] = index
    return index


_by_content: dict = {}  # (obstacle arrays' bytes and shapes, D, length, tol) -> _NearIndex, a few


def _shared_index(world: World, key: tuple) -> _NearIndex:
    """The prefilter of a world with these obstacles: an index depends only on the obstacle
    arrays' values and (D, length, tol), so worlds loaded again from the same file (every new
    system loads its own) share the one built first."""
    arrays = (world.segments, world.circles, world.boxes)
    ckey = (tuple((a.dtype.str, a.shape, a.tobytes()) for a in arrays), key)
    index = _by_content.get(ckey)
    if index is None:
        index = _NearIndex(world, *key)
        if len(_by_content) >= 8:
            _by_content.clear()
        _by_content[ckey] = index
    return index


def path_clearance(world: World, p0, p1) -> float:
    """Minimum distance [m] from the line segment p0-p1 to any obstacle (0 if it crosses one).

    For checking a route: a point robot's straight path; add the robot's half width yourself.
    """
    x0, y0, x1, y1 = float(p0[0]), float(p0[1]), float(p1[0]), float(p1[1])
    if inside_box(world, x0, y0) or inside_box(world, x1, y1):
        return 0.0
    best = math.inf
    seg = world.segments
    if seg.shape[0]:
        me = np.array([[x0, y0, x1, y1]])
        ax, ay, bx, by = seg[:, 0], seg[:, 1], seg[:, 2], seg[:, 3]

        def orient(ux, uy, vx, vy, wx, wy):
            return (vx - ux) * (wy - uy) - (vy - uy) * (wx - ux)

        d1 = orient(ax, ay, bx, by, x0, y0)
        d2 = orient(ax, ay, bx, by, x1, y1)
        d3 = orient(x0, y0, x1, y1, ax, ay)
        d4 = orient(x0, y0, x1, y1, bx, by)
        # proper or touching crossings (collinear overlaps are caught by the distances below)
        crossing = (d1 * d2 <= 0) & (d3 * d4 <= 0) & ~((d1 == 0) & (d2 == 0))
        dist = np.minimum.reduce([
            point_segment_distance(x0, y0, seg), point_segment_distance(x1, y1, seg),
            point_segment_distance(ax, ay, np.repeat(me, seg.shape[0], axis=0)),
            point_segment_distance(bx, by, np.repeat(me, seg.shape[0], axis=0)),
        ])
        best = min(best, float(np.where(crossing, 0.0, dist).min()))
    cir = world.circles
    if cir.shape[0]:
        me = np.array([[x0, y0, x1, y1]])
        d = point_segment_distance(cir[:, 0], cir[:, 1], me) - cir[:, 2]
        best = min(best, float(np.maximum(d, 0.0).min()))
    return best
