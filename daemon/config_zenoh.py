"""The ``[zenoh]`` config section and the single-host endpoint scheme.

Endpoint scheme (single host, see :func:`mesh_config`): a FULL MESH on loopback.  Every node
listens on its own fixed port (``tcp/127.0.0.1:<port>``, by default ``port_base`` + 0/1/2 for
device/robot/assist) and connects to the ports of the two others; the CLI listens on nothing and
connects to all three.  Multicast scouting is off, so nothing outside the configured endpoints
is ever contacted.  Why a mesh and not a hub: any start order works (a peer whose connect
target is absent keeps retrying in the background, and a node that starts later connects out
to the ones already listening at once), a restarted node reconnects immediately by itself, and
no node is a single point of failure for the links between the other two (with a hub, the
device-assist force path would die with the robot).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

from daemon.params import ParamError, check, param

__all__ = [
    "ZenohSettings",
    "settings_from",
    "loopback_endpoints",
    "mesh_config",
    "mesh_ports",
    "MESH_NODES",
    "DEFAULT_MESH_PORTS",
]

MESH_NODES = ("device", "robot", "assist")


def mesh_ports(port_base: int) -> dict[str, int]:
    """``{"device": base, "robot": base + 1, "assist": base + 2}`` (config ``zenoh.port_base``)."""
    return {name: int(port_base) + i for i, name in enumerate(MESH_NODES)}


DEFAULT_MESH_PORTS: dict[str, int] = mesh_ports(7461)


def loopback_endpoints(port: int, host: str = "127.0.0.1") -> list[str]:
    """``["tcp/127.0.0.1:<port>"]``: the endpoint list of one node on loopback."""
    if not (0 <= int(port) <= 65535):
        raise ValueError(f"port out of range: {port}")
    return [f"tcp/{host}:{int(port)}"]


def mesh_config(
    node: str | None, ports: Mapping[str, int] = DEFAULT_MESH_PORTS, *, host: str = "127.0.0.1", **extra
) -> dict:
    """Zenoh settings for the single-host full mesh: ``node`` listens on its own port and
    connects to every other node's port.  ``node=None`` (or a name not in ``ports``, e.g. the
    CLI) listens on nothing and connects to all.  ``extra`` keys are passed through."""
    listen = loopback_endpoints(ports[node], host) if node in ports else []
    connect = [e for name, p in ports.items() if name != node for e in loopback_endpoints(p, host)]
    return {"mode": "peer", "listen": listen, "connect": connect, **extra}


@dataclasses.dataclass(frozen=True)
class ZenohSettings:
    """Zenoh session settings: the config section ``[zenoh]`` (declared here, once)."""

    mode: str = param("peer", choices=("peer", "client", "router"), doc="Zenoh session mode")
    connect: list = param([], doc="endpoints to connect to, e.g. tcp/127.0.0.1:7462")
    listen: list = param([], doc="endpoints to listen on, e.g. tcp/127.0.0.1:7461")
    port_base: int = param(
        7461,
        lo=1024,
        hi=65533,
        doc="mesh ports base..base+2 (device, robot, assist), used when "
        "listen and connect are both empty and the bus is given a node name",
    )
    local: str = param(
        "unix",
        choices=("unix", "tcp"),
        doc="the single-host mesh (listen and connect empty): unix = "
        "Unix sockets in this user's 0700 runtime dir, reachable by this user only; tcp = 127.0.0.1, "
        "reachable by every local user (daemon/net/local.py)",
    )
    multicast_scouting: bool = param(False, doc="UDP multicast discovery; OFF so a LAN neighbour is never picked up")
    gossip: bool = param(True, doc="gossip discovery over already-established sessions only")
    config_file: str = param(
        "", doc="optional Zenoh JSON5 file loaded first (TLS, auth, ...); the keys above override it"
    )


def settings_from(cfg: Any) -> ZenohSettings:
    """:class:`ZenohSettings` from None (defaults), itself, a mapping or any object with (some
    of) its attributes; ``ValueError`` naming the key on a bad value."""
    if cfg is None:
        return ZenohSettings()
    if isinstance(cfg, ZenohSettings):
        return cfg
    names = {f.name for f in dataclasses.fields(ZenohSettings)}
    if isinstance(cfg, Mapping):
        values = dict(cfg)
    else:  # any object with (some of) the attributes, e.g. another params dataclass
        values = {n: getattr(cfg, n) for n in names if hasattr(cfg, n)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(f"zenoh: unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(names))})")
    for k in ("connect", "listen"):
        if k in values:
            v = values[k]
            if isinstance(v, str) or not all(isinstance(e, str) for e in v):
                raise ValueError(f"zenoh.{k}: expected a list of endpoint strings, got {v!r}")
            values[k] = list(v)
    try:
        p = ZenohSettings(**values)
        check(p, "zenoh")
    except ParamError as e:
        raise ValueError(str(e)) from None
    return p
