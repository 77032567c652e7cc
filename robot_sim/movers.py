"""Moving obstacles of the simulated world: people (circles) and carts (boxes) on waypoint paths.

A mover is a pure function of the world time ``t`` (s, an argument; no state, no random draw):
it walks its ``waypoints`` at a constant ``speed``, turning on the spot at each waypoint, where
it may stand ``pause`` seconds before it walks the next leg.

* ``mode = "loop"``: waypoints 0, 1, ..., K-1, then back to 0 and round again;
* ``mode = "back_and_forth"``: 0 ... K-1, then back K-1 ... 0, and again (a corridor crossing
  is a back-and-forth between two points);
* ``mode = "once"``: 0 ... K-1, then it stands at the last waypoint for good.

Its timeline is, leg by leg, a pause at the leg's start point (``pause`` s; none when 0) and the
walk along the leg (length / ``speed`` s); one ``period`` is the whole path once (there and back
for a back-and-forth).  At world time ``t`` it is at ``tau = phase + max(0, t - delay)`` on its
timeline, modulo the period (``once``: it stands at its last waypoint from ``tau >= period`` on):
``phase`` (s) is where on its timeline it starts, and it stands there until ``delay`` (s) has
passed.  Its velocity is ``speed`` along the leg it walks (at a waypoint: the piece it enters),
zero while it waits or pauses and once it has finished.  A box's own x axis points along its leg
(a cart turns with its path, on the spot); a circle's ``yaw`` is reported the same way.

The world time is the robot node's: seconds since the simulated run started
(:class:`daemon.nodes.robot.RobotNode`), so the same course gives the same crossing in every run.

File format (``[[movers]]`` tables of a world or course file; :func:`parse`)::

    [[movers]]
    name = "crossing-1"              # optional; default "movers[i]"; unique
    shape = "circle"                 # "circle" (a person) or "box" (a cart)
    radius = 0.15                    # circle only, m
    size = [0.8, 0.5]                # box only: along its direction of travel, across, m
    waypoints = [[6.2, 4.2], [6.2, 6.0]]   # >= 2 points [x, y], m, no two consecutive equal
    speed = 1.0                      # m/s
    mode = "back_and_forth"          # "loop" | "back_and_forth" | "once"
    delay = 0.0                      # optional, s: it waits this long where it starts
    phase = 0.0                      # optional, s: where on its timeline it starts
    pause = 0.0                      # optional, s: it stands at a waypoint before each leg

Bounds (:data:`BOUNDS`) are checked; every error names the field, as the rest of the world file.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

SHAPES = ("circle", "box")
MODES = ("loop", "back_and_forth", "once")
MAX_MOVERS = 64
MAX_WAYPOINTS = 256
MAX_NAME_LEN = 64
# (low, high) of each number, inclusive; a person's radius ~0.125-0.15 m, walking 0.3-1.5 m/s
BOUNDS = {
    "radius": (0.05, 1.0),  # m
    "size": (0.05, 3.0),  # m, each side
    "speed": (0.05, 3.0),  # m/s
    "delay": (0.0, 3600.0),  # s
    "phase": (0.0, 3600.0),  # s
    "pause": (0.0, 600.0),  # s
    "waypoints": (-1.0e4, 1.0e4),  # m, each coordinate
}


@dataclass(frozen=True, eq=False)
class Mover:
    """One moving obstacle; see the module doc.  Arrays are read-only.

    Parameters
    ----------
    name : str
        Its label.
    shape : str
        ``"circle"`` or ``"box"``.
    size : tuple of float
        Circle: (diameter, diameter); box: (along its travel, across), m.
    waypoints : numpy.ndarray
        (K, 2) path points, m, in Sigma_GL.
    speed : float
        Walking speed, m/s.
    mode : str
        ``"loop"``, ``"back_and_forth"`` or ``"once"``.
    delay : float
        Time it waits at its start point before its timeline starts, s.
    phase : float
        Where on its timeline it starts, s (0: at its first waypoint, about to pause or walk).
    pause : float
        Time it stands at a waypoint before each leg, s.
    """

    name: str
    shape: str
    size: tuple[float, float]
    waypoints: np.ndarray
    speed: float
    mode: str
    delay: float = 0.0
    phase: float = 0.0
    pause: float = 0.0
    # derived in __post_init__ from the fields above (not arguments)
    period: float = field(init=False, repr=False)  # s, length of the timeline
    path_length: float = field(init=False, repr=False)  # m
    _pieces: tuple = field(init=False, repr=False)  # (t0, x0, y0, vx, vy, yaw) per piece
    _starts: tuple = field(init=False, repr=False)  # t0 of each piece, s
    _end: tuple = field(init=False, repr=False)  # (x, y, yaw) at the last waypoint

    def __post_init__(self):
        pts = np.asarray(self.waypoints, dtype=float)
        if self.mode == "loop":
            pts = np.vstack([pts, pts[:1]])
        elif self.mode == "back_and_forth":
            pts = np.vstack([pts, pts[-2::-1]])
        legs = np.diff(pts, axis=0)
        lengths = np.hypot(legs[:, 0], legs[:, 1])
        dirs = legs / lengths[:, None]
        # the timeline: per leg a pause at its start point (if any), then the walk along it; pieces
        # (t0, x0, y0, vx, vy, yaw) of Python floats (a few us per look-up, no array overhead)
        pieces, t = [], 0.0
        for (ax, ay), (dx, dy), n in zip(pts[:-1].tolist(), dirs.tolist(), lengths.tolist()):
            for v, dur in ((0.0, self.pause), (self.speed, n / self.speed)):
                if dur > 0.0:
                    pieces.append((t, ax, ay, v * dx, v * dy, math.atan2(dy, dx)))
                    t += dur
        object.__setattr__(self, "_pieces", tuple(pieces))
        object.__setattr__(self, "_starts", tuple(q[0] for q in pieces))
        object.__setattr__(self, "_end", (float(pts[-1, 0]), float(pts[-1, 1]), pieces[-1][5]))
        object.__setattr__(self, "period", t)
        object.__setattr__(self, "path_length", float(lengths.sum()))

    @property
    def radius(self) -> float:
        """Half the size along its travel (a circle's radius), m."""
        return 0.5 * self.size[0]

    def state(self, t: float) -> tuple[float, float, float, float, float]:
        """Where it is and how it moves at world time ``t``.

        On its timeline at ``tau = phase + max(0, t - delay)`` (modulo ``period``, except for
        ``once``, which stands at its last waypoint from ``tau >= period`` on); its velocity is
        zero before ``delay``, while it pauses and once it has finished.

        Parameters
        ----------
        t : float
            World time, s.

        Returns
        -------
        tuple of float
            (x, y, vx, vy, yaw): m, m/s, rad, in Sigma_GL.
        """
        tau = self.phase + max(0.0, float(t) - self.delay)
        if self.mode == "once" and tau >= self.period:
            x, y, yaw = self._end
            return (x, y, 0.0, 0.0, yaw)
        tau = math.fmod(tau, self.period)
        t0, px, py, vx, vy, yaw = self._pieces[max(bisect.bisect_right(self._starts, tau) - 1, 0)]
        u = tau - t0
        if float(t) < self.delay:
            return (px + vx * u, py + vy * u, 0.0, 0.0, yaw)
        return (px + vx * u, py + vy * u, vx, vy, yaw)

    def position(self, t: float) -> tuple[float, float]:
        """(x, y) at world time ``t``, m.

        Parameters
        ----------
        t : float
            World time, s.
        """
        return self.state(t)[:2]

    def velocity(self, t: float) -> tuple[float, float]:
        """(vx, vy) at world time ``t``, m/s.

        Parameters
        ----------
        t : float
            World time, s.
        """
        return self.state(t)[2:4]


def _ro(a) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=float)
    a.flags.writeable = False
    return a


def states(movers, t: float) -> np.ndarray:
    """Ground truth of every mover at world time ``t`` (s).

    Parameters
    ----------
    movers : sequence of Mover
        The movers (``World.movers``).
    t : float
        World time, s.

    Returns
    -------
    numpy.ndarray
        (N, 5) rows [x, y, vx, vy, yaw]: m, m/s, rad, in Sigma_GL.
    """
    return np.array([m.state(t) for m in movers], dtype=float).reshape(-1, 5)


def geometry(movers, rows) -> tuple[np.ndarray, np.ndarray]:
    """The movers as static obstacles where ``rows`` place them.

    Parameters
    ----------
    movers : sequence of Mover
        Their shapes and sizes.
    rows : array_like
        (N, 5) rows [x, y, vx, vy, yaw] of the same movers (m, m/s, rad), e.g. :func:`states`.

    Returns
    -------
    circles : numpy.ndarray
        (C, 3) rows [cx, cy, r] of the circle movers, m.
    boxes : numpy.ndarray
        (B, 5) rows [cx, cy, sx, sy, yaw] of the box movers (m, rad).
    """
    circles, boxes = [], []
    for m, (x, y, _vx, _vy, yaw) in zip(movers, np.asarray(rows, dtype=float).reshape(-1, 5).tolist()):
        if m.shape == "circle":
            circles.append([x, y, m.radius])
        else:
            boxes.append([x, y, m.size[0], m.size[1], yaw])
    return np.array(circles, dtype=float).reshape(-1, 3), np.array(boxes, dtype=float).reshape(-1, 5)


KNOWN_KEYS = {"name", "shape", "radius", "size", "waypoints", "speed", "mode", "delay", "phase", "pause"}


def parse(tables: list[dict], p) -> tuple[Mover, ...]:
    """The ``[[movers]]`` tables -> movers.

    Parameters
    ----------
    tables : list of dict
        The ``[[movers]]`` tables of a world file, in file order.
    p : robot_sim.world._Parser
        The world file's field checker, so an error reads ``FILE: movers[i].key: message``.

    Returns
    -------
    tuple of Mover
        One per table, in file order.
    """
    if len(tables) > MAX_MOVERS:
        p.fail("movers", f"at most {MAX_MOVERS} movers, got {len(tables)}")
    out, names = [], set()
    for i, t in enumerate(tables):
        f = f"movers[{i}]"
        p.no_unknown(t, KNOWN_KEYS, f)
        name = p.string(t.get("name", f), f + ".name")
        if not name or len(name) > MAX_NAME_LEN:
            p.fail(f + ".name", f"expected 1 to {MAX_NAME_LEN} characters, got {len(name)}")
        if name in names:
            p.fail(f + ".name", f"{name!r} is the name of an earlier mover")
        names.add(name)
        shape = p.string(p.required(t, "shape", f), f + ".shape")
        if shape not in SHAPES:
            p.fail(f + ".shape", f"expected one of {', '.join(SHAPES)}, got {shape!r}")
        mode = p.string(p.required(t, "mode", f), f + ".mode")
        if mode not in MODES:
            p.fail(f + ".mode", f"expected one of {', '.join(MODES)}, got {mode!r}")
        size = _size(t, shape, p, f)
        pts = _waypoints(t, mode, p, f)
        speed = _bounded(p, p.required(t, "speed", f), f + ".speed", "speed", "m/s")
        delay = _bounded(p, t.get("delay", 0.0), f + ".delay", "delay", "s")
        phase = _bounded(p, t.get("phase", 0.0), f + ".phase", "phase", "s")
        pause = _bounded(p, t.get("pause", 0.0), f + ".pause", "pause", "s")
        out.append(Mover(name, shape, size, _ro(pts), speed, mode, delay, phase, pause))
    return tuple(out)


def _bounded(p, v, f: str, key: str, unit: str) -> float:
    x = p.number(v, f)
    lo, hi = BOUNDS[key]
    if not lo <= x <= hi:
        p.fail(f, f"must be in [{lo:g}, {hi:g}] {unit}, got {x:g}")
    return x


def _size(t: dict, shape: str, p, f: str) -> tuple[float, float]:
    own, other = ("radius", "size") if shape == "circle" else ("size", "radius")
    if other in t:
        p.fail(f"{f}.{other}", f"a {shape} gives its {own}, not a {other}")
    if shape == "circle":
        d = 2.0 * _bounded(p, p.required(t, "radius", f), f + ".radius", "radius", "m")
        return (d, d)
    s = p.numbers(p.required(t, "size", f), f + ".size", 2)
    lo, hi = BOUNDS["size"]
    if not np.all((lo <= s) & (s <= hi)):
        p.fail(f + ".size", f"each side must be in [{lo:g}, {hi:g}] m, got {s.tolist()}")
    return (float(s[0]), float(s[1]))


def _waypoints(t: dict, mode: str, p, f: str) -> np.ndarray:
    raw = p.required(t, "waypoints", f)
    if isinstance(raw, list) and len(raw) > MAX_WAYPOINTS:
        p.fail(f + ".waypoints", f"at most {MAX_WAYPOINTS} points, got {len(raw)}")
    pts = p.points(raw, f + ".waypoints", minimum=2)
    lo, hi = BOUNDS["waypoints"]
    if not np.all((lo <= pts) & (pts <= hi)):
        p.fail(f + ".waypoints", f"coordinates must be in [{lo:g}, {hi:g}] m")
    if np.any(np.all(pts[1:] == pts[:-1], axis=1)):
        p.fail(f + ".waypoints", "two consecutive points coincide")
    if mode == "loop" and np.array_equal(pts[0], pts[-1]):
        p.fail(f + ".waypoints", "a loop closes itself: do not repeat the first point at the end")
    return pts


def to_robot_frame(rows: np.ndarray, pose) -> np.ndarray:
    """Ground truth rows [x, y, vx, vy, ...] (Sigma_GL) as seen from a robot at ``pose``:
    positions in the robot frame Sigma_LC (x forward, y left) and the world-fixed velocities
    rotated into it (no ego-motion subtracted).

    Parameters
    ----------
    rows : numpy.ndarray
        (N, >= 4) rows [x, y, vx, vy, ...], m and m/s (e.g. :func:`states`).
    pose : sequence of float
        Robot pose (x m, y m, theta rad) in Sigma_GL.

    Returns
    -------
    numpy.ndarray
        (N, 4) rows [x, y, vx, vy] in Sigma_LC, m and m/s.
    """
    r = np.atleast_2d(np.asarray(rows, dtype=float))
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(th), math.sin(th)
    dx, dy = r[:, 0] - x, r[:, 1] - y
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy, c * r[:, 2] + s * r[:, 3], -s * r[:, 2] + c * r[:, 3]])
