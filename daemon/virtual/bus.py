"""The bus of a virtual system: an :class:`~daemon.runtime.bus.InMemoryBus` whose ``put``
schedules a delivery on the event queue instead of delivering at once.

Routing (:class:`Router`): a put on a key with a link (``[latency."<link>"]``) takes the link's
arrival time (:meth:`~daemon.virtual.links.Link.arrival`); a key without one, or an inactive
link, is delivered at the send time, as a delivery event after the current one (visible from
the next tick on).  A message due now on a key nobody subscribes to is dropped at once (no
subscriber could appear before it would have been delivered).  The mailboxes are stamped with
the virtual time of the delivery event, so staleness and latency are measured in virtual time.
"""

from __future__ import annotations

from typing import Callable

from daemon.runtime.bus import InMemoryBus, InMemoryNetwork, Replies
from daemon.runtime.clock import ManualClock

from .executor import DELIVERY, EventQueue
from .links import Link

__all__ = ["Router", "VirtualBus"]


class Router:
    """Puts of every bus of one virtual system -> delivery events, through the links.

    The subscribers of each key are looked up once and kept until the network's subscriptions
    change (``InMemoryNetwork.version``)."""

    def __init__(self, network: InMemoryNetwork, queue: EventQueue, links_by_key: dict[str, Link]):
        self.network, self.queue, self.links_by_key = network, queue, links_by_key
        self._routes: dict[str, tuple] = {}
        self._version = -1

    def subscribers(self, key: str) -> tuple[Callable[[str, bytes], None], ...]:
        """The delivery functions subscribed to ``key`` now."""
        if self._version != self.network.version:
            self._routes.clear()
            self._version = self.network.version
        route = self._routes.get(key)
        if route is None:
            route = self._routes[key] = self.network.subscribers(key)
        return route

    def send(self, key: str, payload: bytes) -> None:
        """Schedule the delivery of one put (or drop it: loss, outage, nobody subscribed)."""
        now = self.queue.clock.now_ns()
        link = self.links_by_key.get(key)
        arrival = now if link is None else link.arrival(now)
        if arrival is None:
            return  # lost on the link
        if arrival == now and not self.subscribers(key):
            if link is not None:
                link.stats.delivered += 1
            return
        self.queue.push(arrival, DELIVERY, self._deliver, (key, payload, link))

    def _deliver(self, arg) -> None:
        key, payload, link = arg
        if link is not None:
            link.stats.delivered += 1
        for deliver in self.subscribers(key):
            deliver(key, payload)


class _Publisher:
    __slots__ = ("_bus", "key")

    def __init__(self, bus: "VirtualBus", key: str):
        self._bus, self.key = bus, key

    def put(self, payload: bytes) -> None:
        self._bus._put(self.key, bytes(payload))


class VirtualBus(InMemoryBus):
    """A node's bus in virtual time (see the module doc).  Mailboxes are stamped by the
    network's clock (the virtual clock) at delivery; ``get`` runs the system until the queried
    nodes answered (``query``, given by the system)."""

    def __init__(
        self,
        network: InMemoryNetwork,
        clock: ManualClock,
        router: Router,
        query: Callable[[str, bytes | None, float], Replies],
    ):
        super().__init__(network=network)
        self._clock, self._router, self._query = clock, router, query

    def _put(self, key: str, payload: bytes) -> None:
        self._check()
        self._router.send(key, payload)

    def publisher(self, key: str) -> _Publisher:
        self._check()
        return _Publisher(self, key)

    def get(self, selector: str, payload: bytes | None = None, timeout_s: float = 2.0) -> Replies:
        self._check()
        return self._query(selector, payload, timeout_s)
