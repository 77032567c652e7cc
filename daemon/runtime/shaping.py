"""Latency, jitter, loss and outage injection for one link — the same rule in real and virtual time.

The kernel here has no netem, so injection lives in the bus, on the SENDING side: every message
a node publishes on a link is given a delivery time (or dropped) by :class:`LinkShaper`, and
the bus hands it to Zenoh (real time: a scheduler thread) or to the event queue (virtual time)
at that time.  The message keeps its original stamp, so receivers measure the injected delay as
latency (arrival - stamp).  Pure: the shaper takes the send time and a seeded generator.

Rule for a message sent at t:
1. inside an outage window (every ``outage_every_s`` seconds from the link's first message, for
   ``outage_s`` seconds) it is dropped;
2. otherwise it is dropped with probability ``loss``;
3. otherwise it is delivered at t + delay + U(0, jitter) (jitter uniformly distributed), and,
   unless ``reorder`` is set, never before the previous message of the link (order preserved).
"""

from __future__ import annotations

from dataclasses import dataclass

from daemon.params import param


@dataclass(frozen=True)
class LinkLatency:
    """Injection settings of one link (config ``[latency."<link>"]``)."""

    delay_ms: float = param(0.0, unit="ms", lo=0.0, hi=10000.0, doc="fixed one-way delay added by the bus")
    jitter_ms: float = param(
        0.0, unit="ms", lo=0.0, hi=10000.0, doc="extra delay, uniformly distributed in [0, jitter]"
    )
    loss: float = param(0.0, unit="", lo=0.0, hi=1.0, doc="probability that a message is dropped (1 = link cut)")
    outage_every_s: float = param(0.0, unit="s", lo=0.0, hi=3600.0, doc="period of burst outages (0 = none)")
    outage_s: float = param(
        0.0, unit="s", lo=0.0, hi=3600.0, doc="length of each burst outage: every message in it is lost"
    )
    reorder: bool = param(False, doc="let jitter reorder messages (default: order-preserving)")

    @property
    def active(self) -> bool:
        return bool(self.delay_ms or self.jitter_ms or self.loss or (self.outage_every_s and self.outage_s))


class LinkShaper:
    """Delivery time (ns) or None (dropped) for each message sent on one link."""

    __slots__ = ("params", "rng", "sent", "dropped", "_t0", "_last")

    def __init__(self, params: LinkLatency, rng):
        self.params = params
        self.rng = rng
        self.sent = self.dropped = 0
        self._t0: int | None = None
        self._last = -(2**62)

    def schedule(self, send_ns: int) -> int | None:
        p = self.params
        self.sent += 1
        if self._t0 is None:
            self._t0 = send_ns
        if p.outage_every_s > 0.0 and p.outage_s > 0.0:
            phase_ns = (send_ns - self._t0) % int(round(p.outage_every_s * 1e9))  # integers: exact windows
            if phase_ns < int(round(p.outage_s * 1e9)):
                self.dropped += 1
                return None
        if p.loss > 0.0 and self.rng.random() < p.loss:
            self.dropped += 1
            return None
        delay_ms = p.delay_ms + (self.rng.uniform(0.0, p.jitter_ms) if p.jitter_ms > 0.0 else 0.0)
        deliver = send_ns + int(round(delay_ms * 1e6))
        if not p.reorder:
            deliver = max(deliver, self._last)
        self._last = deliver
        return deliver

    def status(self) -> dict:
        p = self.params
        return {
            "delay_ms": p.delay_ms,
            "jitter_ms": p.jitter_ms,
            "loss": p.loss,
            "outage_every_s": p.outage_every_s,
            "outage_s": p.outage_s,
            "sent": self.sent,
            "dropped": self.dropped,
        }
