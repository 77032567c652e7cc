"""Bench section 3, transport: what this project's bus costs on top of Zenoh.

Measured: one-way latency and CPU per message of two payloads -- the byte size of a real
encoded :class:`~daemon.messages.Scan` (1081 beams) and of a real encoded
:class:`~daemon.messages.AssistForce` -- sent through three transports on loopback:

* ``bus``   -- :class:`~daemon.runtime.bus.ZenohBus`: ``publisher(key).put`` on the sender,
  an :class:`~daemon.runtime.bus.Inbox` on the receiver (``inbox(key, size)`` keeps every sample,
  where ``latest`` would keep only the newest);
* ``zenoh`` -- raw zenoh-python ``declare_publisher(key).put`` / ``declare_subscriber(key, cb)``
  on a session configured exactly like the bus's (peer mode, multicast scouting off, gossip as
  the bus default, explicit ``tcp/127.0.0.1`` listen and connect endpoints), so the bus/zenoh
  ratio isolates what the bus layer adds (this file is the one place besides ``bus.py`` that
  imports zenoh: the raw baseline has to);
* ``udp``   -- a plain UDP socket pair: the floor of what any Python transport can do here.

Why: the device loop runs at 1 kHz and scans come at 40 Hz; Zenoh's latency grows at low
rates (its threads go idle between messages), so every transport is paced three ways --
back-to-back, 1 kHz and 40 Hz (sleeps to absolute deadlines) -- with the same bytes.

How: every transport has its own sender and receiver OS processes (``python -m
daemon.bench.transport --role ... --transport ...``), driven over stdin/stdout JSON lines by
the parent, which itself opens no transport.  Each payload starts with a fixed header
(kind, batch, seq, ``t_send_ns``); one-way latency = the receiver's ``time.monotonic_ns()``
where the transport hands the sample to Python (the bus's own arrival stamp in its Zenoh
callback; the first statement of the raw subscriber callback; right after ``recv`` for UDP)
minus ``t_send_ns`` (same host: CLOCK_MONOTONIC is shared by all processes).  A batch is
bracketed by BEGIN and END markers sent through the transport itself and repeated until the
receiver confirms them -- that is also how the parent knows a link is up: never a fixed sleep.
Batches run in rounds, transports interleaved (order rotated), so drift hits all equally.

CPU per message = process CPU time (user + system, all threads, Zenoh's runtime threads
included) over the batch window divided by the messages sent (sender) or received
(receiver).  Nothing is subtracted: no idle baseline, and the bench's own header packing and
parsing is in it (identical for the three transports).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import queue
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from daemon.bench.result import Section

__all__ = ["run", "payload_sizes", "format_table", "main", "TRANSPORTS", "PACINGS", "BenchError"]

TRANSPORTS = ("bus", "zenoh", "udp")
PACINGS = {"b2b": 0, "1kHz": 1_000_000, "40Hz": 25_000_000}  # name -> period (ns); 0: back-to-back
GOAL_RATIO = 1.2
KEY = "ttc/bench/transport"
HEADER = struct.Struct("<BxxxIIQ")  # kind, batch, seq, t_send_ns: 20 bytes at the start of every payload
DATA, BEGIN, END = 0, 1, 2
WARMUP_BATCH = 0

# messages per (transport, payload, pacing), split over the rounds
FULL = {"rounds": 4, "b2b": 4000, "1kHz": 2000, "40Hz": 240}
QUICK = {"rounds": 2, "b2b": 400, "1kHz": 200, "40Hz": 16}
WARMUP_MESSAGES = 100

REPLY_TIMEOUT_S = 30.0  # generous: a shared 2-core VM stalls now and then
HANDSHAKE_TIMEOUT_S = 30.0
STALLED_POLLS = 3  # END polls without a growing receiver queue before it is told to drain anyway
EXIT_TIMEOUT_S = 10.0
ROOT = Path(__file__).resolve().parents[2]


class BenchError(RuntimeError):
    """The benchmark could not run (a child failed, a link never came up)."""


# ================================================================== payloads
def payload_sizes() -> dict[str, int]:
    """Byte sizes of a real encoded Scan (1081 beams) and AssistForce."""
    import numpy as np

    from daemon.messages import AssistForce, Scan

    t = time.monotonic_ns()
    n = 1081
    scan = Scan(
        seq=100_000,
        t=t,
        angles=np.linspace(-2.356, 2.356, n, dtype=np.float32),
        ranges=np.full(n, 4.0, np.float32),
        mount_x=0.2,
        mount_y=0.0,
        mount_yaw=0.0,
    )
    force = AssistForce(
        seq=100_000, t=t, f_v=-1.25, f_omega=0.5, case=1, ttc=1.5, state="ok", method="proposed", scan_t=t
    )
    return {"scan": len(scan.to_bytes()), "force": len(force.to_bytes())}


# ================================================================== transports (child side)
def _zenoh_settings(listen: int, connect: int):
    """The bus's session settings for one end of a pair (as ``host.zenoh_settings`` builds them)."""
    from daemon.config_zenoh import ZenohSettings, loopback_endpoints

    return ZenohSettings(mode="peer", listen=loopback_endpoints(listen), connect=loopback_endpoints(connect))


def _raw_session(listen: int, connect: int):
    """A raw zenoh session configured key for key like ``ZenohBus.__init__`` does."""
    import zenoh

    p = _zenoh_settings(listen, connect)
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(p.mode))
    conf.insert_json5("connect/endpoints", json.dumps(p.connect))
    conf.insert_json5("listen/endpoints", json.dumps(p.listen))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(p.multicast_scouting)))
    conf.insert_json5("scouting/gossip/enabled", json.dumps(bool(p.gossip)))
    return zenoh.open(conf)


def _open_sender(transport: str, listen: int | None, connect: int):
    """``(put(bytes), close())`` for one transport's sending end."""
    if transport == "bus":
        from daemon.runtime.bus import ZenohBus

        bus = ZenohBus(_zenoh_settings(listen, connect))
        return bus.publisher(KEY).put, bus.close
    if transport == "zenoh":
        session = _raw_session(listen, connect)
        return session.declare_publisher(KEY).put, session.close
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(("127.0.0.1", connect))
    return sock.send, sock.close


def _open_receiver(transport: str, listen: int, connect: int | None, size: int):
    """``(drain() -> [(payload, arrival_ns)], queued() -> int, dropped() -> int, close())`` for a
    receiving end; ``queued`` is the number of samples waiting (cheap: no draining)."""
    if transport == "bus":
        return _bus_receiver(listen, connect, size)
    if transport == "zenoh":
        return _zenoh_receiver(listen, connect)
    return _udp_receiver(listen)


def _bus_receiver(listen, connect, size):
    from daemon.runtime.bus import ZenohBus

    bus = ZenohBus(_zenoh_settings(listen, connect))
    box = bus.inbox(KEY, size)  # arrival_ns: stamped by the bus in its Zenoh callback

    def drain():
        out, get = [], box.try_recv
        item = get()
        while item is not None:
            out.append((item[1], item[2]))
            item = get()
        return out

    return drain, box.__len__, lambda: box.dropped, bus.close


def _drain_deque(q: collections.deque):
    def drain():
        out, pop = [], q.popleft
        try:
            while True:
                out.append(pop())
        except IndexError:
            return out

    return drain


def _zenoh_receiver(listen, connect):
    session = _raw_session(listen, connect)
    q: collections.deque = collections.deque()
    mono, push = time.monotonic_ns, q.append

    def on_sample(sample):  # the stamp first: where raw zenoh hands the sample to Python
        t = mono()
        push((sample.payload.to_bytes(), t))

    sub = session.declare_subscriber(KEY, on_sample)

    def close():
        sub.undeclare()
        session.close()

    return _drain_deque(q), q.__len__, lambda: 0, close


def _udp_receiver(listen):
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)  # capped by net.core.rmem_max
    sock.bind(("127.0.0.1", listen))
    q: collections.deque = collections.deque()
    mono, push, recv = time.monotonic_ns, q.append, sock.recv

    def reader():
        try:
            while True:
                data = recv(65536)
                push((data, mono()))
        except OSError:  # socket closed
            pass

    threading.Thread(target=reader, name="udp-recv", daemon=True).start()
    return _drain_deque(q), q.__len__, lambda: 0, sock.close


# ================================================================== child roles
def _send_marker(put, kind: int, batch: int, size: int) -> dict:
    buf = bytearray(size)
    HEADER.pack_into(buf, 0, kind, batch, 0, time.monotonic_ns())
    put(bytes(buf))
    return {"ok": True}


def _send_batch(put, batch: int, size: int, count: int, period_ns: int) -> dict:
    """Send ``count`` DATA messages, back-to-back or paced to absolute deadlines."""
    buf = bytearray(size)
    pack, mono, sleep = HEADER.pack_into, time.monotonic_ns, time.sleep
    cpu0, t0 = time.process_time_ns(), mono()
    for seq in range(count):
        if period_ns:
            wait = t0 + seq * period_ns - mono()
            if wait > 0:
                sleep(wait * 1e-9)
        pack(buf, 0, DATA, batch, seq, mono())
        put(bytes(buf))
    return {"sent": count, "cpu_ns": time.process_time_ns() - cpu0, "wall_ns": mono() - t0}


@dataclass
class _Collector:
    """Receiver state: the open batch's latencies, bracketed by its BEGIN and END markers."""

    batch: int = -1
    state: str = "idle"  # idle -> open (BEGIN seen) -> ended (END seen)
    latencies: list = field(default_factory=list)
    seqs: set = field(default_factory=set)
    bad_size: int = 0
    cpu0: int = 0
    cpu_ns: int = 0

    def absorb(self, items, size: int, cpu_now: int) -> None:
        """Take in drained samples; ``cpu_now`` (process CPU before draining) closes the CPU window,
        so this bookkeeping is not counted in the transport's cost."""
        unpack = HEADER.unpack_from
        for payload, arrival in items:
            kind, batch, seq, t_send = unpack(payload)
            if batch != self.batch:
                continue  # a late marker of an earlier batch
            if kind == BEGIN and self.state == "idle":
                self.state, self.cpu0 = "open", cpu_now
            elif kind == DATA and self.state == "open" and seq not in self.seqs:
                self.seqs.add(seq)
                self.latencies.append(arrival - t_send)
                self.bad_size += len(payload) != size
            elif kind == END and self.state == "open":
                self.state, self.cpu_ns = "ended", cpu_now - self.cpu0

    def reply(self, dropped: int) -> dict:
        out = {"state": self.state}
        if self.state == "ended":
            out.update(
                latencies=self.latencies,
                received=len(self.latencies),
                cpu_ns=self.cpu_ns,
                bad_size=self.bad_size,
                dropped=dropped,
            )
        return out


def _serve(handle: Callable[[dict], dict]) -> None:
    """Answer JSON-line requests from stdin until EOF."""
    _reply({"ready": True, "pid": os.getpid()})
    for line in sys.stdin:
        if line.strip():
            _reply(handle(json.loads(line)))


def _reply(obj: dict) -> None:
    sys.stdout.write(json.dumps(obj, separators=(",", ":")) + "\n")
    sys.stdout.flush()


def _sender_role(args) -> None:
    put, close = _open_sender(args.transport, args.listen, args.connect)

    def handle(req):
        if req["op"] == "mark":
            return _send_marker(put, req["kind"], req["batch"], req["size"])
        if req["op"] == "send":
            return _send_batch(put, req["batch"], req["size"], req["count"], req["period_ns"])
        return {"error": f"unknown op {req['op']!r}"}

    try:
        _serve(handle)
    finally:
        close()


def _receiver_role(args) -> None:
    drain, queued, dropped, close = _open_receiver(args.transport, args.listen, args.connect, args.queue)
    col = _Collector()

    def handle(req):
        if req["op"] != "poll":
            return {"error": f"unknown op {req['op']!r}"}
        nonlocal col
        if req["batch"] != col.batch:
            col = _Collector(batch=req["batch"])
        n = queued()
        if n < req.get("expect", 0) and not req.get("force"):
            return {"state": col.state, "queued": n}  # data still arriving: leave the callback alone
        col.absorb(drain(), req["size"], time.process_time_ns())
        return col.reply(dropped())

    try:
        _serve(handle)
    finally:
        close()


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (the CLI's convention for bad input)
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        sys.exit(2)


def _port(text: str) -> int:
    try:
        p = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 1 <= p <= 65535:
        raise argparse.ArgumentTypeError(f"port out of range 1..65535: {p}")
    return p


def _parse(argv) -> argparse.Namespace:
    ap = _Parser(
        prog="python -m daemon.bench.transport",
        description="one end of a transport benchmark pair (driven by `ttc-assist bench`)",
    )
    ap.add_argument("--role", required=True, choices=("sender", "receiver"))
    ap.add_argument("--transport", required=True, choices=TRANSPORTS)
    ap.add_argument("--listen", type=_port, help="own port (zenoh transports; the udp receiver)")
    ap.add_argument("--connect", type=_port, help="the other end's port (zenoh transports; the udp sender)")
    ap.add_argument("--queue", type=int, default=100_000, help="receiver mailbox size (bus inbox)")
    args = ap.parse_args(argv)
    zenoh_like = args.transport != "udp"
    if (zenoh_like or args.role == "receiver") and args.listen is None:
        ap.error(f"--listen is required for the {args.transport} {args.role}")
    if (zenoh_like or args.role == "sender") and args.connect is None:
        ap.error(f"--connect is required for the {args.transport} {args.role}")
    if args.queue < 1:
        ap.error("--queue must be >= 1")
    return args


def main(argv=None) -> int:
    """Entry point of one child process; bad input: one line on stderr, exit 2; failure: exit 1."""
    args = _parse(argv)
    try:
        (_sender_role if args.role == "sender" else _receiver_role)(args)
    except KeyboardInterrupt:
        return 1
    except Exception as e:  # noqa: BLE001 - one clear line instead of a traceback
        sys.stderr.write(f"transport bench {args.role} ({args.transport}): error: {type(e).__name__}: {e}\n")
        return 1
    return 0


# ================================================================== parent side
class _Child:
    """One child process, spoken to by JSON lines; its stderr goes to a temporary file."""

    def __init__(self, role: str, transport: str, listen: int | None, connect: int | None, queue_size: int):
        self.name = f"{transport} {role}"
        cmd = [
            sys.executable,
            "-m",
            "daemon.bench.transport",
            "--role",
            role,
            "--transport",
            transport,
            "--queue",
            str(queue_size),
        ]
        cmd += [] if listen is None else ["--listen", str(listen)]
        cmd += [] if connect is None else ["--connect", str(connect)]
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
        self._err = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen(
            cmd,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._err,
            text=True,
            bufsize=1,
            env=env,
            cwd=str(ROOT),
        )
        self._lines: queue.Queue = queue.Queue()
        self._reader = threading.Thread(target=self._read, name=f"bench-{self.name}", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self._lines.put(line)
        self._lines.put(None)  # EOF

    def stderr_tail(self) -> str:
        self._err.seek(0)
        lines = [ln.strip() for ln in self._err.read().splitlines() if ln.strip()]
        return " | ".join(lines[-3:]) or "(no stderr)"

    def _exited(self) -> BenchError:
        try:
            self.proc.wait(EXIT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            pass
        return BenchError(f"{self.name} exited ({self.proc.returncode}): {self.stderr_tail()}")

    def receive(self, timeout_s: float = REPLY_TIMEOUT_S) -> dict:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                line = self._lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise BenchError(f"{self.name}: no reply within {timeout_s:.0f} s") from None
            if line is None:
                raise self._exited()
            try:
                msg = json.loads(line)
            except ValueError:
                continue  # not ours (a library printing to stdout)
            if "error" in msg:
                raise BenchError(f"{self.name}: {msg['error']}")
            return msg

    def request(self, req: dict, timeout_s: float = REPLY_TIMEOUT_S) -> dict:
        try:
            self.proc.stdin.write(json.dumps(req) + "\n")
            self.proc.stdin.flush()
        except OSError:  # BrokenPipeError: the child is gone
            raise self._exited() from None
        return self.receive(timeout_s)

    def close(self) -> None:
        """EOF on stdin (the child closes its transport and exits); killed if it does not."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(EXIT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._reader.join(EXIT_TIMEOUT_S)  # EOF follows the exit
        self.proc.stdout.close()
        self._err.close()


@dataclass
class _Pair:
    transport: str
    sender: _Child
    receiver: _Child

    def close(self) -> None:
        for child in (self.sender, self.receiver):
            child.close()


def _free_ports(n: int) -> list[int]:
    """``n`` distinct ports free on loopback for both TCP and UDP right now."""
    socks, ports = [], []
    try:
        while len(ports) < n:
            t = socket.socket()
            socks.append(t)
            t.bind(("127.0.0.1", 0))
            p = t.getsockname()[1]
            u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(u)
            try:
                u.bind(("127.0.0.1", p))
            except OSError:
                continue
            ports.append(p)
        return ports
    finally:
        for s in socks:
            s.close()


def _start_pairs(queue_size: int, started: list) -> list[_Pair]:
    """A sender and a receiver process per transport; every child is appended to ``started``
    as soon as it exists, so the caller can reap them whatever happens next."""
    ports = iter(_free_ports(2 * len(TRANSPORTS)))
    pairs = []
    for t in TRANSPORTS:
        rx_port, tx_port = next(ports), next(ports)
        tx_listen = None if t == "udp" else tx_port
        rx_connect = None if t == "udp" else tx_port
        rx = _Child("receiver", t, rx_port, rx_connect, queue_size)
        started.append(rx)
        tx = _Child("sender", t, tx_listen, rx_port, queue_size)
        started.append(tx)
        pairs.append(_Pair(t, tx, rx))
    for p in pairs:
        for c in (p.receiver, p.sender):
            c.receive()  # {"ready": true}: the transport is open (not necessarily linked yet)
    return pairs


def _handshake(pair: _Pair, kind: int, batch: int, size: int, expect: int = 0) -> dict:
    """Send markers through the transport until the receiver confirms one (also: link up).

    ``expect``: the receiver drains its mailbox only once that many samples wait (the batch plus
    a marker), so its main thread does not compete with the arriving tail of a batch; should
    the count stop growing beyond the one marker sent per poll (lost messages), it is told to
    drain anyway."""
    want = "open" if kind == BEGIN else "ended"
    deadline = time.monotonic() + HANDSHAKE_TIMEOUT_S
    retry_s, last, stalls = 0.0005, -1, 0
    while True:
        pair.sender.request({"op": "mark", "kind": kind, "batch": batch, "size": size})
        rep = pair.receiver.request(
            {"op": "poll", "batch": batch, "size": size, "expect": expect, "force": stalls >= STALLED_POLLS}
        )
        if rep["state"] == want:
            return rep
        if "queued" in rep:
            stalls, last = (stalls + 1 if rep["queued"] <= last + 1 else 0), rep["queued"]
        if time.monotonic() > deadline:
            raise BenchError(
                f"{pair.transport}: receiver never confirmed a {'BEGIN' if kind == BEGIN else 'END'} "
                f"marker within {HANDSHAKE_TIMEOUT_S:.0f} s (batch {batch}, last reply {rep})"
            )
        time.sleep(retry_s)  # retry interval between markers, not a synchronisation
        retry_s = min(2 * retry_s, 0.05)


def _run_batch(pair: _Pair, batch: int, size: int, count: int, period_ns: int) -> dict:
    """One bracketed batch: BEGIN confirmed, ``count`` messages, END confirmed."""
    _handshake(pair, BEGIN, batch, size)
    timeout = REPLY_TIMEOUT_S + count * period_ns * 1e-9
    sent = pair.sender.request(
        {"op": "send", "batch": batch, "size": size, "count": count, "period_ns": period_ns}, timeout
    )
    got = _handshake(pair, END, batch, size, expect=count + 1)
    return {
        "sent": sent["sent"],
        "sender_cpu_ns": sent["cpu_ns"],
        "received": got["received"],
        "receiver_cpu_ns": got["cpu_ns"],
        "latencies": got["latencies"],
        "bad_size": got["bad_size"],
        "dropped": got["dropped"],
    }


@dataclass
class _Acc:
    """Everything measured for one (transport, payload, pacing)."""

    sent: int = 0
    received: int = 0
    sender_cpu_ns: int = 0
    receiver_cpu_ns: int = 0
    bad_size: int = 0
    dropped: int = 0
    latencies: list = field(default_factory=list)

    def add(self, r: dict) -> None:
        self.sent += r["sent"]
        self.received += r["received"]
        self.sender_cpu_ns += r["sender_cpu_ns"]
        self.receiver_cpu_ns += r["receiver_cpu_ns"]
        self.bad_size += r["bad_size"]
        self.dropped += r["dropped"]
        self.latencies.extend(r["latencies"])

    def row(self) -> dict:
        import numpy as np

        lat = np.asarray(self.latencies, dtype=np.float64) / 1e3  # us
        q = (lambda p: float(np.percentile(lat, p))) if lat.size else (lambda p: float("nan"))
        per = lambda ns, n: ns / n / 1e3 if n else float("nan")  # noqa: E731
        return {
            "sent": self.sent,
            "received": self.received,
            "lost": self.sent - self.received,
            "p50_us": q(50),
            "p99_us": q(99),
            "min_us": q(0),
            "max_us": q(100),
            "sender_cpu_us_per_msg": per(self.sender_cpu_ns, self.sent),
            "receiver_cpu_us_per_msg": per(self.receiver_cpu_ns, self.received),
            "bad_size": self.bad_size,
            "mailbox_dropped": self.dropped,
        }


def _plan(quick: bool) -> dict:
    return QUICK if quick else FULL


def _measure(pairs: list[_Pair], sizes: dict, plan: dict, say) -> dict:
    """All rounds; returns ``{(transport, payload, pacing): _Acc}``."""
    acc = {(t, p, c): _Acc() for t in TRANSPORTS for p in sizes for c in PACINGS}
    for pair in pairs:  # warm-up: link up, routes declared, first-message costs paid; not recorded
        _run_batch(pair, WARMUP_BATCH, sizes["scan"], WARMUP_MESSAGES, 0)
    batch, rounds = WARMUP_BATCH, plan["rounds"]
    for rnd in range(rounds):
        for i, (payload, size) in enumerate(sizes.items()):
            for j, (pacing, period) in enumerate(PACINGS.items()):
                count = max(1, plan[pacing] // rounds)
                k = (rnd + i + j) % len(pairs)
                for pair in pairs[k:] + pairs[:k]:  # rotated order: drift hits all transports alike
                    batch += 1
                    acc[(pair.transport, payload, pacing)].add(_run_batch(pair, batch, size, count, period))
        say(f"transport: round {rnd + 1}/{rounds} done")
    return acc


def _figures(section: Section, rows: dict, sizes: dict) -> None:
    goal = f"<= {GOAL_RATIO}x raw zenoh"
    for payload in sizes:
        for pacing in PACINGS:
            bus, zen, udp = (rows[(t, payload, pacing)] for t in TRANSPORTS)
            tag = f"{payload} {pacing}"
            r50 = bus["p50_us"] / zen["p50_us"] if zen["p50_us"] > 0 else float("inf")
            if pacing == "b2b":  # queueing, not latency (see the notes): reported without a goal
                section.add(f"{tag} bus p50", bus["p50_us"], "us", "raw zenoh p50", zen["p50_us"])
            else:
                section.add(
                    f"{tag} bus p50", bus["p50_us"], "us", "raw zenoh p50", zen["p50_us"], goal, bool(r50 <= GOAL_RATIO)
                )
            section.add(f"{tag} bus p99", bus["p99_us"], "us", "raw zenoh p99", zen["p99_us"])
            section.add(f"{tag} raw zenoh p50", zen["p50_us"], "us", "udp p50 (floor)", udp["p50_us"])
            bus_cpu = bus["sender_cpu_us_per_msg"] + bus["receiver_cpu_us_per_msg"]
            zen_cpu = zen["sender_cpu_us_per_msg"] + zen["receiver_cpu_us_per_msg"]
            section.add(
                f"{tag} bus cpu/msg",
                bus_cpu,
                "us",
                "raw zenoh cpu/msg",
                zen_cpu,
                goal,
                bool(bus_cpu <= GOAL_RATIO * zen_cpu),
            )


def _notes(sizes: dict, plan: dict, rows: dict) -> list[str]:
    notes = [
        f"payloads: scan {sizes['scan']} B (encoded Scan, 1081 beams), force {sizes['force']} B (encoded "
        f"AssistForce); same bytes for bus, raw zenoh and UDP, header (kind, batch, seq, t_send_ns) first",
        "one-way latency = receiver monotonic_ns where the transport hands the sample to Python (bus: its own "
        "callback arrival stamp; raw zenoh: first line of the subscriber callback; UDP: right after recv) "
        "minus the sender's stamp in the payload; sender and receiver are separate processes",
        "raw zenoh sessions are configured like the bus's (peer, multicast scouting off, tcp/127.0.0.1 "
        "listen+connect); the bus receiver is an inbox (keeps every sample)",
        f"pacing: b2b = back-to-back, 1kHz / 40Hz = sleeps to absolute deadlines; {plan['rounds']} rounds, "
        "transports interleaved in rotated order; counts per (transport, payload, pacing): "
        + ", ".join(f"{c} {plan[c]}" for c in PACINGS),
        "cpu/msg = sender + receiver process CPU time (user+sys, all threads, incl. Zenoh's) over the batch "
        "window / messages (sent resp. received); nothing subtracted: no idle baseline, the sender's header "
        "stamping and copy are in it (the receiver's bookkeeping is not: it runs after the window)",
        "b2b latency is queueing: it grows along a batch whenever the receiver is slower than the sender, so "
        "its p50 measures a throughput mismatch and swings run to run; b2b cpu/msg is the stable b2b comparison",
        "udp: the receiver's SO_RCVBUF asks for 4 MiB (capped by net.core.rmem_max); b2b losses are datagrams "
        "dropped while the Python reader lagged, and the survivors' latencies only",
    ]
    lost = {f"{t} {p} {c}": r["lost"] for (t, p, c), r in rows.items() if r["lost"]}
    if lost:
        notes.append("lost messages: " + ", ".join(f"{k}: {v}" for k, v in lost.items()))
    return notes


def run(quick: bool = False, echo: Callable[[str], None] | None = None) -> Section:
    """Run the transport section (``quick``: a few messages per case, ~10 s)."""
    say = echo or (lambda _line: None)
    plan, sizes = _plan(quick), payload_sizes()
    queue_size = max(plan[c] for c in PACINGS) + 1000  # a whole batch plus markers: the inbox never drops
    load0, t0 = os.getloadavg(), time.monotonic()
    say(f"transport: starting {2 * len(TRANSPORTS)} processes")
    children: list[_Child] = []
    try:
        pairs = _start_pairs(queue_size, children)
        acc = _measure(pairs, sizes, plan, say)
    finally:
        for c in children:
            c.close()
    rows = {k: a.row() for k, a in acc.items()}
    section = Section("transport")
    _figures(section, rows, sizes)
    section.notes.extend(_notes(sizes, plan, rows))
    section.details = {
        "payload_bytes": sizes,
        "plan": plan,
        "quick": quick,
        "loadavg_before": load0,
        "loadavg_after": os.getloadavg(),
        "wall_s": time.monotonic() - t0,
        "children": [{"name": c.name, "pid": c.proc.pid, "returncode": c.proc.returncode} for c in children],
        "table": [
            {"transport": t, "payload": p, "pacing": c, **rows[(t, p, c)]}
            for p in sizes
            for c in PACINGS
            for t in TRANSPORTS
        ],
    }
    return section


def format_table(section: Section) -> str:
    """The full (transport, payload, pacing) table of a section's details, as text."""
    cols = (
        "payload",
        "pacing",
        "transport",
        "sent",
        "lost",
        "p50_us",
        "p99_us",
        "max_us",
        "sender_cpu_us_per_msg",
        "receiver_cpu_us_per_msg",
    )
    heads = ("payload", "pacing", "transport", "sent", "lost", "p50 us", "p99 us", "max us", "tx cpu us", "rx cpu us")
    fmt = lambda v: f"{v:.1f}" if isinstance(v, float) else str(v)  # noqa: E731
    rows = [heads] + [tuple(fmt(r[c]) for c in cols) for r in section.details["table"]]
    widths = [max(len(r[i]) for r in rows) for i in range(len(cols))]
    return "\n".join("  ".join(v.rjust(w) for v, w in zip(r, widths)) for r in rows)


if __name__ == "__main__":
    sys.exit(main())
