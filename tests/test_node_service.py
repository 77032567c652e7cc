"""The node's service task: config and status queries at a bounded cost per tick.

Real node classes on an in-memory network (the same code the processes run); the service task
is called by hand, so every count below is exact.
"""

from __future__ import annotations

import json

import pytest

from daemon import config as config_mod
from daemon.nodes import base
from daemon.nodes.assist import AssistNode
from daemon.nodes.robot import RobotNode
from daemon.runtime.bus import InMemoryNetwork
from daemon.runtime.clock import ManualClock

NS = "ttc/robot0"
T0 = 10**9


@pytest.fixture
def net():
    clock = ManualClock(T0)
    network = InMemoryNetwork(clock)
    cfg = config_mod.load(None)
    nodes = {cls.name: cls(cfg, network.bus(), clock) for cls in (RobotNode, AssistNode)}
    return network, clock, nodes


def serve(nodes, t_ns: int) -> None:
    for node in nodes.values():
        node.service(t_ns, base.SERVICE_PERIOD_S)


def ask(network, nodes, t_ns: int, key: str, payload: bytes | None = None):
    """One query to every matching node, served once; (values, errors)."""
    pending = network.post_query(f"{NS}/{key}", payload, t_ns)
    serve(nodes, t_ns)
    assert pending.done()
    r = pending.result()
    return [json.loads(p) for _, p in r], [e.decode() for e in r.errors]


def test_at_most_k_status_queries_per_tick_the_rest_wait_or_are_refused_and_counted(net):
    network, _, nodes = net
    robot = {"robot": nodes["robot"]}
    pending = [network.post_query(f"{NS}/robot/status", None, T0) for _ in range(30)]
    inbox = base.QUERY_INBOX
    accepted = [p for p in pending if not p.done()]  # the inbox took these; a refused one is done at once
    assert len(accepted) == inbox
    answered = []
    ticks = -(-inbox // base.QUERIES_PER_SERVICE) + 1
    for tick in range(1, ticks + 1):
        serve(robot, T0 + tick * 50_000_000)
        answered.append(sum(p.done() for p in accepted))
    assert answered == [min(inbox, tick * base.QUERIES_PER_SERVICE) for tick in range(1, ticks + 1)]
    doc = json.loads(accepted[-1].result()[0][1])
    assert doc["queries"]["refused_full"] == 30 - inbox


def test_status_is_answered_from_a_snapshot_rebuilt_at_a_bounded_rate(net, monkeypatch):
    network, _, nodes = net
    robot = nodes["robot"]
    built = []
    real = robot.status
    monkeypatch.setattr(robot, "status", lambda t: built.append(t) or real(t))
    step = int(base.SERVICE_PERIOD_S * 1e9)
    for k in range(8):  # 8 service ticks, 0.4 s, a query before each
        network.post_query(f"{NS}/robot/status", None, T0 + k * step)
        robot.service(T0 + k * step, base.SERVICE_PERIOD_S)
    refresh = int(base.STATUS_REFRESH_S * 1e9)
    assert built == [T0 + k * step for k in range(8) if (k * step) % refresh == 0]
    assert len(built) == 8 * step // refresh < 8


def test_an_exception_while_answering_is_caught_counted_and_answered(net, monkeypatch):
    network, _, nodes = net
    robot = nodes["robot"]

    def broken(section):
        raise RuntimeError("boom")

    monkeypatch.setattr(robot, "on_config", broken)
    values, errors = ask(network, {"robot": robot}, T0, "robot/config/timeouts/cmd_vel", b"0.3")
    assert not values and len(errors) == 1 and "internal error" in errors[0] and "RuntimeError" in errors[0]
    assert robot.queries["failed"] == 1 and "boom" in robot.queries["last_error"]
    # the service goes on: the next query is answered, and status reports the failure
    pending = network.post_query(f"{NS}/robot/status", None, T0 + 1)
    robot.service(T0 + 1, base.SERVICE_PERIOD_S)
    doc = json.loads(pending.result()[0][1])
    assert doc["queries"]["failed"] == 1 and "boom" in doc["queries"]["last_error"]


@pytest.mark.parametrize("value", ["[" * 3000, "{a=" * 3000, "1" * 100_000])
def test_a_nested_or_huge_value_is_refused_before_parsing(net, monkeypatch, value):
    network, _, nodes = net
    monkeypatch.setattr(config_mod.tomllib, "loads", lambda *a: pytest.fail("the value reached the TOML parser"))
    values, errors = ask(network, nodes, T0, "*/config/timeouts/cmd_vel", value.encode())
    assert not values and len(set(errors)) == 1 and len(errors) == 2  # robot and assist, the same line
    assert errors[0].startswith("timeouts.cmd_vel: refused: value ")
    assert all(n.config.timeouts.cmd_vel == 0.2 for n in nodes.values())


def test_refusals_name_the_key_and_are_the_same_on_every_node(net):
    network, _, nodes = net
    _, errors = ask(network, nodes, T0, "*/config/proposed/T_th", b"-1")
    assert errors == ["proposed.T_th: refused: must be > 0.0 s; got -1.0"]  # only the assist answers
    _, errors = ask(network, nodes, T0, "*/config/nosuch/key", b"1")
    assert len(errors) == 2 and len(set(errors)) == 1 and errors[0].startswith("nosuch.key: unknown parameter")
    _, errors = ask(network, nodes, T0, "*/config/robot/V_max", b"1")
    assert len(set(errors)) == 1 and errors[0].startswith("robot.V_max: not settable at run time")
    _, errors = ask(network, nodes, T0, "*/config/assist/poll_hz", b"100")
    assert errors == [
        "assist.poll_hz: not settable at run time: the assist loop's period is fixed when the node starts"
    ]
    _, errors = ask(network, nodes, T0, "*/config/timeouts/cmd_vel", b"1e9")
    assert set(errors) == {"timeouts.cmd_vel: refused: must be <= 0.5 s; got 1000000000.0"}
    values, errors = ask(network, nodes, T0, "*/config/timeouts/cmd_vel", b"0.3")
    assert not errors and values == [{"timeouts.cmd_vel": 0.3, "ok": True}] * 2
    assert all(n.config.timeouts.cmd_vel == 0.3 for n in nodes.values())


def test_the_client_checks_the_key_against_the_schema_first():
    from daemon.remote import check_key

    assert check_key("timeouts.cmd_vel", setting=True) == ("timeouts", "cmd_vel")
    assert check_key("latency.robot/scan.delay_ms", setting=True) == ("latency", "robot/scan/delay_ms")
    for dotted, words in (
        ("nosuch.key", "nosuch.key: unknown parameter"),
        ("robot.V_max", "not settable at run time"),
        ("assist.poll_hz", "the assist loop's period"),
        ("proposed.T_thh", "proposed.T_thh: unknown"),
        ("latency.robot/scan.delay", "unknown parameter"),
    ):
        with pytest.raises(ValueError, match=words):
            check_key(dotted, setting=True)
    assert check_key("assist.poll_hz", setting=False) == ("assist", "poll_hz")  # reading is fine


def test_status_text_never_shows_none_for_missing_numbers():
    from daemon.remote import format_status

    links = {
        "device/cmd_vel": {"age_s": "inf", "received": 0, "rejected": 0},
        "robot/odom": {"age_s": 0.1, "received": 5, "latency_ms_p50": None, "foreign_clock": 5, "rejected": 0},
    }
    doc = {"pid": 1, "uptime_s": 3.0, "loop": {}, "links": links, "pose": [None, None, None], "v": None}
    s = {
        "namespace": NS,
        "healthy": False,
        "nodes": {
            "device": {"alive": False, "fresh": False, "status": None, "host": None},
            "robot": {"alive": True, "fresh": False, "status": doc, "host": "vm"},
        },
    }
    text = format_status(s)
    assert "None" not in text, text
    assert "no status: not running" in text and "nothing received yet" in text
    assert "stamped on another clock: 5 messages" in text


def test_a_changed_parameter_shows_in_the_next_status_at_once(net):
    network, _, nodes = net
    robot = {"robot": nodes["robot"]}
    assert ask(network, robot, T0, "robot/status")[0][0]["cmd_timeouts"] == 0  # the snapshot is built
    ask(network, robot, T0 + 1, "robot/config/timeouts/cmd_vel", b"0.3")
    nodes["robot"].cmd_timeouts = 7  # changed state, within the refresh period: not shown ...
    assert ask(network, robot, T0 + 2, "robot/status")[0][0]["cmd_timeouts"] == 7  # ... unless config changed
    nodes["robot"].cmd_timeouts = 8
    assert ask(network, robot, T0 + 3, "robot/status")[0][0]["cmd_timeouts"] == 7  # the snapshot again
