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

import numpy as np

from .world import World

TOUCH_TOL = 1e-9  # m


def footprint_corners(pose, D: float, length: float) -> np.ndarray:
    """Global corners of the footprint, CCW from front-left.

    Parameters
    ----------
    pose, D, length
        As for :func:`clearance`.

    Returns
    -------
    numpy.ndarray
        (4, 2) corners, m.
    """
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(th), math.sin(th)
    hx, hy = 0.5 * length, D
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    return np.column_stack([x + c * local[:, 0] - s * local[:, 1], y + s * local[:, 0] + c * local[:, 1]])


def _to_local(px, py, pose):
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(th), math.sin(th)
    dx, dy = px - x, py - y
    return c * dx + s * dy, -s * dx + c * dy


def _point_box_distance(px, py, hx, hy):
    return np.hypot(np.maximum(np.abs(px) - hx, 0.0), np.maximum(np.abs(py) - hy, 0.0))


def point_segment_distance(px, py, segments: np.ndarray) -> np.ndarray:
    """Distance from point(s) to each segment.

    Parameters
    ----------
    px, py : float or numpy.ndarray
        Point coordinates, m, broadcastable against (S,).
    segments : numpy.ndarray
        (S, 4) rows [ax, ay, bx, by], m.

    Returns
    -------
    numpy.ndarray
        (S,) distances, m (broadcast shape).
    """
    ax, ay, bx, by = segments[:, 0], segments[:, 1], segments[:, 2], segments[:, 3]
    ex, ey = bx - ax, by - ay
    ee = ex * ex + ey * ey
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(ee > 0, ((px - ax) * ex + (py - ay) * ey) / ee, 0.0)
    u = np.minimum(np.maximum(u, 0.0), 1.0)  # clipped to the segment
    return np.hypot(px - (ax + u * ex), py - (ay + u * ey))


def _segments_box_distance(seg_local: np.ndarray, hx: float, hy: float) -> np.ndarray:
    """Distance (S,) from each local-frame segment to the box [-hx, hx] x [-hy, hy]."""
    px, py, qx, qy = seg_local[:, 0], seg_local[:, 1], seg_local[:, 2], seg_local[:, 3]
    # Liang-Barsky clip of p + t (q - p), t in [0, 1], against the box: does it touch the box?
    # Both axes at once: rows x and y of (2, S) arrays; an axis the segment parallels clips nothing.
    p, d, h = seg_local[:, :2].T, (seg_local[:, 2:] - seg_local[:, :2]).T, np.array([[hx], [hy]])
    par = d == 0.0
    out = np.any(par & (np.abs(p) > h), axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ta = (-h - p) / d
        tb = (h - p) / d
    t0 = np.maximum(0.0, np.where(par, -np.inf, np.minimum(ta, tb)).max(axis=0))
    t1 = np.minimum(1.0, np.where(par, np.inf, np.maximum(ta, tb)).min(axis=0))
    touching = ~out & (t0 <= t1)
    # otherwise the closest pair involves an end point of the segment or a corner of the box
    dist = np.minimum(_point_box_distance(px, py, hx, hy), _point_box_distance(qx, qy, hx, hy))
    corners = point_segment_distance(_CORNER_X[:, None] * hx, _CORNER_Y[:, None] * hy, seg_local)  # (4, S)
    return np.where(touching, 0.0, np.minimum(dist, corners.min(axis=0)))


_CORNER_X = np.array([1.0, -1.0, -1.0, 1.0])  # the box's corners (±hx, ±hy), CCW from front-left
_CORNER_Y = np.array([1.0, 1.0, -1.0, -1.0])


def obstacle_distances(world: World, pose, D: float, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Footprint-to-obstacle distances, 0 when touching.

    Segments are treated as lines here (a footprint inside a box is not seen; see clearance).

    Parameters
    ----------
    world, pose, D, length
        As for :func:`clearance`.

    Returns
    -------
    d_seg : numpy.ndarray
        (S,) distance to each segment, m.
    d_cir : numpy.ndarray
        (C,) distance to each circle, m.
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
    """Whether a point lies in (or on) one of the world's boxes.

    Parameters
    ----------
    world : World
        ``boxes`` is used.
    x, y : float
        The point in Sigma_GL, m.

    Returns
    -------
    bool
        True inside or on a box.
    """
    b = world.boxes
    if not b.shape[0]:
        return False
    c, s = np.cos(b[:, 4]), np.sin(b[:, 4])
    dx, dy = x - b[:, 0], y - b[:, 1]
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    return bool(((np.abs(lx) <= 0.5 * b[:, 2]) & (np.abs(ly) <= 0.5 * b[:, 3])).any())


def clearance(world: World, pose, D: float, length: float) -> float:
    """Minimum distance from the footprint at ``pose`` to any obstacle; 0 if touching.

    Parameters
    ----------
    world : World
        The obstacles.
    pose : sequence of float
        Robot pose (x m, y m, theta rad) in Sigma_GL.
    D : float
        Half width of the footprint, m.
    length : float
        Length of the footprint along the robot's x axis, m.

    Returns
    -------
    float
        Clearance, m (0 touching or inside a box; +inf in an empty world).
    """
    if inside_box(world, float(pose[0]), float(pose[1])):
        return 0.0
    d_seg, d_cir = obstacle_distances(world, pose, D, length)
    d = np.concatenate([d_seg, d_cir])
    return float(d.min()) if d.size else math.inf


def collides(world: World, pose, D: float, length: float, tol: float = TOUCH_TOL, *, compiled: bool = False) -> bool:
    """Whether the footprint at ``pose`` touches or overlaps an obstacle (within ``tol`` m).

    The same answer as ``clearance(world, pose, D, length) <= tol``, which is computed unless
    every obstacle is provably farther: the footprint lies in the disc of radius
    ``hypot(length/2, D)`` around its centre, so (triangle inequality) no obstacle whose
    distance from the centre exceeds that radius plus ``tol`` (plus 1 µm for rounding) can touch
    it, unless the centre is inside a box.  The compiled clearance (~12 us) is cheaper than that
    test, so it is always computed.

    Parameters
    ----------
    world, pose, D, length
        As for :func:`clearance`.
    tol : float, optional
        Contact tolerance, m.
    compiled : bool, optional
        Compute the clearance with the numba twin :func:`robot_sim.collision_numba.clearance`
        (when numba imports) instead of :func:`clearance`; the same answer.

    Returns
    -------
    bool
        True when the footprint touches an obstacle.
    """
    exact = exact_clearance(compiled)
    if exact is clearance:  # the prefilter (~50 us of numpy) pays only against the numpy clearance
        x, y = float(pose[0]), float(pose[1])
        reach = math.hypot(0.5 * length, D)
        if not inside_box(world, x, y) and centre_distance(world, x, y) - reach > tol + _ROUNDING_M:
            return False  # (a non-finite pose goes on: NaN > ... is False)
    return exact(world, pose, D, length) <= tol


def exact_clearance(compiled: bool):
    """The clearance :func:`collides` computes near an obstacle: the numba twin
    :func:`robot_sim.collision_numba.clearance` when ``compiled`` and numba imports, else
    :func:`clearance` (the same signature and answer).

    Parameters
    ----------
    compiled : bool
        Prefer the compiled kernel.

    Returns
    -------
    callable
        ``(world, pose, D, length) -> float``.
    """
    if compiled:
        from . import collision_numba  # imports this module: not at the top

        if collision_numba.available():
            return collision_numba.clearance
    return clearance


_ROUNDING_M = 1e-6  # m; the float error of the distances is ~1e-15 m


def centre_distance(world: World, x: float, y: float) -> float:
    """Distance from the point (x, y) to the nearest segment or circle.

    Parameters
    ----------
    world : World
        The obstacles.
    x, y : float
        The point in Sigma_GL, m.

    Returns
    -------
    float
        Distance in m; 0 on an obstacle's boundary (negative inside a circle); +inf in an empty
        world.
    """
    d = math.inf
    if world.segments.shape[0]:
        d = min(d, float(point_segment_distance(x, y, world.segments).min()))
    if world.circles.shape[0]:
        c = world.circles
        d = min(d, float((np.hypot(x - c[:, 0], y - c[:, 1]) - c[:, 2]).min()))
    return d


def path_clearance(world: World, p0, p1) -> float:
    """Minimum distance from the line segment p0-p1 to any obstacle (0 if it crosses one).

    For checking a route: a point robot's straight path; add the robot's half width yourself.

    Parameters
    ----------
    world : World
        The obstacles.
    p0, p1 : sequence of float
        End points (x, y) of the path, m.

    Returns
    -------
    float
        Distance, m (+inf in an empty world).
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
        dist = np.minimum.reduce(
            [
                point_segment_distance(x0, y0, seg),
                point_segment_distance(x1, y1, seg),
                point_segment_distance(ax, ay, np.repeat(me, seg.shape[0], axis=0)),
                point_segment_distance(bx, by, np.repeat(me, seg.shape[0], axis=0)),
            ]
        )
        best = min(best, float(np.where(crossing, 0.0, dist).min()))
    cir = world.circles
    if cir.shape[0]:
        me = np.array([[x0, y0, x1, y1]])
        d = point_segment_distance(cir[:, 0], cir[:, 1], me) - cir[:, 2]
        best = min(best, float(np.maximum(d, 0.0).min()))
    return best


SHOVE_STEPS_M = (0.001, 0.002, 0.003, 0.005)  # contact pushes along the heading tried per step, m


def turn_in_contact(world: World, x: float, y: float, theta: float, D: float, length: float, *, compiled: bool = False):
    """Where a robot whose commanded step was blocked by contact ends up if it turns in place to
    ``theta``, or None when it cannot.

    Physics (interpretation, docs/subjects.md): the wheels of a differential drive roll along
    the heading and do not slip sideways.  A blocked step still turns the robot when the turn
    alone is free; when the turn presses a corner or face of the footprint on the obstacle, the
    contact force pushes the robot along its heading, which the wheels allow by rolling (a few
    millimetres per motion step at most, ``SHOVE_STEPS_M``), never sideways and never through
    the obstacle.  A robot with its nose against a box corner thus rotates away as a real one
    does instead of staying wedged; it still cannot drive into or through anything.

    Parameters
    ----------
    world, D, length, compiled
        As for :func:`collides`.
    x, y : float
        Position before the blocked step, m.
    theta : float
        Heading the step would have reached, rad.

    Returns
    -------
    tuple of float or None
        (x, y) of the free position at ``theta``, m; None when no candidate is free.
    """
    c, s = math.cos(theta), math.sin(theta)
    for shove in (0.0, *(sign * d for d in SHOVE_STEPS_M for sign in (-1.0, 1.0))):
        px, py = x + shove * c, y + shove * s
        if not collides(world, (px, py, theta), D, length, compiled=compiled):
            return px, py
    return None
