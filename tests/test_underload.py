"""`up` on a machine saturated by CPU hogs, and a loop that really starves -- real processes.

The load: 4 busy processes (``while True: pass``) on this 2-core machine, next to whatever else
runs (the suite, other systems).  The 60 s version is ``python -m daemon.underload --duration 60``
(README); here the same code proves the same property over 15 s.  No time is asserted: the
system must become healthy (within the harness's generous deadline) and then stay healthy at
every status sample, with not one watchdog kill, start-up timeout or restart."""

import os
import signal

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
