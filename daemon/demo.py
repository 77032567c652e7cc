"""``ttc-assist demo``: the course driven over the real three processes, start to finish.

Starts device, robot and assist as OS processes talking Zenoh (the same supervisor as
``ttc-assist up``), lets the simulated operator drive the shipped course once with the proposed
assist, records what crosses the bus (odometry, device state, assist forces, robot events),
stops everything when the robot crosses the finish line (or at the time limit) and writes the
run as CSV plus a summary.
"""

from __future__ import annotations

import csv
import json
import math
import signal
import time
from pathlib import Path

from daemon.messages import AssistForce, DeviceState, Odom, RobotEvent
from daemon.runtime.bus import ZenohBus
from daemon.runtime.host import zenoh_settings
from daemon.supervisor import Supervisor

SAMPLE_PERIOD_S = 0.02  # 50 Hz record of the latest values
READY_TIMEOUT_S = 30.0


def demo_overrides(method: str) -> list[str]:
    return [f"assist.method={method}", "operator.intent=course", "operator.loop=false"]


def run_demo(config, node_args: list[str], out_dir: Path, *, duration_s: float, out) -> int:
    out_dir.mkdir(parents=True, exist_ok=True)
    sup = Supervisor(node_args, out=out)
    stop = {"now": False}
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.update(now=True))
    bus = None
    rows, events = [], []
    try:
        sup.start()
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not sup.all_ready and time.monotonic() < deadline and not stop["now"]:
            sup.poll()
            time.sleep(0.02)
        if not sup.all_ready:
            print("ttc-assist demo: the nodes did not all become ready", file=out)
            return 1
        bus = ZenohBus(zenoh_settings(config, None))
        ns = config.system.namespace
        boxes = {k: bus.latest(f"{ns}/{k}") for k in ("robot/odom", "device/state", "assist/force")}
        event_box = bus.inbox(f"{ns}/robot/event", size=64)
        latest = {}
        types = {"robot/odom": Odom, "device/state": DeviceState, "assist/force": AssistForce}
        t0 = time.monotonic()
        started = finished = None
        last_print = 0.0
        while not stop["now"] and time.monotonic() - t0 < duration_s and finished is None:
            sup.poll()
            for k, box in boxes.items():
                got = box.take()
                if got:
                    latest[k] = types[k].from_bytes(got[0])
            while (ev := event_box.try_recv()) is not None:
                e = RobotEvent.from_bytes(ev[1])
                t = time.monotonic() - t0
                events.append({"t": t, "kind": e.kind, "x": e.x, "y": e.y})
                if e.kind == "start_line" and started is None:
                    started = t
                if e.kind == "finish_line" and started is not None:
                    finished = t
            if len(latest) == 3:
                rows.append(sample_row(time.monotonic() - t0, latest))
                if rows[-1]["t"] - last_print >= 5.0:
                    last_print = rows[-1]["t"]
                    r = rows[-1]
                    print(
                        f"  t={r['t']:5.1f} s  pose=({r['x']:.2f}, {r['y']:.2f})  v={r['v']:.2f}  case={r['case']}"
                        f"  TTC={r['ttc']:.1f} s  f=({r['f_v']:+.2f}, {r['f_omega']:+.2f}) N",
                        file=out,
                        flush=True,
                    )
            time.sleep(SAMPLE_PERIOD_S)
    finally:
        if bus is not None:
            bus.close()
        sup.shutdown()
    summary = summarise(rows, events, config)
    write_outputs(out_dir, rows, events, summary)
    print(json.dumps(summary, indent=2), file=out)
    written = [out_dir / "demo.csv", out_dir / "events.csv", out_dir / "summary.json"]
    if rows:
        written += write_figures(rows, events, config, out_dir)
    print("ttc-assist demo: wrote\n" + "\n".join(f"  {p}" for p in written), file=out)
    return 0 if summary["completed"] else 1


def to_trace(rows: list[dict], events: list[dict], config):
    """The recorded run as a RunTrace (the experiment's format).  The true hand force is not on
    the bus; the RFOB estimate stands in for it, and clearance is not sampled (NaN)."""
    from daemon.report.trace import RunTrace

    import numpy as np

    col = {k: np.array([r[k] for r in rows], dtype=float) for k in rows[0] if k != "assist_state"}
    columns = {
        **col,
        "f_hand_v": col["f_op_v"],
        "f_hand_omega": col["f_op_omega"],
        "case": col["case"].astype(int),
        "collided": col["collided"] > 0.5,
        "clearance": np.full(len(rows), np.nan),
    }
    meta = {
        "subject": "demo",
        "method": config.assist.method,
        "world": config.robot.world,
        "T_th": config.proposed.T_th,
        "seed": 0,
    }
    return RunTrace.from_columns(meta, columns, events)


def write_figures(rows, events, config, out_dir: Path) -> list[Path]:
    from daemon.report.figures import plot_run
    from robot_sim.world import load_world

    trace = to_trace(rows, events, config)
    trace.to_npz(out_dir / "run.npz")
    return [out_dir / "run.npz", *plot_run(trace, load_world(config.robot.world), out_dir)]


def sample_row(t: float, latest: dict) -> dict:
    o, d, f = latest["robot/odom"], latest["device/state"], latest["assist/force"]
    return {
        "t": t,
        "x": o.x,
        "y": o.y,
        "theta": o.theta,
        "v": o.v,
        "omega": o.omega,
        "collided": o.collided,
        "v_cmd": d.v_cmd,
        "omega_cmd": d.omega_cmd,
        "x1": d.x1,
        "x2": d.x2,
        "f_cmd_v": d.f_cmd_v,
        "f_cmd_omega": d.f_cmd_omega,
        "f_op_v": d.f_op_v,
        "f_op_omega": d.f_op_omega,
        "f_v": f.f_v,
        "f_omega": f.f_omega,
        "case": f.case,
        "ttc": f.ttc,
        "assist_state": f.state,
    }


def summarise(rows: list[dict], events: list[dict], config) -> dict:
    starts = [e["t"] for e in events if e["kind"] == "start_line"]
    finishes = [e["t"] for e in events if e["kind"] == "finish_line" and starts and e["t"] > starts[0]]
    cases = [r["case"] for r in rows]
    n = max(len(rows), 1)
    return {
        "method": config.assist.method,
        "completed": bool(starts and finishes),
        "time_start_to_finish_s": (finishes[0] - starts[0]) if starts and finishes else None,
        "collisions": sum(e["kind"] == "collision" for e in events),
        "share_case": {str(c): sum(x == c for x in cases) / n for c in (0, 1, 2)},
        "peak_abs_f_v_N": max((abs(r["f_cmd_v"]) for r in rows), default=0.0),
        "peak_abs_f_omega_N": max((abs(r["f_cmd_omega"]) for r in rows), default=0.0),
        "samples": len(rows),
    }


def write_outputs(out_dir: Path, rows: list[dict], events: list[dict], summary: dict) -> None:
    for name, data in (("demo.csv", rows), ("events.csv", events)):
        with open(out_dir / name, "w", newline="") as fh:
            if data:
                w = csv.DictWriter(fh, fieldnames=list(data[0]))
                w.writeheader()
                w.writerows(
                    [
                        {k: (v if not (isinstance(v, float) and math.isinf(v)) else "inf") for k, v in r.items()}
                        for r in data
                    ]
                )
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
