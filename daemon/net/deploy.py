"""The ready configurations of every deployment topology (``deploy/``), rendered from a
:class:`Site` (addresses, ports, namespace, install directory).

``deploy/`` in the repository is ``render_all(Site())`` — a test keeps the two identical — and
the network tests render the same topologies with their own addresses and paths and run them,
so what ships is what is tested.  ``ttc-assist net-config TOPOLOGY --out DIR`` renders one for
a real site.

==============  ===========================================================================
topology        what
==============  ===========================================================================
single-host     (a) the default: all three on one host, full mesh on loopback
peer-to-peer    (b) operator station (device) and robot host (robot, assist) over TCP,
                peer to peer: every node listens on its LAN address (and on loopback) and
                connects to the others
router          (c) the same through ``ttc-assist router``; the nodes are Zenoh clients
router-acl      (c) + user/password authentication and the access-control list
router-tls      (d) clients reach the router over TLS, mutual TLS, ACL by certificate CN
==============  ===========================================================================

plus ``acl/`` (the ``access_control`` section alone, by usernames and by certificate CN) and
``systemd/`` (a unit for the router).  The ACL topologies also hold the ROS 2 roles
(:mod:`daemon.ros2.acl`): ``ros2.toml`` for the bridge node and ``ros2_robot.json5``, the
credentials of the ROS 2 side (zenoh-bridge-ros2dds or rmw_zenohd as a client of the router);
their keys follow :attr:`Site.ros2` (``ros2.mode``, topics, ...).  Paths inside the files point at :attr:`Site.etc`
(``/etc/ttc-assist``): install a topology by copying its folder there.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

from daemon.net import acl as acl_mod
from daemon.ros2 import acl as ros2_acl
from daemon.ros2.params import Ros2Params

TOPOLOGIES = ("single-host", "peer-to-peer", "router", "router-acl", "router-tls")
NODES = ("device", "robot", "assist")
CLI_IDENTITIES = ("monitor", "operator")
ROS2_BRIDGE, ROS2_ROBOT = ros2_acl.ROS2_ROLES  # the bridge node and the ROS 2 side (ACL topologies)


@dataclass(frozen=True)
class Site:
    namespace: str = "ttc/robot0"
    operator_host: str = "192.168.10.10"  # the device runs here
    robot_host: str = "192.168.10.20"  # the robot (and its LRF) runs here
    assist_host: str = ""  # "" = robot_host (the assist may sit on either)
    router_host: str = ""  # "" = robot_host
    router_port: int = 7447
    ports: tuple = (7461, 7462, 7463)  # device, robot, assist (peer-to-peer listeners)
    etc: str = "/etc/ttc-assist"  # where the files are installed
    loopback: bool = True  # peer-to-peer nodes also listen on 127.0.0.1
    passwords: dict = field(default_factory=dict)  # role -> password (router-acl)
    bindir: str = "/usr/bin"
    ros2: Ros2Params = field(default_factory=Ros2Params)  # the ROS keys of the ACL topologies

    def host(self, node: str) -> str:
        return {"device": self.operator_host, "robot": self.robot_host, "assist": self.assist_host or self.robot_host}[
            node
        ]

    def port(self, node: str) -> int:
        return int(self.ports[NODES.index(node)])

    @property
    def router(self) -> str:
        return self.router_host or self.robot_host

    def password(self, role: str) -> str:
        return self.passwords.get(role, f"CHANGE-ME-{role}")

    def path(self, name: str) -> str:
        return f"{self.etc.rstrip('/')}/{name}"


# ---------------------------------------------------------------- small writers
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(str(v))


def _toml(comment: str, sections: dict) -> str:
    lines = [f"# {c}".rstrip() for c in comment.strip().splitlines()] + [""]
    for name, values in sections.items():
        lines.append(f"[{name}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in values.items()]
        lines.append("")
    return "\n".join(lines)


def _json5(comment: str, doc: dict) -> str:
    head = "".join(f"// {c}".rstrip() + "\n" for c in comment.strip().splitlines())
    return head + json.dumps(doc, indent=2) + "\n"


def _zenoh(mode: str, listen=(), connect=(), config_file: str = "") -> dict:
    return {
        "mode": mode,
        "listen": list(listen),
        "connect": list(connect),
        "multicast_scouting": False,
        "gossip": True,
        "config_file": config_file,
    }


def _system(site: Site) -> dict:
    return {"namespace": site.namespace}


# ---------------------------------------------------------------- topologies
def single_host(site: Site) -> dict[str, str]:
    return {
        "config.toml": _toml(
            """Topology (a): device, robot and assist on one host (the built-in default).
Full mesh: each node listens on its endpoint numbered zenoh.port_base + 0/1/2 (device/robot/assist)
and connects to the two others; multicast scouting off.  local = "unix": the endpoints are Unix
sockets in this user's 0700 runtime dir, so no other local user can reach the nodes ("tcp":
127.0.0.1, reachable by every local user).  Run: ttc-assist up --config THIS""",
            {"system": _system(site), "zenoh": {**_zenoh("peer"), "port_base": site.port("device"), "local": "unix"}},
        )
    }


def peer_to_peer(site: Site) -> dict[str, str]:
    files = {}
    for node in NODES:
        listen = [f"tcp/{site.host(node)}:{site.port(node)}"]
        if site.loopback:
            listen.append(f"tcp/127.0.0.1:{site.port(node)}")
        connect = [f"tcp/{site.host(o)}:{site.port(o)}" for o in NODES if o != node]
        files[f"{node}.toml"] = _toml(
            f"""Topology (b), {node} on {site.host(node)}: peers over TCP, no router.
It listens on its LAN address (and on loopback, for a local `ttc-assist status`) and connects
to the two others; both sides of a pair dial, so any start order works and a node that comes
back reconnects by itself.  Run: ttc-assist run {node} --config THIS
Status from anywhere that reaches it: ttc-assist status --connect tcp/{site.host(node)}:{site.port(node)}""",
            {"system": _system(site), "zenoh": _zenoh("peer", listen, connect)},
        )
    return files


def _client_nodes(site: Site, scheme: str, comment: str, json5_for, ros2: bool = False) -> dict[str, str]:
    """``<node>.toml`` of every node as a client of the router; ``ros2``: the bridge's too, with
    the ``[ros2]`` settings the ACL's ROS keys were rendered for."""
    files = {}
    for node in [*NODES, ROS2_BRIDGE] if ros2 else NODES:
        sections = {
            "system": _system(site),
            "zenoh": _zenoh("client", [], [f"{scheme}/{site.router}:{site.router_port}"], site.path(json5_for(node))),
        }
        note = ""
        if node == ROS2_BRIDGE:
            sections["ros2"] = {k: getattr(site.ros2, k) for k in ros2_acl.KEY_FIELDS}
            note = "\nThe ACL in router.json5 allows the ROS keys of these [ros2] settings: render both anew to change them."
        files[f"{node}.toml"] = _toml(
            f"""{comment}
The {node} is a Zenoh client of the router at {site.router}:{site.router_port}: it listens on
nothing, so all its traffic passes the router.  Run: ttc-assist run {node} --config THIS{note}""",
            sections,
        )
    return files


WAIT_FOR_ROUTER = {"connect": {"timeout_ms": -1}}  # a client node waits for the router at start


def router(site: Site) -> dict[str, str]:
    files = {
        "router.toml": _toml(
            f"""Topology (c): the router (ttc-assist router --config THIS) on {site.router}.
Every node is a client of it.  No authentication: anybody who reaches the port may publish —
use router-acl or router-tls on a shared network.""",
            {"system": _system(site), "zenoh": _zenoh("router", [f"tcp/0.0.0.0:{site.router_port}"])},
        )
    }
    files["client.json5"] = _json5(
        """Zenoh settings of a client node: wait for the router at start (connect.timeout_ms -1)
instead of exiting, so any start order works; a client reconnects by itself after the router
restarts.""",
        WAIT_FOR_ROUTER,
    )
    files.update(_client_nodes(site, "tcp", "Topology (c): through a Zenoh router.", lambda n: "client.json5"))
    return files


def acl_section(ns: str, kind: str, ros2: Ros2Params, values=None) -> dict:
    """The ``access_control`` section of every role, the ROS 2 ones included (their keys per
    ``ros2``); ``values``: ``{role: [identity, ...]}``, by default each role's own name (with
    ``interfaces`` only the roles given get a subject)."""
    values = dict(values or {})
    ros_values = {r: values.pop(r) for r in ros2_acl.ROS2_ROLES if r in values}
    section = acl_mod.access_control(ns, acl_mod.identities(kind, values))
    default = [] if kind == "interfaces" else None
    ros = {r: list(ros_values.get(r, [r] if default is None else default)) for r in ros2_acl.ROS2_ROLES}
    ros = {r: {kind: v} for r, v in ros.items() if v}
    return ros2_acl.extend(section, ns, ros2, ros) if ros else section


def router_acl(site: Site) -> dict[str, str]:
    section = acl_section(site.namespace, "usernames", site.ros2)
    files = {
        "router.toml": _toml(
            """Topology (c) locked down: the router authenticates every client by user name and password
and applies the access-control list in router.json5 (ACL subjects = usernames).
Run: ttc-assist router --config THIS""",
            {
                "system": _system(site),
                "zenoh": _zenoh("router", [f"tcp/0.0.0.0:{site.router_port}"], [], site.path("router.json5")),
            },
        )
    }
    files["router.json5"] = _json5(
        """Router: user/password authentication (the dictionary holds user:password lines; a client
without valid credentials is refused when it opens its session) and the ACL: default deny, each
identity allowed what its role needs (daemon/net/acl.py, deploy/README.md).  Zenoh reads this
once: to change the ACL, restart the router.""",
        {"transport": {"auth": {"usrpwd": {"dictionary_file": site.path("users.txt")}}}, "access_control": section},
    )
    roles = [*NODES, *CLI_IDENTITIES, "observer", *ros2_acl.ROS2_ROLES]
    files["users.txt"] = "".join(f"{r}:{site.password(r)}\n" for r in roles)
    _identity_files(
        files,
        "tcp",
        lambda role: f"Credentials of the {role} (keep this file private: chmod 600).",
        lambda role: {"transport": {"auth": {"usrpwd": {"user": role, "password": site.password(role)}}}},
    )
    files.update(
        _client_nodes(site, "tcp", "Topology (c) with authentication and ACL.", lambda n: f"{n}.json5", ros2=True)
    )
    return files


def _identity_files(files: dict, scheme: str, describe, doc_of) -> None:
    """``<role>.json5`` for every node, CLI and ROS 2 identity: ``doc_of(role)`` (nodes also
    wait for the router), commented with ``describe(role)`` and how to use it."""
    nodes = [*NODES, ROS2_BRIDGE]
    for role in [*nodes, *CLI_IDENTITIES, ROS2_ROBOT]:
        doc = doc_of(role)
        if role in nodes:
            doc = {**WAIT_FOR_ROUTER, **doc}
        use = {
            ROS2_ROBOT: "\nFor the ROS 2 side: merge into the Zenoh config of zenoh-bridge-ros2dds (-c) or\n"
            "rmw_zenohd (ZENOH_ROUTER_CONFIG_URI) and connect it to the router (ROUTER:PORT).",
        }.get(
            role,
            ""
            if role in nodes
            else f"\nFor the CLI: ttc-assist status --connect {scheme}/ROUTER:PORT --zenoh-config THIS",
        )
        files[f"{role}.json5"] = _json5(describe(role) + use, doc)


def router_tls(site: Site) -> dict[str, str]:
    tls = lambda name: site.path(f"tls/{name}")  # noqa: E731
    section = acl_section(site.namespace, "cert_common_names", site.ros2)
    files = {
        "router.toml": _toml(
            f"""Topology (d): clients reach the router over TLS with mutual authentication; the router
identifies each client by its certificate's common name and applies the ACL in router.json5.
Certificates: ttc-assist certs --out {site.path("tls")} --san router={site.router}
Run: ttc-assist router --config THIS""",
            {
                "system": _system(site),
                "zenoh": _zenoh("router", [f"tls/0.0.0.0:{site.router_port}"], [], site.path("router.json5")),
            },
        )
    }
    files["router.json5"] = _json5(
        """Router: TLS listener with mutual TLS (a client must present a certificate signed by the CA)
and the ACL by certificate common name.  For server authentication only, set enable_mtls to
false here and in the clients — then the router cannot tell clients apart by certificate: use
the router-acl usernames for the ACL instead.""",
        {
            "transport": {
                "link": {
                    "tls": {
                        "root_ca_certificate": tls("ca.pem"),
                        "listen_private_key": tls("router.key"),
                        "listen_certificate": tls("router.pem"),
                        "enable_mtls": True,
                    }
                }
            },
            "access_control": section,
        },
    )
    _identity_files(
        files,
        "tls",
        lambda role: f"TLS identity of the {role}: its certificate (CN={role}) and the CA that signed the router's.",
        lambda role: {
            "transport": {
                "link": {
                    "tls": {
                        "root_ca_certificate": tls("ca.pem"),
                        "connect_private_key": tls(f"{role}.key"),
                        "connect_certificate": tls(f"{role}.pem"),
                        "enable_mtls": True,
                    }
                }
            }
        },
    )
    files.update(
        _client_nodes(
            site, "tls", "Topology (d): through the router over mutual TLS.", lambda n: f"{n}.json5", ros2=True
        )
    )
    return files


def acl_files(site: Site) -> dict[str, str]:
    note = """The access_control section of a Zenoh config, for namespace {ns}, subjects by {kind}.
Generated: ttc-assist acl --by {kind} [--set system.namespace=...]; merge it into the config
file of the instance that enforces it (the router, or every peer).  It cannot change at run time."""
    return {
        f"acl-{tag}.json5": acl_mod.to_json5(
            acl_section(site.namespace, kind, site.ros2), note.format(ns=site.namespace, kind=kind)
        )
        for tag, kind in (("usernames", "usernames"), ("cert-cn", "cert_common_names"))
    }


ROUTER_UNIT = """# ttc-assist Zenoh router (topologies c and d, deploy/README.md).
# Install: copy to /etc/systemd/system/, then systemctl enable --now ttc-assist-router.
[Unit]
Description=ttc-assist Zenoh router
After=network-online.target
Wants=network-online.target
StartLimitIntervalSec=60
StartLimitBurst=10

[Service]
Type=notify
NotifyAccess=main
ExecStart={bindir}/ttc-assist router --config {config}
Restart=on-failure
RestartSec=1
TimeoutStopSec=3
Environment=PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1
DynamicUser=yes
# the keys and the user dictionary under {etc} must be readable by the service: hand them over
# as credentials instead of making them world-readable, e.g.
#   LoadCredential=router.key:{etc}/tls/router.key  (and point router.json5 at $CREDENTIALS_DIRECTORY)
NoNewPrivileges=yes
CapabilityBoundingSet=
ProtectSystem=strict
ProtectHome=yes
PrivateTmp=yes
PrivateDevices=yes
ProtectKernelTunables=yes
ProtectKernelModules=yes
ProtectControlGroups=yes
RestrictNamespaces=yes
LockPersonality=yes
MemoryDenyWriteExecute=yes
RestrictAddressFamilies=AF_UNIX AF_INET AF_INET6 AF_NETLINK
SystemCallArchitectures=native
SystemCallFilter=@system-service

[Install]
WantedBy=multi-user.target
"""


def systemd_files(site: Site) -> dict[str, str]:
    return {
        "ttc-assist-router.service": ROUTER_UNIT.format(
            bindir=site.bindir, config=site.path("router.toml"), etc=site.etc
        )
    }


RENDER = {
    "single-host": single_host,
    "peer-to-peer": peer_to_peer,
    "router": router,
    "router-acl": router_acl,
    "router-tls": router_tls,
    "acl": acl_files,
    "systemd": systemd_files,
}


def render(topology: str, site: Site | None = None) -> dict[str, str]:
    """``{file name: text}`` of one topology (or ``acl``/``systemd``)."""
    if topology not in RENDER:
        raise ValueError(f"unknown topology {topology!r} (known: {', '.join(RENDER)})")
    return RENDER[topology](site or Site())


def render_all(site: Site | None = None) -> dict[str, str]:
    """``{"topology/file": text}`` of everything in ``deploy/`` except the README."""
    site = site or Site()
    return {f"{t}/{name}": text for t in RENDER for name, text in render(t, site).items()}


SECRET_SUFFIXES = (".json5",)


def write(files: dict[str, str], out: str | Path) -> list[Path]:
    """Write rendered files under ``out``; credential files (``*.json5`` with passwords or key
    paths, ``users.txt``) get mode 0600."""
    out = Path(out)
    written = []
    for name, text in files.items():
        p = out / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
        if name.endswith("users.txt") or ("password" in text and name.endswith(SECRET_SUFFIXES)):
            p.chmod(0o600)
        written.append(p)
    return written


def replace(site: Site, **changes) -> Site:
    return dataclasses.replace(site, **changes)
