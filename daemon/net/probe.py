"""Which host every node runs on, and the measured latency of the links between them.

Every node process (and ``ttc-assist router``) runs a :class:`NetProbe` beside its loop:

* it answers ``{ns}/{node}/net`` with its network view (hostname, pid, Zenoh id and mode, the
  configured listen endpoints, every Zenoh link with its local and remote locators, interfaces
  and authenticated identity, and the round-trip times it measured); a query with the
  parameter ``ping`` (``{ns}/{node}/net?ping``) gets a short answer only;
* once a second it pings every other node (and a router, if there is one) with
  ``{ns}/{peer}/net?ping`` and keeps the last :data:`WINDOW` round trips per peer (a ping not
  answered within :data:`PING_TIMEOUT_S` counts as lost).

Why round trips and not the ``latency_ms`` of the node status: those are arrival time minus the
sender's stamp, and the stamps are the sender's monotonic clock — right on one host, meaningless
across hosts.  A round trip needs no clock sync; half of it is the one-way estimate.  It is the
latency of the Zenoh path as the application sees it (Python on both ends, one hop or through a
router), measured on the same links the control data use.

Threads: the Zenoh callback only stores the query in a queue (it must not block or call Zenoh);
a responder thread answers; a pinger thread measures.  Neither touches the node's loop, so the
probe keeps answering while a loop is stalled, and the loop never waits for the network.
Nothing here imports zenoh: the session comes from :class:`~daemon.runtime.bus.ZenohBus`.
"""

from __future__ import annotations

import collections
import json
import logging
import os
import queue
import socket
import threading
import time
from typing import Iterable

log = logging.getLogger("ttc_assist")

PERIOD_S = 1.0
PING_TIMEOUT_S = 0.5
WINDOW = 16
PEERS = ("device", "robot", "assist", "router")

_mono = time.monotonic_ns


class _Rtt:
    __slots__ = ("samples", "last_ok_ns")

    def __init__(self):
        self.samples: collections.deque = collections.deque(maxlen=WINDOW)  # ms, or None = lost
        self.last_ok_ns: int | None = None

    def add(self, ms: float | None, now_ns: int) -> None:
        self.samples.append(ms)
        if ms is not None:
            self.last_ok_ns = now_ns

    def stats(self, now_ns: int) -> dict:
        ok = sorted(s for s in self.samples if s is not None)
        last = self.samples[-1] if self.samples else None
        return {
            "last_ms": last,
            "p50_ms": ok[len(ok) // 2] if ok else None,
            "min_ms": ok[0] if ok else None,
            "max_ms": ok[-1] if ok else None,
            "ok": len(ok),
            "lost": sum(1 for s in self.samples if s is None),
            "age_s": None if self.last_ok_ns is None else round((now_ns - self.last_ok_ns) * 1e-9, 3),
        }


class NetProbe:
    """The probe of one process; :meth:`close` stops it.  ``ping=False``: answer only."""

    def __init__(
        self,
        bus,
        namespace: str,
        node: str,
        *,
        peers: Iterable[str] = PEERS,
        period_s: float = PERIOD_S,
        timeout_s: float = PING_TIMEOUT_S,
        ping: bool = True,
    ):
        self.bus, self.ns, self.node = bus, namespace, node
        self.key = f"{namespace}/{node}/net"
        self.peers = tuple(p for p in peers if p != node)
        self.period_s, self.timeout_s = float(period_s), float(timeout_s)
        self.host = socket.gethostname()
        self.pid = os.getpid()
        self.started_ns = _mono()
        self._session = bus.session
        self.zid = str(self._session.zid())
        self._rtt: dict[str, _Rtt] = {}
        self._names: dict[str, str] = {}  # zid -> node name, learned from ping replies
        self._lock = threading.Lock()
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._stop = threading.Event()
        q = self._queue
        self._queryable = self._session.declare_queryable(self.key, lambda query: q.put(query))  # store only
        self._threads = [threading.Thread(target=self._respond, name=f"{node}-net-reply", daemon=True)]
        if ping and self.peers:
            self._threads.append(threading.Thread(target=self._ping_loop, name=f"{node}-net-ping", daemon=True))
        for t in self._threads:
            t.start()

    # ---------------------------------------------------------------- answering
    def _respond(self) -> None:
        while True:
            query = self._queue.get()
            if query is None:
                return
            try:
                short = "ping" in str(query.parameters)
                doc = {"node": self.node, "zid": self.zid} if short else self.doc()
                query.reply(self.key, json.dumps(doc).encode())
            except Exception as err:  # a closing session, a vanished querier: never fatal
                log.debug("net probe: reply failed: %s", err)
            finally:
                try:
                    query.drop()
                except Exception:
                    pass

    def links(self) -> list[dict]:
        out = []
        try:
            links = list(self._session.info.links())
        except Exception:
            return out
        with self._lock:
            names = dict(self._names)
        for link in links:
            zid = str(link.zid)
            out.append(
                {
                    "zid": zid,
                    "node": names.get(zid),
                    "src": str(link.src),
                    "dst": str(link.dst),
                    "interfaces": list(link.interfaces or []),
                    "auth": link.auth_identifier,
                }
            )
        return out

    def doc(self) -> dict:
        now = _mono()
        with self._lock:
            rtt = {peer: r.stats(now) for peer, r in self._rtt.items() if r.last_ok_ns is not None or r.samples}
        params = getattr(self.bus, "params", None)
        return {
            "node": self.node,
            "host": self.host,
            "pid": self.pid,
            "zid": self.zid,
            "mode": getattr(params, "mode", None),
            "listen": list(getattr(params, "listen", []) or []),
            "uptime_s": round((now - self.started_ns) * 1e-9, 3),
            "links": self.links(),
            "rtt_ms": rtt,
        }

    # ---------------------------------------------------------------- measuring
    def ping(self, peer: str) -> float | None:
        """One round trip to ``peer`` in ms; None if no answer (absent peers answer at once)."""
        t0 = _mono()
        try:
            replies = self.bus.get(f"{self.ns}/{peer}/net?ping", timeout_s=self.timeout_s)
        except Exception:
            return None
        dt_ms = (_mono() - t0) * 1e-6
        for _key, payload in replies:
            try:
                d = json.loads(payload)
            except ValueError:
                continue
            if d.get("node") == peer:
                with self._lock:
                    self._names[str(d.get("zid"))] = peer
                return dt_ms
        return None

    def _ping_loop(self) -> None:
        while not self._stop.wait(self.period_s):
            for peer in self.peers:
                if self._stop.is_set():
                    return
                t0 = _mono()
                ms = self.ping(peer)
                elapsed = (_mono() - t0) * 1e-9
                with self._lock:
                    r = self._rtt.get(peer)
                    if ms is None and r is None:
                        continue  # never seen: absent (e.g. no router in a peer-to-peer setup)
                    if ms is None and elapsed < self.timeout_s * 0.5 and (r is None or r.last_ok_ns is None):
                        continue
                    if r is None:
                        r = self._rtt[peer] = _Rtt()
                    r.add(None if ms is None else round(ms, 3), _mono())

    def close(self) -> None:
        self._stop.set()
        try:
            self._queryable.undeclare()
        except Exception:
            pass
        self._queue.put(None)
        for t in self._threads:
            t.join(self.timeout_s + 0.5)


class _NoProbe:
    def close(self) -> None:
        pass


def start_probe(bus, config, node: str):
    """The probe of a node process (``daemon.runtime.host.run_node``); never fails the node."""
    try:
        return NetProbe(bus, config.system.namespace, node)
    except Exception as err:
        log.warning("net probe not started: %s", err)
        return _NoProbe()


# ==================================================================== the CLI side
def collect_net(bus, namespace: str, names: Iterable[str] = PEERS, timeout_s: float = 1.0) -> dict:
    """``{name: doc}`` of every process that answers ``{ns}/{name}/net``; each doc gets
    ``cli_rtt_ms``, the round trip from this client (through whatever it is connected to)."""
    out = {}
    for name in names:
        t0 = _mono()
        try:
            replies = bus.get(f"{namespace}/{name}/net", timeout_s=timeout_s)
        except Exception:
            continue
        dt = (_mono() - t0) * 1e-6
        for _key, payload in replies:
            try:
                doc = json.loads(payload)
            except ValueError:
                continue
            if doc.get("node") == name:
                doc["cli_rtt_ms"] = round(dt, 3)
                out[name] = doc
    return out


def host_label(doc: dict | None) -> str:
    """``hostname (addresses)``: the non-loopback local addresses of its links."""
    if not doc:
        return "-"
    addrs = []
    for link in doc.get("links", []):
        a = _address(link.get("src", ""))
        if a and not a.startswith("127.") and a not in ("::1", "[::1]") and a not in addrs:
            addrs.append(a)
    return f"{doc.get('host', '?')}" + (f" ({', '.join(addrs)})" if addrs else "")


def _address(locator: str) -> str:
    rest = locator.split("/", 1)[-1]
    host = rest.rsplit(":", 1)[0] if ":" in rest else rest
    return host.strip("[]")


def _ms(x) -> str:
    return "-" if x is None else f"{x:.2f}"


def link_rows(net: dict) -> list[dict]:
    """One row per measured direction ``a -> b`` with the path it takes."""
    rows = []
    zid_name = {d.get("zid"): n for n, d in net.items()}
    for a, doc in net.items():
        by_zid = {link["zid"]: link for link in doc.get("links", [])}
        for b, st in sorted(doc.get("rtt_ms", {}).items()):
            link = next((lk for z, lk in by_zid.items() if zid_name.get(z) == b or lk.get("node") == b), None)
            if link is not None:
                path = f"{link['src']} -> {link['dst']}" + (
                    f" [{','.join(link['interfaces'])}]" if link["interfaces"] else ""
                )
            else:
                hops = [zid_name.get(z) or lk.get("node") or z[:8] for z, lk in by_zid.items()]
                path = "via " + (", ".join(h for h in hops if h) or "?")
            rows.append({"from": a, "to": b, **st, "path": path})
    return rows


def format_net(net: dict) -> list[str]:
    if not net:
        return []
    lines = ["network (round trips over Zenoh, last 16 pings; one-way ~ half):"]
    for name, doc in net.items():
        auth = sorted({lk["auth"] for lk in doc.get("links", []) if lk.get("auth")})
        lines.append(
            f"  {name:<7} on {host_label(doc)}, zenoh {doc.get('mode')} {doc.get('zid', '')[:8]}, "
            f"{len(doc.get('links', []))} link(s){', peers authenticated as ' + ', '.join(auth) if auth else ''}; "
            f"client rtt {_ms(doc.get('cli_rtt_ms'))} ms"
        )
    for r in link_rows(net):
        lines.append(
            f"  {r['from']:>7} -> {r['to']:<7} rtt p50 {_ms(r['p50_ms'])} ms (last {_ms(r['last_ms'])}, "
            f"min {_ms(r['min_ms'])}, max {_ms(r['max_ms'])}, lost {r['lost']}/{r['ok'] + r['lost']})  {r['path']}"
        )
    return lines
