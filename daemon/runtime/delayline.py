"""Real-time side of latency injection: a thread that puts messages at their delivery time."""

from __future__ import annotations

import heapq
import itertools
import threading
import time

from daemon.runtime.shaping import LinkShaper


class DelayLine:
    """One thread per process: ``at(t_ns, fn, payload)`` calls ``fn(payload)`` at monotonic t_ns."""

    def __init__(self, name: str = "delay-line"):
        self._heap: list = []
        self._seq = itertools.count()
        self._cv = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def at(self, t_ns: int, fn, payload: bytes) -> None:
        with self._cv:
            heapq.heappush(self._heap, (t_ns, next(self._seq), fn, payload))
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._closed and (not self._heap or self._heap[0][0] > time.monotonic_ns()):
                    wait = None if not self._heap else (self._heap[0][0] - time.monotonic_ns()) * 1e-9
                    self._cv.wait(timeout=wait)
                if self._closed:
                    return
                _, _, fn, payload = heapq.heappop(self._heap)
            try:
                fn(payload)
            except Exception:  # a closed session at shutdown: nothing left to deliver to
                pass

    def pending(self) -> int:
        with self._cv:
            return len(self._heap)

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify()
        self._thread.join(1.0)


class ShapedPublisher:
    """A publisher whose messages pass through a :class:`LinkShaper` first."""

    __slots__ = ("inner", "shaper", "line", "now")

    def __init__(self, inner, shaper: LinkShaper, line: DelayLine, now=time.monotonic_ns):
        self.inner, self.shaper, self.line, self.now = inner, shaper, line, now

    def put(self, payload: bytes) -> None:
        if not self.shaper.params.active:
            self.inner.put(payload)
            return
        now = self.now()
        deliver = self.shaper.schedule(now)
        if deliver is None:
            return  # injected loss or outage
        if deliver <= now:
            self.inner.put(payload)
        else:
            self.line.at(deliver, self.inner.put, payload)
