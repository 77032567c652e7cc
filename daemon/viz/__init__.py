"""Seeing a run: Foxglove recordings and live view, paper-style plots, a terminal driver.

* :mod:`daemon.viz.convert` -- bus messages -> Foxglove channels (one conversion, used by both
  the MCAP recorder and the live WebSocket bridge, so a recording and the live view have the
  same channels);
* :mod:`daemon.viz.record` -- ``ttc-assist record`` (real time, over Zenoh) and
  :func:`~daemon.viz.record.record_virtual_run` (virtual time, for ``experiment``);
* :mod:`daemon.viz.foxglove` -- ``ttc-assist view`` / ``up --foxglove``: the live bridge, with the
  runtime parameters as Foxglove parameters;
* :mod:`daemon.viz.plot` -- ``ttc-assist plot``: a recording -> :class:`~daemon.report.trace.RunTrace`
  -> the report's figures;
* :mod:`daemon.viz.drive` -- ``ttc-assist drive``: drive the simulated robot from a terminal;
* :mod:`daemon.viz.params` -- reading and setting runtime parameters on a persistent client bus;
* :mod:`daemon.viz.cli` -- the subcommands.

Nothing here is imported by the nodes: the viz code is a Zenoh client like ``status``/``set``.
"""

DEFAULT_HOST = "127.0.0.1"  # the live server listens on loopback unless told otherwise
DEFAULT_PORT = 8765  # Foxglove's usual WebSocket port
