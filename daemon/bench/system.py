"""Benchmarks of the running system: device loop, end to end scan -> force, memory.

One run starts the three real node processes (``python -m daemon run NODE``) on free ports in a
namespace of their own, lets them drive the default closed loop (simulated operator, course
world), and measures, next to references run at the same time on the same machine:

1. **Device loop at 1 kHz**: achieved rate, wake-up latency p50/p99/p99.9/max (the loop's own
   statistics over a window as long as the measurement), missed ticks and CPU share (the whole
   device process, and its loop thread alone) -- against the reference loop
   (:mod:`daemon.bench.refloop`: the same LoopRunner and clock with an empty step, in its own
   process, for the same seconds) and, where installed, ``cyclictest`` (rt-tests, SCHED_OTHER
   like the nodes, one thread at the same 1 ms interval).
2. **End to end**: the scan's stamp (set by the robot when it publishes) to the device tick that
   applies the force computed from it (:attr:`DeviceNode.scan_to_force`, last 256 forces), with
   nothing injected -- against the sum of the two link latencies the nodes measure (scan link at
   the assist, force link at the device) -- and then with ``latency.robot/scan.delay_ms`` set to
   50 at run time: the figure must move by the injected 50 ms.
3. **Memory**: peak RSS (VmHWM) of each node process against a bare process that imports numpy
   and opens one Zenoh session.

Nothing here asserts a time; every figure carries its reference and goal.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

from daemon import config as config_mod
from daemon.bench.result import Section
from daemon.runtime.proc import free_port_base, stop_process_groups

NODES = ("device", "robot", "assist")
READY_TIMEOUT_S = 60.0  # generous: a shared 2-core VM stalls now and then
WARMUP_TICKS = 2000  # device ticks after start-up before measuring (start-up transient out)
E2E_SAMPLES = 256  # = the device's SampleWindow size: a full window of forces after a change
INJECTED_MS = 50.0
LOOP_P99_GOAL = 1.5  # x the reference loop's p99 (same machine, same moment)
LOOP_CPU_GOAL_PCT = 15.0  # % of one core
E2E_SHIFT_TOLERANCE_MS = 5.0  # the assist polls at 200 Hz and the device ticks at 1 kHz: <= 6 ms of quantisation
CLK_TCK = os.sysconf("SC_CLK_TCK")


# ---------------------------------------------------------------------------- /proc readers
def cpu_seconds(pid: int, tid: int | None = None) -> float:
    """utime + stime of a process (or one of its threads), seconds."""
    path = f"/proc/{pid}/stat" if tid is None else f"/proc/{pid}/task/{tid}/stat"
    fields = Path(path).read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # fields 14, 15 of proc(5)


def thread_id(pid: int, comm: str) -> int | None:
    """The id of the thread of ``pid`` named ``comm`` (see daemon.runtime.clock.set_thread_name)."""
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            if (task / "comm").read_text().strip() == comm:
                return int(task.name)
        except OSError:
            continue
    return None


def peak_rss_mib(pid: int) -> float:
    """VmHWM (peak resident set) of a process, MiB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmHWM for pid {pid}")


# ---------------------------------------------------------------------------- cyclictest
def cyclictest_command(duration_s: float, rt_priority: int = 0, hist_us: int = 20000) -> list[str] | None:
    """cyclictest, one thread at 1 ms, SCHED_OTHER unless ``rt_priority`` (then -p: SCHED_FIFO)."""
    exe = shutil.which("cyclictest")
    if exe is None:
        return None
    return [
        exe,
        "-q",
        "-t1",
        "-i1000",
        f"-D{max(1, round(duration_s))}s",
        f"-h{hist_us}",
        *([f"-p{rt_priority}"] if rt_priority else []),
    ]


def parse_cyclictest(text: str) -> dict:
    """p50/p99/p99.9/max (µs) from cyclictest's histogram output (``-h``); overflows count as max."""
    counts, overflow, max_us = {}, 0, None
    for line in text.splitlines():
        if line.startswith("# Max Latencies:"):
            max_us = int(line.split(":")[1].split()[0])
        elif line.startswith("# Histogram Overflows:"):
            overflow = int(line.split(":")[1].split()[0])
        elif line and line[0].isdigit():
            lat, n = line.split()[:2]
            if int(n):
                counts[int(lat)] = int(n)
    if not counts or max_us is None:
        raise ValueError("no histogram in cyclictest output")
    lats = sorted(counts)
    total = sum(counts.values()) + overflow

    def pct(q: float) -> float:
        need, seen = q / 100.0 * total, 0
        for lat in lats:
            seen += counts[lat]
            if seen >= need:
                return float(lat)
        return float(max_us)

    return {"p50_us": pct(50), "p99_us": pct(99), "p999_us": pct(99.9), "max_us": float(max_us), "samples": total}


# ---------------------------------------------------------------------------- the system
class BenchSystem:
    """The three node processes on free ports in their own namespace, and a client session."""

    def __init__(self, overrides=(), window_s: float = 20.0, config_path=None):

        self.overrides = [
            f"zenoh.port_base={free_port_base()}",
            f"system.namespace=bench/{uuid.uuid4().hex[:8]}",
            f"system.loop_window_s={window_s}",
            *overrides,
        ]
        self.config_args = [f"--config={config_path}"] if config_path else []
        self.config = config_mod.load(config_path, self.overrides)
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, tempfile.TemporaryFile] = {}
        self.bus = None

    def start(self) -> None:
        from daemon.runtime.bus import ZenohBus
        from daemon.runtime.host import zenoh_settings

        args = [*self.config_args, *(f"--set={o}" for o in self.overrides)]
        for name in NODES:
            self.logs[name] = tempfile.TemporaryFile(mode="w+")
            self.procs[name] = subprocess.Popen(
                [sys.executable, "-m", "daemon", "run", name, *args],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=self.logs[name],
                start_new_session=True,
            )
        self.bus = ZenohBus(zenoh_settings(self.config, None))

    def status(self) -> dict:
        from daemon.remote import collect_status

        return collect_status(self.bus, self.config, timeout_s=2.0)

    def node(self, name: str) -> dict:
        return self.status()["nodes"][name]["status"] or {}

    def wait(self, predicate, what: str, timeout_s: float = READY_TIMEOUT_S):
        """Poll ``predicate`` (given a fresh status) until truthy; raise naming ``what``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for name, p in self.procs.items():
                if p.poll() is not None:
                    raise RuntimeError(f"{name} exited with {p.returncode}: {self.log_tail(name)}")
            value = predicate(self.status())
            if value:
                return value
            time.sleep(0.2)
        raise RuntimeError(f"timed out after {timeout_s:.0f} s waiting for {what}")

    def set(self, dotted: str, value: str) -> None:
        from daemon.remote import split_key

        section, name = split_key(dotted)
        ns = self.config.system.namespace
        replies = self.bus.get(f"{ns}/*/config/{section}/{name}", payload=value.encode(), timeout_s=2.0)
        errors = getattr(replies, "errors", [])
        if errors or not replies:
            raise RuntimeError(f"set {dotted}={value} refused: {[e.decode(errors='replace') for e in errors]}")

    def log_tail(self, name: str, lines: int = 5) -> str:
        f = self.logs[name]
        f.seek(0)
        return " | ".join(f.read().splitlines()[-lines:])

    def close(self) -> None:
        stop_process_groups(self.procs.values())
        if self.bus is not None:
            self.bus.close()
        for f in self.logs.values():
            f.close()


def _healthy(status: dict) -> bool:
    return status["healthy"]


def _device_ticks(status: dict) -> int:
    doc = status["nodes"]["device"]["status"] or {}
    return doc.get("loop", {}).get("ticks_total", 0)


# ---------------------------------------------------------------------------- the sections
def run(duration_s: float = 20.0, overrides=(), echo=None, quick: bool = False, config_path=None) -> list[Section]:
    """Device loop, end to end and memory sections from one run of the three processes."""
    if quick:
        duration_s = min(duration_s, 3.0)
    say = echo or (lambda s: None)
    system = BenchSystem(overrides, window_s=duration_s, config_path=config_path)
    spin_us = system.config.system.loop_spin_us
    try:
        say(f"system: starting device, robot, assist ({system.config.system.namespace})")
        system.start()
        system.wait(_healthy, "all three nodes healthy")
        system.wait(lambda s: _device_ticks(s) >= WARMUP_TICKS, f"{WARMUP_TICKS} device ticks")
        loop_section = measure_loop(system, duration_s, spin_us, say)
        e2e_section = measure_end_to_end(system, say)
        memory_section = measure_memory(system)
    finally:
        system.close()
    return [loop_section, e2e_section, memory_section]


def run_beside(system: BenchSystem, command: list[str], duration_s: float) -> dict:
    """Run ``command`` (a reference that measures itself for ``duration_s``) next to the
    system; return its output, the device loop's statistics over the same window and every
    node's CPU share meanwhile."""
    pids = {n: p.pid for n, p in system.procs.items()}
    loop_tid = thread_id(pids["device"], "device-loop")
    cpu0 = {n: cpu_seconds(pid) for n, pid in pids.items()}
    loop_cpu0 = cpu_seconds(pids["device"], loop_tid) if loop_tid else None
    wall0 = time.monotonic()
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        out = proc.communicate(timeout=duration_s + 60)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    wall = time.monotonic() - wall0
    if proc.returncode != 0:
        raise RuntimeError(
            f"{Path(command[0]).name} {' '.join(command[1:3])} exited with {proc.returncode}: {out.strip()[-300:]}"
        )
    cpu = {n: 100.0 * (cpu_seconds(pid) - cpu0[n]) / wall for n, pid in pids.items()}
    loop_cpu = 100.0 * (cpu_seconds(pids["device"], loop_tid) - loop_cpu0) / wall if loop_tid else None
    return {"output": out, "device": system.node("device")["loop"], "cpu_pct": cpu, "loop_thread_cpu_pct": loop_cpu}


LATENCY_KEYS = (
    ("latency_p50_us", "p50"),
    ("latency_p99_us", "p99"),
    ("latency_p999_us", "p99.9"),
    ("latency_max_us", "max"),
)


def measure_loop(system: BenchSystem, duration_s: float, spin_us: int, say) -> Section:
    """Two windows of ``duration_s``: the device loop next to the reference loop, then next to
    cyclictest (one at a time: two extra 1 kHz loops on a 2-core machine disturb each other,
    and then the references measure mostly themselves)."""
    say(f"device loop: {duration_s:.0f} s next to the reference loop")
    rt = system.config.system.device_rt_priority
    a = run_beside(
        system,
        [
            sys.executable,
            "-m",
            "daemon.bench.refloop",
            "--period-us",
            "1000",
            "--duration",
            str(duration_s),
            "--spin-us",
            str(spin_us),
            "--rt-priority",
            str(rt),
        ],
        duration_s,
    )
    dev, r, cpu, loop_cpu = a["device"], json.loads(a["output"]), a["cpu_pct"], a["loop_thread_cpu_pct"]

    s = Section("device loop (1 kHz, three processes running)")
    s.add("achieved rate", dev["rate_hz"], "Hz", "reference loop", r["rate_hz"])
    for key, label in LATENCY_KEYS:
        f = s.add(f"wake-up latency {label}", dev[key], "us", "reference loop", r[key])
        if key == "latency_p99_us":
            f.goal, f.met = f"<= {LOOP_P99_GOAL}x reference", f.ratio is not None and f.ratio <= LOOP_P99_GOAL
    s.add("missed ticks", dev["missed"], "ticks", "reference loop", r["missed"])
    kept = 100.0 * dev["window_ticks"] / max(1, dev["window_ticks"] + dev["missed"])
    ref_kept = 100.0 * r["window_ticks"] / max(1, r["window_ticks"] + r["missed"])
    s.add("ticks kept", kept, "%", "reference loop", ref_kept)
    s.add("step p50 (all device tasks of a tick)", dev["step_p50_us"], "us")
    s.add("step p99", dev["step_p99_us"], "us")
    f = s.add(
        "CPU, device process",
        cpu["device"],
        "% of a core",
        "reference loop process",
        r["cpu_pct"],
        f"< {LOOP_CPU_GOAL_PCT:.0f} %",
    )
    f.met = cpu["device"] < LOOP_CPU_GOAL_PCT
    if loop_cpu is not None:
        s.add("CPU, device loop thread only", loop_cpu, "% of a core", "reference loop process", r["cpu_pct"])
    s.add("CPU, robot process", cpu["robot"], "% of a core")
    s.add("CPU, assist process", cpu["assist"], "% of a core")
    s.details = {
        "device_loop": dev,
        "reference_loop": r,
        "cpu_pct": cpu,
        "loop_thread_cpu_pct": loop_cpu,
        "spin_us": spin_us,
        "duration_s": duration_s,
        "loadavg": os.getloadavg(),
        "namespace": system.config.system.namespace,
        "pids": {n: p.pid for n, p in system.procs.items()},
    }
    s.notes.append(
        f"window {duration_s:.0f} s; wake-up latency = wake time - deadline; the reference loop is the same "
        f"LoopRunner + RealClock (spin {spin_us} us, 1 ns timer slack, scheduling {dev.get('sched')} like the "
        f"device loop; reference got {r.get('sched')}) with an empty step, in its own process"
    )
    ct_cmd = cyclictest_command(duration_s, rt)
    if ct_cmd is None:
        s.notes.append("cyclictest not installed (Debian: apt install rt-tests): compared with the reference loop only")
        return s
    say(f"device loop: {duration_s:.0f} s next to cyclictest")
    try:  # a reference that cannot run (e.g. cyclictest without privileges) is a note, not a failure
        b = run_beside(system, ct_cmd, duration_s)
        c = parse_cyclictest(b["output"])
    except (RuntimeError, ValueError) as e:
        s.notes.append(f"cyclictest not measured: {e}")
        return s
    s.details.update(cyclictest=c, device_loop_beside_cyclictest=b["device"])
    for key, label in LATENCY_KEYS:
        s.add(
            f"wake-up latency {label}, second window",
            b["device"][key],
            "us",
            "cyclictest",
            c[key.replace("latency_", "")],
        )
    s.notes.append(
        "second window: cyclictest -t1 -i1000 (rt-tests) instead of the reference loop, under the device "
        "loop's policy (-p when device_rt_priority > 0), its default 50 us timer slack (the nodes set 1 ns), "
        "no busy-wait"
    )
    return s


def _e2e(doc: dict) -> dict:
    return doc["scan_to_force_ms"]


def measure_end_to_end(system: BenchSystem, say) -> Section:
    say("end to end: scan -> force, nothing injected")
    base = system.wait(lambda st: _full_e2e_window(st, 0), "a full window of forces at the device")
    base_doc = base["nodes"]["device"]["status"]
    scan_link = base["nodes"]["assist"]["status"]["links"]["robot/scan"]
    force_link = base_doc["links"]["assist/force"]
    count0 = _e2e(base_doc)["count"]
    say(f"end to end: {INJECTED_MS:.0f} ms injected on robot/scan at run time")
    system.set("latency.robot/scan.delay_ms", str(INJECTED_MS))
    shifted = system.wait(lambda st: _full_e2e_window(st, count0 + E2E_SAMPLES), "a full window of delayed forces")
    shifted_doc = shifted["nodes"]["device"]["status"]
    scan_link_shifted = shifted["nodes"]["assist"]["status"]["links"]["robot/scan"]
    e0, e1 = _e2e(base_doc), _e2e(shifted_doc)

    s = Section("end to end: scan published -> force applied at the device")
    ref = scan_link["latency_ms_p50"] + force_link["latency_ms_p50"]
    f = s.add("p50, nothing injected", e0["p50"], "ms", "scan link + force link p50", ref, "<= 1.3x reference")
    f.met = f.ratio is not None and f.ratio <= 1.3  # the assist runs on the scan's arrival: little beyond the links
    s.add(
        "p99, nothing injected",
        e0["p99"],
        "ms",
        "scan link + force link p99",
        scan_link["latency_ms_p99"] + force_link["latency_ms_p99"],
    )
    s.add(f"p50, {INJECTED_MS:.0f} ms on robot/scan", e1["p50"], "ms", "p50, nothing injected", e0["p50"])
    s.add(f"p99, {INJECTED_MS:.0f} ms on robot/scan", e1["p99"], "ms", "p99, nothing injected", e0["p99"])
    shift = e1["p50"] - e0["p50"]
    f = s.add("p50 shift", shift, "ms", "injected", INJECTED_MS, f"= injected +- {E2E_SHIFT_TOLERANCE_MS:.0f} ms")
    f.met = abs(shift - INJECTED_MS) <= E2E_SHIFT_TOLERANCE_MS
    s.add(
        "scan link p50 with injection (assist's view)",
        scan_link_shifted["latency_ms_p50"],
        "ms",
        "injected",
        INJECTED_MS,
    )
    s.details = {
        "nothing_injected": e0,
        "injected": e1,
        "scan_link": scan_link,
        "force_link": force_link,
        "scan_link_injected": scan_link_shifted,
    }
    s.notes.append(
        f"last {E2E_SAMPLES} forces at the device each; between scan and force: the scan link, the "
        "assist's step (run on the scan's arrival), the force link and the device's next 1 ms tick"
    )
    return s


def _full_e2e_window(status: dict, count_at_least: int):
    doc = status["nodes"]["device"]["status"] or {}
    e = doc.get("scan_to_force_ms") or {}
    return status if e.get("count", 0) >= max(count_at_least, E2E_SAMPLES) and e.get("p50") is not None else None


BASELINE_CODE = (
    "import numpy, zenoh, json, sys\n"
    "from daemon.runtime.bus import ZenohBus\n"
    "bus = ZenohBus({'mode': 'peer', 'listen': [], 'connect': [], 'multicast_scouting': False})\n"
    "print(open('/proc/self/status').read())\n"
    "bus.close()\n"
)


def baseline_rss_mib() -> float:
    """Peak RSS of a bare process: Python + numpy + zenoh imported, one session open."""
    out = subprocess.run([sys.executable, "-c", BASELINE_CODE], capture_output=True, text=True, timeout=60)
    for line in out.stdout.splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"baseline process failed: {out.stderr.strip()[-300:]}")


def measure_memory(system: BenchSystem) -> Section:
    s = Section("memory: peak RSS per process")
    base = baseline_rss_mib()
    for name, p in system.procs.items():
        s.add(name, peak_rss_mib(p.pid), "MiB", "python + numpy + zenoh session", base)
    return s
