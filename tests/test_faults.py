"""Injected latency and loss, cut links, killed and reappearing nodes — over real processes."""

import math
import os
import signal
import time

import pytest

from daemon.messages import AssistForce, CmdVel
from daemon.supervisor import HEALTHY_RESET_S
from system import (
    DEADLINE_S,
    LOOP_SHARE_OF_REFERENCE,
    OBSTACLE_AHEAD,
    ReferenceLoop,
    load,
    node_pids,
    share_kept,
    tick_counts,
    ticks_kept,
    wait_for,
)


def test_injected_delay_shows_in_status_at_start_and_at_run_time(make_system):
    sut = make_system("latency.robot/scan.delay_ms=40")
    sut.run_nodes()

    def link():
        return sut.node("assist")["links"]["robot/scan"]

    wait_for(lambda: link()["received"] > 40 and 38.0 < link()["latency_ms_p50"] < 60.0, what="~40 ms on robot/scan")
    assert sut.node("robot")["injected"]["robot/scan"]["delay_ms"] == 40.0
    # at run time, through the CLI: the measured latency follows
    proc = sut.cli("set", "latency.robot/scan.delay_ms", "120")
    assert proc.returncode == 0, proc.stderr
    wait_for(lambda: 118.0 < link()["latency_ms_p50"] < 145.0, what="~120 ms after set")
    bad = sut.cli("set", "latency.robot/scan.loss", "1.5")
    assert bad.returncode == 2 and "must be <=" in bad.stderr
    assert sut.node("robot")["injected"]["robot/scan"]["loss"] == 0.0
    table = sut.cli("status").stdout
    assert "INJECTED delay 120 ms" in table


def test_a_cut_command_link_stops_the_robot_until_commands_return(make_system):
    sut = make_system("operator.intent=hold", "operator.hold_v=0.3")
    sut.run_nodes()
    wait_for(lambda: sut.node("robot")["v"] > 0.25, what="robot driving")
    assert sut.cli("set", "latency.device/cmd_vel.loss", "1.0").returncode == 0
    wait_for(lambda: (r := sut.node("robot"))["v"] == 0.0 and not r["cmd_fresh"], what="robot stopped")
    d0 = sut.node("robot")["distance_m"]
    # stays stopped while the link is cut (the device keeps commanding 0.3 m/s into the void)
    wait_for(lambda: sut.node("device")["v_cmd"] > 0.25, what="device still commanding")
    assert sut.node("robot")["distance_m"] == pytest.approx(d0, abs=1e-6)
    assert sut.cli("set", "latency.device/cmd_vel.loss", "0.0").returncode == 0
    wait_for(lambda: sut.node("robot")["v"] > 0.2, what="robot moving again on fresh commands")


def test_a_cut_force_link_zeroes_the_force_and_it_returns_smoothly(make_system):
    sut = make_system("operator.intent=hold", "operator.hold_v=0.25", OBSTACLE_AHEAD)
    sut.run_nodes()
    wait_for(lambda: abs(sut.node("device").get("force_target_N", [0, 0])[1]) > 0.05, what="assist force")
    assert sut.cli("set", "latency.assist/force.loss", "1.0").returncode == 0
    dev = wait_for(lambda: (d := sut.node("device"))["force_cmd_N"] == [0.0, 0.0] and d, what="force zero")
    assert dev["assist"] == "stale"
    assert sut.cli("set", "latency.assist/force.loss", "0.0").returncode == 0
    # the force comes back through the assist's low-pass (G_LPF = 1 rad/s), never faster:
    # between two status samples the scale s may rise at most by (1 - exp(-G dt)) (1 - s)
    # sampled until s > 0.95 (3 s of the filter from the first fresh force; a fixed 3 s window
    # from here missed 0.8 at load 13): the deadline is a hang guard
    samples = []
    deadline = time.monotonic() + DEADLINE_S
    while time.monotonic() < deadline and not (samples and samples[-1][1] > 0.95):
        d = sut.node("device")
        samples.append((d["uptime_s"], d["force_scale"]))
    rising = [(t, x) for t, x in samples if x > 0.0]
    assert rising and sut.node("device")["assist"] == "fresh"
    assert rising[-1][1] > 0.8  # it does come back
    for (t1, s1), (t2, s2) in zip(samples, samples[1:]):
        assert s2 - s1 <= (1.0 - math.exp(-1.0 * (t2 - t1))) * (1.0 - s1) + 1e-6, (t1, s1, t2, s2)


@pytest.mark.realtime
def test_killed_robot_makes_the_assist_stale_and_the_device_keeps_its_loop(make_system):
    sut = make_system()
    procs = sut.run_nodes()
    wait_for(lambda: sut.status()["healthy"], what="healthy")
    ticks0 = sut.node("device")["loop"]["ticks_total"]
    procs["robot"].send_signal(signal.SIGKILL)
    wait_for(lambda: sut.node("assist")["assist_state"] == "stale", what="assist stale")
    force_box = sut.bus.latest(sut.key("assist/force"))
    msg = AssistForce.from_bytes(wait_for(lambda: force_box.take(), what="a force message")[0])
    assert msg.state == "stale" and (msg.f_v, msg.f_omega) == (0.0, 0.0)
    wait_for(lambda: sut.node("device")["loop"]["ticks_total"] > ticks0 + 500, what="device loop running")
    # ...at its rate: it keeps LOOP_SHARE_OF_REFERENCE of the share of ticks a reference loop (an
    # empty step, its own process) keeps meanwhile (tests/system.py gives the measured ratios)
    ref = ReferenceLoop(2, sut.config.system.loop_spin_us)
    d0 = sut.node("device")["loop"]
    r = ref.result()
    kept, ticks, missed = ticks_kept(d0, sut.node("device")["loop"])
    assert ticks > 1000 and kept >= LOOP_SHARE_OF_REFERENCE * r["kept"], (kept, r["kept"], ticks, missed, load())


def test_under_up_every_killed_node_is_restarted_at_once_and_healthy_again_ten_times(make_system):
    """The supervisor restarts a node killed after a healthy spell with its first back-off
    (0.1 s), never an escalated one, and nothing else is restarted.  How long the new process
    then takes to become ready depends on the machine, so it is not asserted (python start-up,
    imports, the Zenoh session: 3.15 s once on the loaded 2-core VM)."""
    sut = make_system()
    up = sut.up()
    out = sut.outputs[up.pid]
    wait_for(lambda: sut.status()["healthy"], what="healthy")
    for k in range(10):
        name = ("device", "robot", "assist")[k % 3]
        # the back-off is reset once a node has been ready HEALTHY_RESET_S: the node about to be
        # killed must have been up that long (the two rounds since its own restart usually gave it)
        wait_for(lambda: sut.node(name)["uptime_s"] > HEALTHY_RESET_S + 0.5, what=f"{name} ready (round {k})")
        pid = node_pids(sut.status())[name]
        os.kill(pid, signal.SIGKILL)
        wait_for(
            lambda: (s := sut.status())["healthy"] and node_pids(s)[name] != pid,
            timeout_s=30.0,
            interval_s=0.05,
            what=f"{name} back (round {k})",
        )
    restarts = [line for line in out.lines if "restarting in" in line]
    assert len(restarts) == 10, out.text()
    assert all(line.endswith("restarting in 0.1 s") for line in restarts), restarts
    assert "watchdog expired" not in out.text()


def test_a_peer_that_disappears_and_reappears_is_reconnected(make_system):
    sut = make_system()
    procs = sut.run_nodes()
    before = node_pids(wait_for(lambda: (s := sut.status())["healthy"] and s, what="healthy"))
    procs["robot"].send_signal(signal.SIGKILL)
    procs["robot"].wait(5)
    wait_for(lambda: not sut.status()["nodes"]["robot"]["alive"], what="robot gone")
    sut.start("run", "robot")  # a new session on the same endpoint
    after = node_pids(wait_for(lambda: (s := sut.status())["healthy"] and s, what="healthy again"))
    assert after["device"] == before["device"] and after["assist"] == before["assist"]
    assert after["robot"] != before["robot"]


def test_two_systems_do_not_see_each_other(make_system):
    # a's operator holds 0.3 m/s forward with no assist (a force would slow it before the first
    # obstacle, 2.5 m ahead); b's holds still.  That a moved is read from its odometry, not its speed
    # at one moment: on a loaded machine a may already stand at that obstacle when b is healthy.
    a = make_system("operator.intent=hold", "operator.hold_v=0.3", "assist.method=none")
    b = make_system("operator.intent=hold", "operator.hold_v=0.0")
    a.run_nodes()
    b.run_nodes()
    wait_for(lambda: a.node("robot")["distance_m"] > 0.05 and b.status()["healthy"], what="both running")
    # b's robot only ever heard b's device (which commands 0): it never moved
    assert b.node("robot")["distance_m"] == 0.0
    assert len(a.status()["nodes"]) == 3 and a.node("device")["pid"] != b.node("device")["pid"]
    cmd_box = a.bus.latest(a.key("device/cmd_vel"))
    m = CmdVel.from_bytes(wait_for(lambda: cmd_box.take(), what="a's command")[0])
    assert m.v > 0.25


def test_bad_config_exits_2_before_any_process_starts(tmp_path):
    import subprocess
    import sys
    from system import ROOT

    for args in (
        ["up", "--set", "robot.V_max=fast"],
        ["run", "robot", "--set", "timeouts.cmd_vel=-1"],
        ["demo", "--set", "latency.robot/scan.jitter_ms=-3"],
        ["up", "--set", "nosuch.key=1"],
    ):
        proc = subprocess.run(
            [sys.executable, "-m", "daemon", *args], capture_output=True, text=True, cwd=ROOT, timeout=30
        )
        assert proc.returncode == 2, (args, proc.stderr)
        assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
        assert "started" not in proc.stderr


@pytest.mark.realtime
def test_fuzzing_a_running_device_keeps_its_loop(make_system):
    """Hostile payloads over real Zenoh at ~1 kHz: the fuzz costs the device's 1 kHz loop at most
    two points of its ticks, it counts the rejections and never applies a bad force.

    Ticks kept = ticks / (ticks + missed deadlines).  This shared VM sometimes stalls a process for
    up to ~100 ms and, loaded, costs any 1 kHz loop ticks whatever it does, so no absolute share is
    asserted.  Fuzz windows and quiet windows alternate (1 s each, in pairs until each kind holds
    more than 4000 device ticks: five pairs at 1 kHz), and a reference loop (the same LoopRunner
    and clock with an empty step, daemon.bench.refloop, its own process) is read at the edges of
    the same windows.  The fuzz windows also load the machine with the fuzzer itself, which costs
    the reference too: the device may lose in the fuzz windows, against the quiet ones, at most
    two points more than the reference loses (measured on this VM: the flood costs ~0.8 points
    mean, up to ~2 under load; before admission was made cheap it cost 4-10), and it keeps in the
    fuzz windows at least LOOP_SHARE_OF_REFERENCE of the reference's share there.  The test runs
    alone in the suite (realtime marker).  The former bound on the device alone (fuzz >= quiet -
    0.02) failed at 0.943 against 0.967 beside two other busy processes (load ~2)."""
    import msgpack
    import numpy as np

    sut = make_system("operator.intent=hold", "operator.hold_v=0.2")
    sut.run_nodes()
    wait_for(lambda: sut.status()["healthy"], what="healthy")

    rng = np.random.default_rng(5)
    pubs = [sut.bus.publisher(sut.key(k)) for k in ("assist/force", "robot/odom")]
    hostile = [
        b"",
        b"\xc1",
        msgpack.packb({"fv": float("nan")}),
        msgpack.packb({"n": -1, "t": 0}),
        msgpack.packb([1, 2, 3]),
        msgpack.packb({"n": 1, "t": 1, "fv": 1e308, "fw": 0.0, "k": 5}),
    ]

    def blast():
        for _ in range(20):
            p = pubs[rng.integers(2)]
            p.put(hostile[rng.integers(len(hostile))] if rng.random() < 0.7 else rng.bytes(int(rng.integers(1, 80))))
        time.sleep(0.02)  # pacing: 20 payloads per 20 ms = ~1 kHz of hostile traffic (not a wait)

    def window(fuzz: bool) -> tuple[int, int, int, int]:
        d0, r0 = sut.node("device")["loop"], ref.sample()
        end = time.monotonic() + 1.0  # a window's length, not a bound on anything
        while time.monotonic() < end:
            blast() if fuzz else time.sleep(0.02)
        d1, r1 = sut.node("device")["loop"], ref.sample()
        return (*tick_counts(d0, d1), *tick_counts(r0, r1))

    # the reference runs through every window (ended by result(); 120 s only bounds it)
    ref = ReferenceLoop(120, sut.config.system.loop_spin_us, samples=True)
    # ticks and missed deadlines of the device, then of the reference, per kind of window
    totals = {True: [0, 0, 0, 0], False: [0, 0, 0, 0]}
    try:
        wait_for(lambda: ref.sample()["ticks_total"] > 0, what="the reference loop running")
        guard = time.monotonic() + 90.0  # a hang guard, not a bound on anything
        # Quiet and fuzz windows alternate until each kind holds 4000 device ticks (five pairs at
        # 1 kHz hold 5000; one stall of ~100 ms is then at most 2.5 points of a kind's share).
        while (totals[True][0] <= 4000 or totals[False][0] <= 4000) and time.monotonic() < guard:
            for fuzz in (False, True):
                totals[fuzz] = [a + b for a, b in zip(totals[fuzz], window(fuzz))]
    finally:
        ref.result()  # ends it, also when a window failed

    (ft, fm, rft, rfm), (qt, qm, rqt, rqm) = totals[True], totals[False]
    dev_fuzz, dev_quiet = share_kept(ft, fm), share_kept(qt, qm)
    ref_fuzz, ref_quiet = share_kept(rft, rfm), share_kept(rqt, rqm)
    shares = dict(device_fuzz=dev_fuzz, device_quiet=dev_quiet, ref_fuzz=ref_fuzz, ref_quiet=ref_quiet)
    assert ft > 4000 and qt > 4000, totals
    # what the fuzz windows cost the device beyond what they cost the reference (the fuzzer's own
    # CPU loads the machine in them): at most two points
    assert (dev_quiet - dev_fuzz) - (ref_quiet - ref_fuzz) <= 0.02, (shares, totals, load())
    assert dev_fuzz >= LOOP_SHARE_OF_REFERENCE * ref_fuzz, (shares, totals, load())
    dev = sut.node("device")
    assert dev["rejected"]["assist/force"] > 20 and dev["rejected"]["robot/odom"] > 20
    assert all(abs(f) <= sut.config.device.f_max for f in dev["force_cmd_N"])
    assert sut.status()["healthy"]
    print("ticks kept:", {k: round(v, 4) for k, v in shares.items()}, load())
