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


# ---- the shipped deployment (daemon/net/deploy.py) ------------------------------------------
@pytest.mark.parametrize(
    "overrides", [[], ["ros2.source=sim"], ["ros2.bridge_namespace=lab1", "ros2.scan_topic=/front/scan"]]
)
def test_the_shipped_acl_allows_what_the_ros2_node_declares_and_no_other_node_keys(overrides):
    """The bridge node on a recording in-memory bus (bridge mode: rmw_zenoh publishers need a
    real session, see the router tests above): every key it declares is allowed to the ros2
    role of ``deploy.acl_section`` (the generator of deploy/router-acl), none of the device's or
    the assist's; the ROS robot may put the scan only with source ros2."""
    from daemon.net import deploy
    from daemon.runtime.host import node_class
    from test_net_configs import RecordingBus, _allowed

    cfg = config_mod.load(None, overrides)
    ns, r = cfg.system.namespace, cfg.ros2
    bus = RecordingBus()
    node_class("ros2")(cfg, bus, bus.network.clock)
    section = deploy.acl_section(ns, "usernames", r)
    assert {s["id"] for s in section["subjects"]} >= {"ros2", "ros2_robot"}
    for kind, message in (("put", "put"), ("subscribe", "declare_subscriber"), ("queryable", "declare_queryable")):
        for key in bus.declared[kind]:
            assert _allowed(section, "ros2", message, key), (message, key)
            assert not _allowed(section, "monitor", message, key), (message, key)
    assert _allowed(section, "ros2", "liveliness_token", f"{ns}/alive/ros2")
    for key in ("device/cmd_vel", "assist/force", "device/state"):
        assert not _allowed(section, "ros2", "put", f"{ns}/{key}"), key
    scan = keys.bridge_key(r.scan_topic, r.bridge_namespace)
    cmd = keys.bridge_key(r.cmd_vel_topic, r.bridge_namespace)
    assert _allowed(section, "ros2", "put", cmd) and not _allowed(section, "ros2_robot", "put", cmd)
    assert _allowed(section, "ros2_robot", "declare_subscriber", cmd)
    assert _allowed(section, "ros2_robot", "put", scan) == (r.source == "ros2")
    assert _allowed(section, "ros2", "put", f"{ns}/robot/scan") == (r.source == "ros2")


def test_the_shipped_router_acl_holds_the_ros2_identities(tmp_path):
    """users.txt, ros2.json5, ros2_robot.json5 and ros2.toml rendered for a site with random
    passwords (ttc-assist net-config router-acl): the ros2 node's config loads with the
    settings the router's ACL was made for."""
    from daemon.cli import main

    assert (
        main(["net-config", "router-acl", "--out", str(tmp_path), "--random-passwords", "--set", "ros2.mode=rmw_zenoh"])
        == 0
    )
    users = dict(line.split(":", 1) for line in (tmp_path / "users.txt").read_text().splitlines())
    for role in ros_acl.ROS2_ROLES:
        cred = _json5(tmp_path / f"{role}.json5")
        assert cred["transport"]["auth"]["usrpwd"] == {"user": role, "password": users[role]}
        assert (tmp_path / f"{role}.json5").stat().st_mode & 0o077 == 0
    node_cfg = config_mod.load(str(tmp_path / "ros2.toml"))
    assert node_cfg.ros2.mode == "rmw_zenoh" and node_cfg.zenoh.config_file.endswith("ros2.json5")
    router = _json5(tmp_path / "router.json5")["access_control"]
    assert router == deploy_section(node_cfg)


def _json5(path):
    return json.loads("".join(line for line in path.read_text().splitlines(True) if not line.startswith("//")))


def deploy_section(cfg):
    from daemon.net import deploy

    return deploy.acl_section(cfg.system.namespace, "usernames", cfg.ros2)
