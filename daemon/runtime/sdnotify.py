"""sd_notify(3) without libsystemd: READY, STATUS, WATCHDOG, STOPPING over ``NOTIFY_SOCKET``.

:class:`Notifier` is a no-op when ``NOTIFY_SOCKET`` is unset (not started by systemd), so node
code calls it unconditionally.  :class:`WatchdogPetter` sends ``WATCHDOG=1`` at most once per
interval (half of ``WATCHDOG_USEC``) and only while the loop's own heartbeat is fresh: a hung
loop stops petting and systemd restarts the unit.
"""

from __future__ import annotations

import os
import socket
from typing import Mapping

__all__ = ["Notifier", "WatchdogPetter"]


class Notifier:
    """Datagrams to ``NOTIFY_SOCKET`` (a path, or an abstract socket written ``@name``).

    Send errors are swallowed (and counted in ``errors``): a notification must never take the
    node down.  ``env`` defaults to ``os.environ``.
    """

    def __init__(self, env: Mapping[str, str] | None = None):
        env = os.environ if env is None else env
        self._env = dict(env)
        addr = env.get("NOTIFY_SOCKET") or None
        if addr and addr[0] == "@":
            addr = "\0" + addr[1:]
        elif addr and addr[0] != "/":
            addr = None  # sd_notify only understands absolute paths and abstract sockets
        self.address = addr
        self.errors = 0
        self._sock: socket.socket | None = None
        if addr is not None:
            try:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            except OSError:
                self._sock = None

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, state: str) -> bool:
        """Send one raw state string (``KEY=VALUE`` lines); False if not sent."""
        if self._sock is None:
            return False
        try:
            self._sock.sendto(state.encode("utf-8", "replace"), self.address)
            return True
        except OSError:
            self.errors += 1
            return False

    def ready(self, status: str | None = None) -> bool:
        return self.notify("READY=1" + (f"\nSTATUS={_one_line(status)}" if status else ""))

    def status(self, text: str) -> bool:
        return self.notify(f"STATUS={_one_line(text)}")

    def stopping(self) -> bool:
        return self.notify("STOPPING=1")

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def watchdog_interval_s(self) -> float | None:
        """Half of ``WATCHDOG_USEC`` in seconds, or None when the watchdog is off or meant for
        another process (``WATCHDOG_PID`` set and not ours)."""
        usec = self._env.get("WATCHDOG_USEC")
        if not usec:
            return None
        pid = self._env.get("WATCHDOG_PID")
        if pid:
            try:
                if int(pid) != os.getpid():
                    return None
            except ValueError:
                return None
        try:
            us = int(usec)
        except ValueError:
            return None
        return us / 2e6 if us > 0 else None

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


class WatchdogPetter:
    """``maybe_pet(now_ns, heartbeat_ns)``: WATCHDOG=1 at most every ``interval_s`` and only
    while ``now_ns - heartbeat_ns < interval_s``.  Call it from anywhere (the loop's own step
    or a housekeeping thread); both times must come from the same clock.

    ``interval_s`` defaults to ``notifier.watchdog_interval_s()``; None disables petting.
    """

    def __init__(self, notifier: Notifier, interval_s: float | None = None):
        self.notifier = notifier
        if interval_s is None:
            interval_s = notifier.watchdog_interval_s()
        self.interval_ns = None if interval_s is None else max(1, int(interval_s * 1e9))
        self.last_pet_ns: int | None = None
        self.pets = 0
        self.withheld = 0  # calls that found the heartbeat stale

    @property
    def enabled(self) -> bool:
        return self.interval_ns is not None

    def maybe_pet(self, now_ns: int, heartbeat_ns: int | None) -> bool:
        iv = self.interval_ns
        if iv is None:
            return False
        if heartbeat_ns is None or now_ns - heartbeat_ns >= iv:
            self.withheld += 1
            return False
        if self.last_pet_ns is not None and now_ns - self.last_pet_ns < iv:
            return False
        self.last_pet_ns = now_ns
        self.pets += 1
        self.notifier.watchdog()
        return True
