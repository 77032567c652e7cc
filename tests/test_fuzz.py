"""Bad input: property-based fuzzing of every subscribed key and every queryable.

Each node runs in-process on the in-memory bus (the same Latest/QueryInbox mailboxes and node
code as over Zenoh) with a manual clock; every generated payload is delivered, the node ticks,
and we check: nothing raised, the rejection was counted, and no bad value reached the plant
(device force command) or the robot's motion.  More than 10 000 payloads in all.
"""

import math

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings, strategies as st

from daemon import config
from daemon.messages import CLOCK_DOMAIN, INCARNATION, AssistForce, CmdVel, DecodeError, Odom, Scan
from daemon.runtime.scheduler import NodeRunner
from daemon.runtime.bus import BusError, InMemoryNetwork
from daemon.runtime.clock import ManualClock
from daemon.runtime.host import node_class

CFG = config.load()
EXAMPLES = 2600  # per key: 4 keys x 2600 + queryables > 10 000 payloads

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
hostile_float = st.one_of(
    finite,
    st.just(math.nan),
    st.just(math.inf),
    st.just(-math.inf),
    st.floats(min_value=-1e300, max_value=1e300),
    st.just(1e308),
)
anything = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**64 - 1),
    hostile_float,
    st.text(max_size=8),
    st.binary(max_size=64),
    st.lists(st.integers(min_value=-(2**63), max_value=2**63 - 1), max_size=4),
)


def f32(values) -> bytes:
    return np.asarray(values, dtype="<f4").tobytes()


def field_maps(msg_type):
    """Maps built around the message's real short keys: valid ones, then mutated."""
    keys = [k for _, k, _ in msg_type._table]
    base = st.fixed_dictionaries({k: anything for k in keys})
    missing = base.flatmap(lambda d: st.sampled_from(keys).map(lambda k: {a: b for a, b in d.items() if a != k}))
    extra = base.map(lambda d: {**d, "zz": 1})
    return st.one_of(base, missing, extra)


def scan_maps():
    n = st.integers(min_value=0, max_value=2000)
    return n.flatmap(
        lambda k: st.fixed_dictionaries(
            {
                "n": st.integers(min_value=-5, max_value=2**40),
                "t": st.integers(min_value=-5, max_value=2**63),
                "i": st.integers(min_value=0, max_value=2**64 - 1),
                "ck": st.sampled_from([CLOCK_DOMAIN, 0, 2**63]),
                "a": st.one_of(st.just(f32(np.linspace(-2, 2, k))), st.binary(max_size=64)),
                "r": st.one_of(
                    st.just(f32(np.full(k, 1.0))),
                    st.just(f32(np.full(k, np.nan))),
                    st.just(f32(np.zeros(k))),
                    st.just(f32(-np.ones(k))),
                    st.just(f32(np.ones(k + 1))),
                    st.binary(max_size=64),
                ),
                "mx": hostile_float,
                "my": hostile_float,
                "mth": hostile_float,
            }
        )
    )


def payloads(msg_type):
    return st.one_of(
        st.binary(max_size=200),  # random bytes
        field_maps(msg_type).map(lambda d: msgpack.packb(d, use_bin_type=True)),
        field_maps(msg_type).map(lambda d: msgpack.packb(d, use_bin_type=True)[: max(1, len(d))]),  # truncated
        st.lists(anything, max_size=5).map(lambda x: msgpack.packb(x, use_bin_type=True)),  # not a map
        *([scan_maps().map(lambda d: msgpack.packb(d, use_bin_type=True))] if msg_type is Scan else []),
    )


class Harness:
    """One node on an in-memory network, a sender bus, and a manual clock."""

    def __init__(self, name):
        self.clock = ManualClock(10**9)
        self.net = InMemoryNetwork(self.clock)
        self.node = node_class(name)(CFG, self.net.bus(), self.clock)
        self.runner = NodeRunner(self.node)
        self.sender = self.net.bus()
        self.period_ns = int(round(self.runner.base_period_s * 1e9))

    def tick(self, n=1):
        for _ in range(n):
            self.clock.advance(self.period_ns)
            self.runner.tick(self.clock.now_ns(), self.runner.base_period_s)


def check_plant_and_motion(h):
    node = h.node
    if node.name == "device" and node.out is not None:
        out = node.out
        for f in (out.f_cmd1, out.f_cmd2):
            assert math.isfinite(f) and abs(f) <= CFG.device.f_max + 1e-9
        assert all(math.isfinite(x) for x in (out.x1, out.x2, out.v_cmd, out.omega_cmd))
    if node.name == "robot":
        s = node.state_xy
        assert all(math.isfinite(x) for x in (s.x, s.y, s.theta, s.v, s.omega))
        r = CFG.robot
        assert r.V_min - 1e-12 <= s.v <= r.V_max + 1e-12 and r.Omega_min - 1e-12 <= s.omega <= r.Omega_max + 1e-12
    if node.name == "assist" and node.out is not None:
        assert math.isfinite(node.out.f_v) and math.isfinite(node.out.f_omega)


# (node, key, message, base ticks until the task that polls the key has run: robot motion is 10 ms)
CASES = [
    ("robot", "device/cmd_vel", CmdVel, 2),
    ("device", "assist/force", AssistForce, 1),
    ("assist", "robot/scan", Scan, 1),
    ("assist", "robot/odom", Odom, 1),
]


@pytest.mark.parametrize("node_name, link, msg_type, ticks", CASES, ids=[c[1] for c in CASES])
def test_fuzz_every_subscribed_key(node_name, link, msg_type, ticks):
    h = Harness(node_name)
    pub = h.sender.publisher(h.node.key(link))
    sub = h.node.links[link]
    h.tick(3)
    counts = {"rejected": 0, "accepted": 0}

    @settings(
        max_examples=EXAMPLES, deadline=None, database=None, derandomize=True, suppress_health_check=list(HealthCheck)
    )
    @given(payloads(msg_type))
    def one(payload):
        try:
            msg_type.from_bytes(payload)
            valid = True
        except DecodeError:
            valid = False
        before = sub.rejected
        pub.put(payload)
        h.tick(ticks)
        if valid:
            counts["accepted"] += 1
        else:
            assert sub.rejected == before + 1  # every rejection counted
            counts["rejected"] += 1
        check_plant_and_motion(h)

    one()
    assert counts["rejected"] > EXAMPLES // 2
    assert h.node.state == "active"


def test_replayed_and_out_of_order_messages_are_not_acted_on():
    h = Harness("robot")
    pub = h.sender.publisher(h.node.key("device/cmd_vel"))
    sub = h.node.links["device/cmd_vel"]
    t = h.clock.now_ns()
    pub.put(CmdVel(seq=10, t=t, v=0.3, omega=0.0).to_bytes())
    h.tick(2)
    pub.put(CmdVel(seq=9, t=t - 1000, v=-5.0, omega=9.0).to_bytes())  # older: a replay
    h.tick(2)
    assert sub.out_of_order == 1 and h.node.cmd == (0.3, 0.0)
    pub.put(CmdVel(seq=10, t=t, v=0.0, omega=1.0).to_bytes())  # same seq again
    h.tick(2)
    assert sub.out_of_order == 2 and h.node.cmd == (0.3, 0.0)
    # the sender restarted (a new incarnation) with a lower seq and a lower clock: accepted at once
    pub.put(CmdVel(seq=1, t=t - 10**9, v=0.1, omega=0.0, incarnation=INCARNATION ^ 1).to_bytes())
    h.tick(2)
    assert h.node.cmd == (0.1, 0.0) and sub.out_of_order == 2


def test_a_forged_incarnation_with_maximal_stamps_does_not_lock_the_sender_out():
    h = Harness("robot")
    pub = h.sender.publisher(h.node.key("device/cmd_vel"))
    sub = h.node.links["device/cmd_vel"]
    top = 2**63 - 1
    for k in range(20):  # a burst from a forged incarnation
        pub.put(CmdVel(seq=top, t=top, v=0.0, omega=0.0, incarnation=12345).to_bytes())
    h.tick(2)
    for k in range(1, 4):  # the real sender goes on: every message accepted
        pub.put(CmdVel(seq=k, t=h.clock.now_ns(), v=0.1 * k, omega=0.0).to_bytes())
        h.tick(2)
        assert h.node.cmd == pytest.approx((0.1 * k, 0.0))
    assert sub.out_of_order == 19 and sub.status(h.clock.now_ns())["incarnations"] == 2


@pytest.mark.parametrize("stage", ["precheck", "from_bytes"])
def test_an_exception_while_admitting_one_payload_is_counted_not_raised(monkeypatch, stage):
    h = Harness("robot")
    pub = h.sender.publisher(h.node.key("device/cmd_vel"))
    sub = h.node.links["device/cmd_vel"]

    def broken(data):
        raise RuntimeError("codec bug")

    monkeypatch.setattr(CmdVel, stage, staticmethod(broken))
    pub.put(CmdVel(seq=1, t=h.clock.now_ns(), v=0.1, omega=0.0).to_bytes())  # passes the real precheck
    h.tick(2)
    st_ = sub.status(h.clock.now_ns())
    assert st_["errors"] == 1 and st_["rejected"] == 1 and "codec bug" in st_["last_error"]
    assert h.node.state == "active"


@pytest.mark.parametrize("node_name", ["device", "robot", "assist"])
def test_fuzz_every_queryable(node_name):
    h = Harness(node_name)
    h.tick(3)
    ns, name = h.node.ns, h.node.name
    segments = st.sampled_from(
        [
            "assist",
            "proposed",
            "conventional",
            "timeouts",
            "operator",
            "latency",
            "robot",
            "T_th",
            "method",
            "delay_ms",
            "scan",
            "**",
            "",
            "x" * 50,
            "..",
            "é",
        ]
    )
    keys = st.one_of(
        st.just(f"{ns}/{name}/status"),
        st.lists(segments, min_size=0, max_size=5).map(lambda p: f"{ns}/{name}/config/" + "/".join(p)),
        st.lists(segments, min_size=0, max_size=4).map(lambda p: f"{ns}/*/config/" + "/".join(p)),
    )
    bodies = st.one_of(
        st.none(),
        st.binary(max_size=40),
        st.sampled_from(
            [b"5.0", b"-1", b"nan", b"inf", b"1e400", b"proposed", b"magic", b"true", b"[1,2]", b'"x"', b"\xff\xfe"]
        ),
    )
    before = CFG.to_dict()

    @settings(
        max_examples=1200, deadline=None, database=None, derandomize=True, suppress_health_check=list(HealthCheck)
    )
    @given(keys, bodies)
    def one(key, body):
        try:
            h.net.post_query(key, body, h.clock.now_ns())
        except BusError:  # not a key expression: Zenoh never delivers it either
            assume(False)
        h.node.service(h.clock.now_ns(), 0.05)
        h.tick()
        check_plant_and_motion(h)
        # whatever was accepted is a valid configuration
        for section in h.node.runtime_sections:
            from daemon.params import check

            check(getattr(h.node.config, section), section)

    one()
    assert h.node.state == "active"
    assert CFG.to_dict() == before  # the loaded configuration object itself is never mutated


@pytest.mark.parametrize("bad", [np.nan, 0.0, -1.0, np.inf])
def test_a_scan_with_invalid_ranges_is_dropped_whole_not_a_phantom_obstacle(bad):
    """Documented: the scan contract carries returned beams only; a scan with NaN, inf, zero or
    negative ranges is rejected whole (counted), and the assist keeps the last good scan until it
    goes stale — a 0 m reading never becomes an obstacle at the robot."""
    h = Harness("assist")
    pub = h.sender.publisher(h.node.key("robot/scan"))
    odom = h.sender.publisher(h.node.key("robot/odom"))
    n = CFG.lrf.beams
    angles = np.linspace(-2.35, 2.35, n)
    odom.put(Odom(seq=1, t=h.clock.now_ns(), x=0.0, y=0.0, theta=0.0, v=0.4, omega=0.0, collided=False).to_bytes())
    ranges = np.full(n, 20.0)
    ranges[n // 2] = bad  # one bad beam straight ahead
    raw = msgpack.packb(
        {
            "n": 1,
            "t": h.clock.now_ns(),
            "i": INCARNATION,
            "ck": CLOCK_DOMAIN,
            "a": f32(angles),
            "r": f32(ranges),
            "mx": 0.0,
            "my": 0.0,
            "mth": 0.0,
        },
        use_bin_type=True,
    )
    pub.put(raw)
    h.tick()
    assert h.node.links["robot/scan"].rejected == 1 and h.node.out is None
    assert "Scan.ranges" in h.node.links["robot/scan"].last_error
    good = Scan(
        seq=2, t=h.clock.now_ns(), angles=angles, ranges=np.full(n, 20.0), mount_x=0.0, mount_y=0.0, mount_yaw=0.0
    )
    pub.put(good.to_bytes())
    h.tick()
    assert h.node.out.case == 0 and h.node.out.f_v == 0.0


def test_more_beams_than_configured_are_accepted_and_used():
    h = Harness("assist")
    pub = h.sender.publisher(h.node.key("robot/scan"))
    n = 4 * CFG.lrf.beams  # a finer LRF than configured: the assist does not assume the beam count
    angles = np.linspace(-2.35, 2.35, n)
    ranges = np.where(np.abs(angles) < 0.3, 1.0, 20.0)  # something 1 m ahead
    h.sender.publisher(h.node.key("robot/odom")).put(
        Odom(seq=1, t=h.clock.now_ns(), x=0.0, y=0.0, theta=0.0, v=0.4, omega=0.0, collided=False).to_bytes()
    )
    h.tick()
    pub.put(
        Scan(
            seq=1, t=h.clock.now_ns(), angles=angles, ranges=ranges, mount_x=0.15, mount_y=0.0, mount_yaw=0.0
        ).to_bytes()
    )
    h.tick()
    assert h.node.links["robot/scan"].rejected == 0
    # the nearest point in the |y| < D band of the 1 m arc, from the front edge, at 0.4 m/s
    from daemon.assist.ttc import time_to_collision

    a32, r32 = angles.astype("<f4").astype(float), ranges.astype("<f4").astype(float)
    pts = [(0.15 + r * math.cos(a), r * math.sin(a)) for a, r in zip(a32, r32)]
    assert h.node.out.ttc == pytest.approx(
        time_to_collision(pts, 0.4, 0.0, half_width=CFG.robot.D, omega_th=0.01, length=CFG.robot.length), rel=1e-6
    )
    assert h.node.out.ttc < (1.15 - CFG.robot.length / 2) / 0.4  # the arc's sides are nearer than its middle


def test_scan_to_force_is_measured_only_when_the_scan_stamp_is_on_the_device_clock():
    """The device's end-to-end latency compares the robot's scan stamp with its own clock: only
    when the force says the scan was stamped on that clock (``scan_clock``)."""
    h = Harness("device")
    pub = h.sender.publisher(h.node.key("assist/force"))
    for k, clock in enumerate((CLOCK_DOMAIN ^ 1, CLOCK_DOMAIN)):
        now = h.clock.now_ns()
        pub.put(
            AssistForce(
                seq=k + 1,
                t=now,
                f_v=0.0,
                f_omega=0.1,
                case=1,
                ttc=3.0,
                state="ok",
                method="proposed",
                scan_t=now - 10**9,
                scan_clock=clock,
            ).to_bytes()
        )
        h.tick(2)
        assert h.node.scan_to_force.count == k  # the foreign-clock scan is not counted, ours is
