"""A 2-D world for the simulated robot, loaded from a TOML world file.

World file format (all lengths in metres, angles in radians, global frame Sigma_GL:
x, y, theta CCW positive)::

    base = "course"                      # optional: start from another world file (read_world_file)
    name = "course"                      # optional (default: the file's stem)
    description = "..."                  # optional
    start_pose = [1.0, 5.1, 0.0]         # x, y, theta of the robot at the start
    start_line = [[1.8, 4.2], [1.8, 6.0]]    # a segment the robot crosses when it starts
    finish_line = [[0.0, 3.6], [1.8, 3.6]]   # a segment the robot crosses when it finishes
    route = [[1.0, 5.1], [3.0, 5.1], ...]    # >= 2 waypoints for a simulated operator
    centreline = [[...], ...]            # instead of route: a course (robot_sim.course)

    [[segments]]                         # a wall: one line segment
    a = [0.0, 0.0]
    b = [8.0, 0.0]

    [[polylines]]                        # a chain of walls
    points = [[0.0, 0.0], [8.0, 0.0], [8.0, 6.0]]
    closed = false                       # optional; true joins the last point to the first

    [[boxes]]                            # a rectangle, expanded to its 4 edges
    center = [4.0, 5.6]
    size = [0.5, 0.8]                    # along its own x and y axes
    yaw = 0.0                            # optional

    [[circles]]
    center = [6.65, 3.0]
    radius = 0.25

    [[movers]]                           # a person or a cart walking a path (robot_sim.movers)
    shape = "circle"
    radius = 0.15
    waypoints = [[6.2, 4.2], [6.2, 6.0]]
    speed = 1.0
    mode = "back_and_forth"

The walls, boxes and circles are static; the movers are functions of the world time ``t``
(s).  :meth:`World.at` gives the world at ``t`` as a static world (the movers' circles and boxes
added to ``circles``, ``boxes`` and ``segments``), which is what the ray caster
(robot_sim.lrf) and the footprint checks (robot_sim.collision) take: they need not know that
anything moves, and a mover occludes and is occluded like any obstacle.

Every table and key is checked; unknown keys are rejected.  Any error raises :class:`WorldError`
(a :class:`ValueError`) whose message names the file and the field, e.g.
``course.toml: boxes[2].size: expected 2 numbers, got [0.5]``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import movers as movers_mod

WORLDS_DIR = Path(__file__).resolve().parent / "worlds"


class WorldError(ValueError):
    """A world file is malformed; the message names the file and the field.

    Parameters
    ----------
    source : str
        The file (or ``<arrays>``).
    fieldname : str
        The offending key, e.g. ``boxes[2].size``.
    message : str
        What is wrong.
    """

    def __init__(self, source: str, fieldname: str, message: str):
        super().__init__(f"{source}: {fieldname}: {message}")
        self.source = source
        self.field = fieldname
        self.message = message


def shipped_worlds() -> list[str]:
    """Names of the worlds shipped in ``robot_sim/worlds/``."""
    return sorted(p.stem for p in WORLDS_DIR.glob("*.toml"))


def world_path(name_or_path: str | Path) -> Path:
    """Resolve a shipped world's name (``"course"``) or a path to a world file.

    A name without a directory part and without ``.toml`` is looked up in ``robot_sim/worlds``;
    anything else is taken as a path.  Raises :class:`FileNotFoundError` if nothing is found.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        A shipped world's name or a path.

    Returns
    -------
    pathlib.Path
        The world file.
    """
    s = str(name_or_path)
    p = Path(s)
    if not s.endswith(".toml") and p.parent == Path(".") and not p.exists():
        cand = WORLDS_DIR / f"{s}.toml"
        if cand.is_file():
            return cand
        raise FileNotFoundError(f"no shipped world named {s!r} (shipped: {', '.join(shipped_worlds()) or 'none'})")
    if not p.is_file():
        raise FileNotFoundError(f"world file not found: {s}")
    return p


def load_world(name_or_path: str | Path) -> "World":
    """:meth:`World.load` after :func:`world_path`.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        A shipped world's name or a path to a world file.

    Returns
    -------
    World
        The loaded world.
    """
    return World.load(world_path(name_or_path))


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=float)
    a.flags.writeable = False
    return a


def _frozen(a: np.ndarray) -> np.ndarray:
    """``a`` (a fresh float array) made read-only in place."""
    a.flags.writeable = False
    return a


def box_segments(cx: float, cy: float, sx: float, sy: float, yaw: float) -> np.ndarray:
    """The 4 edges of a box.

    Parameters
    ----------
    cx, cy : float
        Centre, m.
    sx, sy : float
        Size along the box's own x and y axes, m.
    yaw : float
        Rotation, rad.

    Returns
    -------
    numpy.ndarray
        (4, 4) rows [ax, ay, bx, by], m.
    """
    c, s = math.cos(yaw), math.sin(yaw)
    hx, hy = 0.5 * sx, 0.5 * sy
    local = [(hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy)]
    corners = [(cx + c * px - s * py, cy + s * px + c * py) for px, py in local]
    return np.array([[*corners[i], *corners[(i + 1) % 4]] for i in range(4)], dtype=float)


@dataclass(frozen=True, eq=False)
class World:
    """Obstacles, start/finish and route.  Arrays are read-only; lengths in m, angles in rad.

    Parameters
    ----------
    segments : numpy.ndarray
        (S, 4) rows [ax, ay, bx, by]: walls + polylines + box edges.
    circles : numpy.ndarray
        (C, 3) rows [cx, cy, r].
    start_pose : numpy.ndarray
        (3,) [x, y, theta] of the robot at the start.
    start_line, finish_line : numpy.ndarray
        (2, 2) end points of the lines crossed at the start and at the finish.
    route : numpy.ndarray
        (K, 2) waypoints for a simulated operator.
    boxes : numpy.ndarray, optional
        (B, 5) rows [cx, cy, sx, sy, yaw] (their edges are also in ``segments``).
    movers : tuple of robot_sim.movers.Mover, optional
        Moving obstacles; not in the arrays above (see :meth:`at`).
    name, description, source : str, optional
        Labels: the world's name, a description and the file it came from.
    """

    segments: np.ndarray
    circles: np.ndarray
    start_pose: np.ndarray
    start_line: np.ndarray
    finish_line: np.ndarray
    route: np.ndarray
    boxes: np.ndarray = field(default_factory=lambda: _ro(np.zeros((0, 5))))
    movers: tuple = ()
    name: str = ""
    description: str = ""
    source: str = ""

    # -- loading -------------------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path) -> "World":
        """Load a world file; raises :class:`WorldError` (a ValueError) naming file and field."""
        path = Path(path)
        return cls.from_dict(read_world_file(path), source=str(path), default_name=path.stem)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "<world>", default_name: str = "") -> "World":
        """Build a world from the parsed TOML structure (see the module doc)."""
        p = _Parser(source)
        known = {
            "name",
            "description",
            "start_pose",
            "start_line",
            "finish_line",
            "route",
            "centreline",
            "segments",
            "polylines",
            "boxes",
            "circles",
            "movers",
        }
        p.no_unknown(data, known, "")
        if "centreline" in data:  # a course file (robot_sim.course): the centreline is the route
            if "route" in data:
                p.fail("route", "a course gives its centreline, not a route")
            data = {**data, "route": data["centreline"]}
        name = p.string(data.get("name", default_name), "name")
        description = p.string(data.get("description", ""), "description")
        start_pose = p.numbers(p.required(data, "start_pose", ""), "start_pose", 3)
        start_line = p.points(p.required(data, "start_line", ""), "start_line", exact=2)
        finish_line = p.points(p.required(data, "finish_line", ""), "finish_line", exact=2)
        route = p.points(p.required(data, "route", ""), "route", minimum=2)
        for key, line in (("start_line", start_line), ("finish_line", finish_line)):
            if np.allclose(line[0], line[1]):
                raise WorldError(source, key, "the two end points coincide")

        segs: list[np.ndarray] = []
        for i, t in enumerate(p.tables(data, "segments")):
            f = f"segments[{i}]"
            p.no_unknown(t, {"a", "b"}, f)
            a = p.numbers(p.required(t, "a", f), f + ".a", 2)
            b = p.numbers(p.required(t, "b", f), f + ".b", 2)
            if np.array_equal(a, b):
                raise WorldError(source, f, "a and b coincide (zero-length segment)")
            segs.append(np.concatenate([a, b])[None, :])
        for i, t in enumerate(p.tables(data, "polylines")):
            f = f"polylines[{i}]"
            p.no_unknown(t, {"points", "closed"}, f)
            pts = p.points(p.required(t, "points", f), f + ".points", minimum=2)
            closed = t.get("closed", False)
            if not isinstance(closed, bool):
                raise WorldError(source, f + ".closed", f"expected true or false, got {closed!r}")
            if closed:
                pts = np.vstack([pts, pts[:1]])
            rows = np.hstack([pts[:-1], pts[1:]])
            if np.any(np.all(rows[:, :2] == rows[:, 2:], axis=1)):
                raise WorldError(source, f + ".points", "two consecutive points coincide")
            segs.append(rows)
        boxes = []
        for i, t in enumerate(p.tables(data, "boxes")):
            f = f"boxes[{i}]"
            p.no_unknown(t, {"center", "size", "yaw"}, f)
            c = p.numbers(p.required(t, "center", f), f + ".center", 2)
            s = p.numbers(p.required(t, "size", f), f + ".size", 2)
            if np.any(s <= 0):
                raise WorldError(source, f + ".size", f"both sizes must be > 0 m, got {s.tolist()}")
            yaw = p.number(t.get("yaw", 0.0), f + ".yaw")
            boxes.append([c[0], c[1], s[0], s[1], yaw])
            segs.append(box_segments(c[0], c[1], s[0], s[1], yaw))
        circles = []
        for i, t in enumerate(p.tables(data, "circles")):
            f = f"circles[{i}]"
            p.no_unknown(t, {"center", "radius"}, f)
            c = p.numbers(p.required(t, "center", f), f + ".center", 2)
            r = p.number(p.required(t, "radius", f), f + ".radius")
            if r <= 0:
                raise WorldError(source, f + ".radius", f"must be > 0 m, got {r}")
            circles.append([c[0], c[1], r])
        movers = movers_mod.parse(p.tables(data, "movers"), p)
        return cls(
            segments=_ro(np.vstack(segs) if segs else np.zeros((0, 4))),
            circles=_ro(np.array(circles, dtype=float).reshape(-1, 3)),
            start_pose=_ro(start_pose),
            start_line=_ro(start_line),
            finish_line=_ro(finish_line),
            route=_ro(route),
            boxes=_ro(np.array(boxes, dtype=float).reshape(-1, 5)),
            movers=movers,
            name=name,
            description=description,
            source=source,
        )

    @classmethod
    def from_arrays(
        cls,
        segments=(),
        circles=(),
        *,
        start_pose=(0.0, 0.0, 0.0),
        start_line=((0.0, -1.0), (0.0, 1.0)),
        finish_line=((1.0, -1.0), (1.0, 1.0)),
        route=((0.0, 0.0), (1.0, 0.0)),
        movers=(),
        name: str = "",
        description: str = "",
    ) -> "World":
        """A world from arrays (tests, generated scenes); no file involved.  ``movers``: a
        sequence of :class:`robot_sim.movers.Mover`."""
        return cls(
            segments=_ro(np.asarray(segments, dtype=float).reshape(-1, 4)),
            circles=_ro(np.asarray(circles, dtype=float).reshape(-1, 3)),
            start_pose=_ro(np.asarray(start_pose, dtype=float)),
            start_line=_ro(np.asarray(start_line, dtype=float)),
            finish_line=_ro(np.asarray(finish_line, dtype=float)),
            route=_ro(np.asarray(route, dtype=float)),
            movers=tuple(movers),
            name=name,
            description=description,
            source="<arrays>",
        )

    # -- the world at a time -------------------------------------------------------------------
    def at(self, t: float) -> "World":
        """The world at world time ``t`` (s) as a static world: this world's obstacles plus every
        mover where it is at ``t`` (a circle in ``circles``; a box in ``boxes`` and its 4 edges in
        ``segments``).  Without movers it is this world itself.

        Parameters
        ----------
        t : float
            World time, s (robot_sim.movers).

        Returns
        -------
        World
            A world without movers; name, lines, route and source as this one's.
        """
        if not self.movers:
            return self
        return self.placed(self.mover_states(t))

    def placed(self, rows) -> "World":
        """This world with its movers where ``rows`` say (a static world, as :meth:`at`): e.g.
        the ground truth a robot reported.

        Parameters
        ----------
        rows : array_like
            (N, 5) rows [x, y, vx, vy, yaw] of this world's N movers, in file order.

        Returns
        -------
        World
            A world without movers.
        """
        circles, boxes = movers_mod.geometry(self.movers, rows)
        edges = [box_segments(*b) for b in boxes.tolist()]
        return dataclasses.replace(
            self,
            segments=_frozen(np.concatenate([self.segments, *edges])),
            circles=_frozen(np.concatenate([self.circles, circles])),
            boxes=_frozen(np.concatenate([self.boxes, boxes])),
            movers=(),
        )

    def mover_states(self, t: float) -> np.ndarray:
        """Ground truth of the movers; see :func:`robot_sim.movers.states`.

        Parameters
        ----------
        t : float
            World time, s.

        Returns
        -------
        numpy.ndarray
            (N, 5) rows [x, y, vx, vy, yaw] of the movers in file order (m, m/s, rad; Sigma_GL).
        """
        return movers_mod.states(self.movers, t)

    # -- queries -------------------------------------------------------------------------------
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of all obstacles."""
        xs = [
            self.segments[:, 0],
            self.segments[:, 2],
            self.circles[:, 0] - self.circles[:, 2],
            self.circles[:, 0] + self.circles[:, 2],
        ]
        ys = [
            self.segments[:, 1],
            self.segments[:, 3],
            self.circles[:, 1] - self.circles[:, 2],
            self.circles[:, 1] + self.circles[:, 2],
        ]
        x = np.concatenate(xs)
        y = np.concatenate(ys)
        if x.size == 0:
            return (0.0, 0.0, 0.0, 0.0)
        return (float(x.min()), float(y.min()), float(x.max()), float(y.max()))

    def crosses_start(self, p0, p1) -> bool:
        """Whether the move p0 -> p1 crosses the start line.

        Parameters
        ----------
        p0, p1 : sequence of float
            The move's end points (x, y), m.

        Returns
        -------
        bool
            True when it crosses (touching counts).
        """
        return segments_cross(self.start_line, p0, p1)

    def crosses_finish(self, p0, p1) -> bool:
        """Whether the move p0 -> p1 crosses the finish line (touching counts).

        Parameters
        ----------
        p0, p1
            As for :meth:`crosses_start`.
        """
        return segments_cross(self.finish_line, p0, p1)


TABLES = ("segments", "polylines", "boxes", "circles", "movers")  # arrays of tables: a base's come first


def read_world_file(path: str | Path) -> dict[str, Any]:
    """The parsed TOML of a world file with its ``base`` merged in.

    ``base = "course"`` (a shipped name, or a path relative to this file) takes everything from
    that file: its keys, unless this file sets them too, and its tables of obstacles and movers
    (:data:`TABLES`) followed by this file's.  A base may not have a base itself.  Raises
    :class:`WorldError` naming the file and ``(syntax)`` or ``base``.

    Parameters
    ----------
    path : str or pathlib.Path
        The world file.
    """
    data = _read_toml(Path(path))
    if "base" not in data:
        return data
    src, base = str(path), data["base"]
    if not isinstance(base, str):
        raise WorldError(src, "base", f"expected a world's name or path, got {base!r}")
    rel = Path(path).parent / base
    try:
        base_path = rel if base.endswith(".toml") and rel.is_file() else world_path(base)
    except FileNotFoundError as err:
        raise WorldError(src, "base", str(err)) from None
    under = _read_toml(base_path)
    if "base" in under:
        raise WorldError(src, "base", f"{base_path} has a base itself (one level only)")
    merged = {**under, **{k: v for k, v in data.items() if k not in TABLES and k != "base"}}
    for key in TABLES:
        if key in under or key in data:
            merged[key] = [*_table_list(under.get(key, [])), *_table_list(data.get(key, []))]
    return merged


def _table_list(v) -> list:
    return v if isinstance(v, list) else [v]  # a malformed value is named by World.from_dict


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise WorldError(str(path), "(syntax)", f"not valid TOML: {exc}".replace("\n", " ")) from None


def _line_floats(line) -> tuple[float, float, float, float]:
    (ax, ay), (bx, by) = np.asarray(line, dtype=float).tolist()
    return ax, ay, bx, by


def segments_cross(line, p0, p1) -> bool:
    """Whether segment p0-p1 intersects segment ``line``; touching counts.

    Parameters
    ----------
    line : array_like
        (2, 2) end points of the line, m.
    p0, p1 : sequence of float
        The other segment's end points (x, y), m.

    Returns
    -------
    bool
        True when they intersect.
    """
    return _cross(*_line_floats(line), float(p0[0]), float(p0[1]), float(p1[0]), float(p1[1]))


def _orient(ux: float, uy: float, vx: float, vy: float, wx: float, wy: float) -> float:
    """Twice the signed area of the triangle u, v, w: > 0 when w lies left of u -> v."""
    return (vx - ux) * (wy - uy) - (vy - uy) * (wx - ux)


def _cross(ax: float, ay: float, bx: float, by: float, px: float, py: float, qx: float, qy: float) -> bool:
    """:func:`segments_cross` on floats: line a-b against the move p-q."""
    d1 = _orient(ax, ay, bx, by, px, py)
    d2 = _orient(ax, ay, bx, by, qx, qy)
    d3 = _orient(px, py, qx, qy, ax, ay)
    d4 = _orient(px, py, qx, qy, bx, by)
    if d1 * d2 > 0 or d3 * d4 > 0:
        return False
    if d1 == 0 and d2 == 0:  # collinear: do the projections overlap?
        return (
            min(px, qx) <= max(ax, bx)
            and min(ax, bx) <= max(px, qx)
            and min(py, qy) <= max(ay, by)
            and min(ay, by) <= max(py, qy)
        )
    return True


def signed_area(points) -> float:
    """Shoelace signed area of a closed polygon; negative when the points run clockwise.

    Parameters
    ----------
    points : array_like
        (K, 2) vertices, m.

    Returns
    -------
    float
        Area, m².
    """
    p = np.asarray(points, dtype=float)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


class _Parser:
    """Field checks that raise :class:`WorldError` naming the source and the field."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, fieldname: str, message: str):
        raise WorldError(self.source, fieldname, message)

    def no_unknown(self, table: dict, known: set[str], where: str) -> None:
        for k in table:
            if k not in known:
                self.fail(f"{where}.{k}" if where else k, f"unknown key (known: {', '.join(sorted(known))})")

    def required(self, table: dict, key: str, where: str) -> Any:
        if key not in table:
            self.fail(f"{where}.{key}" if where else key, "missing")
        return table[key]

    def string(self, v: Any, f: str) -> str:
        if not isinstance(v, str):
            self.fail(f, f"expected a string, got {v!r}")
        return v

    def number(self, v: Any, f: str) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(f, f"expected a number, got {v!r}")
        if not math.isfinite(v):
            self.fail(f, f"must be finite, got {v!r}")
        return float(v)

    def numbers(self, v: Any, f: str, n: int) -> np.ndarray:
        if not isinstance(v, list) or len(v) != n:
            self.fail(f, f"expected {n} numbers, got {v!r}")
        return np.array([self.number(x, f"{f}[{i}]") for i, x in enumerate(v)], dtype=float)

    def points(self, v: Any, f: str, exact: int | None = None, minimum: int = 1) -> np.ndarray:
        if not isinstance(v, list):
            self.fail(f, f"expected a list of [x, y] points, got {v!r}")
        if exact is not None and len(v) != exact:
            self.fail(f, f"expected {exact} points [x, y], got {len(v)}")
        if len(v) < minimum:
            self.fail(f, f"expected at least {minimum} points [x, y], got {len(v)}")
        return np.array([self.numbers(x, f"{f}[{i}]", 2) for i, x in enumerate(v)], dtype=float).reshape(-1, 2)

    def tables(self, data: dict, key: str) -> list[dict]:
        v = data.get(key, [])
        if not isinstance(v, list) or not all(isinstance(t, dict) for t in v):
            self.fail(key, f"expected an array of tables ([[{key}]]), got {v!r}")
        return v
