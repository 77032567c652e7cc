"""``python -m daemon.underload``: ``ttc-assist up`` on a machine saturated by CPU hogs.

Starts ``hogs`` busy processes (``while True: pass``, one per core and more: 4 on a 2-core
machine keeps both cores at 100 % with a run queue of 4), then ``ttc-assist up`` on free ports
and an own namespace, waits until ``status`` says healthy and then samples ``status`` every
``SAMPLE_S`` for ``duration_s``.  The report (JSON) counts what matters: seconds to healthy,
samples healthy / not healthy, watchdog kills, start-up timeouts and restarts (from ``up``'s own
lines), the robot's command freshness and the device's loop rate.  Everything it started is
stopped (process groups) whatever happens.  The test suite runs it over a shorter window
(tests/test_underload.py); the 60 s version is this command::

    python -m daemon.underload --hogs 4 --duration 60
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
import uuid

SAMPLE_S = 0.5
HEALTHY_DEADLINE_S = 120.0  # generous: imports on a saturated machine


def start_hogs(n: int) -> list[subprocess.Popen]:
    """``n`` processes that spin on a core each, in their own process groups."""
    return [
        subprocess.Popen([sys.executable, "-c", "while True: pass"], stdin=subprocess.DEVNULL, start_new_session=True)
        for _ in range(n)
    ]


class _Lines:
    def __init__(self, stream):
        self.lines: list[str] = []
        threading.Thread(target=self._read, args=(stream,), daemon=True).start()

    def _read(self, stream):
        for line in iter(stream.readline, ""):
            self.lines.append(line.rstrip("\n"))

    def count(self, text: str) -> int:
        return sum(text in line for line in self.lines)


def run(duration_s: float, hogs: int, overrides: list[str] = (), out=None) -> dict:
    """Run ``up`` under ``hogs`` CPU hogs for ``duration_s`` after it first became healthy."""
    from daemon import config as config_mod
    from daemon.remote import collect_status
    from daemon.runtime.bus import ZenohBus
    from daemon.runtime.host import zenoh_settings
    from daemon.runtime.proc import free_port_base, stop_process_groups

    sets = [f"zenoh.port_base={free_port_base()}", f"system.namespace=underload/{uuid.uuid4().hex[:8]}", *overrides]
    cfg = config_mod.load(None, sets)
    procs = start_hogs(hogs)
    bus = None
    report: dict = {"hogs": hogs, "cpus": os.cpu_count(), "duration_s": duration_s}
    try:
        t0 = time.monotonic()
        up = subprocess.Popen(
            [sys.executable, "-m", "daemon", "up", *(f"--set={s}" for s in sets)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        procs.append(up)
        lines = _Lines(up.stderr)
        bus = ZenohBus(zenoh_settings(cfg, None))
        status = None
        while time.monotonic() - t0 < HEALTHY_DEADLINE_S and up.poll() is None:
            status = collect_status(bus, cfg, timeout_s=2.0)
            if status["healthy"]:
                break
            time.sleep(SAMPLE_S)
        report["time_to_healthy_s"] = round(time.monotonic() - t0, 2) if status and status["healthy"] else None
        samples = healthy = cmd_stale = 0
        rates = []
        t1 = time.monotonic()
        while report["time_to_healthy_s"] is not None and time.monotonic() - t1 < duration_s:
            s = collect_status(bus, cfg, timeout_s=2.0)
            samples += 1
            healthy += bool(s["healthy"])
            robot = (s["nodes"].get("robot") or {}).get("status") or {}
            cmd_stale += robot.get("cmd_fresh") is False
            dev = (s["nodes"].get("device") or {}).get("status") or {}
            if dev.get("loop", {}).get("rate_hz") is not None:
                rates.append(dev["loop"]["rate_hz"])
            if out is not None and samples % 10 == 0:
                print(f"  {time.monotonic() - t1:5.1f} s: {healthy}/{samples} healthy", file=out, flush=True)
            time.sleep(SAMPLE_S)
        report.update(
            samples=samples,
            healthy_samples=healthy,
            robot_cmd_stale_samples=cmd_stale,
            device_rate_hz_min=min(rates) if rates else None,
            device_rate_hz_median=sorted(rates)[len(rates) // 2] if rates else None,
            watchdog_kills=lines.count("watchdog expired"),
            start_timeouts=lines.count("not ready"),
            restarts=lines.count("restarting in"),
            load_1min=round(os.getloadavg()[0], 2),
        )
    finally:
        if bus is not None:
            bus.close()
        stop_process_groups(procs, timeout_s=10.0)
    return report


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m daemon.underload", description=__doc__.splitlines()[0])
    p.add_argument("--hogs", type=int, default=4, help="busy processes (default 4)")
    p.add_argument("--duration", type=float, default=60.0, metavar="S", help="seconds after healthy (default 60)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="config override for the system under test",
    )
    args = p.parse_args(argv)
    report = run(args.duration, args.hogs, args.overrides, out=sys.stderr)
    print(json.dumps(report, indent=1))
    ok = (
        report["time_to_healthy_s"] is not None
        and report["watchdog_kills"] == 0
        and report["healthy_samples"] == report["samples"]
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
