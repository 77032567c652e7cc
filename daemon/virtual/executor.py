"""The event queue of virtual time: one heap, executed in (time, class, creation) order.

Every event is a heap entry ``(time_ns, order, sequence_no, action, arg)``.  ``order`` is the
event's class within one instant: node ticks first (device, robot, assist: :data:`TICK` + the
node's index), then message deliveries (:data:`DELIVERY`, FIFO by creation), then samplers
(:data:`SAMPLE`: recorders, ``on_sample``, ``at``).  The clock is set to an event's time before
it runs; nothing here reads the wall clock.
"""

from __future__ import annotations

import heapq
import itertools
from typing import Any, Callable

from daemon.runtime.clock import ManualClock

__all__ = ["TICK", "DELIVERY", "SAMPLE", "EventQueue", "Periodic"]

TICK = 0  # + node index
DELIVERY = 10
SAMPLE = 20


class Periodic:
    """A repeating event (a node's tick or a sampler): ``fn(t_ns)`` every ``period_ns``;
    :meth:`cancel` stops it before its next run."""

    __slots__ = ("fn", "period_ns", "order", "cancelled")

    def __init__(self, fn: Callable[[int], None], period_ns: int, order: int):
        if period_ns <= 0:
            raise ValueError(f"period must be > 0 ns, got {period_ns}")
        self.fn, self.period_ns, self.order, self.cancelled = fn, int(period_ns), order, False

    def cancel(self) -> None:
        """No further runs."""
        self.cancelled = True


class EventQueue:
    """Events on a :class:`~daemon.runtime.clock.ManualClock` that only this queue moves."""

    def __init__(self, clock: ManualClock):
        self.clock = clock
        self._heap: list = []
        self._count = itertools.count()
        self.executed = 0  # events run so far

    def push(self, t_ns: int, order: int, fn: Callable[[Any], None], arg: Any = None) -> None:
        """Run ``fn(arg)`` at ``t_ns`` (never before now) in class ``order``."""
        heapq.heappush(self._heap, (max(t_ns, self.clock.now_ns()), order, next(self._count), fn, arg))

    def every(self, periodic: Periodic, first_ns: int) -> Periodic:
        """Run ``periodic`` at ``first_ns`` and every period after it, until cancelled."""
        self.push(first_ns, periodic.order, self._repeat, periodic)
        return periodic

    def _repeat(self, periodic: Periodic) -> None:
        if periodic.cancelled:
            return
        t = self.clock.now_ns()
        # the next run first (one period ahead, so never before now): a run that raises is not
        # run again when the queue resumes
        heapq.heappush(self._heap, (t + periodic.period_ns, periodic.order, next(self._count), self._repeat, periodic))
        periodic.fn(t)

    def run_to(self, t_end_ns: int) -> None:
        """Execute every event with time <= ``t_end_ns`` in order; the clock ends at
        ``t_end_ns`` (or later, if it was already later)."""
        heap, clock = self._heap, self.clock
        while heap and heap[0][0] <= t_end_ns:
            t, _order, _seq, fn, arg = heapq.heappop(heap)
            clock.set(t)
            fn(arg)
            self.executed += 1
        if clock.now_ns() < t_end_ns:
            clock.set(t_end_ns)
