"""The speed-ups made for the virtual-time executor give BIT-IDENTICAL results.

Each optimised function is compared, with ``==`` on float64 values (never a tolerance),
against the plain vectorised form it replaced, copied here verbatim as the reference: TTC
(eq. 14-21) and the proposed assist, the LRF ray caster, the footprint collision test, the
message codec and the NodeRunner schedule.  The scenes are random, plus real scans of the
shipped course, plus degenerate cases (sensor on a segment or its line, inside or on a circle,
beams aimed exactly at end points, points on annulus boundaries).
"""

from __future__ import annotations

import dataclasses
import math

import msgpack
import numpy as np
import pytest

from daemon import messages
from daemon.assist import proposed as proposed_mod
from daemon.assist import ttc
from daemon.assist.proposed import ProposedAssist, candidate_curvatures, candidate_ranges
from daemon.nodes.base import NodeRunner, Task
from robot_sim import collision, lrf
from robot_sim.params import LrfParams
from robot_sim.world import World, load_world

TWO_PI = 2.0 * math.pi


# ------------------------------------------------------------------ reference TTC (verbatim)
def ref_as_points(points):
    pts = np.asarray(points, dtype=float)
    if pts.size == 0:
        return pts.reshape(0, 2)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must be an (M, 2) array, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite (drop no-return beams before calling)")
    return pts


def ref_footprint_touched(points, half_width, length):
    if points.shape[0] == 0:
        return False
    inside = (np.abs(points[:, 0]) <= 0.5 * length) & (np.abs(points[:, 1]) <= half_width)
    return bool(inside.any())


def ref_straight_path_length(points, half_width):
    in_band = (np.abs(points[:, 1]) < half_width) & (points[:, 0] > 0.0)
    if not in_band.any():
        return math.inf
    return float(points[in_band, 0].min())


def ref_arc_path_lengths(points, radii, half_width):
    r = np.asarray(radii, dtype=float)[:, None]
    x = points[None, :, 0]
    y = points[None, :, 1]
    d2 = x * x + (y - r) ** 2
    abs_r = np.abs(r)
    inner = np.maximum(abs_r - half_width, 0.0)
    swept = (d2 > inner * inner) & (d2 < (abs_r + half_width) ** 2)
    theta = np.mod(np.sign(r) * np.arctan2(y - r, x) + 0.5 * math.pi, TWO_PI)
    theta_min = np.where(swept, theta, np.inf).min(axis=1, initial=np.inf)
    return abs_r[:, 0] * theta_min


def ref_arcs_ttc(points, v, omegas, *, half_width=0.19, omega_th=0.01, length=0.0, max_length=math.inf):
    omegas = np.atleast_1d(np.asarray(omegas, dtype=float))
    out = np.full(omegas.shape, math.inf)
    pts = ref_as_points(points)
    if not v > 0.0 or pts.shape[0] == 0:
        return out
    if ref_footprint_touched(pts, half_width, length):
        return np.zeros(omegas.shape)
    limit = np.broadcast_to(np.asarray(max_length, dtype=float), omegas.shape)
    straight = np.abs(omegas) < omega_th
    lengths = np.full(omegas.shape, math.inf)
    if straight.any():
        lengths[straight] = ref_straight_path_length(pts, half_width)
    if (~straight).any():
        radii = v / omegas[~straight]
        lengths[~straight] = ref_arc_path_lengths(pts, radii, half_width)
    lengths = np.where(lengths <= limit, lengths, math.inf)
    np.divide(np.maximum(lengths - 0.5 * length, 0.0), v, out=out, where=np.isfinite(lengths))
    return out


def ref_ttc(points, v, omega, *, half_width=0.19, omega_th=0.01, length=0.0):
    return float(ref_arcs_ttc(points, v, [omega], half_width=half_width, omega_th=omega_th, length=length)[0])


def same(a, b) -> bool:
    """Bit-identical float arrays/scalars (NaN == NaN, and -0.0 != 0.0)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


# ------------------------------------------------------------------ scenes
@pytest.fixture(scope="module")
def course_scans():
    """Real scans of the shipped course along its route: (points in the robot frame)."""
    world = load_world("course")
    p = LrfParams()
    rng = lrf.make_rng(p)
    route = world.route
    out = []
    for i in range(len(route) - 1):
        for f in np.linspace(0.0, 1.0, 6, endpoint=False):
            x, y = route[i] + f * (route[i + 1] - route[i])
            th = math.atan2(*(route[i + 1] - route[i])[::-1])
            s = lrf.cast(world, (x, y, th + 0.3 * math.sin(7 * f)), p, rng)
            out.append(lrf.scan_to_points(s.angles, s.ranges, p.mount_x, p.mount_y, p.mount_yaw))
    return out


def random_scene(rng):
    m = int(rng.integers(0, 300))
    pts = rng.uniform(-3, 3, (m, 2)) * rng.uniform(0.05, 1.0)
    if m and rng.random() < 0.3:  # points exactly on annulus boundaries and on the x axis
        r = rng.uniform(0.2, 3.0) * rng.choice([-1, 1])
        k = min(m, 20)
        phi = rng.uniform(0, TWO_PI, k)
        rho = abs(r) + rng.choice([-0.19, 0.19, 0.0], k)
        pts[:k] = np.column_stack([rho * np.cos(phi), r + rho * np.sin(phi)])
    return pts


# ------------------------------------------------------------------ TTC
def test_arcs_ttc_identical_on_random_scenes():
    rng = np.random.default_rng(11)
    for _ in range(1500):
        pts = random_scene(rng)
        n = int(rng.integers(1, 40)) if rng.random() < 0.9 else 100  # > 64 arcs: the array form
        omegas = rng.uniform(-3, 3, n)
        if rng.random() < 0.3:
            omegas[0] = 0.0
        if rng.random() < 0.2:
            omegas[-1] = 0.005  # below Omega_th: straight
        v = float(rng.choice([0.3, rng.uniform(-0.1, 1.0), 1e-3, 0.0]))
        u = rng.random()
        ml = math.inf if u < 0.3 else float(rng.uniform(0, 3)) if u < 0.6 else rng.uniform(-0.5, 3, n)
        hw = float(rng.choice([0.19, 0.05, 0.5]))
        length = float(rng.choice([0.0, 0.45]))
        kw = dict(half_width=hw, omega_th=0.01, length=length)
        want = ref_arcs_ttc(pts, v, omegas, max_length=ml, **kw)
        assert same(ttc.arcs_time_to_collision(pts, v, omegas, max_length=ml, **kw), want)
        prep = ttc.PreparedPoints(pts)
        assert same(ttc.arcs_time_to_collision(prep, v, omegas, max_length=ml, **kw), want)
        for w in (float(omegas[0]), 0.0, 2.5, -0.7):
            assert same(ttc.time_to_collision(pts, v, w, **kw), ref_ttc(pts, v, w, **kw))
            assert same(ttc.time_to_collision(prep, v, w, **kw), ref_ttc(pts, v, w, **kw))


def test_helpers_identical_on_random_scenes():
    rng = np.random.default_rng(12)
    for _ in range(500):
        pts = ref_as_points(random_scene(rng))
        radii = rng.uniform(-3, 3, int(rng.integers(0, 12)))
        hw = float(rng.uniform(0.01, 1.0))
        assert same(ttc.arc_path_lengths(pts, radii, hw), ref_arc_path_lengths(pts, radii, hw))
        if pts.shape[0]:
            assert same(ttc.straight_path_length(pts, hw), ref_straight_path_length(pts, hw))
        assert ttc.footprint_touched(pts, hw, 0.45) == ref_footprint_touched(pts, hw, 0.45)


def test_candidate_arcs_identical_on_course_scans(course_scans):
    """The proposed assist's own use: 21 arcs within R_th on real scans, many speeds."""
    for n, r_th in ((21, 0.7), (31, 1.5), (5, 0.3)):
        curv = candidate_curvatures(n, r_th)
        for pts in course_scans:
            for v in (0.02, 0.3, 0.45):
                for length in (0.0, 0.45):
                    # ranges measured from the centre, or from the front edge (past half a turn)
                    for ranges in (candidate_ranges(n, r_th), candidate_ranges(n, r_th) + 0.5 * length):
                        kw = dict(half_width=0.19, omega_th=0.01, length=length)
                        got = ttc.arcs_time_to_collision(pts, v, v * curv, max_length=ranges, **kw)
                        assert same(got, ref_arcs_ttc(pts, v, v * curv, max_length=ranges, **kw))


def test_proposed_assist_steps_identical(course_scans, monkeypatch):
    """Whole step sequences (filters, hysteresis, cases) against the same law on the reference
    TTC functions."""
    rng = np.random.default_rng(13)
    inputs = [(pts, float(rng.uniform(0.0, 0.45)), float(rng.normal(0, 0.5))) for pts in course_scans * 3]
    configs = [dict(half_width=0.19, length=0.45, f_max=5.0), dict(half_width=0.19, length=0.0, f_max=5.0),
               dict(half_width=0.3, length=0.2, f_max=2.0, arc_range="full"),
               dict(half_width=0.19, length=0.45, f_max=5.0, N=31, R_th=1.5)]

    def run(kw):
        law = ProposedAssist(**kw)
        return [law.step(p, v, w, 0.025) for p, v, w in inputs]

    fast = [run(kw) for kw in configs]
    monkeypatch.setattr(proposed_mod, "PreparedPoints", ref_as_points)
    monkeypatch.setattr(proposed_mod, "time_to_collision", ref_ttc)
    monkeypatch.setattr(proposed_mod, "arcs_time_to_collision", ref_arcs_ttc)
    plain = [run(kw) for kw in configs]
    cases = set()
    for fa, pa in zip(fast, plain):
        for a, b in zip(fa, pa):
            for f in dataclasses.fields(a):
                assert same(getattr(a, f.name), getattr(b, f.name)), f.name
            cases.add(a.case)
    assert {0, 1} <= cases  # the comparison covered the assist acting and not acting


# ------------------------------------------------------------------ LRF
def ref_cast_ranges(world, pose, p):
    angles = lrf.beam_angles(p)
    sx, sy, sth = lrf.sensor_pose(pose, p)
    return lrf.ray_ranges((sx, sy), sth + angles, world.segments, world.circles)


def fast_cast_ranges(world, pose, p):
    sx, sy, sth = lrf.sensor_pose(pose, p)
    return lrf._cast_ranges((sx, sy), sth, lrf._beam_angles_cached(p), world.segments, world.circles)


def test_cast_identical_on_the_course():
    world = load_world("course")
    x0, y0, x1, y1 = world.bounds()
    rng = np.random.default_rng(21)
    for fov, beams in ((270.0, 1081), (360.0, 720), (180.0, 361), (90.0, 7)):
        p = LrfParams(fov_deg=fov, beams=beams)
        for _ in range(150):
            pose = (rng.uniform(x0 - 1, x1 + 1), rng.uniform(y0 - 1, y1 + 1), rng.uniform(-7, 7))
            assert same(fast_cast_ranges(world, pose, p), ref_cast_ranges(world, pose, p))


def test_cast_identical_in_degenerate_scenes():
    rng = np.random.default_rng(22)
    for _ in range(400):
        n = int(rng.integers(0, 30))
        a = rng.uniform(-5, 5, (n, 2))
        segs = np.hstack([a, a + rng.uniform(-2, 2, (n, 2))])
        if n and rng.random() < 0.3:
            segs[0, 2:] = segs[0, :2]  # zero-length segment
        nc = int(rng.choice([0, 1, 3, 8]))
        circ = np.column_stack([rng.uniform(-5, 5, (nc, 2)), rng.uniform(0.0, 0.8, nc)])
        world = World.from_arrays(segs, circ)
        p = LrfParams(fov_deg=float(rng.choice([270.0, 360.0, 180.0])), beams=int(rng.choice([1081, 361, 100])),
                      noise_sigma=0.0, mount_x=0.0)
        o = rng.uniform(-5, 5, 2)
        th = float(rng.uniform(-4, 4))
        u = rng.random()
        if n and u < 0.25:  # the sensor on an end point, on the segment, on its line
            k = int(rng.integers(n))
            o = segs[k, :2] + rng.choice([0.0, 1.0, 0.5, 1.5, -0.5, 1e-9]) * (segs[k, 2:] - segs[k, :2])
        elif nc and u < 0.4:  # on or inside a circle
            k = int(rng.integers(nc))
            phi = rng.uniform(0, TWO_PI)
            o = circ[k, :2] + circ[k, 2] * rng.choice([1.0, 0.5, 1 + 1e-12]) * np.array([math.cos(phi), math.sin(phi)])
        elif n and u < 0.55:  # a beam aimed exactly at an end point
            k = int(rng.integers(n))
            j = int(rng.integers(p.beams))
            th = math.atan2(segs[k, 1] - o[1], segs[k, 0] - o[0]) - float(lrf.beam_angles(p)[j])
        pose = (float(o[0]), float(o[1]), th)
        assert same(fast_cast_ranges(world, pose, p), ref_cast_ranges(world, pose, p))


def test_cast_keeps_its_contract():
    """Noise draws, drops and the Scan fields are those of the plain caster."""
    world = load_world("course")
    p = LrfParams()
    pose = tuple(world.start_pose)
    a = lrf.cast(world, pose, p, np.random.default_rng(5))
    ranges = ref_cast_ranges(world, pose, p) + np.random.default_rng(5).normal(0.0, p.noise_sigma, p.beams)
    keep = np.flatnonzero((ranges >= p.range_min) & (ranges <= p.range_max))
    assert same(a.ranges, ranges[keep]) and same(a.angles, lrf.beam_angles(p)[keep])
    assert a.index.tolist() == keep.tolist()


def test_scan_to_points_identical():
    rng = np.random.default_rng(23)
    for _ in range(200):
        n = int(rng.integers(0, 1200))
        a = rng.uniform(-2.4, 2.4, n).astype(rng.choice([np.float32, np.float64]))
        r = rng.uniform(0.02, 30, n).astype(np.float32)
        mx, my, myaw = (float(x) for x in rng.choice([0.0, 0.15, -0.3], 3))
        aa = np.asarray(a, dtype=float) + myaw
        want = np.column_stack([mx + np.asarray(r, float) * np.cos(aa), my + np.asarray(r, float) * np.sin(aa)])
        assert same(lrf.scan_to_points(a, r, mx, my, myaw), want)


# ------------------------------------------------------------------ collision
def test_collides_identical_to_clearance_test():
    rng = np.random.default_rng(31)
    course = load_world("course")
    worlds = [course]
    for _ in range(5):
        n = int(rng.integers(1, 15))
        a = rng.uniform(-3, 3, (n, 2))
        worlds.append(World.from_dict({
            "start_pose": [0, 0, 0], "start_line": [[0, -1], [0, 1]], "finish_line": [[1, -1], [1, 1]],
            "route": [[0, 0], [1, 0]],
            "segments": [{"a": list(p), "b": list(p + rng.uniform(-1, 1, 2))} for p in a],
            "boxes": [{"center": list(rng.uniform(-3, 3, 2)), "size": list(rng.uniform(0.1, 2.0, 2)),
                       "yaw": float(rng.uniform(-3, 3))} for _ in range(3)],
            "circles": [{"center": list(rng.uniform(-3, 3, 2)), "radius": float(rng.uniform(0.05, 0.5))}]}))
    hits = 0
    for world in worlds:
        x0, y0, x1, y1 = world.bounds()
        for _ in range(600):
            pose = (rng.uniform(x0 - 1, x1 + 1), rng.uniform(y0 - 1, y1 + 1), rng.uniform(-4, 4))
            for D, L in ((0.19, 0.45), (0.3, 0.1)):
                want = collision.clearance(world, pose, D, L) <= collision.TOUCH_TOL
                assert collision.collides(world, pose, D, L) == want, (pose, D, L)
                hits += want
    assert hits > 300  # near and far poses both covered


def test_collides_at_exact_contact_and_inside_boxes():
    world = load_world("course")
    # robot centres on and just off every segment at its half width, any heading
    rng = np.random.default_rng(32)
    for ax, ay, bx, by in world.segments:
        for _ in range(30):
            f = rng.uniform(0, 1)
            n = np.array([-(by - ay), bx - ax]) / math.hypot(bx - ax, by - ay)
            for d in (0.19, 0.19 + 1e-9, 0.19 - 1e-9, 0.2945, 0.3):
                c = np.array([ax, ay]) + f * np.array([bx - ax, by - ay]) + d * n
                pose = (c[0], c[1], rng.choice([0.0, math.pi / 2, rng.uniform(-4, 4)]))
                assert collision.collides(world, pose, 0.19, 0.45) == (
                    collision.clearance(world, pose, 0.19, 0.45) <= collision.TOUCH_TOL)
    for cx, cy, sx, sy, yaw in world.boxes:
        assert collision.collides(world, (cx, cy, 0.0), 0.19, 0.45)


# ------------------------------------------------------------------ codec
def generic_to_bytes(msg):
    return msgpack.packb({k: kind.enc(getattr(msg, n)) for n, k, kind in msg._table}, use_bin_type=True)


def generic_decode(cls, data):
    return messages.Message.from_bytes.__func__(cls, data)


def sample_messages(rng):
    arr = rng.uniform(0.1, 5, 50).astype(np.float32)
    return [
        messages.CmdVel(seq=1, t=2, v=0.3, omega=-0.1),
        messages.Odom(seq=3, t=4, x=1.0, y=-2.0, theta=0.5, v=0.1, omega=0.0, collided=True),
        messages.DeviceState(seq=5, t=6, x1=0.01, x2=-0.02, f_cmd_v=0.5, f_cmd_omega=-1.0, f_op_v=2.0,
                             f_op_omega=0.0, v_cmd=0.2, omega_cmd=0.1),
        messages.Scan(seq=7, t=8, angles=np.linspace(-2, 2, 50), ranges=arr, mount_x=0.15, mount_y=0.0, mount_yaw=0.0),
        messages.AssistForce(seq=9, t=10, f_v=-0.5, f_omega=0.2, case=2, ttc=math.inf, state="ok",
                             method="proposed", scan_t=8),
        messages.AssistDebug(seq=11, t=12, arc_omega=np.linspace(-1, 1, 21), arc_ttc=np.full(21, np.inf), chosen=3),
        messages.RobotEvent(seq=13, t=14, kind="collision", x=1.0, y=2.0),
    ]


def test_generated_encoders_give_the_generic_bytes():
    rng = np.random.default_rng(41)
    for msg in sample_messages(rng):
        assert msg.to_bytes() == generic_to_bytes(msg)


def _mutations(obj: dict, rng):
    """Valid and invalid variants of a decoded map."""
    yield dict(obj)
    for k in obj:
        for bad in (None, True, 1, -1, 2**64 - 1, -2**63, 1.5, float("nan"), float("inf"), -float("inf"), "ok", "x", b"\x00\x00\x80\x7f",
                    b"\x00\x00\xc0\x7f" * 3, np.float32(-1).tobytes() * 2, b"\x01", (1, 2), {"a": 1}):
            d = dict(obj)
            d[k] = bad
            yield d
        d = dict(obj)
        del d[k]
        yield d
    d = dict(obj)
    d["zz"] = 1
    yield d


def test_generated_decoders_match_the_generic_decoder():
    rng = np.random.default_rng(42)
    n_ok = n_bad = 0
    for msg in sample_messages(rng):
        cls = type(msg)
        obj = msgpack.unpackb(msg.to_bytes(), raw=False, use_list=False, strict_map_key=True)
        payloads = [msgpack.packb(m, use_bin_type=True) for m in _mutations(obj, rng)]
        payloads += [b"", b"\xc1", b"\x91\x01", msgpack.packb([1, 2]), msg.to_bytes()[:-1]]
        for data in payloads:
            try:
                want = generic_decode(cls, data)
            except messages.DecodeError as e:
                with pytest.raises(messages.DecodeError) as got:
                    cls.from_bytes(data)
                assert str(got.value) == str(e) and got.value.field == e.field
                n_bad += 1
                continue
            got = cls.from_bytes(data)
            assert type(got) is cls and got == want
            for f in dataclasses.fields(cls):
                a, b = getattr(got, f.name), getattr(want, f.name)
                assert type(a) is type(b) and (same(a, b) if isinstance(a, (float, np.ndarray)) else a == b)
            n_ok += 1
    assert n_ok > 50 and n_bad > 200


# ------------------------------------------------------------------ NodeRunner
class PlainRunner:
    """The NodeRunner tick loop before the precomputed schedule (verbatim)."""

    def __init__(self, runner: NodeRunner):
        self.tasks, self._every = runner.tasks, list(runner._every)
        self._last = [None] * len(self.tasks)
        self._k = 0

    def tick(self, t_ns, dt):
        k = self._k
        self._k = k + 1
        for i, task in enumerate(self.tasks):
            if k % self._every[i]:
                continue
            last = self._last[i]
            self._last[i] = t_ns
            task.fn(t_ns, task.period_s if last is None else (t_ns - last) * 1e-9)


class _FakeNode:
    def __init__(self, tasks):
        self._tasks = tasks

    def all_tasks(self):
        return self._tasks


@pytest.mark.parametrize("periods", [(0.001, 0.01, 0.01, 0.05), (0.005, 0.025, 0.05), (0.004, 0.006, 0.0007), (0.3,)])
def test_node_runner_schedule_matches_the_plain_loop(periods):
    calls = {"fast": [], "plain": []}

    def tasks(kind):
        return [Task(f"t{i}", p, lambda t, dt, i=i, kind=kind: calls[kind].append((i, t, dt))) for i, p in enumerate(periods)]

    fast = NodeRunner(_FakeNode(tasks("fast")))
    plain = PlainRunner(NodeRunner(_FakeNode(tasks("plain"))))
    base = round(fast.base_period_s * 1e9)
    jitter = np.random.default_rng(1).integers(0, 3000, 700)
    t = 10**9
    for j in jitter:
        t += base + int(j)  # measured (irregular) tick times, as in real time
        fast.tick(t, 0.0)
        plain.tick(t, 0.0)
    assert calls["fast"] == calls["plain"] and len(calls["fast"]) >= 100
