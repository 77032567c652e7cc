"""Harness for tests against the real system: OS processes talking Zenoh on loopback.

Every test system gets its own free ports (``zenoh.port_base``) and its own namespace, so tests
never see each other; every process started here is terminated (and waited for) at teardown.
Conditions are awaited by polling with generous deadlines, never by fixed sleeps.
"""

from __future__ import annotations

import dataclasses
import json
import os
import random
import socket
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

from daemon import config as config_mod
from daemon.net import local
from daemon.remote import collect_status
from daemon.runtime.bus import ZenohBus
from daemon.runtime.host import zenoh_settings
from daemon.runtime.proc import stop_process_groups

ROOT = Path(__file__).resolve().parent.parent
DEADLINE_S = 30.0  # generous: a shared 2-core VM stalls now and then
PORTS_PER_SYSTEM = 3  # zenoh.port_base + 0/1/2: the device, robot and assist listeners
# a box ahead of the start: the assist engages after ~1 s of driving at 0.25 m/s (on the course,
# after ~17 s), with the course's ~10 s left before the collision (tests/data/obstacle_ahead.toml)
OBSTACLE_AHEAD = f"robot.world={ROOT / 'tests' / 'data' / 'obstacle_ahead.toml'}"
_handed_out: set[int] = set()


def free_port_base(count: int = PORTS_PER_SYSTEM) -> int:
    """``count`` consecutive TCP ports on 127.0.0.1, free now and never handed out before by
    this process.

    Safe under pytest-xdist and next to other test runs: the ports come from below the kernel's
    ephemeral range (so no outgoing connection of any process is given one of them between this
    check and the nodes' bind), each xdist worker draws from its own slice, and within the slice
    the start is random (another test run on the machine draws elsewhere) and every base is
    checked free by binding all its ports.
    """
    with open("/proc/sys/net/ipv4/ip_local_port_range") as fh:
        ephemeral_lo = int(fh.read().split()[0])
    lo, hi = max(1024, ephemeral_lo - 12_000), ephemeral_lo
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or 0)
    width = (hi - lo) // max(workers, 1)
    bases = list(range(lo + worker * width, lo + (worker + 1) * width - count, count))
    start = random.Random(os.getpid() ^ time.monotonic_ns()).randrange(len(bases))
    for base in bases[start:] + bases[:start]:
        if base not in _handed_out and _all_free(base, count):
            _handed_out.add(base)
            return base
    raise RuntimeError(f"no {count} consecutive free ports in {lo + worker * width}..{lo + (worker + 1) * width}")


def _all_free(base: int, count: int) -> bool:
    """No TCP listener on the ports, and no live node on the Unix sockets they name (the default
    single-host mesh: ``mesh-{port}.sock`` in this user's runtime dir)."""
    sockets = local.socket_dir()
    if any(local.unix_endpoint_held(local.unix_endpoint(port, sockets)) for port in range(base, base + count)):
        return False
    socks = []
    try:
        for port in range(base, base + count):
            socks.append(sock := socket.socket())
            sock.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        for sock in socks:
            sock.close()


def wait_for(predicate, timeout_s: float = DEADLINE_S, interval_s: float = 0.05, what: str = "condition"):
    """Poll ``predicate`` until it returns a truthy value; return it, or fail after timeout."""
    deadline = time.monotonic() + timeout_s
    last_exc = None
    while time.monotonic() < deadline:
        try:
            value = predicate()
            if value:
                return value
        except Exception as exc:  # noqa: BLE001 - remembered and reported on timeout
            last_exc = exc
        time.sleep(interval_s)
    raise AssertionError(
        f"timed out after {timeout_s} s waiting for {what}" + (f" (last error: {last_exc!r})" if last_exc else "")
    )


class Output:
    """Collects a child's stderr lines on a thread."""

    def __init__(self, stream):
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._t.start()

    def _read(self, stream):
        for line in iter(stream.readline, ""):
            self.lines.append(line.rstrip("\n"))

    def text(self) -> str:
        return "\n".join(self.lines)


def readable_kernels() -> list[str]:
    """``SECTION.compiled=false`` for every config section that has a compiled (numba) kernel.

    numba costs each node process ~0.55 CPU-s at start (its import and target set-up: measured
    1.1-1.4 against 0.55-0.8 CPU-s to healthy per node on this VM) and nothing in steady state
    (device, robot, assist 0.12/0.07/0.07 cores compiled, 0.11/0.09/0.09 readable).  A suite that
    starts some hundred node processes on two cores pays that in wall time, so the harness runs
    the readable kernels unless a test asks for the shipped default (``compiled=True``): the
    systems built once per run (``running_system``, the module systems of test_hostile,
    test_system_cli and test_runtime_zenoh) and two tests of test_system_processes do.  The
    kernels give the same answers (their unit tests compare them with the readable code)."""
    defaults = config_mod.load(None, [])
    return [
        f"{f.name}.compiled=false"
        for f in dataclasses.fields(defaults)
        if dataclasses.is_dataclass(section := getattr(defaults, f.name)) and hasattr(section, "compiled")
    ]


class System:
    """A system under test: its settings, a Zenoh client session and the processes it started.

    ``overrides`` are ``--set`` settings for every process it starts; ``compiled=True`` runs the
    nodes on the shipped default (the compiled kernels) instead of the readable ones
    (:func:`readable_kernels`)."""

    def __init__(self, *overrides: str, compiled: bool = False):
        self.port_base = free_port_base()
        self.namespace = f"test/{uuid.uuid4().hex[:8]}"
        kernels = [] if compiled else readable_kernels()
        self.overrides = [
            f"zenoh.port_base={self.port_base}",
            f"system.namespace={self.namespace}",
            *kernels,
            *overrides,
        ]
        self.config = config_mod.load(None, self.overrides)
        self.procs: list[subprocess.Popen] = []
        self.outputs: dict[int, Output] = {}
        self._bus = None

    # ---- processes -------------------------------------------------------------------------
    def args(self) -> list[str]:
        return [f"--set={o}" for o in self.overrides]

    def start(self, *command: str, env: dict | None = None, prefix: tuple[str, ...] = ()) -> subprocess.Popen:
        """Start ``python -m daemon COMMAND`` with this system's settings; ``prefix`` wraps it
        (e.g. ``("unshare", "-T", "--monotonic=-60")``: a process whose clock is 60 s behind)."""
        proc = subprocess.Popen(
            [*prefix, sys.executable, "-m", "daemon", *command, *self.args()],
            cwd=ROOT,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, **(env or {})},
            start_new_session=True,
        )
        self.procs.append(proc)
        self.outputs[proc.pid] = Output(proc.stderr)
        return proc

    def up(self) -> subprocess.Popen:
        proc = self.start("up")
        out = self.outputs[proc.pid]
        try:
            wait_for(lambda: "all nodes ready" in out.text(), what="up: all nodes ready")
        except AssertionError as err:
            raise AssertionError(f"{err}; up said:\n{out.text()}") from None
        return proc

    def run_nodes(self, names=("device", "robot", "assist")) -> dict[str, subprocess.Popen]:
        procs = {name: self.start("run", name) for name in names}
        wait_for(lambda: all(self.status()["nodes"][n]["alive"] for n in names), what=f"{names} alive")
        return procs

    def cli(self, *command: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "daemon", *command, *self.args()],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=timeout,
        )

    # ---- Zenoh client ------------------------------------------------------------------------
    @property
    def bus(self) -> ZenohBus:
        if self._bus is None:
            self._bus = ZenohBus(zenoh_settings(self.config, None))
        return self._bus

    def status(self) -> dict:
        return collect_status(self.bus, self.config, timeout_s=2.0)

    def node(self, name: str) -> dict:
        return self.status()["nodes"][name]["status"] or {}

    def key(self, suffix: str) -> str:
        return f"{self.namespace}/{suffix}"

    def set_param(self, dotted: str, value: str):
        section, name = dotted.split(".")
        return self.bus.get(self.key(f"*/config/{section}/{name}"), payload=value.encode(), timeout_s=2.0)

    # ---- teardown ----------------------------------------------------------------------------
    def close(self) -> None:
        stop_process_groups(self.procs)
        if self._bus is not None:
            self._bus.close()


# A node's 1 kHz loop keeps at least this fraction of the share of ticks that the reference loop
# (an empty step, its own process) keeps over the same window.  Not 1: the device does work each
# tick that the empty loop does not (its step, its Zenoh threads), and a loaded VM makes that work
# dearer.  Measured device/reference ratios, the test alone in the suite: 1.05 beside three `yes`
# hogs, 0.90-0.99 beside two simulation processes (load 3-7).  Beside the suite's other tests
# (before the realtime lock), a CI run at load ~5 gave 0.89 (`up`) and 0.79 (fuzz).
LOOP_SHARE_OF_REFERENCE = 0.85


class ReferenceLoop:
    """A reference 1 kHz loop (``daemon.bench.refloop``: the project's LoopRunner and clock with
    an empty step) in its own process for ``duration_s``.  The share of its ticks it keeps is what
    the machine alone lets a loop keep over that window: the bound for a node's loop measured
    meanwhile (a loaded VM costs every loop ticks, whatever it does).  With ``samples`` its
    running totals can be read at any moment (:meth:`sample`), to judge it over the same windows
    as the loop it is compared with."""

    def __init__(self, duration_s: float, spin_us: int, samples: bool = False):
        command = ["-m", "daemon.bench.refloop", "--duration", str(duration_s), "--spin-us", str(spin_us)]
        self.proc = subprocess.Popen(
            [sys.executable, *command, *(["--samples"] if samples else [])],
            cwd=ROOT,
            stdin=subprocess.PIPE if samples else None,
            stdout=subprocess.PIPE,
            text=True,
        )

    def running(self) -> bool:
        return self.proc.poll() is None

    def sample(self) -> dict:
        """Its running totals now: ``ticks_total``, ``missed_total`` (a loop status's names)."""
        self.proc.stdin.write("\n")
        self.proc.stdin.flush()
        return json.loads(self.proc.stdout.readline())

    def result(self) -> dict:
        """Its statistics once it has ended, with ``kept`` = ticks / (ticks + missed deadlines)."""
        try:
            r = json.loads(self.proc.communicate(timeout=30)[0].splitlines()[-1])
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
        return {**r, "kept": share_kept(r["window_ticks"], r["missed"])}


def serve(box, answer, stop: threading.Event, name: str | None = None) -> threading.Thread:
    """A thread that polls the query ``box`` as a node loop would (every 1 ms, never blocking
    in a callback) and answers each query with ``answer(query)`` until ``stop`` is set."""

    def run():
        while not stop.is_set():
            q = box.try_recv()
            if q is None:
                stop.wait(0.001)
                continue
            answer(q)

    th = threading.Thread(target=run, name=name, daemon=True)
    th.start()
    return th


def load() -> str:
    """The machine's load now, for the message of a failed real-time assertion: such a test
    states the load it was judged under (1-minute load average over the cores)."""
    return f"load {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"


def share_kept(ticks: int, missed: int) -> float:
    """The share of its deadlines a loop kept: ticks / (ticks + missed deadlines)."""
    return ticks / (ticks + missed)


def tick_counts(before: dict, after: dict) -> tuple[int, int]:
    """(ticks, missed deadlines) of a loop between two of its status ``loop`` documents (or two
    :meth:`ReferenceLoop.sample` totals, which have the same names)."""
    return after["ticks_total"] - before["ticks_total"], after["missed_total"] - before["missed_total"]


def ticks_kept(before: dict, after: dict) -> tuple[float, int, int]:
    """(share kept, ticks, missed deadlines) of a loop between two of its status ``loop`` documents."""
    ticks, missed = tick_counts(before, after)
    return share_kept(ticks, missed), ticks, missed


def fake_notify_socket(path) -> tuple[socket.socket, callable]:
    """A fake NOTIFY_SOCKET bound at ``path``: (the socket, to close; a function giving every
    line received so far)."""
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.setblocking(False)
    lines: list[str] = []

    def drain() -> list[str]:
        while True:
            try:
                lines.extend(sock.recv(4096).decode().splitlines())
            except BlockingIOError:
                return lines

    return sock, drain


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie still answers kill(0); read its state
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def node_pids(status: dict) -> dict[str, int]:
    return {n: v["status"]["pid"] for n, v in status["nodes"].items() if v["status"]}


def dumps(obj) -> str:
    return json.dumps(obj, indent=1)[:3000]
