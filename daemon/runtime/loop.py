"""A fixed-rate loop on absolute deadlines.

``LoopRunner(clock, period_s, step)`` calls ``step(t_ns, dt_s)`` at ``t0 + k·period``:

* ``t_ns`` is the measured wake-up time (``clock.now_ns()`` right after the sleep), ``dt_s`` the
  measured time since the previous call (the nominal period on the first call);
* deadlines never drift: they are computed from ``t0`` and ``k``, not from the last wake-up;
* when a step (or a stall of the process) runs past one or more deadlines, those deadlines are
  SKIPPED and counted as missed ticks; the next call is at the first deadline that is not in
  the past.  There is never a burst of catch-up calls.

With ``wake`` (a :class:`threading.Event`) and ``on_wake``, the runner also waits for events
between deadlines: when ``wake`` is set (e.g. by a subscription callback that just stored a
sample), it is cleared and ``on_wake(t_ns, dt_s)`` runs at once; the deadlines stay where they
are, so the periodic step still runs on time (a timeout for staleness checks).  Wake-ups are
counted (``wakes_total``), not recorded as ticks.

Per tick the runner writes three numbers into preallocated ring buffers (``array.array``):
wake time, wake-up lateness and step duration, plus the missed count.  Percentiles are only
computed when :meth:`LoopRunner.stats` is called.
"""

from __future__ import annotations

import array
import threading
from typing import Callable

import numpy as np

from .clock import Clock, set_realtime, set_thread_name, thread_policy

__all__ = ["LoopRunner"]

StepFn = Callable[[int, float], object]


class LoopRunner:
    """Run ``step(t_ns, dt_s)`` every ``period_s`` on ``clock`` until a stop event is set.

    ``window_s`` is the length of the sliding window that :meth:`stats` summarises (rounded to
    whole ticks, at least 16).  ``rt_priority`` > 0: the loop thread asks for SCHED_FIFO at that
    priority when it starts (refused without privileges: it then runs as before, ``sched`` says so).
    """

    def __init__(
        self,
        clock: Clock,
        period_s: float,
        step: StepFn,
        *,
        name: str = "loop",
        window_s: float = 2.0,
        rt_priority: int = 0,
        wake: threading.Event | None = None,
        on_wake: StepFn | None = None,
    ):
        if not period_s > 0:
            raise ValueError("period_s must be > 0")
        self.clock = clock
        self.period_s = float(period_s)
        self.period_ns = max(1, round(period_s * 1e9))
        self.step = step
        if (wake is None) != (on_wake is None):
            raise ValueError("wake and on_wake go together")
        self.wake, self.on_wake = wake, on_wake
        self.wakes_total = 0
        self.name = name
        self.rt_priority = rt_priority  # > 0: the loop thread asks for SCHED_FIFO at this priority
        self.sched = "other"  # the policy the loop thread got
        n = max(16, round(window_s / self.period_s))
        self._n = n
        self._wake = array.array("q", bytes(8 * n))  # wake time of the tick, ns
        self._late = array.array("q", bytes(8 * n))  # wake time - deadline, ns
        self._busy = array.array("q", bytes(8 * n))  # step duration, ns
        self._miss = array.array("q", bytes(8 * n))  # deadlines skipped after this tick
        self._i = 0  # ticks written (= total calls of step)
        self.missed_total = 0
        self.heartbeat_ns: int | None = None  # end of the last completed step
        self.started_ns: int | None = None
        self.running = False

    # ------------------------------------------------------------------ the loop
    def run(self, stop_event: threading.Event) -> None:
        """Run until ``stop_event`` is set (checked once per tick).  Exceptions from ``step``
        propagate (the loop stops)."""
        clock, step, period = self.clock, self.step, self.period_ns
        now = clock.now_ns
        sleep_until = clock.sleep_until
        wake_buf, late_buf, busy_buf, miss_buf, n = self._wake, self._late, self._busy, self._miss, self._n
        is_set = stop_event.is_set
        set_thread_name(self.name)  # visible in top -H / ps -L and /proc/<pid>/task/*/comm
        self.sched = set_realtime(self.rt_priority) if self.rt_priority > 0 else thread_policy()
        prepare = getattr(clock, "prepare_thread", None)
        if prepare is not None:  # e.g. RealClock: timer slack, before the first deadline
            prepare()
        t0 = now()
        self.started_ns = t0
        k = 0
        deadline = t0
        prev = None
        i = self._i
        self.running = True
        try:
            while not is_set():
                d = deadline
                if self.wake is not None:
                    self._serve_wakes(d)
                sleep_until(d)
                t = now()
                dt = self.period_s if prev is None else (t - prev) * 1e-9
                prev = t
                step(t, dt)
                end = now()
                self.heartbeat_ns = end
                # next deadline is k+1 unless the step (or a stall) already ran past it:
                # then skip to the first deadline >= end and count the skipped ones
                k += 1
                deadline = t0 + k * period
                missed = 0
                if end > deadline:
                    k_next = -((t0 - end) // period)  # ceil((end - t0) / period)
                    missed = k_next - k
                    k = k_next
                    deadline = t0 + k * period
                    self.missed_total += missed
                j = i % n
                wake_buf[j] = t
                late_buf[j] = t - d
                busy_buf[j] = end - t
                miss_buf[j] = missed
                i += 1
                self._i = i
        finally:
            self.running = False

    def _serve_wakes(self, deadline_ns: int) -> None:
        """Until ``deadline_ns``: wait for the wake event, run ``on_wake`` on each."""
        now, wake = self.clock.now_ns, self.wake
        prev = None
        while (left := deadline_ns - now()) > 0 and wake.wait(left * 1e-9):
            wake.clear()  # before the call: an arrival during it wakes the next wait
            t = now()
            self.on_wake(t, 0.0 if prev is None else (t - prev) * 1e-9)
            prev = t
            self.wakes_total += 1

    @property
    def ticks_total(self) -> int:
        return self._i

    def start_thread(self, stop_event: threading.Event, *, daemon: bool = True) -> threading.Thread:
        """Run the loop on a new thread (named after the loop) and return the thread."""
        th = threading.Thread(target=self.run, args=(stop_event,), name=self.name, daemon=daemon)
        th.start()
        return th

    # ------------------------------------------------------------------ statistics
    def stats(self) -> dict:
        """Summary of the last window of ticks, plus totals.

        Keys: ``name``, ``period_s``, ``target_hz``, ``rate_hz`` (achieved over the window),
        ``latency_p50_us``/``latency_p99_us``/``latency_p999_us``/``latency_max_us`` (wake-up lateness vs the
        deadline), ``step_p50_us``/``step_p99_us``/``step_max_us`` (step duration),
        ``missed`` (deadlines skipped in the window), ``window_ticks``, ``ticks_total``,
        ``missed_total``, ``heartbeat_ns``, ``running``, ``sched`` (the loop thread's policy:
        ``"other"``, ``"fifo:<prio>"``, ...).
        """
        count = min(self._i, self._n)
        out = {
            "name": self.name,
            "period_s": self.period_s,
            "target_hz": 1.0 / self.period_s,
            "rate_hz": 0.0,
            "latency_p50_us": 0.0,
            "latency_p99_us": 0.0,
            "latency_p999_us": 0.0,
            "latency_max_us": 0.0,
            "step_p50_us": 0.0,
            "step_p99_us": 0.0,
            "step_max_us": 0.0,
            "missed": 0,
            "window_ticks": count,
            "ticks_total": self._i,
            "missed_total": self.missed_total,
            "heartbeat_ns": self.heartbeat_ns,
            "running": self.running,
            "sched": self.sched,
            "wakes_total": self.wakes_total,
        }
        if count == 0:
            return out
        # copy first: the loop thread may be writing while we read
        wake = np.frombuffer(self._wake, np.int64)[:count].copy()
        late = np.frombuffer(self._late, np.int64)[:count].copy()
        busy = np.frombuffer(self._busy, np.int64)[:count].copy()
        miss = np.frombuffer(self._miss, np.int64)[:count].copy()
        lat = np.percentile(late, [50, 99, 99.9]) * 1e-3
        bz = np.percentile(busy, [50, 99]) * 1e-3
        out.update(
            latency_p50_us=float(lat[0]),
            latency_p99_us=float(lat[1]),
            latency_p999_us=float(lat[2]),
            latency_max_us=float(late.max()) * 1e-3,
            step_p50_us=float(bz[0]),
            step_p99_us=float(bz[1]),
            step_max_us=float(busy.max()) * 1e-3,
            missed=int(miss.sum()),
        )
        if count >= 2:
            span = int(wake.max() - wake.min())
            if span > 0:
                out["rate_hz"] = (count - 1) * 1e9 / span
        return out
