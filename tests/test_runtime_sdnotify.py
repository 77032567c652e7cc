"""sd_notify over a real AF_UNIX datagram socket standing in for systemd."""

from __future__ import annotations

import os
import shutil
import socket
import tempfile
import uuid

import pytest

from daemon.runtime.sdnotify import Notifier, WatchdogPetter

S = 1_000_000_000


class FakeSystemd:
    def __init__(self, abstract: bool = False):
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.dir = None
        if abstract:
            name = f"ttc-assist-test-{os.getpid()}-{uuid.uuid4().hex[:8]}"
            self.sock.bind("\0" + name)
            self.env_value = "@" + name
        else:
            self.dir = tempfile.mkdtemp(prefix="sdn", dir="/tmp")  # short: sun_path is 108 bytes
            path = os.path.join(self.dir, "notify")
            self.sock.bind(path)
            self.env_value = path
        self.sock.settimeout(5.0)

    def recv(self) -> str:
        return self.sock.recv(4096).decode()

    def pending(self) -> list[str]:
        out = []
        self.sock.setblocking(False)
        try:
            while True:
                out.append(self.sock.recv(4096).decode())
        except BlockingIOError:
            pass
        finally:
            self.sock.settimeout(5.0)
        return out

    def close(self):
        self.sock.close()
        if self.dir:
            shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture(params=[False, True], ids=["path", "abstract"])
def systemd(request):
    fake = FakeSystemd(abstract=request.param)
    yield fake
    fake.close()


def test_messages_arrive_in_order(systemd):
    n = Notifier({"NOTIFY_SOCKET": systemd.env_value})
    assert n.enabled
    assert n.ready()
    assert n.status("serving 1000 Hz\n  p99 80 µs")
    assert n.watchdog()
    assert n.stopping()
    got = [systemd.recv() for _ in range(4)]
    assert got == ["READY=1", "STATUS=serving 1000 Hz p99 80 µs", "WATCHDOG=1", "STOPPING=1"]
    n.close()


def test_ready_with_status(systemd):
    n = Notifier({"NOTIFY_SOCKET": systemd.env_value})
    n.ready("up")
    assert systemd.recv() == "READY=1\nSTATUS=up"


def test_no_socket_is_a_noop():
    n = Notifier({})
    assert not n.enabled
    assert n.ready() is False and n.status("x") is False and n.watchdog() is False and n.stopping() is False
    assert n.watchdog_interval_s() is None
    assert Notifier({"NOTIFY_SOCKET": "relative/path"}).enabled is False


def test_send_errors_are_swallowed():
    n = Notifier({"NOTIFY_SOCKET": "/nonexistent-dir/notify"})
    assert n.enabled
    assert n.ready() is False and n.errors == 1


@pytest.mark.parametrize(
    "env,expect",
    [
        ({}, None),
        ({"WATCHDOG_USEC": "2000000"}, 1.0),
        ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid())}, 1.0),
        ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid() + 1)}, None),
        ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "x"}, None),
        ({"WATCHDOG_USEC": "0"}, None),
        ({"WATCHDOG_USEC": "soon"}, None),
    ],
)
def test_watchdog_interval(env, expect):
    assert Notifier(env).watchdog_interval_s() == expect


def test_petter_pets_at_most_every_interval_and_only_with_a_fresh_heartbeat(systemd):
    n = Notifier({"NOTIFY_SOCKET": systemd.env_value, "WATCHDOG_USEC": "2000000"})
    p = WatchdogPetter(n)
    assert p.enabled and p.interval_ns == 1 * S
    assert p.maybe_pet(10 * S, 10 * S - 1000) is True  # fresh heartbeat: pet
    assert p.maybe_pet(10 * S + S // 2, 10 * S + S // 2) is False  # too soon
    assert p.maybe_pet(11 * S, 11 * S - 10) is True
    # the loop hangs: heartbeat stuck at 11 s; time goes on -> never pet again
    for k in range(1, 20):
        assert p.maybe_pet(12 * S + k * S // 4, 11 * S) is False
    assert p.withheld >= 19
    assert p.maybe_pet(20 * S, None) is False  # no heartbeat yet: no pet
    # the loop recovers
    assert p.maybe_pet(21 * S, 21 * S - 5) is True
    assert systemd.pending() == ["WATCHDOG=1"] * 3
    assert p.pets == 3


def test_petter_disabled_without_watchdog(systemd):
    p = WatchdogPetter(Notifier({"NOTIFY_SOCKET": systemd.env_value}))
    assert not p.enabled
    assert p.maybe_pet(5 * S, 5 * S) is False
    assert systemd.pending() == []


def test_petter_explicit_interval(systemd):
    p = WatchdogPetter(Notifier({"NOTIFY_SOCKET": systemd.env_value}), interval_s=0.1)
    assert p.maybe_pet(0, 0) and not p.maybe_pet(S // 20, S // 20) and p.maybe_pet(S // 10, S // 10)
    assert systemd.pending() == ["WATCHDOG=1"] * 2
