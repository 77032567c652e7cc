"""The three nodes in one process, in virtual time: :class:`VirtualSystem`."""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Callable, Iterable

from daemon.config import LINKS
from daemon.runtime.bus import BusError, InMemoryNetwork, Replies
from daemon.runtime.clock import ManualClock
from daemon.runtime.scheduler import NodeRunner
from daemon.runtime.shaping import LinkLatency

from .bus import Router, VirtualBus
from .executor import SAMPLE, TICK, EventQueue, Periodic
from .links import Link, LinkStats
from .recorder import Recorder

__all__ = ["NODE_ORDER", "RunResult", "VirtualSystem"]

NODE_ORDER = ("device", "robot", "assist")


@dataclasses.dataclass(frozen=True)
class RunResult:
    """What one :meth:`VirtualSystem.run` covered."""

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


class VirtualSystem:
    """Device, robot and assist nodes (or a subset, ``nodes=``) in virtual time.

    ``config``: a loaded :class:`daemon.config.Config`; ``seed`` seeds the latency-injection
    RNG (None means 0: every run is reproducible; LRF noise and the operators have their own
    seeds in the config); ``t0_ns``: virtual time of the first tick.
    """

    def __init__(self, config, *, seed: int | None = None, nodes: Iterable[str] = NODE_ORDER, t0_ns: int = 0):
        from daemon.runtime.host import node_class

        unknown = set(nodes) - set(NODE_ORDER)
        if unknown:
            raise ValueError(f"unknown node(s) {sorted(unknown)} (known: {', '.join(NODE_ORDER)})")
        self.config = config
        self.seed = 0 if seed is None else int(seed)
        self.t0_ns = int(t0_ns)
        self.clock = ManualClock(self.t0_ns)  # moved only by the event queue
        self.network = InMemoryNetwork(self.clock)
        self.ns = config.system.namespace
        self.events = EventQueue(self.clock)
        self._links = {link: Link(link, config.latency.of(link), self.seed) for link in LINKS}
        self.router = Router(self.network, self.events, {f"{self.ns}/{n}": lk for n, lk in self._links.items()})
        self._in_event = False
        self._closed = False
        self._ticks: list[Periodic] = []
        self.nodes: dict[str, Any] = {}
        self.runners: dict[str, NodeRunner] = {}
        for index, name in enumerate(NODE_ORDER):
            if name in set(nodes):
                self._add_node(name, index, node_class(name))

    def _add_node(self, name: str, index: int, cls) -> None:
        """Build a node on its own bus and schedule its base tick (dt = the base period exactly:
        virtual time has no stalls and no missed ticks)."""
        node = cls(self.config, self.bus(), self.clock)
        runner = NodeRunner(node)
        period_ns = round(runner.base_period_s * 1e9)
        if period_ns <= 0:
            raise ValueError(f"{name}: base period {runner.base_period_s} s is not positive")
        node.loop_stats = lambda: {
            "executor": "virtual",
            "period_s": runner.base_period_s,
            "rate_hz": 1.0 / runner.base_period_s,
            "ticks": runner.ticks,
            "missed_ticks": 0,
        }
        dt = period_ns * 1e-9
        tick = Periodic(lambda t_ns: runner.tick(t_ns, dt), period_ns, TICK + index)
        self._ticks.append(self.events.every(tick, self.t0_ns))
        self.nodes[name] = node
        self.runners[name] = runner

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
        """Virtual time now, ns."""
        return self.clock.now_ns()

    @property
    def t_s(self) -> float:
        """Virtual seconds since t0."""
        return (self.clock.now_ns() - self.t0_ns) * 1e-9

    def bus(self) -> VirtualBus:
        """Another bus on the system (probes: extra subscribers, injected messages)."""
        return VirtualBus(self.network, self.clock, self.router, self.query)

    def status(self, node: str) -> dict:
        """The node's status document now (what ``{ns}/{node}/status`` would answer)."""
        return self.nodes[node].status(self.clock.now_ns())

    # ---- samplers -------------------------------------------------------------------------
    def on_sample(
        self, period_s: float, fn: Callable[["VirtualSystem"], None], *, start_s: float | None = None
    ) -> Periodic:
        """Call ``fn(system)`` every ``period_s`` of virtual time, first at ``start_s``
        (seconds since t0; default: now), after the ticks and deliveries of that instant.
        Returns a handle with ``cancel()``."""
        period_ns = round(period_s * 1e9)
        if period_ns <= 0:
            raise ValueError("period_s must be > 0")
        start = self.clock.now_ns() if start_s is None else self.t0_ns + round(start_s * 1e9)
        return self.events.every(Periodic(lambda _t: fn(self), period_ns, SAMPLE), start)

    def at(self, t_s: float, fn: Callable[["VirtualSystem"], None]) -> None:
        """Call ``fn(system)`` once at virtual time ``t_s`` (seconds since t0), sampler class."""
        self.events.push(self.t0_ns + round(t_s * 1e9), SAMPLE, lambda _a: fn(self))

    def recorder(self, period_s: float = 0.01, **kw) -> Recorder:
        """A :class:`~daemon.virtual.recorder.Recorder` of the standard signals, sampling from now on."""
        return Recorder(self, period_s, **kw)

    # ---- links ----------------------------------------------------------------------------
    def set_link(self, link: str, **changes) -> LinkLatency:
        """Change a link's injection from now on (``delay_ms``, ``jitter_ms``, ``loss``, and any
        other :class:`~daemon.runtime.shaping.LinkLatency` field); messages already in flight
        keep their arrival time."""
        from daemon.params import check

        lk = self._link(link)
        new = dataclasses.replace(lk.params, **changes)
        check(new, f'latency."{link}"')
        lk.set(new)
        return new

    def cut(self, link: str) -> None:
        """Lose every message on ``link`` from now on (loss = 1)."""
        self.set_link(link, loss=1.0)

    def restore(self, link: str) -> None:
        """Back to the config's injection for ``link``."""
        self._link(link).set(self.config.latency.of(link))

    def link_stats(self) -> dict[str, LinkStats]:
        """A copy of every link's counters."""
        return {name: dataclasses.replace(lk.stats) for name, lk in self._links.items()}

    def _link(self, link: str) -> Link:
        try:
            return self._links[link]
        except KeyError:
            raise KeyError(f"unknown link {link!r} (known: {', '.join(LINKS)})") from None

    # ---- running --------------------------------------------------------------------------
    def run(
        self, until_s: float, *, stop: Callable[["VirtualSystem"], bool] | None = None, stop_period_s: float = 0.01
    ) -> RunResult:
        """Run until virtual time ``until_s`` (seconds since t0; a later call continues), or
        until ``stop(system)`` returns True; ``stop`` is checked every ``stop_period_s`` of
        virtual time, after everything due at that instant ran."""
        if self._in_event:
            raise RuntimeError("run() called from inside an event")
        end = self.t0_ns + round(until_s * 1e9)
        start, ev0 = self.clock.now_ns(), self.events.executed
        w0, c0 = time.perf_counter(), time.process_time()
        stopped = False
        self._in_event = True
        try:
            if stop is None:
                self.events.run_to(end)
            else:
                step = max(1, round(stop_period_s * 1e9))
                t = start
                while t < end and not stopped:
                    t = min(end, t + step)
                    self.events.run_to(t)
                    stopped = bool(stop(self))
        finally:
            self._in_event = False
        return RunResult(
            t_s=self.t_s,
            simulated_s=(self.clock.now_ns() - start) * 1e-9,
            wall_s=time.perf_counter() - w0,
            cpu_s=time.process_time() - c0,
            stopped=stopped,
            events=self.events.executed - ev0,
        )

    def run_for(self, duration_s: float, **kw) -> RunResult:
        """:meth:`run` for ``duration_s`` more seconds of virtual time."""
        return self.run(self.t_s + duration_s, **kw)

    def query(self, selector: str, payload: bytes | None = None, timeout_s: float = 2.0) -> Replies:
        """A Zenoh-style ``get`` in virtual time: queue the query in every matching queryable
        (:meth:`~daemon.runtime.bus.InMemoryNetwork.post_query`), then run the system until all
        of them answered (or ``timeout_s`` of virtual time)."""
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
        for tick in self._ticks:
            tick.cancel()
        now = self.clock.now_ns()
        for node in self.nodes.values():
            node.deactivate(now)
        self.events.run_to(now)
        for node in self.nodes.values():
            node.bus.close()
