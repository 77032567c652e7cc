"""Mailboxes: what the delivery side (a network callback, or the in-memory network) stores
into and the node's loop takes from.  Delivery never blocks and never raises into the caller.
"""

from __future__ import annotations

import collections
import threading
from typing import Any, Callable

from .protocol import Query

__all__ = ["Latest", "Inbox", "QueryInbox"]


class Latest:
    """Latest-value mailbox of ``(item, arrival_ns)``.

    Without ``admit`` the item is the payload.  With ``admit(payload) -> item | None`` (e.g. a
    strict decoder with ordering, :class:`daemon.nodes.base.Subscription`), the payload is
    checked on delivery and only an admitted item replaces the slot: a refused payload (None)
    never displaces the latest valid one, whatever the rate of refused payloads.  If the owner
    set ``waker`` (a :class:`threading.Event`), each stored item sets it (an event-driven loop
    wakes).
    """

    __slots__ = ("key", "_slot", "_taken", "received", "waker", "_admit")

    def __init__(self, key: str, admit: Callable[[bytes], Any] | None = None):
        self.key = key
        self._slot: tuple[Any, int] | None = None
        self._taken: tuple[Any, int] | None = None
        self.received = 0  # samples delivered, admitted or not (informational)
        self.waker: threading.Event | None = None
        self._admit = admit

    def deliver(self, payload: bytes, arrival_ns: int) -> None:
        """Store a sample (the delivery side's only call)."""
        self.received += 1
        item = payload if self._admit is None else self._admit(payload)
        if item is None:
            return
        self._slot = (item, arrival_ns)  # one atomic store: no lock needed
        if self.waker is not None:
            self.waker.set()

    def take(self) -> tuple[Any, int] | None:
        """The newest ``(item, arrival_ns)`` not returned before, else None."""
        s = self._slot
        if s is None or s is self._taken:
            return None
        self._taken = s
        return s

    def peek(self) -> tuple[Any, int] | None:
        """The newest item ever stored (whether taken or not), or None."""
        return self._slot


class Inbox:
    """Bounded FIFO of ``(key, payload, arrival_ns)``; the oldest is dropped when full."""

    __slots__ = ("key", "_q", "dropped")

    def __init__(self, key: str, size: int = 16):
        if size < 1:
            raise ValueError("inbox size must be >= 1")
        self.key = key
        self._q: collections.deque = collections.deque(maxlen=size)
        self.dropped = 0

    def deliver(self, key: str, payload: bytes, arrival_ns: int) -> None:
        """Store a sample (the delivery side's only call)."""
        q = self._q
        if len(q) == q.maxlen:
            self.dropped += 1
        q.append((key, payload, arrival_ns))

    def try_recv(self) -> tuple[str, bytes, int] | None:
        try:
            return self._q.popleft()
        except IndexError:
            return None

    def __len__(self) -> int:
        return len(self._q)


class QueryInbox:
    """Bounded FIFO of pending queries; ``try_recv()`` returns a :class:`Query` or None.

    When full, new queries are refused (left unanswered: the querier sees no reply) and
    counted in ``dropped``.
    """

    __slots__ = ("key", "_q", "_size", "_wrap", "dropped")

    def __init__(self, key: str, size: int, wrap: Callable[[Any, int], Query]):
        if size < 1:
            raise ValueError("queryable size must be >= 1")
        self.key = key
        self._q: collections.deque = collections.deque()
        self._size = size
        self._wrap = wrap
        self.dropped = 0

    def deliver(self, raw: Any, arrival_ns: int) -> bool:
        """Queue a query (the delivery side's only call); False (and counted) when full."""
        if len(self._q) >= self._size:
            self.dropped += 1
            return False
        self._q.append((raw, arrival_ns))
        return True

    def try_recv(self) -> Query | None:
        try:
            raw, arrival = self._q.popleft()
        except IndexError:
            return None
        return self._wrap(raw, arrival)

    def __len__(self) -> int:
        return len(self._q)
