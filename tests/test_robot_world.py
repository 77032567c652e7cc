"""World files: the shipped course and malformed files."""

import math

import numpy as np
import pytest

from robot_sim.collision import clearance, collides, path_clearance
from robot_sim.params import RobotParams
from robot_sim.world import World, WorldError, load_world, segments_cross, shipped_worlds, signed_area, world_path

P = RobotParams()


@pytest.fixture(scope="module")
def course():
    return load_world("course")


def test_course_loads(course):
    assert "course" in shipped_worlds()
    assert world_path("course").name == "course.toml"
    assert course.name == "course" and course.description
    assert course.segments.shape == (4 + 5 * 4, 4)  # outer walls + 5 boxes
    assert course.circles.shape == (1, 3)
    assert course.boxes.shape == (5, 5)
    xmin, ymin, xmax, ymax = course.bounds()
    assert (xmin, ymin, xmax, ymax) == (0.0, 0.0, 8.0, 6.0)
    assert not course.segments.flags.writeable


def test_course_is_clockwise(course):
    assert signed_area(course.route) < 0
    assert signed_area(course.route[::-1]) > 0


def test_route_starts_at_start_pose_and_does_not_collide(course):
    np.testing.assert_allclose(course.route[0], course.start_pose[:2])
    assert not collides(course, course.start_pose, P.D, P.length)
    assert clearance(course, course.start_pose, P.D, P.length) > 0.3


def test_course_has_a_centreline_not_a_route():
    """The route is the course's centreline (robot_sim.course): it runs past the obstacles'
    edges, nobody drives it (no hand-written route through the obstacles)."""
    from robot_sim.course import load_course

    assert np.array_equal(load_course("course").centreline, course_route())
    a, b = course_route()[:2]  # the top corridor's middle runs 0.3 m from the cabinet's edge
    gaps = [clearance(load_world("course"), (*(a + s * (b - a)), 0.0), P.D, P.length) for s in np.linspace(0, 1, 61)]
    assert min(gaps) < 0.15  # a robot on it would pass the cabinet at ~0.1 m: no avoidance planned in


def course_route():
    return load_world("course").route


def test_route_crosses_start_then_finish_once_each(course):
    legs = list(zip(course.route[:-1], course.route[1:]))
    starts = [i for i, (a, b) in enumerate(legs) if course.crosses_start(a, b)]
    finishes = [i for i, (a, b) in enumerate(legs) if course.crosses_finish(a, b)]
    assert len(starts) == 1 and len(finishes) == 1
    assert starts[0] < finishes[0]
    assert starts[0] == 0  # the first leg leaves the start box
    assert finishes[0] == len(legs) - 1


def test_course_passages_at_least_0p8m(course):
    """Each obstacle is passable: a 0.8 m wide square-ended probe fits beside it."""
    probe_half = 0.4
    probes = [
        ((4.0, 4.7), 0.0),
        ((7.45, 3.0), math.pi / 2),
        ((5.0, 1.3), math.pi),
        ((3.2, 0.5), math.pi),
        ((1.35, 2.7), math.pi / 2),
    ]
    for (x, y), h in probes:
        assert not collides(course, (x, y, h), probe_half, 0.5), (x, y)


def test_segments_cross():
    line = [[0.0, -1.0], [0.0, 1.0]]
    assert segments_cross(line, (-1, 0), (1, 0))
    assert segments_cross(line, (-1, 1), (0, 1))  # touching an end point
    assert not segments_cross(line, (0.1, 0), (1, 0))
    assert not segments_cross(line, (-1, 2), (1, 2))
    assert segments_cross(line, (0, 0.5), (0, 3))  # collinear overlap
    assert not segments_cross(line, (0, 2), (0, 3))  # collinear, disjoint


GOOD = """
name = "t"
start_pose = [0.0, 0.0, 0.0]
start_line = [[1.0, -1.0], [1.0, 1.0]]
finish_line = [[2.0, -1.0], [2.0, 1.0]]
route = [[0.0, 0.0], [3.0, 0.0]]
[[segments]]
a = [0.0, 2.0]
b = [3.0, 2.0]
[[polylines]]
points = [[0.0, -2.0], [3.0, -2.0], [3.0, -3.0]]
closed = true
[[boxes]]
center = [5.0, 0.0]
size = [1.0, 2.0]
yaw = 0.3
[[circles]]
center = [4.0, 4.0]
radius = 0.5
"""


def test_good_file_loads(tmp_path):
    f = tmp_path / "t.toml"
    f.write_text(GOOD)
    w = World.load(f)
    assert w.segments.shape == (1 + 3 + 4, 4)
    np.testing.assert_allclose(w.segments[0], [0, 2, 3, 2])
    np.testing.assert_allclose(w.segments[3], [3, -3, 0, -2])  # closing segment
    np.testing.assert_allclose(w.circles, [[4, 4, 0.5]])
    assert load_world(f).name == "t"
    assert load_world(str(f)).segments.shape == (8, 4)


BAD = [  # (replace old -> new in GOOD, field the message must name)
    ("start_pose = [0.0, 0.0, 0.0]\n", "", "start_pose"),
    ("[0.0, 0.0, 0.0]", "[0.0, 0.0]", "start_pose"),
    ("[0.0, 0.0, 0.0]", '[0.0, "x", 0.0]', "start_pose[1]"),
    ("route = [[0.0, 0.0], [3.0, 0.0]]", "route = [[0.0, 0.0]]", "route"),
    ("finish_line = [[2.0, -1.0], [2.0, 1.0]]", "finish_line = [[2.0, 1.0], [2.0, 1.0]]", "finish_line"),
    ("size = [1.0, 2.0]", "size = [1.0, -2.0]", "boxes[0].size"),
    ("size = [1.0, 2.0]", "size = [1.0]", "boxes[0].size"),
    ("yaw = 0.3", 'yaw = "north"', "boxes[0].yaw"),
    ("radius = 0.5", "radius = 0.0", "circles[0].radius"),
    ("radius = 0.5", 'radius = "big"', "circles[0].radius"),
    ("radius = 0.5", "radius = nan", "circles[0].radius"),
    ("radius = 0.5", "radius = 0.5\ncolour = 1", "circles[0].colour"),
    ("b = [3.0, 2.0]", "b = [0.0, 2.0]", "segments[0]"),
    ("b = [3.0, 2.0]", "", "segments[0].b"),
    ("closed = true", "closed = 1", "polylines[0].closed"),
    ('name = "t"', 'name = "t"\nwalls = 3', "walls"),
    ("[[segments]]\na = [0.0, 2.0]\nb = [3.0, 2.0]\n", "segments = 3\n", "segments"),
    ('name = "t"', "name = 5", "name"),
    ('name = "t"', 'name = "t', "(syntax)"),
]


@pytest.mark.parametrize("old, new, field", BAD, ids=[b[2] + ":" + b[1][:12] for b in BAD])
def test_bad_file_names_file_and_field(tmp_path, old, new, field):
    assert old in GOOD
    f = tmp_path / "bad_world.toml"
    f.write_text(GOOD.replace(old, new, 1))
    with pytest.raises(ValueError) as exc:
        World.load(f)
    assert isinstance(exc.value, WorldError)
    assert exc.value.field == field
    msg = str(exc.value)
    assert "bad_world.toml" in msg and field in msg


def test_unknown_world_name():
    with pytest.raises(FileNotFoundError, match="course"):
        world_path("no_such_world")
    with pytest.raises(FileNotFoundError):
        world_path("/nonexistent/dir/w.toml")
