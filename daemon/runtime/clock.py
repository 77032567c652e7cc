"""Clocks: time is always an argument.

Every node and loop takes a :class:`Clock`.  :class:`RealClock` is the monotonic clock of the
host; :class:`ManualClock` only moves when told to: by hand in tests (its ``sleep_until`` just
jumps to the deadline, so a loop driven by it runs as fast as the CPU allows and is fully
deterministic) and by the event queue of virtual time (:mod:`daemon.virtual`), where the
nodes read it and never sleep.
"""

from __future__ import annotations

import ctypes
import os
import sys
import threading
import time
from typing import Protocol, runtime_checkable

__all__ = [
    "Clock",
    "RealClock",
    "ManualClock",
    "set_timer_slack_ns",
    "get_timer_slack_ns",
    "set_thread_name",
    "set_realtime",
    "thread_policy",
]

PR_SET_NAME = 15
PR_SET_TIMERSLACK = 29
PR_GET_TIMERSLACK = 30


@runtime_checkable
class Clock(Protocol):
    def now_ns(self) -> int:
        """Current time in ns (monotonic, arbitrary origin)."""

    def sleep_until(self, t_ns: int) -> None:
        """Return at (or as soon as possible after) ``t_ns``; return at once if it has passed."""


_libc = None


def _prctl(option: int, arg=0) -> int | None:
    """``prctl(option, arg)`` (``arg`` an int or a ctypes value), None where unavailable."""
    global _libc
    if not sys.platform.startswith("linux"):
        return None
    try:
        if _libc is None:
            _libc = ctypes.CDLL(None, use_errno=True)  # the process namespace holds libc
        return int(_libc.prctl(option, arg if isinstance(arg, ctypes._SimpleCData) else ctypes.c_ulong(arg), 0, 0, 0))
    except Exception:
        return None


def set_timer_slack_ns(slack_ns: int = 1) -> bool:
    """Set the calling thread's timer slack (Linux ``prctl(PR_SET_TIMERSLACK)``).

    The default slack is 50 µs, which adds up to ~50 µs to every ``time.sleep`` wake-up.
    Returns True on success; any failure (not Linux, no libc, refused) returns False.
    """
    return _prctl(PR_SET_TIMERSLACK, slack_ns) == 0


def set_thread_name(name: str) -> bool:
    """Name the calling OS thread (Linux ``prctl(PR_SET_NAME)``, at most 15 bytes kept), so
    ``top -H`` and ``/proc/<pid>/task/<tid>/comm`` show it.  Returns True on success."""
    return _prctl(PR_SET_NAME, ctypes.c_char_p(name.encode()[:15])) == 0


def set_realtime(priority: int) -> str:
    """Ask for SCHED_FIFO at ``priority`` (1-99) for the calling thread; return the policy it
    runs under afterwards (:func:`thread_policy`).  Refused (no CAP_SYS_NICE / RLIMIT_RTPRIO,
    or systemd's RestrictRealtime=): nothing changes and the caller carries on.  The thread must
    sleep most of the time (a FIFO thread that never blocks starves its CPU; the kernel's RT
    throttling leaves others 5 %)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError, ValueError):
        pass
    return thread_policy()


def thread_policy() -> str:
    """The calling thread's scheduling policy: ``"fifo:<prio>"``, ``"rr:<prio>"`` or ``"other"``
    (also under systemd's CPUSchedulingPolicy=, which the threads inherit)."""
    try:
        policy = os.sched_getscheduler(0)
        prio = os.sched_getparam(0).sched_priority
    except (AttributeError, OSError):
        return "other"
    return {os.SCHED_FIFO: f"fifo:{prio}", os.SCHED_RR: f"rr:{prio}"}.get(policy, "other")


def get_timer_slack_ns() -> int | None:
    """The calling thread's timer slack in ns (Linux), or None."""
    r = _prctl(PR_GET_TIMERSLACK)
    return r if r is not None and r >= 0 else None


class RealClock:
    """The host's monotonic clock.

    ``sleep_until`` sleeps with ``time.sleep`` until ``spin_ns`` before the deadline and
    busy-waits the rest (default 0: sleep only, as ``system.loop_spin_us``; a spin of 200 µs
    gives ~1 µs wake-up jitter for ~20 % of a core at 1 kHz, measured by ``ttc-assist bench``).
    The first ``sleep_until`` on each thread sets that thread's timer slack to 1 ns
    (``timer_slack_ns``; None leaves it alone).
    """

    __slots__ = ("spin_ns", "timer_slack_ns", "_slack_threads")

    def __init__(self, spin_ns: int = 0, timer_slack_ns: int | None = 1):
        if spin_ns < 0:
            raise ValueError("spin_ns must be >= 0")
        self.spin_ns = int(spin_ns)
        self.timer_slack_ns = timer_slack_ns
        self._slack_threads: set[int] = set()

    @staticmethod
    def now_ns() -> int:
        return time.monotonic_ns()

    def prepare_thread(self) -> None:
        """Set the calling thread's timer slack now (else done by its first ``sleep_until``)."""
        tid = threading.get_ident()
        if self.timer_slack_ns is not None and tid not in self._slack_threads:
            self._slack_threads.add(tid)
            set_timer_slack_ns(self.timer_slack_ns)

    def sleep_until(self, t_ns: int) -> None:
        if self.timer_slack_ns is not None and threading.get_ident() not in self._slack_threads:
            self.prepare_thread()
        now = time.monotonic_ns
        remaining = t_ns - now()
        if remaining <= 0:
            return
        coarse = remaining - self.spin_ns
        if coarse > 0:
            time.sleep(coarse * 1e-9)
        while now() < t_ns:
            pass


class ManualClock:
    """A clock that only moves when told to (:meth:`advance`, :meth:`set`) or when slept on.

    Parameters
    ----------
    t0_ns : int, optional
        Time at the start, ns.
    """

    __slots__ = ("_t",)

    def __init__(self, t0_ns: int = 0):
        self._t = int(t0_ns)

    def now_ns(self) -> int:
        return self._t

    def sleep_until(self, t_ns: int) -> None:
        if t_ns > self._t:
            self._t = int(t_ns)

    def advance(self, dt_ns: int) -> int:
        """Move time forward by ``dt_ns`` (>= 0); return the new time."""
        if dt_ns < 0:
            raise ValueError("time never goes backwards")
        self._t += int(dt_ns)
        return self._t

    def set(self, t_ns: int) -> None:
        """Move time to ``t_ns`` (never backwards: ValueError)."""
        if t_ns < self._t:
            raise ValueError("time never goes backwards")
        self._t = int(t_ns)
