"""Bench section 3 (transport) in quick mode.  Benchmarks are not tests: nothing here asserts a
time -- only that every transport delivers at every pacing, the section has its figures, every
child process is reaped (also on error), and the child entry point rejects bad input cleanly."""

from __future__ import annotations

import math
import socket
import os
import subprocess
import sys
from pathlib import Path

import pytest

from daemon.bench import transport
from daemon.bench.result import Section

ROOT = Path(__file__).resolve().parent.parent
PAYLOADS = ("scan", "force")
PACINGS = ("b2b", "1kHz", "40Hz")
KINDS = ("bus p50", "bus p99", "raw zenoh p50", "bus cpu/msg")


def bench_children() -> list[str]:
    """Processes of the transport bench that are children of this test process (zombies too)."""
    me, found = os.getpid(), []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue  # exited meanwhile
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == me and ("daemon.bench.transport" in cmd or fields[0] == "Z"):
            found.append(f"{pid} {fields[0]} {cmd}")
    return found


@pytest.fixture(scope="module")
def quick() -> Section:
    lines: list[str] = []
    section = transport.run(quick=True, echo=lines.append)
    assert lines, "progress lines go to echo"
    return section


def test_payload_sizes_come_from_real_messages():
    sizes = transport.payload_sizes()
    assert set(sizes) == set(PAYLOADS)
    assert sizes["scan"] > 2 * 4 * 1081  # two float32 arrays of 1081 beams
    assert transport.HEADER.size <= sizes["force"] < sizes["scan"]


def test_every_transport_delivers_at_every_pacing(quick):
    rows = quick.details["table"]
    assert {(r["transport"], r["payload"], r["pacing"]) for r in rows} == {
        (t, p, c) for t in transport.TRANSPORTS for p in PAYLOADS for c in PACINGS
    }
    for r in rows:
        case = f"{r['transport']} {r['payload']} {r['pacing']}"
        assert r["sent"] > 0 and r["received"] > 0, case
        assert r["bad_size"] == 0, case
        for k in ("p50_us", "p99_us", "sender_cpu_us_per_msg", "receiver_cpu_us_per_msg"):
            assert math.isfinite(r[k]) and r[k] > 0, (case, k, r[k])


def test_section_has_the_expected_figures(quick):
    assert quick.name == "transport"
    assert [f.name for f in quick.figures] == [f"{p} {c} {k}" for p in PAYLOADS for c in PACINGS for k in KINDS]
    for f in quick.figures:
        assert math.isfinite(f.value) and f.value > 0, f.name
        assert f.ref_value is not None and f.ref_value > 0, f.name
        assert (f.goal is None) == (f.met is None), f.name
        if f.name.endswith(" bus p50"):  # back-to-back latency is queueing: reported without a goal
            assert (f.goal is None) == (" b2b " in f.name), f.name
        if f.name.endswith(" bus cpu/msg"):  # CPU per message keeps its goal at every pacing
            assert f.goal is not None, f.name
    assert quick.notes
    assert quick.to_dict()["details"]["payload_bytes"] == transport.payload_sizes()


def test_children_are_reaped(quick):
    kids = quick.details["children"]
    assert len(kids) == 2 * len(transport.TRANSPORTS)
    assert all(k["returncode"] == 0 for k in kids), kids
    assert bench_children() == []


def test_children_are_reaped_on_error(monkeypatch):
    def boom(*args, **kwargs):
        raise RuntimeError("injected failure")

    monkeypatch.setattr(transport, "_run_batch", boom)
    with pytest.raises(RuntimeError, match="injected failure"):
        transport.run(quick=True)
    assert bench_children() == []


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--role", "receiver", "--transport", "carrier-pigeon", "--listen", "7000"], "invalid choice"),
        (["--role", "receiver", "--transport", "udp"], "--listen is required"),
        (["--role", "sender", "--transport", "zenoh", "--listen", "70000", "--connect", "7001"], "out of range"),
    ],
)
def test_child_entry_point_rejects_bad_input(argv, needle):
    p = subprocess.run(
        [sys.executable, "-m", "daemon.bench.transport", *argv], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert p.returncode == 2
    assert p.stdout == ""
    assert needle in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_child_failure_is_one_line_not_a_traceback():
    with socket.socket(
        socket.AF_INET, socket.SOCK_DGRAM
    ) as taken:  # a UDP port already bound: the receiver cannot bind it
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        p = subprocess.run(
            [
                sys.executable,
                "-m",
                "daemon.bench.transport",
                "--role",
                "receiver",
                "--transport",
                "udp",
                "--listen",
                str(port),
            ],
            cwd=ROOT,
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert p.returncode == 1
    assert "error" in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1, p.stderr
