"""A scene checked by hand: ``ttc-assist ttc --scenario FILE``.

The JSON file gives the robot's velocity and what the LRF sees, either as robot-frame points
or as a scan::

    {"v": 0.4, "omega": 0.0, "points": [[1.2, 0.0], [1.2, 0.1]]}
    {"v": 0.4, "omega": 0.1, "scan": {"angle_min": -2.356, "angle_increment": 0.00436,
                                      "ranges": [...], "mount": [0.15, 0.0, 0.0]}}

Optional: "method" (default: the configured one), "seconds" (how long the static scene is
held before the force is reported, default 10 s = 10 / G_LPF, so the filtered force has
settled), "dt" (default 1 / lrf.rate_hz).  Ranges that are null, non-positive or beyond
lrf.range_max are no-return beams and are dropped.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from daemon.laws import METHODS, make_assist

KNOWN = {"v", "omega", "points", "scan", "method", "seconds", "dt"}


class ScenarioError(ValueError):
    """A scenario file problem; the message names the file and the field."""


def _number(data: dict, key: str, src: str, default=None) -> float:
    value = data.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScenarioError(f"{src}: {key}: expected a finite number, got {value!r}")
    return float(value)


def _points(data: dict, src: str, range_max: float) -> np.ndarray:
    if ("points" in data) == ("scan" in data):
        raise ScenarioError(f"{src}: give exactly one of 'points' or 'scan'")
    if "points" in data:
        try:
            pts = np.array(data["points"], dtype=float).reshape(-1, 2) if data["points"] else np.zeros((0, 2))
        except (TypeError, ValueError):
            raise ScenarioError(f"{src}: points: expected a list of [x, y] pairs") from None
        if not np.all(np.isfinite(pts)):
            raise ScenarioError(f"{src}: points: every coordinate must be a finite number")
        return pts
    scan = data["scan"]
    if not isinstance(scan, dict):
        raise ScenarioError(f"{src}: scan: expected an object")
    a0 = _number(scan, "angle_min", src + ": scan")
    da = _number(scan, "angle_increment", src + ": scan")
    raw = scan.get("ranges")
    if not isinstance(raw, list):
        raise ScenarioError(f"{src}: scan.ranges: expected a list of numbers")
    try:
        ranges = np.array([math.nan if r is None else r for r in raw], dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"{src}: scan.ranges: expected numbers or null") from None
    mount = scan.get("mount", [0.0, 0.0, 0.0])
    if not (isinstance(mount, list) and len(mount) == 3 and all(isinstance(m, (int, float)) for m in mount)):
        raise ScenarioError(f"{src}: scan.mount: expected [x, y, yaw]")
    angles = a0 + da * np.arange(ranges.size)
    keep = np.isfinite(ranges) & (ranges > 0) & (ranges <= range_max)
    ang = angles[keep] + mount[2]
    return np.column_stack([mount[0] + ranges[keep] * np.cos(ang), mount[1] + ranges[keep] * np.sin(ang)])


def load_scenario(path: str | Path, config) -> dict:
    src = str(path)
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ScenarioError(f"{src}: file not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ScenarioError(f"{src}: not a JSON file: {err}") from None
    if not isinstance(data, dict):
        raise ScenarioError(f"{src}: expected a JSON object")
    unknown = set(data) - KNOWN
    if unknown:
        raise ScenarioError(f"{src}: {sorted(unknown)[0]}: unknown field (known: {', '.join(sorted(KNOWN))})")
    method = data.get("method", config.assist.method)
    if method not in METHODS:
        raise ScenarioError(f"{src}: method: must be one of {', '.join(METHODS)}; got {method!r}")
    seconds = _number(data, "seconds", src, 10.0)
    dt = _number(data, "dt", src, 1.0 / config.lrf.rate_hz)
    if seconds < 0 or dt <= 0:
        raise ScenarioError(f"{src}: seconds must be >= 0 and dt > 0")
    return {
        "v": _number(data, "v", src),
        "omega": _number(data, "omega", src),
        "method": method,
        "seconds": seconds,
        "dt": dt,
        "points": _points(data, src, config.lrf.range_max),
    }


def evaluate(scenario: dict, config) -> dict:
    """Hold the scene for ``seconds`` and report TTC, case, forces and the candidate arcs."""
    law = make_assist(config, scenario["method"])
    steps = max(1, int(round(scenario["seconds"] / scenario["dt"])))
    for _ in range(steps):
        out = law.step(scenario["points"], scenario["v"], scenario["omega"], scenario["dt"])
    result = {
        "method": scenario["method"],
        "v": scenario["v"],
        "omega": scenario["omega"],
        "points": int(scenario["points"].shape[0]),
        "held_s": steps * scenario["dt"],
        "ttc": _json_float(out.ttc),
        "case": out.case,
        "f_v": out.f_v,
        "f_omega": out.f_omega,
    }
    if out.arc_omega.size:
        result["chosen_arc"] = out.chosen
        result["v_avo"] = _json_float(out.v_avo)
        result["arcs"] = [{"omega": float(w), "ttc": _json_float(t)} for w, t in zip(out.arc_omega, out.arc_ttc)]
    return result


def _json_float(x: float):
    """JSON has no inf/nan: inf becomes the string "inf", nan becomes null."""
    if math.isnan(x):
        return None
    return x if math.isfinite(x) else ("inf" if x > 0 else "-inf")
