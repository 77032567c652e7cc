"""ZenohBus on real Zenoh sessions over free loopback TCP ports.

Conditions are awaited by polling with generous deadlines (never fixed sleeps).  Every test
uses its own key namespace, and every session is closed by the fixture.
"""

from __future__ import annotations

import socket
import threading
import time
import uuid

import pytest

import zenoh  # a required dependency: a missing zenoh must fail, not skip

from daemon.config_zenoh import mesh_config, mesh_ports  # noqa: E402
from daemon.runtime.bus import BusError, ZenohBus  # noqa: E402
from system import serve  # noqa: E402

DEADLINE_S = 15.0


def wait_for(cond, timeout=DEADLINE_S, interval=0.005):
    """Poll ``cond()`` until truthy; return its value, or None at the deadline."""
    end = time.monotonic() + timeout
    while True:
        v = cond()
        if v:
            return v
        if time.monotonic() > end:
            return None
        time.sleep(interval)


def free_ports(n):
    socks = []
    try:
        for _ in range(n):
            s = socket.socket()
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


@pytest.fixture
def ns():
    return f"test/{uuid.uuid4().hex[:12]}"


@pytest.fixture
def make_bus():
    buses = []

    def make(cfg, node=None):
        b = ZenohBus(cfg, node=node)
        buses.append(b)
        return b

    yield make
    for b in buses:
        b.close()


@pytest.fixture
def pair(make_bus):
    """Two connected buses: ``a`` listens, ``b`` connects to it."""
    (pa,) = free_ports(1)
    a = make_bus({"listen": [f"tcp/127.0.0.1:{pa}"]})
    b = make_bus({"connect": [f"tcp/127.0.0.1:{pa}"]})
    assert wait_for(lambda: a.peers() and b.peers()), "sessions did not connect"
    return a, b


def pump_until(pub, box, payload=b"ping", timeout=DEADLINE_S):
    """Put repeatedly until ``box`` has received (subscriptions propagate asynchronously)."""

    def attempt():
        pub.put(payload)
        return box.take()

    return wait_for(attempt, timeout=timeout, interval=0.01)


def test_put_reaches_latest_and_inbox(pair, ns):
    a, b = pair
    latest = b.latest(f"{ns}/robot/odom")
    inbox = b.inbox(f"{ns}/robot/config/**")
    pub = a.publisher(f"{ns}/robot/odom")
    t_before = time.monotonic_ns()
    got = pump_until(pub, latest, b"odom")
    assert got is not None and got[0] == b"odom"
    assert t_before <= got[1] <= time.monotonic_ns()  # arrival stamped on the monotonic clock

    cfg = a.publisher(f"{ns}/robot/config/limits/v_max")
    assert wait_for(lambda: (cfg.put(b"probe"), len(inbox))[1])
    for v in (b"0.1", b"0.2", b"0.3"):
        cfg.put(v)
    items = []

    def drained_to_last():
        item = inbox.try_recv()
        while item is not None:
            items.append(item)
            item = inbox.try_recv()
        return items and items[-1][1] == b"0.3"

    assert wait_for(drained_to_last)
    config = [(k, p) for k, p, _ in items if p != b"probe"]  # probes still in flight come first
    assert config == [(f"{ns}/robot/config/limits/v_max", v) for v in (b"0.1", b"0.2", b"0.3")]
    assert all(isinstance(t, int) for _, _, t in items)


def test_latest_keeps_only_the_newest_of_a_burst(pair, ns):
    a, b = pair
    box = b.latest(f"{ns}/assist/force")
    pub = a.publisher(f"{ns}/assist/force")
    assert pump_until(pub, box)
    for i in range(300):
        pub.put(b"%d" % i)
    assert wait_for(lambda: (box.peek() or (b"",))[0] == b"299")
    assert box.take()[0] == b"299"
    assert box.take() is None  # one slot: nothing older queued behind it
    assert box.received >= 2


def test_query_answered_from_a_polling_thread(pair, ns):
    a, b = pair
    status = a.queryable(f"{ns}/robot/status")
    config = a.queryable(f"{ns}/robot/config/**")
    stop = threading.Event()
    threads = []
    seen = []

    def poll(box, answer):
        def record(q):
            seen.append((threading.current_thread().name, q.key, q.payload))
            answer(q)

        threads.append(serve(box, record, stop, name=f"loop-{len(threads)}"))

    poll(status, lambda q: q.reply(b"status-doc"))
    poll(config, lambda q: q.reply(b"ok:" + q.payload) if q.payload else q.reply_err("need a value"))
    try:
        # the queryables are declared; wait until b's session knows about them
        r = wait_for(lambda: b.get(f"{ns}/*/status", timeout_s=2.0))
        assert r == [(f"{ns}/robot/status", b"status-doc")]
        r = b.get(f"{ns}/robot/config/limits/v_max", payload=b"0.4", timeout_s=2.0)
        assert r == [(f"{ns}/robot/config/limits/v_max", b"ok:0.4")] and r.errors == []
        r = b.get(f"{ns}/robot/config/limits/v_max", timeout_s=2.0)
        assert r == [] and r.errors == [b"need a value"]
        # no matching queryable: the query returns empty without waiting out its timeout (30 s;
        # the test waits half of it, a hang guard: how fast a loaded machine answers is not asserted)
        unanswered = []
        query = threading.Thread(target=lambda: unanswered.append(b.get(f"{ns}/nobody/status", timeout_s=30.0)))
        query.start()
        query.join(15.0)
        assert not query.is_alive() and unanswered == [[]], "the query waited for its timeout"
    finally:
        stop.set()
        for th in threads:
            th.join()
    assert {name for name, _, _ in seen} <= {"loop-0", "loop-1"}  # answered from the loops


def test_liveliness_token_visible_then_gone_after_close(make_bus, ns):
    (pa,) = free_ports(1)
    a = make_bus({"listen": [f"tcp/127.0.0.1:{pa}"]})
    node = make_bus({"connect": [f"tcp/127.0.0.1:{pa}"]})
    node.liveliness_token(f"{ns}/alive/robot")
    tok = node.liveliness_token(f"{ns}/alive/extra")
    assert wait_for(
        lambda: a.liveliness_get(f"{ns}/alive/**", timeout_s=1.0) == [f"{ns}/alive/extra", f"{ns}/alive/robot"]
    )
    tok.close()
    assert wait_for(lambda: a.liveliness_get(f"{ns}/alive/**", timeout_s=1.0) == [f"{ns}/alive/robot"])
    node.close()
    assert node.closed
    assert wait_for(lambda: a.liveliness_get(f"{ns}/alive/**", timeout_s=1.0) == [], timeout=12.0) is not None
    with pytest.raises(BusError):
        node.publisher(f"{ns}/x")


def test_mesh_any_start_order_and_restart(make_bus, ns):
    """The single-host scheme: each node listens on its port and connects to the others."""
    ports = dict(zip(("device", "robot", "assist"), free_ports(3)))
    # start order: assist, device (the robot is absent: they retry it in the background)
    assist = make_bus(mesh_config("assist", ports))
    device = make_bus(mesh_config("device", ports))
    force_at_device = device.latest(f"{ns}/assist/force")
    force_pub = assist.publisher(f"{ns}/assist/force")
    assert pump_until(force_pub, force_at_device, b"f1")

    robot = make_bus(mesh_config("robot", ports))
    cmd_at_robot = robot.latest(f"{ns}/device/cmd_vel")
    cmd_pub = device.publisher(f"{ns}/device/cmd_vel")
    scan_at_assist = assist.latest(f"{ns}/robot/scan")
    scan_pub = robot.publisher(f"{ns}/robot/scan")
    assert pump_until(cmd_pub, cmd_at_robot, b"c1")
    assert pump_until(scan_pub, scan_at_assist, b"s1")

    # the robot dies: device <-> assist keeps working (no hub)
    robot.close()
    assert pump_until(force_pub, force_at_device, b"f2")

    # the robot restarts on the same port and is reached again
    robot2 = make_bus(mesh_config("robot", ports))
    cmd2 = robot2.latest(f"{ns}/device/cmd_vel")
    assert pump_until(cmd_pub, cmd2, b"c2")
    scan2 = robot2.publisher(f"{ns}/robot/scan")
    assert pump_until(scan2, scan_at_assist, b"s2")

    # a CLI-like session connecting to every port sees all three nodes' tokens
    for name, bus in (("device", device), ("robot", robot2), ("assist", assist)):
        bus.liveliness_token(f"{ns}/alive/{name}")
    cli = make_bus(mesh_config(None, ports))
    assert wait_for(
        lambda: (
            cli.liveliness_get(f"{ns}/alive/*", timeout_s=1.0)
            == [f"{ns}/alive/{n}" for n in ("assist", "device", "robot")]
        )
    )


def test_endpoints_derived_from_port_base(make_bus, ns):
    """With a node name and no explicit endpoints the bus joins the mesh at port_base."""
    base = _free_consecutive_ports(3)
    robot = make_bus({"port_base": base}, node="robot")
    assert robot.params.listen == [f"tcp/127.0.0.1:{base + 1}"]
    assert robot.params.connect == [f"tcp/127.0.0.1:{base}", f"tcp/127.0.0.1:{base + 2}"]
    cli = make_bus({"port_base": base}, node="cli")
    assert cli.params.listen == [] and len(cli.params.connect) == 3
    robot.liveliness_token(f"{ns}/alive/robot")
    assert wait_for(lambda: cli.liveliness_get(f"{ns}/alive/**", timeout_s=1.0) == [f"{ns}/alive/robot"])
    explicit = make_bus({"port_base": base, "listen": [], "connect": []})
    assert explicit.params.listen == [] and explicit.params.connect == []  # no node: as given
    assert mesh_ports(base)["assist"] == base + 2


def _free_consecutive_ports(n):
    for _ in range(50):
        (p,) = free_ports(1)
        if p + n > 65535:
            continue
        socks = []
        try:
            for q in range(p, p + n):
                s = socket.socket()
                s.bind(("127.0.0.1", q))
                socks.append(s)
            return p
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    pytest.skip("no run of free consecutive ports found")


def test_no_multicast_scouting(pair, ns, make_bus):
    """A stranger session with Zenoh's default config (multicast scouting on) finds nothing."""
    a, b = pair
    ours = {a.zid(), b.zid()}
    stranger1 = zenoh.open(zenoh.Config())
    stranger2 = zenoh.open(zenoh.Config())
    try:
        # positive control: two default sessions do find each other by multicast on this host
        if not wait_for(lambda: str(stranger2.zid()) in {str(z) for z in stranger1.info.peers_zid()}, timeout=5.0):
            pytest.skip("multicast scouting does not work on this host: the negative check would prove nothing")
        got = []
        stranger1.declare_subscriber(f"{ns}/**", lambda s: got.append(s.payload.to_bytes()))
        box = b.latest(f"{ns}/robot/odom")
        pub = a.publisher(f"{ns}/robot/odom")
        assert pump_until(pub, box)  # our two still talk to each other
        seen = lambda: ours & {str(z) for z in stranger1.info.peers_zid()}  # noqa: E731
        assert wait_for(seen, timeout=1.5) is None  # bounded wait for something that must not happen
        for _ in range(20):
            pub.put(b"secret")
        assert pump_until(pub, box)
        assert got == []
        assert not (ours & {str(z) for z in stranger2.info.peers_zid()})
    finally:
        stranger1.close()
        stranger2.close()


def test_bad_config_raises_bus_error(ns):
    with pytest.raises(BusError):
        ZenohBus({"listen": ["nonsense-endpoint"]})
    with pytest.raises(BusError):
        ZenohBus({"mode": "mesh"})


def test_inbox_on_a_concrete_key_names_it_and_counts_what_it_drops(pair, ns):
    a, b = pair
    inbox = b.inbox(f"{ns}/robot/event", size=2)
    pub = a.publisher(f"{ns}/robot/event")
    assert wait_for(lambda: (pub.put(b"probe"), len(inbox))[1])
    while inbox.try_recv() is not None:
        pass
    dropped0 = inbox.dropped
    for v in (b"1", b"2", b"3", b"4", b"5"):
        pub.put(v)
    assert wait_for(lambda: inbox.dropped - dropped0 >= 3 and len(inbox) == 2)
    items = [inbox.try_recv(), inbox.try_recv()]
    assert [(k, p) for k, p, _ in items] == [(f"{ns}/robot/event", b"4"), (f"{ns}/robot/event", b"5")]


# ==================================================================== hostile peer vs. running nodes
# Real node processes (``python -m daemon run <node>``) on real Zenoh; the test's own session is
# the hostile peer.  Each property is asserted on counters and liveness, never on a duration.
import math  # noqa: E402
import os  # noqa: E402

import msgpack  # noqa: E402
import numpy as np  # noqa: E402

from daemon.messages import CLOCK_DOMAIN, CmdVel, Scan  # noqa: E402
from system import System  # noqa: E402
from system import wait_for as wait_until  # noqa: E402  (fails the test at its deadline)

TOP = 2**63 - 1


def _raw(**fields) -> bytes:
    return msgpack.packb(fields, use_bin_type=True)


def _link(sut, node, link):
    return sut.node(node).get("links", {}).get(link, {})


def _rss_kb(pid: int) -> int:
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


@pytest.mark.skipif(
    os.system("unshare -U -T --monotonic=1 true 2>/dev/null") != 0, reason="time namespaces unavailable"
)
def test_a_receiver_clock_1000_s_off_gives_no_cross_clock_latency_or_compensation():
    """Issue: with the assist's clock 1000 s off and compensation on, compensation_s became 1000 s
    and latencies +-10**6 ms.  The assist runs in a time namespace 1000 s ahead: stamps of the
    robot and the device are on another clock, never compared with its own.

    lrf.beams=181 keeps a scan at 1.5 kB: Zenoh 1.10.2 delivers no 10 kB sample (3 kB ones pass)
    to a session whose monotonic clock runs 1000 s ahead of the sender's on the same host; with
    transport/shared_memory/enabled = false every size arrives, so it is Zenoh's shared-memory
    transport (used on one host above a size threshold) that does not survive the clock offset
    (found here; a sender ahead, or behind, is not affected)."""
    # zenoh.local=tcp: under `unshare -U` the node has another uid, hence another private runtime
    # dir, and would not find the others' Unix sockets (daemon/net/local.py)
    sut = System("assist.latency_compensation=true", "assist.force_delay_ms=20", "lrf.beams=181", "zenoh.local=tcp")
    try:
        for name in ("device", "robot"):
            sut.start("run", name)
        sut.start("run", "assist", prefix=("unshare", "-U", "-T", "--monotonic=1000"))
        links = ("robot/scan", "robot/odom", "device/cmd_vel")
        wait_until(
            lambda: all(_link(sut, "assist", link).get("received", 0) > 20 for link in links),
            what="scans, odometry and commands reach the assist",
        )
        lk = _link(sut, "assist", "robot/scan")
        st = sut.node("assist")
        assert st["latency_compensation"] is True
        assert st["compensation_s"] == pytest.approx(0.020)  # force_delay only: the scan age is unknown
        for link in links:
            x = _link(sut, "assist", link)
            assert x["latency_ms_p50"] is None and x["latency_ms_p99"] is None and x["foreign_clock"] > 0, link
        # the device shares the robot's clock: its latency on robot/odom is measured and small
        dev = _link(sut, "device", "robot/odom")
        assert dev["foreign_clock"] == 0 and dev["latency_ms_p50"] is not None and abs(dev["latency_ms_p50"]) < 1e3
        assert lk["errors"] == 0
    finally:
        sut.close()


@pytest.mark.skipif(
    os.system("unshare -U -T --monotonic=-1 true 2>/dev/null") != 0, reason="time namespaces unavailable"
)
def test_a_restarted_sender_with_a_lower_clock_and_seq_is_accepted_at_once():
    """Issue: a device restarted with a lower monotonic clock (a rebooted host) was rejected for as
    long as its predecessor had run.  Its new incarnation is accepted from its first message."""
    sut = System("zenoh.local=tcp")  # `unshare -U`: another uid, another runtime dir (see above)
    try:
        procs = sut.run_nodes(("device", "robot"))
        wait_until(lambda: _link(sut, "robot", "device/cmd_vel").get("received", 0) > 50, what="commands flow")
        procs["device"].terminate()
        procs["device"].wait(timeout=30)
        before = _link(sut, "robot", "device/cmd_vel")
        behind = int(min(600.0, time.monotonic() - 5.0))
        sut.start("run", "device", prefix=("unshare", "-U", "-T", f"--monotonic=-{behind}"))
        lk = wait_until(
            lambda: (
                (x := _link(sut, "robot", "device/cmd_vel")).get("incarnations", 0) >= 2
                and x["received"] > before["received"] + 20
                and x
            ),
            what="the restarted device's commands accepted",
        )
        ooo = before["out_of_order"]
        assert lk["out_of_order"] == ooo  # not one of its messages was taken for a replay
        assert sut.node("robot")["cmd_fresh"] is True
    finally:
        sut.close()


# The tests below share one module system (``running``); the module's last tests, so that it
# does not idle (~0.4 of a core) through tests that start systems of their own.
@pytest.fixture(scope="module")
def running():
    """The three nodes as OS processes, driving (the simulated operator pushes the robot)."""
    sut = System(compiled=True)  # built once per run: the shipped default (compiled kernels)
    try:
        procs = sut.run_nodes()
        wait_until(lambda: _link(sut, "assist", "robot/scan").get("received", 0) > 5, what="scans reach the assist")
        yield sut, procs
    finally:
        sut.close()


def test_stamps_and_seq_beyond_int64_on_every_key_are_refused_and_no_node_dies(running):
    """Issue: one put of t = 2**64-1 raised OverflowError in the latency window and ended the
    loop.  Now the decoder bounds t and seq to [0, 2**63) and names the field."""
    sut, procs = running
    hostile = {
        "device/cmd_vel": dict(v=0.0, w=0.0),
        "assist/force": dict(fv=5.0, fw=5.0, k=1, ttc=0.0, st="ok", m="proposed", sct=0, sck=CLOCK_DOMAIN),
        "robot/odom": dict(x=0.0, y=0.0, th=0.0, v=0.0, w=0.0, c=False),
    }
    pubs = {k: sut.bus.publisher(sut.key(k)) for k in hostile}
    for k, body in hostile.items():
        for stamp in (dict(n=1, t=2**64 - 1), dict(n=2**64 - 1, t=1), dict(n=2**63, t=2**63)):
            pubs[k].put(_raw(**stamp, i=7, ck=CLOCK_DOMAIN, **body))
    receivers = {"device/cmd_vel": ("robot", "assist"), "assist/force": ("device",), "robot/odom": ("device", "assist")}
    for k, nodes in receivers.items():
        for n in nodes:
            got = wait_until(
                lambda: (lk := _link(sut, n, k)).get("rejected", 0) >= 3 and lk, what=f"{n} rejects on {k}"
            )
            assert "must be <= 9223372036854775807" in got["last_error"] and got["errors"] == 0
    assert all(p.poll() is None for p in procs.values()), "a node exited"
    before = _link(sut, "robot", "device/cmd_vel")["received"]
    wait_until(lambda: _link(sut, "robot", "device/cmd_vel")["received"] > before + 20, what="commands still flow")


def test_a_decode_bomb_is_refused_before_parsing_and_memory_stays_flat(running):
    """Issue: 10 MB of nested empty maps on assist/force took the device from 64 MB to 1.2 GB."""
    sut, procs = running
    pid = procs["device"].pid
    rss0 = _rss_kb(pid)
    pub = sut.bus.publisher(sut.key("assist/force"))
    bomb = b"\x81\xa1a" * 3_500_000 + b"\x80"  # ~10 MB, 3.5 M nested maps
    for _ in range(5):
        pub.put(bomb)

    def refused():  # one more bomb a second: a loaded machine may drop a 10 MB sample on the way
        pub.put(bomb)
        return "exceeds the bound" in (lk := _link(sut, "device", "assist/force")).get("last_error", "") and lk

    got = wait_until(refused, interval_s=1.0, what="the device refuses the bomb")
    assert got["errors"] == 0 and procs["device"].poll() is None
    assert _rss_kb(pid) - rss0 < 100_000, "device RSS grew by more than 100 MB"


def test_a_forged_incarnation_with_maximal_seq_and_stamp_does_not_lock_the_real_sender_out(running):
    """Issue: one burst of seq = t = 2**63-1 silenced the real sender until the receiver restarted."""
    sut, procs = running
    pub = sut.bus.publisher(sut.key("device/cmd_vel"))
    for _ in range(50):
        pub.put(CmdVel(seq=TOP, t=TOP, v=0.0, omega=0.0, incarnation=0xBAD).to_bytes())
    lk = wait_until(
        lambda: (x := _link(sut, "robot", "device/cmd_vel")).get("incarnations", 0) >= 2 and x,
        what="the forged incarnation is seen",
    )
    received = lk["received"]
    # the real device keeps being accepted: its commands keep arriving and stay fresh
    wait_until(
        lambda: _link(sut, "robot", "device/cmd_vel")["received"] > received + 20, what="the real sender accepted"
    )
    assert sut.node("robot")["cmd_fresh"] is True


def _junk(msg_type) -> list[bytes]:
    """Invalid payloads of a plausible shape: garbage, a NaN field, an oversized payload."""
    n = 181
    if msg_type is Scan:
        nan = _raw(
            n=1,
            t=1,
            i=9,
            ck=CLOCK_DOMAIN,
            a=np.zeros(n, "<f4").tobytes(),
            r=np.full(n, np.nan, "<f4").tobytes(),
            mx=0.0,
            my=0.0,
            mth=0.0,
        )
    else:
        nan = _raw(n=1, t=1, i=9, ck=CLOCK_DOMAIN, v=math.nan, w=0.0)
    return [b"\xc1" * 40, nan, b"\x00" * (msg_type.max_bytes + 1)]


FLOODED = [("robot/scan", "assist", Scan), ("device/cmd_vel", "robot", CmdVel)]


@pytest.mark.parametrize("link, receiver, msg_type", FLOODED, ids=[f[0] for f in FLOODED])
def test_an_invalid_flood_does_not_starve_valid_data(running, link, receiver, msg_type):
    """Issue: a flood of invalid payloads overwrote the latest-value mailboxes; the assist took 122
    of ~600 real scans.  Now a refused payload is never stored: the receiver takes about every
    valid message its sender publishes meanwhile (counted by this session at the same time).  The
    robot polls cmd_vel at 100 Hz (not on arrival): before, the newest sample at a poll was nearly
    always junk (measured: the robot took 99 of 438 valid commands during such a flood)."""
    sut, procs = running
    key = sut.key(link)
    valid = {"n": 0}

    def count(payload):
        try:
            msg_type.from_bytes(payload)
        except ValueError:
            return None
        valid["n"] += 1
        return payload

    sut.bus.latest(key, admit=count)
    wait_until(lambda: valid["n"] > 0, what=f"this session sees the {link} messages")
    junk = _junk(msg_type)
    pub = sut.bus.publisher(key)
    before = _link(sut, receiver, link)
    valid0 = valid["n"]
    stop = threading.Event()
    sent = {"n": 0}

    def flood():
        while not stop.is_set():
            for _ in range(50):
                pub.put(junk[sent["n"] % len(junk)])
                sent["n"] += 1
            stop.wait(0.005)

    th = threading.Thread(target=flood, daemon=True)
    th.start()
    try:
        wait_until(lambda: valid["n"] - valid0 >= 300, what=f"300 valid {link} messages during the flood")
    finally:
        stop.set()
        th.join()
    lk = _link(sut, receiver, link)
    accepted, taken = lk["accepted"] - before["accepted"], lk["received"] - before["received"]
    published = valid["n"] - valid0
    assert sent["n"] > 20 * published, "the flood was not a flood"
    assert lk["rejected"] - before["rejected"] > 10 * published
    # every valid message is accepted into the mailbox (10 % for the edges of the window: the
    # status snapshot may be 0.1 s old); the loop takes most of them (a 100 Hz poll of a 100 Hz
    # sender misses some by phase, flood or not; before, 23 % of the commands got through)
    assert accepted >= 0.9 * published, f"{receiver} accepted {accepted} of {published} valid {link} messages"
    assert taken >= 0.5 * published, f"{receiver} took {taken} of {published} valid {link} messages"
    assert procs[receiver].poll() is None
