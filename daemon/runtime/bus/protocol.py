"""What a node may do on the bus: the :class:`Bus` protocol, its error and the query types."""

from __future__ import annotations

from typing import TYPE_CHECKING, Iterable, Protocol

if TYPE_CHECKING:
    from .mailbox import Inbox, Latest, QueryInbox

__all__ = ["Bus", "BusError", "ClosingBus", "Publisher", "Token", "Query", "Replies", "has_wildcard"]


class BusError(RuntimeError):
    """The bus could not do what was asked (bad config, session closed, ...)."""


def has_wildcard(key: str) -> bool:
    """Whether a key expression holds a wildcard (``*`` or ``**``)."""
    return "*" in key


class Query:
    """A query waiting for the node's answer.

    ``key`` is the query's key expression (may hold wildcards), ``payload`` its payload or
    None, ``arrival_ns`` when it reached this process.  ``reply(payload, key=None)`` answers
    with a sample on ``key`` (default: the queryable's key if concrete, else the query's key if
    concrete); ``final=False`` keeps the query open for more replies.  ``reply_err(text)``
    answers with an error.  ``close()`` finishes without (more) replies.  Reply methods return
    False instead of raising when the answer could not be sent.
    """

    __slots__ = ("key", "payload", "arrival_ns", "_default_key", "finished")

    def __init__(self, key: str, payload: bytes | None, arrival_ns: int, default_key: str | None):
        self.key = key
        self.payload = payload
        self.arrival_ns = arrival_ns
        self._default_key = default_key
        self.finished = False

    def _reply_key(self, key: str | None) -> str:
        if key is not None:
            return key
        if self._default_key is not None:
            return self._default_key
        if not has_wildcard(self.key):
            return self.key
        raise ValueError(f"query {self.key!r} has wildcards: reply(..., key=...) must name the key")

    def reply(self, payload: bytes, key: str | None = None, *, final: bool = True) -> bool:
        if self.finished:
            return False
        try:
            ok = self._send(self._reply_key(key), bytes(payload))
        finally:
            if final:
                self.close()
        return ok

    def reply_err(self, text: str | bytes) -> bool:
        if self.finished:
            return False
        try:
            return self._send_err(text.encode() if isinstance(text, str) else bytes(text))
        finally:
            self.close()

    def close(self) -> None:
        if not self.finished:
            self.finished = True
            self._finish()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # implemented by the bus
    def _send(self, key: str, payload: bytes) -> bool:
        raise NotImplementedError

    def _send_err(self, payload: bytes) -> bool:
        raise NotImplementedError

    def _finish(self) -> None:
        pass


class Replies(list):
    """``list[(key, payload)]`` of the successful replies; ``errors`` holds error payloads."""

    def __init__(self, items: Iterable[tuple[str, bytes]] = (), errors: Iterable[bytes] = ()):
        super().__init__(items)
        self.errors: list[bytes] = list(errors)


class Publisher(Protocol):
    def put(self, payload: bytes) -> None: ...


class Token(Protocol):
    def close(self) -> None: ...


class Bus(Protocol):
    """What a node may do on the bus.  Keys are full key expressions (namespace included).
    ``supports_shaping``: ``publisher(key, shaper=...)`` injects a link's latency on the sending
    side (the real-time bus); a bus without it applies the latency table itself or not at all."""

    supports_shaping: bool

    def publisher(self, key: str) -> Publisher: ...

    def latest(self, key: str, admit=None) -> "Latest": ...

    def inbox(self, key: str, size: int = 16) -> "Inbox": ...

    def queryable(self, key: str, size: int = 16) -> "QueryInbox": ...

    def liveliness_token(self, key: str) -> Token: ...

    def get(self, selector: str, payload: bytes | None = None, timeout_s: float = 2.0) -> Replies: ...

    def liveliness_get(self, selector: str, timeout_s: float = 2.0) -> list[str]: ...

    def close(self) -> None: ...


class ClosingBus:
    """What both bus implementations share: ``closed`` and use as a context manager
    (``close()`` on exit); the subclass sets ``_closed`` and defines ``close``."""

    _closed = False

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
