"""The shipped deployment files: identical to what the renderer makes (which the network tests
run), accepted by zenoh and by the config loader; the ACL matches what the nodes really declare;
the CLI commands and the remote options are wired."""

import json
from pathlib import Path

import pytest

from daemon import config as config_mod
from daemon.cli import build_parser, main
from daemon.net import acl, deploy
from daemon.net.cli import remote_config
from daemon.net.probe import format_net, host_label, link_rows
from daemon.ros2 import acl as ros2_acl
from daemon.runtime.bus import InMemoryBus, keyexpr_intersects
from daemon.runtime.clock import ManualClock

ROOT = Path(__file__).resolve().parent.parent
DEPLOY = ROOT / "deploy"


def test_deploy_folder_is_what_the_renderer_makes():
    files = deploy.render_all()
    on_disk = {str(p.relative_to(DEPLOY)) for p in DEPLOY.rglob("*") if p.is_file() and p.name != "README.md"}
    assert on_disk == set(files), (
        "regenerate: python -c 'from daemon.net import deploy; deploy.write(deploy.render_all(), \"deploy\")'"
    )
    for name, text in files.items():
        assert (DEPLOY / name).read_text() == text, f"deploy/{name} differs from deploy.render_all()"
    readme = (DEPLOY / "README.md").read_text()
    for topology in deploy.TOPOLOGIES:
        assert f"deploy/{topology}/" in readme, f"deploy/README.md does not document {topology}"


@pytest.mark.parametrize("name", sorted(n for n in deploy.render_all() if n.endswith(".json5")))
def test_every_zenoh_file_is_accepted_by_zenoh(name):
    import zenoh  # the tests may look at zenoh directly; the project code does so only in bus.py

    conf = zenoh.Config.from_file(str(DEPLOY / name))
    section = _no_nulls(json.loads(conf.get_json("access_control")))  # zenoh spells absent fields null
    if name.startswith("acl/") or name in ("router-acl/router.json5", "router-tls/router.json5"):
        assert section["enabled"] is True and section["default_permission"] == "deny"
        kind = "cert_common_names" if "cert" in name or "tls" in name else "usernames"
        base = acl.access_control("ttc/robot0", acl.identities(kind))
        ros = {r: {kind: [r]} for r in ros2_acl.ROS2_ROLES}  # the ROS 2 roles too, for the default [ros2]
        assert section == ros2_acl.extend(base, "ttc/robot0", config_mod.load().ros2, ros)
    else:
        assert section["enabled"] is False


def _no_nulls(x):
    if isinstance(x, dict):
        return {k: _no_nulls(v) for k, v in x.items() if v is not None}
    if isinstance(x, list):
        return [_no_nulls(v) for v in x]
    return x


@pytest.mark.parametrize("name", sorted(n for n in deploy.render_all() if n.endswith(".toml")))
def test_every_toml_file_loads(name):
    cfg = config_mod.load(str(DEPLOY / name))
    assert cfg.system.namespace == "ttc/robot0" and cfg.zenoh.multicast_scouting is False
    if name.startswith(("router", "peer")) and not name.endswith("router.toml"):
        assert cfg.zenoh.connect, "a multi-host node names its endpoints"
    if name.startswith("router") and not name.endswith("router.toml"):
        assert cfg.zenoh.mode == "client" and cfg.zenoh.listen == [], "behind a router, nodes listen on nothing"


class RecordingBus(InMemoryBus):
    """An in-memory bus that remembers what a node declares."""

    def __init__(self):
        super().__init__(ManualClock())
        self.declared = {"put": [], "subscribe": [], "queryable": []}

    def publisher(self, key, shaper=None):
        self.declared["put"].append(key)
        return super().publisher(key)

    def latest(self, key, admit=None):
        self.declared["subscribe"].append(key)
        return super().latest(key, admit)

    def inbox(self, key, size=16):
        self.declared["subscribe"].append(key)
        return super().inbox(key, size)

    def queryable(self, key, size=16):
        self.declared["queryable"].append(key)
        return super().queryable(key, size)


def _allowed(section, subject, message, key):
    for pol in section["policies"]:
        if subject not in pol["subjects"]:
            continue
        for rule in section["rules"]:
            if rule["id"] in pol["rules"] and message in rule["messages"] and "ingress" in rule["flows"]:
                # zenoh: the message's key must be included in the rule's key (chunk-wise test)
                if any(_includes(rk, key) for rk in rule["key_exprs"]):
                    return True
    return False


def _includes(rule_key, key):
    if "*" not in key:
        return keyexpr_intersects(rule_key, key)
    return rule_key == key or rule_key.endswith("/**") and key.startswith(rule_key[:-2])


@pytest.mark.parametrize("node", acl.NODE_ROLES)
def test_the_acl_allows_exactly_what_each_node_declares(node):
    from daemon.runtime.host import node_class

    ns = "ttc/robot0"
    bus = RecordingBus()
    node_class(node)(config_mod.load(), bus, bus.network.clock)
    section = acl.access_control(ns, acl.identities("usernames"))
    strip = lambda keys: sorted(k[len(ns) + 1 :] for k in keys)  # noqa: E731
    assert strip(bus.declared["put"]) == sorted(acl.PUTS[node])
    assert strip(bus.declared["subscribe"]) == sorted(acl.SUBSCRIBES[node])
    for kind, message in (("put", "put"), ("subscribe", "declare_subscriber"), ("queryable", "declare_queryable")):
        for key in bus.declared[kind]:
            assert _allowed(section, node, message, key), (node, message, key)
    assert _allowed(section, node, "declare_queryable", f"{ns}/{node}/net")
    assert _allowed(section, node, "liveliness_token", f"{ns}/alive/{node}")
    # ... and nothing of another node's
    for other in acl.NODE_ROLES:
        if other != node:
            for key in acl.PUTS[other]:
                assert not _allowed(section, node, "put", f"{ns}/{key}"), (node, key)
    assert not _allowed(section, "monitor", "put", f"{ns}/device/cmd_vel")
    assert not _allowed(section, "monitor", "query", f"{ns}/*/config/assist/method")
    assert _allowed(section, "operator", "query", f"{ns}/*/config/assist/method")
    assert _allowed(section, "monitor", "query", f"{ns}/*/status")


def test_acl_identities():
    subj = acl.access_control("a/b", acl.identities("interfaces", {"device": ["eth1"], "robot": ["eth2", "wg0"]}))[
        "subjects"
    ]
    assert subj == [{"id": "device", "interfaces": ["eth1"]}, {"id": "robot", "interfaces": ["eth2", "wg0"]}]
    with pytest.raises(ValueError):
        acl.identities("usernames", {"intruder": ["x"]})
    with pytest.raises(ValueError):
        acl.access_control("a/**", acl.identities("usernames"))
    with pytest.raises(ValueError):
        acl.access_control("a/b", {"device": {"usernames": []}})  # an empty list would be a wildcard


def test_cli_acl_and_net_config(tmp_path, capsys):
    assert main(["acl", "--by", "cert_common_names"]) == 0
    out = capsys.readouterr().out
    assert out.split("\n", 1)[1] == (DEPLOY / "acl/acl-cert-cn.json5").read_text().split("\n", 3)[3]
    assert main(["acl", "--by", "interfaces"]) == 2  # interfaces must be given
    assert main(["acl", "--by", "interfaces", "--id", "device=eth1", "--set", "system.namespace=x/y"]) == 0
    assert '"x/y/device/cmd_vel"' in capsys.readouterr().out
    assert (
        main(["net-config", "router-acl", "--out", str(tmp_path), "--router-host", "10.0.0.5", "--random-passwords"])
        == 0
    )
    users = (tmp_path / "users.txt").read_text()
    assert "CHANGE-ME" not in users and users.count(":") == len(acl.ROLES) + len(ros2_acl.ROS2_ROLES)
    assert "tcp/10.0.0.5:7447" in (tmp_path / "device.toml").read_text()
    assert (tmp_path / "device.json5").stat().st_mode & 0o077 == 0


def test_remote_options_on_status_get_set():
    parser = build_parser()
    for cmd in (["status"], ["get", "assist.method"], ["set", "assist.method", "none"]):
        args = parser.parse_args([*cmd, "--connect", "tcp/10.0.0.5:7447", "--zenoh-config", "/x.json5"])
        assert args.connect == ["tcp/10.0.0.5:7447"] and args.zenoh_config == "/x.json5"
    cfg = remote_config(config_mod.load(), ["tls/r:7447"], None, "/x.json5")
    assert (cfg.zenoh.mode, cfg.zenoh.connect, cfg.zenoh.listen, cfg.zenoh.config_file) == (
        "client",
        ["tls/r:7447"],
        [],
        "/x.json5",
    )
    assert remote_config(config_mod.load(), ["tcp/h:1"], "peer").zenoh.mode == "peer"


def test_network_view_formatting():
    net = {
        "device": {
            "node": "device",
            "host": "op",
            "zid": "aa",
            "mode": "peer",
            "cli_rtt_ms": 0.9,
            "links": [
                {
                    "zid": "bb",
                    "node": "robot",
                    "src": "tcp/10.1.0.1:7461",
                    "dst": "tcp/10.1.0.2:40000",
                    "interfaces": ["eth0"],
                    "auth": None,
                },
                {
                    "zid": "cc",
                    "node": None,
                    "src": "tcp/127.0.0.1:7461",
                    "dst": "tcp/127.0.0.1:5",
                    "interfaces": ["lo"],
                    "auth": None,
                },
            ],
            "rtt_ms": {
                "robot": {
                    "last_ms": 0.5,
                    "p50_ms": 0.4,
                    "min_ms": 0.3,
                    "max_ms": 0.9,
                    "ok": 15,
                    "lost": 1,
                    "age_s": 0.2,
                }
            },
        },
        "robot": {"node": "robot", "host": "rb", "zid": "bb", "mode": "peer", "links": [], "rtt_ms": {}},
    }
    assert host_label(net["device"]) == "op (10.1.0.1)"
    (row,) = link_rows(net)
    assert (row["from"], row["to"], row["path"]) == (
        "device",
        "robot",
        "tcp/10.1.0.1:7461 -> tcp/10.1.0.2:40000 [eth0]",
    )
    text = "\n".join(format_net(net))
    assert "device -> robot   rtt p50 0.40 ms" in text and "lost 1/16" in text
