"""A robot whose step is blocked by contact still turns when its wheels can roll free
(robot_sim.collision.turn_in_contact): the wedge subject A's no-assist run got stuck in."""

import math

import pytest

from robot_sim.collision import SHOVE_STEPS_M, collides, turn_in_contact
from robot_sim.world import load_world

D, LENGTH = 0.19, 0.45
# subject A, course, no assist (before this change): nose on the corner (3.4, 1.0) of the chicane box
WEDGE = (3.609, 0.882)
# that box and the course's outer walls as they were then (the course's obstacles moved since)
WEDGE_WORLD = {
    "start_pose": [1.0, 5.1, 0.0],
    "start_line": [[1.8, 4.2], [1.8, 6.0]],
    "finish_line": [[0.0, 3.6], [1.8, 3.6]],
    "centreline": [[1.0, 5.1], [7.1, 5.1], [0.9, 4.0]],
}
WEDGE_TABLES = """
[[polylines]]
points = [[0.0, 0.0], [8.0, 0.0], [8.0, 6.0], [0.0, 6.0]]
closed = true
[[boxes]]
center = [3.2, 1.4]
size = [0.4, 0.8]
"""


@pytest.fixture(scope="module")
def course(tmp_path_factory):
    path = tmp_path_factory.mktemp("wedge") / "wedge.toml"
    path.write_text("".join(f"{k} = {v}\n" for k, v in WEDGE_WORLD.items()) + WEDGE_TABLES)
    return load_world(str(path))


def test_the_wedge_blocks_a_pure_turn(course):
    free = [th for th in range(120, 185) if not collides(course, (*WEDGE, math.radians(th)), D, LENGTH)]
    assert free and min(free) > 125 and max(free) < 175  # turning in place alone cannot leave
    assert collides(course, (*WEDGE, math.radians(max(free) + 1)), D, LENGTH)


def test_a_turn_pressed_on_the_corner_rolls_the_robot_back_along_its_heading(course):
    th = math.radians(150.0)
    assert not collides(course, (*WEDGE, th), D, LENGTH)
    heading = th
    x, y = WEDGE
    for _ in range(200):  # 0.6 rad/s for 2 s in 100 Hz steps
        heading += 0.006
        got = turn_in_contact(course, x, y, heading, D, LENGTH)
        assert got is not None
        dx, dy = got[0] - x, got[1] - y
        assert math.hypot(dx, dy) <= max(SHOVE_STEPS_M) + 1e-12
        assert abs(-math.sin(heading) * dx + math.cos(heading) * dy) < 1e-12  # never sideways
        assert not collides(course, (*got, heading), D, LENGTH)
        x, y = got
    assert math.degrees(heading) > 200.0 and math.hypot(x - WEDGE[0], y - WEDGE[1]) > 0.005


def test_a_turn_that_needs_more_than_a_roll_is_refused(course):
    # flat against the bottom wall, broadside: turning 90 deg at once would put the nose through it
    pose = (2.0, 0.19 + 1e-4, 0.0)
    assert not collides(course, pose, D, LENGTH)
    assert turn_in_contact(course, pose[0], pose[1], math.pi / 2, D, LENGTH) is None
