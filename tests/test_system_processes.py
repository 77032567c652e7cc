"""The three processes over real Zenoh sessions on loopback: up, status, assist, set/get, kill."""

import json
import math
import os
import signal

import pytest

from daemon.messages import AssistForce, CmdVel, Odom
from system import (
    DEADLINE_S,
    LOOP_SHARE_OF_REFERENCE,
    OBSTACLE_AHEAD,
    ReferenceLoop,
    dumps,
    node_pids,
    fake_notify_socket,
    load,
    pid_alive,
    ticks_kept,
    wait_for,
)


@pytest.mark.realtime
def test_up_brings_three_nodes_alive_and_the_operator_drives(make_system):
    sut = make_system(compiled=True)  # the shipped default: the compiled kernels in the node processes
    up = sut.up()
    s = wait_for(lambda: (st := sut.status())["healthy"] and st, what="healthy status")
    # the device's 1 kHz loop keeps LOOP_SHARE_OF_REFERENCE of the share of ticks a reference loop
    # (an empty step, its own process) keeps meanwhile (the nodes have just started beside it;
    # tests/system.py gives the measured ratios): a ratio, no wall-clock rate is asserted
    ref = ReferenceLoop(2, sut.config.system.loop_spin_us)
    d0 = sut.node("device")["loop"]
    r = ref.result()
    d1 = sut.node("device")["loop"]
    kept, ticks, missed = ticks_kept(d0, d1)
    assert d1["target_hz"] == 1000.0 and ticks > 1000, dumps(d1)
    assert kept >= LOOP_SHARE_OF_REFERENCE * r["kept"], (kept, r["kept"], missed, r["missed"], load())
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
    # the operator holds the handle straight ahead, at a box ahead and a little to the left
    sut = make_system(
        "operator.intent=hold", "operator.hold_v=0.25", "operator.hold_omega=0.0", OBSTACLE_AHEAD, compiled=True
    )
    sut.run_nodes()
    a = wait_for(
        lambda: (d := sut.node("assist")).get("case") in (1, 2) and d, what="proposed assist engaged (case 1 or 2)"
    )
    # one document of the assist: Case 1 turns only (eq. 29: its f_v target is 0), Case 2 also slows
    # down (eq. 31-33).  A Case 1 that follows a Case 2 still carries the slow-down decaying through
    # the LPF (eq. 30): then f_v is a brake, never a push forward.
    been_in_case_2 = float({str(k): v for k, v in a["case_time_s"].items()}.get("2", 0.0)) > 0.0
    if a["case"] == 1 and not been_in_case_2:
        assert a["f_v"] == pytest.approx(0.0, abs=1e-9), dumps(a)
    else:
        assert a["f_v"] <= 0.0, dumps(a)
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
    """The robot stops on its cmd_vel timeout after the device dies, asserted on its own odometry
    (its stamps and poses), not on when the samples reached the test: after the last command was
    sent it travels at most what the physics allows, v * (timeout + one motion step) at the speed
    it had plus v^2 / (2 dV_max) of braking, plus a margin of 0.03 m (the last command's delivery
    to the robot, which judges the timeout from the arrival: 0.1 s at 0.3 m/s; the robot's steps
    are capped at two periods, so a stalled robot does not travel further in its physics).  It
    brakes at no more than dV_max per step and stays stopped."""
    sut = make_system("operator.intent=hold", "operator.hold_v=0.3")
    procs = sut.run_nodes()
    odoms, cmds = [], []
    odom_inbox, cmd_box = sut.bus.inbox(sut.key("robot/odom"), 4096), sut.bus.latest(sut.key("device/cmd_vel"))
    wait_for(lambda: sut.node("robot")["v"] > 0.2, what="robot driving")

    def drain():
        while (got := odom_inbox.try_recv()) is not None:
            odoms.append(Odom.from_bytes(got[1]))
        if got := cmd_box.take():
            cmds.append(CmdVel.from_bytes(got[0]))

    drain()
    wait_for(lambda: drain() or len(cmds) > 0, what="a command seen")
    procs["device"].send_signal(signal.SIGKILL)
    procs["device"].wait(DEADLINE_S)
    wait_for(lambda: drain() or any(o.v == 0.0 for o in odoms if o.t > cmds[-1].t), what="the robot stopped")
    wait_for(lambda: drain() or sum(o.v == 0.0 for o in odoms if o.t > cmds[-1].t) >= 50, what="50 samples at rest")
    timeouts, r = sut.config.timeouts, sut.config.robot
    last_cmd = cmds[-1]  # the device's last command (its stamp: the same monotonic clock as the robot's)
    after = [o for o in odoms if o.t >= last_cmd.t]
    assert [o.seq for o in after] == sorted(o.seq for o in after)
    stop = next(i for i, o in enumerate(after) if o.v == 0.0)
    v = max(o.v for o in after[: stop + 1])
    assert v > 0.2, v  # it was driving when the commands ended
    travelled = sum(math.hypot(b.x - a.x, b.y - a.y) for a, b in zip(after, after[1 : stop + 1]))
    bound = v * (timeouts.cmd_vel + 1.0 / r.motion_rate_hz) + v * v / (2.0 * r.dV_max) + 0.03
    assert travelled <= bound, (travelled, bound)
    print(f"after the last command: {travelled:.3f} m at up to {v:.2f} m/s (bound {bound:.3f} m)")
    # braking at no more than dV_max per motion step (steps are at most two periods long)
    for a, b in zip(after, after[1 : stop + 1]):
        assert a.v - b.v <= r.dV_max * 2.0 / r.motion_rate_hz + 1e-9, (a, b)
    assert all(o.v == 0.0 for o in after[stop:])
    assert sut.node("robot")["cmd_fresh"] is False


def test_sigkill_of_the_assist_ramps_the_device_force_to_zero(make_system):
    sut = make_system("operator.intent=hold", "operator.hold_v=0.25", OBSTACLE_AHEAD)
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


def test_sigterm_ends_each_node_cleanly_with_a_safe_stop(make_system, tmp_path):
    sut = make_system("operator.intent=hold", "operator.hold_v=0.3")
    sockets = {n: fake_notify_socket(tmp_path / f"notify-{n}") for n in ("device", "robot", "assist")}
    notify = {n: drain for n, (_sock, drain) in sockets.items()}
    procs = {n: sut.start("run", n, env={"NOTIFY_SOCKET": str(tmp_path / f"notify-{n}")}) for n in notify}
    wait_for(lambda: all(sut.status()["nodes"][n]["alive"] for n in procs), what="nodes alive")
    wait_for(lambda: sut.node("robot")["v"] > 0.2, what="robot driving")
    cmd_box = sut.bus.latest(sut.key("device/cmd_vel"))
    procs["device"].send_signal(signal.SIGTERM)
    assert procs["device"].wait(DEADLINE_S) == 0, sut.outputs[procs["device"].pid].text()
    assert notify["device"]()[-1] == "STOPPING=1", notify["device"]()
    # the device's last word is a zero velocity command (and it stopped commanding force)
    last = CmdVel.from_bytes(wait_for(lambda: cmd_box.peek(), what="cmd seen")[0])
    assert (last.v, last.omega) == (0.0, 0.0), last
    wait_for(lambda: sut.node("robot")["v"] == 0.0, what="robot stopped")
    # robot and assist: exit 0, STOPPING=1 to the service manager, a last zero message (the
    # deadline is a hang guard only: how long a loaded machine takes is not the property)
    odom_box, force_box = sut.bus.latest(sut.key("robot/odom")), sut.bus.latest(sut.key("assist/force"))
    for name, box, zero in (
        ("robot", odom_box, lambda b: Odom.from_bytes(b).v == 0.0),
        (
            "assist",
            force_box,
            lambda b: (m := AssistForce.from_bytes(b)).state == "off" and (m.f_v, m.f_omega) == (0.0, 0.0),
        ),
    ):
        procs[name].send_signal(signal.SIGTERM)
        assert procs[name].wait(DEADLINE_S) == 0, sut.outputs[procs[name].pid].text()
        assert notify[name]()[-1] == "STOPPING=1", notify[name]()
        assert zero(wait_for(lambda: box.peek(), what=f"{name}'s last message")[0]), name
    assert "Traceback" not in "".join(o.text() for o in sut.outputs.values())
    for sock, _drain in sockets.values():
        sock.close()


def test_a_killed_supervisor_leaves_no_orphans(make_system):
    sut = make_system()
    up = sut.up()
    pids = node_pids(wait_for(lambda: (s := sut.status())["healthy"] and s, what="healthy"))
    up.send_signal(signal.SIGKILL)  # no chance to forward anything: PR_SET_PDEATHSIG does it
    up.wait(5)
    wait_for(lambda: not any(pid_alive(p) for p in pids.values()), timeout_s=10, what="children gone")
