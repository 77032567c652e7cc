"""Runtime parameters over the bus: ``{ns}/{node}/config/{section}/{key}``.

A query without payload reads, a payload (a TOML literal, as for ``--set``) changes the value.
Replies are JSON; a refusal is one ``reply_err`` line that names the key and the reason and
changes nothing.  The texts do not depend on which node answers, so a client that asks every
node (``ttc-assist set``) can print each distinct answer once.

Who answers what:

* a section that is runtime-settable in this node: the node reads or changes it;
* a section that is runtime-settable only in other nodes: silence (exactly the owners answer);
* a known key that no node may change at run time, or an unknown key: every node refuses with
  the same line (``not settable at run time`` / ``unknown parameter``).

A value is bounded before it is parsed (:data:`daemon.config.MAX_VALUE_CHARS` and
:data:`daemon.config.MAX_VALUE_DEPTH`), so no payload can make the TOML parser recurse or
run long inside the node's loop.  Parameters that guard safety are bounded in their
declaration (``timeouts.*``) or not settable at run time (``runtime=False``).
"""

from __future__ import annotations

import dataclasses
import json
import logging
from functools import cache

from daemon.config import LINKS, MAX_VALUE_CHARS, SECTIONS, ConfigError, LatencyParams, parse_override
from daemon.params import ParamError, build, runtime_settable
from daemon.runtime.shaping import LinkLatency

log = logging.getLogger("ttc_assist")

REFUSALS = (ConfigError, ParamError, UnicodeDecodeError, ValueError)
MAX_KEY_CHARS = 256  # a parameter's key is short; a longer query key is refused before it is split


@cache
def runtime_sections_of_all_nodes() -> frozenset[str]:
    """Sections that some node changes at run time (the union of the nodes' ``runtime_sections``)."""
    from daemon.runtime.host import NODE_NAMES, node_class

    return frozenset(s for name in NODE_NAMES for s in node_class(name).runtime_sections)


def key_refusal(section: str, name: str, setting: bool) -> str | None:
    """Why ``section.name`` cannot be read (or, ``setting``, changed) at run time by any node;
    None if it can.  The same text on every node and in the client."""
    dotted = f"{section}.{name}"
    if section not in SECTIONS:
        return f"{dotted}: unknown parameter (sections: {', '.join([*SECTIONS, 'latency'])})"
    fields = {f.name: f for f in dataclasses.fields(SECTIONS[section])}
    if name not in fields:
        return f"{dotted}: unknown parameter (known in [{section}]: {', '.join(sorted(fields))})"
    if section not in runtime_sections_of_all_nodes():
        return f"{dotted}: not settable at run time (set it in the config file or with --set, then restart)"
    reason = runtime_settable(fields[name])
    if setting and reason is not None:
        return f"{dotted}: not settable at run time: {reason}"
    return None


def query_path(node, key: str) -> list[str]:
    """What follows ``/config/`` in the query's key (it may name this node or a wildcard)."""
    rest = key[len(node.ns) + 1 :].split("/config", 1)
    return rest[1].strip("/").split("/") if len(rest) == 2 else []


def answer_config(node, q) -> None:
    """Answer one config query for ``node`` (see the module docstring)."""
    if len(q.key) > MAX_KEY_CHARS:
        q.reply_err(f"config query key too long ({len(q.key)} characters, at most {MAX_KEY_CHARS})")
        return
    path = query_path(node, q.key)
    prefix = node.key(f"{node.name}/config")
    if path[:1] == ["latency"]:
        answer_latency(node, q, prefix, path[1:])
        return
    if path in ([], [""], ["**"]):
        if not q.payload:
            q.reply(json.dumps(node.runtime_params()).encode(), key=f"{prefix}/**")
        return
    if len(path) != 2:
        q.reply_err(f"{'.'.join(path)}: unknown parameter (expected section.key)")
        return
    section, name = path
    if section in SECTIONS and section not in node.runtime_sections and section in runtime_sections_of_all_nodes():
        return  # another node owns it: stay silent
    refusal = key_refusal(section, name, setting=bool(q.payload))
    if refusal is not None:
        q.reply_err(refusal)
        return
    dotted = f"{section}.{name}"
    if not q.payload:
        value = getattr(getattr(node.config, section), name)
        q.reply(json.dumps({dotted: value}).encode(), key=f"{prefix}/{section}/{name}")
        return
    try:
        value = parse_value(dotted, q.payload)
        node.config = node.config.replace(section, **{name: value})
        node.on_config(section)
    except REFUSALS as err:
        q.reply_err(f"{dotted}: refused: {getattr(err, 'message', err)}")
        return
    new = getattr(getattr(node.config, section), name)
    log.info("runtime parameter %s = %r", dotted, new)
    q.reply(json.dumps({dotted: new, "ok": True}).encode(), key=f"{prefix}/{section}/{name}")


def parse_value(dotted: str, payload: bytes):
    """The TOML literal of a query payload, bounded before it is decoded or parsed."""
    if len(payload) > MAX_VALUE_CHARS:
        raise ConfigError("set", dotted, f"value too long ({len(payload)} bytes, at most {MAX_VALUE_CHARS})")
    return parse_override(f"{dotted}={payload.decode()}")[1]


def answer_latency(node, q, prefix: str, path: list[str]) -> None:
    """``.../config/latency/<link>/<key>``: read or change the injection of a link this node
    sends on (other nodes stay silent, so exactly the sender answers)."""
    link, name = "/".join(path[:-1]), (path[-1] if path else "")
    if link not in node.shapers:
        if (not path or path == ["**"]) and node.shapers and not q.payload:
            q.reply(
                json.dumps({k: dataclasses.asdict(sh.params) for k, sh in node.shapers.items()}).encode(),
                key=f"{prefix}/latency",
            )
        elif link not in LINKS and path not in ([], ["**"]):
            q.reply_err(f"latency.{link}.{name}: unknown link (known: {', '.join(LINKS)})")
        return
    current = dataclasses.asdict(node.shapers[link].params)
    dotted = f"latency.{link}.{name}"
    if name not in current:
        q.reply_err(f"{dotted}: unknown parameter (known: {', '.join(current)})")
        return
    key = f"{prefix}/latency/{link}/{name}"
    if not q.payload:
        q.reply(json.dumps({dotted: current[name]}).encode(), key=key)
        return
    try:
        new = build(LinkLatency, {**current, name: parse_value(dotted, q.payload)}, f'latency."{link}"')
    except REFUSALS as err:
        q.reply_err(f"{dotted}: refused: {getattr(err, 'message', err)}")
        return
    links = {**node.config.latency.links, link: new}
    node.config = dataclasses.replace(node.config, latency=LatencyParams(links=links))
    node.shapers[link].params = new
    log.info("latency injection %s: %s", link, new)
    q.reply(json.dumps({dotted: getattr(new, name), "ok": True}).encode(), key=key)
