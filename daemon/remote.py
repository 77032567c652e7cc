"""``ttc-assist status | get | set``: query a running system over Zenoh."""

from __future__ import annotations

import json
import time

from daemon.runtime.bus import ZenohBus
from daemon.runtime.host import NODE_NAMES, zenoh_settings

QUERY_TIMEOUT_S = 2.0


def open_client(config) -> ZenohBus:
    return ZenohBus(zenoh_settings(config, None))


def collect_status(bus, config, timeout_s: float = QUERY_TIMEOUT_S, net: bool = False) -> dict:
    """Liveliness and status document of every node; ``net``: also each node's network view
    (``{ns}/{node}/net``: host, links, round trips to the other nodes; see daemon.net.probe)."""
    ns = config.system.namespace
    alive = {k.rsplit("/", 1)[-1] for k in bus.liveliness_get(f"{ns}/alive/*", timeout_s=timeout_s)}
    docs = {}
    for key, payload in bus.get(f"{ns}/*/status", timeout_s=timeout_s):
        try:
            doc = json.loads(payload)
        except ValueError:
            continue
        docs[doc.get("node", key.split("/")[-2])] = doc
    nodes = {}
    for name in listed(alive, docs):
        doc = docs.get(name)
        nodes[name] = {
            "alive": name in alive,
            "fresh": bool(doc) and is_fresh(name, doc, config),
            "status": doc,
            "host": (doc or {}).get("host"),
        }
    needed = required(alive, docs)
    out = {
        "namespace": ns,
        "nodes": nodes,
        "healthy": all(n["alive"] and n["fresh"] for k, n in nodes.items() if k in needed),
    }
    if net:
        from daemon.net.probe import collect_net, host_label

        out["net"] = collect_net(bus, ns, timeout_s=min(timeout_s, 1.0))
        for name, n in nodes.items():
            if name in out["net"]:
                n["host"] = host_label(out["net"][name])
    return out


OPTIONAL_NODES = ("ros2",)  # listed when it runs (alive or answering); not missed when it does not


def listed(alive, docs) -> list[str]:
    """The nodes a status shows: the three always, the ros2 bridge when it is seen."""
    return [*NODE_NAMES, *(n for n in OPTIONAL_NODES if n in alive or n in docs)]


def required(alive, docs) -> set[str]:
    """The nodes the health needs: the three, except the robot when a ros2 bridge with
    ``source = "ros2"`` stands in for it (a ROS 2 robot is the plant), plus a ros2 bridge seen."""
    ros2 = docs.get("ros2") or {}
    replaced = (ros2.get("ros2") or {}).get("source") == "ros2"
    return {n for n in NODE_NAMES if not (n == "robot" and replaced)} | (set(OPTIONAL_NODES) & (set(alive) | set(docs)))


FRESH_LINKS = {
    "device": ("assist/force", "robot/odom"),
    "robot": ("device/cmd_vel",),
    "assist": ("robot/scan",),
    "ros2": ("device/cmd_vel",),  # the command it sends the ROS 2 robot
}


def is_fresh(name: str, doc: dict, config) -> bool:
    """A node is fresh when the inputs it needs arrived within their timeouts."""
    t = config.timeouts
    limits = {"assist/force": t.force, "robot/odom": t.force, "device/cmd_vel": t.cmd_vel, "robot/scan": t.scan}
    links = doc.get("links", {})
    for link in FRESH_LINKS[name]:
        age = links.get(link, {}).get("age_s")
        if not isinstance(age, (int, float)) or age > limits[link]:
            return False
    return doc.get("state") == "active"


def _fmt(x, spec=".2f") -> str:
    """A number formatted, "-" for a missing one (never "None")."""
    if x is None:
        return "-"
    return format(x, spec) if isinstance(x, (int, float)) else str(x)


def format_status(s: dict) -> str:
    lines = [f"namespace {s['namespace']}: {'healthy' if s['healthy'] else 'NOT healthy'}"]
    width = max([4, *(len(str(n.get("host") or "-")) for n in s["nodes"].values())])
    lines.append(
        f"{'node':<8} {'host':<{width}} {'alive':<6} {'fresh':<6} {'pid':>7} {'uptime':>8} {'loop Hz':>8} {'p99 us':>8} {'missed':>7}  details"
    )
    for name, n in s["nodes"].items():
        d = n["status"] or {}
        loop = d.get("loop", {})
        lines.append(
            f"{name:<8} {str(n.get('host') or '-'):<{width}} {'yes' if n['alive'] else 'NO':<6} {'yes' if n['fresh'] else 'NO':<6} "
            f"{d.get('pid', '-'):>7} {_fmt(d.get('uptime_s', '-'), '.1f'):>8} "
            f"{_fmt(loop.get('rate_hz', '-'), '.1f'):>8} {_fmt(loop.get('latency_p99_us', '-'), '.0f'):>8} "
            f"{loop.get('missed', '-'):>7}  {details(name, d)}"
        )
        if loop.get("sched", "other") != "other":
            lines.append(f"{'':<8} loop thread scheduled {loop['sched']}")
        for link, ls in d.get("links", {}).items():
            if not ls.get("received"):
                lines.append(f"{'':<8} <- {link:<16} nothing received yet, rejected {ls.get('rejected')}")
                continue
            lines.append(
                f"{'':<8} <- {link:<16} age {_fmt(ls.get('age_s'), '.3f')} s, {latency_text(ls)}, "
                f"loss {_fmt(ls.get('loss'), '.1%') if ls.get('loss') is not None else '-'}, "
                f"received {ls.get('received')}, rejected {ls.get('rejected')}"
            )
        for link, inj in d.get("injected", {}).items():
            if any(inj.get(k) for k in ("delay_ms", "jitter_ms", "loss", "outage_s")):
                lines.append(
                    f"{'':<8} -> {link:<16} INJECTED delay {inj['delay_ms']:g} ms + U(0, {inj['jitter_ms']:g}) ms, "
                    f"loss {inj['loss']:.0%}, outage {inj['outage_s']:g} s every {inj['outage_every_s']:g} s; "
                    f"dropped {inj['dropped']} of {inj['sent']}"
                )
    if s.get("net"):
        from daemon.net.probe import format_net

        lines += format_net(s["net"])
    return "\n".join(lines)


def latency_text(ls: dict) -> str:
    """A link's latency p50/p99, or why there is none (stamps of another host's clock)."""
    if ls.get("latency_ms_p50") is None:
        foreign = ls.get("foreign_clock")
        return f"latency - (stamped on another clock: {foreign} messages)" if foreign else "latency -"
    return f"latency p50/p99 {_fmt(ls['latency_ms_p50'])}/{_fmt(ls.get('latency_ms_p99'))} ms"


def details(name: str, d: dict) -> str:
    if not d:
        return "no status: not running, or not answering its status query"
    if name == "device":
        return (
            f"handle {_fmt(d.get('handle_m', ['-'])[0], '+.4f')}/{_fmt(d.get('handle_m', [0, '-'])[1], '+.4f')} m, "
            f"force {_fmt(d.get('force_cmd_N', ['-'])[0], '+.2f')}/{_fmt(d.get('force_cmd_N', [0, '-'])[1], '+.2f')} N, "
            f"v_cmd {_fmt(d.get('v_cmd'), '+.2f')} w_cmd {_fmt(d.get('omega_cmd'), '+.2f')}, assist {_fmt(d.get('assist'))}"
        )
    if name == "robot":
        p = d.get("pose", ["-"] * 3)
        return (
            f"pose ({_fmt(p[0])}, {_fmt(p[1])}, {_fmt(p[2], '+.2f')}), v {_fmt(d.get('v'), '+.2f')} "
            f"w {_fmt(d.get('omega'), '+.2f')}, collisions {_fmt(d.get('collisions'), 'd')}, clearance {_fmt(d.get('clearance_m'))} m"
        )
    if name == "ros2":
        r = d.get("ros2") or {}
        relayed = r.get("relayed") or {}
        counts = [x.get("count") for x in (r.get("rejected") or {}).values() if isinstance(x, dict)]
        refused = sum(c for c in counts if isinstance(c, int))
        return (
            f"{_fmt(r.get('mode'))}, source {_fmt(r.get('source'))}, relayed scan {_fmt(relayed.get('scan'), 'd')} "
            f"odom {_fmt(relayed.get('odom'), 'd')} cmd_vel {_fmt(relayed.get('cmd_vel'), 'd')}, ROS payloads refused {refused}"
        )
    return (
        f"{_fmt(d.get('method'))} {_fmt(d.get('assist_state'))}, case {_fmt(d.get('case'), 'd')}, TTC {_fmt(d.get('ttc_s', '-'))} s, "
        f"f_v {_fmt(d.get('f_v', '-'), '+.2f')} f_w {_fmt(d.get('f_omega', '-'), '+.2f')} N"
    )


def status(config, as_json: bool, watch: float | None, out) -> int:
    bus = open_client(config)
    try:
        while True:
            s = collect_status(bus, config, net=True)
            text = json.dumps(s, indent=2) if as_json else format_status(s)
            if watch:
                out.write("\x1b[2J\x1b[H" if out.isatty() else "")
            print(text, file=out, flush=True)
            if not watch:
                return 0 if s["healthy"] else 1
            time.sleep(watch)
    finally:
        bus.close()


def split_key(dotted: str) -> tuple[str, str]:
    """``section.key`` -> (section, key); ``latency.<link>.<key>`` -> ("latency", "<link>/<key>")."""
    from daemon.config import LINKS

    section, _, name = dotted.partition(".")
    if section == "latency":
        link, _, key = name.rpartition(".")
        link = link.strip('"')
        if link not in LINKS or not key:
            raise ValueError(f"{dotted}: expected latency.<link>.<key> with a link of {', '.join(LINKS)}")
        return section, f"{link}/{key}"
    if not section or not name or "." in name:
        raise ValueError(f"{dotted}: expected section.key, e.g. assist.method")
    return section, name


def check_key(dotted: str, setting: bool) -> tuple[str, str]:
    """(section, key) of a parameter some running node reads and changes; ValueError naming the
    key and the reason for an unknown one or one that no node may change at run time."""
    import dataclasses

    from daemon.nodes.config_query import key_refusal
    from daemon.runtime.shaping import LinkLatency

    section, name = split_key(dotted)
    if section == "latency":
        known = [f.name for f in dataclasses.fields(LinkLatency)]
        if name.rsplit("/", 1)[1] not in known:
            raise ValueError(f"{dotted}: unknown parameter (known: {', '.join(known)})")
        return section, name
    refusal = key_refusal(section, name, setting)
    if refusal is not None:
        raise ValueError(refusal)
    return section, name


def get_or_set(config, dotted: str, value: str | None) -> tuple[int, list[str]]:
    """Ask every node that owns ``section`` to read (value None) or change the parameter.

    Exit code 0 when every answer is a value, 2 when a node refused (each distinct refusal
    printed once: the nodes word them alike), 1 when no node answered."""
    section, name = check_key(dotted, setting=value is not None)
    bus = open_client(config)
    try:
        replies = bus.get(
            f"{config.system.namespace}/*/config/{section}/{name}",
            payload=None if value is None else value.encode(),
            timeout_s=QUERY_TIMEOUT_S,
        )
    finally:
        bus.close()
    ns = config.system.namespace
    lines = [f"{key[len(ns) + 1 :].split('/')[0]}: {payload.decode(errors='replace')}" for key, payload in replies]
    errors = list(dict.fromkeys(e.decode(errors="replace") for e in getattr(replies, "errors", [])))
    if not replies and not errors:
        return 1, [f"{dotted}: no running node answered (is the system up?)"]
    return (0 if not errors else 2), lines + errors
