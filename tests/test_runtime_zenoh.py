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

from daemon.runtime.bus import BusError, ZenohBus, mesh_config, mesh_ports  # noqa: E402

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
        def run():
            while not stop.is_set():
                q = box.try_recv()
                if q is None:
                    stop.wait(0.001)
                    continue
                seen.append((threading.current_thread().name, q.key, q.payload))
                answer(q)

        th = threading.Thread(target=run, name=f"loop-{len(threads)}", daemon=True)
        th.start()
        threads.append(th)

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
        t = time.monotonic()
        assert b.get(f"{ns}/nobody/status", timeout_s=2.0) == []
        assert time.monotonic() - t < 2.0  # no matching queryable: no waiting for the timeout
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
    assert wait_for(lambda: a.liveliness_get(f"{ns}/alive/**", timeout_s=1.0) == [f"{ns}/alive/extra", f"{ns}/alive/robot"])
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
    assert wait_for(lambda: cli.liveliness_get(f"{ns}/alive/*", timeout_s=1.0) == [f"{ns}/alive/{n}" for n in ("assist", "device", "robot")])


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
