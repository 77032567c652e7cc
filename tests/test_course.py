"""Courses as files (robot_sim.course): the shipped courses load, every check fails with one
line naming the file and the key."""

import math
import subprocess
import sys

import numpy as np
import pytest

from robot_sim.collision import collides
from robot_sim.course import CourseError, load_course
from robot_sim.lrf import ray_ranges
from robot_sim.world import shipped_worlds

GOOD = """
start_pose = [0.0, 0.0, 0.0]
start_line = [[0.5, -0.6], [0.5, 0.6]]
finish_line = [[3.5, -0.6], [3.5, 0.6]]
centreline = [[0.0, 0.0], [4.0, 0.0]]
[[polylines]]
points = [[-1.0, 0.6], [5.0, 0.6], [5.0, -0.6], [-1.0, -0.6]]
closed = true
"""


def write(tmp_path, text, name="c.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("name", ["course", "narrow"])
def test_shipped_courses_load(name):
    assert name in shipped_worlds()
    c = load_course(name)
    assert c.length_m > 15.0
    assert c.world.route is not None and np.array_equal(c.world.route, c.centreline)


def test_a_valid_course_loads(tmp_path):
    c = load_course(write(tmp_path, GOOD))
    assert c.length_m == pytest.approx(4.0)


@pytest.mark.parametrize(
    "edit, key",
    [
        (lambda s: s.replace("centreline = [[0.0, 0.0], [4.0, 0.0]]", ""), "centreline"),
        (lambda s: "route = [[0.0, 0.0], [4.0, 0.0]]\n" + s, "route"),
        (lambda s: s.replace("[[0.0, 0.0], [4.0, 0.0]]", "[[0.0, 0.0]]"), "centreline"),
        (lambda s: s.replace("[[0.0, 0.0], [4.0, 0.0]]", "[[0.0, 0.0], [0.0, 0.0], [4.0, 0.0]]"), "centreline"),
        (lambda s: s.replace("[[0.0, 0.0], [4.0, 0.0]]", '[[0.0, 0.0], [4.0, "x"]]'), "centreline[1][1]"),
        (lambda s: s.replace("start_pose = [0.0, 0.0, 0.0]", "start_pose = [0.0, 0.5, 0.0]"), "start_pose"),
        (lambda s: s.replace("start_pose = [0.0, 0.0, 0.0]", "start_pose = [0.0, 0.0]"), "start_pose"),
        (
            lambda s: s.replace(
                "centreline = [[0.0, 0.0], [4.0, 0.0]]", "centreline = [[-0.5, 0.0], [3.0, 0.0]]"
            ).replace("start_pose = [0.0, 0.0, 0.0]", "start_pose = [0.9, 0.0, 0.0]"),
            "start_pose",
        ),
        (lambda s: s.replace("[[3.5, -0.6], [3.5, 0.6]]", "[[4.5, -0.6], [4.5, 0.6]]"), "finish_line"),
        (lambda s: s.replace("[[0.5, -0.6], [0.5, 0.6]]", "[[0.5, 0.1], [0.5, 0.6]]"), "start_line"),
        (
            lambda s: s.replace("[[0.0, 0.0], [4.0, 0.0]]", "[[4.0, 0.0], [0.0, 0.0]]").replace(
                "start_pose = [0.0, 0.0, 0.0]", "start_pose = [3.9, 0.0, 3.14]"
            ),
            "finish_line",
        ),
        (lambda s: s + "\n[[circles]]\ncenter = [2.0, 0.0]\nradius = -1\n", "circles[0].radius"),
        (lambda s: "speed = 3\n" + s, "speed"),
        (lambda s: s + "\n[[boxes\n", "(syntax)"),
    ],
)
def test_every_check_fails_with_one_line_naming_the_key(tmp_path, edit, key):
    path = write(tmp_path, edit(GOOD))
    with pytest.raises(CourseError) as err:
        load_course(path)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: {key}: "), msg


def test_a_missing_file_is_one_error(tmp_path):
    with pytest.raises(CourseError, match="not found"):
        load_course(tmp_path / "nope.toml")


def test_the_validator_command(tmp_path):
    bad = write(tmp_path, GOOD.replace("start_pose = [0.0, 0.0, 0.0]", "start_pose = [0.0, 0.5, 0.0]"))
    proc = subprocess.run(
        [sys.executable, "-m", "robot_sim.course", "narrow", str(bad)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 1
    assert "ok: " in proc.stdout and "narrow" in proc.stdout
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()]  # one line for the bad file
    assert "start_pose: the robot's footprint" in proc.stderr


def across(w, xy, heading):
    """Free width across the way at ``xy`` (m): the ray casts to the left and to the right."""
    dirs = np.array([heading + math.pi / 2, heading - math.pi / 2])
    return float(ray_ranges(xy, dirs, w.segments, w.circles).sum())


def seen(w, eye, circles):
    """Whether any of 1440 lines of sight all round ``eye`` stops at one of ``circles``."""
    dirs = np.linspace(-math.pi, math.pi, 1440, endpoint=False)
    walls_only = ray_ranges(eye, dirs, w.segments, np.zeros((0, 3)))
    return bool(np.any(ray_ranges(eye, dirs, w.segments, circles) < walls_only - 1e-9))


def test_narrow_course_has_the_features_it_promises():
    """0.6 m passages for the 0.38 m robot, a pillar gate hidden behind the top-right corner,
    a dead-end alcove beside the way (robot_sim/worlds/narrow.toml)."""
    c = load_course("narrow")
    w = c.world
    east, south, west = 0.0, -math.pi / 2, math.pi
    passages = [((4.5, 6.4), east), ((8.4, 3.5), south), ((3.6, 0.6), west)]  # doorway, gate, doorway
    for xy, heading in passages:
        # measured across the way: ~0.6 m, and the 0.45 m x 0.38 m robot fits through ...
        assert 0.55 <= across(w, xy, heading) <= 0.65, xy
        assert not collides(w, (*xy, heading), 0.19, 0.45), xy
        # ... in a 1.2 m corridor: 0.5 m before and after, the way is twice as wide
        for ahead in (-0.5, 0.5):
            at = (xy[0] + ahead * math.cos(heading), xy[1] + ahead * math.sin(heading))
            assert across(w, at, heading) == pytest.approx(1.2), (xy, ahead)
    # the pillar gate is out of sight all round from the whole approach along the top corridor
    # (the island's corner is in the way) and in sight once the robot has turned the corner
    gate = w.circles
    assert len(gate) == 2
    assert not any(seen(w, (x, 6.4), gate) for x in np.arange(0.8, 5.8, 0.1))
    assert seen(w, (8.4, 5.5), gate)
    # the alcove: off the way (the centreline keeps to the corridor), open to the north, a dead
    # end 1 m deep and 0.8 m wide
    assert c.centreline[:, 1].min() == pytest.approx(0.6)
    down = ray_ranges((6.0, 0.6), np.array([south]), w.segments, w.circles)[0]
    assert down == pytest.approx(1.6)
    assert across(w, (6.0, -0.5), south) == pytest.approx(0.8)
