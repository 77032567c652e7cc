"""The bus interface on the in-memory implementation, key expressions and configuration."""

from __future__ import annotations

import subprocess
import sys
import threading

import pytest

from daemon.config_zenoh import DEFAULT_MESH_PORTS, ZenohSettings, loopback_endpoints, mesh_config, mesh_ports
from daemon.runtime.bus import (
    BusError,
    InMemoryBus,
    InMemoryNetwork,
    keyexpr_intersects,
)
from daemon.config_zenoh import settings_from as _params_from
from daemon.runtime.clock import ManualClock
from system import serve


@pytest.fixture
def net():
    clock = ManualClock(1_000)
    network = InMemoryNetwork(clock)
    buses = []

    def make():
        b = InMemoryBus(network=network)
        buses.append(b)
        return b

    yield clock, make
    for b in buses:
        b.close()


def test_importing_the_runtime_does_not_import_zenoh():
    code = "import sys, daemon.runtime, daemon.runtime.bus, daemon.messages; sys.exit('zenoh' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_latest_returns_newest_once_with_arrival_time(net):
    clock, make = net
    a, b = make(), make()
    box = b.latest("ns/robot/odom")
    pub = a.publisher("ns/robot/odom")
    assert box.take() is None
    for i in range(5):
        clock.advance(10)
        pub.put(b"%d" % i)
    assert box.take() == (b"4", clock.now_ns())
    assert box.take() is None
    assert box.peek() == (b"4", clock.now_ns())
    clock.advance(1)
    pub.put(b"5")
    assert box.take() == (b"5", clock.now_ns())
    assert box.received == 6


def test_inbox_fifo_drops_oldest_when_full(net):
    clock, make = net
    a, b = make(), make()
    box = b.inbox("ns/robot/config/**", size=3)
    for i in range(5):
        a.put(f"ns/robot/config/p{i}", b"%d" % i)
    assert len(box) == 3 and box.dropped == 2
    assert [box.try_recv()[:2] for _ in range(3)] == [
        ("ns/robot/config/p2", b"2"),
        ("ns/robot/config/p3", b"3"),
        ("ns/robot/config/p4", b"4"),
    ]
    assert box.try_recv() is None
    a.put("ns/robot/other", b"x")  # does not match
    assert box.try_recv() is None


def test_local_delivery_and_no_cross_talk_between_networks(net):
    clock, make = net
    a = make()
    own = a.latest("k")
    a.put("k", b"self")
    assert own.take()[0] == b"self"
    stranger = InMemoryBus(ManualClock())
    theirs = stranger.latest("k")
    a.put("k", b"again")
    assert theirs.take() is None
    stranger.close()


def test_query_answered_from_a_polling_thread(net):
    clock, make = net
    node, cli = make(), make()
    status = node.queryable("ns/robot/status")
    config = node.queryable("ns/robot/config/**")
    stop = threading.Event()

    def answer(q):
        if q.key.startswith("ns/robot/config/"):
            if q.payload is None:
                q.reply_err("read-only")
            else:
                q.reply(b"set:" + q.payload)  # concrete query key: default reply key
        else:
            q.reply(b"status-doc")

    th = serve(status, answer, stop)
    th2 = serve(config, answer, stop)
    try:
        assert cli.get("ns/*/status", timeout_s=5) == [("ns/robot/status", b"status-doc")]
        r = cli.get("ns/robot/config/limits/v_max", payload=b"0.5", timeout_s=5)
        assert r == [("ns/robot/config/limits/v_max", b"set:0.5")] and r.errors == []
        r = cli.get("ns/robot/config/limits/v_max", timeout_s=5)
        assert r == [] and r.errors == [b"read-only"]
        assert cli.get("ns/nobody/status", timeout_s=5) == []
    finally:
        stop.set()
        th.join()
        th2.join()


def test_query_reply_keys_and_finalisation(net):
    clock, make = net
    node, cli = make(), make()
    box = node.queryable("ns/robot/config/**")
    got = {}

    def answer_all():
        q = None
        while q is None:
            q = box.try_recv()
        got["key"] = q.key
        with pytest.raises(ValueError):  # wildcard query on a wildcard queryable: name the key
            q.reply(b"x")
        assert q.finished  # a failed final reply still finishes the query
        got["after"] = q.reply(b"late", key="ns/robot/config/a")

    th = threading.Thread(target=answer_all)
    th.start()
    r = cli.get("ns/robot/config/**", timeout_s=5)
    th.join()
    assert got == {"key": "ns/robot/config/**", "after": False}
    assert r == []

    def answer_many():
        q = None
        while q is None:
            q = box.try_recv()
        q.reply(b"1", key="ns/robot/config/a", final=False)
        q.reply(b"2", key="ns/robot/config/b", final=False)
        assert not q.reply(b"3", key="ns/elsewhere", final=False)  # outside the query
        q.close()

    th = threading.Thread(target=answer_many)
    th.start()
    r = cli.get("ns/robot/config/**", timeout_s=5)
    th.join()
    assert sorted(r) == [("ns/robot/config/a", b"1"), ("ns/robot/config/b", b"2")]


def test_unanswered_query_times_out(net):
    clock, make = net
    node, cli = make(), make()
    box = node.queryable("ns/robot/status")
    assert cli.get("ns/robot/status", timeout_s=0.05) == []
    assert len(box) == 1


def test_liveliness(net):
    clock, make = net
    a, b, cli = make(), make(), make()
    ta = a.liveliness_token("ns/alive/robot")
    b.liveliness_token("ns/alive/device")
    assert cli.liveliness_get("ns/alive/**") == ["ns/alive/device", "ns/alive/robot"]
    ta.close()
    assert cli.liveliness_get("ns/alive/*") == ["ns/alive/device"]
    b.close()
    assert cli.liveliness_get("ns/alive/**") == []


def test_closed_bus_refuses_and_is_forgotten(net):
    clock, make = net
    a, b = make(), make()
    box = b.latest("k")
    b.close()
    b.close()  # idempotent
    a.put("k", b"x")
    assert box.take() is None
    with pytest.raises(BusError):
        b.publisher("k")
    with pytest.raises(BusError):
        b.get("k")


def test_sibling_shares_the_network():
    a = InMemoryBus(ManualClock(42))
    b = a.sibling()
    box = b.latest("x")
    a.put("x", b"1")
    assert box.take() == (b"1", 42)


# ------------------------------------------------------------------ key expressions
@pytest.mark.parametrize(
    "a,b,expect",
    [
        ("a/b", "a/b", True),
        ("a/b", "a/c", False),
        ("a/*", "a/b", True),
        ("a/*", "a", False),
        ("a/*", "a/b/c", False),
        ("a/**", "a", True),
        ("a/**", "a/b/c", True),
        ("**", "x/y", True),
        ("a/**/c", "a/c", True),
        ("a/**/c", "a/b/d/c", True),
        ("a/**/c", "a/b/d", False),
        ("a/*/c", "a/**", True),
        ("ns/*/status", "ns/robot/status", True),
        ("ns/alive/**", "ns/alive/device", True),
        ("a/**/x", "a/*/y", False),
    ],
)
def test_keyexpr_intersects(a, b, expect):
    assert keyexpr_intersects(a, b) is expect
    assert keyexpr_intersects(b, a) is expect


def test_invalid_key_expressions_are_refused_as_zenoh_refuses_them():
    for bad in ("a//b", "a/", "/a", "a/**/**"):
        with pytest.raises(BusError, match="invalid key expression"):
            keyexpr_intersects(bad, "a")
    with pytest.raises(BusError):
        InMemoryBus().latest("ns//odom")


def test_a_public_query_post_serves_bus_and_virtual_time(net):
    """InMemoryNetwork.post_query: what InMemoryBus.get and VirtualSystem.query both use."""
    clock, make = net
    server = make()
    box = server.queryable("ns/robot/status", size=1)
    pending = server.network.post_query("ns/*/status?x=1", b"body", 7)
    assert not pending.done() and len(box) == 1
    refused = server.network.post_query("ns/robot/status", None, 8)  # the inbox is full: refused
    assert refused.done() and box.dropped == 1
    q = box.try_recv()
    assert (q.key, q.payload, q.arrival_ns) == ("ns/*/status", b"body", 7)
    q.reply(b"ok")
    assert pending.done() and pending.result() == [("ns/robot/status", b"ok")]


def test_latest_with_admit_stores_only_admitted_items(net):
    clock, make = net
    a, b = make(), make()
    box = b.latest("k", admit=lambda p: None if p.startswith(b"bad") else p.upper())
    a.put("k", b"good")
    for _ in range(100):
        a.put("k", b"bad")
    assert box.take() == (b"GOOD", clock.now_ns()) and box.received == 101
    assert box.take() is None


# ------------------------------------------------------------------ configuration
def test_endpoint_helpers():
    assert loopback_endpoints(7447) == ["tcp/127.0.0.1:7447"]
    with pytest.raises(ValueError):
        loopback_endpoints(70000)
    ports = {"device": 1001, "robot": 1002, "assist": 1003}
    assert mesh_config("robot", ports) == {
        "mode": "peer",
        "listen": ["tcp/127.0.0.1:1002"],
        "connect": ["tcp/127.0.0.1:1001", "tcp/127.0.0.1:1003"],
    }
    cli = mesh_config(None, ports)
    assert cli["listen"] == [] and len(cli["connect"]) == 3
    assert set(mesh_config("device")) == {"mode", "listen", "connect"}
    assert DEFAULT_MESH_PORTS == mesh_ports(7461) == {"device": 7461, "robot": 7462, "assist": 7463}


def test_zenoh_params_parsing():
    p = _params_from(None)
    assert p == ZenohSettings() and p.mode == "peer" and p.multicast_scouting is False
    p = _params_from({"mode": "client", "connect": ("tcp/10.0.0.1:7447",)})
    assert p.mode == "client" and p.connect == ["tcp/10.0.0.1:7447"]
    with pytest.raises(ValueError, match="bogus"):
        _params_from({"bogus": 1})
    with pytest.raises(ValueError, match="connect"):
        _params_from({"connect": "tcp/127.0.0.1:1"})
    assert _params_from(ZenohSettings(mode="router")).mode == "router"
    with pytest.raises(ValueError, match="zenoh.mode"):
        _params_from({"mode": "mesh"})
    with pytest.raises(ValueError, match="zenoh.gossip"):
        _params_from({"gossip": "yes"})


def test_config_section_object_is_accepted():
    """Any object with (some of) the attributes works, e.g. daemon.config.ZenohParams."""

    class Section:  # stands in for the config dataclass, which may lack some fields
        mode = "peer"
        listen: list = []
        connect = ["tcp/127.0.0.1:9"]
        port_base = 9000
        multicast_scouting = False

    p = _params_from(Section())
    assert p.connect == ["tcp/127.0.0.1:9"] and p.port_base == 9000 and p.gossip is True
