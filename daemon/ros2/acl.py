"""The ROS 2 part of the Zenoh access control (extends :func:`daemon.net.acl.access_control`).

Two more identities under ``default_permission: "deny"``:

==========  ======================================================================================
role        may (ingress at the ACL-enforcing router)
==========  ======================================================================================
ros2        the bridge node: put the ROS keys it publishes (``cmd_vel``, force, diagnostics; scan,
            odometry and TF with ``ros2.source = "sim"``) and ``robot/scan``, ``robot/odom`` (source
            ros2); subscribe the ROS scan and odometry (source ros2) or ``robot/scan``,
            ``robot/odom`` (sim), and ``device/cmd_vel``, ``assist/force``; serve its status and
            config; its ``alive/ros2`` token; in rmw_zenoh mode its ``@ros2_lv/<domain>/**`` tokens
ros2_robot  the ROS 2 side (rmw_zenohd or zenoh-bridge-ros2dds as a client): put the ROS scan and
            odometry; subscribe ``cmd_vel``, force, diagnostics (and scan, odometry, TF with source
            sim); in rmw_zenoh mode tokens and graph queries under ``@ros2_lv/<domain>/**``
==========  ======================================================================================

So only the bridge may send the robot a ``cmd_vel`` and only the robot may feed the assist a scan.
The keys follow ``ros2.mode`` (:mod:`daemon.ros2.keys`); inbound rmw_zenoh keys end in ``/*`` (any
type hash), as the node subscribes to them.
"""

from __future__ import annotations

import copy

from daemon.net.acl import MESSAGES, NET_SUFFIX, _rule
from daemon.ros2 import keys
from daemon.ros2.params import TOPICS

ROS2_ROLES = ("ros2", "ros2_robot")
KEY_FIELDS = ("mode", "source", "domain_id", "bridge_namespace", *TOPICS)  # the [ros2] settings the keys follow


def ros_keys(r) -> dict[str, list[str]]:
    """The ROS keys by direction: ``to_robot`` (the bridge puts them) and ``from_robot``."""
    from daemon.ros2 import cdr  # here: its rosbags type stores would load with every CLI process

    def key(topic: str, ros_type: str) -> str:
        if r.mode != "rmw_zenoh":
            return keys.bridge_key(topic, r.bridge_namespace)
        return keys.topic_key(r.domain_id, topic, ros_type).rsplit("/", 1)[0] + "/*"

    sensors = [key(r.scan_topic, cdr.LASER_SCAN), key(r.odom_topic, cdr.ODOMETRY)]
    out = [
        key(r.cmd_vel_topic, cdr.TWIST),
        key(r.force_topic, cdr.WRENCH_STAMPED),
        key(r.diagnostics_topic, cdr.DIAGNOSTIC_ARRAY),
    ]
    if r.source == "sim":
        return {"to_robot": [*out, *sensors, key(r.tf_topic, cdr.TF_MESSAGE)], "from_robot": []}
    return {"to_robot": out, "from_robot": sensors}


def extend(section: dict, ns: str, r, subjects: dict[str, dict[str, list[str]]]) -> dict:
    """A copy of the ``access_control`` ``section`` with the ``ros2`` and ``ros2_robot`` roles;
    ``subjects`` maps each to its identity lists, e.g. ``{"ros2": {"usernames": ["ros2"]}}``."""
    unknown = sorted(set(subjects) - set(ROS2_ROLES))
    if unknown or not subjects:
        raise ValueError(f"roles must be among {', '.join(ROS2_ROLES)}; got {', '.join(unknown) or 'none'}")
    for role, ids in subjects.items():
        if not ids or not all(ids.values()):
            raise ValueError(f"{role}: no identity given (an empty subject matches every instance)")
    k = ros_keys(r)
    sim = r.source == "sim"
    own = ["robot/scan", "robot/odom"]
    lv = [f"@ros2_lv/{r.domain_id}/**"] if r.mode == "rmw_zenoh" else []
    rules = [
        _rule("ros2-put", ["put"], k["to_robot"] + ([] if sim else [f"{ns}/{s}" for s in own])),
        _rule(
            "ros2-subscribe",
            ["declare_subscriber"],
            k["from_robot"] + [f"{ns}/{s}" for s in ([*own] if sim else []) + ["device/cmd_vel", "assist/force"]],
        ),
        _rule(
            "ros2-serve",
            ["declare_queryable"],
            [f"{ns}/ros2/status", f"{ns}/ros2/config/**", f"{ns}/ros2/{NET_SUFFIX}"],
        ),
        _rule("ros2-reply", ["reply"], [f"{ns}/ros2/**"]),
        _rule("ros2-alive", ["liveliness_token"], [f"{ns}/alive/ros2", *lv]),
        _rule("ros2_robot-put", ["put"], k["from_robot"]),
        _rule("ros2_robot-subscribe", ["declare_subscriber"], k["to_robot"]),
        _rule("ros2_robot-graph", ["liveliness_token", "declare_liveliness_subscriber", "liveliness_query"], lv),
        _rule("deliver-ros2", MESSAGES, [*k["to_robot"], *k["from_robot"], *lv, f"{ns}/**"], flows=("egress",)),
    ]
    rules = [x for x in rules if x["key_exprs"]]
    ids = {x["id"] for x in rules}
    out = copy.deepcopy(section)
    out["rules"] += rules
    out["subjects"] += [
        {"id": role, **{kind: list(v) for kind, v in subjects[role].items()}} for role in ROS2_ROLES if role in subjects
    ]
    for role in ROS2_ROLES:
        if role in subjects:
            mine = [x for x in ids if x.startswith(f"{role}-")]
            out["policies"].append({"id": role, "rules": sorted(mine) + ["deliver-ros2"], "subjects": [role]})
    return out
