"""Run one node as an OS process in real time: ``ttc-assist run device|robot|assist``.

One Zenoh session, one loop thread (:class:`LoopRunner` on absolute deadlines driving the
node's :class:`NodeRunner`; between deadlines it also runs the tasks that wake on an arrival,
e.g. the assist on a scan), the main thread for signals and sd_notify STATUS.  Order:

1. session and node built, ``gc.freeze()`` (no full collection in the loop later);
2. the loop starts; after its first tick the liveliness token ``{ns}/alive/{node}`` is
   declared and READY=1 is sent: the node is serving;
3. WATCHDOG=1 is sent from the node's own loop (its service task), only while the loop's
   heartbeat is fresh, so a hung loop stops petting;
4. SIGTERM/SIGINT: STOPPING=1, the loop stops, the node's safe stop runs (device: zero force
   and a zero velocity command; robot: stop), the session closes, exit 0.

SIGUSR2 is a fault injection for tests and drills: it makes the loop hang (the process stays
up, the watchdog stops).  A loop that dies with an exception exits 1 (systemd restarts it).
"""

from __future__ import annotations

import dataclasses
import gc
import importlib
import logging
import signal
import threading
import time

from daemon.runtime.scheduler import NodeRunner
from daemon.net.local import local_mesh
from daemon.runtime.bus import ZenohBus
from daemon.runtime.clock import RealClock
from daemon.runtime.loop import LoopRunner
from daemon.runtime import simstate
from daemon.runtime.sdnotify import Notifier, WatchdogPetter

NODE_NAMES = ("device", "robot", "assist")
STATUS_PERIOD_S = 1.0  # sd_notify STATUS= refresh
JOIN_TIMEOUT_S = 0.5  # how long the stop waits for the loop thread
READY_TIMEOUT_S = 10.0
FLUSH_S = 0.01  # after each safe-stop message, before the next / closing the session
SAFE_STOP_REPEATS = 3

log = logging.getLogger("ttc_assist")


def node_class(name: str):
    """The node class of ``name``; only its module is imported (the ros2 bridge's message types
    cost a process 0.2-0.3 CPU-s at import, which the other nodes never use)."""
    module, cls = {
        "device": ("device", "DeviceNode"),
        "robot": ("robot", "RobotNode"),
        "assist": ("assist", "AssistNode"),
        "ros2": ("ros2", "Ros2Node"),
    }[name]
    return getattr(importlib.import_module(f"daemon.nodes.{module}"), cls)


def zenoh_settings(config, node: str | None) -> dict:
    """Session settings for ``node`` (None: a CLI client, which never listens): explicit
    endpoints from the config, or else the single-host full mesh numbered by ``zenoh.port_base``
    (Unix sockets or loopback TCP, ``zenoh.local``: :mod:`daemon.net.local`)."""
    settings = dataclasses.asdict(config.zenoh)
    z = config.zenoh
    if not (z.listen or z.connect):
        # a ros2 bridge standing in for the robot (ros2.source = "ros2") takes the robot's place in
        # the mesh: the CLI and the other nodes reach it (peers do not relay for one another)
        place = "robot" if node == "ros2" and config.ros2.source == "ros2" else node
        mesh = local_mesh(place, z.port_base, z.local)  # Unix sockets by default: this user only
        settings.update(listen=mesh["listen"], connect=mesh["connect"])
    elif node is None:
        settings["listen"] = []
    if node == "ros2":  # the ROS 2 side: e.g. rmw_zenohd or zenoh-bridge-ros2dds
        settings["connect"] = [*settings["connect"], *config.ros2.connect]
    return settings


def setup_logging(config, name: str) -> None:
    logging.basicConfig(level=config.system.log_level.upper(), format=f"ttc-assist[{name}] %(levelname)s %(message)s")


class Hang:
    """Fault injection: once set (SIGUSR2), the loop blocks inside its step."""

    def __init__(self):
        self.on = False

    def wrap(self, tick):
        def step(t_ns: int, dt: float) -> None:
            while self.on:
                time.sleep(0.05)
            tick(t_ns, dt)

        return step


def run_node(name: str, config) -> int:
    setup_logging(config, name)
    clock = RealClock(spin_ns=config.system.loop_spin_us * 1000)
    bus = ZenohBus(zenoh_settings(config, name))
    node = node_class(name)(config, bus, clock)
    keeper = simstate.attach(node, config.system.namespace)  # resume a crashed predecessor's simulated world
    from daemon.net.probe import start_probe  # {ns}/{name}/net: host and link round trips (status)

    probe = start_probe(bus, config, name)
    runner = NodeRunner(node)
    hang = Hang()
    rt = config.system.device_rt_priority if name == "device" else 0
    wake = threading.Event() if runner.wakers else None  # set by the wake mailboxes' callbacks
    for box in runner.wake_boxes():
        box.waker = wake
    loop = LoopRunner(
        clock,
        runner.base_period_s,
        hang.wrap(runner.tick),
        name=f"{name}-loop",
        window_s=config.system.loop_window_s,
        rt_priority=rt,
        wake=wake,
        on_wake=hang.wrap(runner.wake) if wake else None,
    )
    node.loop_stats = loop.stats
    notifier = Notifier()
    petter = WatchdogPetter(notifier)
    node.service_hooks.append(lambda t_ns: petter.maybe_pet(t_ns, loop.heartbeat_ns))

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGUSR2, lambda *_: setattr(hang, "on", True))
    gc.collect()
    gc.freeze()  # set-up objects never scanned again: no ~90 ms full collection in the loop

    thread = loop.start_thread(stop)
    deadline = time.monotonic() + READY_TIMEOUT_S
    while loop.ticks_total == 0 and thread.is_alive() and not stop.is_set() and time.monotonic() < deadline:
        time.sleep(0.001)
    token = None
    if thread.is_alive() and loop.ticks_total > 0:
        token = bus.liveliness_token(f"{node.ns}/alive/{name}")
        notifier.ready(node.summary())
        log.info("%s serving (loop %.0f Hz, pid %d)", name, 1.0 / runner.base_period_s, __import__("os").getpid())
        if rt and not loop.sched.startswith("fifo"):
            log.warning("%s: SCHED_FIFO %d refused (needs CAP_SYS_NICE or RLIMIT_RTPRIO): normal scheduling", name, rt)
    while token is not None and not stop.wait(STATUS_PERIOD_S) and thread.is_alive():
        notifier.status(node.summary())
    failed = not thread.is_alive() and not stop.is_set()
    notifier.stopping()
    stop.set()
    thread.join(JOIN_TIMEOUT_S)
    for _ in range(SAFE_STOP_REPEATS):  # a single lost packet must not leave the robot coasting
        node.deactivate(clock.now_ns())
        time.sleep(FLUSH_S)
    if token is not None:
        token.close()
    probe.close()
    bus.close()
    simstate.detach(keeper, clean=not failed)  # a clean stop ends the simulated run
    notifier.close()
    if failed:
        log.error("%s loop ended unexpectedly", name)
        return 1
    return 0
