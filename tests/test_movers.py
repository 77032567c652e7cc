"""Moving obstacles (robot_sim.movers): position(t) by hand, the validator, the LRF and the
footprint against the world at t."""

import math

import numpy as np
import pytest

from robot_sim.collision import clearance, collides
from robot_sim.lrf import cast
from robot_sim.movers import Mover
from robot_sim.params import LrfParams, RobotParams
from robot_sim.world import World, WorldError

P = RobotParams()


def mover(waypoints, speed, mode, shape="circle", size=(0.3, 0.3), delay=0.0, phase=0.0, pause=0.0):
    return Mover("m", shape, size, np.asarray(waypoints, float), speed, mode, delay, phase, pause)


# ---- position(t) and velocity(t), derived by hand --------------------------------------------
@pytest.mark.parametrize(
    "waypoints, speed, mode, delay, phase, t, xy, vxy",
    [
        # back and forth on 0 -> 2 m along x at 1 m/s: period 4 s
        ([[0, 0], [2, 0]], 1.0, "back_and_forth", 0.0, 0.0, 0.5, (0.5, 0.0), (1.0, 0.0)),
        ([[0, 0], [2, 0]], 1.0, "back_and_forth", 0.0, 0.0, 2.5, (1.5, 0.0), (-1.0, 0.0)),
        ([[0, 0], [2, 0]], 1.0, "back_and_forth", 0.0, 0.0, 4.0, (0.0, 0.0), (1.0, 0.0)),  # the leg it enters
        ([[0, 0], [2, 0]], 1.0, "back_and_forth", 0.0, 0.0, 9.25, (1.25, 0.0), (1.0, 0.0)),  # 2 periods + 1.25
        # three points back and forth: 0 -> (1,0) -> (1,1) -> (1,0) -> 0, period 4 m
        ([[0, 0], [1, 0], [1, 1]], 1.0, "back_and_forth", 0.0, 0.0, 2.5, (1.0, 0.5), (0.0, -1.0)),
        # a unit square as a loop at 0.5 m/s: period 4 m = 8 s
        ([[0, 0], [1, 0], [1, 1], [0, 1]], 0.5, "loop", 0.0, 0.0, 3.0, (1.0, 0.5), (0.0, 0.5)),
        ([[0, 0], [1, 0], [1, 1], [0, 1]], 0.5, "loop", 0.0, 0.0, 7.0, (0.0, 0.5), (0.0, -0.5)),  # closing leg
        ([[0, 0], [1, 0], [1, 1], [0, 1]], 0.5, "loop", 0.0, 0.0, 8.0, (0.0, 0.0), (0.5, 0.0)),
        # once along a 3-4-5 leg at 1 m/s: 5 s, then it stands
        ([[0, 0], [3, 4]], 1.0, "once", 0.0, 0.0, 2.0, (1.2, 1.6), (0.6, 0.8)),
        ([[0, 0], [3, 4]], 1.0, "once", 0.0, 0.0, 10.0, (3.0, 4.0), (0.0, 0.0)),
        # delay 2 s, phase 0.5 s (0.5 m at 1 m/s): it waits at x = 0.5, then walks
        ([[0, 0], [2, 0]], 1.0, "back_and_forth", 2.0, 0.5, 1.0, (0.5, 0.0), (0.0, 0.0)),
        ([[0, 0], [2, 0]], 1.0, "back_and_forth", 2.0, 0.5, 3.0, (1.5, 0.0), (1.0, 0.0)),
        ([[0, 0], [2, 0]], 1.0, "back_and_forth", 2.0, 0.5, 4.0, (1.5, 0.0), (-1.0, 0.0)),  # turned at 3.5 s
        # a negative time (before the run) is the start point
        ([[0, 0], [2, 0]], 1.0, "loop", 0.0, 0.0, -1.0, (0.0, 0.0), (0.0, 0.0)),
    ],
)
def test_position_and_velocity_by_hand(waypoints, speed, mode, delay, phase, t, xy, vxy):
    m = mover(waypoints, speed, mode, delay=delay, phase=phase)
    np.testing.assert_allclose(m.position(t), xy, atol=1e-12)
    np.testing.assert_allclose(m.velocity(t), vxy, atol=1e-12)


@pytest.mark.parametrize(
    "mode, t, xy, vxy",
    [
        # pause 1 s at each waypoint, 2 m legs at 1 m/s: [pause 0-1, walk 1-3, pause 3-4, walk 4-6]
        ("back_and_forth", 0.5, (0.0, 0.0), (0.0, 0.0)),
        ("back_and_forth", 2.0, (1.0, 0.0), (1.0, 0.0)),
        ("back_and_forth", 3.5, (2.0, 0.0), (0.0, 0.0)),
        ("back_and_forth", 5.0, (1.0, 0.0), (-1.0, 0.0)),
        ("back_and_forth", 6.5, (0.0, 0.0), (0.0, 0.0)),  # period 6 s
        ("once", 2.0, (1.0, 0.0), (1.0, 0.0)),  # once: it pauses before its one leg too
        ("once", 3.5, (2.0, 0.0), (0.0, 0.0)),
    ],
)
def test_pauses_at_the_waypoints(mode, t, xy, vxy):
    m = mover([[0, 0], [2, 0]], 1.0, mode, pause=1.0)
    np.testing.assert_allclose(m.position(t), xy, atol=1e-12)
    np.testing.assert_allclose(m.velocity(t), vxy, atol=1e-12)
    assert m.period == (6.0 if mode == "back_and_forth" else 3.0)


def test_velocity_is_the_derivative_of_position():
    m = mover([[0, 0], [2, 1], [2, 3], [-1, 3]], 1.3, "loop", delay=0.7, phase=0.2, pause=0.4)
    h = 1e-6
    for t in np.linspace(0.8, 30.0, 97):
        x0, x1 = np.array(m.position(t - h)), np.array(m.position(t + h))
        v0, v1 = np.array(m.velocity(t - h)), np.array(m.velocity(t + h))
        if not np.array_equal(v0, v1):  # a turn, a pause beginning or ending within +-h: skip
            continue
        np.testing.assert_allclose((x1 - x0) / (2 * h), m.velocity(t), atol=1e-5)
        assert math.hypot(*m.velocity(t)) in (0.0, pytest.approx(1.3))


def test_box_turns_with_its_path():
    m = mover([[0, 0], [0, 2]], 1.0, "back_and_forth", shape="box", size=(0.8, 0.5))
    assert math.isclose(m.state(0.5)[4], math.pi / 2)
    assert math.isclose(m.state(2.5)[4], -math.pi / 2)
    w = World.from_arrays(movers=[m]).at(0.5)
    np.testing.assert_allclose(w.boxes, [[0.0, 0.5, 0.8, 0.5, math.pi / 2]], atol=1e-12)
    assert w.segments.shape == (4, 4)
    ys = w.segments[:, [1, 3]]
    np.testing.assert_allclose([ys.min(), ys.max()], [0.1, 0.9], atol=1e-12)  # 0.8 m along its travel


def test_world_at_t_adds_movers_and_keeps_the_rest():
    m = mover([[0, 0], [2, 0]], 1.0, "back_and_forth")
    w = World.from_arrays(segments=[[5, -1, 5, 1]], circles=[[4, 4, 0.5]], movers=[m], name="w")
    now = w.at(1.0)
    assert now.movers == () and now.name == "w"
    np.testing.assert_array_equal(now.segments, w.segments)
    np.testing.assert_allclose(now.circles, [[4, 4, 0.5], [1.0, 0.0, 0.15]])
    np.testing.assert_allclose(w.mover_states(1.0), [[1.0, 0.0, 1.0, 0.0, 0.0]])
    assert not now.circles.flags.writeable
    static = World.from_arrays(segments=[[5, -1, 5, 1]])
    assert static.at(3.0) is static


# ---- the validator: one line naming the file and the field -------------------------------------
BASE = {
    "start_pose": [0.0, 0.0, 0.0],
    "start_line": [[0.5, -1.0], [0.5, 1.0]],
    "finish_line": [[3.0, -1.0], [3.0, 1.0]],
    "route": [[0.0, 0.0], [3.0, 0.0]],
}
GOOD = {"shape": "circle", "radius": 0.15, "waypoints": [[1, 2], [1, 4]], "speed": 1.0, "mode": "back_and_forth"}


@pytest.mark.parametrize(
    "change, field, words",
    [
        ({"shape": "triangle"}, "movers[0].shape", "expected one of circle, box, got 'triangle'"),
        ({"shape": None}, "movers[0].shape", "missing"),
        ({"mode": "random"}, "movers[0].mode", "expected one of loop, back_and_forth, once"),
        ({"radius": 0.0}, "movers[0].radius", "must be in [0.05, 1] m, got 0"),
        ({"radius": None}, "movers[0].radius", "missing"),
        ({"size": [0.5, 0.5]}, "movers[0].size", "a circle gives its radius, not a size"),
        ({"speed": 5.0}, "movers[0].speed", "must be in [0.05, 3] m/s, got 5"),
        ({"speed": -1.0}, "movers[0].speed", "must be in [0.05, 3] m/s"),
        ({"speed": "fast"}, "movers[0].speed", "expected a number, got 'fast'"),
        ({"speed": float("nan")}, "movers[0].speed", "must be finite"),
        ({"delay": -1.0}, "movers[0].delay", "must be in [0, 3600] s"),
        ({"phase": 1e5}, "movers[0].phase", "must be in [0, 3600] s"),
        ({"pause": -0.5}, "movers[0].pause", "must be in [0, 600] s, got -0.5"),
        ({"waypoints": [[1, 2]]}, "movers[0].waypoints", "expected at least 2 points"),
        ({"waypoints": [[1, 2], [1, 2]]}, "movers[0].waypoints", "two consecutive points coincide"),
        ({"waypoints": [[1, 2], [1]]}, "movers[0].waypoints[1]", "expected 2 numbers"),
        ({"waypoints": [[0, 0], [1e5, 0]]}, "movers[0].waypoints", "coordinates must be in"),
        ({"waypoints": [[0, i % 2] for i in range(300)]}, "movers[0].waypoints", "at most 256 points, got 300"),
        ({"mode": "loop", "waypoints": [[0, 0], [1, 0], [0, 0]]}, "movers[0].waypoints", "a loop closes itself"),
        ({"colour": "red"}, "movers[0].colour", "unknown key"),
        ({"name": ""}, "movers[0].name", "expected 1 to 64 characters, got 0"),
        ({"name": 3}, "movers[0].name", "expected a string, got 3"),
        ({"shape": "box", "radius": None, "size": [0.5]}, "movers[0].size", "expected 2 numbers"),
        ({"shape": "box", "radius": None, "size": [0.5, 4.0]}, "movers[0].size", "each side must be in [0.05, 3] m"),
        ({"shape": "box"}, "movers[0].radius", "a box gives its size, not a radius"),
    ],
)
def test_validator_names_the_field(change, field, words):
    table = {k: v for k, v in {**GOOD, **change}.items() if v is not None}
    with pytest.raises(WorldError) as err:
        World.from_dict({**BASE, "movers": [table]}, source="crossing.toml")
    msg = str(err.value)
    assert msg.startswith(f"crossing.toml: {field}: "), msg
    assert words in msg and "\n" not in msg


@pytest.mark.parametrize(
    "movers, field, words",
    [
        ({"shape": "circle"}, "movers", "expected an array of tables"),
        ([GOOD, {**GOOD, "name": "movers[0]"}], "movers[1].name", "'movers[0]' is the name of an earlier mover"),
        ([GOOD] * 65, "movers", "at most 64 movers, got 65"),
    ],
)
def test_validator_on_the_table_of_movers(movers, field, words):
    with pytest.raises(WorldError, match=None) as err:
        World.from_dict({**BASE, "movers": movers}, source="crossing.toml")
    assert str(err.value).startswith(f"crossing.toml: {field}: ") and words in str(err.value)


def test_a_valid_table_loads_with_its_defaults():
    cart = {**GOOD, "name": "cart", "shape": "box", "size": [0.8, 0.5], "mode": "once", "delay": 2.0, "phase": 0.5}
    cart["pause"] = 3.0
    del cart["radius"]
    w = World.from_dict({**BASE, "movers": [GOOD, cart]})
    a, b = w.movers
    assert (a.name, a.shape, a.size, a.speed, a.mode, a.delay, a.phase) == (
        "movers[0]",
        "circle",
        (0.3, 0.3),
        1.0,
        "back_and_forth",
        0.0,
        0.0,
    )
    assert (b.name, b.shape, b.size, b.mode, b.delay, b.phase, b.pause) == (
        "cart",
        "box",
        (0.8, 0.5),
        "once",
        2.0,
        0.5,
        3.0,
    )
    assert a.pause == 0.0
    np.testing.assert_array_equal(b.waypoints, [[1, 2], [1, 4]])


# ---- seen by the LRF: occluding and occluded ---------------------------------------------------
LRF = LrfParams(beams=181, fov_deg=180.0, noise_sigma=0.0, mount_x=0.0, mount_y=0.0, mount_yaw=0.0)
# a person crossing the robot's axis at x = 2 m: (2, -1) -> (2, 1) at 1 m/s, at y = 0 at t = 1 s
WALKER = mover([[2, -1], [2, 1]], 1.0, "back_and_forth")


def centre_range(world, t):
    s = cast(world.at(t), (0.0, 0.0, 0.0), LRF, None)
    (i,) = np.flatnonzero(s.index == 90)
    return float(s.ranges[i])


def test_lrf_sees_a_mover_and_it_hides_the_wall_behind():
    w = World.from_arrays(segments=[[3, -2, 3, 2]], movers=[WALKER])
    assert math.isclose(centre_range(w, 1.0), 2.0 - 0.15, abs_tol=1e-9)  # the person
    assert math.isclose(centre_range(w, 0.0), 3.0, abs_tol=1e-9)  # it was off the axis: the wall
    assert math.isclose(centre_range(w, 3.0), 2.0 - 0.15, abs_tol=1e-9)  # and back across
    wall_only = cast(World.from_arrays(segments=[[3, -2, 3, 2]]), (0.0, 0.0, 0.0), LRF, None)
    s = cast(w.at(1.0), (0.0, 0.0, 0.0), LRF, None)
    hidden = np.flatnonzero(s.ranges < wall_only.ranges - 0.5)  # beams the person took from the wall
    half = math.degrees(math.asin(0.15 / 2.0))  # the person subtends +-4.3 deg at 2 m
    assert s.index[hidden].min() >= 90 - math.ceil(half) and s.index[hidden].max() <= 90 + math.ceil(half)
    assert hidden.size == 2 * math.floor(half) + 1


def test_a_wall_in_front_hides_the_mover():
    w = World.from_arrays(segments=[[1, -0.5, 1, 0.5]], movers=[WALKER])
    assert math.isclose(centre_range(w, 1.0), 1.0, abs_tol=1e-9)


def test_a_nearer_mover_hides_a_farther_one():
    near = mover([[1.5, -1], [1.5, 1]], 1.0, "back_and_forth")  # on the axis at t = 1 s
    far = mover([[2.5, 1], [2.5, -1]], 1.0, "back_and_forth")  # on the axis at t = 1 s too
    w = World.from_arrays(segments=[[3, -2, 3, 2]], movers=[far, near])
    assert math.isclose(centre_range(w, 1.0), 1.5 - 0.15, abs_tol=1e-9)
    assert math.isclose(
        centre_range(World.from_arrays(segments=[[3, -2, 3, 2]], movers=[far]), 1.0), 2.35, abs_tol=1e-9
    )


def test_a_cart_is_seen_by_its_edges():
    cart = mover([[2.4, -1], [2.4, 1]], 0.5, "back_and_forth", shape="box", size=(0.8, 0.6))
    w = World.from_arrays(movers=[cart])
    assert math.isclose(centre_range(w, 2.0), 2.4 - 0.3, abs_tol=1e-9)  # across its travel: 0.6 m


# ---- the footprint against the world at t ------------------------------------------------------
def test_a_mover_walks_into_the_footprint():
    """A robot standing at the origin; a person walks along y = 0 towards it at 1 m/s from
    x = 3 m: it touches the 0.45 m long footprint when its centre is 0.225 + 0.15 m away, at
    t = 3 - 0.375 = 2.625 s."""
    m = mover([[3, 0], [-3, 0]], 1.0, "once")
    w = World.from_arrays(movers=[m])
    pose = (0.0, 0.0, 0.0)
    assert math.isclose(clearance(w.at(2.0), pose, P.D, P.length), 0.625, abs_tol=1e-9)
    assert not collides(w.at(2.62), pose, P.D, P.length)
    assert collides(w.at(2.63), pose, P.D, P.length)
    assert collides(w.at(3.0), pose, P.D, P.length)  # right over the robot: inside counts
    assert not collides(w.at(5.0), pose, P.D, P.length)  # it has walked through and on


def test_a_cart_over_the_robot_is_a_collision():
    cart = mover([[0, 0], [5, 0]], 1.0, "once", shape="box", size=(2.0, 2.0))
    assert collides(World.from_arrays(movers=[cart]).at(0.0), (0.2, 0.0, 0.3), P.D, P.length)


def test_ground_truth_in_the_robot_frame():
    from robot_sim.movers import to_robot_frame

    rows = np.array([[2.0, 1.0, 1.0, 0.0, 0.0]])  # 1 m/s east at (2, 1)
    got = to_robot_frame(rows, (1.0, 1.0, math.pi / 2))  # a robot at (1, 1) facing north
    np.testing.assert_allclose(got, [[0.0, -1.0, 0.0, -1.0]], atol=1e-12)  # to its right, moving right


# ---- the shipped course with movers ------------------------------------------------------------
def test_crossing_is_a_valid_course_with_people_crossing_and_one_oncoming():
    from robot_sim.course import load_course

    c = load_course("crossing")
    w = c.world
    assert [m.name for m in w.movers] == ["crossing-top", "crossing-right", "cart-bottom", "oncoming-left"]
    assert all(0.3 <= m.speed <= 1.5 for m in w.movers)
    assert [m.shape for m in w.movers].count("box") == 1
    # its walls are course.toml's
    course = load_course("course").world
    np.testing.assert_array_equal(w.segments, course.segments)
    np.testing.assert_array_equal(c.centreline, load_course("course").centreline)


@pytest.mark.parametrize("name", ["crossing"])
def test_shipped_movers_never_walk_through_walls(name):
    """Over two periods of each mover, its shape stays clear of every static obstacle (the
    world's own arrays are its static part)."""
    from robot_sim.collision import centre_distance, inside_box
    from robot_sim.world import load_world

    w = load_world(name)
    for m in w.movers:
        for t in np.arange(0.0, 2 * m.period + m.delay, 0.05):
            x, y, _vx, _vy, yaw = m.state(t)
            if m.shape == "circle":
                assert centre_distance(w, x, y) > m.radius and not inside_box(w, x, y), (m.name, t)
            else:
                assert clearance(w, (x, y, yaw), 0.5 * m.size[1], m.size[0]) > 0.0, (m.name, t)


# ---- a world file on a base ---------------------------------------------------------------------
def test_a_world_file_takes_its_base_and_adds_to_it(tmp_path):
    from robot_sim.world import read_world_file

    (tmp_path / "b.toml").write_text(
        'name = "b"\nstart_pose = [0.0, 0.0, 0.0]\nstart_line = [[0.5, -1.0], [0.5, 1.0]]\n'
        "finish_line = [[3.0, -1.0], [3.0, 1.0]]\nroute = [[0.0, 0.0], [3.0, 0.0]]\n"
        "[[circles]]\ncenter = [2.0, 2.0]\nradius = 0.5\n"
    )
    (tmp_path / "m.toml").write_text(
        'base = "b.toml"\nname = "m"\n[[circles]]\ncenter = [4.0, 4.0]\nradius = 0.25\n'
        '[[movers]]\nshape = "circle"\nradius = 0.15\nwaypoints = [[1, 2], [1, 4]]\nspeed = 1.0\nmode = "loop"\n'
    )
    w = World.load(tmp_path / "m.toml")
    assert w.name == "m" and len(w.movers) == 1
    np.testing.assert_array_equal(w.circles, [[2.0, 2.0, 0.5], [4.0, 4.0, 0.25]])  # the base's first
    np.testing.assert_array_equal(w.route, [[0.0, 0.0], [3.0, 0.0]])
    assert "base" not in read_world_file(tmp_path / "m.toml")


@pytest.mark.parametrize(
    "base, words",
    [
        ('"nowhere"', "no shipped world named 'nowhere'"),
        ("3", "expected a world's name or path, got 3"),
        ('"m2.toml"', "has a base itself (one level only)"),
    ],
)
def test_a_bad_base_is_one_line_naming_it(tmp_path, base, words):
    (tmp_path / "m2.toml").write_text('base = "course"\n')
    (tmp_path / "m.toml").write_text(f"base = {base}\n")
    with pytest.raises(WorldError) as err:
        World.load(tmp_path / "m.toml")
    assert str(err.value).startswith(f"{tmp_path / 'm.toml'}: base: ") and words in str(err.value)
