"""The ``ros2`` bridge node: the system's links as ROS 2 topics over Zenoh (docs/ros2.md).

``ros2.source = "ros2"`` (a ROS 2 robot is the plant; the simulated robot does not run): the
robot's ``LaserScan`` and ``Odometry`` become ``robot/scan`` and ``robot/odom`` (stamped on
arrival, on this node's clock, mounted at ``lrf.mount_*``), so the assist works on the real
laser.  ``ros2.source = "sim"``: the simulated robot's scan, odometry and pose are published as
``LaserScan``, ``Odometry`` and ``TFMessage``.  In both, the device's command goes to the robot
as ``Twist`` on ``cmd_vel`` at ``ros2.cmd_rate_hz`` -- a zero Twist whenever the command is
older than ``timeouts.cmd_vel`` and at a stop -- and the assist's force as ``WrenchStamped``
and a ``DiagnosticArray``.

Keys are those of ``ros2.mode`` (:mod:`daemon.ros2.keys`); in ``rmw_zenoh`` mode the node
declares its node, publisher and subscriber liveliness tokens and puts the attachment on every
sample.  Callbacks only decode and store; a refused ROS payload is counted and named in status
(``ros2.rejected``), never raised.
"""

from __future__ import annotations

import logging
import time

from daemon.messages import AssistForce, CmdVel, Odom, Scan
from daemon.nodes.base import REJECT_LOG_INTERVAL_NS, Node, Task
from daemon.ros2 import cdr, keys
from daemon.ros2.cdr import Ros2DecodeError
from robot_sim.lrf import beam_angles

log = logging.getLogger("ttc_assist")

RELAY_PERIOD_S = 0.005  # inbound/outbound relay poll (200 Hz; the scan is relayed within 5 ms)


class RosInbound:
    """Latest decoded value of one ROS topic; refused payloads are counted, never stored."""

    def __init__(self, bus, key: str, ros_type: str, decode):
        self.ros_type, self.decode = ros_type, decode
        self.rejected, self.logged, self.last_error = 0, 0, ""
        self.box = bus.latest(key, admit=self._admit)

    def _admit(self, payload: bytes):  # bus thread: decode and store only
        try:
            return self.decode(payload)
        except Ros2DecodeError as e:
            self.last_error = str(e)[:200]
        except Exception as e:  # noqa: BLE001 - one payload must never reach the callback
            self.last_error = f"{self.ros_type}: {type(e).__name__}: {e}"[:200]
        self.rejected += 1
        return None

    def take(self):
        return self.box.take()


class RosOutbound:
    """A ROS topic publisher: plain CDR (bridge) or CDR with the rmw_zenoh attachment."""

    def __init__(self, bus, key: str, gid: bytes | None):
        self.gid, self.seq = gid, 0
        if gid is None:
            self.pub = bus.publisher(key)
        else:  # rmw_zenoh: every sample carries (seq, source timestamp, GID)
            self.pub = bus.session.declare_publisher(key)  # lives as long as this object

    def put(self, payload: bytes, wall_ns: int) -> None:
        self.seq += 1
        if self.gid is None:
            self.pub.put(payload)
        else:
            self.pub.put(payload, attachment=keys.attachment(self.seq, wall_ns, self.gid))


class RosWire:
    """Keys and entities of one ROS 2 node in ``ros2.mode``."""

    def __init__(self, bus, r):
        self.bus, self.r = bus, r
        self.rmw = r.mode == "rmw_zenoh"
        self.tokens, self.entity_id = [], 0
        if self.rmw:
            self.info = keys.NodeInfo(domain=r.domain_id, zid=bus.zid(), name=r.node_name)
            self.tokens.append(bus.liveliness_token(keys.node_token(self.info)))

    def key(self, topic: str, ros_type: str, inbound: bool = False) -> str:
        if not self.rmw:
            return keys.bridge_key(topic, self.r.bridge_namespace)
        k = keys.topic_key(self.r.domain_id, topic, ros_type)
        return k.rsplit("/", 1)[0] + "/*" if inbound else k  # any type hash (Humble: TypeHashNotSupported)

    def _token(self, kind: str, topic: str, ros_type: str) -> str | None:
        if not self.rmw:
            return None
        self.entity_id += 1
        token = keys.entity_token(self.info, self.entity_id, kind, topic, ros_type)
        self.tokens.append(self.bus.liveliness_token(token))
        return token

    def outbound(self, topic: str, ros_type: str) -> RosOutbound:
        token = self._token(keys.PUBLISHER, topic, ros_type)
        return RosOutbound(self.bus, self.key(topic, ros_type), None if token is None else keys.gid(token))

    def inbound(self, topic: str, ros_type: str, decode) -> RosInbound:
        self._token(keys.SUBSCRIBER, topic, ros_type)
        return RosInbound(self.bus, self.key(topic, ros_type, inbound=True), ros_type, decode)


class Ros2Node(Node):
    name = "ros2"
    runtime_sections = ("timeouts",)

    def __init__(self, config, bus, clock):
        super().__init__(config, bus, clock)
        r = self.r = config.ros2
        self.wall_offset_ns = time.time_ns() - clock.now_ns()  # ROS stamps are wall (system) time
        self.wire = RosWire(bus, r)
        self.cmd_in = self.subscribe("device/cmd_vel", CmdVel)
        self.force_in = self.subscribe("assist/force", AssistForce)
        self.cmd_ros = self.wire.outbound(r.cmd_vel_topic, cdr.TWIST)
        self.force_ros = self.wire.outbound(r.force_topic, cdr.WRENCH_STAMPED)
        self.diag_ros = self.wire.outbound(r.diagnostics_topic, cdr.DIAGNOSTIC_ARRAY)
        self.seq = {"scan": 0, "odom": 0}
        self.relayed = {"scan": 0, "odom": 0, "force": 0, "cmd_vel": 0}
        self.inbound: dict[str, RosInbound] = {}
        self._reject_log_ns = -REJECT_LOG_INTERVAL_NS
        if r.source == "ros2":
            self.inbound["scan"] = self.wire.inbound(r.scan_topic, cdr.LASER_SCAN, cdr.cdr_to_scan)
            self.inbound["odom"] = self.wire.inbound(r.odom_topic, cdr.ODOMETRY, cdr.cdr_to_odom)
            self.scan_out = self.publisher("robot/scan")
            self.odom_out = self.publisher("robot/odom")
        else:
            self.scan_in = self.subscribe("robot/scan", Scan)
            self.odom_in = self.subscribe("robot/odom", Odom)
            self.scan_ros = self.wire.outbound(r.scan_topic, cdr.LASER_SCAN)
            self.odom_ros = self.wire.outbound(r.odom_topic, cdr.ODOMETRY)
            self.tf_ros = self.wire.outbound(r.tf_topic, cdr.TF_MESSAGE)
            grid = beam_angles(config.lrf)
            self.grid = (float(grid[0]), float(grid[1] - grid[0]) if len(grid) > 1 else 1.0, len(grid))

    def tasks(self) -> list[Task]:
        return [Task("relay", RELAY_PERIOD_S, self.relay), Task("cmd_vel", 1.0 / self.r.cmd_rate_hz, self.send_cmd)]

    def wall(self, t_ns: int) -> int:
        return max(0, t_ns + self.wall_offset_ns)

    # ---- tasks -------------------------------------------------------------------------------
    def relay(self, t_ns: int, dt: float) -> None:
        if self.state != "active":
            self.activate(t_ns)
        if self.r.source == "ros2":
            self.relay_inbound(t_ns)
        else:
            self.relay_sim(t_ns)
        f = self.force_in.poll()
        if f is not None:
            self.relayed["force"] += 1
            w = self.wall(t_ns)
            self.force_ros.put(cdr.wrench_to_cdr(f.f_v, f.f_omega, w, self.r.base_frame), w)
            self.diag_ros.put(
                cdr.diagnostics_to_cdr(
                    f.case, f.ttc, f.state, f.method, f.f_v, f.f_omega, w, f"{self.r.node_name}/assist", self.ns
                ),
                w,
            )
        self.log_rejections(t_ns)

    def relay_inbound(self, t_ns: int) -> None:
        """ROS 2 robot -> assist: stamped now, on this node's clock (the ROS stamp is another's)."""
        lrf = self.config.lrf
        got = self.inbound["scan"].take()
        if got is not None:
            (angles, ranges), _ = got
            self.seq["scan"] += 1
            self.relayed["scan"] += 1
            self.scan_out.put(
                Scan(
                    seq=self.seq["scan"],
                    t=t_ns,
                    angles=angles,
                    ranges=ranges,
                    mount_x=lrf.mount_x,
                    mount_y=lrf.mount_y,
                    mount_yaw=lrf.mount_yaw,
                ).to_bytes()
            )
        got = self.inbound["odom"].take()
        if got is not None:
            (x, y, theta, v, omega), _ = got
            self.seq["odom"] += 1
            self.relayed["odom"] += 1
            self.odom_out.put(
                Odom(seq=self.seq["odom"], t=t_ns, x=x, y=y, theta=theta, v=v, omega=omega, collided=False).to_bytes()
            )

    def relay_sim(self, t_ns: int) -> None:
        """Simulated robot -> ROS 2: LaserScan on the LRF's grid, Odometry and TF."""
        r, lrf, w = self.r, self.config.lrf, self.wall(t_ns)
        s = self.scan_in.poll()
        if s is not None:
            self.relayed["scan"] += 1
            self.scan_ros.put(
                cdr.scan_to_cdr(
                    s.angles, s.ranges, w, r.laser_frame, *self.grid, lrf.range_min, lrf.range_max, 1.0 / lrf.rate_hz
                ),
                w,
            )
        o = self.odom_in.poll()
        if o is not None:
            self.relayed["odom"] += 1
            self.odom_ros.put(cdr.odom_to_cdr(o.x, o.y, o.theta, o.v, o.omega, w, r.odom_frame, r.base_frame), w)
            self.tf_ros.put(cdr.tf_to_cdr(o.x, o.y, o.theta, w, r.odom_frame, r.base_frame), w)

    def send_cmd(self, t_ns: int, dt: float) -> None:
        """The device's command to the robot; zero when it is stale (the robot stops)."""
        self.cmd_in.poll()
        c = self.cmd_in.last
        fresh = c is not None and self.cmd_in.age_s(t_ns) <= self.config.timeouts.cmd_vel
        v, omega = (c.v, c.omega) if fresh and self.state == "active" else (0.0, 0.0)
        self.relayed["cmd_vel"] += 1
        self.cmd_ros.put(cdr.twist_to_cdr(v, omega), self.wall(t_ns))

    def deactivate(self, t_ns: int) -> None:
        """Stop the ROS 2 robot: a zero Twist now."""
        super().deactivate(t_ns)
        self.cmd_ros.put(cdr.twist_to_cdr(0.0, 0.0), self.wall(t_ns))

    # ---- status ------------------------------------------------------------------------------
    def log_rejections(self, t_ns: int) -> None:
        bad = {k: i for k, i in self.inbound.items() if i.rejected > i.logged}
        if bad and t_ns - self._reject_log_ns >= REJECT_LOG_INTERVAL_NS:
            self._reject_log_ns = t_ns
            for k, i in bad.items():
                i.logged = i.rejected
                log.warning("ros2 %s: %d payloads refused, last: %s", k, i.rejected, i.last_error)

    def node_status(self, now_ns: int) -> dict:
        return {
            "ros2": {
                "mode": self.r.mode,
                "source": self.r.source,
                "relayed": dict(self.relayed),
                "rejected": {k: {"count": i.rejected, "last_error": i.last_error} for k, i in self.inbound.items()},
                "tokens": len(self.wire.tokens),
            }
        }

    def summary(self) -> str:
        return f"{self.state}: {self.r.mode}, source {self.r.source}, scans {self.relayed['scan']}"
