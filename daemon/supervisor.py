"""``ttc-assist up``: start the three nodes as child processes, systemd-style.

Each child gets its own ``NOTIFY_SOCKET`` (an AF_UNIX datagram socket owned by the
supervisor) and ``WATCHDOG_USEC``, so the supervisor sees READY=1, STATUS=, WATCHDOG=1 and
STOPPING=1 exactly as systemd would.  It waits until all are ready, restarts a child that dies
or stops petting its watchdog (with back-off), forwards SIGINT/SIGTERM as SIGTERM to the
children, and leaves no orphans: children also get PR_SET_PDEATHSIG, so they are terminated
even if the supervisor itself is killed.

Like systemd, the watchdog runs only once the child has said READY=1: its timer starts at
READY=1 (not at spawn), so a node slow to import or to open its session on a loaded machine or
a cold cache is never killed for it.  Start-up has its own, longer limit (``start_timeout_s``,
config ``system.start_timeout_s``, as ``TimeoutStartSec=``): a child not ready by then is
killed and restarted with back-off.

Before anything starts, the endpoints the nodes will listen on are tried: when another system
(a second ``up`` on the same ports) holds any of them, ``up`` prints one line naming them and
exits with status 2, instead of restarting children that cannot bind, forever.  Should another
system take them between that check and a child's bind, the child dies before READY=1 with its
endpoint held by someone else: ``up`` names it, stops the others and exits 2 all the same.
"""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from daemon.runtime.host import NODE_NAMES

WATCHDOG_S = 2.0  # as WatchdogSec= in the shipped units
START_TIMEOUT_S = 90.0  # as TimeoutStartSec= (systemd's default): READY=1 within this, or killed
STOP_TIMEOUT_S = 3.0  # as TimeoutStopSec=: SIGKILL after this
BACKOFF_START_S, BACKOFF_MAX_S = 0.1, 8.0  # first restart at once; doubling for crash loops
HEALTHY_RESET_S = 2.0  # a child ready this long has its back-off reset (crash loops still back off)
PR_SET_PDEATHSIG = 1
EXIT_HELD = 2  # another system holds the endpoints: a usage problem, not a crash to retry


def endpoint_held(endpoint: str) -> bool:
    """Whether a listen endpoint is taken right now: ``tcp/host:port`` by a listening socket
    (SO_REUSEADDR as Zenoh's own listener: a port in TIME_WAIT from a stopped system is free),
    ``unixsock-stream/PATH`` by a live Zenoh listener's lock.  Other kinds: False."""
    from daemon.net.local import unix_endpoint_held

    if unix_endpoint_held(endpoint):
        return True
    proto, _, addr = endpoint.partition("/")
    host, _, port = addr.split("#")[0].rpartition(":")
    if proto != "tcp" or not port.isdigit():
        return False
    host = host.strip("[]")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, int(port)))
        except OSError:
            return True
    return False


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


@dataclass
class Child:
    name: str
    sock_path: str
    proc: subprocess.Popen | None = None
    sock: socket.socket | None = None
    ready: bool = False
    status: str = ""
    last_watchdog: float = 0.0
    started: float = 0.0
    ready_at: float = 0.0
    restarts: int = 0
    watchdog_kills: int = 0
    backoff: float = BACKOFF_START_S
    restart_at: float | None = None
    events: list = field(default_factory=list)


class Supervisor:
    def __init__(
        self,
        node_args: list[str],
        nodes=NODE_NAMES,
        out=sys.stderr,
        watchdog_s: float = WATCHDOG_S,
        start_timeout_s: float = START_TIMEOUT_S,
        listen: dict[str, list[str]] | None = None,
    ):
        self.node_args = node_args
        self.listen = listen or {}
        self.out = out
        self.watchdog_s = watchdog_s
        self.start_timeout_s = start_timeout_s
        self.tmp = tempfile.TemporaryDirectory(prefix="ttc-assist-up-")
        self.children = {n: Child(n, str(Path(self.tmp.name) / f"{n}.notify")) for n in nodes}
        self.stop = threading.Event()
        self.result = 0  # run()'s exit status: EXIT_HELD when a clash is found after the start

    @classmethod
    def from_config(cls, config, node_args: list[str], **kw) -> "Supervisor":
        """A supervisor for the nodes of ``config`` (their listen endpoints, start-up limit)."""
        from daemon.runtime.host import zenoh_settings

        listen = {n: zenoh_settings(config, n)["listen"] for n in kw.get("nodes", NODE_NAMES)}
        return cls(node_args, start_timeout_s=config.system.start_timeout_s, listen=listen, **kw)

    @staticmethod
    def _held_line(held: list[str]) -> str:
        return f"another system holds {', '.join(held)}: stop it, or give this one another zenoh.port_base (or zenoh.listen)"

    def held_endpoints(self) -> list[str]:
        return [e for n in self.children for e in self.listen.get(n, ()) if endpoint_held(e)]

    def say(self, text: str) -> None:
        print(f"ttc-assist up: {text}", file=self.out, flush=True)

    # ---- children ---------------------------------------------------------------------------
    def spawn(self, c: Child) -> None:
        if c.sock is None:
            c.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            c.sock.bind(c.sock_path)
            c.sock.setblocking(False)
        env = dict(os.environ, NOTIFY_SOCKET=c.sock_path, WATCHDOG_USEC=str(int(self.watchdog_s * 1e6)))
        env.pop("WATCHDOG_PID", None)
        c.proc = subprocess.Popen(
            [sys.executable, "-m", "daemon", "run", c.name, *self.node_args],
            env=env,
            preexec_fn=_die_with_parent,
            stdin=subprocess.DEVNULL,
        )
        c.ready, c.status, c.restart_at = False, "starting", None
        c.started = c.last_watchdog = time.monotonic()
        self.say(f"{c.name} started (pid {c.proc.pid})")

    def read_notifications(self, c: Child) -> None:
        while c.sock is not None:
            try:
                data = c.sock.recv(4096).decode(errors="replace")
            except (BlockingIOError, OSError):
                return
            for line in data.splitlines():
                key, _, value = line.partition("=")
                c.events.append(line)
                if key == "READY" and value == "1" and not c.ready:
                    c.ready = True
                    c.ready_at = c.last_watchdog = time.monotonic()  # the watchdog timer starts here
                    self.say(f"{c.name} ready ({c.ready_at - c.started:.1f} s after start)")
                elif key == "STATUS":
                    c.status = value
                elif key == "WATCHDOG" and value == "1":
                    c.last_watchdog = time.monotonic()

    def check(self, c: Child, now: float) -> None:
        if c.proc is None:
            if c.restart_at is not None and now >= c.restart_at:
                c.restarts += 1
                self.spawn(c)
            return
        code = c.proc.poll()
        hung = c.ready and now - c.last_watchdog > self.watchdog_s
        late = not c.ready and now - c.started > self.start_timeout_s
        if code is None and not (hung or late):
            if c.ready and now - c.ready_at > HEALTHY_RESET_S:
                c.backoff = BACKOFF_START_S
            return
        if code is None:
            if hung:
                self.say(f"{c.name} watchdog expired ({now - c.last_watchdog:.1f} s without WATCHDOG=1): killing it")
            else:
                self.say(f"{c.name} not ready {self.start_timeout_s:.0f} s after start: killing it")
            c.watchdog_kills += hung
            c.proc.kill()
            c.proc.wait()
            code = c.proc.returncode
        held = [] if c.ready else [e for e in self.listen.get(c.name, ()) if endpoint_held(e)]
        if held:  # it died before READY=1 and its endpoint is taken: not ours, a clash (a race
            # with the check at the start); retrying would only fail again
            self.say(self._held_line(held))
            c.proc = None
            self.result = EXIT_HELD
            self.stop.set()
            return
        self.say(f"{c.name} exited with status {code}; restarting in {c.backoff:.1f} s")
        c.proc, c.ready = None, False
        c.restart_at = now + c.backoff
        c.backoff = min(BACKOFF_MAX_S, 2 * c.backoff)

    # ---- the whole ------------------------------------------------------------------------
    def run(self) -> int:
        """Supervise until SIGINT/SIGTERM (installs the handlers: main thread only).  Exit status
        2 at once, with one line, when another system holds the listen endpoints."""
        held = self.held_endpoints()
        if held:
            self.say(self._held_line(held))
            self.tmp.cleanup()
            return EXIT_HELD
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: self.stop.set())
        try:
            self.start()
            while not self.stop.wait(0.05):
                self.poll()
            return self.result
        finally:
            self.shutdown()

    def start(self) -> None:
        self._announced = False
        for c in self.children.values():
            self.spawn(c)

    @property
    def all_ready(self) -> bool:
        return all(c.ready for c in self.children.values())

    def poll(self) -> None:
        """One supervision step: read notifications, restart the dead and the hung."""
        now = time.monotonic()
        for c in self.children.values():
            self.read_notifications(c)
            self.check(c, now)
        if not self._announced and self.all_ready:
            self._announced = True
            self.say("all nodes ready; `ttc-assist status` shows them; Ctrl-C stops")

    def shutdown(self) -> None:
        procs = [c.proc for c in self.children.values() if c.proc is not None and c.proc.poll() is None]
        for p in procs:
            p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + STOP_TIMEOUT_S
        for p in procs:
            try:
                p.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for c in self.children.values():
            if c.sock is not None:
                c.sock.close()
        self.tmp.cleanup()
        self.say("stopped")
