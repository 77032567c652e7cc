"""Ray caster: against a per-beam reference loop, analytic scenes, drops, mount, noise."""

import dataclasses
import math

import numpy as np
import pytest

from robot_sim.lrf import beam_angles, cast, make_rng, ray_ranges, scan_to_points, sensor_pose
from robot_sim.params import LrfParams
from robot_sim.world import World, load_world

EXACT = LrfParams(noise_sigma=0.0, mount_x=0.0)  # noise off, sensor at the robot centre


def exact(**kw):
    return dataclasses.replace(EXACT, **kw)


# -- a plain per-beam reference, written independently of the vectorised caster ---------------
def reference_cast(world, pose, p):
    """Per-beam, per-obstacle loop; returns {beam index: range} of the valid returns."""
    sx, sy, sth = sensor_pose(pose, p)
    out = {}
    for k, phi in enumerate(beam_angles(p)):
        ux, uy = math.cos(sth + phi), math.sin(sth + phi)
        best = math.inf
        for ax, ay, bx, by in world.segments:
            # solve s + t u = a + s2 (b - a) with Cramer's rule on [u, a - b] [t, s2]^T = a - s
            m11, m12, m21, m22 = ux, ax - bx, uy, ay - by
            det = m11 * m22 - m12 * m21
            if det == 0.0:
                continue
            rx, ry = ax - sx, ay - sy
            t = (rx * m22 - m12 * ry) / det
            s2 = (m11 * ry - rx * m21) / det
            if t > 0.0 and 0.0 <= s2 <= 1.0:
                best = min(best, t)
        for cx, cy, r in world.circles:
            # |s + t u - c|^2 = r^2  ->  t^2 + 2 t (u . (s - c)) + |s - c|^2 - r^2 = 0
            fx, fy = sx - cx, sy - cy
            b = ux * fx + uy * fy
            disc = b * b - (fx * fx + fy * fy - r * r)
            if disc < 0.0:
                continue
            for t in sorted((-b - math.sqrt(disc), -b + math.sqrt(disc))):
                if t > 0.0:
                    best = min(best, t)
                    break
        if p.range_min <= best <= p.range_max:
            out[k] = best
    return out


def random_world(rng, n_seg=30, n_circ=6):
    a = rng.uniform(-5, 5, (n_seg, 2))
    d = rng.uniform(-2, 2, (n_seg, 2))
    segs = np.hstack([a, a + d])
    circ = np.column_stack([rng.uniform(-5, 5, (n_circ, 2)), rng.uniform(0.1, 0.8, n_circ)])
    return World.from_arrays(segs, circ)


@pytest.mark.parametrize("seed", range(8))
def test_vectorised_matches_reference_loop(seed):
    rng = np.random.default_rng(seed)
    world = random_world(rng)
    p = exact(
        beams=361,
        fov_deg=float(rng.choice([180.0, 270.0, 360.0])),
        range_max=6.0,
        mount_x=float(rng.uniform(-0.2, 0.2)),
        mount_y=float(rng.uniform(-0.1, 0.1)),
        mount_yaw=float(rng.uniform(-1, 1)),
    )
    pose = (*rng.uniform(-3, 3, 2), rng.uniform(-math.pi, math.pi))
    ref = reference_cast(world, pose, p)
    scan = cast(world, pose, p, None)
    assert scan.index.tolist() == sorted(ref)
    assert len(scan) > 50  # the scene is busy enough for the comparison to mean something
    np.testing.assert_allclose(scan.ranges, [ref[k] for k in scan.index], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(scan.angles, beam_angles(p)[scan.index])


def test_beam_angles_default():
    a = beam_angles(LrfParams())
    assert a.shape == (1081,)
    assert a[0] == pytest.approx(-math.radians(135)) and a[-1] == pytest.approx(math.radians(135))
    np.testing.assert_allclose(np.diff(a), math.radians(0.25), rtol=1e-12)
    full = beam_angles(exact(fov_deg=360.0, beams=8))
    np.testing.assert_allclose(full, -math.pi + np.arange(8) * math.pi / 4)  # no repeated end


def test_perpendicular_wall_2m():
    world = World.from_arrays([[2.0, -50.0, 2.0, 50.0]])
    p = exact()
    scan = cast(world, (0.0, 0.0, 0.0), p, None)
    phi = beam_angles(p)
    # hits are the beams facing the wall whose range 2/cos(phi) is within range_max = 30 m
    expected = np.flatnonzero((np.cos(phi) > 0) & (2.0 / np.cos(phi) <= 30.0))
    assert scan.index.tolist() == expected.tolist()
    assert np.all(np.abs(scan.angles) < math.acos(2.0 / 30.0) + 1e-12)  # |phi| < 86.18 deg
    np.testing.assert_allclose(scan.ranges, 2.0 / np.cos(scan.angles), rtol=0, atol=1e-12)
    assert scan.ranges[scan.angles == 0.0] == pytest.approx(2.0, abs=1e-15)


@pytest.mark.parametrize(
    "d, alpha, pose",
    [
        (2.0, 0.0, (0.0, 0.0, 0.4)),
        (1.5, 0.7, (0.0, 0.0, 0.0)),
        (3.0, -2.0, (0.0, 0.0, -1.2)),
        (0.8, math.pi, (0.0, 0.0, 2.5)),
    ],
)
def test_wall_at_known_distance_and_angle(d, alpha, pose):
    # infinite-ish wall whose normal from the sensor points at angle alpha, at distance d:
    # a beam at global angle psi hits it at d / cos(psi - alpha) when cos(psi - alpha) > 0
    n = np.array([math.cos(alpha), math.sin(alpha)])
    t = np.array([-n[1], n[0]])
    foot = d * n
    world = World.from_arrays([[*(foot - 100 * t), *(foot + 100 * t)]])
    p = exact()
    scan = cast(world, pose, p, None)
    psi = pose[2] + scan.angles
    assert np.all(np.cos(psi - alpha) > 0)
    np.testing.assert_allclose(scan.ranges, d / np.cos(psi - alpha), rtol=0, atol=1e-9)
    all_psi = pose[2] + beam_angles(p)
    c = np.cos(all_psi - alpha)
    with np.errstate(divide="ignore"):
        assert len(scan) == int(np.sum((c > 0) & (d / c <= p.range_max)))


def test_circle_analytic_and_misses_absent():
    cx, R = 3.0, 0.5
    world = World.from_arrays([], [[cx, 0.0, R]])
    p = exact()
    scan = cast(world, (0.0, 0.0, 0.0), p, None)
    phi = beam_angles(p)
    hits = np.flatnonzero((np.cos(phi) > 0) & (np.abs(cx * np.sin(phi)) <= R))
    assert scan.index.tolist() == hits.tolist()
    assert len(scan) == 77  # 2 asin(0.5 / 3) = 19.2 deg at 0.25 deg steps
    expected = cx * np.cos(scan.angles) - np.sqrt(R * R - (cx * np.sin(scan.angles)) ** 2)
    np.testing.assert_allclose(scan.ranges, expected, rtol=0, atol=1e-12)
    assert scan.ranges[scan.angles == 0.0] == pytest.approx(2.5, abs=1e-15)


def test_inside_circle_sees_its_wall():
    world = World.from_arrays([], [[0.0, 0.0, 1.0]])
    scan = cast(world, (0.3, 0.0, 0.0), exact(fov_deg=360.0, beams=360), None)
    assert len(scan) == 360
    pts = scan_to_points(scan.angles, scan.ranges) + [0.3, 0.0]
    np.testing.assert_allclose(np.hypot(pts[:, 0], pts[:, 1]), 1.0, atol=1e-12)


def test_empty_world_gives_empty_scan():
    scan = cast(World.from_arrays(), (0.0, 0.0, 0.0), LrfParams(), make_rng(LrfParams()))
    assert len(scan) == 0 and scan.ranges.dtype == float and scan.angles.shape == (0,)


def test_far_and_near_returns_dropped_never_zero():
    # wall 0.01 m ahead: beams with 0.01 / cos(phi) < range_min = 0.02 (|phi| < 60 deg) vanish
    world = World.from_arrays([[0.01, -1.0, 0.01, 1.0]])
    scan = cast(world, (0.0, 0.0, 0.0), exact(), None)
    assert np.all(np.abs(scan.angles) >= math.radians(60) - 1e-12)
    assert np.all(scan.ranges >= 0.02)
    far = cast(World.from_arrays([[40.0, -1.0, 40.0, 1.0]]), (0.0, 0.0, 0.0), exact(), None)
    assert len(far) == 0  # 40 m > range_max
    near_max = cast(World.from_arrays([[40.0, -1.0, 40.0, 1.0]]), (0.0, 0.0, 0.0), exact(range_max=45.0), None)
    assert len(near_max) > 0


def test_mount_offset_applied():
    p = exact(mount_x=0.15, mount_y=0.05, mount_yaw=0.1)
    world = World.from_arrays([[2.0, -50.0, 2.0, 50.0]])  # wall x = 2 in Sigma_GL
    scan = cast(world, (0.0, 0.0, 0.0), p, None)
    # sensor at (0.15, 0.05) facing 0.1 rad: range = (2 - 0.15) / cos(0.1 + phi)
    np.testing.assert_allclose(scan.ranges, 1.85 / np.cos(0.1 + scan.angles), atol=1e-12)
    pts = scan_to_points(scan.angles, scan.ranges, p.mount_x, p.mount_y, p.mount_yaw)
    np.testing.assert_allclose(pts[:, 0], 2.0, atol=1e-12)  # robot frame = global frame here
    i0 = np.argmin(np.abs(scan.angles + 0.1))  # beam pointing straight ahead in the robot frame
    assert pts[i0, 1] == pytest.approx(0.05 + 1.85 * math.tan(scan.angles[i0] + 0.1), abs=1e-12)


def test_scan_to_points_rotated_robot():
    # robot at (1, 2) facing +y; wall y = 4 is 2 m ahead, i.e. x = 2 in the robot frame
    p = exact(mount_x=0.15, mount_y=-0.03, mount_yaw=-0.2)
    world = World.from_arrays([[-50.0, 4.0, 50.0, 4.0]])
    scan = cast(world, (1.0, 2.0, math.pi / 2), p, None)
    assert len(scan) > 100
    pts = scan_to_points(scan.angles, scan.ranges, p.mount_x, p.mount_y, p.mount_yaw)
    np.testing.assert_allclose(pts[:, 0], 2.0, atol=1e-9)
    # and the points map back onto the wall in the global frame
    gx = 1.0 - pts[:, 1]
    gy = 2.0 + pts[:, 0]
    np.testing.assert_allclose(gy, 4.0, atol=1e-9)
    assert np.ptp(gx) > 10


def test_scan_to_points_hand_values():
    pts = scan_to_points([0.0, math.pi / 2], [1.0, 2.0], 0.15, 0.0, 0.0)
    np.testing.assert_allclose(pts, [[1.15, 0.0], [0.15, 2.0]], atol=1e-15)
    pts = scan_to_points([0.0], [1.0], 0.0, 0.1, math.pi / 2)
    np.testing.assert_allclose(pts, [[0.0, 1.1]], atol=1e-15)


def test_noise_sigma_statistics_and_determinism():
    p = dataclasses.replace(LrfParams(), mount_x=0.0, noise_sigma=0.01, seed=42)
    world = World.from_arrays([[2.0, -50.0, 2.0, 50.0]])
    rng = make_rng(p)
    res = []
    for _ in range(10):
        s = cast(world, (0.0, 0.0, 0.0), p, rng)
        res.append(s.ranges - 2.0 / np.cos(s.angles))
    res = np.concatenate(res)
    assert res.size > 6000
    assert np.std(res) == pytest.approx(0.01, rel=0.05)
    assert abs(np.mean(res)) < 4 * 0.01 / math.sqrt(res.size)
    a = cast(world, (0.0, 0.0, 0.0), p, make_rng(p))
    b = cast(world, (0.0, 0.0, 0.0), p, make_rng(p))
    np.testing.assert_array_equal(a.ranges, b.ranges)
    c = cast(world, (0.0, 0.0, 0.0), p, np.random.default_rng(43))
    assert not np.array_equal(a.ranges, c.ranges)


def test_noise_needs_rng():
    with pytest.raises(ValueError):
        cast(World.from_arrays([[2.0, -1, 2.0, 1]]), (0, 0, 0), LrfParams(), None)


def test_course_scan_sane():
    world = load_world("course")
    p = LrfParams()
    scan = cast(world, world.start_pose, p, make_rng(p))
    assert len(scan) == p.beams  # closed room: every beam hits something
    assert np.all((scan.ranges >= p.range_min) & (scan.ranges <= 11.0))


def test_ray_ranges_directions():
    segs = np.array([[1.0, -1.0, 1.0, 1.0], [-1.0, 3.0, 1.0, 3.0]])
    r = ray_ranges((0.0, 0.0), np.array([0.0, math.pi / 2, math.pi]), segs, np.zeros((0, 3)))
    assert r.tolist() == [1.0, 3.0, math.inf]


# -- the compiled twin (robot_sim/lrf_numba.py) against the readable caster, bit for bit ---------
def _degenerate_ray_scenes(rng, count):
    """Random walls and circles, with the sensor on end points, on segments or their lines, on
    or inside circles, and beams aimed exactly at end points."""
    for _ in range(count):
        n = int(rng.integers(0, 30))
        a = rng.uniform(-5, 5, (n, 2))
        segs = np.hstack([a, a + rng.uniform(-2, 2, (n, 2))])
        if n and rng.random() < 0.3:
            segs[0, 2:] = segs[0, :2]  # zero-length segment
        nc = int(rng.choice([0, 1, 3, 8]))
        circ = np.column_stack([rng.uniform(-5, 5, (nc, 2)), rng.uniform(0.0, 0.8, nc)])
        o = rng.uniform(-5, 5, 2)
        directions = float(rng.uniform(-4, 4)) + np.linspace(-2.4, 2.4, int(rng.choice([1081, 361, 7])))
        u = rng.random()
        if n and u < 0.25:
            k = int(rng.integers(n))
            o = segs[k, :2] + rng.choice([0.0, 1.0, 0.5, 1.5, -0.5, 1e-9]) * (segs[k, 2:] - segs[k, :2])
        elif nc and u < 0.4:
            k = int(rng.integers(nc))
            phi = rng.uniform(0, 2 * math.pi)
            o = circ[k, :2] + circ[k, 2] * rng.choice([1.0, 0.5, 1 + 1e-12]) * np.array([math.cos(phi), math.sin(phi)])
        elif n and u < 0.55:
            k = int(rng.integers(n))
            directions[int(rng.integers(directions.size))] = math.atan2(segs[k, 1] - o[1], segs[k, 0] - o[0])
        yield (float(o[0]), float(o[1])), directions, segs, circ


def test_compiled_ray_caster_is_bit_identical_to_the_readable_one():
    from robot_sim import lrf_numba  # numba is a test dependency: this must import

    rng = np.random.default_rng(22)
    hits = 0
    for origin, directions, segs, circ in _degenerate_ray_scenes(rng, 300):
        want = ray_ranges(origin, directions, segs, circ)
        got = lrf_numba.ray_ranges(origin, directions, segs, circ)
        assert got.dtype == want.dtype and got.shape == want.shape
        assert np.array_equal(got, want), origin  # == on float64 (inf == inf), no tolerance
        hits += int(np.isfinite(want).sum())
    world = load_world("course")
    for _ in range(50):
        origin = tuple(rng.uniform(world.bounds()[:2], world.bounds()[2:]))
        d = rng.uniform(-4, 4) + beam_angles(EXACT)
        assert np.array_equal(
            lrf_numba.ray_ranges(origin, d, world.segments, world.circles),
            ray_ranges(origin, d, world.segments, world.circles),
        )
    assert hits > 10_000  # the scenes do hit things


def test_the_compiled_switch_chooses_the_kernel_and_changes_nothing():
    world = load_world("course")
    pose = tuple(world.start_pose)
    a = cast(world, pose, LrfParams(compiled=False), np.random.default_rng(5))
    b = cast(world, pose, LrfParams(compiled=True), np.random.default_rng(5))
    assert np.array_equal(a.ranges, b.ranges) and np.array_equal(a.index, b.index) and len(a) > 1000


def dense_hits(origin, directions, segments):
    """(K, S) bool: which (ray, segment) pairs meet, every pair tested (no culling)."""
    d = np.column_stack([np.cos(directions), np.sin(directions)])[:, None, :]  # (K, 1, 2)
    a, e = segments[None, :, :2] - np.asarray(origin), segments[None, :, 2:] - segments[None, :, :2]
    cross = lambda p, q: p[..., 0] * q[..., 1] - p[..., 1] * q[..., 0]  # noqa: E731
    with np.errstate(divide="ignore", invalid="ignore"):
        t, u = cross(a, e) / cross(d, e), cross(a, d) / cross(d, e)
    return (cross(d, e) != 0.0) & (t > 0.0) & (u >= 0.0) & (u <= 1.0)


def test_culling_keeps_every_hit_pair_and_drops_most_others():
    from robot_sim.lrf import candidate_pairs

    world = load_world("course")
    rng = np.random.default_rng(3)
    segs = world.segments
    for _ in range(20):
        o = rng.uniform(world.bounds()[:2], world.bounds()[2:])
        d = rng.uniform(-4, 4) + beam_angles(EXACT)
        k, j = candidate_pairs(o, d, segs)
        kept = set(zip(k.tolist(), j.tolist()))
        hits = dense_hits(o, d, segs)
        assert hits.sum() > 500  # every pair that meets is a candidate
        assert all((kk, jj) in kept for kk, jj in zip(*np.nonzero(hits)))
        assert len(kept) < d.size * segs.shape[0] / 4  # walls behind one another, not all of them


def dense_circle_ranges(origin, directions, circles):
    """(K,) nearest circle hit of every ray, every (ray, circle) pair tested (no culling)."""
    dx, dy = np.cos(directions)[:, None], np.sin(directions)[:, None]
    wx, wy = origin[0] - circles[:, 0], origin[1] - circles[:, 1]
    b = dx * wx + dy * wy
    disc = b * b - (wx * wx + wy * wy - circles[:, 2] ** 2)
    with np.errstate(invalid="ignore"):
        t1, t2 = -b - np.sqrt(disc), -b + np.sqrt(disc)
    t = np.where(disc >= 0.0, np.where(t1 > 0.0, t1, np.where(t2 > 0.0, t2, np.inf)), np.inf)
    return t.min(axis=1, initial=np.inf)


@pytest.mark.parametrize("seed", range(4))
def test_both_casters_equal_a_dense_brute_force_on_seeded_scenes(seed):
    """Culling drops only pairs that cannot meet: the nearest hit of every ray, over all pairs
    (this test's own dense loops), is what the readable and the compiled caster return, bit for
    bit, with the sensor on and inside obstacles and beams aimed at end points."""
    from robot_sim import lrf_numba

    rng = np.random.default_rng(100 + seed)
    hits_seen = circle_hits = 0
    for origin, directions, segs, circ in _degenerate_ray_scenes(rng, 40):
        want = brute_force_ranges(origin, directions, segs, circ)
        circle_hits += int(np.isfinite(dense_circle_ranges(origin, directions, circ)).sum())
        hits_seen += int(np.isfinite(want).sum())
        assert np.array_equal(ray_ranges(origin, directions, segs, circ), want)
        assert np.array_equal(lrf_numba.ray_ranges(origin, directions, segs, circ), want)
    assert hits_seen > 5000 and circle_hits > 500  # the scenes do hit walls and circles


def brute_force_ranges(origin, directions, segs, circ):
    """(K,) nearest hit of every ray over every (ray, obstacle) pair, t as the casters compute it."""
    hits = dense_hits(origin, directions, segs)
    d = np.column_stack([np.cos(directions), np.sin(directions)])
    want = dense_circle_ranges(origin, directions, circ)
    for k, j in zip(*np.nonzero(hits)):
        (ax, ay, bx, by), (dx, dy) = segs[j], d[k]
        wx, wy, ex, ey = ax - origin[0], ay - origin[1], bx - ax, by - ay
        want[k] = min(want[k], (wx * ey - wy * ex) / (dx * ey - dy * ex))
    return want


def test_rays_in_any_order_and_over_more_than_a_turn():
    """The casters sort the rays by bearing (the compiled one only when they do not already
    ascend): shuffled rays and rays spanning 1.5 turns give the brute force's ranges too."""
    from robot_sim import lrf_numba

    rng = np.random.default_rng(31)
    for origin, directions, segs, circ in _degenerate_ray_scenes(rng, 30):
        for d in (rng.permutation(directions), directions[0] + 2.0 * (directions - directions[0]) + 0.5):
            want = brute_force_ranges(origin, d, segs, circ)
            assert np.array_equal(ray_ranges(origin, d, segs, circ), want)
            assert np.array_equal(lrf_numba.ray_ranges(origin, d, segs, circ), want)


def test_the_switch_names_the_caster_and_compiled_is_the_default():
    from robot_sim import lrf_numba
    from robot_sim.lrf import caster

    assert LrfParams().compiled  # the kernel by default; the numpy caster is the fallback
    assert caster(LrfParams(compiled=True)) is lrf_numba.ray_ranges  # numba is a test dependency
    assert caster(LrfParams(compiled=False)) is ray_ranges


def test_kernels_compile_where_numba_has_no_writable_cache(monkeypatch):
    """Without a cache location numba refuses cache=True at decoration; the kernel then compiles
    at each start (a read-only install, a DynamicUser unit) instead of failing the import."""
    import numba.core.caching

    from robot_sim.jit import njit

    monkeypatch.setattr(numba.core.caching.CacheImpl, "_locator_classes", [])
    with pytest.raises(RuntimeError, match="no locator"):
        numba.njit(cache=True)(lambda x: x + 1.0)
    kernel = njit(lambda x: x + 1.0)
    assert kernel(1.0) == 2.0 and kernel.signatures  # compiled, not the Python fallback


def test_precomputed_beam_angles_give_the_same_scan():
    """The robot node computes the beam angles once and passes them to every cast."""
    world, p = load_world("course"), LrfParams()
    pose = tuple(world.start_pose)
    a = cast(world, pose, p, np.random.default_rng(9))
    b = cast(world, pose, p, np.random.default_rng(9), beam_angles(p))
    assert np.array_equal(a.ranges, b.ranges) and np.array_equal(a.angles, b.angles) and len(a) > 1000
    rotated = cast(world, pose, p, np.random.default_rng(9), beam_angles(p) + 0.5)  # they are used
    assert not np.array_equal(rotated.ranges[:100], a.ranges[:100])
