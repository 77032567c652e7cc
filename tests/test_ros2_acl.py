"""The ROS 2 roles of the access control, enforced by a real Zenoh router (zenoh 1.x) with
user/password authentication: only the bridge may send the robot a cmd_vel, only the robot may
feed the bridge a scan; a valid user without the role is dropped."""

from __future__ import annotations

import json
import secrets
import threading

import pytest
import zenoh

from daemon import config as config_mod
from daemon.net import acl
from daemon.ros2 import acl as ros_acl
from daemon.ros2 import cdr, keys
from system import free_port_base, wait_for

NS = "ttc/acl0"
ROUNDS = 20


def _open(settings: dict):
    conf = zenoh.Config()
    for k, v in settings.items():
        conf.insert_json5(k, json.dumps(v))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


@pytest.fixture(params=["bridge", "rmw_zenoh"])
def net(request, tmp_path):
    r = config_mod.load(None, [f"ros2.mode={request.param}"]).ros2
    port = free_port_base(1)
    users = ["ros2", "ros2_robot", "monitor"]
    pw = {u: secrets.token_urlsafe(12) for u in users}
    (tmp_path / "users.txt").write_text("".join(f"{u}:{pw[u]}\n" for u in users))
    section = ros_acl.extend(
        acl.access_control(NS, {"monitor": {"usernames": ["monitor"]}}),
        NS,
        r,
        {"ros2": {"usernames": ["ros2"]}, "ros2_robot": {"usernames": ["ros2_robot"]}},
    )
    router = _open(
        {
            "mode": "router",
            "listen/endpoints": [f"tcp/127.0.0.1:{port}"],
            "connect/endpoints": [],
            "transport/auth/usrpwd/dictionary_file": str(tmp_path / "users.txt"),
            "access_control": section,
        }
    )
    sessions = {
        name: _open(
            {
                "mode": "client",
                "connect/endpoints": [f"tcp/127.0.0.1:{port}"],
                "transport/auth/usrpwd/user": u,
                "transport/auth/usrpwd/password": pw[u],
            }
        )
        for name, u in [(u, u) for u in users] + [("ros2_robot_b", "ros2_robot")]
    }
    yield r, sessions
    for s in sessions.values():
        s.close()
    router.close()


def _collect(session, key):
    got, lock = [], threading.Lock()

    def on_sample(sample):  # store only
        with lock:
            got.append(sample.payload.to_bytes())

    sub = session.declare_subscriber(key, on_sample)
    return got, sub


def _key(r, topic, ros_type):
    if r.mode == "rmw_zenoh":
        return keys.topic_key(r.domain_id, topic, ros_type)
    return keys.bridge_key(topic)


def _only_legit_arrives(dest, key, legit, foreign):
    """``foreign`` and ``legit`` put alternately on ``key``; when every legitimate sample has
    arrived, none of the foreign ones may have."""
    got, sub = _collect(dest, key)
    # the subscriber is declared through the router: wait until a legitimate put arrives
    wait_for(lambda: legit.put(key, b"legit-probe") or b"legit-probe" in got, what=f"{key} routed")
    for i in range(ROUNDS):
        foreign.put(key, b"foreign-%d" % i)
        legit.put(key, b"legit-%d" % i)
    wait_for(lambda: sum(p.startswith(b"legit-") and p != b"legit-probe" for p in got) >= ROUNDS, what="legit samples")
    assert not [p for p in got if p.startswith(b"foreign")]
    sub.undeclare()


def test_only_the_bridge_sends_cmd_vel(net):
    r, s = net
    key = _key(r, r.cmd_vel_topic, cdr.TWIST)
    _only_legit_arrives(s["ros2_robot"], key, legit=s["ros2"], foreign=s["monitor"])


def test_another_robot_session_cannot_forge_a_command(net):
    r, s = net  # a second session with the robot's identity (e.g. a compromised ROS node)
    _only_legit_arrives(
        s["ros2_robot"], _key(r, r.cmd_vel_topic, cdr.TWIST), legit=s["ros2"], foreign=s["ros2_robot_b"]
    )


def test_only_the_robot_feeds_the_scan(net):
    r, s = net
    key = _key(r, r.scan_topic, cdr.LASER_SCAN)
    sub_key = key.rsplit("/", 1)[0] + "/*" if r.mode == "rmw_zenoh" else key  # as the node subscribes
    got, sub = _collect(s["ros2"], sub_key)
    wait_for(lambda: s["ros2_robot"].put(key, b"legit-probe") or b"legit-probe" in got, what="scan routed")
    for i in range(ROUNDS):
        s["monitor"].put(key, b"foreign-%d" % i)
        s["ros2_robot"].put(key, b"legit-%d" % i)
    wait_for(lambda: sum(p.startswith(b"legit-") and p != b"legit-probe" for p in got) >= ROUNDS, what="scans")
    assert not [p for p in got if p.startswith(b"foreign")]
    sub.undeclare()


@pytest.mark.parametrize("net", ["rmw_zenoh"], indirect=True)  # bridge mode declares no tokens
def test_rmw_zenoh_graph_tokens_pass_for_the_roles_only(net):
    r, s = net
    info = keys.NodeInfo(r.domain_id, str(s["ros2"].zid()), "ttc_assist")
    token = s["ros2"].liveliness().declare_token(keys.node_token(info))
    stranger = s["monitor"].liveliness().declare_token(f"@ros2_lv/{r.domain_id}/ffff/0/0/NN/%/%/intruder")

    def seen():
        return [
            str(x.ok.key_expr)
            for x in s["ros2_robot"].liveliness().get(f"@ros2_lv/{r.domain_id}/**", timeout=2.0)
            if x.ok
        ]

    wait_for(lambda: keys.node_token(info) in seen(), what="the bridge's node token at the ROS side")
    assert not [t for t in seen() if t.endswith("/intruder")]
    token.undeclare()
    stranger.undeclare()


def test_bad_role_sets_are_refused():
    r = config_mod.load(None).ros2
    base = acl.access_control(NS, {"monitor": {"usernames": ["monitor"]}})
    with pytest.raises(ValueError, match="roles"):
        ros_acl.extend(base, NS, r, {"robot9": {"usernames": ["x"]}})
    with pytest.raises(ValueError, match="no identity"):
        ros_acl.extend(base, NS, r, {"ros2": {"usernames": []}})
