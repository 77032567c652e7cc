"""Runtime parameters over a persistent client bus.

The same queries as ``ttc-assist get|set`` (:func:`daemon.remote.get_or_set`): a ``get`` on
``{ns}/*/config/{section}/{key}`` (latency: ``{ns}/*/config/latency/{link}/{key}``), a payload
(TOML literal) sets, and the node that owns the parameter validates it and answers, or refuses
with a reason and changes nothing.  ``get_or_set`` opens a Zenoh session per call (about half a
second here); the viewer and the terminal driver keep one session open, so they issue the same
query on their own bus.
"""

from __future__ import annotations

import json
import math
import threading
import time

from daemon.remote import QUERY_TIMEOUT_S, split_key


class ParamError(ValueError):
    """A parameter change was refused (the node's reason) or nobody answered."""


def _tables(bus, selector: str, timeout_s: float):
    """``(name, table)`` of every reply to ``selector`` that is a JSON object of objects."""
    for _key, payload in bus.get(selector, timeout_s=timeout_s):
        try:
            doc = json.loads(payload)
        except ValueError:
            continue
        if isinstance(doc, dict):
            yield from ((k, v) for k, v in doc.items() if isinstance(v, dict))


def fetch(bus, config, timeout_s: float = QUERY_TIMEOUT_S) -> dict:
    """Every runtime parameter of the running nodes, nested: ``{section: {key: value}}`` and
    ``{"latency": {link: {key: value}}}``.  Empty when no node answers."""
    ns = config.system.namespace
    out: dict = {}
    for section, values in _tables(bus, f"{ns}/*/config/**", timeout_s):
        out.setdefault(section, {}).update(values)
    latency: dict = {}
    for link, values in _tables(bus, f"{ns}/*/config/latency/**", timeout_s):
        latency[link] = values
    if latency:
        out["latency"] = dict(sorted(latency.items()))
    return out


def flatten(nested: dict) -> dict:
    """``{"assist.method": ..., "latency.robot/scan.delay_ms": ...}`` (the names ``set`` takes)."""
    flat = {}
    for section, values in nested.items():
        if section == "latency":
            for link, keys in values.items():
                for k, v in keys.items():
                    flat[f"latency.{link}.{k}"] = v
        else:
            for k, v in values.items():
                flat[f"{section}.{k}"] = v
    return flat


def toml_literal(value) -> str:
    """A Python/JSON value as the TOML literal ``set`` takes."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string
    raise ParamError(f"unsupported value {value!r} (expected a number, a bool or a string)")


def set_param(bus, config, dotted: str, literal: str, timeout_s: float = QUERY_TIMEOUT_S):
    """Change one runtime parameter (``literal``: TOML, as ``ttc-assist set`` takes it, see
    :func:`toml_literal`) through its node's validated config queryable; returns the new value
    as the node reports it.  Raises :class:`ParamError` with the node's reason when refused or
    when nobody answers; ``ValueError`` for a malformed name."""
    section, name = split_key(dotted)
    replies = bus.get(
        f"{config.system.namespace}/*/config/{section}/{name}", payload=literal.encode(), timeout_s=timeout_s
    )
    errors = [e.decode(errors="replace") for e in getattr(replies, "errors", [])]
    if errors:
        raise ParamError("; ".join(errors))
    for _key, payload in replies:
        try:
            doc = json.loads(payload)
        except ValueError:
            continue
        if isinstance(doc, dict) and dotted in doc:
            return doc[dotted]
    if not replies:
        raise ParamError(f"{dotted}: no running node answered (is the system up? is it a runtime parameter?)")
    raise ParamError(f"{dotted}: unexpected reply {replies[0][1][:200]!r}")


class ParamWatcher:
    """Polls the running nodes' parameters every ``period_s`` on a thread; ``latest`` holds the
    newest nested document (or None), ``version`` counts changes."""

    def __init__(self, bus, config, period_s: float = 1.0):
        self.bus, self.config, self.period_s = bus, config, period_s
        self.latest: dict | None = None
        self.version = 0
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="ttc-params", daemon=True)

    def start(self) -> "ParamWatcher":
        self._thread.start()
        return self

    def refresh(self) -> dict | None:
        """Fetch now (any thread); returns the document, updates ``latest``/``version``."""
        try:
            doc = fetch(self.bus, self.config)
        except Exception:  # a closed bus at shutdown, a transient Zenoh error: keep the last
            return self.latest
        if doc:
            with self._lock:
                if doc != self.latest:
                    self.latest = doc
                    self.version += 1
        return self.latest

    def _run(self) -> None:
        while not self._stop.is_set():
            t0 = time.monotonic()
            self.refresh()
            self._stop.wait(max(0.05, self.period_s - (time.monotonic() - t0)))

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=3.0)
