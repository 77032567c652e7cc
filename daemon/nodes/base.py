"""What every node shares: declared tasks, monitored subscriptions, status and runtime config.

A node declares its periodic tasks (:class:`Task`), its subscriptions (:meth:`Node.subscribe`,
latest-value mailboxes decoded strictly, with per-key counters) and its publishers.  An
executor drives it: :class:`NodeRunner` calls the due tasks from one base tick, so the same node
runs in a real-time process (``daemon.runtime.host``) or in virtual time.  Status queries and
runtime parameter changes are served from the node's own loop (the ``service`` task), never
from a network callback.
"""

from __future__ import annotations

import array
import json
import logging
import math
import os
import socket
from dataclasses import dataclass
from fractions import Fraction
from typing import Any, Callable

import numpy as np

import dataclasses
import zlib

from daemon.config import LINKS, ConfigError, LatencyParams, parse_override
from daemon.runtime.shaping import LinkLatency, LinkShaper
from daemon.messages import DecodeError
from daemon.params import ParamError, build

log = logging.getLogger("ttc_assist")

LATENCY_WINDOW = 256  # samples kept per key for latency percentiles
SERVICE_PERIOD_S = 0.05  # status queries, config changes, watchdog: 20 Hz
REJECT_LOG_INTERVAL_NS = 1_000_000_000  # log a rejected payload at most once a second per key


@dataclass(frozen=True)
class Task:
    """A periodic piece of node work: ``fn(t_ns, dt_s)`` every ``period_s``."""

    name: str
    period_s: float
    fn: Callable[[int, float], None]


class SampleWindow:
    """The last ``size`` integer samples (e.g. latencies in ns) for percentiles.  ``add`` is one
    store into a preallocated ring, no allocation (it runs in the 1 kHz path); ``count`` is the
    number of samples ever added."""

    __slots__ = ("_buf", "_size", "count")

    def __init__(self, size: int = LATENCY_WINDOW):
        self._buf = array.array("q", bytes(8 * size))
        self._size = size
        self.count = 0

    def add(self, x: int) -> None:
        self._buf[self.count % self._size] = x
        self.count += 1

    def percentiles_ms(self, qs=(50, 99)) -> list:
        """Percentiles of the samples in the window, ns -> ms; None each when empty."""
        vals = np.frombuffer(self._buf, dtype=np.int64)[: min(self.count, self._size)] * 1e-6
        return [json_float(float(v)) for v in np.percentile(vals, qs)] if vals.size else [None] * len(qs)


class Subscription:
    """A latest-value subscription with strict decoding and per-key bookkeeping.

    :meth:`poll` runs in the node's loop: it takes the newest payload (if any), decodes it and
    records arrival time and latency (arrival - stamp).  A rejected payload is counted, logged at
    most once a second, and never raises.
    """

    __slots__ = ("key", "msg_type", "_mailbox", "received", "rejected", "last_error", "last_arrival_ns",
                 "last", "latency", "_last_log_ns", "out_of_order", "_first_seq", "_delivered0")

    def __init__(self, bus, key: str, msg_type):
        self.key, self.msg_type = key, msg_type
        self._mailbox = bus.latest(key)
        self.received = self.rejected = 0
        self.last_error = ""
        self.last_arrival_ns: int | None = None
        self.last = None
        self.latency = SampleWindow()  # arrival - stamp, ns
        self._last_log_ns = -REJECT_LOG_INTERVAL_NS
        self.out_of_order = 0  # replayed or older than the last accepted message: dropped
        self._first_seq: int | None = None
        self._delivered0 = 0

    def poll(self):
        """The newest valid message that arrived since the last poll, else None."""
        got = self._mailbox.take()
        if got is None:
            return None
        payload, arrival = got
        try:
            msg = self.msg_type.from_bytes(payload)
        except DecodeError as err:
            self._reject(arrival, str(err))
            return None
        last = self.last
        if last is not None and msg.seq <= last.seq and msg.t <= last.t:
            # a replay or an overtaken message (a restarted sender has a newer stamp): never acted on
            self.out_of_order += 1
            self._reject(arrival, f"seq {msg.seq} not newer than {last.seq}")
            return None
        if last is None or msg.seq < last.seq:  # first message, or the sender restarted
            self._first_seq, self._delivered0 = msg.seq, self._mailbox.received - 1
        self.received += 1
        self.last_arrival_ns = arrival
        self.last = msg
        self.latency.add(arrival - msg.t)
        return msg

    def _reject(self, arrival: int, reason: str) -> None:
        self.rejected += 1
        self.last_error = reason
        if arrival - self._last_log_ns >= REJECT_LOG_INTERVAL_NS:
            self._last_log_ns = arrival
            log.warning("rejected payload on %s: %s (%d rejected so far)", self.key, reason, self.rejected)

    def loss(self) -> float | None:
        """Share of the sender's messages (by seq) since the first one seen that never arrived."""
        if self.last is None or self._first_seq is None:
            return None
        expected = self.last.seq - self._first_seq + 1
        delivered = self._mailbox.received - self._delivered0 - self.rejected
        return min(1.0, max(0.0, 1.0 - delivered / expected)) if expected > 0 else None

    def age_s(self, now_ns: int) -> float:
        """Seconds since the last valid message arrived (inf if none ever did)."""
        return math.inf if self.last_arrival_ns is None else (now_ns - self.last_arrival_ns) * 1e-9

    def status(self, now_ns: int) -> dict:
        p50, p99 = self.latency.percentiles_ms()
        return {
            "age_s": json_float(self.age_s(now_ns)),
            "latency_ms_p50": p50,
            "latency_ms_p99": p99,
            "received": self.received,
            "rejected": self.rejected,
            "out_of_order": self.out_of_order,
            "loss": json_float(self.loss()) if self.loss() is not None else None,
            "last_error": self.last_error,
        }


def json_float(x: float):
    """JSON-safe number: inf/-inf become the strings "inf"/"-inf", nan becomes null."""
    if x is None or math.isnan(x):
        return None
    return x if math.isfinite(x) else ("inf" if x > 0 else "-inf")


class Node:
    """Base class.  Subclasses set ``name`` and ``runtime_sections``, create their
    subscriptions and publishers in ``__init__`` and return their work from :meth:`tasks`."""

    name = "node"
    runtime_sections: tuple[str, ...] = ()

    def __init__(self, config, bus, clock):
        self.config, self.bus, self.clock = config, bus, clock
        self.ns = config.system.namespace
        self.links: dict[str, Subscription] = {}
        self.state = "configured"
        self.started_ns = clock.now_ns()
        self.loop_stats: Callable[[], dict] = lambda: {}
        self.service_hooks: list[Callable[[int], None]] = []
        self.shapers: dict[str, LinkShaper] = {}  # links this node sends on, with injection
        self._status_q = bus.queryable(self.key(f"{self.name}/status"))
        self._config_q = bus.queryable(self.key(f"{self.name}/config/**"))

    # ---- wiring helpers --------------------------------------------------------------------
    def key(self, suffix: str) -> str:
        return f"{self.ns}/{suffix}"

    def subscribe(self, suffix: str, msg_type) -> Subscription:
        sub = Subscription(self.bus, self.key(suffix), msg_type)
        self.links[suffix] = sub
        return sub

    def publisher(self, suffix: str):
        """A publisher on ``{ns}/{suffix}``.  On a link of the latency table, and on a bus that
        injects on the sending side (the real-time ZenohBus), messages pass through the link's
        :class:`LinkShaper`; the virtual-time bus applies the same rule on its event queue."""
        key = self.key(suffix)
        if suffix in LINKS and getattr(self.bus, "supports_shaping", False):
            shaper = LinkShaper(self.config.latency.of(suffix), np.random.default_rng(zlib.crc32(key.encode())))
            self.shapers[suffix] = shaper
            return self.bus.publisher(key, shaper=shaper)
        return self.bus.publisher(key)

    def all_tasks(self) -> list[Task]:
        return [*self.tasks(), Task("service", SERVICE_PERIOD_S, self.service)]

    # ---- to be provided by nodes ------------------------------------------------------------
    def tasks(self) -> list[Task]:
        raise NotImplementedError

    def activate(self, t_ns: int) -> None:
        self.state = "active"

    def deactivate(self, t_ns: int) -> None:
        """Safe stop: the subclass zeroes its force or stops the robot."""
        self.state = "inactive"

    def node_status(self, now_ns: int) -> dict:
        return {}

    def on_config(self, section: str) -> None:
        """A runtime parameter of ``section`` changed; ``self.config`` already holds it."""

    def summary(self) -> str:
        """One line for sd_notify STATUS=."""
        return self.state

    # ---- service: status and runtime parameters, from the node's own loop ------------------
    def service(self, t_ns: int, dt: float) -> None:
        """Answer pending queries and run hooks (e.g. the watchdog).  Runs in the node's loop."""
        while (q := self._status_q.try_recv()) is not None:
            q.reply(json.dumps(self.status(t_ns)).encode())
        while (q := self._config_q.try_recv()) is not None:
            self._answer_config(q)
        for hook in self.service_hooks:
            hook(t_ns)

    def status(self, now_ns: int) -> dict:
        return {
            "node": self.name,
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "uptime_s": (now_ns - self.started_ns) * 1e-9,
            "state": self.state,
            "loop": self.loop_stats(),
            "links": {suffix: sub.status(now_ns) for suffix, sub in self.links.items()},
            "rejected": {suffix: sub.rejected for suffix, sub in self.links.items()},
            "injected": {link: sh.status() for link, sh in self.shapers.items()},
            **self.node_status(now_ns),
        }

    def runtime_params(self) -> dict[str, dict[str, Any]]:
        d = self.config.to_dict()
        return {s: d[s] for s in self.runtime_sections}

    def _answer_config(self, q) -> None:
        """``{ns}/{node}/config/{section}/{key}``: no payload reads, a payload (TOML literal,
        as for ``--set``) changes the value.  Replies JSON; a refusal is a reply_err with the
        reason and changes nothing.  Keys of other nodes' sections get no reply."""
        prefix = self.key(f"{self.name}/config")
        # the query may name this node or a wildcard ({ns}/*/config/...): take what follows
        rest = q.key[len(self.ns) + 1:].split("/config", 1)
        path = rest[1].strip("/").split("/") if len(rest) == 2 else []
        if path[:1] == ["latency"]:
            self._answer_latency(q, prefix, path[1:])
            return
        params = self.runtime_params()
        if path in ([], [""], ["**"]) and not q.payload:
            q.reply(json.dumps(params).encode(), key=f"{prefix}/**")
            return
        if len(path) != 2 or path[0] not in params:
            if len(path) == 2 and path[0] in self.config.to_dict():
                return  # another node's section: stay silent
            q.reply_err(f"{'/'.join(path)}: not a runtime parameter of {self.name} "
                        f"(sections: {', '.join(self.runtime_sections)})")
            return
        section, name = path
        if name not in params[section]:
            q.reply_err(f"{section}.{name}: unknown key (known: {', '.join(sorted(params[section]))})")
            return
        if not q.payload:
            q.reply(json.dumps({f"{section}.{name}": params[section][name]}).encode(), key=f"{prefix}/{section}/{name}")
            return
        try:
            _, value = parse_override(f"{section}.{name}={q.payload.decode()}")
            self.config = self.config.replace(section, **{name: value})
            self.on_config(section)
        except (ConfigError, ParamError, UnicodeDecodeError, ValueError) as err:
            q.reply_err(f"{section}.{name}: refused: {getattr(err, 'message', err)}")
            return
        new = getattr(getattr(self.config, section), name)
        log.info("runtime parameter %s.%s = %r", section, name, new)
        q.reply(json.dumps({f"{section}.{name}": new, "ok": True}).encode(), key=f"{prefix}/{section}/{name}")

    def _answer_latency(self, q, prefix: str, path: list[str]) -> None:
        """``.../config/latency/<link>/<key>``: read or change the injection of a link this node
        sends on (other nodes stay silent, so exactly the sender answers)."""
        link, name = "/".join(path[:-1]), (path[-1] if path else "")
        if link not in self.shapers:
            if (not path or path == ["**"]) and self.shapers:
                q.reply(json.dumps({k: dataclasses.asdict(sh.params) for k, sh in self.shapers.items()}).encode(),
                        key=f"{prefix}/latency")
            return
        current = dataclasses.asdict(self.shapers[link].params)
        if name not in current:
            q.reply_err(f"latency.{link}.{name}: unknown key (known: {', '.join(current)})")
            return
        key = f"{prefix}/latency/{link}/{name}"
        if not q.payload:
            q.reply(json.dumps({f"latency.{link}.{name}": current[name]}).encode(), key=key)
            return
        try:
            _, value = parse_override(f"latency.{link}.{name}={q.payload.decode()}")
            new = build(LinkLatency, {**current, name: value}, f'latency."{link}"')
        except (ConfigError, ParamError, UnicodeDecodeError, ValueError) as err:
            q.reply_err(f"latency.{link}.{name}: refused: {getattr(err, 'message', err)}")
            return
        links = {**self.config.latency.links, link: new}
        self.config = dataclasses.replace(self.config, latency=LatencyParams(links=links))
        self.shapers[link].params = new
        log.info("latency injection %s: %s", link, new)
        q.reply(json.dumps({f"latency.{link}.{name}": getattr(new, name), "ok": True}).encode(), key=key)


class NodeRunner:
    """Runs a node's tasks from one base tick (the greatest common divisor of their periods).

    ``tick(t_ns, dt)`` is what an executor calls every base period; each task runs on every
    k-th tick and receives the measured time since its own previous run.
    """

    def __init__(self, node: Node):
        self.node = node
        self.tasks = node.all_tasks()
        periods = [Fraction(t.period_s).limit_denominator(1_000_000) for t in self.tasks]
        base = periods[0]
        for p in periods[1:]:
            base = Fraction(math.gcd(base.numerator * p.denominator, p.numerator * base.denominator),
                            base.denominator * p.denominator)
        self.base_period_s = float(base)
        self._every = [max(1, round(float(p / base))) for p in periods]
        self._last = [None] * len(self.tasks)
        self._k = 0
        self._sched_for = None  # the tasks list the schedule below was built for
        self._sched: list = []

    _MAX_CYCLE = 100_000  # longer task cycles use the plain loop

    def _schedule(self):
        """Per phase of the task cycle (lcm of the task multiples), the indices of the due
        tasks in order; None when the cycle is too long.  Rebuilt if ``tasks`` is replaced."""
        every = self._every
        cycle = 1
        for e in every:
            cycle = cycle * e // math.gcd(cycle, e)
            if cycle > self._MAX_CYCLE:
                break
        tasks = self.tasks
        if cycle > self._MAX_CYCLE or len(every) != len(tasks):
            sched = None
        else:
            sched = [tuple(i for i in range(len(tasks)) if k % every[i] == 0) for k in range(cycle)]
        self._sched_for = tasks
        self._sched = sched
        return sched

    def tick(self, t_ns: int, dt: float) -> None:
        """Run every task that is due on this tick.  For the device this is the 1 kHz path."""
        k = self._k
        self._k = k + 1
        tasks = self.tasks
        sched = self._sched if self._sched_for is tasks else self._schedule()
        if sched is None:
            for i, task in enumerate(tasks):
                if k % self._every[i]:
                    continue
                last = self._last[i]
                self._last[i] = t_ns
                task.fn(t_ns, task.period_s if last is None else (t_ns - last) * 1e-9)
            return
        lasts = self._last
        for i in sched[k % len(sched)]:  # the same tasks, in the same order, as the loop above
            task = tasks[i]
            last = lasts[i]
            lasts[i] = t_ns
            task.fn(t_ns, task.period_s if last is None else (t_ns - last) * 1e-9)
