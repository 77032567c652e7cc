"""Replay recorded laser logs through the assist laws (what would the assist have done?).

Reads CARMEN logs (``FLASER`` lines, plain or gzip), derives v and omega from consecutive
corrected poses (causal backward difference, the first scan takes the forward one), drops
readings at the sensor's maximum range ("nothing hit") and runs the proposed, conventional
and no-assist laws on every scan.  Pure numpy; no clock.
"""

from __future__ import annotations

import gzip
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MAX_RANGE_FRACTION = 0.999  # readings within 0.1 % of the log's largest are "no return"


class LogError(ValueError):
    """A log line that cannot be read; names the file and the line number."""


@dataclass(frozen=True)
class LogScan:
    t: float  # s, logger timestamp
    pose: tuple[float, float, float]  # laser pose in the world (x, y, theta)
    angles: np.ndarray  # rad, sensor frame
    ranges: np.ndarray  # m, all readings as logged


def _open_text(path: Path):
    return gzip.open(path, "rt") if path.suffix == ".gz" else open(path, "rt")


def read_carmen(path: str | Path) -> list[LogScan]:
    """All FLASER scans of a CARMEN log: ``FLASER n r1..rn x y theta ox oy otheta ts host lts``."""
    path = Path(path)
    scans = []
    try:
        with _open_text(path) as fh:
            for lineno, line in enumerate(fh, 1):
                if line.startswith("FLASER"):
                    scans.append(_parse_flaser(line.split(), path, lineno))
    except (OSError, EOFError, UnicodeDecodeError) as err:
        raise LogError(f"{path}: cannot read: {err}") from None
    if not scans:
        raise LogError(f"{path}: no FLASER lines (is it a CARMEN log?)")
    return scans


def _parse_flaser(fields: list[str], path: Path, lineno: int) -> LogScan:
    try:
        n = int(fields[1])
        ranges = np.array(fields[2 : 2 + n], dtype=float)
        x, y, theta = (float(v) for v in fields[2 + n : 5 + n])
        t = float(fields[-1])
    except (IndexError, ValueError):
        raise LogError(f"{path}:{lineno}: malformed FLASER line") from None
    if ranges.shape[0] != n or not (np.all(np.isfinite(ranges)) and math.isfinite(x + y + theta + t)):
        raise LogError(f"{path}:{lineno}: FLASER line has {ranges.shape[0]} of {n} finite readings")
    # 180 beams over 180 degrees, from right (-90) to left (+90), 1 degree apart
    angles = np.deg2rad(np.linspace(-90.0, 90.0, n)) if n > 1 else np.zeros(n)
    return LogScan(t, (x, y, theta), angles, ranges)


def log_max_range(scans: list[LogScan]) -> float:
    """The log's largest reading: the sensor's max range, logged when nothing was hit."""
    return max(float(s.ranges.max()) for s in scans)


def scan_points(scan: LogScan, max_range: float) -> np.ndarray:
    """Robot-frame points of the readings that hit something (0 < r < max range)."""
    keep = (scan.ranges > 0.0) & (scan.ranges < MAX_RANGE_FRACTION * max_range)
    r, a = scan.ranges[keep], scan.angles[keep]
    return np.column_stack([r * np.cos(a), r * np.sin(a)])


def pose_velocities(scans: list[LogScan]) -> np.ndarray:
    """(K, 2) v and omega between consecutive poses (backward difference; first: forward)."""
    poses = np.array([s.pose for s in scans])
    t = np.array([s.t for s in scans])
    if len(scans) < 2:
        return np.zeros((len(scans), 2))
    d = np.diff(poses, axis=0)
    dt = np.diff(t)
    dt = np.where(dt > 0, dt, np.nan)
    heading = poses[:-1, 2] + 0.5 * np.angle(np.exp(1j * d[:, 2]))  # mid-step heading
    v = (d[:, 0] * np.cos(heading) + d[:, 1] * np.sin(heading)) / dt
    omega = np.angle(np.exp(1j * d[:, 2])) / dt
    vel = np.nan_to_num(np.column_stack([v, omega]))
    return np.vstack([vel[:1], vel])


REPLAY_METHODS = ("proposed", "conventional")


def replay(scans: list[LogScan], make_law, methods=REPLAY_METHODS) -> list[dict]:
    """Run each method over the scans; one row per scan with the inputs and every output."""
    max_range = log_max_range(scans)
    velocities = pose_velocities(scans)
    laws = {m: make_law(m) for m in methods}
    rows = []
    prev_t = scans[0].t
    for scan, (v, omega) in zip(scans, velocities):
        pts = scan_points(scan, max_range)
        dt = max(scan.t - prev_t, 0.0)
        prev_t = scan.t
        row = {
            "t": scan.t,
            "x": scan.pose[0],
            "y": scan.pose[1],
            "theta": scan.pose[2],
            "v": float(v),
            "omega": float(omega),
            "points": int(pts.shape[0]),
        }
        for m, law in laws.items():
            out = law.step(pts, float(v), float(omega), dt)
            row.update({f"{m}_case": out.case, f"{m}_ttc": out.ttc, f"{m}_f_v": out.f_v, f"{m}_f_omega": out.f_omega})
        rows.append(row)
    return rows


def summarise(rows: list[dict], methods=REPLAY_METHODS, t_th: float = 10.0) -> dict:
    """Scans, share of time in each case, TTC distribution and peak forces per method."""
    t = np.array([r["t"] for r in rows])
    dt = np.diff(t, append=t[-1]) if len(t) > 1 else np.ones(1)
    total = float(dt.sum()) or 1.0
    out = {"scans": len(rows), "duration_s": float(t[-1] - t[0]) if len(t) else 0.0, "methods": {}}
    for m in methods:
        cases = np.array([r[f"{m}_case"] for r in rows])
        ttc = np.array([r[f"{m}_ttc"] for r in rows])
        finite = ttc[np.isfinite(ttc)]
        out["methods"][m] = {
            "time_share_case": {str(c): float(dt[cases == c].sum() / total) for c in (0, 1, 2)},
            "scans_case": {str(c): int((cases == c).sum()) for c in (0, 1, 2)},
            "ttc": {
                "finite_share": float(finite.size / max(ttc.size, 1)),
                "below_T_th_share": float((ttc <= t_th).sum() / max(ttc.size, 1)),
                "p10": _pct(finite, 10),
                "p50": _pct(finite, 50),
                "p90": _pct(finite, 90),
                "min": float(finite.min()) if finite.size else math.inf,
            },
            "peak_abs_f_v": float(np.abs([r[f"{m}_f_v"] for r in rows]).max()),
            "peak_abs_f_omega": float(np.abs([r[f"{m}_f_omega"] for r in rows]).max()),
        }
    return out


def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else math.inf


def write_csv(rows: list[dict], path: str | Path) -> None:
    import csv

    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
