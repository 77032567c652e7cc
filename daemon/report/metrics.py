"""Per-run metrics of a :class:`~daemon.report.trace.RunTrace` (pure numpy).

Definitions (exact; n samples t_0..t_{n-1}):

Integration rule — zero-order hold (left rectangle), used for every time integral and
time-in-state: a sample's value holds on [t_i, t_{i+1}), so
``∫ g dt = Σ_{i=0}^{n-2} g_i (t_{i+1} - t_i)``; the last sample has zero weight.  The run's
duration is ``t_{n-1} - t_0``.

- ``completed``: a ``start_line`` event exists and a ``finish_line`` event exists strictly after
  the first ``start_line`` event.  ``t_start_s`` = time of the first start-line event (NaN if
  none); ``t_finish_s`` = time of the first finish-line event after it (NaN if none);
  ``time_s = t_finish_s - t_start_s`` (NaN if not completed).
- ``reversals_cmd`` / ``reversals_res``: hysteresis count on ``v_cmd`` / ``v``.  The counter starts
  armed; a reversal is counted at a sample where the signal is ``< -reversal_eps`` while armed,
  which disarms it; it re-arms at the first sample ``> +reversal_eps``.  Samples in between
  (and NaN) change nothing.  Whole trace, not only start→finish.  :func:`reversal_indices` gives
  the samples where reversals are counted (used for the black circles of Fig. 11).
- ``collisions``: number of contact onsets = rising edges of ``collided`` (a run that starts in
  contact counts one onset at sample 0).  Collision *events* are not added; their number is
  reported separately as ``collision_events``.
- ``contact_s``: ``∫ collided dt`` (zero-order hold).
- ``min_clearance_m``: ``nanmin(clearance)``; NaN if no sample is finite.
- ``min_ttc_s``: ``nanmin(ttc)`` (``inf`` when no collision was ever predicted; NaN if all NaN).
- ``case1_s`` / ``case2_s``: ``∫ [case == 1] dt`` / ``∫ [case == 2] dt``.
- ``mean_abs_f_v`` / ``mean_abs_f_omega``: time-weighted mean of ``|f_cmd_*|`` over the whole run,
  ``∫ |f| dt / duration`` (zero-order hold; NaN if the duration is 0).
- ``peak_abs_f_v`` / ``peak_abs_f_omega``: ``max |f_cmd_*|`` over all samples.
- ``effort_Ns``: ``∫ (|f_hand_v| + |f_hand_omega|) dt`` (zero-order hold), N·s.
- ``path_m``: ``∫ |v| dt`` (zero-order hold); ``path_xy_m``: polyline length of (x, y).
- ``time_censored_s``: ``time_s`` when completed, else the run's time limit minus ``t_start_s``
  (or the whole limit): a lower bound on the unfinished run's time (right-censored), so an
  unfinished run counts as at least as slow as the limit instead of being dropped.
- ``against_assist_Ns``: ``∫ Σ_axes max(0, −f_hand·sign(f_cmd)) dt``: the hand force the subject
  spent against the assist's force (axis by axis, only while a force is commanded), N·s.
- ``pullbacks`` / ``stuck_pullbacks``: the simulated subject's pull-back episodes and, of those,
  the ones started because the robot was stuck (from the ``extra`` columns of the same names,
  NaN when absent); ``reversals_other`` = ``reversals_cmd − pullbacks`` (clipped at 0): reversals
  of the command the subject did not mean (e.g. the assist pushing the handle past zero).
- ``n_samples``, ``duration_s``.

NaN in a force or velocity sample propagates into its integral (it flags broken data).
The returned dict also carries the scalar ``meta`` entries (``subject``, ``method``, ``world``,
``T_th``, ``seed``, ``latency_ms`` = None when absent, and any other scalar meta key).
"""

from __future__ import annotations

import math
from typing import Iterable

import numpy as np

from .trace import RunTrace

META_KEYS: tuple[str, ...] = ("subject", "method", "world", "T_th", "seed", "latency_ms")
METRIC_KEYS: tuple[str, ...] = (
    "completed",
    "t_start_s",
    "t_finish_s",
    "time_s",
    "reversals_cmd",
    "reversals_res",
    "collisions",
    "collision_events",
    "contact_s",
    "min_clearance_m",
    "min_ttc_s",
    "case1_s",
    "case2_s",
    "mean_abs_f_v",
    "peak_abs_f_v",
    "mean_abs_f_omega",
    "peak_abs_f_omega",
    "effort_Ns",
    "path_m",
    "path_xy_m",
    "time_censored_s",
    "against_assist_Ns",
    "pullbacks",
    "stuck_pullbacks",
    "reversals_other",
    "n_samples",
    "duration_s",
)
#: Human-readable names with units (tables, axis labels).
METRIC_LABELS: dict[str, str] = {
    "completed": "completed",
    "t_start_s": "start-line time [s]",
    "t_finish_s": "finish-line time [s]",
    "time_s": "time start→finish [s]",
    "reversals_cmd": "reversals of v_cmd [-]",
    "reversals_res": "reversals of v [-]",
    "collisions": "collisions [-]",
    "collision_events": "collision events [-]",
    "contact_s": "time in contact [s]",
    "min_clearance_m": "min clearance [m]",
    "min_ttc_s": "min TTC [s]",
    "case1_s": "time in Case 1 [s]",
    "case2_s": "time in Case 2 [s]",
    "mean_abs_f_v": "mean |f_v cmd| [N]",
    "peak_abs_f_v": "peak |f_v cmd| [N]",
    "mean_abs_f_omega": "mean |f_ω cmd| [N]",
    "peak_abs_f_omega": "peak |f_ω cmd| [N]",
    "effort_Ns": "hand effort [N·s]",
    "path_m": "path ∫|v|dt [m]",
    "path_xy_m": "path (x, y) [m]",
    "n_samples": "samples [-]",
    "duration_s": "duration [s]",
    "time_censored_s": "time, unfinished = limit [s]",
    "against_assist_Ns": "force against the assist [N·s]",
    "pullbacks": "pull-backs [-]",
    "stuck_pullbacks": "stuck pull-backs [-]",
    "reversals_other": "other reversals of v_cmd [-]",
}
#: Metrics for which a larger value is better (all others: smaller is better).
HIGHER_IS_BETTER: frozenset[str] = frozenset({"completed", "min_clearance_m", "min_ttc_s"})


def hold_weights(t: np.ndarray) -> np.ndarray:
    """Zero-order-hold weights: ``w_i = t_{i+1} - t_i`` for i < n-1, ``w_{n-1} = 0``."""
    t = np.asarray(t, dtype=float)
    w = np.zeros_like(t)
    if t.size > 1:
        w[:-1] = np.diff(t)
    return w


def integrate(t: np.ndarray, g: np.ndarray) -> float:
    """``∫ g dt`` by the zero-order hold (left rectangle) rule."""
    return float(np.sum(hold_weights(t) * np.asarray(g, dtype=float)))


def reversal_indices(v: np.ndarray, eps: float = 0.01) -> np.ndarray:
    """Sample indices where a reversal is counted (hysteresis rule of the module doc)."""
    if eps < 0:
        raise ValueError(f"reversal_eps must be >= 0, got {eps}")
    v = np.asarray(v, dtype=float)
    low = v < -eps
    high = v > eps
    idx = np.flatnonzero(low | high)
    if idx.size == 0:
        return idx
    lab = low[idx]  # True: a "low" sample, False: a "high" one
    prev_low = np.concatenate([[False], lab[:-1]])  # the armed state starts True
    return idx[lab & ~prev_low]


def rising_edges(b: np.ndarray) -> np.ndarray:
    """Indices where a boolean signal turns True (index 0 if it starts True)."""
    b = np.asarray(b, dtype=bool)
    if b.size == 0:
        return np.zeros(0, dtype=int)
    return np.flatnonzero(b & ~np.concatenate([[False], b[:-1]]))


def start_finish(trace: RunTrace) -> tuple[float, float]:
    """(t_start, t_finish): first start-line event, first finish-line event after it (NaN if none)."""
    starts = trace.events_of("start_line")
    if not starts:
        return math.nan, math.nan
    t0 = starts[0]["t"]
    fins = [e["t"] for e in trace.events_of("finish_line") if e["t"] > t0]
    return t0, (fins[0] if fins else math.nan)


def _nanmin(a: np.ndarray) -> float:
    a = np.asarray(a, dtype=float)
    a = a[~np.isnan(a)]
    return float(a.min()) if a.size else math.nan


def run_metrics(trace: RunTrace, *, reversal_eps: float = 0.01) -> dict:
    """The metrics of one run as a flat dict (meta entries first, then :data:`METRIC_KEYS`)."""
    t = trace.t
    w = hold_weights(t)
    duration = float(t[-1] - t[0]) if t.size else 0.0
    t_start, t_finish = start_finish(trace)
    completed = not math.isnan(t_finish)

    abs_fv = np.abs(trace.f_cmd_v)
    abs_fw = np.abs(trace.f_cmd_omega)
    int_fv = float(np.sum(w * abs_fv))
    int_fw = float(np.sum(w * abs_fw))

    out: dict = {k: trace.meta.get(k) for k in META_KEYS}
    for k, val in trace.meta.items():
        if k not in out and (val is None or isinstance(val, (str, int, float, bool, np.generic))):
            out[k] = val.item() if isinstance(val, np.generic) else val

    out.update(
        {
            "completed": bool(completed),
            "t_start_s": float(t_start),
            "t_finish_s": float(t_finish),
            "time_s": float(t_finish - t_start) if completed else math.nan,
            "reversals_cmd": int(reversal_indices(trace.v_cmd, reversal_eps).size),
            "reversals_res": int(reversal_indices(trace.v, reversal_eps).size),
            "collisions": int(rising_edges(trace.collided).size),
            "collision_events": len(trace.events_of("collision")),
            "contact_s": float(np.sum(w * trace.collided)),
            "min_clearance_m": _nanmin(trace.clearance),
            "min_ttc_s": _nanmin(trace.ttc),
            "case1_s": float(np.sum(w * (trace.case == 1))),
            "case2_s": float(np.sum(w * (trace.case == 2))),
            "mean_abs_f_v": int_fv / duration if duration > 0 else math.nan,
            "peak_abs_f_v": float(abs_fv.max()) if abs_fv.size else math.nan,
            "mean_abs_f_omega": int_fw / duration if duration > 0 else math.nan,
            "peak_abs_f_omega": float(abs_fw.max()) if abs_fw.size else math.nan,
            "effort_Ns": float(np.sum(w * (np.abs(trace.f_hand_v) + np.abs(trace.f_hand_omega)))),
            "path_m": float(np.sum(w * np.abs(trace.v))),
            "path_xy_m": float(np.sum(np.hypot(np.diff(trace.x), np.diff(trace.y)))),
            "time_censored_s": float(t_finish - t_start) if completed else _censored(trace, t_start),
            "against_assist_Ns": float(
                np.sum(w * (_against(trace.f_hand_v, trace.f_cmd_v) + _against(trace.f_hand_omega, trace.f_cmd_omega)))
            ),
            "pullbacks": _last(trace.extra.get("pullbacks")),
            "stuck_pullbacks": _last(trace.extra.get("stuck_pullbacks")),
            "n_samples": int(t.size),
            "duration_s": duration,
        }
    )
    out["reversals_other"] = (
        max(0.0, out["reversals_cmd"] - out["pullbacks"]) if math.isfinite(out["pullbacks"]) else math.nan
    )
    return out


def _against(f_hand: np.ndarray, f_cmd: np.ndarray) -> np.ndarray:
    """Per sample, the hand force opposing the commanded force (0 where no force is commanded)."""
    return np.maximum(0.0, -np.asarray(f_hand) * np.sign(f_cmd))


def _last(col) -> float:
    return float(col[-1]) if col is not None and len(col) else math.nan


def _censored(trace: RunTrace, t_start: float) -> float:
    limit = trace.meta.get("time_limit_s")
    if limit is None:
        return math.nan
    return float(limit) - (t_start if math.isfinite(t_start) else 0.0)


def experiment_rows(traces: Iterable[RunTrace], *, reversal_eps: float = 0.01) -> list[dict]:
    """``[run_metrics(tr) for tr in traces]``."""
    return [run_metrics(tr, reversal_eps=reversal_eps) for tr in traces]
