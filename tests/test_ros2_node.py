"""The ros2 bridge node on an in-memory network (the same node code the process runs), ticked by
hand: every relay, every zero Twist and every refusal below is exact."""

from __future__ import annotations

import math

import numpy as np
import pytest

from daemon import config as config_mod
from daemon.messages import AssistForce, CmdVel, Odom, Scan
from daemon.nodes.ros2 import Ros2Node
from daemon.ros2 import cdr
from daemon.ros2.cdr import TYPESTORE
from daemon.runtime.bus import InMemoryNetwork
from daemon.runtime.clock import ManualClock
from test_ros2_cdr import ros_scan

NS = "ttc/robot0"
T0 = 10**9


def make(*overrides):
    clock = ManualClock(T0)
    network = InMemoryNetwork(clock)
    cfg = config_mod.load(None, list(overrides))
    node = Ros2Node(cfg, network.bus(), clock)
    return network.bus(), clock, node, cfg  # the other bus: "the ROS 2 robot" and the system's nodes


def test_ros_scan_and_odometry_become_the_assist_inputs():
    robot, clock, node, cfg = make()
    scans = robot.latest(f"{NS}/robot/scan", admit=Scan.from_bytes)
    odoms = robot.latest(f"{NS}/robot/odom", admit=Odom.from_bytes)
    robot.put("scan", ros_scan([1.0, math.inf, 2.0]))
    robot.put("odom", cdr.odom_to_cdr(1.0, 2.0, 0.5, 0.3, 0.1, 7, "odom", "base_link"))
    clock.advance(1_000_000)
    node.relay(clock.now_ns(), 0.005)
    s, _ = scans.take()
    np.testing.assert_allclose(s.angles, [-1.0, 0.0])
    np.testing.assert_array_equal(s.ranges, [1.0, 2.0])
    assert s.t == clock.now_ns()  # stamped on arrival on this node's clock, not the ROS stamp
    assert (s.mount_x, s.mount_yaw) == (cfg.lrf.mount_x, cfg.lrf.mount_yaw)
    o, _ = odoms.take()
    assert (o.x, o.y, o.v, o.omega, o.collided) == (1.0, 2.0, 0.3, 0.1, False)
    assert o.theta == pytest.approx(0.5)


def test_a_malformed_ros_payload_is_counted_and_the_next_good_one_relayed():
    robot, clock, node, _ = make()
    scans = robot.latest(f"{NS}/robot/scan", admit=Scan.from_bytes)
    robot.put("scan", b"\x00\x01\x00\x00garbage")  # no exception reaches the publisher
    robot.put("scan", ros_scan([1.0, 1.0, math.nan]))  # stored
    robot.put("scan", ros_scan([0.5], inc=0.0) + b"")  # one beam: a valid single-beam scan
    robot.put("odom", b"junk")
    node.relay(clock.now_ns(), 0.005)
    s, _ = scans.take()
    np.testing.assert_array_equal(s.ranges, [0.5])
    st = node.status(clock.now_ns())["ros2"]["rejected"]
    assert st["scan"]["count"] == 1 and "LaserScan" in st["scan"]["last_error"]
    assert st["odom"]["count"] == 1 and "Odometry.<payload>" in st["odom"]["last_error"]


def test_cmd_vel_follows_the_device_and_is_zero_when_stale_or_stopped():
    robot, clock, node, cfg = make()
    twists = robot.latest("cmd_vel", admit=lambda p: cdr.cdr_to_twist(p))
    node.send_cmd(clock.now_ns(), 0.05)
    assert twists.take()[0] == (0.0, 0.0)  # nothing heard yet: zero
    node.relay(clock.now_ns(), 0.005)  # active
    robot.put(f"{NS}/device/cmd_vel", CmdVel(seq=1, t=clock.now_ns(), v=0.3, omega=-0.2).to_bytes())
    node.send_cmd(clock.now_ns(), 0.05)
    assert twists.take()[0] == (0.3, -0.2)
    clock.advance(int(cfg.timeouts.cmd_vel * 1e9) + 1)
    node.send_cmd(clock.now_ns(), 0.05)
    assert twists.take()[0] == (0.0, 0.0)  # stale: the ROS robot stops
    robot.put(f"{NS}/device/cmd_vel", CmdVel(seq=2, t=clock.now_ns(), v=0.3, omega=0.0).to_bytes())
    node.deactivate(clock.now_ns())
    assert twists.take()[0] == (0.0, 0.0)
    node.send_cmd(clock.now_ns(), 0.05)  # fresh command, but the node is stopped
    assert twists.take()[0] == (0.0, 0.0)


def test_assist_force_as_wrench_and_diagnostics():
    robot, clock, node, _ = make()
    wrench = robot.latest("ttc_assist/force", admit=lambda p: TYPESTORE.deserialize_cdr(p, cdr.WRENCH_STAMPED))
    diag = robot.latest("diagnostics", admit=lambda p: TYPESTORE.deserialize_cdr(p, cdr.DIAGNOSTIC_ARRAY))
    robot.put(
        f"{NS}/assist/force",
        AssistForce(
            seq=1, t=clock.now_ns(), f_v=-2.0, f_omega=0.5, case=1, ttc=1.5, state="ok", method="proposed", scan_t=0
        ).to_bytes(),
    )
    node.relay(clock.now_ns(), 0.005)
    w = wrench.take()[0].wrench
    assert (w.force.x, w.force.y) == (-2.0, 0.5)
    s = diag.take()[0].status[0]
    assert {kv.key: kv.value for kv in s.values}["case"] == "1" and s.level == cdr.DIAG.OK


def test_sim_source_publishes_scan_odometry_and_tf():
    robot, clock, node, cfg = make("ros2.source=sim", "ros2.bridge_namespace=lab")
    got = {k: robot.latest(f"lab/{k}") for k in ("scan", "odom", "tf")}
    angles = [-0.5 * math.radians(cfg.lrf.fov_deg), 0.0]  # the first beam and the middle one (1081 beams)
    robot.put(
        f"{NS}/robot/scan",
        Scan(seq=1, t=T0, angles=angles, ranges=[1.5, 2.5], mount_x=0.15, mount_y=0.0, mount_yaw=0.0).to_bytes(),
    )
    robot.put(
        f"{NS}/robot/odom", Odom(seq=1, t=T0, x=1.0, y=2.0, theta=0.3, v=0.2, omega=0.0, collided=False).to_bytes()
    )
    node.relay(clock.now_ns(), 0.005)
    m = TYPESTORE.deserialize_cdr(got["scan"].take()[0], cdr.LASER_SCAN)
    assert len(m.ranges) == cfg.lrf.beams and m.ranges[0] == 1.5 and m.ranges[(cfg.lrf.beams - 1) // 2] == 2.5
    assert np.isinf(m.ranges).sum() == cfg.lrf.beams - 2
    assert cdr.cdr_to_odom(got["odom"].take()[0])[:3] == pytest.approx((1.0, 2.0, 0.3))
    assert TYPESTORE.deserialize_cdr(got["tf"].take()[0], cdr.TF_MESSAGE).transforms[0].child_frame_id == "base_link"


@pytest.mark.parametrize(
    ("key", "value", "named"),
    [
        ("ros2.scan_topic", "scan topic", "ros2.scan_topic"),
        ("ros2.mode", "dds", "ros2.mode"),
        ("ros2.domain_id", "233", "ros2.domain_id"),
        ("ros2.cmd_rate_hz", "0", "ros2.cmd_rate_hz"),
    ],
)
def test_bad_ros2_settings_are_one_config_error(key, value, named):
    with pytest.raises(config_mod.ConfigError) as e:
        config_mod.load(None, [f"{key}={value}"])
    assert e.value.key == named


@pytest.mark.parametrize("source", ["ros2", "sim"])
def test_status_lists_the_bridge_when_it_runs_and_does_not_miss_it_otherwise(source):
    """``ttc-assist status`` (daemon.remote): the bridge's own status document decides. Without a
    bridge the three nodes are listed and needed; with one it is listed and needed too, and with
    ``source = ros2`` the simulated robot is not needed (the ROS 2 robot is the plant)."""
    from daemon.remote import format_status, listed, required

    _, clock, node, _ = make(f"ros2.source={source}")
    node.relay(clock.now_ns(), 0.005)
    doc = node.status(clock.now_ns())
    three = {"device", "robot", "assist"}
    assert listed(three, {}) == ["device", "robot", "assist"] and required(three, {}) == three
    docs, alive = {"ros2": doc}, {"device", "assist", "ros2"}
    assert listed(alive, docs) == ["device", "robot", "assist", "ros2"]
    assert required(alive, docs) == ({"device", "assist", "ros2"} | ({"robot"} if source == "sim" else set()))
    assert "ros2" in required({"ros2"}, {})  # alive but not answering its status: still needed
    row = {"alive": True, "fresh": True, "status": doc, "host": "h"}
    text = format_status({"namespace": NS, "healthy": True, "nodes": {"ros2": row}})
    assert f"bridge, source {source}, relayed scan 0" in text and "ROS payloads refused 0" in text
