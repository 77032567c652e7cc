"""``ttc-assist router``: a Zenoh session in router mode, run like a node.

The router forwards between clients (and peers) that cannot or should not reach each other
directly, and it is the one place where access control and TLS are enforced for everything that
passes (topologies c and d in ``deploy/README.md``).  Its endpoints come from ``[zenoh]``:
``listen`` (default :data:`DEFAULT_LISTEN`; ``--listen`` overrides), ``connect`` (other routers,
usually none), and ``config_file`` — the Zenoh JSON5 file with the TLS keys, the user/password
dictionary and the ``access_control`` section; Zenoh reads it once, at start: changing the ACL
means restarting the router.

Like a node: sd_notify READY=1 once the session is open (STATUS= every second, STOPPING=1 on
SIGTERM/SIGINT, exit 0), and it answers ``{ns}/router/net`` (its links, the identities its
clients authenticated as, round trips to the nodes) for ``ttc-assist status``.
"""

from __future__ import annotations

import dataclasses
import logging
import signal
import threading

from daemon.runtime.bus import BusError, ZenohBus
from daemon.runtime.sdnotify import Notifier

DEFAULT_LISTEN = ("tcp/0.0.0.0:7447",)
STATUS_PERIOD_S = 1.0

log = logging.getLogger("ttc_assist")


def router_settings(config, listen=None) -> dict:
    """Zenoh settings of the router: mode router, listen from ``listen`` or the config (else
    :data:`DEFAULT_LISTEN`), connect and the rest from the config."""
    s = dataclasses.asdict(config.zenoh)
    s["mode"] = "router"
    if listen:
        s["listen"] = list(listen)
    elif not config.zenoh.listen:
        s["listen"] = list(DEFAULT_LISTEN)
    return s


def run_router(config, listen=None, stop: threading.Event | None = None) -> int:
    from daemon.net.probe import NetProbe

    logging.basicConfig(level=config.system.log_level.upper(), format="ttc-assist[router] %(levelname)s %(message)s")
    settings = router_settings(config, listen)
    try:
        bus = ZenohBus(settings)
    except BusError as err:
        log.error("%s", err)
        return 1
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        signal.signal(signal.SIGINT, lambda *_: stop.set())
    probe = NetProbe(bus, config.system.namespace, "router")
    notifier = Notifier()

    def summary() -> str:
        links = probe.links()
        auth = sorted({lk["auth"] for lk in links if lk["auth"]})
        return f"router {probe.zid[:8]} on {', '.join(settings['listen'])}: {len(links)} link(s)" + (
            f", authenticated: {', '.join(auth)}" if auth else ""
        )

    notifier.ready(summary())
    log.info(
        "router serving on %s (zid %s, namespace %s, zenoh config %s)",
        ", ".join(settings["listen"]),
        probe.zid,
        config.system.namespace,
        settings.get("config_file") or "-",
    )
    while not stop.wait(STATUS_PERIOD_S):
        notifier.status(summary())
    notifier.stopping()
    probe.close()
    bus.close()
    notifier.close()
    return 0
