"""Runtime primitives shared by the three nodes, one module each: the bus (:mod:`.bus`), clocks
(:mod:`.clock`), the fixed-rate loop and its scheduler (:mod:`.loop`, :mod:`.scheduler`),
sd_notify (:mod:`.sdnotify`), delay lines and link shaping (:mod:`.delayline`, :mod:`.shaping`),
child processes (:mod:`.proc`), the node host (:mod:`.host`), shared simulation state
(:mod:`.simstate`) and the systemd units (:mod:`.units`).  Import the module you need; none of
them imports zenoh on import (only constructing a :class:`~daemon.runtime.bus.ZenohBus` does)."""
