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


def test_narrow_course_has_the_features_it_promises():
    """0.6 m passages for the 0.38 m robot, a pillar hidden behind the top-right corner, an alcove."""
    w = load_course("narrow").world
    # a 0.6 m probe fits through each passage, a 0.7 m one does not
    passages = [
        ((3.5, 5.1), 0.0),
        ((8.1, 4.0), -math.pi / 2),
        ((4.6, 0.3), math.pi),
        ((0.9, 2.0), math.pi / 2),
        ((0.3, 3.2), math.pi / 2),
    ]
    for (x, y), h in passages:
        assert not collides(w, (x, y, h), 0.295, 0.2), (x, y)
        assert collides(w, (x, y, h), 0.35, 0.2), (x, y)
    # from the top corridor the pillar is behind the island's corner: a ray aimed at its
    # centre stops short of it
    for x in (6.0, 6.5, 7.0):
        eye = (x, 5.4)
        d_pillar = math.hypot(8.6 - x, 4.0 - 5.4) - 0.2
        r = ray_ranges(eye, np.array([math.atan2(4.0 - 5.4, 8.6 - x)]), w.segments, np.zeros((0, 3)))[0]
        assert r < d_pillar, x
    # the alcove: open to the north, closed 1 m deep
    down = ray_ranges((5.4, 0.6), np.array([-math.pi / 2]), w.segments, w.circles)[0]
    assert down == pytest.approx(1.6)
