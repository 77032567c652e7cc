"""What every node shares: declared tasks, monitored subscriptions, status and runtime config.

A node declares its periodic tasks (:class:`~daemon.runtime.scheduler.Task`), its
subscriptions (:meth:`Node.subscribe`, latest-value mailboxes decoded strictly, with per-key
counters) and its publishers.  An executor drives it
(:class:`~daemon.runtime.scheduler.NodeRunner`), so the same node runs in a real-time process
(``daemon.runtime.host``) or in virtual time.  Status queries and runtime parameter changes are
served from the node's own loop (the ``service`` task), never from a network callback, at a
bounded cost per tick: at most QUERIES_PER_SERVICE of each kind (the rest wait in the bounded
query inbox, which refuses and counts what does not fit), status answered from a snapshot
rebuilt at most every STATUS_REFRESH_S, and no exception from one query leaves the service
(caught, counted, reported in status under ``queries``).  The config queries themselves are
:mod:`daemon.nodes.config_query`.
"""

from __future__ import annotations

import json
import logging
import os
import socket
from typing import Any, Callable

import numpy as np

import zlib

from daemon.config import LINKS
from daemon.nodes.config_query import answer_config
from daemon.runtime.scheduler import Task
from daemon.runtime.shaping import LinkShaper
from daemon.nodes.subscription import LATENCY_WINDOW, SampleWindow, Subscription, json_float  # noqa: F401 (re-exported)

log = logging.getLogger("ttc_assist")

SERVICE_PERIOD_S = 0.05  # status queries, config changes, watchdog: 20 Hz
QUERIES_PER_SERVICE = 4  # status (and, separately, config) queries answered per service tick: <= 80/s each
QUERY_INBOX = 16  # pending queries of each kind; more are refused (unanswered) and counted
STATUS_REFRESH_S = (
    0.2  # the status snapshot is rebuilt at most this often (5 Hz; ~2 ms a rebuild), and after a config change
)
REJECT_LOG_INTERVAL_NS = 1_000_000_000  # log a rejected payload at most once a second per key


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
        self._status_q = bus.queryable(self.key(f"{self.name}/status"), QUERY_INBOX)
        self._config_q = bus.queryable(self.key(f"{self.name}/config/**"), QUERY_INBOX)
        self.queries = {"answered": 0, "failed": 0, "last_error": ""}
        self._query_log_ns = -REJECT_LOG_INTERVAL_NS
        self._snapshot: bytes | None = None  # the last status document, JSON
        self._snapshot_ns = 0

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
        if suffix in LINKS and self.bus.supports_shaping:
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
        """Answer pending queries (a bounded number) and run hooks (e.g. the watchdog)."""
        self._answer(self._status_q, self._answer_status, t_ns)
        config = self.config
        self._answer(self._config_q, lambda q, _t: answer_config(self, q), t_ns)
        if self.config is not config:
            self._snapshot = None  # a changed parameter shows in the next status at once
        for hook in self.service_hooks:
            hook(t_ns)

    def _answer(self, inbox, answer: Callable[[Any, int], None], t_ns: int) -> None:
        """At most QUERIES_PER_SERVICE queries of ``inbox``; an exception while answering one is
        counted, logged (at most once a second) and answered with an error, never raised."""
        for _ in range(QUERIES_PER_SERVICE):
            q = inbox.try_recv()
            if q is None:
                return
            try:
                answer(q, t_ns)
                self.queries["answered"] += 1
            except Exception as err:  # noqa: BLE001 - one query must never end the loop
                self.queries["failed"] += 1
                self.queries["last_error"] = f"{type(err).__name__}: {err}"[:200]
                if t_ns - self._query_log_ns >= REJECT_LOG_INTERVAL_NS:
                    self._query_log_ns = t_ns
                    log.warning(
                        "query %s failed: %s (%d so far)",
                        q.key[:120],
                        self.queries["last_error"],
                        self.queries["failed"],
                    )
                q.reply_err(
                    f"{self.name}: internal error answering the query ({type(err).__name__}); counted in status"
                )
            finally:
                q.close()  # finished now, answered or not (a node that stays silent too)

    def _answer_status(self, q, t_ns: int) -> None:
        """Reply from the snapshot, rebuilt when older than STATUS_REFRESH_S."""
        if self._snapshot is None or t_ns - self._snapshot_ns >= STATUS_REFRESH_S * 1e9:
            self._snapshot_ns = t_ns
            self._snapshot = json.dumps(self.status(t_ns)).encode()
        q.reply(self._snapshot)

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
            "queries": {**self.queries, "refused_full": self._status_q.dropped + self._config_q.dropped},
            **self.node_status(now_ns),
        }

    def runtime_params(self) -> dict[str, dict[str, Any]]:
        d = self.config.to_dict()
        return {s: d[s] for s in self.runtime_sections}
