"""``ttc-assist plot FILE.mcap``: the paper-style figures from any recording, real or virtual.

The recording is read with the ``mcap`` reader, its plottable JSON channels (``/robot/odom``,
``/device/state``, ``/assist/force``, ``/robot/event``) are resampled onto a uniform 100 Hz grid
(sample and hold on log time, from the first instant all three streams have a value) into a
:class:`~daemon.report.trace.RunTrace`, and :func:`daemon.report.figures.plot_run` draws it --
the same code as the experiment's figures.  As in ``demo``, the true hand force is not on the
bus: the RFOB estimate stands in for it; clearance is not recorded (NaN).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

SAMPLE_PERIOD_S = 0.01
STREAMS = ("/robot/odom", "/device/state", "/assist/force")


class PlotError(ValueError):
    """The file is not a readable ttc-assist recording."""


def read_recording(path) -> tuple[dict, dict[str, list[tuple[int, dict]]]]:
    """(metadata, {topic: [(log_time_ns, decoded JSON)]}) for the JSON channels of a recording.

    A complete file is read through its index; a file cut short (the recorder was killed) is
    read record by record: every complete chunk (:func:`daemon.viz.record.read_messages`)."""
    from daemon.viz.record import RecordingReadError, read_messages

    want = {*STREAMS, "/robot/event", "/system/params"}
    try:
        meta, rows, _complete = read_messages(path, want)
    except RecordingReadError as e:
        raise PlotError(str(e)) from None
    series: dict[str, list] = {t: [] for t in want}
    for topic, encoding, log_time, data in rows:
        if encoding == "json":
            try:
                series[topic].append((log_time, json.loads(data)))
            except ValueError:
                pass
    return meta, series


def _hold(times: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Index of the last sample at or before each grid time (all grid times are >= times[0])."""
    return np.searchsorted(times, grid, side="right") - 1


def recording_to_trace(path):
    """A recording as a :class:`~daemon.report.trace.RunTrace` (see the module doc)."""
    from daemon.report.trace import RunTrace

    meta, s = read_recording(path)
    missing = [t for t in STREAMS if not s[t]]
    if missing:
        raise PlotError(f"{path}: no messages on {', '.join(missing)} (was the system running while recording?)")
    t_first = max(s[t][0][0] for t in STREAMS)
    t_last = max(s[t][-1][0] for t in STREAMS)
    t0 = min(s[t][0][0] for t in STREAMS)
    n = int((t_last - t_first) // int(SAMPLE_PERIOD_S * 1e9)) + 1
    grid = t_first + np.arange(n, dtype=np.int64) * int(SAMPLE_PERIOD_S * 1e9)
    cols: dict[str, np.ndarray] = {"t": (grid - t0) * 1e-9}

    def pick(topic: str, fields: dict[str, str], default=math.nan):
        rows = s[topic]
        times = np.fromiter((r[0] for r in rows), dtype=np.int64, count=len(rows))
        idx = _hold(times, grid)
        for src, dst in fields.items():
            vals = np.array([default if r[1].get(src) is None else r[1][src] for r in rows], dtype=float)
            cols[dst] = vals[idx]

    pick("/robot/odom", {"x": "x", "y": "y", "theta": "theta", "v": "v", "omega": "omega", "collided": "collided"})
    pick(
        "/device/state",
        {
            "v_cmd": "v_cmd",
            "omega_cmd": "omega_cmd",
            "f_cmd_v": "f_cmd_v",
            "f_cmd_omega": "f_cmd_omega",
            "f_op_v": "f_op_v",
            "f_op_omega": "f_op_omega",
        },
    )
    pick("/assist/force", {"case": "case", "ttc": "ttc"}, default=math.inf)  # ttc null = +inf
    cols["case"] = cols["case"].astype(int)
    cols["collided"] = cols["collided"] > 0.5
    cols["f_hand_v"], cols["f_hand_omega"] = cols["f_op_v"], cols["f_op_omega"]
    cols["clearance"] = np.full(n, np.nan)
    events = [
        {"t": (lt - t0) * 1e-9, "kind": d.get("kind"), "x": d.get("x"), "y": d.get("y")}
        for lt, d in s["/robot/event"]
        if d.get("kind")
    ]
    methods = [d.get("method") for _lt, d in s["/assist/force"] if d.get("state") == "ok"]
    method = max(set(methods), key=methods.count) if methods else meta.get("method", "none")
    if method not in ("proposed", "conventional", "none"):
        method = "none"
    T_th = _t_th(meta, s)
    trace_meta = {
        "subject": meta.get("subject") or ("live" if meta.get("source") == "real" else Path(path).stem),
        "method": method,
        "world": meta.get("world") or "course",
        "T_th": T_th,
        "seed": int(meta["seed"]) if str(meta.get("seed", "")).lstrip("-").isdigit() else 0,
        "source": meta.get("source", "?"),
        "recording": str(path),
    }
    if meta.get("latency_ms"):
        try:
            trace_meta["latency_ms"] = float(meta["latency_ms"])
        except ValueError:
            pass
    return RunTrace.from_columns(trace_meta, cols, events)


def _t_th(meta: dict, s: dict) -> float:
    for _lt, d in reversed(s["/assist/force"]):
        if isinstance(d.get("T_th"), (int, float)):
            return float(d["T_th"])
    for _lt, d in reversed(s["/system/params"]):
        v = d.get("proposed", {}).get("T_th")
        if isinstance(v, (int, float)):
            return float(v)
    try:
        return float(meta.get("T_th", 10.0))
    except ValueError:
        return 10.0


def plot_recording(path, out_dir) -> list[Path]:
    """The four paper-style figures of a recording in ``out_dir``; returns the files."""
    trace = recording_to_trace(path)  # a bad file is refused before matplotlib is imported (~2.5 CPU-s)
    from daemon.report.figures import plot_run

    world = None
    try:
        from robot_sim.world import load_world

        world = load_world(trace.meta["world"])
    except (FileNotFoundError, ValueError):
        world = None  # drawn without the map
    return plot_run(trace, world, out_dir)
