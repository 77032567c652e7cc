"""Footprint collision and clearance: touching, 1 cm away, corners, rotations."""

import math

import numpy as np
import pytest

from robot_sim.collision import clearance, collides, footprint_corners, path_clearance
from robot_sim.world import World, box_segments

D, L = 0.19, 0.45  # footprint x in [-0.225, 0.225], y in [-0.19, 0.19] at pose 0
HX = L / 2


def box_world(cx, cy, sx, sy, yaw=0.0):
    return World.from_dict(
        {
            "start_pose": [0.0, 0.0, 0.0],
            "start_line": [[0, -1], [0, 1]],
            "finish_line": [[1, -1], [1, 1]],
            "route": [[0, 0], [1, 0]],
            "boxes": [{"center": [cx, cy], "size": [sx, sy], "yaw": yaw}],
        }
    )


# (obstacle world, robot pose, expected clearance [m], what)
CASES = [
    (box_world(HX + 0.25, 0.0, 0.5, 0.5), (0, 0, 0), 0.0, "box edge exactly at the front bumper"),
    (box_world(HX + 0.26, 0.0, 0.5, 0.5), (0, 0, 0), 0.01, "box 1 cm ahead"),
    (box_world(-HX - 0.25, 0.0, 0.5, 0.5), (0, 0, 0), 0.0, "box at the rear bumper"),
    (box_world(0.0, D + 0.3, 0.2, 0.6), (0, 0, 0), 0.0, "box touching the left side"),
    (box_world(0.0, -D - 0.31, 0.2, 0.6), (0, 0, 0), 0.01, "box 1 cm right"),
    # a box whose corner touches the footprint's front-left corner diagonally
    (box_world(HX + 0.1, D + 0.1, 0.2, 0.2), (0, 0, 0), 0.0, "corner to corner"),
    (
        box_world(HX + 0.1 + 0.01 / math.sqrt(2), D + 0.1 + 0.01 / math.sqrt(2), 0.2, 0.2),
        (0, 0, 0),
        0.01,
        "corner to corner, 1 cm diagonal gap",
    ),
    # a diamond (box rotated 45 deg) pointing its corner at the middle of the front bumper
    (box_world(HX + 0.1 * math.sqrt(2), 0.0, 0.2, 0.2, math.pi / 4), (0, 0, 0), 0.0, "diamond corner at the bumper"),
    (
        box_world(HX + 0.01 + 0.1 * math.sqrt(2), 0.0, 0.2, 0.2, math.pi / 4),
        (0, 0, 0),
        0.01,
        "diamond corner 1 cm ahead",
    ),
    # rotated robot: facing +y, the long side is along y
    (box_world(D + 0.25, 0.0, 0.5, 0.5), (0, 0, math.pi / 2), 0.0, "rotated 90: side touching"),
    (box_world(0.0, HX + 0.26, 0.5, 0.5), (0, 0, math.pi / 2), 0.01, "rotated 90: 1 cm ahead"),
    (box_world(0.0, D + 0.26, 0.5, 0.5), (0, 0, math.pi / 2), 0.0, "rotated 90: nose in the box"),
    # rotated 45 deg: the front-right corner reaches x = (0.225 + 0.19) / sqrt 2
    (box_world((HX + D) / math.sqrt(2) + 0.5, 0.0, 1.0, 2.0), (0, 0, math.pi / 4), 0.0, "rotated 45: corner on a wall"),
    (
        box_world((HX + D) / math.sqrt(2) + 0.51, 0.0, 1.0, 2.0),
        (0, 0, math.pi / 4),
        0.01,
        "rotated 45: corner 1 cm from a wall",
    ),
    # translated and rotated robot, box exactly at its bumper
    (
        box_world(2.0 + math.cos(0.7) * (HX + 0.3), -1.0 + math.sin(0.7) * (HX + 0.3), 0.6, 0.6, 0.7),
        (2.0, -1.0, 0.7),
        0.0,
        "translated + rotated robot, box at the bumper",
    ),
    (
        box_world(2.0 + math.cos(0.7) * (HX + 0.31), -1.0 + math.sin(0.7) * (HX + 0.31), 0.6, 0.6, 0.7),
        (2.0, -1.0, 0.7),
        0.01,
        "translated + rotated robot, box 1 cm ahead",
    ),
    (box_world(0.0, 0.0, 0.1, 0.1), (0, 0, 0.3), 0.0, "small box under the robot"),
    (box_world(0.0, 0.0, 3.0, 3.0), (0, 0, 0.3), 0.0, "robot wholly inside a box"),
    (World.from_arrays([], [[HX + 0.2, 0.0, 0.2]]), (0, 0, 0), 0.0, "circle touching the front"),
    (World.from_arrays([], [[HX + 0.21, 0.0, 0.2]]), (0, 0, 0), 0.01, "circle 1 cm ahead"),
    (
        World.from_arrays([], [[HX + 0.3 / math.sqrt(2), D + 0.3 / math.sqrt(2), 0.29]]),
        (0, 0, 0),
        0.01,
        "circle 1 cm off the front-left corner",
    ),
    (World.from_arrays([], [[0.0, 0.0, 5.0]]), (0, 0, 0), 0.0, "robot inside a circle"),
    (World.from_arrays([[-0.1, 0.0, 0.1, 0.0]]), (0, 0, 0), 0.0, "segment wholly inside"),
    (World.from_arrays([[-1.0, 0.0, 1.0, 0.0]]), (0, 0, 0), 0.0, "segment across the robot"),
    (World.from_arrays([[HX + 0.01, -1.0, HX + 0.01, 1.0]]), (0, 0, 0), 0.01, "wall 1 cm ahead"),
    (World.from_arrays([[HX, 5.0, HX, 1.0]]), (0, 0, 0), 1.0 - D, "wall collinear with the bumper"),
]


@pytest.mark.parametrize("world, pose, expected, what", CASES, ids=[c[-1] for c in CASES])
def test_collision_and_clearance(world, pose, expected, what):
    c = clearance(world, pose, D, L)
    assert c == pytest.approx(expected, abs=1e-9)
    assert collides(world, pose, D, L) == (expected == 0.0)


def test_empty_world():
    assert clearance(World.from_arrays(), (0, 0, 0), D, L) == math.inf
    assert not collides(World.from_arrays(), (0, 0, 0), D, L)


def test_footprint_corners():
    c = footprint_corners((1.0, 2.0, math.pi / 2), D, L)
    np.testing.assert_allclose(c, [[1 - D, 2 + HX], [1 - D, 2 - HX], [1 + D, 2 - HX], [1 + D, 2 + HX]], atol=1e-12)


def _dense(p, q, n):
    t = np.linspace(0.0, 1.0, n)[:, None]
    return p + t * (q - p)


@pytest.mark.parametrize("seed", range(5))
def test_clearance_against_dense_sampling(seed):
    """Exact clearance vs the distance between densely sampled boundaries (upper bound)."""
    rng = np.random.default_rng(seed)
    pose = (*rng.uniform(-1, 1, 2), rng.uniform(-math.pi, math.pi))
    segs = np.hstack([rng.uniform(-2, 2, (6, 2)), rng.uniform(-2, 2, (6, 2))])
    world = World.from_arrays(segs)
    corners = footprint_corners(pose, D, L)
    fp = np.vstack([_dense(corners[i], corners[(i + 1) % 4], 200) for i in range(4)])
    for s in segs:
        one = World.from_arrays([s])
        exact = clearance(one, pose, D, L)
        pts = _dense(s[:2], s[2:], 1000)
        sampled = np.min(np.hypot(*(fp[:, None, :] - pts[None, :, :]).transpose(2, 0, 1)))
        assert exact <= sampled + 1e-12
        if exact > 0:  # outside: sampling converges to the true distance from above
            assert sampled - exact < 5e-3
    assert clearance(world, pose, D, L) == pytest.approx(
        min(clearance(World.from_arrays([s]), pose, D, L) for s in segs)
    )


def test_path_clearance_hand_cases():
    w = World.from_arrays([[0.0, 1.0, 4.0, 1.0]], [[2.0, -1.0, 0.25]])
    assert path_clearance(w, (0.5, 0.0), (3.5, 0.0)) == pytest.approx(0.75)  # circle: 1 - 0.25
    assert path_clearance(w, (2.0, 0.6), (3.0, 0.6)) == pytest.approx(0.4)  # wall above
    assert path_clearance(w, (1.0, 0.0), (1.0, 2.0)) == 0.0  # crosses the wall
    assert path_clearance(w, (5.0, 1.0), (6.0, 1.0)) == pytest.approx(1.0)  # collinear, beyond
    assert path_clearance(w, (2.0, -2.0), (2.0, 0.0)) == 0.0  # through the circle
    b = World.from_dict(
        {
            "start_pose": [0, 0, 0],
            "start_line": [[0, -1], [0, 1]],
            "finish_line": [[1, -1], [1, 1]],
            "route": [[0, 0], [1, 0]],
            "boxes": [{"center": [0.0, 0.0], "size": [4.0, 4.0]}],
        }
    )
    assert path_clearance(b, (-0.5, 0.0), (0.5, 0.0)) == 0.0  # inside a box


def test_box_segments_corners():
    s = box_segments(1.0, 2.0, 2.0, 1.0, math.pi / 2)
    np.testing.assert_allclose(s[:, :2], [[0.5, 3.0], [0.5, 1.0], [1.5, 1.0], [1.5, 3.0]], atol=1e-12)
    np.testing.assert_allclose(s[:, 2:], np.roll(s[:, :2], -1, axis=0))


# -- the compiled twin (robot_sim/collision_numba.py) against the readable clearance ------------
def test_compiled_clearance_equals_the_readable_one():
    from robot_sim import collision_numba  # numba is a test dependency: this must import
    from robot_sim.world import load_world

    rng = np.random.default_rng(31)
    worlds = [load_world("course")]
    for _ in range(5):
        n = int(rng.integers(1, 15))
        a = rng.uniform(-3, 3, (n, 2))
        worlds.append(
            World.from_dict(
                {
                    "start_pose": [0, 0, 0],
                    "start_line": [[0, -1], [0, 1]],
                    "finish_line": [[1, -1], [1, 1]],
                    "route": [[0, 0], [1, 0]],
                    "segments": [{"a": list(p), "b": list(p + rng.uniform(-1, 1, 2))} for p in a],
                    "boxes": [
                        {
                            "center": list(rng.uniform(-3, 3, 2)),
                            "size": list(rng.uniform(0.1, 2.0, 2)),
                            "yaw": float(rng.uniform(-3, 3)),
                        }
                        for _ in range(3)
                    ],
                    "circles": [{"center": list(rng.uniform(-3, 3, 2)), "radius": float(rng.uniform(0.05, 0.5))}],
                }
            )
        )
    touching = 0
    for world in worlds:
        x0, y0, x1, y1 = world.bounds()
        poses = [(rng.uniform(x0 - 1, x1 + 1), rng.uniform(y0 - 1, y1 + 1), rng.uniform(-4, 4)) for _ in range(600)]
        # robot centres exactly at the half width from a segment (contact within rounding)
        for ax, ay, bx, by in world.segments[:6]:
            n = np.array([-(by - ay), bx - ax]) / math.hypot(bx - ax, by - ay)
            for d in (D, D + 1e-9, D - 1e-9):
                c = np.array([ax, ay]) + 0.5 * np.array([bx - ax, by - ay]) + d * n
                poses.append((c[0], c[1], math.atan2(by - ay, bx - ax)))
        for pose in poses:
            for d_half, length in ((D, L), (0.3, 0.1)):
                want = clearance(world, pose, d_half, length)
                assert collision_numba.clearance(world, pose, d_half, length) == want, pose
                touching += want == 0.0
        nan_pose = (math.nan, 0.0, 0.0)  # not finite: the twin takes the readable path
        assert repr(collision_numba.clearance(world, nan_pose, D, L)) == repr(clearance(world, nan_pose, D, L))
    assert touching > 300  # near and far poses both covered


def test_collides_is_the_clearance_test_on_both_kernels():
    """The far-from-everything bound of collides() never changes the answer of the clearance
    test, readable or compiled (contact within rounding included)."""
    from robot_sim.world import load_world

    world = load_world("course")
    rng = np.random.default_rng(33)
    x0, y0, x1, y1 = world.bounds()
    poses = [(rng.uniform(x0 - 1, x1 + 1), rng.uniform(y0 - 1, y1 + 1), rng.uniform(-4, 4)) for _ in range(1500)]
    for ax, ay, bx, by in world.segments:
        n = np.array([-(by - ay), bx - ax]) / math.hypot(bx - ax, by - ay)
        for d in (D, D + 1e-9, D - 1e-9, math.hypot(HX, D), math.hypot(HX, D) + 1e-7):
            c = np.array([ax, ay]) + 0.3 * np.array([bx - ax, by - ay]) + d * n
            poses += [(c[0], c[1], 0.0), (c[0], c[1], math.atan2(by - ay, bx - ax)), (c[0], c[1], 1.0)]
    hits = 0
    for pose in poses:
        want = clearance(world, pose, D, L) <= 1e-9
        assert collides(world, pose, D, L) == want == collides(world, pose, D, L, compiled=True), pose
        hits += want
    for cx, cy, *_ in world.boxes:  # a centre inside a box is a collision however far the edges
        assert collides(world, (cx, cy, 0.0), D, L) and collides(world, (cx, cy, 0.0), D, L, compiled=True)
    assert 50 < hits < len(poses) - 500


def test_the_switch_names_the_clearance_and_compiled_is_the_default():
    from robot_sim import collision_numba
    from robot_sim.collision import clearance, exact_clearance
    from robot_sim.params import RobotParams

    assert RobotParams().compiled  # the kernel by default; the numpy clearance is the fallback
    assert exact_clearance(True) is collision_numba.clearance  # numba is a test dependency
    assert exact_clearance(False) is clearance
