"""`ttc-assist set/get/status` against the three real node processes over real Zenoh: one-line
refusals named by key with exit 2, safety timeouts bounded, status honest about a missing node,
a status query flood that costs the loops a bounded amount, the assist woken by each scan.

No assertion bounds a wall-clock time: conditions are awaited with deadlines (``wait_for``);
the flood test checks the device's own stamps (what it sent), not when the test saw them.
"""

from __future__ import annotations

import json
import time

import pytest

from daemon.messages import CmdVel
from daemon.nodes.base import QUERIES_PER_SERVICE, SERVICE_PERIOD_S
from system import ReferenceLoop, System, dumps, load, ticks_kept, wait_for

NODES = ("device", "robot", "assist")


def test_status_of_a_system_with_a_node_missing_says_so(make_system):
    other = make_system()
    other.run_nodes(("robot", "assist"))
    proc = other.cli("status")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "None" not in proc.stdout, proc.stdout
    device_row = next(line for line in proc.stdout.splitlines() if line.startswith("device"))
    assert "NO" in device_row and "no status" in device_row, device_row
    assert "device/cmd_vel   nothing received yet" in proc.stdout, proc.stdout


# The tests after this fixture share its system; a test with a system of its own runs before
# them, so that the module system does not idle (~0.4 of a core) through it.
@pytest.fixture(scope="module")
def sut():
    s = System(compiled=True)  # built once per run: the shipped default (compiled kernels)
    try:  # stopped also when it never comes up (a failed set-up runs no teardown after a yield)
        s.run_nodes()
        wait_for(lambda: s.status()["healthy"], what="healthy")
        s.pids = {n: s.node(n)["pid"] for n in NODES}
        yield s
    finally:
        s.close()


def one_line_error(proc) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert proc.stdout == "" and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
    return proc.stderr.strip()


def same_nodes_healthy(sut) -> None:
    s = wait_for(lambda: (st := sut.status())["healthy"] and st, what="healthy")
    assert {n: s["nodes"][n]["status"]["pid"] for n in NODES} == sut.pids, "a node was restarted or replaced"


@pytest.mark.parametrize(
    "key, value, words",
    [
        ("proposed.T_th", "-1", "proposed.T_th: refused: must be > 0.0 s; got -1.0"),
        ("nosuch.key", "1", "nosuch.key: unknown parameter"),
        ("robot.V_max", "1", "robot.V_max: not settable at run time"),
        ("assist.poll_hz", "100", "assist.poll_hz: not settable at run time"),
        ("timeouts.cmd_vel", "1e9", "timeouts.cmd_vel: refused: must be <= 0.5 s"),
        ("timeouts.force", "inf", "timeouts.force: refused: must be finite"),
        ("timeouts.cmd_vel", "[" * 3000, "timeouts.cmd_vel: refused: value nested deeper than 8 levels"),
        ("timeouts.scan", "1" * 100_000, "timeouts.scan: refused: value too long"),
        ("timeouts.scan", "{" + ".".join(["a"] * 1500) + " = 1}", "timeouts.scan: refused: value nested deeper"),
    ],
    ids=[
        "bad-value",
        "unknown-key",
        "not-runtime",
        "startup-only",
        "unsafe-timeout",
        "inf",
        "nested",
        "huge",
        "dotted",
    ],
)
def test_a_refused_set_is_one_line_naming_the_key_with_exit_2(sut, key, value, words):
    line = one_line_error(sut.cli("set", key, value))
    assert words in line and line.count("refused") <= 1, line
    values = [json.loads(p) for _, p in sut.set_param("timeouts.cmd_vel", "")]  # a read over the bus
    assert values == [{"timeouts.cmd_vel": 0.2}] * 3, values
    same_nodes_healthy(sut)


def test_a_valid_set_is_answered_by_every_owner_and_read_back(sut):
    proc = sut.cli("set", "timeouts.scan", "0.3")
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert sorted(line.split(":")[0] for line in proc.stdout.splitlines()) == ["assist", "device", "robot"]
    got = sut.cli("get", "timeouts.scan")
    assert got.stdout.count('"timeouts.scan": 0.3') == 3, got.stdout
    assert sut.cli("set", "timeouts.scan", "0.25").returncode == 0


FLOOD_MIN_QUERIES = 1000  # ~500/s for 3 s when the test process gets its share of the CPU


def test_a_status_query_flood_costs_a_bounded_number_of_answers_and_cmd_vel_keeps_flowing(sut):
    """~500 status queries a second for 3 s: each node answers at most QUERIES_PER_SERVICE per
    service tick (the rest are refused and counted); the device's 1 kHz rate is not halved
    against a reference loop run at the same time in its own process (daemon.bench.refloop; before
    the bounds, 430 queries/s halved it); its velocity commands keep coming (no gap in its own
    stamps reaches the cmd_vel timeout) and the robot never saw its commands go stale.

    Measured on this 2-core VM at load 7-15 (other jobs): the device keeps 3-13 points fewer
    ticks than the reference with the flood and 6-10 points fewer without it, so the bound is
    the issue's "not halved", not a tighter one that the load alone would break."""
    cmds = sut.bus.inbox(sut.key("device/cmd_vel"), size=100_000)
    wait_for(lambda: len(cmds) > 10, what="cmd_vel seen by the monitor")
    s0 = sut.status()
    ref = ReferenceLoop(3, sut.config.system.loop_spin_us)
    sess = sut.bus.session
    sent = 0
    while ref.running() or sent < FLOOD_MIN_QUERIES:  # a starved test process floods longer, not less
        for _ in range(5):
            sess.get(sut.key("*/status"), lambda reply: None, timeout=1.0)
            sent += 1
        time.sleep(0.01)  # pacing: 5 queries per 10 ms (not a wait)
    ref_kept = ref.result()["kept"]
    s1 = wait_for(lambda: (st := sut.status())["healthy"] and st, what="healthy after the flood")
    stamps = []
    while (item := cmds.try_recv()) is not None:
        stamps.append(CmdVel.from_bytes(item[1]).t)
    gaps = [(b - a) * 1e-9 for a, b in zip(stamps, stamps[1:])]
    assert len(stamps) > 100
    assert max(gaps) < sut.config.timeouts.cmd_vel, f"device/cmd_vel gap {max(gaps):.3f} s in its own stamps"
    robot0, robot1 = (s["nodes"]["robot"]["status"] for s in (s0, s1))
    assert robot1["cmd_timeouts"] == robot0["cmd_timeouts"], "the robot's commands went stale during the flood"
    d0, d1 = s0["nodes"]["device"]["status"]["loop"], s1["nodes"]["device"]["status"]["loop"]
    kept, ticks, missed = ticks_kept(d0, d1)
    assert kept >= 0.5 * ref_kept, (kept, ref_kept, ticks, missed, load())
    for name in NODES:
        q0, q1 = (s["nodes"][name]["status"] for s in (s0, s1))
        answered = q1["queries"]["answered"] - q0["queries"]["answered"]
        loop0, loop1 = q0["loop"], q1["loop"]
        ticks = (loop1["ticks_total"] + loop1["missed_total"]) - (loop0["ticks_total"] + loop0["missed_total"])
        service_ticks = ticks * loop1["period_s"] / SERVICE_PERIOD_S + 2
        # status and config queries each at most K per service tick
        assert answered <= 2 * QUERIES_PER_SERVICE * service_ticks, (name, answered, service_ticks)
        assert q1["queries"]["refused_full"] > q0["queries"]["refused_full"], (name, dumps(q1["queries"]))
    assert {n: s1["nodes"][n]["status"]["pid"] for n in NODES} == sut.pids


def test_the_assist_is_woken_by_each_scan(sut):
    """The assist runs on a scan's arrival, not on its next poll: its loop counts a wake-up for
    (nearly) every scan it received."""
    a0 = sut.node("assist")
    wait_for(
        lambda: sut.node("assist")["links"]["robot/scan"]["received"] > a0["links"]["robot/scan"]["received"] + 40,
        what="40 more scans",
    )
    a1 = sut.node("assist")
    scans = a1["links"]["robot/scan"]["received"] - a0["links"]["robot/scan"]["received"]
    wakes = a1["loop"]["wakes_total"] - a0["loop"]["wakes_total"]
    assert wakes >= 0.9 * scans, (wakes, scans)
    assert sut.node("device")["loop"]["wakes_total"] == 0  # the device's loop is purely periodic
