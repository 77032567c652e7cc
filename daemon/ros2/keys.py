"""Where a ROS 2 topic lives on Zenoh, in the two ways ROS 2 meets Zenoh (docs/ros2.md).

(a) zenoh-bridge-ros2dds: the key is the ROS name without its leading ``/`` (optionally under
    the bridge's namespace); the payload is plain CDR; no attachment.

(b) rmw_zenoh (following ros2/rmw_zenoh ``docs/design.md`` and ``liveliness_utils.cpp``):

    * topic key ``<domain>/<name without leading and trailing />/<DDS type>/<type hash>``,
      the DDS type of ``pkg/msg/Name`` being ``pkg::msg::dds_::Name_`` and the type hash the
      REP-2016 ``RIHS01_<sha256 hex>`` (``rosbags`` computes it);
    * liveliness tokens ``@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP|MS>/<enclave>/
      <namespace>/<node>[/<topic>/<type>/<hash>/<qos>]`` with ``/`` in names mangled to ``%``
      (so an empty namespace or enclave ``/`` is ``%``);
    * the entity GID: XXH3-128 of the token, the low 64 bits then the high 64 bits, each
      little endian;
    * the attachment of every sample: int64 sequence number, int64 source timestamp (ns), both
      little endian, then the GID as a zenoh-ext serialised byte sequence (its LEB128 length
      0x10, then the 16 bytes): 33 bytes.
"""

from __future__ import annotations

import dataclasses
import re
import struct

import xxhash

ADMIN_SPACE = "@ros2_lv"
NODE, PUBLISHER, SUBSCRIBER = "NN", "MP", "MS"
GID_LEN = 16
ATTACHMENT = struct.Struct("<qqB")  # sequence number, source timestamp, GID length (LEB128 16 = 0x10)
ATTACHMENT_LEN = ATTACHMENT.size + GID_LEN
MAX_DOMAIN_ID = 232  # ROS_DOMAIN_ID range of REP/ROS 2 docs
_NAME = re.compile(r"^/?[A-Za-z_~][A-Za-z0-9_/~]*$")
_TYPE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(msg)/([A-Za-z][A-Za-z0-9_]*)$")

# QoS enum values of rmw/types.h
RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST, KEEP_ALL = 1, 2


class KeyFormatError(ValueError):
    """A name that cannot be mapped to a Zenoh key."""


def check_name(name: str, what: str = "topic") -> str:
    """A ROS name (``/scan``, ``robot1/odom``): letters, digits, ``_``, ``/``, ``~``; no ``//``."""
    if not isinstance(name, str) or not _NAME.match(name) or "//" in name or len(name) > 255:
        raise KeyFormatError(f"{what} {name!r} is not a valid ROS name")
    return name


def bridge_key(topic: str, namespace: str = "") -> str:
    """(a) zenoh-bridge-ros2dds: ``/scan`` -> ``scan`` (``<namespace>/scan`` with a namespace)."""
    key = check_name(topic).strip("/")
    return f"{namespace.strip('/')}/{key}" if namespace.strip("/") else key


def dds_type_name(ros_type: str) -> str:
    """``sensor_msgs/msg/LaserScan`` -> ``sensor_msgs::msg::dds_::LaserScan_``."""
    m = _TYPE.match(ros_type)
    if not m:
        raise KeyFormatError(f"type {ros_type!r} is not pkg/msg/Name")
    return f"{m[1]}::{m[2]}::dds_::{m[3]}_"


def type_hash(ros_type: str) -> str:
    """REP-2016 type hash ``RIHS01_<64 hex>`` (from the Jazzy definitions in ``rosbags``)."""
    from daemon.ros2.cdr import TYPESTORE  # imported here: rosbags' type stores cost every process ~0.1 CPU-s

    return TYPESTORE.hash_rihs01(ros_type)


def topic_key(domain: int, topic: str, ros_type: str) -> str:
    """(b) rmw_zenoh: ``0/scan/sensor_msgs::msg::dds_::LaserScan_/RIHS01_...``."""
    if not (isinstance(domain, int) and 0 <= domain <= MAX_DOMAIN_ID):
        raise KeyFormatError(f"domain id {domain!r} is not in [0, {MAX_DOMAIN_ID}]")
    return f"{domain}/{check_name(topic).strip('/')}/{dds_type_name(ros_type)}/{type_hash(ros_type)}"


def mangle(name: str) -> str:
    """``/`` -> ``%`` (``/`` alone, the empty namespace, becomes ``%``)."""
    return name.replace("/", "%")


@dataclasses.dataclass(frozen=True)
class QoS:
    """The QoS part of a liveliness token; only reliability, durability and history are used
    here (deadline, lifespan and liveliness stay at rmw_zenoh's defaults)."""

    reliability: int = RELIABLE
    durability: int = VOLATILE
    history: int = KEEP_LAST
    depth: int = 10


# rmw_zenoh's own default profile (qos.cpp): a component equal to it is written as empty
RMW_ZENOH_DEFAULT = QoS(reliability=RELIABLE, durability=TRANSIENT_LOCAL, history=KEEP_LAST, depth=42)


def qos_key(q: QoS) -> str:
    """``<rel>:<dur>:<hist>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:<liveliness>,<s>,<ns>``,
    each component empty when it equals rmw_zenoh's default."""
    d = RMW_ZENOH_DEFAULT

    def part(v, default):
        return "" if v == default else str(v)

    return (
        f"{part(q.reliability, d.reliability)}:{part(q.durability, d.durability)}:"
        f"{part(q.history, d.history)},{part(q.depth, d.depth)}:,:,:,,"
    )


@dataclasses.dataclass(frozen=True)
class NodeInfo:
    domain: int
    zid: str  # the Zenoh session id, as zenoh prints it (hex)
    name: str
    namespace: str = "/"
    enclave: str = "/"
    node_id: int = 0


def node_token(n: NodeInfo) -> str:
    """``@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<node>``."""
    return _token(n, n.node_id, NODE)


def entity_token(n: NodeInfo, entity_id: int, kind: str, topic: str, ros_type: str, qos: QoS = QoS()) -> str:
    """A publisher (``MP``) or subscriber (``MS``) token of node ``n``."""
    if kind not in (PUBLISHER, SUBSCRIBER):
        raise KeyFormatError(f"entity kind {kind!r} is not {PUBLISHER} or {SUBSCRIBER}")
    topic_part = "/".join((mangle(check_name(topic)), dds_type_name(ros_type), type_hash(ros_type), qos_key(qos)))
    return f"{_token(n, entity_id, kind)}/{topic_part}"


def _token(n: NodeInfo, entity_id: int, kind: str) -> str:
    if not re.fullmatch(r"[0-9a-f]{1,32}", n.zid):
        raise KeyFormatError(f"zenoh id {n.zid!r} is not 1 to 32 lower-case hex digits")
    parts = (
        ADMIN_SPACE,
        str(n.domain),
        n.zid,
        str(n.node_id),
        str(entity_id),
        kind,
        mangle(n.enclave),
        mangle(n.namespace),
        mangle(check_name(n.name, "node")),
    )
    return "/".join(parts)


def gid(token: str) -> bytes:
    """The entity's 16-byte GID: XXH3-128 of its liveliness token, low then high 64 bits, LE."""
    h = xxhash.xxh3_128_intdigest(token.encode())
    return (h & (2**64 - 1)).to_bytes(8, "little") + (h >> 64).to_bytes(8, "little")


def attachment(seq: int, source_ns: int, source_gid: bytes) -> bytes:
    """The 33-byte attachment rmw_zenoh subscribers require on every sample."""
    if len(source_gid) != GID_LEN:
        raise KeyFormatError(f"GID must be {GID_LEN} bytes, got {len(source_gid)}")
    return ATTACHMENT.pack(seq, source_ns, GID_LEN) + bytes(source_gid)


def parse_attachment(data) -> tuple[int, int, bytes]:
    """(sequence number, source timestamp ns, GID) of an rmw_zenoh attachment; KeyFormatError on
    anything but the 33-byte layout."""
    if data is None:
        raise KeyFormatError("attachment missing (rmw_zenoh samples carry one)")
    data = bytes(data)
    if len(data) != ATTACHMENT_LEN:
        raise KeyFormatError(f"attachment is {len(data)} bytes, expected {ATTACHMENT_LEN}")
    seq, ts, n = ATTACHMENT.unpack_from(data)
    if n != GID_LEN:
        raise KeyFormatError(f"attachment GID length byte is {n}, expected {GID_LEN}")
    return seq, ts, data[ATTACHMENT.size :]
