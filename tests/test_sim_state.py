"""The simulated world survives a node restart (daemon.runtime.simstate) -- real processes."""

import json
import math
import os
import signal

import pytest

from daemon.runtime import simstate
from robot_sim.world import load_world
from system import wait_for


def _dist(a, b) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def _replaced(sut, name: str, old_pid: int, what: str) -> dict:
    """The status of ``name`` once the system is healthy with a process other than ``old_pid``."""
    return wait_for(
        lambda: (
            (s := sut.status())["healthy"]
            and s["nodes"][name]["status"]["pid"] != old_pid
            and s["nodes"][name]["status"]
        ),
        what=what,
    )


def test_a_killed_robot_resumes_its_pose_and_a_cleanly_stopped_one_starts_afresh(make_system):
    sut = make_system()  # the simulated operator drives the course
    procs = sut.run_nodes()
    start = load_world(sut.config.robot.world).start_pose
    wait_for(lambda: sut.node("robot")["distance_m"] > 1.0, timeout_s=60, what="the robot 1 m into the course")
    before = sut.node("robot")
    procs["robot"].send_signal(signal.SIGKILL)
    procs["robot"].wait(10)
    robot = sut.start("run", "robot")
    after = _replaced(sut, "robot", before["pid"], "a new robot")
    away = _dist(before["pose"], start)
    assert away > 0.5
    # where it was (a state written at most 0.2 s before the kill), not at the start pose
    assert _dist(after["pose"], before["pose"]) < 0.5 * away, (after["pose"], before["pose"], start)
    assert after["distance_m"] >= 0.5 * before["distance_m"]
    assert after["collisions"] >= before["collisions"]
    # a clean stop ends the run: the next robot starts at the start pose
    robot.send_signal(signal.SIGTERM)
    assert robot.wait(10) == 0
    assert not simstate.state_path(sut.namespace, "robot").exists()
    sut.start("run", "robot")
    fresh = _replaced(sut, "robot", after["pid"], "a fresh robot")
    assert fresh["distance_m"] < 0.5 * before["distance_m"]


def test_a_killed_device_resumes_the_operators_route(make_system):
    sut = make_system()
    procs = sut.run_nodes()
    wait_for(
        lambda: sut.node("device")["operator"]["route_progress_m"] > 1.0,
        timeout_s=60,
        what="the operator 1 m along the route",
    )
    before = sut.node("device")
    procs["device"].send_signal(signal.SIGKILL)
    procs["device"].wait(10)
    sut.start("run", "device")
    after = _replaced(sut, "device", before["pid"], "a new device")
    op0, op1 = before["operator"], after["operator"]
    assert op1["laps"] == op0["laps"]
    assert op1["route_progress_m"] >= 0.5 * op0["route_progress_m"], (op0, op1)  # not back at 0


def test_a_bad_state_file_is_a_fresh_start_not_a_crash(make_system):
    sut = make_system()
    path = simstate.state_path(sut.namespace, "robot")
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    start = load_world(sut.config.robot.world).start_pose
    for text in (
        "{",
        json.dumps({"world": "course", "x": float("nan")}),
        json.dumps([1, 2]),
        json.dumps({"world": "elsewhere", "x": 1.0, "y": 1.0, "theta": 0.0}),
        "x" * 10000,
    ):
        path.write_text(text)
        proc = sut.start("run", "robot")
        r = wait_for(
            lambda: (s := sut.status())["nodes"]["robot"]["alive"] and s["nodes"]["robot"]["status"], what="robot up"
        )
        assert _dist(r["pose"], start) < 1e-9, text[:40]
        assert "ignored" in "\n".join(sut.outputs[proc.pid].lines)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0


def test_the_runtime_dir_must_be_private(tmp_path):
    shared = tmp_path / "shared"
    shared.mkdir(mode=0o777)
    shared.chmod(0o777)
    with pytest.raises(OSError, match="not a private directory"):
        simstate.runtime_dir({"RUNTIME_DIRECTORY": str(shared)})
    own = simstate.runtime_dir({"XDG_RUNTIME_DIR": str(tmp_path)})
    assert own == tmp_path / "ttc-assist" and (own.stat().st_mode & 0o777) == 0o700
    keeper = simstate.StateKeeper(own / "ns" / "robot.json")
    keeper.start()
    keeper.offer({"x": 1.0})
    keeper.write_now()
    assert keeper.load() == {"x": 1.0} and keeper.writes == 1
    keeper.clear()
    assert keeper.load() is None and not os.listdir(own / "ns")


def test_systemds_runtime_directory_may_be_a_symlink_to_the_private_one(tmp_path):
    """With DynamicUser=, systemd's $RUNTIME_DIRECTORY is a symlink into /run/private/."""
    real = tmp_path / "private" / "ttc-assist-robot"
    real.mkdir(parents=True, mode=0o700)
    real.chmod(0o700)
    link = tmp_path / "ttc-assist-robot"
    link.symlink_to(real)
    assert simstate.runtime_dir({"RUNTIME_DIRECTORY": str(link)}) == real
