"""Links of the virtual system: the latency-injection rule per link, with its own RNG stream.

A put on ``{ns}/<link>`` for a link of the config's ``[latency."<link>"]`` table goes through
that link's :class:`~daemon.runtime.shaping.LinkShaper` -- the same rule as the real-time bus:
dropped inside an outage window or with probability ``loss``, else delivered at ``send_time +
delay_ms + U(0, jitter_ms)`` and, unless ``reorder``, never before the previous message of the
link.  One decision per published message, for all subscribers of the key.  Each link draws from
its own numpy Generator seeded from ``(seed, link)``, so traffic on one link never shifts
another link's draws.
"""

from __future__ import annotations

import dataclasses
import zlib

import numpy as np

from daemon.runtime.shaping import LinkLatency, LinkShaper

__all__ = ["Link", "LinkStats"]


@dataclasses.dataclass
class LinkStats:
    """Counters of one link."""

    sent: int = 0  # puts on the link
    dropped: int = 0  # lost to injected loss or outage
    delivered: int = 0  # delivery events executed
    max_delay_ms: float = 0.0  # largest applied delay (order preservation included)

    @property
    def in_flight(self) -> int:
        """Messages sent and neither dropped nor delivered yet."""
        return self.sent - self.dropped - self.delivered


class Link:
    """One link: its :class:`~daemon.runtime.shaping.LinkShaper` with its own RNG stream
    (seeded from ``(seed, name)``), whether injection is active, and its counters."""

    __slots__ = ("name", "shaper", "active", "stats")

    def __init__(self, name: str, params: LinkLatency, seed: int):
        self.name = name
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(name.encode())])
        self.shaper = LinkShaper(params, rng)
        self.active = bool(params.active)
        self.stats = LinkStats()

    @property
    def params(self) -> LinkLatency:
        """The injection in force."""
        return self.shaper.params

    def set(self, params: LinkLatency) -> None:
        """Change the injection from now on (messages in flight keep their arrival time)."""
        self.shaper.params = params
        self.active = bool(params.active)

    def arrival(self, t_ns: int) -> int | None:
        """Arrival time (ns) of a message sent at ``t_ns``, or None when it is lost.  An inactive
        link delivers at the send time."""
        st = self.stats
        st.sent += 1
        if not self.active:
            return t_ns
        a = self.shaper.schedule(t_ns)
        if a is None:
            st.dropped += 1
            return None
        a = max(a, t_ns)
        st.max_delay_ms = max(st.max_delay_ms, (a - t_ns) * 1e-6)
        return a
