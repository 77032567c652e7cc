"""Time series of a virtual run: named signals sampled every ``period_s`` of virtual time.

A standard signal is read from a node's public state: ``(node, attribute path, item)``, e.g.
``("robot", "state_xy.x")`` or ``("robot", "cmd", 0)``; where an attribute on the path is
None (the device's ``out`` before its first tick, the assist's ``out`` before its first scan)
the signal takes its ``missing`` value.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Iterable, NamedTuple

import numpy as np

__all__ = ["Recorder", "STANDARD_SIGNALS", "Signal"]


class Signal(NamedTuple):
    """Where a standard signal is read: ``nodes[node].<path>[item]``, ``missing`` when an
    attribute on the path is None."""

    node: str
    path: str
    item: Any = None
    missing: float = math.nan

    def read(self, nodes: dict) -> float:
        """The signal's value now, as a float."""
        obj = nodes[self.node]
        for name in self.path.split("."):
            obj = getattr(obj, name)
            if obj is None:
                return self.missing
        return float(obj if self.item is None else obj[self.item])


_SIGNALS = {
    # robot (simulation truth)
    "x": Signal("robot", "state_xy.x"),
    "y": Signal("robot", "state_xy.y"),
    "theta": Signal("robot", "state_xy.theta"),
    "v": Signal("robot", "state_xy.v"),
    "omega": Signal("robot", "state_xy.omega"),
    "robot_cmd_v": Signal("robot", "cmd", 0),  # the command the robot is executing
    "robot_cmd_omega": Signal("robot", "cmd", 1),
    "collisions": Signal("robot", "collisions"),
    "in_contact": Signal("robot", "in_contact"),
    "distance_m": Signal("robot", "distance_m"),
    "start_line": Signal("robot", "crossed", "start_line"),
    "finish_line": Signal("robot", "crossed", "finish_line"),
    # device
    "v_cmd": Signal("device", "out.v_cmd"),  # eq. 7-8 velocity commands
    "omega_cmd": Signal("device", "out.omega_cmd"),
    "x1": Signal("device", "out.x1"),  # handle positions (encoder)
    "x2": Signal("device", "out.x2"),
    "f_cmd_v": Signal("device", "out.f_cmd1"),  # force actually commanded (scaled, saturated)
    "f_cmd_omega": Signal("device", "out.f_cmd2"),
    "f_target_v": Signal("device", "f_target", 0),  # latest assist force that reached the device
    "f_target_omega": Signal("device", "f_target", 1),
    "force_scale": Signal("device", "force_scale"),
    "f_hand_v": Signal("device", "out.f_hand1"),  # true hand force (simulation truth)
    "f_hand_omega": Signal("device", "out.f_hand2"),
    "f_op_v": Signal("device", "out.f_op_hat1"),  # RFOB estimate of the operator's force
    "f_op_omega": Signal("device", "out.f_op_hat2"),
    # what the assist computed on its last scan
    "case": Signal("assist", "out.case", missing=0.0),
    "ttc": Signal("assist", "out.ttc", missing=math.inf),
    "assist_f_v": Signal("assist", "out.f_v", missing=0.0),
    "assist_f_omega": Signal("assist", "out.f_omega", missing=0.0),
    "chosen_arc": Signal("assist", "out.chosen", missing=-1.0),
    "v_avo": Signal("assist", "out.v_avo"),
}
STANDARD_SIGNALS = (*_SIGNALS, "assist_ok")


def _assist_ok(system) -> float:
    return float(system.assist.assist_state == "ok")


class Recorder:
    """Samples named signals every ``period_s`` of virtual time (after the ticks and deliveries
    of that instant).

    Parameters
    ----------
    system : VirtualSystem
        The system to sample (its ``on_sample`` schedules the recorder).
    period_s : float, optional
        Sampling period, s of virtual time.
    signals : iterable of str, optional
        Names from :data:`STANDARD_SIGNALS` (default: every one whose node runs in the system).
    extra : dict, optional
        More ``name -> fn(system) -> float``.
    """

    def __init__(
        self,
        system,
        period_s: float = 0.01,
        *,
        signals: Iterable[str] | None = None,
        extra: dict[str, Callable] | None = None,
    ):
        if signals is None:
            signals = [n for n in STANDARD_SIGNALS if self._node_of(n) in system.nodes]
        fns: dict[str, Callable] = {}
        for name in signals:
            if name not in STANDARD_SIGNALS:
                raise KeyError(f"unknown signal {name!r} (known: {', '.join(STANDARD_SIGNALS)})")
            fns[name] = _assist_ok if name == "assist_ok" else (lambda s, sig=_SIGNALS[name]: sig.read(s.nodes))
        fns.update(extra or {})
        self.names = tuple(fns)
        self._fns = tuple(fns.values())
        self._t0 = system.t0_ns
        self._t: list[int] = []
        self._rows: list[tuple] = []
        self.handle = system.on_sample(period_s, self.sample)

    @staticmethod
    def _node_of(name: str) -> str:
        return "assist" if name == "assist_ok" else _SIGNALS[name].node

    def sample(self, system) -> None:
        """Record every signal now."""
        self._t.append(system.now_ns)
        self._rows.append(tuple([fn(system) for fn in self._fns]))

    def __len__(self) -> int:
        return len(self._t)

    def data(self) -> dict[str, np.ndarray]:
        """``{"t": seconds since t0, name: values}`` as float arrays."""
        out = {"t": (np.asarray(self._t, dtype=np.int64) - self._t0) * 1e-9}
        cols = np.asarray(self._rows, dtype=float).reshape(len(self._rows), len(self.names))
        for i, name in enumerate(self.names):
            out[name] = cols[:, i].copy()
        return out

    def stop(self) -> None:
        """No more samples."""
        self.handle.cancel()
