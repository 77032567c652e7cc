"""The ``[ros2]`` section: how the ``ros2`` bridge node meets ROS 2 (docs/ros2.md)."""

from __future__ import annotations

from dataclasses import dataclass

from daemon.params import ParamError, param
from daemon.ros2.keys import MAX_DOMAIN_ID, KeyFormatError, check_name

_AT_START = "the node declares its ROS keys, tokens and session once, at start"
TOPICS = ("scan_topic", "odom_topic", "cmd_vel_topic", "tf_topic", "force_topic", "diagnostics_topic")


@dataclass(frozen=True)
class Ros2Params:
    mode: str = param(
        "bridge",
        choices=("bridge", "rmw_zenoh"),
        startup_only=_AT_START,
        doc="bridge: zenoh-bridge-ros2dds keys (topic name, plain CDR); rmw_zenoh: native keys, liveliness tokens and attachments",
    )
    source: str = param(
        "ros2",
        choices=("ros2", "sim"),
        startup_only=_AT_START,
        doc="ros2: scan and odometry come from the ROS 2 robot (do not run the simulated robot); sim: the simulated robot's are published to ROS 2",
    )
    domain_id: int = param(0, lo=0, hi=MAX_DOMAIN_ID, startup_only=_AT_START, doc="ROS_DOMAIN_ID (rmw_zenoh mode)")
    bridge_namespace: str = param(
        "",
        startup_only=_AT_START,
        doc="the zenoh-bridge-ros2dds namespace prefix of the keys (bridge mode; empty: none)",
    )
    node_name: str = param(
        "ttc_assist", startup_only=_AT_START, doc="ROS node name in the liveliness tokens (rmw_zenoh mode)"
    )
    connect: list = param(
        [],
        startup_only=_AT_START,
        doc='extra Zenoh endpoints this node connects to, e.g. the ROS 2 router ["tcp/localhost:7447"]',
    )
    scan_topic: str = param("/scan", startup_only=_AT_START, doc="sensor_msgs/msg/LaserScan")
    odom_topic: str = param("/odom", startup_only=_AT_START, doc="nav_msgs/msg/Odometry")
    cmd_vel_topic: str = param("/cmd_vel", startup_only=_AT_START, doc="geometry_msgs/msg/Twist sent to the robot")
    tf_topic: str = param("/tf", startup_only=_AT_START, doc="tf2_msgs/msg/TFMessage (source = sim)")
    force_topic: str = param(
        "/ttc_assist/force",
        startup_only=_AT_START,
        doc="geometry_msgs/msg/WrenchStamped: force.x = f_v, force.y = f_omega (N)",
    )
    diagnostics_topic: str = param(
        "/diagnostics",
        startup_only=_AT_START,
        doc="diagnostic_msgs/msg/DiagnosticArray: the assist's state, case and TTC",
    )
    laser_frame: str = param("laser", startup_only=_AT_START, doc="frame_id of the published scans")
    base_frame: str = param("base_link", startup_only=_AT_START, doc="the robot's body frame")
    odom_frame: str = param("odom", startup_only=_AT_START, doc="the odometry frame")
    cmd_rate_hz: float = param(
        20.0,
        unit="Hz",
        lo=1.0,
        hi=200.0,
        startup_only=_AT_START,
        doc="Twist rate on cmd_vel (zero Twist while the device's command is stale)",
    )

    def validate(self) -> None:
        for name in (*TOPICS, "node_name"):
            try:
                check_name(getattr(self, name), name)
            except KeyFormatError as e:
                raise ParamError(f"ros2.{name}", str(e)) from None
        if self.node_name.strip("/") != self.node_name or "/" in self.node_name:
            raise ParamError("ros2.node_name", f"a node name has no '/', got {self.node_name!r}")
        if self.bridge_namespace:
            try:
                check_name(self.bridge_namespace, "bridge_namespace")
            except KeyFormatError as e:
                raise ParamError("ros2.bridge_namespace", str(e)) from None
        for frame in ("laser_frame", "base_frame", "odom_frame"):
            if not 0 < len(getattr(self, frame)) <= 64:
                raise ParamError(f"ros2.{frame}", "must be 1 to 64 characters")
        if not all(isinstance(e, str) and "/" in e for e in self.connect) or len(self.connect) > 16:
            raise ParamError("ros2.connect", 'at most 16 Zenoh endpoints like "tcp/host:7447"')
