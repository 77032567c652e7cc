"""The system benchmark's parts: /proc readers, cyclictest parsing, the device's scan -> force
measurement, and the ``ttc-assist bench`` command end to end (no timing is asserted: the figures
are checked for presence, finiteness and internal consistency only)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from daemon import config as config_mod
from daemon.bench.result import Figure, Section, format_sections
from daemon.bench.system import cpu_seconds, parse_cyclictest, peak_rss_mib, thread_id
from daemon.messages import AssistForce
from daemon.nodes.base import SampleWindow
from daemon.runtime.scheduler import NodeRunner
from daemon.nodes.device import DeviceNode
from daemon.runtime.bus import InMemoryNetwork
from daemon.runtime.clock import ManualClock, set_thread_name

ROOT = Path(__file__).resolve().parent.parent
MS = 1_000_000

CYCLICTEST_OUTPUT = """# /dev/cpu_dma_latency set to 0us
# Histogram
000010 000050
000011 000040
000020 000009
000500 000000
000900 000001
# Total: 000000100
# Min Latencies: 00010
# Avg Latencies: 00012
# Max Latencies: 00900
# Histogram Overflows: 00000
"""


def test_parse_cyclictest_histogram_percentiles():
    # 100 samples: 50 at 10 us, 40 at 11, 9 at 20, 1 at 900 -> p50 = 10, p99 = 20, p99.9 = 900
    c = parse_cyclictest(CYCLICTEST_OUTPUT)
    assert (c["p50_us"], c["p99_us"], c["p999_us"], c["max_us"], c["samples"]) == (10, 20, 900, 900, 100)


def test_parse_cyclictest_counts_overflows_at_the_max():
    text = CYCLICTEST_OUTPUT.replace("# Histogram Overflows: 00000", "# Histogram Overflows: 00100")
    text = text.replace("# Max Latencies: 00900", "# Max Latencies: 31000")
    c = parse_cyclictest(text)  # 200 samples, half beyond the histogram: the 100th is the one at 900 us
    assert c["p50_us"] == 900 and c["p99_us"] == 31000 and c["samples"] == 200


def test_parse_cyclictest_rejects_output_without_histogram():
    with pytest.raises(ValueError, match="no histogram"):
        parse_cyclictest("cyclictest: unrecognized option\n")


def test_proc_readers_on_this_process():
    ready, done = threading.Event(), threading.Event()
    tid = {}

    def named():
        set_thread_name("bench-probe")
        tid["id"] = threading.get_native_id()
        ready.set()
        done.wait(10)

    th = threading.Thread(target=named)
    th.start()
    try:
        ready.wait(10)
        assert thread_id(os.getpid(), "bench-probe") == tid["id"]
        assert thread_id(os.getpid(), "no-such-thread") is None
        c0 = cpu_seconds(os.getpid())
        end = time.process_time() + 0.05
        while time.process_time() < end:  # burn 50 ms of CPU: the counter must move
            pass
        assert cpu_seconds(os.getpid()) > c0
        assert cpu_seconds(os.getpid(), tid["id"]) >= 0.0
    finally:
        done.set()
        th.join()
    assert 1.0 < peak_rss_mib(os.getpid()) < 100_000


def test_sample_window_keeps_the_last_samples():
    w = SampleWindow(size=4)
    assert w.percentiles_ms() == [None, None]
    for x in (100, 1, 2, 3, 4):  # the 100 falls out of the window
        w.add(x * MS)
    assert w.count == 5
    assert w.percentiles_ms((0, 50, 100)) == [1.0, 2.5, 4.0]


def in_memory_device():
    """A device node on the in-memory bus with a manual clock, and a publisher of forces to it."""
    clock = ManualClock(10**9)
    net = InMemoryNetwork(clock)
    node = DeviceNode(config_mod.load(None), net.bus(), clock)
    return clock, node, NodeRunner(node), net.bus().publisher(node.key("assist/force"))


def test_device_measures_scan_to_force_at_the_tick_that_applies_it():
    clock, node, runner, pub = in_memory_device()
    period = round(runner.base_period_s * 1e9)
    ages = []
    for k in range(20):
        clock.advance(period)
        now = clock.now_ns()
        if k % 5 == 0:  # a force computed from a scan stamped (k + 10) ms ago, arriving now
            age = (k + 10) * MS
            ages.append(age)
            pub.put(
                AssistForce(
                    seq=k + 1,
                    t=now,
                    f_v=0.0,
                    f_omega=0.1,
                    case=1,
                    ttc=3.0,
                    state="ok",
                    method="proposed",
                    scan_t=now - age,
                ).to_bytes()
            )
        runner.tick(clock.now_ns(), runner.base_period_s)
    # the in-memory bus delivers at once: each force is applied by the tick right after its put
    e = node.node_status(clock.now_ns())["scan_to_force_ms"]
    assert e["count"] == len(ages) == 4
    expected = sorted(a / MS for a in ages)
    assert e["p50"] == pytest.approx((expected[1] + expected[2]) / 2)


def test_stale_and_unstamped_forces_are_not_counted():
    clock, node, runner, pub = in_memory_device()
    for k, (state, scan_t) in enumerate((("stale", 5), ("ok", 0))):
        clock.advance(MS)
        pub.put(
            AssistForce(
                seq=k + 1,
                t=clock.now_ns(),
                f_v=0.0,
                f_omega=0.0,
                case=0,
                ttc=math.inf,
                state=state,
                method="proposed",
                scan_t=scan_t,
            ).to_bytes()
        )
        clock.advance(MS)
        runner.tick(clock.now_ns(), 0.001)
    assert node.scan_to_force.count == 0


def test_figure_ratio_and_table():
    s = Section("x")
    f = s.add("p99", 3.0, "us", "reference", 2.0, "<= 1.5x", True)
    assert f.ratio == 1.5 and Figure("a", 1.0, "s").ratio is None
    assert Figure("a", 0.0, "s", "r", 0.0).ratio == 1.0
    text = format_sections([s])
    assert "1.50x" in text and "[met]" in text and "2.00 us (reference)" in text


def run_cli(*args, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", "daemon", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.parametrize(
    "args, message",
    [
        (("--only", "system,warp"), "unknown benchmark part(s) warp"),
        (("--duration", "0"), "--duration: must be > 0"),
        (("--set", "system.loop_spin_us=5000"), "loop_spin_us"),
    ],
)
def test_bench_bad_input_is_one_clear_line(args, message):
    r = run_cli("bench", *args, timeout=60)
    assert r.returncode == 2
    assert message in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_bench_quick_json_has_every_section_and_finite_figures():
    """The parts of the real system and its kernels; the executors part (process pools and a
    Dask cluster running experiment laps: minutes even when quick, 137 s at load 12) has its
    measurement tested in test_executor."""
    r = run_cli("bench", "--quick", "--json", "--only", "system,assist,transport,virtual")
    assert r.returncode == 0, r.stderr[-2000:]
    doc = json.loads(r.stdout)
    names = [s["name"] for s in doc["sections"]]
    for prefix in ("device loop", "end to end", "memory", "assist step", "transport", "virtual time"):
        assert any(n.startswith(prefix) for n in names), (prefix, names)
    for s in doc["sections"]:
        assert s["figures"], s["name"]
        for f in s["figures"]:
            assert isinstance(f["value"], (int, float)) and math.isfinite(f["value"]), (s["name"], f)
    loop = next(s for s in doc["sections"] if s["name"].startswith("device loop"))
    fig = {f["name"]: f for f in loop["figures"]}
    assert fig["achieved rate"]["value"] > 0 and fig["wake-up latency p99"]["goal"]
    # virtual time: readable and compiled measured in the same run, both against their goal
    virt = {f["name"]: f for f in next(s for s in doc["sections"] if s["name"].startswith("virtual time"))["figures"]}
    assert virt["readable speed per CPU second"]["goal"] and virt["compiled speed per CPU second"]["goal"]
    assert next(s for s in doc["sections"] if s["name"].startswith("virtual time"))["details"]["same_pose"]
    # the injected 50 ms shows in the scan link the assist measures
    e2e = next(s for s in doc["sections"] if s["name"].startswith("end to end"))
    link = {f["name"]: f for f in e2e["figures"]}["scan link p50 with injection (assist's view)"]
    assert link["value"] >= 50.0
    # every node process the bench started is gone
    ns = loop["details"]["namespace"]
    assert ns.startswith("bench/") and set(loop["details"]["pids"]) == {"device", "robot", "assist"}
    assert ns not in subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
