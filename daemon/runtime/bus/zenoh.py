"""The bus on real Zenoh sessions: the only module of the project that imports zenoh.

zenoh is imported on first use (:func:`_zenoh`), so importing the runtime stays light.
"""

from __future__ import annotations

import dataclasses
import json
import threading
import time
from typing import Any

from daemon.config_zenoh import ZenohSettings, mesh_config, mesh_ports, settings_from

from .mailbox import Inbox, Latest, QueryInbox
from .protocol import BusError, ClosingBus, Query, Replies, has_wildcard

__all__ = ["ZenohBus", "keyexpr_intersects"]

_mono = time.monotonic_ns


def _zenoh():
    import zenoh  # the only import of zenoh in the project

    return zenoh


def keyexpr_intersects(a: str, b: str) -> bool:
    """Whether two key expressions share a key (Zenoh's own rule, ``KeyExpr.intersects``);
    ``BusError`` naming the expression when one is not a valid key expression."""
    z = _zenoh()
    try:
        return z.KeyExpr(a).intersects(z.KeyExpr(b))
    except z.ZError as e:
        raise BusError(f"invalid key expression ({e})".split(" at /")[0]) from None


class _ZQuery(Query):
    __slots__ = ("_q",)

    def __init__(self, q, arrival_ns: int, default_key: str | None):
        p = q.payload
        super().__init__(str(q.key_expr), None if p is None else p.to_bytes(), arrival_ns, default_key)
        self._q = q

    def _send(self, key, payload):
        try:
            self._q.reply(key, payload)
            return True
        except Exception:
            return False

    def _send_err(self, payload):
        try:
            self._q.reply_err(payload)
            return True
        except Exception:
            return False

    def _finish(self):
        try:
            self._q.drop()  # finalises the query now: the querier does not wait for its timeout
        except Exception:
            pass
        self._q = None


class _ZPublisher:
    __slots__ = ("_p",)

    def __init__(self, p):
        self._p = p

    def put(self, payload: bytes) -> None:
        self._p.put(payload)


class _ZToken:
    __slots__ = ("_t",)

    def __init__(self, t):
        self._t = t

    def close(self) -> None:
        if self._t is not None:
            try:
                self._t.undeclare()
            except Exception:
                pass
            self._t = None


class ZenohBus(ClosingBus):
    """A :class:`~daemon.runtime.bus.Bus` on one Zenoh session.

    ``zenoh_cfg`` is a mapping, a :class:`~daemon.config_zenoh.ZenohSettings`, or any object
    with (some of) those attributes: ``mode`` (``peer``), ``connect`` and ``listen`` (endpoint
    lists), ``port_base`` (7461), ``multicast_scouting`` (False), ``gossip`` (True),
    ``config_file`` ("").

    ``node``: when given and both endpoint lists are empty, the endpoints are derived from
    ``port_base`` with :func:`~daemon.config_zenoh.mesh_config` (a name outside the mesh nodes,
    e.g. ``"cli"``, listens on nothing and connects to the three).  Without ``node`` the lists
    are used as given.

    Subscriber callbacks run on a Zenoh binding thread and only store into the mailboxes
    (stamped with ``time.monotonic_ns()`` on arrival, before the payload copy); queries are
    answered from whichever thread polls the :class:`QueryInbox`.
    """

    supports_shaping = True  # publisher(key, shaper=...) injects latency on the sending side

    def __init__(self, zenoh_cfg: Any = None, node: str | None = None):
        zenoh = self._z = _zenoh()
        try:
            p = settings_from(zenoh_cfg)
        except ValueError as e:
            raise BusError(str(e)) from None
        if node is not None and not p.listen and not p.connect:
            m = mesh_config(node, mesh_ports(p.port_base))
            p = dataclasses.replace(p, listen=m["listen"], connect=m["connect"])
        self.params: ZenohSettings = p
        self.node = node
        try:
            conf = zenoh.Config.from_file(p.config_file) if p.config_file else zenoh.Config()
            conf.insert_json5("mode", json.dumps(p.mode))
            conf.insert_json5("connect/endpoints", json.dumps(p.connect))
            conf.insert_json5("listen/endpoints", json.dumps(p.listen))
            conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(p.multicast_scouting)))
            conf.insert_json5("scouting/gossip/enabled", json.dumps(bool(p.gossip)))
            self._session = zenoh.open(conf)
        except Exception as e:  # ZError for bad endpoints/keys; anything else is a config error too
            raise BusError(f"zenoh: cannot open session ({e}); config: {p}") from None
        self._lock = threading.Lock()
        self._delay_line = None  # started on the first shaped publisher
        self._entities: list = []  # keep declared entities alive until close
        self._closed = False
        self._all = zenoh.QueryTarget.ALL
        self._no_consolidation = zenoh.QueryConsolidation(zenoh.ConsolidationMode.NONE)

    # ---------------------------------------------------------------- helpers
    @property
    def session(self):
        if self._closed:
            raise BusError("bus is closed")
        return self._session

    def _keep(self, ent):
        with self._lock:
            self._entities.append(ent)
        return ent

    def zid(self) -> str:
        return str(self.session.zid())

    def peers(self) -> list[str]:
        """Zenoh ids of the peers this session is connected to."""
        return [str(z) for z in self.session.info.peers_zid()]

    def routers(self) -> list[str]:
        return [str(z) for z in self.session.info.routers_zid()]

    # ---------------------------------------------------------------- Bus API
    def publisher(self, key: str, shaper=None):
        """A publisher; with a :class:`~daemon.runtime.shaping.LinkShaper`, messages get the
        link's injected delay, jitter, loss and outages (delivered by a delay-line thread)."""
        pub = _ZPublisher(self._keep(self.session.declare_publisher(key)))
        if shaper is None:
            return pub
        from daemon.runtime.delayline import DelayLine, ShapedPublisher

        if self._delay_line is None:
            self._delay_line = DelayLine()
        return ShapedPublisher(pub, shaper, self._delay_line)

    def latest(self, key: str, admit=None) -> Latest:
        box = Latest(key, admit)
        deliver, mono = box.deliver, _mono

        def on_sample(sample):  # binding thread: (admit and) store
            t = mono()  # the arrival, before the payload copy (0.3-0.8 us earlier for 9 kB, measured)
            deliver(sample.payload.to_bytes(), t)

        self._keep(self.session.declare_subscriber(key, on_sample))
        return box

    def inbox(self, key: str, size: int = 16) -> Inbox:
        box = Inbox(key, size)
        deliver, mono = box.deliver, _mono
        # A subscription without wildcards only ever receives samples for that key, so the key
        # is not rebuilt from each sample.
        fixed = None if has_wildcard(key) else key

        def on_sample(sample):  # binding thread: store only
            t = mono()
            deliver(fixed or str(sample.key_expr), sample.payload.to_bytes(), t)

        self._keep(self.session.declare_subscriber(key, on_sample))
        return box

    def queryable(self, key: str, size: int = 16) -> QueryInbox:
        default_key = None if has_wildcard(key) else key
        box = QueryInbox(key, size, lambda raw, t: _ZQuery(raw, t, default_key))
        deliver, mono = box.deliver, _mono

        def on_query(query):  # binding thread: store only (a refused query is finalised on drop)
            deliver(query, mono())

        self._keep(self.session.declare_queryable(key, on_query))
        return box

    def liveliness_token(self, key: str) -> _ZToken:
        return _ZToken(self._keep(self.session.liveliness().declare_token(key)))

    def get(self, selector: str, payload: bytes | None = None, timeout_s: float = 2.0) -> Replies:
        kw = {} if payload is None else {"payload": bytes(payload)}
        try:
            handler = self.session.get(
                selector, target=self._all, consolidation=self._no_consolidation, timeout=float(timeout_s), **kw
            )
            return _collect(handler)
        except self._z.ZError as e:
            raise BusError(f"get {selector!r}: {e}") from None

    def liveliness_get(self, selector: str, timeout_s: float = 2.0) -> list[str]:
        try:
            handler = self.session.liveliness().get(selector, timeout=float(timeout_s))
            return sorted({k for k, _ in _collect(handler)})
        except self._z.ZError as e:
            raise BusError(f"liveliness_get {selector!r}: {e}") from None

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._entities.clear()
        if self._delay_line is not None:
            self._delay_line.close()  # messages still in flight are dropped, like on a cut link
        try:
            self._session.close()
        except Exception:
            pass


def _collect(handler) -> Replies:
    out = Replies()
    for reply in handler:  # ends when every replier is done or the timeout expires
        ok = reply.ok
        if ok is not None:
            out.append((str(ok.key_expr), ok.payload.to_bytes()))
        else:
            out.errors.append(reply.err.payload.to_bytes())
    return out
