"""CDR conversions: round trips through rosbags' own deserialiser, and hostile payloads."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from daemon.messages import MAX_ARRAY_LEN
from daemon.ros2 import cdr
from daemon.ros2.cdr import TYPESTORE, Ros2DecodeError

T_NS = 1_234_567_890_123


def rosbags(data: bytes, ros_type: str):
    """The library's own reading of our bytes (the reference: a ROS 2 node reads the same)."""
    assert data[:4] == b"\x00\x01\x00\x00"  # encapsulation header: CDR little endian
    return TYPESTORE.deserialize_cdr(data, ros_type)


def test_laserscan_round_trip_places_beams_on_the_grid():
    inc, a0, n = math.radians(0.25), -math.radians(135), 1081
    idx = np.array([0, 3, 540, 1080])
    angles, ranges = (a0 + inc * idx).astype(np.float32), np.array([0.5, 1.0, 2.5, 29.0], np.float32)
    data = cdr.scan_to_cdr(angles, ranges, T_NS, "laser", a0, inc, n, 0.02, 30.0, 0.025)
    m = rosbags(data, cdr.LASER_SCAN)
    assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (1234, 567_890_123, "laser")
    assert len(m.ranges) == n and m.angle_increment == pytest.approx(inc)
    assert m.angle_max == pytest.approx(a0 + (n - 1) * inc)
    np.testing.assert_array_equal(m.ranges[idx], ranges)
    assert np.isinf(np.delete(m.ranges, idx)).all()  # no return: +inf (REP 117)
    a, r = cdr.cdr_to_scan(data)
    np.testing.assert_allclose(a, angles, atol=1e-6)
    np.testing.assert_array_equal(r, ranges)


def ros_scan(ranges, angle_min=-1.0, inc=0.5, range_min=0.02, range_max=30.0) -> bytes:
    """A LaserScan as a ROS 2 driver sends it (CDR by rosbags): ``ranges`` (m) from ``angle_min``
    every ``inc`` (rad), valid between ``range_min`` and ``range_max`` (m)."""
    m = TYPESTORE.types[cdr.LASER_SCAN](
        header=cdr.header(5, "laser"),
        angle_min=angle_min,
        angle_max=angle_min + inc * (len(ranges) - 1),
        angle_increment=inc,
        time_increment=0.0,
        scan_time=0.025,
        range_min=range_min,
        range_max=range_max,
        ranges=np.asarray(ranges, np.float32),
        intensities=np.zeros(0, np.float32),
    )
    return bytes(TYPESTORE.serialize_cdr(m, cdr.LASER_SCAN))


def test_laserscan_inbound_keeps_only_valid_returns():
    a, r = cdr.cdr_to_scan(ros_scan([np.nan, 0.05, 1.0, np.inf, 20.0], range_min=0.1, range_max=10.0))
    np.testing.assert_array_equal(a, [0.0])
    np.testing.assert_array_equal(r, [1.0])


def test_odometry_and_tf_round_trip():
    data = cdr.odom_to_cdr(1.5, -2.0, 2.9, 0.3, -0.4, T_NS, "odom", "base_link")
    m = rosbags(data, cdr.ODOMETRY)
    assert (m.header.frame_id, m.child_frame_id) == ("odom", "base_link")
    assert (m.pose.pose.position.x, m.pose.pose.position.y) == (1.5, -2.0)
    assert m.twist.twist.linear.x == 0.3 and m.twist.twist.angular.z == -0.4
    assert cdr.cdr_to_odom(data) == pytest.approx((1.5, -2.0, 2.9, 0.3, -0.4))
    tf = rosbags(cdr.tf_to_cdr(1.5, -2.0, 2.9, T_NS, "odom", "base_link"), cdr.TF_MESSAGE).transforms
    assert len(tf) == 1 and (tf[0].header.frame_id, tf[0].child_frame_id) == ("odom", "base_link")
    q = tf[0].transform.rotation
    assert cdr.quaternion_yaw(q.x, q.y, q.z, q.w) == pytest.approx(2.9)
    assert (tf[0].transform.translation.x, tf[0].transform.translation.y) == (1.5, -2.0)


def test_twist_round_trip():
    data = cdr.twist_to_cdr(0.45, -0.7)
    m = rosbags(data, cdr.TWIST)
    assert (m.linear.x, m.linear.y, m.linear.z, m.angular.x, m.angular.y, m.angular.z) == (0.45, 0, 0, 0, 0, -0.7)
    assert cdr.cdr_to_twist(data) == (0.45, -0.7)


def test_wrench_and_diagnostics():
    w = rosbags(cdr.wrench_to_cdr(-3.0, 1.5, T_NS, "base_link"), cdr.WRENCH_STAMPED)
    assert (w.wrench.force.x, w.wrench.force.y, w.wrench.torque.z) == (-3.0, 1.5, 0.0)
    d = rosbags(
        cdr.diagnostics_to_cdr(2, 1.25, "stale", "proposed", -3.0, 1.5, T_NS, "ttc_assist/assist", "r0"),
        cdr.DIAGNOSTIC_ARRAY,
    )
    s = d.status[0]
    assert s.level == cdr.DIAG.STALE and s.name == "ttc_assist/assist"
    assert {kv.key: kv.value for kv in s.values}["case"] == "2"
    assert float({kv.key: kv.value for kv in s.values}["ttc_s"]) == 1.25


def _twist(**kw):
    v = TYPESTORE.types["geometry_msgs/msg/Vector3"]
    lin, ang = v(kw.get("lx", 0.0), kw.get("ly", 0.0), 0.0), v(0.0, 0.0, kw.get("az", 0.0))
    return bytes(TYPESTORE.serialize_cdr(TYPESTORE.types[cdr.TWIST](linear=lin, angular=ang), cdr.TWIST))


@pytest.mark.parametrize(
    ("data", "field"),
    [
        (_twist(lx=math.nan), "linear.x"),
        (_twist(az=math.inf), "angular.z"),
        (_twist(ly=0.2), "linear.y"),  # a planar robot cannot follow it: refused, not ignored
    ],
)
def test_twist_bad_fields_are_named(data, field):
    with pytest.raises(Ros2DecodeError) as e:
        cdr.cdr_to_twist(data)
    assert e.value.field == field and e.value.ros_type == cdr.TWIST


def test_odometry_bad_quaternion_is_named():
    data = bytearray(cdr.odom_to_cdr(0, 0, 0, 0, 0, 0, "odom", "base_link"))
    bad = cdr.TYPESTORE.deserialize_cdr(bytes(data), cdr.ODOMETRY)
    bad.pose.pose.orientation.w = 3.0
    with pytest.raises(Ros2DecodeError, match="unit quaternion"):
        cdr.cdr_to_odom(bytes(TYPESTORE.serialize_cdr(bad, cdr.ODOMETRY)))


def test_laserscan_bad_fields_are_named():
    ok = cdr.scan_to_cdr([0.0], [1.0], 0, "laser", -1.0, 0.5, 5, 0.1, 10.0, 0.1)
    for field, value in (("angle_increment", 0.0), ("range_max", math.nan), ("angle_min", math.inf)):
        m = TYPESTORE.deserialize_cdr(ok, cdr.LASER_SCAN)
        setattr(m, field, value)
        with pytest.raises(Ros2DecodeError) as e:
            cdr.cdr_to_scan(bytes(TYPESTORE.serialize_cdr(m, cdr.LASER_SCAN)))
        assert e.value.field == field


def test_malformed_payloads_give_one_error():
    good = cdr.scan_to_cdr([0.0], [1.0], 0, "laser", -1.0, 0.5, 5, 0.1, 10.0, 0.1)
    cases = [good[:k] for k in range(len(good))]  # every truncation
    cases += [
        b"\x00\x00\x00\x00" + good[4:],  # big-endian header
        good[:12] + b"\xff\xff\xff\x7f" + good[16:],  # a frame id claiming 2 GB
        b"\x00\x01\x00\x00" + b"\xff" * (cdr.MAX_CDR_BYTES[cdr.LASER_SCAN]),  # over the bound
        "not bytes",
    ]
    for data in cases:
        with pytest.raises(Ros2DecodeError):
            cdr.cdr_to_scan(data)


def test_too_many_beams_are_refused():
    with pytest.raises(Ros2DecodeError, match="ranges"):
        cdr.cdr_to_scan(ros_scan(np.ones(MAX_ARRAY_LEN + 1), angle_min=0.0, inc=1e-6))


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200), st.sampled_from([cdr.cdr_to_scan, cdr.cdr_to_odom, cdr.cdr_to_twist]))
def test_random_bytes_never_crash(tail, decoder):
    for data in (tail, cdr.CDR_LE + tail):
        try:
            decoder(data)
        except Ros2DecodeError:
            pass  # the one error; anything else fails the test
