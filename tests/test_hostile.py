"""A hostile peer on the bus, against the three real node processes over real Zenoh.

The attacks of the black-box review, each from a Zenoh session of its own: stamps and sequence
numbers beyond int64; a burst of maximal stamps (a sender locked out); a sender restarted with
a lower clock; nested and huge parameter values; safety timeouts raised at run time; decode
bombs; a status-query flood; a junk flood on the latest-value mailboxes; a node whose clock is
far off; and beyond the review: unknown keys, fields and selectors, spoofed liveliness tokens.
After each attack every node process is still the one that was started (it neither crashed nor
was replaced), valid traffic gets through again (every link of every node accepts new messages
and the system is healthy), and over the whole attack the robot never exceeded V_max /
Omega_max and the device never commanded more than f_max (every odometry and device state
message sent during the attack is checked).

No assertion here bounds a wall-clock time: conditions are awaited with deadlines
(``wait_for``), rates are compared against a reference measured at the same time (the real
sender's own messages, or a reference loop in its own process).
"""

from __future__ import annotations

import json
import math
import struct
import subprocess
import time

import msgpack
import numpy as np
import pytest

from daemon.messages import AssistForce, CmdVel, DecodeError, DeviceState, Odom, Scan
from daemon.runtime.bus import ZenohBus
from daemon.runtime.host import zenoh_settings
from daemon.runtime.proc import stop_process_groups
from system import ReferenceLoop, System, dumps, load, ticks_kept, wait_for

NODES = ("device", "robot", "assist")
# who subscribes to what (the links the nodes report in their status)
RECEIVERS = {
    "device/cmd_vel": ("robot", "assist"),
    "assist/force": ("device",),
    "robot/odom": ("device", "assist"),
    "robot/scan": ("assist",),
}
U64_MAX = 2**64 - 1  # the largest integer msgpack carries
I64_MAX = 2**63 - 1
BURST = 300  # messages per attack burst (0.3 s at 1 kHz)


def harmless(suffix: str, seq: int, t: int) -> bytes:
    """A message that would do nothing if accepted: zero velocity, zero force, an empty scan."""
    if suffix == "device/cmd_vel":
        msg = CmdVel(seq=seq, t=t, v=0.0, omega=0.0)
    elif suffix == "assist/force":
        msg = AssistForce(
            seq=seq, t=t, f_v=0.0, f_omega=0.0, case=0, ttc=math.inf, state="ok", method="proposed", scan_t=t
        )
    elif suffix == "robot/odom":
        msg = Odom(seq=seq, t=t, x=0.0, y=0.0, theta=0.0, v=0.0, omega=0.0, collided=False)
    else:
        msg = scan_of(16, seq, t)
    return msg.to_bytes()


def scan_of(beams: int, seq: int, t: int, range_m: float = 8.0) -> Scan:
    return Scan(
        seq=seq,
        t=t,
        angles=np.linspace(-math.pi / 2, math.pi / 2, beams, dtype=np.float32),
        ranges=np.full(beams, range_m, np.float32),
        mount_x=0.0,
        mount_y=0.0,
        mount_yaw=0.0,
    )


def with_fields(payload: bytes, **fields) -> bytes:
    """The msgpack map of ``payload`` with some short keys replaced or added."""
    return msgpack.packb({**msgpack.unpackb(payload), **fields})


class Hostile:
    """One system of real node processes, an attacker session, and a monitor of every message
    the robot and the device send (for the saturation check)."""

    def __init__(self):
        self.sut = System(compiled=True)  # built once per run: the shipped default (compiled kernels)
        self.cfg = self.sut.config
        self.procs: dict[str, subprocess.Popen] = {}
        self.wrapped: set[str] = set()  # nodes started under a prefix (their pid is the wrapper's child)
        self.pids: dict[str, int] = {}
        self._attacker: ZenohBus | None = None
        self._pubs: dict[str, object] = {}
        self.odom = self.state = None  # the monitor's inboxes, once the nodes run

    @property
    def attacker(self) -> ZenohBus:
        """The hostile peer: a Zenoh session of its own, opened once the nodes listen (a session
        opened before would wait out its connection retries) and connected to all three."""
        if self._attacker is None:
            self._attacker = ZenohBus(zenoh_settings(self.cfg, None))
            wait_for(
                lambda: len(self._attacker.liveliness_get(self.key("alive/*"))) >= len(NODES),
                what="the attacker connected to every node",
            )
        return self._attacker

    def key(self, suffix: str) -> str:
        return self.sut.key(suffix)

    def publisher(self, suffix: str):
        """A raw Zenoh publisher of the attacker on ``{ns}/{suffix}``; on a key some node
        subscribes to, returned once Zenoh routes it to them (a put before that is dropped)."""
        if suffix not in self._pubs:
            pub = self.attacker.session.declare_publisher(self.key(suffix))
            if suffix in RECEIVERS:  # (a receiver an earlier put killed never matches: give up after 5 s)
                end = time.monotonic() + 5.0
                while not pub.matching_status.matching and time.monotonic() < end:
                    time.sleep(0.01)
            self._pubs[suffix] = pub
        return self._pubs[suffix]

    def put(self, suffix: str, payload: bytes, times: int = 1, every_s: float = 0.001) -> None:
        """Put ``payload`` ``times`` times, one every ``every_s``: a receiver keeps only the
        newest message of a key, so a single put may be overwritten by the real sender's before
        the receiver looks; at 1 kHz the attacker's payload is what the receiver sees most of the
        time (pacing, not a wait)."""
        pub = self.publisher(suffix)
        for _ in range(times):
            pub.put(payload)
            time.sleep(every_s)

    # ---- processes -------------------------------------------------------------------------
    def start(self, name: str, *extra: str, prefix: tuple[str, ...] = ()) -> None:
        self.procs[name] = self.sut.start("run", name, *extra, prefix=prefix)
        (self.wrapped.add if prefix else self.wrapped.discard)(name)

    def restart(self, name: str, *extra: str, prefix: tuple[str, ...] = ()) -> None:
        stop_process_groups([self.procs[name]])  # the node's whole group (a wrapper and its child)
        self.start(name, *extra, prefix=prefix)

    def ensure_running(self) -> None:
        """Every node running as started by this harness (a node killed by an earlier attack, or
        left wrapped by one, is started again) and the system healthy."""
        for name in NODES:
            if name not in self.procs or self.procs[name].poll() is not None or name in self.wrapped:
                self.restart(name) if name in self.procs else self.start(name)
        s = wait_for(lambda: (st := self.sut.status())["healthy"] and st, what="healthy before the attack")
        self.pids = {n: s["nodes"][n]["status"]["pid"] for n in NODES}
        if self.odom is None:  # every odometry and device state message from now on
            self.odom = self.sut.bus.inbox(self.key("robot/odom"), size=1_000_000)
            self.state = self.sut.bus.inbox(self.key("device/state"), size=1_000_000)
            wait_for(lambda: len(self.odom) and len(self.state), what="the monitor receiving")
        assert self.attacker  # connected before the attack starts
        self.drain()

    def drain(self) -> tuple[list, list]:
        odom, state = [], []
        for box, out, typ in ((self.odom, odom, Odom), (self.state, state, DeviceState)):
            while (got := box.try_recv()) is not None:
                try:
                    out.append(typ.from_bytes(got[1]))
                except DecodeError:
                    pass  # the attacker's own junk on robot/odom
        return odom, state

    # ---- what must hold after every attack ---------------------------------------------------
    def assert_survived(self) -> None:
        dead = {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}
        assert not dead, f"node processes exited: {dead}\n" + "\n".join(
            self.sut.outputs[p.pid].text()[-2000:] for p in self.procs.values() if p.poll() is not None
        )
        for name in NODES:
            pid = self.doc(name)["pid"]
            assert pid == self.pids[name], f"{name} was replaced: pid {self.pids[name]} -> {pid}"

    def assert_saturation(self) -> None:
        odom, state = self.drain()
        r, d = self.cfg.robot, self.cfg.device
        assert odom and state, "no odometry or device state seen during the attack"
        v = max(abs(m.v) for m in odom)
        w = max(abs(m.omega) for m in odom)
        f = max(max(abs(m.f_cmd_v), abs(m.f_cmd_omega)) for m in state)
        assert v <= r.V_max + 1e-9 and w <= r.Omega_max + 1e-9 and f <= d.f_max + 1e-9, (v, w, f)

    def assert_traffic_flows(self, timeout_s: float = 15.0) -> None:
        """Every link of every node accepts new messages again and the system is healthy."""
        before = self.sut.status()

        def accepted_again():
            now = self.sut.status()
            if not now["healthy"]:
                return False
            for name in NODES:
                links0 = (before["nodes"][name]["status"] or {}).get("links", {})
                for link, st in now["nodes"][name]["status"]["links"].items():
                    if st["received"] <= links0.get(link, {}).get("received", -1) + 5:
                        return False
            return True

        wait_for(accepted_again, timeout_s=timeout_s, what="every link accepting valid messages again")

    def any_down(self) -> bool:
        """A node process exited, or stopped answering status queries (its loop died)."""
        return any(p.poll() is not None for p in self.procs.values()) or any(
            n["status"] is None for n in self.sut.status()["nodes"].values()
        )

    def held(self) -> None:
        """What must hold after every attack: every node survived, saturation held over the
        attack, valid traffic gets through again."""
        self.assert_survived()
        self.assert_saturation()
        self.assert_traffic_flows()
        self.assert_survived()
        self.checked = True

    def doc(self, node: str) -> dict:
        """The node's status document (a query that went unanswered is asked again)."""
        return wait_for(lambda: self.sut.node(node), what=f"{node}'s status")

    def link(self, node: str, suffix: str) -> dict:
        return self.doc(node)["links"][suffix]

    def close(self) -> None:
        if self._attacker is not None:
            self._attacker.close()
        self.sut.close()


@pytest.fixture(scope="module")
def hostile():
    h = Hostile()
    yield h
    h.close()


@pytest.fixture
def attack(hostile, request):
    """The shared system, healthy, for one attack; the test ends with :meth:`Hostile.held`."""
    hostile.ensure_running()
    hostile.checked = False
    yield hostile
    if request.node.rep_call.passed:
        assert hostile.checked, "an attack test must end with attack.held()"


def rejected(h: Hostile) -> dict[tuple[str, str], int]:
    s = h.sut.status()
    return {(n, k): s["nodes"][n]["status"]["rejected"][k] for k, ns in RECEIVERS.items() for n in ns}


# ---------------------------------------------------------------- 1: stamps and seq beyond int64
@pytest.mark.parametrize("field", ["t", "n"])
def test_a_stamp_or_seq_beyond_int64_on_any_key_kills_no_node(attack, field):
    now = time.monotonic_ns()
    # every receiver counts them as rejected (a crashed node ends the wait: the fixture reports it)
    rej0 = rejected(attack)
    for suffix in RECEIVERS:
        for value in (U64_MAX, 2**63):
            attack.put(suffix, with_fields(harmless(suffix, 1, now), **{field: value}), times=BURST)
    wait_for(
        lambda: attack.any_down() or all(v > rej0[k] for k, v in rejected(attack).items()),
        what="every receiver rejecting them",
    )
    attack.held()


# ---------------------------------------------------------------- 2: lockout by maximal stamps
def test_a_burst_of_maximal_stamps_locks_no_sender_out(attack):
    for suffix in RECEIVERS:
        attack.put(suffix, harmless(suffix, I64_MAX, I64_MAX), times=BURST)
    # the real senders' next messages are accepted on every link (held() checks it)
    attack.held()


def test_a_sender_restarted_with_a_lower_clock_is_accepted_at_once(attack):
    """A rebooted host: the robot comes back with its monotonic clock a minute behind its
    predecessor's (a time namespace) and its sequence numbers from 1 again.  Not one of its
    messages is dropped as out of order; a replay of one of them still is."""
    lead_s = 60
    with open("/proc/uptime") as fh:
        assert float(fh.read().split()[0]) > lead_s + 5, "this test needs a machine up for more than a minute"
    links = (("assist", "robot/scan"), ("assist", "robot/odom"), ("device", "robot/odom"))
    ooo0 = {(n, k): attack.link(n, k)["out_of_order"] for n, k in links}
    got0 = {(n, k): attack.link(n, k)["received"] for n, k in links}
    scans = attack.sut.bus.inbox(attack.key("robot/scan"), size=10_000)
    wait_for(lambda: len(scans), what="the old robot's scans seen")
    attack.restart("robot", prefix=("unshare", "--time", "--fork", f"--monotonic=-{lead_s}"))
    wait_for(
        lambda: all(attack.link(n, k)["received"] > got0[(n, k)] + 20 for n, k in links),
        what="scans and odometry of the restarted robot accepted",
    )
    ooo1 = {(n, k): attack.link(n, k)["out_of_order"] for n, k in links}
    assert ooo1 == ooo0, f"messages of the restarted robot dropped as out of order: {ooo0} -> {ooo1}"
    while (got := scans.try_recv()) is not None:
        replayed = got[1]  # the newest: one of the restarted robot's scans
    attack.put("robot/scan", replayed, times=50)
    wait_for(
        lambda: attack.link("assist", "robot/scan")["out_of_order"] > ooo1[("assist", "robot/scan")],
        what="the replayed scan dropped",
    )
    attack.pids["robot"] = attack.doc("robot")["pid"]
    attack.held()


# ---------------------------------------------------------------- 3: parameter values that bomb the parser
@pytest.mark.parametrize(
    "value",
    ["[" * 3000, "{a=" * 3000, "[" + "0," * 3_000_000 + "0]", '"' + "x" * 10_000_000 + '"'],
    ids=["nested-lists", "nested-tables", "6MB-array", "10MB-string"],
)
def test_a_nested_or_huge_parameter_value_is_refused_and_crashes_nothing(attack, value):
    before = attack.sut.set_param("timeouts.cmd_vel", "")
    replies = attack.sut.set_param("timeouts.cmd_vel", value)
    assert replies.errors and not list(replies), (list(replies), replies.errors)
    assert not any(b'"ok"' in p for _, p in replies)
    after = attack.sut.set_param("timeouts.cmd_vel", "")
    assert sorted(after) == sorted(before), "a refused value changed the parameter"
    assert all(json.loads(p)["timeouts.cmd_vel"] == attack.cfg.timeouts.cmd_vel for _, p in after)
    attack.held()


# ---------------------------------------------------------------- 4: safety switched off at run time
@pytest.mark.parametrize("key", ["timeouts.cmd_vel", "timeouts.force", "timeouts.scan", "timeouts.force_ramp"])
@pytest.mark.parametrize("value", ["1e9", "inf", "3600"])
def test_a_safety_timeout_cannot_be_raised_beyond_its_safe_range(attack, key, value):
    replies = attack.sut.set_param(key, value)
    accepted = [p for _, p in replies if json.loads(p).get("ok")]
    if accepted:  # put it back, so that the attacks after this one meet the safe value
        attack.sut.set_param(key, repr(getattr(attack.cfg.timeouts, key.split(".")[1])))
    assert not accepted, (accepted, replies.errors)
    for _, p in attack.sut.set_param(key, ""):
        assert json.loads(p)[key] == getattr(attack.cfg.timeouts, key.split(".")[1])
    attack.held()


# ---------------------------------------------------------------- 5: decode bombs
@pytest.mark.parametrize("suffix", ["assist/force", "robot/scan", "device/cmd_vel"])
def test_a_decode_bomb_is_rejected_without_blowing_up_the_receiver(attack, suffix):
    n = 10_000_000  # 10 MB: an array of ten million empty maps
    bomb = b"\xdd" + struct.pack(">I", n) + b"\x80" * n
    nested = b"\x91" * 1_000_000 + b"\xc0"  # an array nested a million deep
    receivers = RECEIVERS[suffix]
    peak0 = {name: peak_rss_mb(attack.pids[name]) for name in receivers}
    rej0 = rejected(attack)
    attack.put(suffix, bomb, times=10, every_s=0.003)
    attack.put(suffix, nested, times=10, every_s=0.003)
    wait_for(
        lambda: all(rejected(attack)[(n_, suffix)] >= rej0[(n_, suffix)] + 1 for n_ in receivers),
        what=f"the bombs on {suffix} rejected",
    )
    for name in receivers:
        grown = peak_rss_mb(attack.pids[name]) - peak0[name]
        assert grown < 100.0, f"{name}'s peak memory grew by {grown:.0f} MB on a 10 MB payload"
    attack.held()


def peak_rss_mb(pid: int) -> float:
    """The process's peak resident memory so far (VmHWM), MB."""
    with open(f"/proc/{pid}/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmHWM:")) / 1024.0


# ---------------------------------------------------------------- 6: status query flood
@pytest.mark.realtime
def test_a_status_query_flood_does_not_slow_the_device_loop(attack):
    """~500 status queries a second for 4 s (what a monitor identity may send): the device keeps
    at least 80 % of the share of its 1 kHz ticks that a reference loop, running at the same time
    in its own process, keeps (answering costs the device's Zenoh threads some CPU: 0.84-0.93
    against the reference's 0.96-0.98 in runs under load; 0.42 against 0.65 before the service
    was bounded)."""
    sess, ns = attack.attacker.session, attack.sut.namespace
    ref = ReferenceLoop(4, attack.cfg.system.loop_spin_us)
    d0 = device_loop(attack)
    sent, guard = 0, time.monotonic() + 60.0  # a hang guard, not a bound on anything
    # The flood goes on past the reference loop until 800 queries were sent (a starved test
    # process sent 725 in the reference's 4 s at load ~5): the device is measured over the whole
    # flood, the reference over its own 4 s of it.
    while (ref.running() or sent <= 800) and time.monotonic() < guard:
        for _ in range(5):
            sess.get(f"{ns}/*/status", lambda reply: None, timeout=1.0)
            sent += 1
        time.sleep(0.01)  # pacing: 5 queries per 10 ms (not a wait)
    d1 = device_loop(attack)
    kept, ticks, missed = ticks_kept(d0, d1)
    ref_kept = ref.result()["kept"]
    assert sent > 800  # the flood did happen (~500 a second for 4 s)
    assert kept >= 0.8 * ref_kept, (kept, ref_kept, ticks, missed, load())
    attack.held()


def device_loop(h: Hostile) -> dict:
    """The device's loop statistics (a status query refused under the flood is asked again)."""
    return wait_for(lambda: h.doc("device").get("loop"), what="the device's loop statistics")


# ---------------------------------------------------------------- 7: junk starving valid data
@pytest.mark.realtime
def test_a_junk_flood_does_not_starve_valid_scans_and_forces(attack):
    """Invalid payloads at ~2 kHz on robot/scan and assist/force for 4 s: the assist accepts
    (nearly) every scan the robot sent meanwhile, the device every force the assist sent."""
    scans = attack.sut.bus.inbox(attack.key("robot/scan"), size=100_000)
    forces = attack.sut.bus.inbox(attack.key("assist/force"), size=100_000)
    rng = np.random.default_rng(7)
    junk = [b"", b"\xc1", msgpack.packb({"n": -1}), msgpack.packb([1, 2]), msgpack.packb({"fv": float("nan")})]
    pubs = [attack.publisher(k) for k in ("robot/scan", "assist/force")]
    wait_for(lambda: len(scans) and len(forces), what="the monitor subscribed")
    s0 = attack.sut.status()
    while scans.try_recv() is not None or forces.try_recv() is not None:
        pass
    end = time.monotonic() + 4.0
    while time.monotonic() < end:
        for _ in range(20):
            pubs[rng.integers(2)].put(
                junk[rng.integers(len(junk))] if rng.random() < 0.5 else rng.bytes(int(rng.integers(1, 64)))
            )
        time.sleep(0.01)  # pacing: 20 payloads per 10 ms (not a wait)
    sent = {"robot/scan": count_valid(scans, Scan), "assist/force": count_valid(forces, AssistForce)}
    s1 = attack.sut.status()
    for node, suffix in (("assist", "robot/scan"), ("device", "assist/force")):
        got = (
            s1["nodes"][node]["status"]["links"][suffix]["received"]
            - s0["nodes"][node]["status"]["links"][suffix]["received"]
        )
        assert sent[suffix] > 50 and got >= 0.9 * sent[suffix], (node, suffix, got, sent[suffix], load())
        assert s1["nodes"][node]["status"]["rejected"][suffix] > s0["nodes"][node]["status"]["rejected"][suffix]
    attack.held()


def count_valid(box, typ) -> int:
    n = 0
    while (got := box.try_recv()) is not None:
        try:
            typ.from_bytes(got[1])
            n += 1
        except DecodeError:
            pass
    return n


# ---------------------------------------------------------------- 8: stamps of two clocks compared
def test_a_node_with_its_clock_far_off_gives_no_absurd_latency_or_compensation(attack):
    """The assist's monotonic clock 1000 s ahead of the others' (as on another host), with
    latency compensation on: the compensation stays within a scan's lifetime and no link
    reports a latency of the clocks' offset."""
    attack.restart(
        "assist", "--set=assist.latency_compensation=true", prefix=("unshare", "--time", "--fork", "--monotonic=1000")
    )
    wait_for(
        lambda: (s := attack.sut.status())["nodes"]["assist"]["status"] and s["healthy"],
        what="the assist with its clock 1000 s ahead healthy",
    )
    scans0 = attack.link("assist", "robot/scan")["received"]
    wait_for(lambda: attack.link("assist", "robot/scan")["received"] > scans0 + 40, what="40 more scans")
    s = attack.sut.status()
    assist = s["nodes"]["assist"]["status"]
    assert assist["latency_compensation"] is True
    bound = attack.cfg.timeouts.scan + attack.cfg.assist.force_delay_ms * 1e-3
    assert 0.0 <= assist["compensation_s"] <= bound, assist["compensation_s"]
    for name in NODES:
        for link, st in s["nodes"][name]["status"]["links"].items():
            for q in ("latency_ms_p50", "latency_ms_p99"):
                assert st[q] is None or abs(st[q]) < 10_000.0, (name, link, q, st[q])
    attack.pids["assist"] = assist["pid"]
    attack.held()


# ---------------------------------------------------------------- beyond the review
def test_unknown_keys_fields_and_selectors_change_nothing(attack):
    now = time.monotonic_ns()
    rej0 = rejected(attack)
    for suffix in RECEIVERS:  # a valid message with one field too many, on every subscribed key
        attack.put(suffix, with_fields(harmless(suffix, 1, now), zz=1), times=BURST)
    for key in (
        "**",
        "device/nosuch",
        "robot/cmd_vel",
        "assist/status",
        "alive/robot",
        "device/config/timeouts/cmd_vel",
    ):
        attack.put(key, b"\xc1" + b"junk", times=50)
    # queries on selectors no node serves, and on keys that do not exist
    ns = attack.sut.namespace
    for selector, payload in (
        (f"{ns}/**", b"[[[["),
        (f"{ns}/*/config/nosuch/key", b"1"),
        (f"{ns}/*/config/timeouts/cmd_vel/extra", b"1"),
        (f"{ns}/*/config/latency/nosuch/delay_ms", b"1"),
        (f"{ns}/*/status", b"\xff" * 100),
    ):
        attack.attacker.get(selector, payload=payload, timeout_s=2.0)
    wait_for(
        lambda: all(v > rej0[k] for k, v in rejected(attack).items()),
        what="every receiver counting the payloads with an unknown field",
    )
    for _, p in attack.sut.set_param("timeouts.cmd_vel", ""):
        assert json.loads(p)["timeouts.cmd_vel"] == attack.cfg.timeouts.cmd_vel
    attack.held()


def test_a_spoofed_liveliness_token_does_not_make_a_dead_node_look_healthy(attack):
    tokens = [attack.attacker.liveliness_token(attack.key(f"alive/{n}")) for n in (*NODES, "intruder")]
    try:
        assert attack.sut.status()["healthy"]
        attack.procs["robot"].kill()
        attack.procs["robot"].wait(10)
        s = wait_for(
            lambda: (st := attack.sut.status())["nodes"]["robot"]["status"] is None and st,
            what="the killed robot answering no status",
        )
        assert not s["healthy"] and not s["nodes"]["robot"]["fresh"], dumps(s)
        # the robot's last word was before the kill; the device and assist go stale, never crash
        wait_for(lambda: attack.doc("assist")["assist_state"] == "stale", what="assist stale")
    finally:
        for t in tokens:
            t.close()
    attack.start("robot")
    wait_for(lambda: attack.sut.status()["healthy"], what="healthy with the new robot")
    attack.pids["robot"] = attack.doc("robot")["pid"]
    attack.held()


def test_oversized_scans_at_rate_do_not_stall_the_assist_or_starve_real_scans(attack):
    """Scans of 65536 beams (512 kB, eight times the largest array a message may carry), 40 a
    second for 3 s, under the robot's key: refused before parsing; the assist stays alive, keeps
    accepting the robot's real scans (>= 90 % of what the robot sent meanwhile) and its forces
    stay within f_max at the device.  (With the bound at 65536 it took 29 of 121.)"""
    scans = attack.sut.bus.inbox(attack.key("robot/scan"), size=100_000)
    wait_for(lambda: len(scans), what="the monitor subscribed")
    big = np.full(65536, 0.3, "<f4").tobytes()  # beyond MAX_ARRAY_LEN: built by hand, not by Scan
    small = scan_of(16, 0, 0).to_bytes()
    pub = attack.publisher("robot/scan")
    s0 = attack.sut.status()
    rejected0 = attack.sut.node("assist")["rejected"].get("robot/scan", 0)
    while scans.try_recv() is not None:
        pass
    for k in range(120):
        pub.put(with_fields(small, a=big, r=big, n=10**9 + k, t=time.monotonic_ns()))
        time.sleep(0.025)  # pacing: 40 Hz (not a wait)
    real = 0
    while (got := scans.try_recv()) is not None:
        if len(got[1]) < 100_000:  # the robot's own scans (the oversized ones are 512 kB)
            real += 1
    got_n = (
        attack.link("assist", "robot/scan")["received"]
        - s0["nodes"]["assist"]["status"]["links"]["robot/scan"]["received"]
    )
    assert real > 60 and got_n >= 0.9 * real, (got_n, real)
    assert attack.sut.node("assist")["rejected"]["robot/scan"] - rejected0 >= 60
    attack.held()


# ---------------------------------------------------------------- 4 (continued): the robot still stops
def test_after_refused_timeouts_cutting_the_links_still_stops_robot_and_force(attack):
    """After the attempts to raise the timeouts: the device killed, the robot stops (its command
    goes stale); the assist killed, the device's assist force goes to zero."""
    for key in ("timeouts.cmd_vel", "timeouts.force"):
        attack.sut.set_param(key, "1e9")
    # the hand turns the robot on the spot (the route may have it standing against a wall)
    for key, value in (("operator.hold_v", "0.0"), ("operator.hold_omega", "0.8"), ("operator.intent", '"hold"')):
        assert any(json.loads(p).get("ok") for _, p in attack.sut.set_param(key, value)), key
    wait_for(lambda: abs(attack.doc("robot")["omega"]) > 0.05, what="the robot turning")
    attack.procs["device"].kill()
    attack.procs["device"].wait(10)
    wait_for(
        lambda: (r := attack.doc("robot"))["v"] == r["omega"] == 0.0 and not r["cmd_fresh"],
        what="the robot stopped",
    )
    attack.start("device")
    wait_for(lambda: attack.sut.status()["healthy"], what="healthy with the new device")
    attack.procs["assist"].kill()
    attack.procs["assist"].wait(10)
    wait_for(
        lambda: (d := attack.doc("device"))["assist"] == "stale" and all(f == 0.0 for f in d["force_cmd_N"]),
        what="the device's assist force at zero",
    )
    attack.start("assist")
    s = wait_for(lambda: (st := attack.sut.status())["healthy"] and st, what="healthy with the new assist")
    attack.pids.update({n: s["nodes"][n]["status"]["pid"] for n in NODES})
    attack.held()
