"""The bus: the only module that talks to Zenoh.

Nodes see a small :class:`Bus` interface and a few mailbox types; they never import zenoh.

* ``publisher(key).put(payload)`` — publish bytes;
* ``latest(key)`` → :class:`Latest` — latest-value mailbox for control data; ``take()`` returns
  ``(payload, arrival_ns)`` of the newest sample once, None when nothing new arrived;
* ``inbox(key, size)`` → :class:`Inbox` — small FIFO of ``(key, payload, arrival_ns)`` for puts
  that must not be lost to a newer one (config changes); oldest dropped (and counted) when full;
* ``queryable(key)`` → :class:`QueryInbox` — queries are stored, never answered in the network
  callback; the node's loop polls ``try_recv()`` and calls ``Query.reply(...)``;
* ``liveliness_token(key)``, ``get(selector, payload, timeout_s)``, ``liveliness_get(selector)``,
  ``close()``.

Arrival times are stamped when a sample reaches the process (real bus: ``time.monotonic_ns()``
in the Zenoh callback; in-memory bus: ``clock.now_ns()`` at delivery).  Staleness must be
judged on arrival time, not on the sender's stamp.

Two implementations: :class:`ZenohBus` (real sessions) and :class:`InMemoryBus` (one process,
synchronous delivery into the same mailbox types, for unit tests of nodes).  ``import
daemon.runtime.bus`` does not import zenoh; :class:`ZenohBus` does, on construction.

Endpoint scheme (single host, see :func:`mesh_config`): a FULL MESH on loopback.  Every node
listens on its own fixed port (``tcp/127.0.0.1:<port>``, by default ``port_base`` + 0/1/2 for
device/robot/assist) and connects to the ports of the two others; the CLI listens on nothing and
connects to all three.  Multicast scouting is off, so
nothing outside the configured endpoints is ever contacted.  Why a mesh and not a hub: any start
order works (a peer whose connect target is absent keeps retrying in the background, and a node
that starts later connects out to the ones already listening at once), a restarted node
reconnects immediately by itself, and no node is a single point of failure for the links
between the other two (with a hub, the device↔assist force path would die with the robot).
"""

from __future__ import annotations

import collections
import dataclasses
import json
import threading
import time
from typing import Any, Callable, Iterable, Mapping, Protocol

from daemon.params import ParamError, check, param

__all__ = [
    "Bus",
    "BusError",
    "Publisher",
    "Latest",
    "Inbox",
    "Query",
    "QueryInbox",
    "Token",
    "Replies",
    "ZenohSettings",
    "ZenohBus",
    "InMemoryBus",
    "InMemoryNetwork",
    "loopback_endpoints",
    "mesh_config",
    "mesh_ports",
    "MESH_NODES",
    "DEFAULT_MESH_PORTS",
    "keyexpr_intersects",
]

_mono = time.monotonic_ns


class BusError(RuntimeError):
    """The bus could not do what was asked (bad config, session closed, ...)."""


# ================================================================== mailboxes (shared types)
class Latest:
    """Latest-value mailbox.  The delivery side only stores ``(payload, arrival_ns)`` and, if
    the owner set ``waker`` (a :class:`threading.Event`), sets it: an event-driven loop wakes."""

    __slots__ = ("key", "_slot", "_taken", "received", "waker")

    def __init__(self, key: str):
        self.key = key
        self._slot: tuple[bytes, int] | None = None
        self._taken: tuple[bytes, int] | None = None
        self.received = 0  # samples delivered (informational)
        self.waker: threading.Event | None = None

    def _deliver(self, payload: bytes, arrival_ns: int) -> None:
        self._slot = (payload, arrival_ns)  # one atomic store: no lock needed
        self.received += 1
        if self.waker is not None:
            self.waker.set()

    def take(self) -> tuple[bytes, int] | None:
        """The newest ``(payload, arrival_ns)`` not returned before, else None."""
        s = self._slot
        if s is None or s is self._taken:
            return None
        self._taken = s
        return s

    def peek(self) -> tuple[bytes, int] | None:
        """The newest sample ever delivered (whether taken or not), or None."""
        return self._slot


class Inbox:
    """Bounded FIFO of ``(key, payload, arrival_ns)``; the oldest is dropped when full."""

    __slots__ = ("key", "_q", "dropped")

    def __init__(self, key: str, size: int = 16):
        if size < 1:
            raise ValueError("inbox size must be >= 1")
        self.key = key
        self._q: collections.deque = collections.deque(maxlen=size)
        self.dropped = 0

    def _deliver(self, key: str, payload: bytes, arrival_ns: int) -> None:
        q = self._q
        if len(q) == q.maxlen:
            self.dropped += 1
        q.append((key, payload, arrival_ns))

    def try_recv(self) -> tuple[str, bytes, int] | None:
        try:
            return self._q.popleft()
        except IndexError:
            return None

    def __len__(self) -> int:
        return len(self._q)


class Query:
    """A query waiting for the node's answer.

    ``key`` is the query's key expression (may hold wildcards), ``payload`` its payload or
    None, ``arrival_ns`` when it reached this process.  ``reply(payload, key=None)`` answers
    with a sample on ``key`` (default: the queryable's key if concrete, else the query's key if
    concrete); ``final=False`` keeps the query open for more replies.  ``reply_err(text)``
    answers with an error.  ``close()`` finishes without (more) replies.  Reply methods return
    False instead of raising when the answer could not be sent.
    """

    __slots__ = ("key", "payload", "arrival_ns", "_default_key", "finished")

    def __init__(self, key: str, payload: bytes | None, arrival_ns: int, default_key: str | None):
        self.key = key
        self.payload = payload
        self.arrival_ns = arrival_ns
        self._default_key = default_key
        self.finished = False

    def _reply_key(self, key: str | None) -> str:
        if key is not None:
            return key
        if self._default_key is not None:
            return self._default_key
        if not _has_wildcard(self.key):
            return self.key
        raise ValueError(f"query {self.key!r} has wildcards: reply(..., key=...) must name the key")

    def reply(self, payload: bytes, key: str | None = None, *, final: bool = True) -> bool:
        if self.finished:
            return False
        try:
            ok = self._send(self._reply_key(key), bytes(payload))
        finally:
            if final:
                self.close()
        return ok

    def reply_err(self, text: str | bytes) -> bool:
        if self.finished:
            return False
        try:
            return self._send_err(text.encode() if isinstance(text, str) else bytes(text))
        finally:
            self.close()

    def close(self) -> None:
        if not self.finished:
            self.finished = True
            self._finish()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # implemented by the bus
    def _send(self, key: str, payload: bytes) -> bool:
        raise NotImplementedError

    def _send_err(self, payload: bytes) -> bool:
        raise NotImplementedError

    def _finish(self) -> None:
        pass


class QueryInbox:
    """Bounded FIFO of pending queries; ``try_recv()`` returns a :class:`Query` or None.

    When full, new queries are refused (left unanswered: the querier sees no reply) and
    counted in ``dropped``.
    """

    __slots__ = ("key", "_q", "_size", "_wrap", "dropped")

    def __init__(self, key: str, size: int, wrap: Callable[[Any, int], Query]):
        if size < 1:
            raise ValueError("queryable size must be >= 1")
        self.key = key
        self._q: collections.deque = collections.deque()
        self._size = size
        self._wrap = wrap
        self.dropped = 0

    def _deliver(self, raw: Any, arrival_ns: int) -> bool:
        if len(self._q) >= self._size:
            self.dropped += 1
            return False
        self._q.append((raw, arrival_ns))
        return True

    def try_recv(self) -> Query | None:
        try:
            raw, arrival = self._q.popleft()
        except IndexError:
            return None
        return self._wrap(raw, arrival)

    def __len__(self) -> int:
        return len(self._q)


class Replies(list):
    """``list[(key, payload)]`` of the successful replies; ``errors`` holds error payloads."""

    def __init__(self, items: Iterable[tuple[str, bytes]] = (), errors: Iterable[bytes] = ()):
        super().__init__(items)
        self.errors: list[bytes] = list(errors)


class Publisher(Protocol):
    def put(self, payload: bytes) -> None: ...


class Token(Protocol):
    def close(self) -> None: ...


class Bus(Protocol):
    """What a node may do on the bus.  Keys are full key expressions (namespace included)."""

    def publisher(self, key: str) -> Publisher: ...

    def latest(self, key: str) -> Latest: ...

    def inbox(self, key: str, size: int = 16) -> Inbox: ...

    def queryable(self, key: str, size: int = 16) -> QueryInbox: ...

    def liveliness_token(self, key: str) -> Token: ...

    def get(self, selector: str, payload: bytes | None = None, timeout_s: float = 2.0) -> Replies: ...

    def liveliness_get(self, selector: str, timeout_s: float = 2.0) -> list[str]: ...

    def close(self) -> None: ...


# ================================================================== key expressions
def _has_wildcard(key: str) -> bool:
    return "*" in key


def keyexpr_intersects(a: str, b: str) -> bool:
    """Whether two key expressions share a key.  Supports whole-chunk ``*`` (one chunk) and
    ``**`` (zero or more chunks) on both sides — the subset of Zenoh's syntax this project
    uses (no ``$*`` sub-chunk wildcards)."""
    return _chunks_intersect(tuple(a.split("/")), tuple(b.split("/")))


def _chunks_intersect(a: tuple, b: tuple) -> bool:
    memo: dict = {}

    def go(i: int, j: int) -> bool:
        r = memo.get((i, j))
        if r is not None:
            return r
        if i == len(a) and j == len(b):
            r = True
        elif i < len(a) and a[i] == "**":
            r = go(i + 1, j) or (j < len(b) and go(i, j + 1))
        elif j < len(b) and b[j] == "**":
            r = go(i, j + 1) or (i < len(a) and go(i + 1, j))
        elif i == len(a) or j == len(b):
            r = False
        else:
            r = (a[i] == b[j] or a[i] == "*" or b[j] == "*") and go(i + 1, j + 1)
        memo[(i, j)] = r
        return r

    return go(0, 0)


# ================================================================== configuration
MESH_NODES = ("device", "robot", "assist")


def mesh_ports(port_base: int) -> dict[str, int]:
    """``{"device": base, "robot": base + 1, "assist": base + 2}`` (config ``zenoh.port_base``)."""
    return {name: int(port_base) + i for i, name in enumerate(MESH_NODES)}


DEFAULT_MESH_PORTS: dict[str, int] = mesh_ports(7461)


def loopback_endpoints(port: int, host: str = "127.0.0.1") -> list[str]:
    """``["tcp/127.0.0.1:<port>"]``: the endpoint list of one node on loopback."""
    if not (0 <= int(port) <= 65535):
        raise ValueError(f"port out of range: {port}")
    return [f"tcp/{host}:{int(port)}"]


def mesh_config(node: str | None, ports: Mapping[str, int] = DEFAULT_MESH_PORTS, *, host: str = "127.0.0.1", **extra) -> dict:
    """Zenoh settings for the single-host full mesh: ``node`` listens on its own port and
    connects to every other node's port.  ``node=None`` (or a name not in ``ports``, e.g. the
    CLI) listens on nothing and connects to all.  ``extra`` keys are passed through."""
    listen = loopback_endpoints(ports[node], host) if node in ports else []
    connect = [e for name, p in ports.items() if name != node for e in loopback_endpoints(p, host)]
    return {"mode": "peer", "listen": listen, "connect": connect, **extra}


@dataclasses.dataclass(frozen=True)
class ZenohSettings:
    """Zenoh session settings: the config section ``[zenoh]`` (declared here, once)."""

    mode: str = param("peer", choices=("peer", "client", "router"), doc="Zenoh session mode")
    connect: list = param([], doc="endpoints to connect to, e.g. tcp/127.0.0.1:7462")
    listen: list = param([], doc="endpoints to listen on, e.g. tcp/127.0.0.1:7461")
    port_base: int = param(7461, lo=1024, hi=65533, doc="mesh ports base..base+2 (device, robot, assist), used when "
                           "listen and connect are both empty and the bus is given a node name")
    multicast_scouting: bool = param(False, doc="UDP multicast discovery; OFF so a LAN neighbour is never picked up")
    gossip: bool = param(True, doc="gossip discovery over already-established sessions only")
    config_file: str = param("", doc="optional Zenoh JSON5 file loaded first (TLS, auth, ...); the keys above override it")


def _params_from(cfg: Any) -> ZenohSettings:
    if cfg is None:
        return ZenohSettings()
    if isinstance(cfg, ZenohSettings):
        return cfg
    names = {f.name for f in dataclasses.fields(ZenohSettings)}
    if isinstance(cfg, Mapping):
        values = dict(cfg)
    else:  # any object with (some of) the attributes, e.g. another params dataclass
        values = {n: getattr(cfg, n) for n in names if hasattr(cfg, n)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise BusError(f"zenoh: unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(names))})")
    for k in ("connect", "listen"):
        if k in values:
            v = values[k]
            if isinstance(v, str) or not all(isinstance(e, str) for e in v):
                raise BusError(f"zenoh.{k}: expected a list of endpoint strings, got {v!r}")
            values[k] = list(v)
    try:
        p = ZenohSettings(**values)
        check(p, "zenoh")
    except ParamError as e:
        raise BusError(str(e)) from None
    return p


# ================================================================== Zenoh implementation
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


class ZenohBus:
    """A :class:`Bus` on one Zenoh session.

    ``zenoh_cfg`` is a mapping, a :class:`ZenohSettings`, or any object with (some of) those
    attributes such as the config section ``daemon.config.ZenohParams``: ``mode`` (``peer``),
    ``connect`` and ``listen`` (endpoint lists), ``port_base`` (7461), ``multicast_scouting``
    (False), ``gossip`` (True), ``config_file`` ("").

    ``node``: when given and both endpoint lists are empty, the endpoints are derived from
    ``port_base`` with :func:`mesh_config` (a name outside :data:`MESH_NODES`, e.g. ``"cli"``,
    listens on nothing and connects to the three).  Without ``node`` the lists are used as given.

    Subscriber callbacks run on a Zenoh binding thread and only store into the mailboxes;
    queries are answered from whichever thread polls the :class:`QueryInbox`.
    """

    supports_shaping = True  # publisher(key, shaper=...) injects latency on the sending side

    def __init__(self, zenoh_cfg: Any = None, node: str | None = None):
        import zenoh  # the only import of zenoh in the project

        self._z = zenoh
        p = _params_from(zenoh_cfg)
        if node is not None and not p.listen and not p.connect:
            m = mesh_config(node, mesh_ports(p.port_base))
            p = dataclasses.replace(p, listen=m["listen"], connect=m["connect"])
        self.params = p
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

    def latest(self, key: str) -> Latest:
        box = Latest(key)
        mono = _mono

        def on_sample(sample):  # binding thread: store only
            # Stamped before the payload copy (the arrival, not the end of copying up to 9 kB:
            # 0.3-0.8 us earlier, measured), and Latest._deliver inlined (one store + a count).
            t = mono()
            box._slot = (sample.payload.to_bytes(), t)
            box.received += 1
            if box.waker is not None:
                box.waker.set()

        self._keep(self.session.declare_subscriber(key, on_sample))
        return box

    def inbox(self, key: str, size: int = 16) -> Inbox:
        box = Inbox(key, size)
        q, push, mono = box._q, box._q.append, _mono
        # A subscription without wildcards only ever receives samples for that key (a put on a
        # wildcard expression that matches it is, for this subscriber, a put on it), so the key
        # is not rebuilt from each sample (~0.5 us a sample, measured).
        fixed = None if _has_wildcard(key) else key

        def on_sample(sample):  # binding thread: store only (stamped before the payload copy)
            t = mono()
            if len(q) == size:  # (Inbox._deliver, inlined)
                box.dropped += 1
            push((fixed or str(sample.key_expr), sample.payload.to_bytes(), t))

        self._keep(self.session.declare_subscriber(key, on_sample))
        return box

    def queryable(self, key: str, size: int = 16) -> QueryInbox:
        default_key = None if _has_wildcard(key) else key
        box = QueryInbox(key, size, lambda raw, t: _ZQuery(raw, t, default_key))
        deliver, mono = box._deliver, _mono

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

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _collect(handler) -> Replies:
    out = Replies()
    for reply in handler:  # ends when every replier is done or the timeout expires
        ok = reply.ok
        if ok is not None:
            out.append((str(ok.key_expr), ok.payload.to_bytes()))
        else:
            out.errors.append(reply.err.payload.to_bytes())
    return out


# ================================================================== in-memory implementation
class InMemoryNetwork:
    """What several :class:`InMemoryBus` instances share: subscriptions, queryables, tokens."""

    def __init__(self, clock=None):
        self.clock = clock
        self.lock = threading.RLock()
        self.subs: list[tuple[str, Any, Callable]] = []  # (key, owner bus, deliver(key, payload))
        self.queryables: list[tuple[str, Any, QueryInbox]] = []
        self.tokens: list[tuple[str, Any]] = []

    def now_ns(self) -> int:
        return self.clock.now_ns() if self.clock is not None else _mono()

    def bus(self) -> "InMemoryBus":
        return InMemoryBus(network=self)


class _MemQuery(Query):
    __slots__ = ("_replies", "_done")

    def __init__(self, key, payload, arrival_ns, default_key, replies: Replies, done: threading.Event):
        super().__init__(key, payload, arrival_ns, default_key)
        self._replies, self._done = replies, done

    def _send(self, key, payload):
        if not keyexpr_intersects(key, self.key):
            return False  # Zenoh refuses replies outside the query's key expression too
        self._replies.append((key, payload))
        return True

    def _send_err(self, payload):
        self._replies.errors.append(payload)
        return True

    def _finish(self):
        self._done.set()


class _MemPublisher:
    __slots__ = ("_bus", "key")

    def __init__(self, bus, key):
        self._bus, self.key = bus, key

    def put(self, payload: bytes) -> None:
        self._bus._put(self.key, bytes(payload))


class _MemToken:
    __slots__ = ("_net", "_entry")

    def __init__(self, net, entry):
        self._net, self._entry = net, entry

    def close(self) -> None:
        with self._net.lock:
            if self._entry in self._net.tokens:
                self._net.tokens.remove(self._entry)


class InMemoryBus:
    """A :class:`Bus` inside one process: ``put`` delivers synchronously, in the caller's
    thread, to every matching mailbox on the same :class:`InMemoryNetwork`; arrival times come
    from the network's clock (``clock.now_ns()``; monotonic time if no clock).

    ``get`` queues the query in every matching :class:`QueryInbox` and waits (real time, up to
    ``timeout_s``) until all were answered, so it needs the serving node's loop running on
    another thread; with no matching queryable it returns at once.
    """

    def __init__(self, clock=None, *, network: InMemoryNetwork | None = None):
        if network is None:
            network = InMemoryNetwork(clock)
        elif clock is not None and network.clock is None:
            network.clock = clock
        self.network = network
        self._closed = False

    def sibling(self) -> "InMemoryBus":
        """Another bus on the same network (another node of the same test)."""
        return InMemoryBus(network=self.network)

    def _check(self):
        if self._closed:
            raise BusError("bus is closed")

    def _put(self, key: str, payload: bytes) -> None:
        self._check()
        net = self.network
        with net.lock:
            targets = [d for k, _, d in net.subs if keyexpr_intersects(k, key)]
        for deliver in targets:
            deliver(key, payload)

    def _subscribe(self, key: str, deliver: Callable[[str, bytes], None]) -> None:
        self._check()
        with self.network.lock:
            self.network.subs.append((key, self, deliver))

    def publisher(self, key: str) -> _MemPublisher:
        self._check()
        return _MemPublisher(self, key)

    def put(self, key: str, payload: bytes) -> None:
        """One-off put (convenience for tests)."""
        self._put(key, bytes(payload))

    def latest(self, key: str) -> Latest:
        box = Latest(key)
        now = self.network.now_ns
        self._subscribe(key, lambda k, p: box._deliver(p, now()))
        return box

    def inbox(self, key: str, size: int = 16) -> Inbox:
        box = Inbox(key, size)
        now = self.network.now_ns
        self._subscribe(key, lambda k, p: box._deliver(k, p, now()))
        return box

    def queryable(self, key: str, size: int = 16) -> QueryInbox:
        self._check()
        box = QueryInbox(key, size, lambda raw, t: raw)  # raw is already a _MemQuery
        with self.network.lock:
            self.network.queryables.append((key, self, box))
        return box

    def liveliness_token(self, key: str) -> _MemToken:
        self._check()
        entry = (key, self)
        with self.network.lock:
            self.network.tokens.append(entry)
        return _MemToken(self.network, entry)

    def get(self, selector: str, payload: bytes | None = None, timeout_s: float = 2.0) -> Replies:
        self._check()
        key = selector.split("?", 1)[0]
        net = self.network
        replies = Replies()
        with net.lock:
            boxes = [(k, b) for k, _, b in net.queryables if keyexpr_intersects(k, key)]
        pending = []
        for qkey, box in boxes:
            done = threading.Event()
            q = _MemQuery(key, None if payload is None else bytes(payload), net.now_ns(),
                          None if _has_wildcard(qkey) else qkey, replies, done)
            if box._deliver(q, q.arrival_ns):
                pending.append(done)
        deadline = time.monotonic() + float(timeout_s)
        for done in pending:
            done.wait(max(0.0, deadline - time.monotonic()))
        return Replies(list(replies), list(replies.errors))

    def liveliness_get(self, selector: str, timeout_s: float = 2.0) -> list[str]:
        self._check()
        with self.network.lock:
            return sorted({k for k, _ in self.network.tokens if keyexpr_intersects(k, selector)})

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        net = self.network
        with net.lock:
            net.subs = [s for s in net.subs if s[1] is not self]
            net.queryables = [q for q in net.queryables if q[1] is not self]
            net.tokens = [t for t in net.tokens if t[1] is not self]

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
