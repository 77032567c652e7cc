"""End to end over real processes: a plain Zenoh session plays "a ROS 2 robot" (it listens like
rmw_zenohd / zenoh-bridge-ros2dds, the ros2 node connects to it via ros2.connect), publishes CDR
LaserScan and Odometry, and receives CDR Twist, WrenchStamped and DiagnosticArray from the real
device, assist and ros2 processes.  The assist's force must react to an obstacle in that scan.
No ROS 2 installation here: the ROS side is these bytes, read by rosbags (docs/ros2.md)."""

from __future__ import annotations

import collections
import dataclasses
import math
import threading

import numpy as np
import pytest

from daemon.ros2 import cdr, keys
from daemon.ros2.cdr import TYPESTORE
from daemon.runtime.bus import ZenohBus
from system import DEADLINE_S, free_port_base, wait_for

BEAMS, FOV = 271, math.radians(270)
INC = FOV / (BEAMS - 1)
ANGLES = -0.5 * FOV + INC * np.arange(BEAMS)
FAR = np.full(BEAMS, 20.0, np.float32)  # nothing within the assist's range
# a wall 0.6 m ahead of the sensor across +-60 degrees
NEAR = np.where(np.abs(ANGLES) < math.radians(60), 0.6 / np.cos(ANGLES), 20.0).astype(np.float32)


class RosRobot:
    """The ROS 2 side: publishes scan/odometry at 40 Hz, keeps what it receives."""

    def __init__(self, cfg, port: int, mode: str, settings: dict | None = None):
        """Listens on ``port`` (like rmw_zenohd), or opens the session ``settings`` describe."""
        listen = {"listen": [f"tcp/127.0.0.1:{port}"], "connect": []}
        self.bus = ZenohBus({**dataclasses.asdict(cfg.zenoh), **(settings or listen)})
        self.s, self.mode = self.bus.session, mode
        self.info = keys.NodeInfo(domain=0, zid=self.bus.zid(), name="fake_robot")
        self.gid = keys.gid(keys.entity_token(self.info, 1, keys.PUBLISHER, "/scan", cdr.LASER_SCAN))
        self.ranges, self.seq = FAR, 0
        self.got = {k: collections.deque(maxlen=50) for k in ("cmd_vel", "force", "diag")}
        for name, topic, typ in (
            ("cmd_vel", "/cmd_vel", cdr.TWIST),
            ("force", "/ttc_assist/force", cdr.WRENCH_STAMPED),
            ("diag", "/diagnostics", cdr.DIAGNOSTIC_ARRAY),
        ):
            self.s.declare_subscriber(self.key(topic, typ), self._store(name, typ))
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def key(self, topic, typ):
        return keys.topic_key(0, topic, typ) if self.mode == "rmw_zenoh" else keys.bridge_key(topic)

    def _store(self, name, typ):
        def on_sample(sample):  # store only: (rosbags' reading, attachment bytes or None)
            att = sample.attachment
            self.got[name].append(
                (TYPESTORE.deserialize_cdr(sample.payload.to_bytes(), typ), None if att is None else att.to_bytes())
            )

        return on_sample

    def put(self, topic, typ, payload):
        self.seq += 1
        att = keys.attachment(self.seq, 0, self.gid) if self.mode == "rmw_zenoh" else None
        self.s.put(self.key(topic, typ), payload, attachment=att)

    def _run(self):
        while not self.stop.wait(0.025):
            m = TYPESTORE.types[cdr.LASER_SCAN](
                header=cdr.header(self.seq, "laser"),
                angle_min=float(ANGLES[0]),
                angle_max=float(ANGLES[-1]),
                angle_increment=INC,
                time_increment=0.0,
                scan_time=0.025,
                range_min=0.02,
                range_max=30.0,
                ranges=self.ranges,
                intensities=np.zeros(0, np.float32),
            )
            self.put("/scan", cdr.LASER_SCAN, bytes(TYPESTORE.serialize_cdr(m, cdr.LASER_SCAN)))
            self.put("/odom", cdr.ODOMETRY, cdr.odom_to_cdr(0.0, 0.0, 0.0, 0.25, 0.0, 0, "odom", "base_link"))

    def case(self):
        """(case, f_v, f_omega) of the newest diagnostics while the assist is ok (it runs on a
        fresh scan), else None."""
        if not self.got["diag"]:
            return None
        status = self.got["diag"][-1][0].status[0]
        kv = {x.key: x.value for x in status.values}
        ok = status.level == cdr.DIAG.OK
        return (int(kv["case"]), float(kv["f_v_N"]), float(kv["f_omega_N"])) if ok else None

    def close(self):
        self.stop.set()
        self.thread.join(1.0)
        self.bus.close()


@pytest.mark.parametrize("mode", ["bridge", "rmw_zenoh"])
def test_a_ros2_robot_is_driven_and_its_scan_moves_the_assist(make_system, mode):
    port = free_port_base(1)
    sut = make_system(
        "operator.intent=hold",
        "operator.hold_v=0.25",
        "operator.hold_omega=0.0",
        f"ros2.mode={mode}",
        f'ros2.connect=["tcp/127.0.0.1:{port}"]',
    )
    robot = RosRobot(sut.config, port, mode)
    try:
        for name in ("device", "assist", "ros2"):  # no simulated robot: the ROS 2 robot is the plant
            sut.start("run", name)
        drive_and_engage(robot)
        if mode == "rmw_zenoh":
            check_rmw_zenoh_graph(robot)
    finally:
        robot.close()


def test_up_ros2_runs_the_bridge_instead_of_the_simulated_robot(make_system):
    port = free_port_base(1)
    sut = make_system("operator.intent=hold", "operator.hold_v=0.25", f'ros2.connect=["tcp/127.0.0.1:{port}"]')
    robot = RosRobot(sut.config, port, "bridge")
    try:
        up = sut.start("up", "--ros2")
        wait_for(
            lambda: "all nodes ready" in sut.outputs[up.pid].text(), 2 * DEADLINE_S, what="up --ros2: all nodes ready"
        )
        nodes = sut.status()["nodes"]
        assert nodes["device"]["alive"] and nodes["assist"]["alive"] and not nodes["robot"]["alive"]
        assert nodes["ros2"]["alive"]
        drive_and_engage(robot)
        # the ROS 2 robot stands in for the simulated one: healthy without it, the bridge listed
        st = wait_for(lambda: (st := sut.status())["healthy"] and st, DEADLINE_S, what="status healthy")
        assert st["nodes"]["ros2"]["fresh"] and st["nodes"]["ros2"]["status"]["ros2"]["source"] == "ros2"
    finally:
        robot.close()


def drive_and_engage(robot):
    """The device drives the ROS robot; the assist works on its scan: no force in open space, a
    force once a wall is in the scan."""
    # the device drives the ROS robot: a forward Twist arrives on cmd_vel
    wait_for(
        lambda: any(t.linear.x > 0.05 for t, _ in robot.got["cmd_vel"]),
        2 * DEADLINE_S,
        what="a forward Twist on cmd_vel",
    )
    # open space: the assist runs on the ROS scan and applies no force
    wait_for(
        lambda: (c := robot.case()) is not None and c[0] == 0,
        2 * DEADLINE_S,
        what="assist ok on the ROS scan, case 0 in open space",
    )
    assert robot.case()[1:] == (0.0, 0.0)
    f = robot.got["force"][-1][0].wrench.force
    assert (f.x, f.y) == (0.0, 0.0)
    # a wall appears in the ROS scan: the assist engages and a force is applied
    robot.ranges = NEAR
    c = wait_for(
        lambda: (c := robot.case()) is not None and c[0] in (1, 2) and c,
        DEADLINE_S,
        what="the assist engaged by the wall in the ROS scan",
    )
    assert abs(c[1]) + abs(c[2]) > 0
    wait_for(
        lambda: any(abs(w.wrench.force.x) + abs(w.wrench.force.y) > 0 for w, _ in robot.got["force"]),
        DEADLINE_S,
        what="a non-zero WrenchStamped",
    )


def check_rmw_zenoh_graph(robot):
    """Tokens as ros2 node/topic list reads them; every sample carries the attachment whose GID
    is the XXH3-128 of its publisher's token."""
    tokens = [str(r.ok.key_expr) for r in robot.s.liveliness().get("@ros2_lv/0/**", timeout=5.0) if r.ok]
    nn = [t for t in tokens if "/NN/" in t and t.endswith("/ttc_assist")]
    assert len(nn) == 1, tokens
    zid = nn[0].split("/")[2]
    info = keys.NodeInfo(domain=0, zid=zid, name="ttc_assist")
    assert nn[0] == keys.node_token(info)
    mp = [t for t in tokens if t.startswith(f"@ros2_lv/0/{zid}/") and "/MP/" in t and "%cmd_vel/" in t]
    assert len(mp) == 1
    eid = int(mp[0].split("/")[4])
    assert mp[0] == keys.entity_token(info, eid, keys.PUBLISHER, "/cmd_vel", cdr.TWIST)
    ms = [t for t in tokens if f"/{zid}/" in t and "/MS/" in t and "%scan/" in t]
    assert len(ms) == 1 and keys.type_hash(cdr.LASER_SCAN) in ms[0]
    seqs = []
    for _, att in list(robot.got["cmd_vel"]):
        seq, ts, gid = keys.parse_attachment(att)
        assert gid == keys.gid(mp[0]) and ts > 0
        seqs.append(seq)
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)


def test_the_shipped_router_acl_drives_a_ros2_robot(make_system, tmp_path):
    """deploy/router-acl rendered for loopback: router, device, assist and the ros2 bridge from
    their shipped files, the ROS 2 side a client with the shipped ros2_robot credentials.  The
    device drives the ROS robot through the ACL, the assist works on its scan, and the monitor's
    remote status lists the bridge and is healthy without the simulated robot."""
    import json
    import secrets

    from daemon.net import acl, deploy
    from daemon.ros2 import acl as ros_acl

    sut = make_system("operator.intent=hold", "operator.hold_v=0.25", "operator.hold_omega=0.0")
    port, etc = sut.port_base, tmp_path
    passwords = {r: secrets.token_urlsafe(12) for r in (*acl.ROLES, *ros_acl.ROS2_ROLES)}
    site = deploy.Site(
        namespace=sut.namespace, router_host="127.0.0.1", router_port=port, etc=str(etc), passwords=passwords
    )
    deploy.write(deploy.render("router-acl", site), etc)
    sut.start("router", "--config", str(etc / "router.toml"))
    ep = f"tcp/127.0.0.1:{port}"
    client = {"mode": "client", "listen": [], "connect": [ep], "config_file": str(etc / "ros2_robot.json5")}
    robot = wait_for(lambda: RosRobot(sut.config, port, "bridge", client), 15, what="router accepting the ROS side")
    try:
        for name in ("device", "assist", "ros2"):
            sut.start("run", name, "--config", str(etc / f"{name}.toml"))
        drive_and_engage(robot)

        def healthy():
            proc = sut.cli("status", "--json", "--connect", ep, "--zenoh-config", str(etc / "monitor.json5"))
            return proc.returncode == 0 and json.loads(proc.stdout)

        st = wait_for(healthy, 2 * DEADLINE_S, interval_s=0.5, what="remote status healthy")
        assert st["nodes"]["ros2"]["alive"] and st["nodes"]["ros2"]["fresh"] and not st["nodes"]["robot"]["alive"]
    finally:
        robot.close()
