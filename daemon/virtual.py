"""Virtual time: the three nodes in one process on a deterministic event queue.

The real-time executor (``daemon.runtime.host``) runs each node as an OS process over Zenoh on
the wall clock.  This module runs the SAME node classes, unchanged, against

* a :class:`VirtualClock` that only the executor moves (``now_ns()``; nodes never sleep),
* a :class:`VirtualBus` per node (an :class:`~daemon.runtime.bus.InMemoryBus` whose ``put``
  schedules a delivery instead of delivering at once) into the usual mailbox types
  (:class:`~daemon.runtime.bus.Latest`, :class:`~daemon.runtime.bus.Inbox`,
  :class:`~daemon.runtime.bus.QueryInbox`), so a node sees exactly the interface it sees in a
  real process,
* one event queue: a heap of ``(time_ns, order, sequence_no, action, arg)`` for deliveries and
  samplers, merged by ``(time_ns, order)`` with the nodes' periodic ticks (kept out of the heap
  because they are most of the events; the order is the same as if they were in it).

Usage::

    from daemon import config
    from daemon.virtual import VirtualSystem

    vs = VirtualSystem(config.load(None, ['latency."robot/scan".delay_ms=50']), seed=1)
    rec = vs.recorder(period_s=0.01)               # standard time series, see Recorder
    result = vs.run(90.0, stop=lambda s: s.robot.crossed["finish_line"] > 0)
    data = rec.data()                              # {"t": ..., "x": ..., "case": ...} arrays
    vs.robot.state_xy, vs.assist.out, vs.status("assist"), vs.link_stats()

Event rules (all deterministic; nothing reads the wall clock or an unseeded RNG):

* **Ticks.**  Every node's :class:`~daemon.nodes.base.NodeRunner` ticks at its own base
  period (device 1 ms, robot 5 ms, assist 5 ms with the default config), all starting at
  ``t0_ns``, with ``dt`` = the base period exactly (no stalls, no missed ticks).
* **Order within one instant.**  Events are ordered by time, then by class, then by creation:
  first the node ticks (device, robot, assist), then message deliveries (FIFO), then samplers
  (recorders, ``on_sample``, ``at``).  Because a tick only *reads* mailboxes and every ``put``
  becomes a delivery event, no node ever sees, in the same instant, a message sent in that
  instant, so the order in which the nodes tick within an instant changes nothing.  A message
  that arrives exactly at a tick instant is seen at that node's next tick.
* **Links and latency injection.**  A put on ``{ns}/<link>`` for a link of the config's
  ``[latency."<link>"]`` table (``device/cmd_vel``, ``device/state``, ``robot/odom``,
  ``robot/scan``, ``assist/force``) goes through that link's
  :class:`~daemon.runtime.shaping.LinkShaper` -- the same rule as the real-time bus: dropped
  inside an outage window or with probability ``loss``, else delivered at ``send_time +
  delay_ms + U(0, jitter_ms)`` and, unless ``reorder``, never before the previous message of
  the link (jitter bunches messages instead of reordering them).  One decision per published
  message, for all subscribers of the key.  Each link draws from its own numpy Generator seeded
  from ``(seed, link)``, so traffic on one link never shifts another link's draws.
* **Keys without a latency entry** (``robot/event``, ``assist/debug``, probes...) and inactive
  links are delivered *at the send time*, as a delivery event after the current one (the same
  rule: visible from the next tick on).  A zero-delay message on a key nobody subscribes to is
  dropped at once (no subscriber could appear before it would have been delivered).
* **Arrival time** stamped into the mailbox = the virtual time of the delivery event, so
  staleness (judged on arrival) and latency (arrival - stamp) are measured in virtual time.

Link changes at run time: :meth:`VirtualSystem.set_link`, :meth:`VirtualSystem.cut`,
:meth:`VirtualSystem.restore`; counters in :meth:`VirtualSystem.link_stats`.

Queries (``bus.get``, :meth:`VirtualSystem.query`) are queued in the node's
:class:`~daemon.runtime.bus.QueryInbox` and answered by the node's own ``service`` task: the
call advances virtual time until every queried node answered (at most ``timeout_s`` of
virtual time).  Neither it nor :meth:`VirtualSystem.run` / :meth:`VirtualSystem.close` may be
called from inside an event (a tick, a sampler, a stop predicate).

Speed: ``python -m daemon.virtual`` (or :func:`benchmark_virtual`) reports simulated seconds
per wall second (and per CPU second) of the full closed loop, 1 kHz device physics included;
``--profile`` prints a cProfile of one run.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import math
import os
import statistics
import time
import zlib
from typing import Any, Callable, Iterable

import numpy as np

from daemon.config import LINKS
from daemon.runtime.scheduler import NodeRunner
from daemon.runtime.bus import (
    BusError,
    Inbox,
    InMemoryBus,
    InMemoryNetwork,
    Latest,
    Replies,
)
from daemon.runtime.shaping import LinkLatency, LinkShaper

__all__ = [
    "VirtualClock",
    "VirtualBus",
    "VirtualSystem",
    "Recorder",
    "RunResult",
    "LinkStats",
    "NODE_ORDER",
    "benchmark_virtual",
]

NODE_ORDER = ("device", "robot", "assist")

# event classes: the second element of a heap entry (ties within one instant)
_TICK = 0  # + node index
_DELIVERY = 10
_SAMPLE = 20


class VirtualClock:
    """The virtual clock: ``now_ns()`` is the time of the event being executed."""

    __slots__ = ("_t",)

    def __init__(self, t0_ns: int = 0):
        self._t = int(t0_ns)

    def now_ns(self) -> int:
        return self._t

    def sleep_until(self, t_ns: int) -> None:
        raise RuntimeError("virtual time: nodes never sleep; the executor moves the clock")


# ================================================================== links
@dataclasses.dataclass
class LinkStats:
    sent: int = 0  # puts on the link
    dropped: int = 0  # lost to injected loss or outage
    delivered: int = 0  # delivery events executed
    max_delay_ms: float = 0.0  # largest applied delay (order preservation included)

    @property
    def in_flight(self) -> int:
        return self.sent - self.dropped - self.delivered


class _Link:
    """One link: its :class:`~daemon.runtime.shaping.LinkShaper` (the same injection rule as the
    real-time bus) with its own RNG stream, plus counters."""

    __slots__ = ("name", "shaper", "active", "stats")

    def __init__(self, name: str, params: LinkLatency, seed: int):
        self.name = name
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(name.encode())])
        self.shaper = LinkShaper(params, rng)
        self.active = bool(params.active)
        self.stats = LinkStats()

    @property
    def params(self) -> LinkLatency:
        return self.shaper.params

    def set(self, params: LinkLatency) -> None:
        self.shaper.params = params
        self.active = bool(params.active)

    def arrival(self, t_ns: int) -> int | None:
        """Arrival time of a message sent at ``t_ns``, or None when it is lost."""
        st = self.stats
        st.sent += 1
        if not self.active:
            return t_ns
        a = self.shaper.schedule(t_ns)
        if a is None:
            st.dropped += 1
            return None
        if a < t_ns:
            a = t_ns
        d = (a - t_ns) * 1e-6
        if d > st.max_delay_ms:
            st.max_delay_ms = d
        return a


# ================================================================== bus
class _VirtualNetwork(InMemoryNetwork):
    def __init__(self, clock):
        super().__init__(clock)
        self.version = 0  # bumped on every subscription change (routing cache key)


class _VPublisher:
    __slots__ = ("_send", "key", "_link", "_bus")

    def __init__(self, bus: "VirtualBus", key: str, link: _Link | None):
        self._bus, self.key, self._link = bus, key, link
        self._send = bus._system._send

    def put(self, payload: bytes) -> None:
        if self._bus._closed:
            raise BusError("bus is closed")
        self._send(self.key, bytes(payload), self._link)


class VirtualBus(InMemoryBus):
    """An :class:`InMemoryBus` on the system's event queue: ``put`` schedules a delivery
    (latency injection per link, see the module doc) instead of delivering synchronously;
    arrival times are the virtual time of the delivery."""

    def __init__(self, system: "VirtualSystem"):
        super().__init__(network=system.network)
        self._system = system

    # delivery side: mailboxes are stamped with the virtual clock at delivery
    def _subscribe(self, key: str, deliver: Callable[[str, bytes], None]) -> None:
        super()._subscribe(key, deliver)
        self.network.version += 1

    def latest(self, key: str, admit=None) -> Latest:
        box = Latest(key, admit)
        clock = self._system.clock
        store = box.deliver

        def deliver(k, p):
            store(p, clock._t)

        self._subscribe(key, deliver)
        return box

    def inbox(self, key: str, size: int = 16) -> Inbox:
        box = Inbox(key, size)
        clock = self._system.clock
        store = box.deliver

        def deliver(k, p):
            store(k, p, clock._t)

        self._subscribe(key, deliver)
        return box

    # sending side
    def _put(self, key: str, payload: bytes) -> None:
        self._check()
        self._system._send(key, payload, self._system._link_for(key))

    def publisher(self, key: str) -> _VPublisher:
        self._check()
        return _VPublisher(self, key, self._system._link_for(key))

    def get(self, selector: str, payload: bytes | None = None, timeout_s: float = 2.0) -> Replies:
        self._check()
        return self._system.query(selector, payload, timeout_s)

    def close(self) -> None:
        super().close()
        self.network.version += 1


# ================================================================== results, recorder
@dataclasses.dataclass(frozen=True)
class RunResult:
    t_s: float  # virtual time reached (s since t0)
    simulated_s: float  # virtual time covered by this call
    wall_s: float
    cpu_s: float  # process CPU time used (less sensitive than wall time to other load)
    stopped: bool  # the stop predicate ended the run
    events: int

    @property
    def speed(self) -> float:
        """Simulated seconds per wall second."""
        return self.simulated_s / self.wall_s if self.wall_s > 0 else math.inf

    @property
    def cpu_speed(self) -> float:
        """Simulated seconds per CPU second of this process."""
        return self.simulated_s / self.cpu_s if self.cpu_s > 0 else math.inf


# name -> (node, fn(system) -> float): what a later issue's metrics and figures need
def _standard_signals() -> dict[str, tuple[str, Callable[["VirtualSystem"], float]]]:
    def dev(attr):
        return lambda s: math.nan if s.device.out is None else float(getattr(s.device.out, attr))

    def asst(attr, default=math.nan):
        return lambda s: default if s.assist.out is None else float(getattr(s.assist.out, attr))

    robot = {
        # robot (simulation truth)
        "x": lambda s: s.robot.state_xy.x,
        "y": lambda s: s.robot.state_xy.y,
        "theta": lambda s: s.robot.state_xy.theta,
        "v": lambda s: s.robot.state_xy.v,
        "omega": lambda s: s.robot.state_xy.omega,
        "robot_cmd_v": lambda s: s.robot.cmd[0],  # the command the robot is executing
        "robot_cmd_omega": lambda s: s.robot.cmd[1],
        "collisions": lambda s: float(s.robot.collisions),
        "in_contact": lambda s: float(s.robot.in_contact),
        "distance_m": lambda s: s.robot.distance_m,
        "start_line": lambda s: float(s.robot.crossed["start_line"]),
        "finish_line": lambda s: float(s.robot.crossed["finish_line"]),
    }
    device = {
        "v_cmd": dev("v_cmd"),  # eq. 7-8 velocity commands
        "omega_cmd": dev("omega_cmd"),
        "x1": dev("x1"),  # handle positions (encoder)
        "x2": dev("x2"),
        "f_cmd_v": dev("f_cmd1"),  # force actually commanded on the device (scaled, saturated)
        "f_cmd_omega": dev("f_cmd2"),
        "f_target_v": lambda s: s.device.f_target[0],  # latest assist force that reached the device
        "f_target_omega": lambda s: s.device.f_target[1],
        "force_scale": lambda s: s.device.force_scale,
        "f_hand_v": dev("f_hand1"),  # true hand force (simulation truth)
        "f_hand_omega": dev("f_hand2"),
        "f_op_v": dev("f_op_hat1"),  # RFOB estimate of the operator's force
        "f_op_omega": dev("f_op_hat2"),
    }
    assist = {
        # what the assist computed on its last scan
        "case": asst("case", 0.0),
        "ttc": asst("ttc", math.inf),
        "assist_f_v": asst("f_v", 0.0),
        "assist_f_omega": asst("f_omega", 0.0),
        "chosen_arc": asst("chosen", -1.0),
        "v_avo": asst("v_avo"),
        "assist_ok": lambda s: float(s.assist.assist_state == "ok"),
    }
    return {**{k: ("robot", f) for k, f in robot.items()}, **{k: ("device", f) for k, f in device.items()},
            **{k: ("assist", f) for k, f in assist.items()}}


STANDARD_SIGNALS = tuple(_standard_signals())


class Recorder:
    """Samples named signals every ``period_s`` of virtual time (after the ticks and deliveries
    of that instant).  ``signals``: names from :data:`STANDARD_SIGNALS` (default: every one
    whose node runs in the system); ``extra``: more ``name -> fn(system) -> float``.
    :meth:`data` returns ``{"t": seconds since t0, name: values}`` as float arrays."""

    def __init__(self, system: "VirtualSystem", period_s: float = 0.01, *,
                 signals: Iterable[str] | None = None, extra: dict[str, Callable] | None = None):
        std = _standard_signals()
        if signals is None:
            signals = [n for n, (node, _) in std.items() if node in system.nodes]
        fns = {}
        for name in signals:
            if name not in std:
                raise KeyError(f"unknown signal {name!r} (known: {', '.join(std)})")
            fns[name] = std[name][1]
        fns.update(extra or {})
        self.names = tuple(fns)
        self._fns = tuple(fns.values())
        self._t0 = system.t0_ns
        self._t: list[int] = []
        self._rows: list[tuple] = []
        self.handle = system.on_sample(period_s, self.sample)

    def sample(self, system: "VirtualSystem") -> None:
        self._t.append(system.clock._t)
        self._rows.append(tuple([fn(system) for fn in self._fns]))

    def __len__(self) -> int:
        return len(self._t)

    def data(self) -> dict[str, np.ndarray]:
        out = {"t": (np.asarray(self._t, dtype=np.int64) - self._t0) * 1e-9}
        cols = np.asarray(self._rows, dtype=float).reshape(len(self._rows), len(self.names))
        for i, name in enumerate(self.names):
            out[name] = cols[:, i].copy()
        return out

    def stop(self) -> None:
        self.handle.cancel()


class _TickSource:
    """A node's periodic tick: next time, order within an instant, period, the tick."""

    __slots__ = ("t", "order", "period_ns", "tick", "dt")

    def __init__(self, t: int, order: int, period_ns: int, tick):
        self.t, self.order, self.period_ns, self.tick = t, order, period_ns, tick
        self.dt = period_ns * 1e-9


class _Periodic:
    __slots__ = ("fn", "period_ns", "cancelled")

    def __init__(self, fn, period_ns):
        self.fn, self.period_ns, self.cancelled = fn, period_ns, False

    def cancel(self) -> None:
        self.cancelled = True


# ================================================================== the system
class VirtualSystem:
    """Device, robot and assist nodes (or a subset, ``nodes=``) in virtual time.

    ``config``: a loaded :class:`daemon.config.Config`; ``seed`` seeds the latency-injection
    RNG (None means 0: every run is reproducible; LRF noise and the operators have their own
    seeds in the config); ``t0_ns``: virtual time of the first tick.
    """

    def __init__(self, config, *, seed: int | None = None, nodes: Iterable[str] = NODE_ORDER, t0_ns: int = 0):
        from daemon.runtime.host import node_class

        self.config = config
        self.seed = 0 if seed is None else int(seed)
        self.t0_ns = int(t0_ns)
        self.clock = VirtualClock(self.t0_ns)
        self.network = _VirtualNetwork(self.clock)
        self.ns = config.system.namespace
        self._q: list = []  # heap of (time_ns, order, sequence_no, action, arg)
        self._sources: list[_TickSource] = []
        self._count = itertools.count()
        self._in_event = False
        self._closed = False
        self._events = 0
        self._routes: dict[str, tuple] = {}
        self._routes_version = -1
        self._links: dict[str, _Link] = {
            link: _Link(link, config.latency.of(link), self.seed) for link in LINKS}
        self._link_by_key = {f"{self.ns}/{link}": lk for link, lk in self._links.items()}
        names = [n for n in NODE_ORDER if n in set(nodes)]
        unknown = set(nodes) - set(NODE_ORDER)
        if unknown:
            raise ValueError(f"unknown node(s) {sorted(unknown)} (known: {', '.join(NODE_ORDER)})")
        self.nodes: dict[str, Any] = {}
        self.runners: dict[str, NodeRunner] = {}
        for name in names:
            node = node_class(name)(config, VirtualBus(self), self.clock)
            runner = NodeRunner(node)
            node.loop_stats = self._loop_stats_fn(runner)
            self.nodes[name] = node
            self.runners[name] = runner
        for name in names:
            self._schedule_ticks(self.runners[name], NODE_ORDER.index(name))

    # ---- access ---------------------------------------------------------------------------
    @property
    def device(self):
        return self.nodes["device"]

    @property
    def robot(self):
        return self.nodes["robot"]

    @property
    def assist(self):
        return self.nodes["assist"]

    @property
    def now_ns(self) -> int:
        return self.clock._t

    @property
    def t_s(self) -> float:
        """Virtual seconds since t0."""
        return (self.clock._t - self.t0_ns) * 1e-9

    def bus(self) -> VirtualBus:
        """Another bus on the system (probes: extra subscribers, injected messages)."""
        return VirtualBus(self)

    def status(self, node: str) -> dict:
        """The node's status document now (what ``{ns}/{node}/status`` would answer)."""
        return self.nodes[node].status(self.clock._t)

    @staticmethod
    def _loop_stats_fn(runner: NodeRunner):
        period = runner.base_period_s

        def stats() -> dict:  # the status document's "loop" entry: virtual time never stalls
            return {"executor": "virtual", "period_s": period, "rate_hz": 1.0 / period,
                    "ticks": runner._k, "missed_ticks": 0}

        return stats

    # ---- scheduling -----------------------------------------------------------------------
    def _push(self, t_ns: int, order: int, fn, arg=None) -> None:
        heapq.heappush(self._q, (t_ns, order, next(self._count), fn, arg))

    def _schedule_ticks(self, runner: NodeRunner, index: int) -> None:
        """Node ticks are kept out of the heap (they are most of the events): a list of
        periodic sources, each with its next time; :meth:`_run_to` merges them with the heap
        by (time, order), exactly as if they were heap entries."""
        period_ns = round(runner.base_period_s * 1e9)
        if period_ns <= 0:
            raise ValueError(f"{runner.node.name}: base period {runner.base_period_s} s is not positive")
        self._sources.append(_TickSource(self.t0_ns, _TICK + index, period_ns, runner.tick))
        self._sources.sort(key=lambda src: src.order)

    def on_sample(self, period_s: float, fn: Callable[["VirtualSystem"], None], *,
                  start_s: float | None = None) -> _Periodic:
        """Call ``fn(system)`` every ``period_s`` of virtual time, first at ``start_s``
        (seconds since t0; default: now), after the ticks and deliveries of that instant.
        Returns a handle with ``cancel()``."""
        period_ns = round(period_s * 1e9)
        if period_ns <= 0:
            raise ValueError("period_s must be > 0")
        h = _Periodic(fn, period_ns)
        q, count, push = self._q, self._count, heapq.heappush
        clock = self.clock

        def ev(_arg):
            if h.cancelled:
                return
            fn(self)
            push(q, (clock._t + period_ns, _SAMPLE, next(count), ev, None))

        start = self.clock._t if start_s is None else self.t0_ns + round(start_s * 1e9)
        self._push(max(start, self.clock._t), _SAMPLE, ev)
        return h

    def at(self, t_s: float, fn: Callable[["VirtualSystem"], None]) -> None:
        """Call ``fn(system)`` once at virtual time ``t_s`` (seconds since t0), sampler class."""
        t = max(self.clock._t, self.t0_ns + round(t_s * 1e9))
        self._push(t, _SAMPLE, lambda _a: fn(self))

    def recorder(self, period_s: float = 0.01, **kw) -> Recorder:
        """A :class:`Recorder` of the standard signals, sampling from now on."""
        return Recorder(self, period_s, **kw)

    # ---- bus internals --------------------------------------------------------------------
    def _link_for(self, key: str) -> _Link | None:
        return self._link_by_key.get(key)

    def _route(self, key: str) -> tuple:
        net = self.network
        if self._routes_version != net.version:
            self._routes.clear()
            self._routes_version = net.version
        r = self._routes.get(key)
        if r is None:
            r = net.subscribers(key)
            self._routes[key] = r
        return r

    def _send(self, key: str, payload: bytes, link: _Link | None) -> None:
        # (every published message passes here: _Link.arrival's inactive case and _route's
        # cache hit are written out)
        t = self.clock._t
        if link is None:
            arrival = t
        elif not link.active:  # _Link.arrival: delivered at the send time
            link.stats.sent += 1
            arrival = t
        else:
            arrival = link.arrival(t)
            if arrival is None:
                return
        if arrival == t:
            r = self._routes.get(key) if self._routes_version == self.network.version else None
            if r is None:
                r = self._route(key)
            if not r:
                # nobody subscribed, and nobody can subscribe before this instant's deliveries
                # run (a subscriber created later in this instant, or between runs, would not
                # get it)
                if link is not None:
                    link.stats.delivered += 1
                return
        heapq.heappush(self._q, (arrival, _DELIVERY, next(self._count), self._deliver, (key, payload, link)))

    def _deliver(self, arg) -> None:
        key, payload, link = arg
        if link is not None:
            link.stats.delivered += 1
        r = self._routes.get(key) if self._routes_version == self.network.version else None
        for d in self._route(key) if r is None else r:
            d(key, payload)

    # ---- links ----------------------------------------------------------------------------
    def set_link(self, link: str, **changes) -> LinkLatency:
        """Change a link's injection from now on (``delay_ms``, ``jitter_ms``, ``loss``, and any
        other :class:`~daemon.runtime.shaping.LinkLatency` field); messages already in flight
        keep their arrival time."""
        from daemon.params import check

        lk = self._get_link(link)
        new = dataclasses.replace(lk.params, **changes)
        check(new, f'latency."{link}"')
        lk.set(new)
        return new

    def cut(self, link: str) -> None:
        """Lose every message on ``link`` from now on (loss = 1)."""
        self.set_link(link, loss=1.0)

    def restore(self, link: str) -> None:
        """Back to the config's injection for ``link``."""
        self._get_link(link).set(self.config.latency.of(link))

    def link_stats(self) -> dict[str, LinkStats]:
        return {name: dataclasses.replace(lk.stats) for name, lk in self._links.items()}

    def _get_link(self, link: str) -> _Link:
        try:
            return self._links[link]
        except KeyError:
            raise KeyError(f"unknown link {link!r} (known: {', '.join(LINKS)})") from None

    # ---- running --------------------------------------------------------------------------
    def _run_to(self, t_end: int) -> None:
        """Execute every event with time <= t_end, in (time, order, creation) order."""
        q, pop, clock, srcs = self._q, heapq.heappop, self.clock, self._sources
        n = 0
        while True:
            # the earliest tick source (ties: lower order first; srcs are sorted by order), and
            # the earliest (time, order) of the others, which bounds its run below
            src = None
            st = so = 0
            bound_t, bound_o = t_end + 1, -1
            for s_ in srcs:
                t_ = s_.t
                if src is None:
                    src, st, so = s_, t_, s_.order
                elif t_ < st:
                    if st < bound_t or (st == bound_t and so < bound_o):
                        bound_t, bound_o = st, so
                    src, st, so = s_, t_, s_.order
                elif t_ < bound_t or (t_ == bound_t and s_.order < bound_o):
                    bound_t, bound_o = t_, s_.order
            if src is None:
                st, so = t_end + 1, 0  # heap events only
            # the heap events before that tick (none of them moves a tick source)
            while q:
                top = q[0]
                tt = top[0]
                if not (tt < st or (tt == st and top[1] < so)):
                    break
                if tt > t_end:
                    src = None
                    break
                t, _o, _s, fn, arg = pop(q)
                clock._t = t
                fn(arg)
                n += 1
            if src is None or st > t_end:
                break
            # run this source while it stays the earliest: other sources' next ticks (bound_t,
            # bound_o) and the heap's top (re-read after every tick: a tick schedules
            # deliveries) bound it
            period, tick, dt = src.period_ns, src.tick, src.dt
            t = st
            while True:
                clock._t = t
                src.t = t + period  # first: a tick that raises is not run again
                tick(t, dt)
                n += 1
                t += period
                if t > bound_t or (t == bound_t and so > bound_o):
                    break
                if q:
                    top = q[0]
                    if top[0] < t or (top[0] == t and top[1] < so):
                        break
        self._events += n
        if clock._t < t_end:
            clock._t = t_end

    def run(self, until_s: float, *, stop: Callable[["VirtualSystem"], bool] | None = None,
            stop_period_s: float = 0.01) -> RunResult:
        """Run until virtual time ``until_s`` (seconds since t0; a later call continues), or
        until ``stop(system)`` returns True; ``stop`` is checked every ``stop_period_s`` of
        virtual time, after everything due at that instant ran."""
        if self._in_event:
            raise RuntimeError("run() called from inside an event")
        end = self.t0_ns + round(until_s * 1e9)
        start = self.clock._t
        ev0 = self._events
        w0 = time.perf_counter()
        c0 = time.process_time()
        stopped = False
        self._in_event = True
        try:
            if stop is None:
                self._run_to(end)
            else:
                step = max(1, round(stop_period_s * 1e9))
                t = start
                while t < end:
                    t = min(end, t + step)
                    self._run_to(t)
                    if stop(self):
                        stopped = True
                        break
        finally:
            self._in_event = False
        wall = time.perf_counter() - w0
        cpu = time.process_time() - c0
        return RunResult(t_s=self.t_s, simulated_s=(self.clock._t - start) * 1e-9, wall_s=wall, cpu_s=cpu,
                         stopped=stopped, events=self._events - ev0)

    def run_for(self, duration_s: float, **kw) -> RunResult:
        """:meth:`run` for ``duration_s`` more seconds of virtual time."""
        return self.run(self.t_s + duration_s, **kw)

    def query(self, selector: str, payload: bytes | None = None, timeout_s: float = 2.0) -> Replies:
        """A Zenoh-style ``get`` in virtual time: queue the query in every matching queryable,
        then run the system until all of them answered (or ``timeout_s`` of virtual time)."""
        if self._in_event:
            raise BusError("a query cannot wait inside an event (a tick or a sampler)")
        pending = self.network.post_query(selector, payload, self.clock.now_ns())
        self.run(self.t_s + float(timeout_s), stop=lambda s: pending.done(), stop_period_s=0.001)
        return pending.result()

    def close(self) -> None:
        """Safe stop, as the real host does it: the nodes' loops stop (no more ticks), every
        node runs its safe stop (device: zero force and a zero velocity command; robot: stop;
        assist: zero force, state ``off``), the messages due now are delivered, and the nodes'
        buses close.  Later :meth:`run` calls only deliver what is still in flight."""
        if self._closed:
            return
        if self._in_event:
            raise RuntimeError("close() called from inside an event")
        self._closed = True
        self._sources.clear()
        now = self.clock._t
        for node in self.nodes.values():
            node.deactivate(now)
        self._run_to(now)
        for node in self.nodes.values():
            node.bus.close()


# ================================================================== benchmark
def benchmark_virtual(sim_s: float = 30.0, repeats: int = 5, overrides: Iterable[str] = (),
                      seed: int = 0, echo: Callable[[str], None] | None = print) -> dict:
    """Simulated seconds per wall second of the full closed loop (default config), ``repeats``
    fresh systems of ``sim_s`` virtual seconds each.  Reports the median, the runs and the
    machine's load average before and after (a speed figure means little without it)."""
    from daemon import config as cfgmod

    cfg = cfgmod.load(None, list(overrides))
    load0 = os.getloadavg()
    speeds, cpu_speeds, builds = [], [], []
    for i in range(repeats):
        w0 = time.perf_counter()
        system = VirtualSystem(cfg, seed=seed)
        builds.append(time.perf_counter() - w0)
        r = system.run(sim_s)
        speeds.append(r.speed)
        cpu_speeds.append(r.cpu_speed)
        if echo:
            echo(f"run {i + 1}/{repeats}: {r.simulated_s:.1f} s simulated in {r.wall_s:.2f} s wall "
                 f"= {r.speed:.1f}x real time ({r.cpu_speed:.1f}x per CPU second; {r.events} events; robot travelled "
                 f"{system.robot.distance_m:.1f} m)")
    out = {"sim_s": sim_s, "speeds": speeds, "median_speed": statistics.median(speeds),
           "cpu_speeds": cpu_speeds, "median_cpu_speed": statistics.median(cpu_speeds),
           "build_s": statistics.median(builds), "loadavg_before": load0, "loadavg_after": os.getloadavg(),
           "cpus": os.cpu_count()}
    if echo:
        echo(f"median {out['median_speed']:.1f}x real time ({out['median_cpu_speed']:.1f}x per CPU second) over {repeats} runs; "
             f"load average {load0[0]:.2f} before, {out['loadavg_after'][0]:.2f} after ({out['cpus']} CPUs)")
    return out


def _main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m daemon.virtual",
                                 description="Benchmark the virtual-time executor (closed loop, default config).")
    ap.add_argument("--sim-s", type=float, default=30.0, help="virtual seconds per run")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="config override a.b=value")
    ap.add_argument("--profile", action="store_true", help="cProfile one run, top 30 by own time")
    args = ap.parse_args(argv)
    if args.profile:
        import cProfile
        import pstats

        from daemon import config as cfgmod

        system = VirtualSystem(cfgmod.load(None, args.overrides))
        prof = cProfile.Profile()
        prof.enable()
        system.run(args.sim_s)
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(30)
        return 0
    benchmark_virtual(args.sim_s, args.repeats, args.overrides)
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
