"""Courses as files: one format, one validator (``python -m robot_sim.course FILE...``).

A course is a world file (:mod:`robot_sim.world`: lengths in metres, angles in radians,
global frame x east, y north, theta CCW) whose ``route`` is replaced by a ``centreline``::

    name = "narrow"                            # optional (default: the file's stem)
    description = "..."                        # optional
    start_pose = [1.0, 5.4, 0.0]               # x, y, theta of the robot at the start
    start_line = [[1.8, 4.8], [1.8, 6.0]]      # crossed once when the run starts
    finish_line = [[0.0, 4.2], [1.2, 4.2]]     # crossed once when the run ends
    centreline = [[1.0, 5.4], [8.4, 5.4], ...] # the way the course goes, start to finish

    [[polylines]]  points = [[x, y], ...], closed = true|false     # chains of walls
    [[segments]]   a = [x, y], b = [x, y]                           # single walls
    [[boxes]]      center = [x, y], size = [sx, sy], yaw = 0.0      # rectangles
    [[circles]]    center = [x, y], radius = r                      # pillars
    [[movers]]     shape = "circle"|"box", waypoints = [...], speed, mode, ...  # people, carts
                   (robot_sim.movers: walking paths as functions of time)

The **centreline** is what a subject knows about the course, as a person who walked it once
would: which way it goes (the middle of its corridors, in driving order).  It is *not* a route:
it may run straight through obstacles, and nobody drives it; the simulated subjects choose
their way locally from what their camera shows (device_sim.perception, device_sim.subject).
A ``route`` key in a course file is an error.

Checks (each failure raises :class:`CourseError`, one line naming the file and the key):
every key and table of the world format; ``centreline`` present, >= 2 points, no two
consecutive points equal; the robot's footprint at ``start_pose`` is free (of the movers too,
where they are at time 0) and the start pose
is within ``START_NEAR_M`` of the first centreline point; the start line and the finish line
each cross the centreline exactly once, the start line before the finish line.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robot_sim.collision import clearance
from robot_sim.world import World, WorldError, read_world_file, segments_cross, world_path

START_NEAR_M = 1.0  # the start pose must be this close to the centreline's first point


class CourseError(ValueError):
    """A course file problem: ``FILE: key: message`` on one line."""


@dataclass(frozen=True, eq=False)
class Course:
    """A checked course: its world and the centreline the subjects follow.

    Parameters
    ----------
    world : World
        Obstacles, start pose, start and finish lines.
    centreline : numpy.ndarray, shape (K, 2)
        The way the course goes, world frame, m, in driving order.
    """

    world: World
    centreline: np.ndarray  # (K, 2), driving order

    @property
    def length_m(self) -> float:
        """Length of the centreline, m."""
        return float(np.hypot(*np.diff(self.centreline, axis=0).T).sum())


def _crossings(line, pts: np.ndarray) -> list[float]:
    """Arc lengths along the centreline at which it crosses ``line``."""
    (ax, ay), (bx, by) = np.asarray(line, dtype=float)
    out, s0 = [], 0.0
    for p, q in zip(pts[:-1], pts[1:]):
        leg = float(math.hypot(*(q - p)))
        if segments_cross(line, p, q):
            ex, ey = bx - ax, by - ay
            den = (q[0] - p[0]) * ey - (q[1] - p[1]) * ex
            u = 0.0 if den == 0.0 else ((ax - p[0]) * ey - (ay - p[1]) * ex) / den
            out.append(s0 + min(max(u, 0.0), 1.0) * leg)
        s0 += leg
    return out


def validate(world: World, src: str, D: float, length: float) -> np.ndarray:
    """The checks beyond the world format; returns the centreline.

    Parameters
    ----------
    world : World
        The parsed world of the course file.
    src : str
        The file, for the error messages.
    D : float
        The robot's half-width, m.
    length : float
        The robot's length, m.

    Returns
    -------
    numpy.ndarray, shape (K, 2)
        The centreline, m; CourseError naming the key when a check fails.
    """
    pts = np.asarray(world.route, dtype=float)
    if np.any(np.all(pts[1:] == pts[:-1], axis=1)):
        raise CourseError(f"{src}: centreline: two consecutive points coincide")
    pose = world.start_pose
    if clearance(world.at(0.0), pose, D, length) <= 0.0:
        raise CourseError(
            f"{src}: start_pose: the robot's footprint ({2 * D:g} m x {length:g} m) at "
            f"{pose.tolist()} touches an obstacle"
        )
    gap = math.hypot(pose[0] - pts[0, 0], pose[1] - pts[0, 1])
    if gap > START_NEAR_M:
        raise CourseError(
            f"{src}: start_pose: {gap:.2f} m from the centreline's first point (at most {START_NEAR_M:g} m)"
        )
    legs = {}
    for key, line in (("start_line", world.start_line), ("finish_line", world.finish_line)):
        crossing = _crossings(line, pts)
        if len(crossing) != 1:
            raise CourseError(f"{src}: {key}: must cross the centreline once, crosses it {len(crossing)} times")
        legs[key] = crossing[0]
    if legs["start_line"] > legs["finish_line"]:
        raise CourseError(f"{src}: finish_line: crossed before the start_line along the centreline")
    return pts


def load_course(name_or_path: str | Path, D: float = 0.19, length: float = 0.45) -> Course:
    """Load and check a course file (a shipped name such as ``"narrow"`` or a path) for a
    robot of half-width ``D`` and ``length`` (m).  Raises :class:`CourseError`.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        A shipped course name or a TOML file.
    D : float, optional
        The robot's half-width, m.
    length : float, optional
        The robot's length, m.

    Returns
    -------
    Course
        The world and its centreline.
    """
    try:
        path = world_path(name_or_path)
    except FileNotFoundError as err:
        raise CourseError(str(err)) from None
    src = str(path)
    try:
        data = read_world_file(path)  # with its base (robot_sim.world) merged in
    except WorldError as err:
        raise CourseError(str(err)) from None
    if "route" in data:
        raise CourseError(f"{src}: route: a course gives its centreline, not a hand-written route")
    if "centreline" not in data:
        raise CourseError(f"{src}: centreline: missing (the way the course goes, start to finish)")
    try:
        world = World.from_dict(data, source=src, default_name=path.stem)
    except WorldError as err:
        field = "centreline" + err.field[len("route") :] if err.field.startswith("route") else err.field
        raise CourseError(f"{src}: {field}: {err.message}") from None
    return Course(world, validate(world, src, D, length))


def _main(argv: list[str]) -> int:
    if not argv:
        print("usage: python -m robot_sim.course FILE_OR_NAME...", file=sys.stderr)
        return 2
    bad = 0
    for arg in argv:
        try:
            c = load_course(arg)
        except CourseError as err:
            print(f"error: {err}", file=sys.stderr)
            bad += 1
            continue
        w = c.world
        print(
            f"ok: {w.source}: {w.name}: centreline {c.length_m:.1f} m, {len(w.segments)} wall segments, "
            f"{len(w.circles)} circles, {len(w.movers)} movers"
        )
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv[1:]))
