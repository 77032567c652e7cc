"""Running a node's declared tasks: :class:`Task` and :class:`NodeRunner`.

A node declares its periodic work as :class:`Task` objects; :class:`NodeRunner` calls the due
tasks from one base tick (the greatest common divisor of their periods), so the same node runs
in a real-time process (:mod:`daemon.runtime.host`, driven by a
:class:`~daemon.runtime.loop.LoopRunner`) or in virtual time (:mod:`daemon.virtual`).

A task may also name a mailbox it *wakes on* (``wake``): a real-time executor then calls it as
soon as a sample arrives there (:meth:`NodeRunner.wake`) instead of at its next period; the
period stays as the deadline for staleness checks.  The virtual executor ignores ``wake`` and
keeps the periodic schedule, so virtual runs stay exactly reproducible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from typing import Any, Callable

__all__ = ["Task", "NodeRunner"]


@dataclass(frozen=True)
class Task:
    """A periodic piece of node work: ``fn(t_ns, dt_s)`` every ``period_s``.

    ``wake``: a latest-value mailbox (:class:`~daemon.runtime.bus.Latest`) whose arrivals also
    run the task at once in real time (None: periodic only).
    """

    name: str
    period_s: float
    fn: Callable[[int, float], None]
    wake: Any = None


def base_period(periods: list[float]) -> float:
    """Greatest common divisor of the periods (s), on rationals with denominators <= 1e6."""
    fractions = [Fraction(p).limit_denominator(1_000_000) for p in periods]
    base = fractions[0]
    for p in fractions[1:]:
        base = Fraction(
            math.gcd(base.numerator * p.denominator, p.numerator * base.denominator), base.denominator * p.denominator
        )
    return float(base)


class NodeRunner:
    """Runs a node's tasks from one base tick.

    ``tick(t_ns, dt)`` is what an executor calls every base period; each task runs on every
    k-th tick and receives the measured time since its own previous run (its period on the
    first run).  ``wake(t_ns)`` runs the tasks that wake on arrivals, with the same bookkeeping.
    """

    def __init__(self, node):
        self.node = node
        self.tasks: list[Task] = node.all_tasks()
        self.base_period_s = base_period([t.period_s for t in self.tasks])
        self._every = [max(1, round(t.period_s / self.base_period_s)) for t in self.tasks]
        self._last: list[int | None] = [None] * len(self.tasks)
        self._k = 0
        self.wakers = [i for i, t in enumerate(self.tasks) if t.wake is not None]

    @property
    def ticks(self) -> int:
        """Base ticks run so far."""
        return self._k

    def wake_boxes(self) -> list:
        """The mailboxes whose arrivals should call :meth:`wake`."""
        return [self.tasks[i].wake for i in self.wakers]

    def _run(self, i: int, t_ns: int) -> None:
        task, last = self.tasks[i], self._last[i]
        self._last[i] = t_ns
        task.fn(t_ns, task.period_s if last is None else (t_ns - last) * 1e-9)

    def tick(self, t_ns: int, dt: float) -> None:
        """Run every task that is due on this tick.  For the device this is the 1 kHz path."""
        k = self._k
        self._k = k + 1
        for i, every in enumerate(self._every):
            if k % every == 0:
                self._run(i, t_ns)

    def wake(self, t_ns: int, dt: float = 0.0) -> None:
        """A sample arrived on a wake mailbox: run the tasks that wake on arrivals now."""
        for i in self.wakers:
            self._run(i, t_ns)
