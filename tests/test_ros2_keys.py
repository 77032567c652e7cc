"""Zenoh keys, liveliness tokens and attachments, byte-compared with the formats of rmw_zenoh's
docs/design.md / liveliness_utils.cpp and zenoh-bridge-ros2dds (docs/ros2.md)."""

from __future__ import annotations

import struct

import pytest
import xxhash

from daemon.ros2 import keys
from daemon.ros2.keys import KeyFormatError, NodeInfo, QoS

LASER_HASH = "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828"  # REP-2016, Jazzy
TWIST_HASH = "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
ZID = "8d4c0b0e6d1f2a3b9c0d1e2f3a4b5c6d"


def test_known_type_hashes():
    assert keys.type_hash("sensor_msgs/msg/LaserScan") == LASER_HASH
    assert keys.type_hash("geometry_msgs/msg/Twist") == TWIST_HASH


def test_bridge_keys():
    assert keys.bridge_key("/scan") == "scan"
    assert keys.bridge_key("/robot1/cmd_vel") == "robot1/cmd_vel"
    assert keys.bridge_key("/scan", namespace="lab/") == "lab/scan"


def test_rmw_zenoh_topic_keys():
    assert (
        keys.topic_key(0, "/scan", "sensor_msgs/msg/LaserScan")
        == f"0/scan/sensor_msgs::msg::dds_::LaserScan_/{LASER_HASH}"
    )
    assert keys.topic_key(42, "/robot1/cmd_vel", "geometry_msgs/msg/Twist") == (
        f"42/robot1/cmd_vel/geometry_msgs::msg::dds_::Twist_/{TWIST_HASH}"
    )


def test_liveliness_tokens():
    n = NodeInfo(domain=0, zid=ZID, name="ttc_assist")
    assert keys.node_token(n) == f"@ros2_lv/0/{ZID}/0/0/NN/%/%/ttc_assist"
    sub = keys.entity_token(
        n,
        12,
        keys.SUBSCRIBER,
        "/scan",
        "sensor_msgs/msg/LaserScan",
        QoS(reliability=keys.BEST_EFFORT, durability=keys.VOLATILE, depth=5),
    )
    assert (
        sub
        == f"@ros2_lv/0/{ZID}/0/12/MS/%/%/ttc_assist/%scan/sensor_msgs::msg::dds_::LaserScan_/{LASER_HASH}/2:2:,5:,:,:,,"
    )
    ns = NodeInfo(domain=3, zid="1f", name="bridge", namespace="/lab/r1", node_id=4)
    pub = keys.entity_token(ns, 5, keys.PUBLISHER, "/lab/r1/cmd_vel", "geometry_msgs/msg/Twist")
    assert (
        pub
        == f"@ros2_lv/3/1f/4/5/MP/%/%lab%r1/bridge/%lab%r1%cmd_vel/geometry_msgs::msg::dds_::Twist_/{TWIST_HASH}/:2:,10:,:,:,,"
    )


def test_qos_strings():
    assert keys.qos_key(keys.RMW_ZENOH_DEFAULT) == "::,:,:,:,,"
    # a talker's token in the notes: reliable, transient local, keep last 7
    assert keys.qos_key(QoS(durability=keys.TRANSIENT_LOCAL, depth=7)) == "::,7:,:,:,,"
    assert keys.qos_key(QoS(history=keys.KEEP_ALL)) == ":2:2,10:,:,:,,"


def test_gid_is_xxh3_128_low_then_high():
    token = keys.node_token(NodeInfo(0, ZID, "ttc_assist"))
    h = xxhash.xxh3_128(token.encode()).intdigest()
    assert keys.gid(token) == struct.pack("<QQ", h & (2**64 - 1), h >> 64)
    # the canonical XXH128 digest is the big-endian u128: the GID is its byte reversal
    assert keys.gid(token) == xxhash.xxh3_128(token.encode()).digest()[::-1]


def test_attachment_bytes():
    g = bytes(range(16))
    a = keys.attachment(7, 1_700_000_000_123_456_789, g)
    assert a == (b"\x07\x00\x00\x00\x00\x00\x00\x00" + (1_700_000_000_123_456_789).to_bytes(8, "little") + b"\x10" + g)
    assert keys.parse_attachment(a) == (7, 1_700_000_000_123_456_789, g)


@pytest.mark.parametrize("bad", [None, b"", bytes(32), bytes(34), bytes(16) + b"\x0f" + bytes(16)])
def test_bad_attachments_are_one_error(bad):
    with pytest.raises(KeyFormatError):
        keys.parse_attachment(bad)


@pytest.mark.parametrize(
    "call",
    [
        lambda: keys.bridge_key("/sc an"),
        lambda: keys.bridge_key("//scan"),
        lambda: keys.topic_key(233, "/scan", "sensor_msgs/msg/LaserScan"),
        lambda: keys.topic_key(0, "/scan/*", "sensor_msgs/msg/LaserScan"),
        lambda: keys.dds_type_name("LaserScan"),
        lambda: keys.node_token(NodeInfo(0, "XYZ", "n")),
        lambda: keys.entity_token(NodeInfo(0, ZID, "n"), 1, "SS", "/scan", "sensor_msgs/msg/LaserScan"),
    ],
)
def test_bad_names_are_refused(call):
    with pytest.raises(KeyFormatError):
        call()


def test_the_config_and_the_nodes_import_without_rosbags():
    """Every process loads the config (``[ros2]`` names are checked by daemon.ros2.keys) but only
    the ROS 2 bridge serialises CDR: rosbags' type stores (~0.1 CPU-s per process start) stay
    unloaded until a type hash or a CDR message is asked for."""
    import subprocess
    import sys

    code = (
        "import sys, daemon.config, daemon.cli, daemon.net.cli, daemon.nodes.device, daemon.nodes.robot,"
        " daemon.nodes.assist, daemon.supervisor;"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'rosbags'))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out
    assert keys.type_hash("sensor_msgs/msg/LaserScan") == LASER_HASH  # and loaded when asked for
