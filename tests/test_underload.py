"""`up` on a machine saturated by CPU hogs, and a loop that really starves -- real processes.

The load: 4 busy processes (``while True: pass``) on this 2-core machine, next to whatever else
runs (the suite, other systems).  The 60 s version is ``python -m daemon.underload --duration 60``
(README); here the same code proves the same property over 15 s.  No time is asserted: the
system must become healthy (within the harness's generous deadline) and then stay healthy at
every status sample, with not one watchdog kill, start-up timeout or restart."""

import math
import os
import signal

import pytest

from daemon.underload import run, start_hogs
from daemon.runtime.proc import stop_process_groups
from system import node_pids, pid_alive, wait_for


def test_up_becomes_and_stays_healthy_under_four_cpu_hogs():
    report = run(duration_s=15.0, hogs=4)
    print(report)
    assert report["time_to_healthy_s"] is not None, report
    assert report["samples"] >= 5, report
    assert report["healthy_samples"] == report["samples"], report
    assert (report["watchdog_kills"], report["start_timeouts"], report["restarts"]) == (0, 0, 0), report
    assert report["robot_cmd_stale_samples"] == 0, report


def test_the_hogs_are_cleaned_up():
    hogs = start_hogs(2)
    assert all(pid_alive(h.pid) for h in hogs)
    stop_process_groups(hogs, timeout_s=5.0)
    assert not any(pid_alive(h.pid) for h in hogs)


def test_a_starved_device_loop_stops_the_robot_and_is_restarted(make_system):
    """The extreme of starvation: the device gets no CPU at all (SIGSTOP).  The robot's command
    timeout stops it, the device's watchdog expires and ``up`` replaces it."""
    sut = make_system("operator.intent=hold", "operator.hold_v=0.3")
    up = sut.up()
    out = sut.outputs[up.pid]
    wait_for(lambda: sut.node("robot")["v"] > 0.25, what="robot driving")
    pid = node_pids(sut.status())["device"]
    os.kill(pid, signal.SIGSTOP)
    try:
        wait_for(lambda: (r := sut.node("robot"))["v"] == 0.0 and not r["cmd_fresh"], what="robot stopped")
        wait_for(lambda: "device watchdog expired" in out.text(), what="the device's watchdog kill")
    finally:
        if pid_alive(pid):
            os.kill(pid, signal.SIGCONT)
    wait_for(lambda: (s := sut.status())["healthy"] and node_pids(s)["device"] != pid, what="a new device")
    wait_for(lambda: sut.node("robot")["v"] > 0.25, what="robot driving again on the new device's commands")


def test_a_starved_robot_loop_never_jumps():
    """A motion step after a 1.5 s stall of the robot's loop, with a fresh command waiting: it
    covers at most MAX_STEP_PERIODS motion periods (a 1.5 s step at 0.3 m/s would carry the
    robot 0.45 m, through a wall between two collision checks).  The robot node itself, on the
    in-memory bus and a manual clock (the stall's order of events made exact)."""
    from daemon import config as config_mod
    from daemon.messages import CmdVel
    from daemon.nodes.robot import MAX_STEP_PERIODS, RobotNode
    from daemon.runtime.bus.memory import InMemoryNetwork
    from daemon.runtime.clock import ManualClock

    cfg = config_mod.load(None, ["system.namespace=t/stall"])
    clock = ManualClock()
    net = InMemoryNetwork(clock)
    robot = RobotNode(cfg, net.bus(), clock)
    cmd = net.bus().publisher("t/stall/device/cmd_vel")
    period_ns = round(1e9 / cfg.robot.motion_rate_hz)
    for k in range(1, 101):  # 1 s at 0.3 m/s
        clock.advance(period_ns)
        cmd.put(CmdVel(seq=k, t=clock.now_ns(), v=0.3, omega=0.0).to_bytes())
        robot.move(clock.now_ns(), period_ns * 1e-9)
    before = robot.state_xy
    clock.advance(1_500_000_000)  # the stall; a command arrives the moment the loop resumes
    cmd.put(CmdVel(seq=101, t=clock.now_ns(), v=0.3, omega=0.0).to_bytes())
    robot.move(clock.now_ns(), 1.5)
    after = robot.state_xy
    assert before.v == pytest.approx(0.3)
    jump = math.hypot(after.x - before.x, after.y - before.y)
    assert jump <= 0.3 * MAX_STEP_PERIODS / cfg.robot.motion_rate_hz + 1e-9, jump
