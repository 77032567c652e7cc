"""``ttc-assist view`` (and ``ttc-assist up --foxglove``): the running system, live in Foxglove.

A Zenoh client (like ``status``) subscribes to every key under the namespace and serves it on a
Foxglove WebSocket server (``foxglove-sdk``; loopback, port 8765 by default) with exactly the
channels of a recording (:mod:`daemon.viz.convert`).  The nodes' runtime parameters are
Foxglove parameters named as ``ttc-assist set`` names them (``assist.method``,
``proposed.T_th``, ``proposed.K_omega``, ``conventional.K_p``, ``operator.hold_v``,
``latency.robot/scan.delay_ms``, ...): setting one in Foxglove's Parameters panel sends the same
query as ``ttc-assist set`` to the node that owns it, which validates it; a refusal comes back
as an error status in Foxglove and the old value stays.  Changes made elsewhere (``ttc-assist
set``) reach Foxglove within a second (parameter subscriptions).  A client that subscribes to
the static channels (world, footprint, trail, parameters) gets them re-sent.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time

from daemon.viz import DEFAULT_HOST, DEFAULT_PORT
from daemon.viz.convert import Converter, channels
from daemon.viz.params import ParamError, ParamWatcher, flatten, set_param, toml_literal

INBOX_SIZE = 8192
POLL_S = 0.01
IDLE_WARN_S = 3.0
STATIC_TOPICS = ("/world", "/robot/footprint", "/robot/trail", "/system/params")


class BridgeError(RuntimeError):
    """The live bridge could not start (port in use, bad host...)."""


def _parameter(name: str, value):
    from foxglove import Parameter, ParameterType

    if isinstance(value, float):
        return Parameter(name, value=value, type=ParameterType.Float64)
    if value is None:
        return Parameter(name)
    return Parameter(name, value=value)


def _listener_class():
    from foxglove.websocket import ServerListener

    class Listener(ServerListener):
        def __init__(self, bridge: "LiveBridge"):
            self.bridge = bridge

        def on_subscribe(self, client, channel) -> None:
            if channel.topic in STATIC_TOPICS:
                self.bridge.resend.set()

        def on_get_parameters(self, client, param_names, request_id=None):
            flat = self.bridge.flat_params()
            names = list(param_names) or sorted(flat)
            return [_parameter(n, flat.get(n)) for n in names if n in flat]

        def on_set_parameters(self, client, parameters, request_id=None):
            return self.bridge.set_parameters(parameters)

    return Listener


class LiveBridge:
    """Zenoh -> Foxglove WebSocket.  ``run(stop)`` serves until ``stop()`` is true."""

    def __init__(self, config, *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, out=sys.stderr):
        import foxglove
        from foxglove.websocket import Capability

        from daemon.remote import open_client

        self.config = config
        self.ns = config.system.namespace
        self.out = out
        self.resend = threading.Event()
        self._lock = threading.Lock()
        self.bus = open_client(config)
        self.offset = time.time_ns() - time.monotonic_ns()
        self.converter = Converter(config, stamp_offset_ns=self.offset)
        self.watcher = ParamWatcher(self.bus, config, period_s=1.0)
        self.ctx = foxglove.Context()
        self._foxglove = foxglove
        # every channel exists before the server does, so a client that connects at once finds
        # them all in its first advertisement (made after the start, a client connecting in
        # between got a first advertisement without the later ones: a CI run saw no /robot/movers)
        self.channels = {topic: self._make_channel(spec) for topic, spec in channels().items()}
        try:
            self.server = foxglove.start_server(
                name=f"ttc-assist {self.ns}",
                host=host,
                port=port,
                capabilities=[Capability.Parameters],
                server_listener=_listener_class()(self),
                context=self.ctx,
            )
        except Exception as e:  # the SDK raises its own error type for bind failures
            self.bus.close()
            raise BridgeError(f"cannot serve Foxglove WebSocket on {host}:{port}: {e}") from None
        self.host, self.port = host, self.server.port
        self.inbox = self.bus.inbox(f"{self.ns}/**", size=INBOX_SIZE)
        self.sent = 0

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _make_channel(self, spec):
        fg = self._foxglove
        if spec.schema_name:
            schema = fg.Schema(name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data)
            return fg.Channel(spec.topic, schema=schema, message_encoding=spec.message_encoding, context=self.ctx)
        return fg.Channel(spec.topic, message_encoding=spec.message_encoding, context=self.ctx)

    def _log(self, outs) -> None:
        for o in outs:
            ch = self.channels.get(o.topic)
            if ch is None:
                spec = next(s for s in self.converter.extra.values() if s.topic == o.topic)
                ch = self.channels[o.topic] = self._make_channel(spec)
            ch.log(o.data, log_time=o.log_time)
            self.sent += 1

    # ---- parameters (called on the SDK's threads) ------------------------------------------
    def flat_params(self) -> dict:
        doc = self.watcher.latest or self.watcher.refresh() or {}
        return flatten(doc)

    def set_parameters(self, parameters) -> list:
        from foxglove import StatusLevel

        done = []
        for p in parameters:
            name, value = p.name, p.get_value()
            try:
                set_param(self.bus, self.config, name, toml_literal(value))
            except (ParamError, ValueError) as e:
                reason = str(e) if str(e).startswith(name) else f"{name}: {e}"
                self.server.publish_status(reason, StatusLevel.Error)
                print(f"ttc-assist view: {name} = {value!r} refused: {reason}", file=self.out, flush=True)
            else:
                print(f"ttc-assist view: {name} = {value!r} (from Foxglove)", file=self.out, flush=True)
            done.append(name)
        flat = flatten(self.watcher.refresh() or {})
        return [_parameter(n, flat.get(n)) for n in done if n in flat]

    # ---- serving --------------------------------------------------------------------------
    def run(self, stop=lambda: False) -> None:
        cut = len(self.ns) + 1
        self._log(self.converter.initial(time.time_ns()))
        self.watcher.start()
        seen_version, published = 0, {}
        last_data = time.monotonic()
        receiving = None
        while not stop():
            got = False
            while (item := self.inbox.try_recv()) is not None:
                key, payload, arrival = item
                self._log(self.converter.convert(key[cut:], payload, arrival + self.offset))
                got = True
            now = time.monotonic()
            if got:
                last_data = now
                if receiving is not True:
                    receiving = True
                    print(f"ttc-assist view: receiving from {self.ns}", file=self.out, flush=True)
            elif now - last_data > IDLE_WARN_S and receiving is not False:
                receiving = False
                print(
                    f"ttc-assist view: no data from {self.ns} for {IDLE_WARN_S:g} s (is the system up?)",
                    file=self.out,
                    flush=True,
                )
            if self.watcher.version != seen_version and self.watcher.latest:
                seen_version = self.watcher.version
                doc = self.watcher.latest
                self._log(self.converter.params(doc, time.time_ns()))
                flat = flatten(doc)
                changed = [n for n, v in flat.items() if published.get(n, object()) != v]
                published = flat
                if changed:
                    self.server.publish_parameter_values([_parameter(n, flat[n]) for n in changed])
            if self.resend.is_set():
                self.resend.clear()
                self._log(self.converter.replay_static(time.time_ns()))
            time.sleep(POLL_S)

    def close(self) -> None:
        self.watcher.stop()
        try:
            self.server.stop()
        except Exception:
            pass
        self.bus.close()


def serve(
    config, *, host: str, port: int, out=sys.stderr, parent_pid: int | None = None, layout: str | None = None
) -> int:
    """``ttc-assist view``: serve until SIGINT/SIGTERM (or the parent process dies)."""
    flag = {"stop": False}
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: flag.update(stop=True))
    bridge = LiveBridge(config, host=host, port=port, out=out)
    print(
        f"ttc-assist view: Foxglove WebSocket server on {bridge.url} for {config.system.namespace} "
        f"(Foxglove: Open connection -> Foxglove WebSocket -> {bridge.url}"
        + (f"; layout: {layout}" if layout else "")
        + "); Ctrl-C stops",
        file=out,
        flush=True,
    )

    def stop() -> bool:
        return flag["stop"] or (parent_pid is not None and os.getppid() != parent_pid)

    try:
        bridge.run(stop)
    finally:
        bridge.close()
    print(f"ttc-assist view: stopped ({bridge.sent} messages served)", file=out, flush=True)
    return 0
