"""The single-host mesh on Unix sockets: only the local user can reach the nodes.

With ``zenoh.listen`` and ``zenoh.connect`` both empty (the default, topology (a)), each node
listens on ``unixsock-stream/{dir}/mesh-{port}.sock`` and connects to the two others; ``port``
is still ``zenoh.port_base`` + 0/1/2, which keeps naming one system, and ``dir`` is
``{runtime dir}/zenoh`` (:func:`daemon.runtime.simstate.runtime_dir`: ``$RUNTIME_DIRECTORY``,
``$XDG_RUNTIME_DIR/ttc-assist`` or ``/tmp/ttc-assist-<uid>``, mode 0700 and owned by this user,
refused otherwise).  A Unix socket is reached through the file system, so the directory's mode
is the access control: another user on the host cannot connect (``EACCES``), let alone drive
the robot, set parameters or read status -- which anyone could over ``tcp/127.0.0.1``.  Zenoh
(1.x) supports ``unixsock-stream`` and guards each socket with a ``.lock`` file, so a second
system on the same ports is refused and a socket left by a killed node is taken over by the next.

``zenoh.local = "tcp"`` gives the loopback TCP mesh back (any local user can reach it).  Explicit
endpoints (the multi-host topologies in ``deploy/``) are never touched.
"""

from __future__ import annotations

import errno
import fcntl
import os
from pathlib import Path

from daemon.config_zenoh import mesh_config, mesh_ports

__all__ = ["socket_dir", "local_mesh", "unix_endpoint", "unix_endpoint_held"]

PREFIX = "unixsock-stream/"


def socket_dir(env=None) -> Path:
    from daemon.runtime.simstate import runtime_dir

    d = runtime_dir(env) / "zenoh"
    d.mkdir(mode=0o700, exist_ok=True)
    return d


def unix_endpoint(port: int, directory: Path) -> str:
    return f"{PREFIX}{directory}/mesh-{int(port)}.sock"


def local_mesh(node: str | None, port_base: int, transport: str = "unix", env=None) -> dict:
    """``{"listen": [...], "connect": [...]}`` of ``node`` (None: a CLI client, listens on
    nothing) in the single-host mesh over ``transport`` ("unix" or "tcp")."""
    mesh = mesh_config(node, mesh_ports(port_base))
    if transport == "tcp":
        return {"listen": mesh["listen"], "connect": mesh["connect"]}
    if transport != "unix":
        raise ValueError(f"zenoh.local: expected unix or tcp, got {transport!r}")
    d = socket_dir(env)
    ports = mesh_ports(port_base)
    listen = [unix_endpoint(ports[node], d)] if node in ports else []
    connect = [unix_endpoint(p, d) for name, p in ports.items() if name != node]
    return {"listen": listen, "connect": connect}


def unix_endpoint_held(endpoint: str) -> bool:
    """Whether a live Zenoh listener holds this ``unixsock-stream/PATH`` endpoint: it keeps an
    exclusive lock on ``PATH.lock`` (a socket file left by a killed process holds nothing)."""
    path = endpoint[len(PREFIX) :] if endpoint.startswith(PREFIX) else None
    if path is None:
        return False
    try:
        fd = os.open(path + ".lock", os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    except OSError as e:
        return e.errno in (errno.EWOULDBLOCK, errno.EAGAIN)
    finally:
        os.close(fd)
