"""For systems started next to others (tests, benchmarks): free ports, stopping child processes."""

from __future__ import annotations

import os
import signal
import socket
import subprocess

__all__ = ["free_port_base", "stop_process_groups"]


def free_port_base(count: int = 3) -> int:
    """The first of ``count`` consecutive TCP ports on 127.0.0.1 that are free right now."""
    for _ in range(200):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1]
        if base + count > 65535:
            continue
        socks = []
        try:
            for p in range(base, base + count):
                s = socket.socket()
                socks.append(s)
                s.bind(("127.0.0.1", p))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError(f"no {count} consecutive free ports on 127.0.0.1")


def stop_process_groups(procs, timeout_s: float = 10.0) -> None:
    """SIGTERM the process group of every still-running child (each started with
    ``start_new_session=True``), wait for each, SIGKILL a group that does not exit in time."""
    for p in procs:
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
    for p in procs:
        try:
            p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait()
