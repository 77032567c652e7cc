"""Runtime primitives shared by the three nodes: clocks, the fixed-rate loop, sd_notify, the bus
and the systemd units.  Importing this package does not import zenoh (only constructing a
:class:`~daemon.runtime.bus.ZenohBus` does)."""

from .bus import (
    Bus,
    BusError,
    InMemoryBus,
    InMemoryNetwork,
    ZenohBus,
    ZenohSettings,
    loopback_endpoints,
    mesh_config,
    mesh_ports,
)
from .clock import Clock, ManualClock, RealClock
from .loop import LoopRunner
from .sdnotify import Notifier, WatchdogPetter

__all__ = [
    "Bus",
    "BusError",
    "InMemoryBus",
    "InMemoryNetwork",
    "ZenohBus",
    "ZenohSettings",
    "loopback_endpoints",
    "mesh_config",
    "mesh_ports",
    "Clock",
    "ManualClock",
    "RealClock",
    "LoopRunner",
    "Notifier",
    "WatchdogPetter",
]
