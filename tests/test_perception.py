"""The subject's camera view (device_sim.perception): line of sight, field of view, range,
video latency, distance judgement statistics."""

import math

import numpy as np
import pytest

from device_sim.perception import Camera, View
from robot_sim.world import World


def camera(**kw):
    args = dict(
        fov_deg=60.0,
        view_range=5.0,
        latency_s=0.15,
        bias=0.0,
        noise=0.0,
        rays=61,
        mount_x=0.0,
        frame_period_s=1 / 30,
        rng=np.random.default_rng(1),
    )
    args.update(kw)
    return Camera(**args)


def near(view: View, angle: float) -> float:
    return float(view.distances[np.argmin(np.abs(view.angles - angle))])


def test_a_wall_hides_what_is_behind_it():
    wall = [[2.0, -0.5, 2.0, 0.5]]
    pillar = [[3.0, 0.0, 0.2]]
    cam = camera()
    both = cam.exact(World.from_arrays(wall, pillar), (0.0, 0.0, 0.0))
    alone = cam.exact(World.from_arrays([], pillar), (0.0, 0.0, 0.0))
    ahead = np.abs(cam.angles) < 0.05
    assert np.allclose(both[ahead], 2.0 / np.cos(cam.angles[ahead]))  # the wall, not the pillar
    assert np.all((alone[ahead] >= 2.8) & (alone[ahead] < 2.85))  # the pillar, when nothing hides it


def test_field_of_view_and_range_limit():
    pillar = World.from_arrays([], [[1.0, 1.0, 0.1]])  # 45 degrees to the left
    narrow, wide = camera(fov_deg=60.0), camera(fov_deg=120.0)
    assert np.all(np.isinf(narrow.exact(pillar, (0.0, 0.0, 0.0))))
    assert np.isfinite(wide.exact(pillar, (0.0, 0.0, 0.0))).sum() > 0
    # turn the robot toward it and it comes into the narrow view; the heading matters, not the world frame
    assert np.isfinite(narrow.exact(pillar, (0.0, 0.0, math.pi / 4))).sum() > 0
    far = World.from_arrays([], [[6.0, 0.0, 0.3]])
    assert np.all(np.isinf(camera(view_range=5.0).exact(far, (0.0, 0.0, 0.0))))
    assert np.isfinite(camera(view_range=8.0).exact(far, (0.0, 0.0, 0.0))).sum() > 0


def test_video_latency():
    wall = World.from_arrays([[2.0, -2.0, 2.0, 2.0]])
    cam = camera(latency_s=0.15, frame_period_s=0.05)
    t = 0
    views = {}
    for k in range(40):  # the robot drives toward the wall at 1 m/s, 10 ms steps
        t = k * 10_000_000
        cam.capture(t, wall, (k * 0.01, 0.0, 0.0))
        views[k] = cam.view(t)
    assert all(views[k] is None for k in range(15))  # nothing on the monitor for 150 ms
    v = views[39]  # at 390 ms the newest frame shown was taken at <= 240 ms, i.e. 200 ms (frames 50 ms)
    assert v.t_capture_ns == 200_000_000
    assert near(v, 0.0) == pytest.approx(2.0 - 0.20)


@pytest.mark.parametrize("bias, noise", [(0.0, 0.1), (-0.15, 0.2), (0.15, 0.1)])
def test_distance_judgement_statistics(bias, noise):
    """d_seen/d - 1 has mean = bias and standard deviation = noise at every distance: the error
    in metres grows in proportion to the distance."""
    cam = camera(bias=bias, noise=noise, rng=np.random.default_rng(7))
    for d in (0.5, 2.0, 4.0):
        frames = np.array([cam.judge(np.full(61, d)) for _ in range(20000)])  # 1000 s of video
        rel = frames / d - 1.0
        assert rel.mean() == pytest.approx(bias, abs=0.01)
        assert rel.std() == pytest.approx(noise, rel=0.05)
        assert np.std(frames - d) == pytest.approx(noise * d, rel=0.05)
        # the scene's scale drifts slowly: consecutive frames share most of their error
        common = rel.mean(axis=1)
        assert np.corrcoef(common[:-1], common[1:])[0, 1] > 0.9


def test_nothing_in_range_stays_unseen_and_the_corridor_query():
    cam = camera(noise=0.2, bias=0.1)
    seen = cam.judge(np.array([np.inf, 1.0]))
    assert np.isinf(seen[0]) and np.isfinite(seen[1])
    box = World.from_arrays([[2.0, -0.1, 2.0, 0.1]])  # a 0.2 m post 2 m ahead
    view = View(0, cam.angles, camera().exact(box, (0.0, 0.0, 0.0)))
    assert view.free_along(0.0, 0.2) == pytest.approx(2.0)
    assert math.isinf(view.free_along(math.radians(20), 0.2))  # aiming 20 degrees left clears it


def test_the_compiled_caster_sees_what_the_readable_one_sees():
    """The camera casts with the caster the [lrf] compiled switch picks (daemon/nodes/device.py):
    its twin must give the same distances bit for bit, seeded random scenes and poses."""
    from robot_sim import lrf_numba

    if not lrf_numba.available():
        pytest.fail("numba is a test dependency: robot_sim.lrf_numba must compile")
    rng = np.random.default_rng(7)
    readable, compiled = camera(), camera(ray_caster=lrf_numba.ray_ranges)
    for _ in range(20):
        segs = rng.uniform(-4.0, 4.0, (8, 4))
        circles = np.column_stack([rng.uniform(-4.0, 4.0, (5, 2)), rng.uniform(0.1, 0.5, 5)])
        world = World.from_arrays(segs, circles)
        pose = (*rng.uniform(-1.0, 1.0, 2), rng.uniform(-math.pi, math.pi))
        assert np.array_equal(readable.exact(world, pose), compiled.exact(world, pose))
