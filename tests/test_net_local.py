"""Local access: the default single-host mesh is reachable by the local user only (Unix sockets
in a 0700 runtime directory, daemon/net/local.py) -- over real node processes."""

import os
import socket
import stat

import pytest

from daemon.net.local import local_mesh
from system import wait_for

NOBODY = 65534


def _paths(sut, node=None):
    mesh = local_mesh(node, sut.port_base, "unix")
    return [e.removeprefix("unixsock-stream/") for e in mesh["connect"]]


def _tcp_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(2.0)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _connect_as(uid: int, path: str) -> str:
    """Fork, drop to ``uid`` and connect to the Unix socket ``path``: "ok", "denied" or another
    error's name (a forked child that only makes system calls: no Zenoh in it)."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: no Python-level cleanup, just the answer
        try:
            os.close(r)
            os.setgroups([])
            os.setgid(uid)
            os.setuid(uid)
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
                s.connect(path)
            answer = b"ok"
        except PermissionError:
            answer = b"denied"
        except OSError as e:
            answer = type(e).__name__.encode()
        os.write(w, answer)
        os._exit(0)
    os.close(w)
    answer = os.read(r, 64).decode()
    os.close(r)
    os.waitpid(pid, 0)
    return answer


def test_the_default_mesh_is_unix_sockets_in_a_private_directory_and_no_tcp(make_system):
    sut = make_system()
    sut.run_nodes()
    wait_for(lambda: sut.status()["healthy"], what="healthy over Unix sockets")
    paths = _paths(sut)
    assert len(paths) == 3
    for p in paths:
        assert stat.S_ISSOCK(os.stat(p).st_mode), p
    d = os.path.dirname(paths[0])
    for parent in (d, os.path.dirname(d)):
        st = os.stat(parent)
        assert st.st_uid == os.getuid() and stat.S_IMODE(st.st_mode) == 0o700, (parent, oct(st.st_mode))
    # nothing listens on the mesh's TCP ports: other local users have no way in over TCP
    assert not any(_tcp_open(p) for p in range(sut.port_base, sut.port_base + 3))


@pytest.mark.skipif(os.getuid() != 0, reason="switching to another user (nobody) needs root")
def test_another_local_user_cannot_connect_but_the_owner_can(make_system):
    sut = make_system()
    sut.run_nodes()
    wait_for(lambda: sut.status()["healthy"], what="healthy")
    for p in _paths(sut):
        assert _connect_as(NOBODY, p) == "denied", p
        assert _connect_as(os.getuid(), p) == "ok", p


def test_zenoh_local_tcp_gives_the_loopback_mesh_back(make_system):
    sut = make_system("zenoh.local=tcp")
    sut.run_nodes()
    wait_for(lambda: sut.status()["healthy"], what="healthy over TCP")
    assert all(_tcp_open(p) for p in range(sut.port_base, sut.port_base + 3))
