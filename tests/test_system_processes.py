"""The three processes over real Zenoh sessions on loopback: up, status, assist, set/get, kill."""

import json
import os
import signal
import time

import pytest

from daemon.messages import CmdVel, Odom
from system import dumps, node_pids, pid_alive, wait_for


def test_up_brings_three_nodes_alive_and_the_operator_drives(make_system):
    sut = make_system()
    up = sut.up()
    s = wait_for(lambda: (st := sut.status())["healthy"] and st, what="healthy status")
    device = s["nodes"]["device"]["status"]
    assert 700.0 < device["loop"]["rate_hz"] < 1100.0, dumps(device["loop"])  # near 1 kHz
    for name in ("device", "robot", "assist"):
        assert s["nodes"][name]["alive"] and s["nodes"][name]["fresh"], dumps(s["nodes"][name])
    # the simulated operator pushes the handle forward and the robot moves
    robot = wait_for(lambda: (r := sut.node("robot"))["distance_m"] > 0.3 and r, what="robot moving")
    assert robot["v"] > 0.0
    device = sut.node("device")
    assert device["handle_m"][0] > 0.0 and device["v_cmd"] > 0.0
    # the CLI agrees: exit 0 and JSON
    proc = sut.cli("status", "--json")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert json.loads(proc.stdout)["healthy"] is True
    table = sut.cli("status").stdout
    assert "device" in table and "collisions" in table
    # SIGTERM to the supervisor ends every process cleanly
    pids = node_pids(s)
    up.send_signal(signal.SIGTERM)
    assert up.wait(10) == 0
    wait_for(lambda: not any(pid_alive(p) for p in pids.values()), timeout_s=5, what="children gone")


def test_obstacle_ahead_gives_a_force_and_switching_method_changes_it(make_system):
    # the operator holds the handle straight ahead; the cabinet in the top corridor is ahead
    sut = make_system("operator.intent=hold", "operator.hold_v=0.25", "operator.hold_omega=0.0")
    sut.run_nodes()
    a = wait_for(
        lambda: (d := sut.node("assist")).get("case") in (1, 2) and d, what="proposed assist engaged (case 1 or 2)"
    )
    # one document of the assist: Case 1 turns only (eq. 29), Case 2 also slows down (eq. 31-33)
    assert a["f_v"] == pytest.approx(0.0, abs=1e-9) or a["case"] == 2
    wait_for(
        lambda: abs(sut.node("device").get("force_cmd_N", [0, 0])[1]) > 0.05,
        what="proposed assist: angular force at the device",
    )
    # an invalid value is refused with a reason and changes nothing
    replies = sut.set_param("assist.method", "magic")
    assert not list(replies) and any(b"must be one of" in e for e in replies.errors)
    assert sut.node("assist")["method"] == "proposed"
    # switching to the conventional method at run time: translational force only
    replies = sut.set_param("assist.method", "conventional")
    assert list(replies) and not replies.errors
    wait_for(
        lambda: (d := sut.node("device"))["force_cmd_N"][0] < -0.05 and abs(d["force_cmd_N"][1]) < 1e-9,
        what="conventional: f_v < 0 and f_omega = 0 at the device",
    )
    assert sut.node("assist")["method"] == "conventional"
    # and a gain read back through get
    proc = sut.cli("set", "proposed.K_omega", "2.5")
    assert proc.returncode == 0, proc.stderr
    proc = sut.cli("get", "proposed.K_omega")
    assert proc.returncode == 0 and "2.5" in proc.stdout
    bad = sut.cli("set", "proposed.N", "20")
    assert bad.returncode == 2 and "odd" in bad.stderr


def test_sigkill_of_the_device_stops_the_robot_within_the_timeout(make_system):
    sut = make_system("operator.intent=hold", "operator.hold_v=0.3")
    procs = sut.run_nodes()
    odoms, cmds = [], []
    odom_box, cmd_box = sut.bus.latest(sut.key("robot/odom")), sut.bus.latest(sut.key("device/cmd_vel"))
    wait_for(lambda: sut.node("robot")["v"] > 0.2, what="robot driving")

    def record(until):
        while time.monotonic() < until:
            for box, out, typ in ((odom_box, odoms, Odom), (cmd_box, cmds, CmdVel)):
                got = box.take()
                if got:
                    out.append((got[1], typ.from_bytes(got[0])))
            time.sleep(0.001)

    record(time.monotonic() + 0.3)
    procs["device"].send_signal(signal.SIGKILL)
    record(time.monotonic() + 2.0)
    last_cmd_arrival = max(t for t, _ in cmds)
    timeouts = sut.config.timeouts
    r = sut.config.robot
    after = [(t, o) for t, o in odoms if t > last_cmd_arrival]
    v_at_loss = after[0][1].v
    # the robot starts braking within the cmd timeout + one motion period (+ a stall allowance)
    braking = next(t for t, o in after if o.v < v_at_loss - 1e-9)
    allowance = 0.15  # this shared VM stalls a process for up to ~100 ms
    assert (braking - last_cmd_arrival) * 1e-9 <= timeouts.cmd_vel + 1.0 / r.motion_rate_hz + allowance
    # ...brakes at max deceleration and stays stopped
    stopped = next(t for t, o in after if o.v == 0.0)
    assert (stopped - braking) * 1e-9 == pytest.approx(v_at_loss / r.dV_max, abs=0.05 + allowance)
    assert all(o.v == 0.0 for t, o in after if t > stopped)
    assert sut.node("robot")["cmd_fresh"] is False


def test_sigkill_of_the_assist_ramps_the_device_force_to_zero(make_system):
    sut = make_system("operator.intent=hold", "operator.hold_v=0.25")
    procs = sut.run_nodes()
    wait_for(lambda: abs(sut.node("device").get("force_cmd_N", [0, 0])[1]) > 0.05, what="assist force at device")
    procs["assist"].send_signal(signal.SIGKILL)
    dev = wait_for(lambda: (d := sut.node("device"))["force_cmd_N"] == [0.0, 0.0] and d, what="device force zero")
    assert dev["assist"] == "stale" and dev["force_scale"] == 0.0
    st = sut.status()
    assert st["nodes"]["device"]["fresh"] is False and st["healthy"] is False
    assert sut.cli("status").returncode == 1  # the CLI says the system is not healthy


def test_up_restarts_a_killed_node(make_system):
    sut = make_system()
    sut.up()
    before = node_pids(wait_for(lambda: (s := sut.status())["healthy"] and s, what="healthy"))
    for name in ("robot", "assist", "device"):
        os.kill(before[name], signal.SIGKILL)
        s = wait_for(
            lambda: (st := sut.status())["healthy"] and node_pids(st).get(name) != before[name] and st,
            what=f"{name} restarted and system healthy",
        )
        assert node_pids(s)[name] != before[name]


@pytest.mark.parametrize("key", ["robot/scan", "robot/odom", "device/cmd_vel", "assist/force"])
def test_garbage_on_a_subscribed_key_is_rejected_and_counted(running_system, key):
    sut = running_system
    wait_for(lambda: sut.status()["healthy"], what="healthy")
    pub = sut.bus.publisher(sut.key(key))
    owners = [n for n, d in sut.status()["nodes"].items() if key in d["status"]["links"]]
    assert owners
    garbage = [b"garbage", b"\x81\xa1v\xcb\x7f\xf8\x00\x00\x00\x00\x00\x00", b"\x93\x01\x02\x03", b""]

    def rejected():
        for g in garbage:
            pub.put(g)
        return all(sut.node(n)["rejected"][key] > 0 for n in owners)

    wait_for(rejected, what=f"rejections counted on {key}")
    s = wait_for(lambda: (st := sut.status())["healthy"] and st, what="still healthy after garbage")
    for n in owners:
        link = s["nodes"][n]["status"]["links"][key]
        assert link["rejected"] > 0 and link["last_error"]


def test_sigterm_ends_each_node_cleanly_with_a_safe_stop(make_system):
    sut = make_system("operator.intent=hold", "operator.hold_v=0.3")
    procs = sut.run_nodes()
    wait_for(lambda: sut.node("robot")["v"] > 0.2, what="robot driving")
    cmd_box = sut.bus.latest(sut.key("device/cmd_vel"))
    procs["device"].send_signal(signal.SIGTERM)
    assert procs["device"].wait(5) == 0, sut.outputs[procs["device"].pid].text()
    # the device's last word is a zero velocity command (and it stopped commanding force)
    last = CmdVel.from_bytes(wait_for(lambda: cmd_box.peek(), what="cmd seen")[0])
    assert (last.v, last.omega) == (0.0, 0.0), last
    wait_for(lambda: sut.node("robot")["v"] == 0.0, what="robot stopped")
    for name in ("robot", "assist"):
        t0 = time.monotonic()
        procs[name].send_signal(signal.SIGTERM)
        assert procs[name].wait(5) == 0, sut.outputs[procs[name].pid].text()
        took = time.monotonic() - t0
        assert took < 1.0, f"{name} took {took:.2f} s to exit"  # the requirement: exit 0 within 1 s
    assert "Traceback" not in "".join(o.text() for o in sut.outputs.values())


def test_a_killed_supervisor_leaves_no_orphans(make_system):
    sut = make_system()
    up = sut.up()
    pids = node_pids(wait_for(lambda: (s := sut.status())["healthy"] and s, what="healthy"))
    up.send_signal(signal.SIGKILL)  # no chance to forward anything: PR_SET_PDEATHSIG does it
    up.wait(5)
    wait_for(lambda: not any(pid_alive(p) for p in pids.values()), timeout_s=10, what="children gone")
