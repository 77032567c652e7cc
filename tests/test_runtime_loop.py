"""Clocks and the fixed-rate loop (deterministic with ManualClock; one short real-clock run)."""

from __future__ import annotations

import sys
import threading

import numpy as np
import pytest

from daemon.runtime.clock import Clock, ManualClock, RealClock, get_timer_slack_ns, set_timer_slack_ns
from daemon.runtime.loop import LoopRunner

MS = 1_000_000

STATS_KEYS = {
    "name",
    "period_s",
    "target_hz",
    "rate_hz",
    "latency_p50_us",
    "latency_p99_us",
    "latency_p999_us",
    "latency_max_us",
    "step_p50_us",
    "step_p99_us",
    "step_max_us",
    "missed",
    "window_ticks",
    "ticks_total",
    "missed_total",
    "heartbeat_ns",
    "running",
    "sched",
    "wakes_total",
}


class Recorder:
    """A step that records its calls and stops the loop after ``n`` of them."""

    def __init__(self, n, stop, on_call=None):
        self.n, self.stop, self.on_call = n, stop, on_call
        self.t, self.dt = [], []

    def __call__(self, t_ns, dt_s):
        self.t.append(t_ns)
        self.dt.append(dt_s)
        if self.on_call is not None:
            self.on_call(len(self.t) - 1, t_ns)
        if len(self.t) >= self.n:
            self.stop.set()


def run_loop(clock, period_s, n, on_call=None, **kw):
    stop = threading.Event()
    rec = Recorder(n, stop, on_call)
    loop = LoopRunner(clock, period_s, rec, name="test", **kw)
    loop.run(stop)
    return loop, rec


class LateClock(ManualClock):
    """ManualClock whose ``sleep_until`` wakes late by a scripted amount (ns) per call."""

    __slots__ = ("lateness", "calls")

    def __init__(self, lateness, t0_ns=0):
        super().__init__(t0_ns)
        self.lateness = list(lateness)
        self.calls = 0

    def sleep_until(self, t_ns):
        late = self.lateness[self.calls] if self.calls < len(self.lateness) else 0
        self.calls += 1
        self.set(max(self.now_ns(), t_ns + late))


def test_clocks_satisfy_the_protocol():
    assert isinstance(RealClock(), Clock)
    assert isinstance(ManualClock(), Clock)


def test_manual_clock():
    c = ManualClock(5)
    c.sleep_until(3)
    assert c.now_ns() == 5
    c.sleep_until(10)
    assert c.now_ns() == 10
    assert c.advance(7) == 17
    with pytest.raises(ValueError):
        c.advance(-1)
    with pytest.raises(ValueError):
        c.set(16)


def test_deadlines_exact_and_drift_free_over_10000_ticks():
    t0 = 123_456_789
    clock = ManualClock(t0)
    # each step also consumes 0.3 periods of time: deadlines must not move because of it
    loop, rec = run_loop(clock, 0.001, 10_000, on_call=lambda k, t: clock.advance(300_000))
    t = np.array(rec.t)
    np.testing.assert_array_equal(t, t0 + np.arange(10_000) * MS)
    assert rec.dt[0] == 0.001 and np.allclose(rec.dt, 0.001, rtol=0, atol=1e-12)
    s = loop.stats()
    assert s["missed"] == 0 and s["missed_total"] == 0 and s["ticks_total"] == 10_000
    assert s["latency_max_us"] == 0.0
    assert s["step_p50_us"] == pytest.approx(300.0)
    assert s["rate_hz"] == pytest.approx(1000.0)
    assert s["heartbeat_ns"] == t[-1] + 300_000


@pytest.mark.parametrize("stall_periods,expect_next", [(5.0, 105), (5.5, 106)])
def test_stall_in_step_skips_missed_deadlines_without_burst(stall_periods, expect_next):
    clock = ManualClock(0)
    stall_at = 100

    def on_call(k, t):
        if k == stall_at:
            clock.advance(int(stall_periods * MS))

    loop, rec = run_loop(clock, 0.001, 200, on_call=on_call)
    t = np.array(rec.t)
    assert t[stall_at] == stall_at * MS
    # the next call is at the first deadline not in the past, then the schedule resumes
    assert t[stall_at + 1] == expect_next * MS
    assert t[stall_at + 2] == (expect_next + 1) * MS
    assert np.all(np.diff(t) >= MS)  # never two calls within one period: no burst
    assert np.all((t % MS) == 0)  # every call is on a deadline of the original grid
    missed = loop.stats()["missed_total"]
    assert 4 <= missed <= 5 and missed == expect_next - stall_at - 1
    assert rec.dt[stall_at + 1] == pytest.approx((expect_next - stall_at) * 1e-3)


def test_late_wake_counts_missed_ticks_and_latency():
    # the 50th sleep wakes 5 periods late (a stalled process)
    lateness = [0] * 49 + [5 * MS]
    clock = LateClock(lateness)
    loop, rec = run_loop(clock, 0.001, 100)
    t = np.array(rec.t)
    assert t[49] == 49 * MS + 5 * MS
    # deadlines 50..53 are in the past when tick 49 ends; 54 is "now": it runs, no catch-up
    assert t[50] == 54 * MS
    s = loop.stats()
    assert s["missed_total"] == 4
    assert s["latency_max_us"] == pytest.approx(5000.0)
    # after the late tick the grid resumes: each deadline at most once, skipped ones never
    np.testing.assert_array_equal(t[50:], (54 + np.arange(50)) * MS)


def test_measured_dt_and_stats_on_known_latency_sequence():
    lateness_us = np.arange(100) * 7 % 250  # 0..243 µs, all < one period: no missed ticks
    clock = LateClock(lateness_us * 1000)
    loop, rec = run_loop(clock, 0.001, 100, window_s=1.0)
    t = np.array(rec.t)
    np.testing.assert_array_equal(t, np.arange(100) * MS + lateness_us * 1000)
    np.testing.assert_allclose(rec.dt[1:], np.diff(t) * 1e-9, rtol=0, atol=1e-12)
    s = loop.stats()
    assert set(s) == STATS_KEYS
    assert s["latency_p50_us"] == pytest.approx(np.percentile(lateness_us, 50))
    assert s["latency_p99_us"] == pytest.approx(np.percentile(lateness_us, 99))
    assert s["latency_p999_us"] == pytest.approx(np.percentile(lateness_us, 99.9))
    assert s["latency_max_us"] == pytest.approx(lateness_us.max())
    assert s["missed"] == 0 and s["window_ticks"] == 100
    assert s["rate_hz"] == pytest.approx(99 / ((t[-1] - t[0]) * 1e-9))


def test_the_reference_loop_answers_each_sample_line_with_its_running_totals():
    """daemon.bench.refloop --samples: one JSON line of the loop's totals per line read, at the
    moment it is read (the late wake above: 4 missed deadlines after 100 ticks)."""
    import io
    import json

    from daemon.bench.refloop import answer_samples

    loop, _ = run_loop(LateClock([0] * 49 + [5 * MS]), 0.001, 100)
    out = io.StringIO()
    answer_samples(loop, ["\n", "\n"], out)
    assert [json.loads(line) for line in out.getvalue().splitlines()] == [{"ticks_total": 100, "missed_total": 4}] * 2


def test_stats_window_slides():
    # window of 50 ticks; tick i wakes i µs late; a 3-period stall in tick 10 misses 3 deadlines
    lateness_us = np.arange(150)
    clock = LateClock(lateness_us * 1000)

    def on_call(k, t):
        if k == 10:
            clock.advance(3 * MS)

    loop, rec = run_loop(clock, 0.001, 150, on_call=on_call, window_s=0.05)
    t = np.array(rec.t)
    assert t[11] == 14 * MS + 11_000  # deadlines 11, 12, 13 skipped
    s = loop.stats()
    assert s["window_ticks"] == 50 and s["ticks_total"] == 150
    assert s["missed_total"] == 3
    assert s["missed"] == 0  # the stall has left the window
    assert s["latency_max_us"] == pytest.approx(149.0)
    assert s["latency_p50_us"] == pytest.approx(np.percentile(lateness_us[100:], 50))
    assert s["rate_hz"] == pytest.approx(49 / ((t[-1] - t[100]) * 1e-9))


def test_stats_before_any_tick():
    loop = LoopRunner(ManualClock(), 0.01, lambda t, dt: None, name="idle")
    s = loop.stats()
    assert set(s) == STATS_KEYS
    assert s["window_ticks"] == 0 and s["heartbeat_ns"] is None and s["running"] is False
    with pytest.raises(ValueError):
        LoopRunner(ManualClock(), 0.0, lambda t, dt: None)


def test_step_exception_propagates_and_loop_stops():
    def boom(t, dt):
        raise RuntimeError("boom")

    loop = LoopRunner(ManualClock(), 0.001, boom)
    with pytest.raises(RuntimeError):
        loop.run(threading.Event())
    assert loop.running is False


def test_real_clock_never_returns_before_the_deadline():
    for spin in (0, 200_000):
        c = RealClock(spin_ns=spin)
        for _ in range(5):
            deadline = c.now_ns() + 300_000
            c.sleep_until(deadline)
            assert c.now_ns() >= deadline
        c.sleep_until(c.now_ns() - 1)  # past deadline: returns at once


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="timer slack is a Linux prctl")
def test_real_clock_sets_timer_slack_per_thread():
    if get_timer_slack_ns() is None:
        pytest.skip("prctl(PR_GET_TIMERSLACK) unavailable")
    seen = {}

    def body():
        set_timer_slack_ns(50_000)
        seen["before"] = get_timer_slack_ns()
        c = RealClock()
        c.sleep_until(c.now_ns() + 10_000)
        seen["after"] = get_timer_slack_ns()

    th = threading.Thread(target=body)
    th.start()
    th.join()
    assert seen == {"before": 50_000, "after": 1}


def test_real_clock_loop_runs_briefly():
    """~0.3 s at 500 Hz on the real clock: it runs and reports; no timing assertions."""
    stop = threading.Event()
    calls = []
    loop = LoopRunner(RealClock(), 0.002, lambda t, dt: calls.append(dt), name="real")
    th = loop.start_thread(stop)
    timer = threading.Timer(0.3, stop.set)
    timer.start()
    th.join(timeout=10)
    timer.cancel()
    assert not th.is_alive()
    assert len(calls) >= 30
    s = loop.stats()
    assert set(s) == STATS_KEYS
    assert s["ticks_total"] == len(calls) and s["heartbeat_ns"] is not None and not s["running"]
    assert all(dt > 0 for dt in calls)


@pytest.mark.parametrize("rt_priority", [0, 10])
def test_loop_reports_the_scheduling_policy_its_thread_really_has(rt_priority):
    import os

    seen, stop = [], threading.Event()

    def step(t, dt):
        seen.append(os.sched_getscheduler(0))
        if len(seen) >= 5:
            stop.set()

    loop = LoopRunner(ManualClock(), 0.001, step, rt_priority=rt_priority)
    loop.start_thread(stop).join(10)
    fifo = all(p == os.SCHED_FIFO for p in seen)
    assert seen and loop.stats()["sched"] == (f"fifo:{rt_priority}" if fifo else "other")
    if rt_priority == 0:
        assert not fifo  # never asked for (this test process runs SCHED_OTHER)
    assert os.sched_getscheduler(0) != os.SCHED_FIFO  # only the loop's own thread changes


# ------------------------------------------------------------------ event-driven wake-ups
def test_a_wake_event_runs_on_wake_between_deadlines_without_moving_them():
    """Period 3 s on the real clock: each wake event set after a tick is served before the next
    tick (the order of calls, not their times, is asserted); the ticks stay on their deadlines."""
    stop = threading.Event()
    wake = threading.Event()
    calls: list[tuple[str, int]] = []
    served = threading.Semaphore(0)

    def on_wake(t, dt):
        calls.append(("wake", t))
        served.release()

    def step(t, dt):
        calls.append(("tick", t))
        if sum(kind == "tick" for kind, _ in calls) == 2:
            stop.set()
        else:
            wake.set()  # an arrival right after the tick, from the same thread

    loop = LoopRunner(RealClock(), 3.0, step, name="wake", wake=wake, on_wake=on_wake)
    th = loop.start_thread(stop)
    assert served.acquire(timeout=30)
    for _ in range(3):  # three more arrivals from another thread, each served before the next tick
        wake.set()
        assert served.acquire(timeout=30)
    th.join(timeout=30)
    kinds = [k for k, _ in calls]
    assert kinds == ["tick", "wake", "wake", "wake", "wake", "tick"], kinds
    assert loop.wakes_total == 4 and loop.stats()["wakes_total"] == 4 and loop.ticks_total == 2
    ticks = [t for k, t in calls if k == "tick"]
    assert all(ticks[0] < t < ticks[1] for k, t in calls if k == "wake")


def test_wake_and_on_wake_go_together():
    with pytest.raises(ValueError, match="go together"):
        LoopRunner(ManualClock(), 0.01, lambda t, dt: None, wake=threading.Event())


def test_node_runner_wake_runs_the_waking_tasks_with_their_own_dt():
    from daemon.runtime.scheduler import NodeRunner, Task

    calls = []
    box = object()

    class Node:
        def all_tasks(self):
            return [
                Task("periodic", 0.01, lambda t, dt: calls.append(("periodic", t, dt))),
                Task("woken", 0.005, lambda t, dt: calls.append(("woken", t, dt)), wake=box),
            ]

    runner = NodeRunner(Node())
    assert runner.base_period_s == 0.005 and runner.wake_boxes() == [box]
    runner.tick(0, 0.005)  # both run; dt = their periods on a first run
    runner.wake(2 * MS)  # only the waking task, dt since its own last run
    runner.tick(5 * MS, 0.005)  # the waking task again (every tick), dt since the wake
    assert calls == [("periodic", 0, 0.01), ("woken", 0, 0.005), ("woken", 2 * MS, 0.002), ("woken", 5 * MS, 0.003)]
