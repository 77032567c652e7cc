"""The bus: nodes see a small :class:`Bus` interface and a few mailbox types; they never import zenoh.

* ``publisher(key).put(payload)`` — publish bytes;
* ``latest(key, admit=None)`` → :class:`Latest` — latest-value mailbox for control data;
  ``take()`` returns ``(item, arrival_ns)`` of the newest sample once, None when nothing new
  arrived; with ``admit`` only admitted payloads are stored (a refused one never displaces the
  latest valid one);
* ``inbox(key, size)`` → :class:`Inbox` — small FIFO of ``(key, payload, arrival_ns)`` for puts
  that must not be lost to a newer one (config changes); oldest dropped (and counted) when full;
* ``queryable(key)`` → :class:`QueryInbox` — queries are stored, never answered in the network
  callback; the node's loop polls ``try_recv()`` and calls ``Query.reply(...)``;
* ``liveliness_token(key)``, ``get(selector, payload, timeout_s)``, ``liveliness_get(selector)``,
  ``close()``.

Arrival times are stamped when a sample reaches the process (real bus: ``time.monotonic_ns()``
in the Zenoh callback; in-memory bus: ``clock.now_ns()`` at delivery).  Staleness must be
judged on arrival time, not on the sender's stamp.

Modules: :mod:`.protocol` (the interface, :class:`BusError`, queries), :mod:`.mailbox`,
:mod:`.zenoh` (:class:`ZenohBus` on real sessions; the only module importing zenoh, on first
use) and :mod:`.memory` (:class:`InMemoryBus`, one process, for unit tests and virtual time).
The ``[zenoh]`` config section and the endpoint scheme live in :mod:`daemon.config_zenoh`.
"""

from .mailbox import Inbox, Latest, QueryInbox
from .memory import InMemoryBus, InMemoryNetwork, PendingQuery
from .protocol import Bus, BusError, Publisher, Query, Replies, Token, has_wildcard
from .zenoh import ZenohBus, keyexpr_intersects

__all__ = [
    "Bus",
    "BusError",
    "Publisher",
    "Latest",
    "Inbox",
    "Query",
    "QueryInbox",
    "Token",
    "Replies",
    "ZenohBus",
    "InMemoryBus",
    "InMemoryNetwork",
    "PendingQuery",
    "keyexpr_intersects",
    "has_wildcard",
]
