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
from daemon.assist.output import AssistOutput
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


# ================================================================== second round of fast paths
# (device tick, kinematics, start/finish lines, message construction and decode reuse, scan
# points and LRF shortcuts, footprint prefilter, virtual executor), each against the plain form.
def same_tuple(a, b) -> bool:
    """Bit-identical tuples of floats/bools (NaN == NaN, -0.0 != 0.0)."""
    return len(a) == len(b) and all(
        type(x) is type(y) and (x == y if isinstance(x, bool) else same(x, y)) for x, y in zip(a, b))


# ------------------------------------------------------------------ device (1 kHz)
def _device(**over):
    from daemon import config
    from device_sim.device import HapticDevice

    cfg = config.load(None, [f"{k}={v}" for k, v in over.items()])
    return HapticDevice(cfg.device, cfg.operator, V_max=cfg.robot.V_max, Omega_max=cfg.robot.Omega_max)


def _device_state(d) -> tuple:
    return (d.plant1.x, d.plant1.v, d.plant1.f_hand, d.plant2.x, d.plant2.v, d.plant2.f_hand,
            d.vel1.x_prev, d.vel1.v, d.vel2.x_prev, d.vel2.v,
            *(o.v_prev for o in (d.dob1, d.dob2, d.rfob1, d.rfob2)),
            *(o.f_hat for o in (d.dob1, d.dob2, d.rfob1, d.rfob2)),
            d.current1, d.current2, d.t_active, d.active)


@pytest.mark.parametrize("over", [{}, {"operator.K_h": 500.0}, {"device.fric_comp_coulomb": 0.0, "device.fric_comp_viscous": 0.0}])
def test_device_step_identical_to_the_plain_step(over):
    """HapticDevice.step (inlined) against _step_plain (the component methods) on seeded random
    inputs: outputs and every piece of state, through activation, deactivation, end stops,
    saturated and NaN force commands, and dt changes (one with several plant sub-steps)."""
    rng = np.random.default_rng(51)
    fast, plain = _device(**over), _device(**over)
    for k in range(6000):
        if k == 200:
            fast.activate(), plain.activate()
        if k == 4000:
            fast.deactivate(), plain.deactivate()
        if k == 4500:
            fast.activate(0.01, -0.02), plain.activate(0.01, -0.02)
        dt = 0.001 if k % 700 else float(rng.choice([0.0005, 0.0023, 0.001]))
        f1, f2 = rng.normal(0.0, 4.0, 2)
        if k % 97 == 0:
            f1 = float(rng.choice([np.nan, 1e6, -1e6]))
        xd1, xd2 = rng.normal(0.0, 0.04, 2) * (3.0 if k % 1000 < 100 else 1.0)  # past the end stops at times
        a = fast.step(dt, float(f1), float(f2), float(xd1), float(xd2))
        b = plain._step_plain(dt, float(f1), float(f2), float(xd1), float(xd2))
        assert type(a) is type(b) and same_tuple(a, b), k
        assert same_tuple(_device_state(fast), _device_state(plain)), k
    with pytest.raises(ValueError):
        fast.step(0.0, 0.0, 0.0, 0.0, 0.0)


def test_device_encoder_rounding_trick():
    """x1 = round(x/r)*r as in Encoder.measure, for halves, negatives, zeros and huge values."""
    from device_sim.plant import Encoder

    rng = np.random.default_rng(52)
    res = 1e-6
    qs = np.concatenate([rng.uniform(-1e5, 1e5, 20000), np.arange(-10, 10) + 0.5, [0.0, -0.0, 0.49999999999999994,
                         -0.5, 2.0**51 - 0.5, -(2.0**51) + 0.5, 2.0**52, 1e300]])
    d = _device()
    d.activate()
    enc = Encoder(res)
    for q in qs.tolist():
        x = q * res
        d.plant1.x, d.plant1.v = x, 0.0  # one tick from here: the encoder reads x after the step
        fast_x = d.step(0.001, 0.0, 0.0, x, 0.0).x1
        assert same(fast_x, enc.measure(d.plant1.x))


# ------------------------------------------------------------------ kinematics
def test_kinematics_step_identical_to_the_composed_form():
    from robot_sim import kinematics
    from robot_sim.params import RobotParams

    rng = np.random.default_rng(53)
    lim = RobotParams()
    for _ in range(30000):
        s = kinematics.RobotState(*rng.uniform(-8, 8, 2), float(rng.uniform(-4, 4)),
                                  float(rng.choice([rng.uniform(-1, 1), 0.0, -0.0])),
                                  float(rng.choice([rng.uniform(-2, 2), 0.0, 1e-12])))
        v = float(rng.choice([rng.uniform(-1, 1), 0.0, 2.0, -0.0]))
        w = float(rng.choice([rng.uniform(-3, 3), 0.0, 1e-9, -2e-2, 5.0]))
        dt = float(rng.choice([0.01, 0.005, 0.0, 1e-3, 0.1]))
        a, b = kinematics.step(s, v, w, dt, lim), kinematics._step_plain(s, v, w, dt, lim)
        assert type(a) is type(b) is kinematics.RobotState and same_tuple(a, b)
        assert a.pose == (a.x, a.y, a.theta) and type(a.pose) is tuple
    for bad in ((math.nan, 0.0, 0.01), (0.0, math.inf, 0.01), (0.0, 0.0, -1.0)):
        with pytest.raises(ValueError):
            kinematics.step(kinematics.RobotState(), *bad, lim)


# ------------------------------------------------------------------ start / finish lines
def ref_segments_cross(line, p0, p1) -> bool:
    """segments_cross before the float fast path (verbatim)."""
    (ax, ay), (bx, by) = np.asarray(line, dtype=float)
    px, py = float(p0[0]), float(p0[1])
    qx, qy = float(p1[0]), float(p1[1])

    def orient(ux, uy, vx, vy, wx, wy):
        return (vx - ux) * (wy - uy) - (vy - uy) * (wx - ux)

    d1 = orient(ax, ay, bx, by, px, py)
    d2 = orient(ax, ay, bx, by, qx, qy)
    d3 = orient(px, py, qx, qy, ax, ay)
    d4 = orient(px, py, qx, qy, bx, by)
    if d1 * d2 > 0 or d3 * d4 > 0:
        return False
    if d1 == 0 and d2 == 0:
        return (min(px, qx) <= max(ax, bx) and min(ax, bx) <= max(px, qx)
                and min(py, qy) <= max(ay, by) and min(ay, by) <= max(py, qy))
    return True


def test_line_crossings_identical():
    from robot_sim.world import segments_cross

    rng = np.random.default_rng(54)
    course = load_world("course")
    grid = np.round(rng.uniform(-2, 2, (4000, 6)) * 2) / 2  # many collinear, touching and shared points
    free = rng.uniform(-2, 2, (4000, 6))
    hits = 0
    for row in np.concatenate([grid, free]):
        line = row[:4].reshape(2, 2)
        p0, p1 = tuple(row[2:4]), tuple(row[4:6])
        want = ref_segments_cross(line, p0, p1)
        assert segments_cross(line, p0, p1) == want
        w = World.from_arrays(start_line=line, finish_line=line[::-1])
        assert w.crosses_start(p0, p1) == want and w.crosses_finish(p0, p1) == ref_segments_cross(line[::-1], p0, p1)
        hits += want
        q0, q1 = tuple(course.start_line[0] + row[2:4]), tuple(course.start_line[1] + row[4:6])
        assert course.crosses_start(q0, q1) == ref_segments_cross(course.start_line, q0, q1)
        assert course.crosses_finish(q0, q1) == ref_segments_cross(course.finish_line, q0, q1)
    assert hits > 500
    # writable line arrays are read afresh on every call
    w = World(segments=np.zeros((0, 4)), circles=np.zeros((0, 3)), start_pose=np.zeros(3),
              start_line=np.array([[0.0, -1.0], [0.0, 1.0]]), finish_line=np.array([[1.0, -1.0], [1.0, 1.0]]),
              route=np.zeros((2, 2)))
    assert w.crosses_start((-1, 0), (1, 0))
    w.start_line[:] = [[5.0, -1.0], [5.0, 1.0]]
    assert not w.crosses_start((-1, 0), (1, 0))


# ------------------------------------------------------------------ message construction and decode reuse
def test_generated_message_init_is_the_dataclass_init():
    rng = np.random.default_rng(55)
    for msg in sample_messages(rng):
        cls = type(msg)
        names = [f.name for f in dataclasses.fields(cls)]
        vals = [getattr(msg, n) for n in names]
        by_pos, by_kw = cls(*vals), cls(**dict(zip(names, vals)))
        for m in (by_pos, by_kw, dataclasses.replace(msg)):
            assert type(m) is cls and list(m.__dict__) == names
            assert all(m.__dict__[n] is v for n, v in zip(names, vals))
            assert m.to_bytes() == msg.to_bytes() == generic_to_bytes(m)
        with pytest.raises(dataclasses.FrozenInstanceError):
            by_pos.seq = 5
        with pytest.raises(TypeError):
            cls(*vals[:-1])
        with pytest.raises(TypeError):
            cls(*vals, 1)


def test_decode_reuse_of_the_same_payload():
    """One payload object decoded twice (two subscribers) gives the same message; equal bytes in
    another object, and other payloads in between, are decoded afresh, with the same values."""
    rng = np.random.default_rng(56)
    for msg in sample_messages(rng):
        cls = type(msg)
        data = msg.to_bytes()
        first = cls.from_bytes(data)
        assert cls.from_bytes(data) is first
        copy = bytes(bytearray(data))
        again = cls.from_bytes(copy)
        assert again is not first and again == first == generic_decode(cls, data)
        assert cls.from_bytes(data) == first  # after another payload: decoded again, equal
        with pytest.raises(messages.DecodeError):
            cls.from_bytes(data[:-1])
        assert cls.from_bytes(copy) == first


# ------------------------------------------------------------------ scan points, LRF shortcuts
def ref_scan_to_points(angles, ranges, mount_x=0.0, mount_y=0.0, mount_yaw=0.0):
    """scan_to_points before the cos/sin cache (verbatim)."""
    a = np.asarray(angles, dtype=float) + mount_yaw
    r = np.asarray(ranges, dtype=float)
    out = np.empty((r.shape[0] if r.ndim else 1, 2)) if a.ndim <= 1 and r.ndim <= 1 and a.shape == r.shape else None
    if out is None:
        return np.column_stack([mount_x + r * np.cos(a), mount_y + r * np.sin(a)])
    np.multiply(r, np.cos(a), out=out[:, 0])
    out[:, 0] += mount_x
    np.multiply(r, np.sin(a), out=out[:, 1])
    out[:, 1] += mount_y
    return out


def test_scan_to_points_reuses_only_identical_angles():
    rng = np.random.default_rng(57)
    a32 = np.linspace(-2.35, 2.35, 1081).astype(np.float32)
    cases = []
    for k in range(60):
        r = rng.uniform(0.05, 30, 1081).astype(np.float32)
        a = a32 if k % 3 else a32.copy()  # the same array object, or equal values in a new one
        yaw = [0.0, -0.0, 0.0, 0.1, float("nan")][k % 5]
        cases.append((a, r, 0.15, float(rng.choice([0.0, -0.0, 0.2])), yaw))
    cases.append((a32.astype(np.float64), cases[0][1], 0.15, 0.0, 0.0))  # same values, other dtype
    w = a32.copy()
    cases += [(w, cases[0][1], 0.0, 0.0, 0.0), (w, cases[0][1], 0.0, 0.0, 0.0)]
    for i, (a, r, mx, my, yaw) in enumerate(cases):
        if i == len(cases) - 1:
            w[5] += 0.25  # a writable angle array changed in place: recognised by its bytes
        assert same(lrf.scan_to_points(a, r, mx, my, yaw), ref_scan_to_points(a, r, mx, my, yaw))
    for a, r in ((np.float32(0.3), np.float32(2.0)), ([0.1, 0.2], [1.0, 2.0]), (np.zeros((2, 3)), np.ones((2, 3)))):
        assert same(lrf.scan_to_points(a, r, 0.1, 0.0, 0.0), ref_scan_to_points(a, r, 0.1, 0.0, 0.0))


def ref_cast(world, pose, params, rng):
    """cast() on the plain caster (ray_ranges) and the plain gathers (verbatim otherwise)."""
    angles = lrf.beam_angles(params)
    sx, sy, sth = lrf.sensor_pose(pose, params)
    ranges = lrf.ray_ranges((sx, sy), sth + angles, world.segments, world.circles)
    if params.noise_sigma > 0.0:
        ranges = ranges + rng.normal(0.0, params.noise_sigma, ranges.shape[0])
    keep = np.flatnonzero((ranges >= params.range_min) & (ranges <= params.range_max))
    return lrf.Scan(angles=angles[keep], ranges=ranges[keep], index=keep)


def test_cast_shortcuts_identical():
    """Every beam kept (no gathers), the same heading twice (cos/sin reused), circles hidden
    behind walls (skipped), partly hidden or grazed; Scan fields as the plain cast's."""
    rng = np.random.default_rng(58)
    course = load_world("course")
    walls = [[-4, -4, 4, -4], [4, -4, 4, 4], [4, 4, -4, 4], [-4, 4, -4, -4], [0.5, -1.0, 0.5, 1.0]]
    circles = [[1.5, 0.0, 0.3], [1.5, 1.2, 0.25], [0.6, 0.0, 0.05], [2.5, -0.9, 0.4], [0.5, 1.3, 0.3]]
    box_world = World.from_arrays(walls, circles)
    for world in (course, box_world):
        x0, y0, x1, y1 = world.bounds()
        for p in (LrfParams(), LrfParams(noise_sigma=0.0, range_max=3.0), LrfParams(fov_deg=360.0, beams=720)):
            for k in range(120):
                if k % 2 == 0:  # every other pose keeps the heading
                    th = float(rng.uniform(-4, 4))
                pose = (float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)), th)
                if world is box_world and k % 4 == 1:  # aimed past the edge of the wall at a circle behind it
                    pose = (-1.0, float(rng.choice([1.0, 1.0 + 1e-9, 0.999999])), math.atan2(0.0, 1.0))
                seed = int(rng.integers(1 << 30))
                a = lrf.cast(world, pose, p, np.random.default_rng(seed))
                b = ref_cast(world, pose, p, np.random.default_rng(seed))
                for f in ("angles", "ranges", "index"):
                    x, y = getattr(a, f), getattr(b, f)
                    assert x.dtype == y.dtype and x.tobytes() == y.tobytes() and x.flags.writeable, (f, pose)
                assert a.angles is not lrf._beam_angles_cached(p)


# ------------------------------------------------------------------ footprint prefilter, arcs with huge radii
def test_prepared_points_touched_identical():
    """PreparedPoints.touched (dist2 prefilter, then the rectangle test) against the plain test,
    with points on the rectangle's edges and corners and just outside them."""
    rng = np.random.default_rng(59)
    for _ in range(3000):
        hw = float(rng.choice([0.19, 0.3, 0.0, 1e-3]))
        length = float(rng.choice([0.45, 0.0, 0.2]))
        pts = random_scene(rng)
        if pts.shape[0] and rng.random() < 0.5:
            k = min(pts.shape[0], 8)
            sx, sy = rng.choice([-1.0, 1.0], (2, k))
            eps = rng.choice([0.0, 1e-12, -1e-12, 1e-3], (2, k))
            pts[:k] = np.column_stack([sx * (0.5 * length + eps[0]), sy * (hw + eps[1]) * rng.choice([1.0, 0.3], k)])
        prep = ttc.PreparedPoints(pts)
        assert prep.touched(hw, length) == ref_footprint_touched(ref_as_points(pts), hw, length)


def test_arcs_with_huge_radii_keep_the_reach_test():
    """Radii beyond _PAIR_REACH_FREE_R (fast robot, tiny turn rates) take the per-arc reach test;
    the result is the reference TTC either way."""
    rng = np.random.default_rng(60)
    for _ in range(300):
        pts = random_scene(rng) * float(rng.choice([1.0, 30.0]))
        v = float(rng.choice([1e3, 50.0, 0.3]))
        omegas = rng.choice([1, -1], 12) * rng.uniform(0.0101, 0.02, 12)
        ml = rng.uniform(0.0, 40.0, 12)
        kw = dict(half_width=0.19, omega_th=0.01, length=0.45)
        assert same(ttc.arcs_time_to_collision(pts, v, omegas, max_length=ml, **kw),
                    ref_arcs_ttc(pts, v, omegas, max_length=ml, **kw))


def test_near_index_cache_alternating_worlds():
    rng = np.random.default_rng(61)
    worlds = [load_world("course"), World.from_arrays([[0, 0, 2, 0], [2, 0, 2, 2]], [[1.0, 1.0, 0.3]])]
    for _ in range(3000):
        world = worlds[int(rng.integers(2))]
        D, L = (0.19, 0.45) if rng.random() < 0.7 else (0.3, 0.1)
        x0, y0, x1, y1 = world.bounds()
        pose = (rng.uniform(x0 - 0.5, x1 + 0.5), rng.uniform(y0 - 0.5, y1 + 0.5), rng.uniform(-4, 4))
        assert collision.collides(world, pose, D, L) == (collision.clearance(world, pose, D, L) <= collision.TOUCH_TOL)


# ------------------------------------------------------------------ virtual executor
def ref_run_to(self, t_end: int) -> None:
    """VirtualSystem._run_to before the second round (verbatim): the source choice is redone
    after every heap event."""
    import heapq

    q, pop, clock, srcs = self._q, heapq.heappop, self.clock, self._sources
    n = 0
    while True:
        src = None
        for s_ in srcs:
            if src is None or s_.t < src.t:
                src = s_
        if q:
            top = q[0]
            if src is None or top[0] < src.t or (top[0] == src.t and top[1] < src.order):
                if top[0] > t_end:
                    break
                t, _o, _s, fn, arg = pop(q)
                clock._t = t
                fn(arg)
                n += 1
                continue
        if src is None or src.t > t_end:
            break
        bound_t, bound_o = t_end + 1, -1
        for s_ in srcs:
            if s_ is not src and (s_.t < bound_t or (s_.t == bound_t and s_.order < bound_o)):
                bound_t, bound_o = s_.t, s_.order
        order, period, tick, dt = src.order, src.period_ns, src.tick, src.dt
        t = src.t
        while True:
            clock._t = t
            src.t = t + period
            tick(t, dt)
            n += 1
            t += period
            if t > bound_t or (t == bound_t and order > bound_o):
                break
            if q:
                top = q[0]
                if top[0] < t or (top[0] == t and top[1] < order):
                    break
    self._events += n
    if clock._t < t_end:
        clock._t = t_end


def ref_send(self, key, payload, link) -> None:
    """VirtualSystem._send before the second round (verbatim)."""
    import heapq

    t = self.clock._t
    if link is None:
        arrival = t
    else:
        arrival = link.arrival(t)
        if arrival is None:
            return
    if arrival == t and not self._route(key):
        if link is not None:
            link.stats.delivered += 1
        return
    heapq.heappush(self._q, (arrival, 10, next(self._count), self._deliver, (key, payload, link)))


def ref_deliver(self, arg) -> None:
    key, payload, link = arg
    if link is not None:
        link.stats.delivered += 1
    for d in self._route(key):
        d(key, payload)


def _trace_run(monkeypatch, plain):
    import hashlib

    from daemon import config
    from daemon.virtual import _DELIVERY, VirtualSystem

    if plain:
        assert _DELIVERY == 10
        monkeypatch.setattr(VirtualSystem, "_run_to", ref_run_to)
        monkeypatch.setattr(VirtualSystem, "_send", ref_send)
        monkeypatch.setattr(VirtualSystem, "_deliver", ref_deliver)
    cfg = config.load(None, ['latency."robot/scan".delay_ms=30', 'latency."robot/scan".jitter_ms=10',
                             'latency."device/cmd_vel".delay_ms=3', 'latency."assist/force".loss=0.1'])
    vs = VirtualSystem(cfg, seed=3)
    rec = vs.recorder(0.01)
    h = hashlib.sha256()
    order = []

    def seen(k, p):
        h.update(vs.clock._t.to_bytes(8, "little") + k.encode() + p)

    vs.bus()._subscribe(f"{vs.ns}/**", seen)
    vs.on_sample(0.0037, lambda s: order.append(("sample", s.clock._t)))
    vs.at(1.5, lambda s: s.cut("robot/odom"))
    vs.at(2.5, lambda s: s.restore("robot/odom"))
    r1 = vs.run(2.0)
    r2 = vs.run(4.0, stop=lambda s: s.robot.distance_m > 1.0)
    st = vs.query(f"{vs.ns}/assist/status")
    return rec.data(), h.hexdigest(), order, (r1.events, r2.events, r2.stopped, vs.t_s), len(st), vs.link_stats()


def test_virtual_executor_identical_to_the_plain_loop(monkeypatch):
    fast = _trace_run(monkeypatch, False)
    plain = _trace_run(monkeypatch, True)
    data_f, data_p = fast[0], plain[0]
    assert set(data_f) == set(data_p) and all(same(data_f[k], data_p[k]) for k in data_f)
    assert fast[1:] == plain[1:]


# ------------------------------------------------------------------ proposed assist: the choice of arc
class RefProposedAssist(ProposedAssist):
    """ProposedAssist with Step 4 on numpy arrays, as before the second round (verbatim)."""

    def step(self, points, v_res, omega_res, dt):
        p = self.params
        pts = ttc.PreparedPoints(points)
        kw = dict(half_width=self.half_width, omega_th=p.Omega_th, length=self.length)
        ttc_res = ttc.time_to_collision(pts, v_res, omega_res, **kw)
        band = 1.0 + p.hysteresis
        in_danger = ttc_res <= (p.T_th * band if self.case != 0 else p.T_th)
        arc_omega = v_res * self._curvature
        arc_ttc = np.full(arc_omega.shape, math.inf)
        chosen, v_avo = -1, math.nan
        target_v = target_omega = 0.0
        if not in_danger:
            self.case = 0
        else:
            arc_ttc = ttc.arcs_time_to_collision(pts, v_res, arc_omega, max_length=self._ranges, **kw)
            safe = arc_ttc >= (p.T_th * band if self.case == 2 else p.T_th)
            change = np.abs(arc_omega - omega_res)
            if safe.any():
                self.case = 1
                chosen = int(np.argmin(np.where(safe, change, np.inf)))
            else:
                self.case = 2
                best = arc_ttc == arc_ttc.max()
                chosen = int(np.argmin(np.where(best, change, np.inf)))
                v_avo = v_res * min(float(arc_ttc[chosen]) / p.T_th, 1.0)
                target_v = p.K_v * (v_avo - v_res)
            target_omega = p.K_omega * float(arc_omega[chosen] - omega_res)
        f_v = self._lpf_v.step(self._saturate(target_v), dt)
        f_omega = self._lpf_omega.step(self._saturate(target_omega), dt)
        return AssistOutput(f_v, f_omega, self.case, ttc_res, arc_omega, arc_ttc, chosen, v_avo)


def test_proposed_assist_choice_identical(course_scans):
    """Cases 1 and 2, ties between arcs (symmetric scenes, omega_res = 0), the hysteresis band,
    and non-finite omega_res (the array form) against the plain Step 4."""
    rng = np.random.default_rng(62)
    phi = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    ring = [np.column_stack([rho * np.cos(phi), rho * np.sin(phi)]) for rho in (0.5, 0.8, 1.2)]
    gap = [np.column_stack([rho * np.cos(phi), rho * np.sin(phi)])[np.abs(phi) > 0.3] for rho in (0.6, 1.0)]
    scenes = course_scans + ring + gap
    inputs = []
    for _ in range(4):
        for pts in scenes:
            v = float(rng.choice([0.3, 0.05, rng.uniform(0.0, 0.45)]))
            w = float(rng.choice([0.0, -0.0, rng.normal(0, 0.5), 1e-3]))
            inputs.append((pts, v, w))
    inputs += [(ring[0], 0.3, math.nan), (ring[1], 0.3, math.inf), (ring[0], 0.3, 0.0)] * 3
    cases = set()
    for kw in (dict(half_width=0.19, length=0.45, f_max=5.0), dict(half_width=0.19, length=0.0, f_max=5.0, hysteresis=0.5),
               dict(half_width=0.3, length=0.2, f_max=2.0, T_th=1.0), dict(half_width=0.19, length=0.45, f_max=5.0, N=31, R_th=1.5)):
        fast, plain = ProposedAssist(**kw), RefProposedAssist(**kw)
        for pts, v, w in inputs:
            a, b = fast.step(pts, v, w, 0.025), plain.step(pts, v, w, 0.025)
            for f in dataclasses.fields(a):
                assert same(getattr(a, f.name), getattr(b, f.name)), f.name
            cases.add(a.case)
    assert cases == {0, 1, 2}


def test_array_check_reuses_only_equal_bytes():
    """The last accepted array's bytes are accepted again without the reductions; anything else
    is checked (NaN, inf, negative ranges after valid ones raise as the generic decoder does)."""
    good = np.linspace(-2.0, 2.0, 100).astype(np.float32)
    rng = np.random.default_rng(63)
    for _ in range(200):
        ranges = rng.uniform(0.1, 10.0, 100).astype(np.float32)
        bad = ranges.copy()
        bad[int(rng.integers(100))] = rng.choice([np.nan, np.inf, -1.0, 0.0])
        for r, ok in ((ranges, True), (bad, False), (ranges, True)):
            msg = messages.Scan(seq=1, t=2, angles=good, ranges=r, mount_x=0.0, mount_y=0.0, mount_yaw=0.0)
            data = msg.to_bytes()
            if ok:
                got = messages.Scan.from_bytes(data)
                assert got == generic_decode(messages.Scan, data) and same(got.ranges, r)
            else:
                with pytest.raises(messages.DecodeError) as e:
                    messages.Scan.from_bytes(data)
                with pytest.raises(messages.DecodeError) as e2:
                    generic_decode(messages.Scan, data)
                assert str(e.value) == str(e2.value)
        worse = good.copy()
        worse[3] = np.nan
        with pytest.raises(messages.DecodeError):
            messages.Scan.from_bytes(messages.Scan(seq=1, t=2, angles=worse, ranges=ranges, mount_x=0.0, mount_y=0.0,
                                                   mount_yaw=0.0).to_bytes())
