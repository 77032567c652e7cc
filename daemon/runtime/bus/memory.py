"""The bus inside one process: :class:`InMemoryNetwork` (what several buses share) and
:class:`InMemoryBus` (synchronous delivery into the same mailbox types as the real bus).

Key expressions are matched by Zenoh's own rule (:func:`~daemon.runtime.bus.zenoh.keyexpr_intersects`,
zenoh imported on first use), so a key the real bus would refuse is refused here too.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Callable

from .mailbox import Inbox, Latest, QueryInbox
from .protocol import BusError, ClosingBus, Query, Replies, has_wildcard
from .zenoh import keyexpr_intersects

__all__ = ["InMemoryNetwork", "InMemoryBus", "PendingQuery"]

_mono = time.monotonic_ns


class PendingQuery:
    """A query posted on an :class:`InMemoryNetwork`: ``replies`` fill in as the queryables
    answer; ``done()`` is True once every queryable that accepted it finished."""

    def __init__(self, events: list[threading.Event], replies: Replies):
        self._events, self.replies = events, replies

    def done(self) -> bool:
        return all(e.is_set() for e in self._events)

    def wait(self, timeout_s: float) -> bool:
        """Wait (real time, at most ``timeout_s`` in all) until done; whether it is."""
        deadline = time.monotonic() + float(timeout_s)
        for e in self._events:
            e.wait(max(0.0, deadline - time.monotonic()))
        return self.done()

    def result(self) -> Replies:
        """A copy of the replies so far (later answers do not change it)."""
        return Replies(list(self.replies), list(self.replies.errors))


class _MemQuery(Query):
    __slots__ = ("_replies", "_done")

    def __init__(self, key, payload, arrival_ns, default_key, replies: Replies, done: threading.Event):
        super().__init__(key, payload, arrival_ns, default_key)
        self._replies, self._done = replies, done

    def _send(self, key, payload):
        if not keyexpr_intersects(key, self.key):
            return False  # Zenoh refuses replies outside the query's key expression too
        self._replies.append((key, payload))
        return True

    def _send_err(self, payload):
        self._replies.errors.append(payload)
        return True

    def _finish(self):
        self._done.set()


class InMemoryNetwork:
    """What several :class:`InMemoryBus` instances share: subscriptions, queryables, tokens.

    ``version`` changes whenever the subscriptions change (a key for caches of
    :meth:`subscribers`)."""

    def __init__(self, clock=None):
        self.clock = clock
        self.lock = threading.RLock()
        self.subs: list[tuple[str, Any, Callable]] = []  # (key, owner bus, deliver(key, payload))
        self.queryables: list[tuple[str, Any, QueryInbox]] = []
        self.tokens: list[tuple[str, Any]] = []
        self.version = 0

    def now_ns(self) -> int:
        return self.clock.now_ns() if self.clock is not None else _mono()

    def bus(self) -> "InMemoryBus":
        return InMemoryBus(network=self)

    def subscribe(self, key: str, owner: Any, deliver: Callable[[str, bytes], None]) -> None:
        keyexpr_intersects(key, key)  # refuses an invalid key expression, as Zenoh would
        with self.lock:
            self.subs.append((key, owner, deliver))
            self.version += 1

    def subscribers(self, key: str) -> tuple[Callable[[str, bytes], None], ...]:
        """The delivery functions of every subscription matching ``key``."""
        with self.lock:
            return tuple(d for k, _, d in self.subs if keyexpr_intersects(k, key))

    def post_query(self, selector: str, payload: bytes | None, arrival_ns: int) -> PendingQuery:
        """Queue a query in every matching queryable (stamped ``arrival_ns``); a full
        queryable refuses it (counted there) and is not waited for."""
        key = selector.split("?", 1)[0]
        with self.lock:
            boxes = [(k, b) for k, _, b in self.queryables if keyexpr_intersects(k, key)]
        replies, events = Replies(), []
        body = None if payload is None else bytes(payload)
        for qkey, box in boxes:
            done = threading.Event()
            q = _MemQuery(key, body, arrival_ns, None if has_wildcard(qkey) else qkey, replies, done)
            if box.deliver(q, arrival_ns):
                events.append(done)
        return PendingQuery(events, replies)

    def forget(self, owner: Any) -> None:
        """Drop everything ``owner`` (a closed bus) declared."""
        with self.lock:
            self.subs = [s for s in self.subs if s[1] is not owner]
            self.queryables = [q for q in self.queryables if q[1] is not owner]
            self.tokens = [t for t in self.tokens if t[1] is not owner]
            self.version += 1


class _MemPublisher:
    __slots__ = ("_bus", "key")

    def __init__(self, bus, key):
        self._bus, self.key = bus, key

    def put(self, payload: bytes) -> None:
        self._bus._put(self.key, bytes(payload))


class _MemToken:
    __slots__ = ("_net", "_entry")

    def __init__(self, net, entry):
        self._net, self._entry = net, entry

    def close(self) -> None:
        with self._net.lock:
            if self._entry in self._net.tokens:
                self._net.tokens.remove(self._entry)


class InMemoryBus(ClosingBus):
    """A :class:`~daemon.runtime.bus.Bus` inside one process: ``put`` delivers synchronously,
    in the caller's thread, to every matching mailbox on the same :class:`InMemoryNetwork`;
    arrival times come from the network's clock (``clock.now_ns()``; monotonic time if no clock).

    ``get`` queues the query in every matching :class:`QueryInbox` and waits (real time, up to
    ``timeout_s``) until all were answered, so it needs the serving node's loop running on
    another thread; with no matching queryable it returns at once.
    """

    supports_shaping = False  # no sending-side latency injection (the virtual bus has its own)

    def __init__(self, clock=None, *, network: InMemoryNetwork | None = None):
        if network is None:
            network = InMemoryNetwork(clock)
        elif clock is not None and network.clock is None:
            network.clock = clock
        self.network = network
        self._closed = False

    def sibling(self) -> "InMemoryBus":
        """Another bus on the same network (another node of the same test)."""
        return InMemoryBus(network=self.network)

    def _check(self):
        if self._closed:
            raise BusError("bus is closed")

    def _put(self, key: str, payload: bytes) -> None:
        self._check()
        for deliver in self.network.subscribers(key):
            deliver(key, payload)

    def _subscribe(self, key: str, deliver: Callable[[str, bytes], None]) -> None:
        self._check()
        self.network.subscribe(key, self, deliver)

    def publisher(self, key: str) -> _MemPublisher:
        self._check()
        return _MemPublisher(self, key)

    def put(self, key: str, payload: bytes) -> None:
        """One-off put (convenience for tests)."""
        self._put(key, bytes(payload))

    def latest(self, key: str, admit=None) -> Latest:
        box = Latest(key, admit)
        now = self.network.now_ns
        self._subscribe(key, lambda k, p: box.deliver(p, now()))
        return box

    def inbox(self, key: str, size: int = 16) -> Inbox:
        box = Inbox(key, size)
        now = self.network.now_ns
        self._subscribe(key, lambda k, p: box.deliver(k, p, now()))
        return box

    def queryable(self, key: str, size: int = 16) -> QueryInbox:
        self._check()
        box = QueryInbox(key, size, lambda raw, t: raw)  # raw is already a query
        with self.network.lock:
            self.network.queryables.append((key, self, box))
        return box

    def liveliness_token(self, key: str) -> _MemToken:
        self._check()
        entry = (key, self)
        with self.network.lock:
            self.network.tokens.append(entry)
        return _MemToken(self.network, entry)

    def get(self, selector: str, payload: bytes | None = None, timeout_s: float = 2.0) -> Replies:
        self._check()
        pending = self.network.post_query(selector, payload, self.network.now_ns())
        pending.wait(timeout_s)
        return pending.result()

    def liveliness_get(self, selector: str, timeout_s: float = 2.0) -> list[str]:
        self._check()
        with self.network.lock:
            return sorted({k for k, _ in self.network.tokens if keyexpr_intersects(k, selector)})

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.network.forget(self)
