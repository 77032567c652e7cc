"""Virtual time: the three nodes in one process on a deterministic event queue.

The real-time executor (``daemon.runtime.host``) runs each node as an OS process over Zenoh on
the wall clock.  This package runs the SAME node classes, unchanged, against

* a :class:`~daemon.runtime.clock.ManualClock` that only the event queue moves (nodes never
  sleep),
* a :class:`~daemon.virtual.bus.VirtualBus` per node (an in-memory bus whose ``put`` schedules
  a delivery instead of delivering at once) into the usual mailbox types, so a node sees exactly
  the interface it sees in a real process,
* one event queue (:mod:`daemon.virtual.executor`) for ticks, deliveries and samplers.

Usage::

    from daemon import config
    from daemon.virtual import VirtualSystem

    vs = VirtualSystem(config.load(None, ['latency."robot/scan".delay_ms=50']), seed=1)
    rec = vs.recorder(period_s=0.01)               # standard time series, see Recorder
    result = vs.run(90.0, stop=lambda s: s.robot.crossed["finish_line"] > 0)
    data = rec.data()                              # {"t": ..., "x": ..., "case": ...} arrays
    vs.robot.state_xy, vs.assist.out, vs.status("assist"), vs.link_stats()

Event rules (all deterministic; nothing reads the wall clock or an unseeded RNG):

* **Ticks.**  Every node's :class:`~daemon.runtime.scheduler.NodeRunner` ticks at its own base
  period (device 1 ms, robot 5 ms, assist 5 ms with the default config), all starting at
  ``t0_ns``, with ``dt`` = the base period exactly (no stalls, no missed ticks).
* **Order within one instant.**  Events are ordered by time, then by class, then by creation:
  first the node ticks (device, robot, assist), then message deliveries (FIFO), then samplers
  (recorders, ``on_sample``, ``at``).  Because a tick only *reads* mailboxes and every ``put``
  becomes a delivery event, no node ever sees, in the same instant, a message sent in that
  instant, so the order in which the nodes tick within an instant changes nothing.  A message
  that arrives exactly at a tick instant is seen at that node's next tick.
* **Links and latency injection** (:mod:`daemon.virtual.links`): the same rule as the real-time
  bus, one seeded RNG stream per link.  Keys without a latency entry and inactive links are
  delivered at the send time, as a delivery event after the current one
  (:mod:`daemon.virtual.bus`).
* **Arrival time** stamped into the mailbox = the virtual time of the delivery event, so
  staleness (judged on arrival) and latency (arrival - stamp) are measured in virtual time.

Link changes at run time: :meth:`VirtualSystem.set_link`, :meth:`VirtualSystem.cut`,
:meth:`VirtualSystem.restore`; counters in :meth:`VirtualSystem.link_stats`.

Queries (``bus.get``, :meth:`VirtualSystem.query`) are posted on the in-memory network
(``InMemoryNetwork.post_query``) and answered by the node's own ``service`` task: the call
advances virtual time until every queried node answered (at most ``timeout_s`` of virtual
time).  Neither it nor :meth:`VirtualSystem.run` / :meth:`VirtualSystem.close` may be called
from inside an event (a tick, a sampler, a stop predicate).

Speed: ``python -m daemon.bench.virtual`` (or ``ttc-assist bench --only virtual``) reports
simulated seconds per wall second of the full closed loop, readable and compiled kernels.
"""

from .bus import VirtualBus
from .links import LinkStats
from .recorder import STANDARD_SIGNALS, Recorder
from .system import NODE_ORDER, RunResult, VirtualSystem

__all__ = ["VirtualSystem", "VirtualBus", "Recorder", "RunResult", "LinkStats", "NODE_ORDER", "STANDARD_SIGNALS"]
