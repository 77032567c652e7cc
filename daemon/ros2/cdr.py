"""The project's messages as ROS 2 messages, serialised as CDR by ``rosbags``.

Encoding (``*_to_cdr``) takes the values and the stamp (ns) as arguments and returns the CDR
bytes with their 4-byte encapsulation header.  Decoding (``cdr_to_*``) checks the payload's
size and header before ``rosbags`` parses it, turns any parser failure into one
:class:`Ros2DecodeError` naming the ROS type, then checks each field it uses (finite, in range)
and raises :class:`Ros2DecodeError` naming that field.  It never raises anything else.

Mapping choices (docs/ros2.md):

* Scan <-> LaserScan: a LaserScan is a uniform angular grid; beams without a return are
  ``+inf`` (REP 117).  Outbound, the returned beams are placed on the LRF's grid; inbound, the
  beams with a finite range in ``[range_min, range_max]`` (and > 0) become the Scan.
* Odom <-> Odometry: planar pose (x, y, yaw as a z-rotation quaternion) and body twist
  (linear.x, angular.z).  Inbound, the quaternion must be near unit length; yaw is its heading.
* CmdVel <-> Twist: linear.x = v (m/s), angular.z = omega (rad/s); other components must be 0.
* AssistForce -> WrenchStamped: force.x = f_v, force.y = f_omega (both N, the device's two
  axes), torque zero.  AssistForce -> DiagnosticArray: one status with the case, TTC, state.
"""

from __future__ import annotations

import math

import numpy as np
from rosbags.typesys import Stores, get_typestore

from daemon.messages import MAX_ARRAY_LEN

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
T = TYPESTORE.types

LASER_SCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TWIST = "geometry_msgs/msg/Twist"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
TYPES = (LASER_SCAN, ODOMETRY, TF_MESSAGE, TWIST, WRENCH_STAMPED, DIAGNOSTIC_ARRAY)

CDR_LE = b"\x00\x01\x00\x00"  # encapsulation header: plain CDR, little endian
MAX_FRAME_ID = 256  # bytes of a frame id
# the largest payload accepted per type: a LaserScan of MAX_ARRAY_LEN ranges and as many
# intensities; the fixed-size types are small
MAX_CDR_BYTES = {
    LASER_SCAN: 8 * MAX_ARRAY_LEN + 4096,
    ODOMETRY: 4096,
    TWIST: 4 + 48,
}
QUAT_TOLERANCE = 1e-3  # | |q| - 1 | allowed on an inbound orientation
TWIST_TOLERANCE = 1e-9  # components a planar robot cannot follow must be this close to 0


class Ros2DecodeError(ValueError):
    """A ROS 2 payload was rejected; ``field`` names the offending field (or ``<payload>``)."""

    def __init__(self, ros_type: str, field: str, reason: str):
        super().__init__(f"{ros_type}.{field}: {reason}")
        self.ros_type, self.field, self.reason = ros_type, field, reason


# --------------------------------------------------------------------------- helpers
def stamp(t_ns: int):
    """builtin_interfaces/Time of ``t_ns`` (>= 0)."""
    sec, nanosec = divmod(int(t_ns), 1_000_000_000)
    return T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def header(t_ns: int, frame_id: str):
    return T["std_msgs/msg/Header"](stamp=stamp(t_ns), frame_id=frame_id)


def yaw_quaternion(theta: float):
    """Rotation by ``theta`` about z: (x, y, z, w) = (0, 0, sin(theta/2), cos(theta/2))."""
    return T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(0.5 * theta), w=math.cos(0.5 * theta))


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    """Heading of a rotation: atan2(2(wz + xy), 1 - 2(y^2 + z^2))."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _vec(x: float = 0.0, y: float = 0.0, z: float = 0.0):
    return T["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))


def _encode(msg, ros_type: str) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(msg, ros_type))


def decode(data, ros_type: str):
    """The ``rosbags`` message in ``data`` (CDR, little endian), size and header checked first."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise Ros2DecodeError(ros_type, "<payload>", f"expected bytes, got {type(data).__name__}")
    data = bytes(data)
    bound = MAX_CDR_BYTES.get(ros_type, 65536)
    if len(data) > bound:
        raise Ros2DecodeError(ros_type, "<payload>", f"{len(data)} bytes exceeds the bound of {bound}")
    if data[:4] != CDR_LE:
        raise Ros2DecodeError(
            ros_type,
            "<payload>",
            f"encapsulation header {data[:4].hex() or 'missing'}, expected {CDR_LE.hex()} (CDR little endian)",
        )
    try:
        return TYPESTORE.deserialize_cdr(data, ros_type)
    except Exception as e:  # noqa: BLE001 - the parser raises many types on bad input: one error
        raise Ros2DecodeError(
            ros_type, "<payload>", f"not a valid CDR {ros_type} ({type(e).__name__}: {e})"[:300]
        ) from None


def _finite(ros_type: str, field: str, v: float) -> float:
    v = float(v)
    if not math.isfinite(v):
        raise Ros2DecodeError(ros_type, field, f"must be finite, got {v}")
    return v


# --------------------------------------------------------------------------- LaserScan
def scan_to_cdr(
    angles,
    ranges,
    t_ns: int,
    frame_id: str,
    angle_min: float,
    angle_increment: float,
    beams: int,
    range_min: float,
    range_max: float,
    scan_time: float,
) -> bytes:
    """A LaserScan on the grid ``angle_min + i * angle_increment`` (i < beams) holding the
    returned beams (``angles``, ``ranges``); the other beams are +inf (no return)."""
    out = np.full(beams, np.inf, np.float32)
    idx = np.rint((np.asarray(angles, float) - angle_min) / angle_increment).astype(np.int64)
    ok = (idx >= 0) & (idx < beams)
    out[idx[ok]] = np.asarray(ranges, np.float32)[ok]
    msg = T[LASER_SCAN](
        header=header(t_ns, frame_id),
        angle_min=float(angle_min),
        angle_max=float(angle_min + (beams - 1) * angle_increment),
        angle_increment=float(angle_increment),
        time_increment=0.0,
        scan_time=float(scan_time),
        range_min=float(range_min),
        range_max=float(range_max),
        ranges=out,
        intensities=np.zeros(0, np.float32),
    )
    return _encode(msg, LASER_SCAN)


def cdr_to_scan(data) -> tuple[np.ndarray, np.ndarray]:
    """(angles, ranges) of the beams with a valid return in a CDR LaserScan, float32."""
    m = decode(data, LASER_SCAN)
    a0 = _finite(LASER_SCAN, "angle_min", m.angle_min)
    inc = _finite(LASER_SCAN, "angle_increment", m.angle_increment)
    lo = _finite(LASER_SCAN, "range_min", m.range_min)
    hi = float(m.range_max)
    if math.isnan(hi) or hi <= max(lo, 0.0):
        raise Ros2DecodeError(LASER_SCAN, "range_max", f"must be > range_min ({lo}) and > 0, got {hi}")
    n = len(m.ranges)
    if n > MAX_ARRAY_LEN:
        raise Ros2DecodeError(LASER_SCAN, "ranges", f"length {n} exceeds {MAX_ARRAY_LEN}")
    if n > 1 and not (inc != 0.0 and abs(inc) * (n - 1) <= 2 * math.pi + 1e-6):
        raise Ros2DecodeError(
            LASER_SCAN, "angle_increment", f"{inc} rad over {n} beams is not a scan of at most one turn"
        )
    if not math.isfinite(a0 + inc * max(n - 1, 0)):
        raise Ros2DecodeError(LASER_SCAN, "angle_min", "beam angles must be finite")
    r = np.asarray(m.ranges, np.float32)
    with np.errstate(invalid="ignore"):
        keep = np.isfinite(r) & (r >= lo) & (r <= hi) & (r > 0)
    angles = (a0 + inc * np.arange(n))[keep].astype(np.float32)
    return angles, r[keep]


# --------------------------------------------------------------------------- Odometry, TF
def odom_to_cdr(
    x: float, y: float, theta: float, v: float, omega: float, t_ns: int, odom_frame: str, base_frame: str
) -> bytes:
    msg = T[ODOMETRY](
        header=header(t_ns, odom_frame),
        child_frame_id=base_frame,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0), orientation=yaw_quaternion(theta)
            ),
            covariance=np.zeros(36),
        ),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T[TWIST](linear=_vec(v), angular=_vec(z=omega)), covariance=np.zeros(36)
        ),
    )
    return _encode(msg, ODOMETRY)


def cdr_to_odom(data) -> tuple[float, float, float, float, float]:
    """(x, y, theta, v, omega) of a CDR Odometry."""
    m = decode(data, ODOMETRY)
    p, q, tw = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
    x, y = _finite(ODOMETRY, "pose.pose.position.x", p.x), _finite(ODOMETRY, "pose.pose.position.y", p.y)
    qs = [_finite(ODOMETRY, f"pose.pose.orientation.{k}", getattr(q, k)) for k in "xyzw"]
    norm = math.sqrt(sum(c * c for c in qs))
    if abs(norm - 1.0) > QUAT_TOLERANCE:
        raise Ros2DecodeError(ODOMETRY, "pose.pose.orientation", f"must be a unit quaternion, |q| = {norm:.6g}")
    v = _finite(ODOMETRY, "twist.twist.linear.x", tw.linear.x)
    omega = _finite(ODOMETRY, "twist.twist.angular.z", tw.angular.z)
    return x, y, quaternion_yaw(*qs), v, omega


def tf_to_cdr(x: float, y: float, theta: float, t_ns: int, odom_frame: str, base_frame: str) -> bytes:
    """A TFMessage with the one transform odom_frame -> base_frame."""
    tf = T["geometry_msgs/msg/TransformStamped"](
        header=header(t_ns, odom_frame),
        child_frame_id=base_frame,
        transform=T["geometry_msgs/msg/Transform"](translation=_vec(x, y), rotation=yaw_quaternion(theta)),
    )
    return _encode(T[TF_MESSAGE](transforms=[tf]), TF_MESSAGE)


# --------------------------------------------------------------------------- Twist
def twist_to_cdr(v: float, omega: float) -> bytes:
    return _encode(T[TWIST](linear=_vec(v), angular=_vec(z=omega)), TWIST)


def cdr_to_twist(data) -> tuple[float, float]:
    """(v, omega) of a CDR Twist; the components a planar robot cannot follow must be 0."""
    m = decode(data, TWIST)
    for name in ("linear.y", "linear.z", "angular.x", "angular.y"):
        part, comp = name.split(".")
        c = _finite(TWIST, name, getattr(getattr(m, part), comp))
        if abs(c) > TWIST_TOLERANCE:
            raise Ros2DecodeError(TWIST, name, f"must be 0 for a planar robot, got {c}")
    return _finite(TWIST, "linear.x", m.linear.x), _finite(TWIST, "angular.z", m.angular.z)


# --------------------------------------------------------------------------- assist force
def wrench_to_cdr(f_v: float, f_omega: float, t_ns: int, frame_id: str) -> bytes:
    """force.x = f_v, force.y = f_omega (N, the device's two axes); torque zero."""
    msg = T[WRENCH_STAMPED](
        header=header(t_ns, frame_id), wrench=T["geometry_msgs/msg/Wrench"](force=_vec(f_v, f_omega), torque=_vec())
    )
    return _encode(msg, WRENCH_STAMPED)


DIAG = T["diagnostic_msgs/msg/DiagnosticStatus"]
LEVELS = {"ok": DIAG.OK, "stale": DIAG.STALE, "off": DIAG.WARN}


def diagnostics_to_cdr(
    case: int, ttc: float, state: str, method: str, f_v: float, f_omega: float, t_ns: int, name: str, hardware_id: str
) -> bytes:
    """One DiagnosticStatus: level from the assist's state, its case, TTC and force as values."""
    kv = T["diagnostic_msgs/msg/KeyValue"]
    values = [
        kv(key="case", value=str(int(case))),
        kv(key="ttc_s", value=repr(float(ttc))),
        kv(key="method", value=method),
        kv(key="f_v_N", value=repr(float(f_v))),
        kv(key="f_omega_N", value=repr(float(f_omega))),
    ]
    status = DIAG(
        level=LEVELS[state],
        name=name,
        message=f"assist {state}, case {int(case)}",
        hardware_id=hardware_id,
        values=values,
    )
    return _encode(T[DIAGNOSTIC_ARRAY](header=header(t_ns, ""), status=[status]), DIAGNOSTIC_ARRAY)
