"""Monitored latest-value subscriptions: strict decoding, ordering per sender incarnation,
latency only between stamps of one clock.

Admission (on delivery, in the bus's delivery thread, before the mailbox stores anything):

1. the payload is decoded strictly (:meth:`daemon.messages.Message.from_bytes`: size bound
   before parsing, bounded stamps and sequence numbers, flat maps).  A refused payload is
   counted and never stored, so a flood of invalid payloads cannot displace the latest valid
   message;
2. ordering per sender incarnation: every message names the incarnation of its sender (a
   random id drawn once per process start).  Within one incarnation ``seq`` must grow: a replay
   or an overtaken message (``seq`` not above the last admitted one) is dropped and counted.  A
   new incarnation (a restarted or rebooted sender, whatever its clock or seq) is admitted at
   once.  Two live incarnations are both admitted and the latest value is the newest arrival
   among admitted messages, so a forged incarnation (e.g. a burst with ``seq = t = 2**63 - 1``)
   only ever locks itself: the real sender's messages keep being admitted.  At most
   MAX_INCARNATIONS are remembered (least recently heard forgotten first); a forgotten one is a
   new incarnation if it speaks again.  A peer that knows a live sender's incarnation id can
   still pre-empt its sequence numbers: that is an authentication matter (router ACL / TLS),
   not one ordering can settle;
3. any exception while admitting one payload is caught, counted (``errors``) and reported in
   status; it never reaches the bus callback or the node's loop.

Cost of admission on the delivery thread (it holds the GIL the 1 kHz loop needs to wake): before
anything else, ``msg_type.precheck`` refuses without an exception and without parsing what
cannot be the message (size outside [min_bytes, max_bytes], first byte not a map header).
Measured per junk payload of the 1 kHz fuzz test (tests/test_faults.py; thread CPU, best of 7 x
2000, this VM): 3.4-5.4 us when every payload went through msgpack and a raised DecodeError,
0.9 us now for all of its hostile kinds and for random bytes (store-only delivery: 0.15 us);
a payload that passes the precheck (a map header and a plausible size, ~1 % of random bytes)
still costs a parse, 4-5 us.  Over real Zenoh, process CPU per received junk sample (4 runs of
~9 000): store-only 19.3 us (14-24; Zenoh's own work), admission before this precheck 30.1 us
(28-32), with it 22.6 us (20-27).  Chosen over a store-only callback with decoding in the loop
because that needs a cheap per-sender key to keep item 7's guarantee (one slot per sender, or
junk displaces the latest valid sample), which the wire does not give without trusting the
sender.  Kept ticks of an empty 1 kHz loop beside the same flood did not differ measurably
between store-only, old and new admission (99.7-99.96 % each, 3 runs of 10 s, quiet machine).
The fuzz test itself with this change, on this loaded VM: 7 of 10 runs pass, the 3 failures
1.0-1.9 points under the reference; the same test with the flood replaced by sleeps (device
minus reference, 7 runs): -1.3 to +0.8, mean -0.3 (2 of 7 under the test's bound without any
junk), with the flood -2.1 to +0.2, mean -1.1.  The flood still costs the device ~0.8 point
under load, mostly Zenoh's own per-sample work (19 us of CPU per sample even store-only).

Latency (arrival - stamp) is recorded only when the message was stamped on the receiver's own
clock (``msg.clock == daemon.messages.CLOCK_DOMAIN``: same boot of the same host, same time
namespace); stamps from another clock are counted (``foreign_clock``) and never compared.
"""

from __future__ import annotations

import array
import collections
import logging
import math
import threading
import time

import numpy as np

from daemon.messages import CLOCK_DOMAIN, DecodeError

__all__ = ["SampleWindow", "Subscription", "json_float", "LATENCY_WINDOW", "MAX_INCARNATIONS"]

log = logging.getLogger("ttc_assist")

LATENCY_WINDOW = 256  # samples kept per key for latency percentiles
MAX_INCARNATIONS = 8  # sender incarnations remembered per subscription
REJECT_LOG_INTERVAL_NS = 1_000_000_000  # log rejected payloads at most once a second per key
_INT64 = 2**63


def json_float(x: float):
    """JSON-safe number: inf/-inf become the strings "inf"/"-inf", nan becomes null."""
    if x is None or math.isnan(x):
        return None
    return x if math.isfinite(x) else ("inf" if x > 0 else "-inf")


class SampleWindow:
    """The last ``size`` integer samples (e.g. latencies in ns) for percentiles.  ``add`` is one
    store into a preallocated int64 ring, no allocation (it runs in the 1 kHz path); ``count``
    is the number of samples ever added.  A value outside int64 is clamped (never raised)."""

    __slots__ = ("_buf", "_size", "count")

    def __init__(self, size: int = LATENCY_WINDOW):
        self._buf = array.array("q", bytes(8 * size))
        self._size = size
        self.count = 0

    def add(self, x: int) -> None:
        self._buf[self.count % self._size] = x if -_INT64 <= x < _INT64 else max(-_INT64, min(_INT64 - 1, x))
        self.count += 1

    def percentiles_ms(self, qs=(50, 99)) -> list:
        """Percentiles of the samples in the window, ns -> ms; None each when empty."""
        vals = np.frombuffer(self._buf, dtype=np.int64)[: min(self.count, self._size)] * 1e-6
        return [json_float(float(v)) for v in np.percentile(vals, qs)] if vals.size else [None] * len(qs)


class _Sender:
    """What a subscription remembers of one sender incarnation."""

    __slots__ = ("first_seq", "last_seq", "admitted")

    def __init__(self, seq: int):
        self.first_seq = self.last_seq = seq
        self.admitted = 0


class Subscription:
    """A latest-value subscription with strict admission (see the module doc) and per-key
    bookkeeping.  :meth:`poll` runs in the node's loop and returns the newest admitted message
    not returned before; it never raises."""

    def __init__(self, bus, key: str, msg_type):
        self.key, self.msg_type = key, msg_type
        self._lock = threading.Lock()  # admission may run on several delivery threads
        self._senders: collections.OrderedDict[int, _Sender] = collections.OrderedDict()
        self.accepted = 0  # messages admitted into the mailbox (valid, in order)
        self.received = 0  # messages taken by the loop (a newer admitted one may replace one first)
        self.rejected = 0  # payloads refused: invalid, out of order, or an error while admitting
        self.out_of_order = 0  # (of which) replayed or older than the last of their incarnation
        self.errors = 0  # (of which) unexpected exceptions while admitting or polling
        self.foreign_clock = 0  # messages taken whose stamp is on another clock (no latency)
        self.last_error = ""
        self.last_arrival_ns: int | None = None
        self.last = None
        self.last_latency_ns: int | None = None  # of ``last``; None when stamped on another clock
        self.latency = SampleWindow()  # arrival - stamp, ns, same clock only
        self._logged = 0
        self._last_log_ns = -REJECT_LOG_INTERVAL_NS
        self._mailbox = bus.latest(key, admit=self._admit)

    @property
    def mailbox(self):
        """The bus mailbox this subscription reads (an executor may set its ``waker``)."""
        return self._mailbox

    # ---- delivery side ----------------------------------------------------------------------
    def _admit(self, payload: bytes):
        """The decoded message if it is valid and new for its incarnation, else None."""
        try:
            reason = self.msg_type.precheck(payload)  # most junk ends here, without an exception
            if reason is not None:
                return self._refuse(f"{self.msg_type.__name__}.<payload>: {reason}")
            msg = self.msg_type.from_bytes(payload)
        except DecodeError as err:
            return self._refuse(str(err))
        except Exception as err:  # noqa: BLE001 - one payload must never end a callback or a loop
            return self._refuse(f"{type(err).__name__}: {err}"[:200], error=True)
        with self._lock:
            senders = self._senders
            s = senders.get(msg.incarnation)
            if s is None:
                s = senders[msg.incarnation] = _Sender(msg.seq)
                if len(senders) > MAX_INCARNATIONS:
                    senders.popitem(last=False)
            elif msg.seq <= s.last_seq:
                self.out_of_order += 1
                return self._refuse(f"seq {msg.seq} not newer than {s.last_seq} of incarnation {msg.incarnation:x}")
            else:
                senders.move_to_end(msg.incarnation)
            s.last_seq = msg.seq
            s.admitted += 1
            self.accepted += 1
        return msg

    def _refuse(self, reason: str, error: bool = False) -> None:
        self.rejected += 1
        self.errors += error
        self.last_error = reason[:300]
        return None

    # ---- loop side --------------------------------------------------------------------------
    def poll(self):
        """The newest admitted message that arrived since the last poll, else None."""
        if self.rejected != self._logged:
            self._log_rejections()
        got = self._mailbox.take()
        if got is None:
            return None
        msg, arrival = got
        try:
            self.received += 1
            self.last_arrival_ns = arrival
            self.last = msg
            if msg.clock == CLOCK_DOMAIN:
                self.last_latency_ns = arrival - msg.t
                self.latency.add(self.last_latency_ns)
            else:
                self.last_latency_ns = None
                self.foreign_clock += 1
        except Exception as err:  # noqa: BLE001 - bookkeeping must never end the loop
            self._refuse(f"{type(err).__name__}: {err}"[:200], error=True)
        return msg

    def _log_rejections(self) -> None:
        now = time.monotonic_ns()  # only paces the log
        if now - self._last_log_ns >= REJECT_LOG_INTERVAL_NS:
            self._last_log_ns = now
            self._logged = self.rejected
            log.warning("rejected payload on %s: %s (%d rejected so far)", self.key, self.last_error, self.rejected)

    def loss(self) -> float | None:
        """Share of the current sender incarnation's messages (by seq, since the first one seen)
        that were never admitted."""
        if self.last is None:
            return None
        with self._lock:
            s = self._senders.get(self.last.incarnation)
            if s is None:
                return None
            expected, admitted = s.last_seq - s.first_seq + 1, s.admitted
        return min(1.0, max(0.0, 1.0 - admitted / expected))

    def age_s(self, now_ns: int) -> float:
        """Seconds since the last valid message arrived (inf if none ever did)."""
        return math.inf if self.last_arrival_ns is None else (now_ns - self.last_arrival_ns) * 1e-9

    def status(self, now_ns: int) -> dict:
        p50, p99 = self.latency.percentiles_ms()
        loss = self.loss()
        return {
            "age_s": json_float(self.age_s(now_ns)),
            "latency_ms_p50": p50,
            "latency_ms_p99": p99,
            "accepted": self.accepted,
            "received": self.received,
            "rejected": self.rejected,
            "out_of_order": self.out_of_order,
            "errors": self.errors,
            "foreign_clock": self.foreign_clock,
            "incarnations": len(self._senders),
            "loss": None if loss is None else json_float(loss),
            "last_error": self.last_error,
        }
