"""Paper-style figures (Masaki & Motoi 2020, Fig. 9–13) as PNG files.

Uses :class:`matplotlib.figure.Figure` directly (Agg rendering, no pyplot, no global state), so
it is safe in threads, tests and headless daemons.  Every function writes one PNG (dpi 100;
the largest seen, 224 KB, a 3-minute run's noisy force traces) and returns its
:class:`~pathlib.Path`, or a list of them.

Single run: :func:`plot_forces` (Fig. 9(a)/10(a)), :func:`plot_ttc` (Fig. 10(b)),
:func:`plot_velocities` (Fig. 9(b)/10(c)), :func:`plot_trajectories` (Fig. 11),
:func:`plot_run` (all four).  Experiment: :func:`plot_per_subject` (Fig. 12/13),
:func:`plot_experiment` (the Fig. 9–13 set), :func:`plot_sweep` (latency sweep).

Case shading: Case 1 (angular-only assist) blue, Case 2 (both) orange, as in Fig. 10.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Polygon

from .metrics import METRIC_LABELS, experiment_rows, reversal_indices, rising_edges
from .stats import paired_tests, per_subject_values
from .tables import method_order
from .trace import RunTrace

DPI = 100
CASE_COLORS = {1: "tab:blue", 2: "tab:orange"}
CASE_ALPHA = 0.22
TTC_MAX_S = 14.0
METHOD_COLORS = {"proposed": "tab:red", "conventional": "tab:blue", "none": "tab:gray"}
_TRACE_COLORS = (
    "tab:blue",
    "tab:orange",
    "tab:cyan",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:gray",
    "navy",
    "darkgoldenrod",
    "teal",
    "indigo",
    "salmon",
)

#: Files written by :func:`plot_run`.
RUN_FILES = ("forces.png", "ttc.png", "velocities.png", "trajectory.png")


# -- helpers -----------------------------------------------------------------------------------
def _save(fig: Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, format="png")
    return path


def _method_color(m: str, i: int = 0) -> str:
    return METHOD_COLORS.get(m, _TRACE_COLORS[i % len(_TRACE_COLORS)])


def case_spans(t: np.ndarray, case: np.ndarray) -> list[tuple[float, float, int]]:
    """Contiguous (t_begin, t_end, case) spans of Case 1 and Case 2 (sample-and-hold).

    A span covering samples i..j ends at ``t[j + 1]`` (or ``t[j]`` at the end of the trace).
    """
    t = np.asarray(t, dtype=float)
    c = np.asarray(case)
    if c.size == 0:
        return []
    change = np.flatnonzero(np.diff(c) != 0) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [c.size]])
    out = []
    for i0, i1 in zip(starts, ends):
        k = int(c[i0])
        if k in CASE_COLORS:
            out.append((float(t[i0]), float(t[min(i1, t.size - 1)]), k))
    return out


def _shade_cases(ax, trace: RunTrace) -> bool:
    spans = case_spans(trace.t, trace.case)
    for t0, t1, k in spans:
        ax.axvspan(t0, t1, color=CASE_COLORS[k], alpha=CASE_ALPHA, lw=0, zorder=0)
    return bool(spans)


def _case_handles() -> list:
    return [
        Patch(color=CASE_COLORS[1], alpha=CASE_ALPHA + 0.1, label="Case 1"),
        Patch(color=CASE_COLORS[2], alpha=CASE_ALPHA + 0.1, label="Case 2"),
    ]


STARTUP_S = 1.0  # the device's start-up transient (force fade-in, observers settling)


def _legend(ax, shaded: bool, **kw) -> None:
    h, lab = ax.get_legend_handles_labels()
    if shaded:
        extra = _case_handles()
        h += extra
        lab += [p.get_label() for p in extra]
    if h:
        ax.legend(
            h,
            lab,
            fontsize=8,
            **{"loc": "lower right", "bbox_to_anchor": (1.0, 1.0), "ncol": len(h), "frameon": False, **kw},
        )  # above the axes, never over the data


def _run_title(trace: RunTrace, what: str) -> str:
    s = f"{what} — {trace.label}"
    if trace.meta.get("T_th") is not None:
        s += f" (T_th = {float(trace.meta['T_th']):g} s)"
    return s


def _time_axes(trace: RunTrace, nrows: int, height: float):
    fig = Figure(figsize=(8.0, height), layout="constrained")
    axs = fig.subplots(nrows, 1, sharex=True, squeeze=False)[:, 0]
    if len(trace):
        axs[-1].set_xlim(float(trace.t[0]), float(trace.t[-1]))
    axs[-1].set_xlabel("Time [s]")
    for ax in axs:
        ax.grid(True, lw=0.4, alpha=0.5)
    return fig, axs


# -- single run --------------------------------------------------------------------------------
def plot_forces(trace: RunTrace, path: str | Path, *, show_hand: bool = False) -> Path:
    """Fig. 9(a)/10(a): force commands f_cmd (solid) and responses f_op (RFOB estimate, dashed)
    for the translational (top) and angular (bottom) axes, with Case 1/2 shading."""
    fig, (a1, a2) = _time_axes(trace, 2, 5.5)
    fig.suptitle(_run_title(trace, "Force response"), fontsize=10)
    sh = False
    for ax, cmd, op, hand, name in (
        (a1, trace.f_cmd_v, trace.f_op_v, trace.f_hand_v, "v"),
        (a2, trace.f_cmd_omega, trace.f_op_omega, trace.f_hand_omega, "ω"),
    ):
        sh = _shade_cases(ax, trace)
        ax.plot(trace.t, cmd, color="tab:red", lw=1.2, label=f"command $f_{name}^{{cmd}}$")
        ax.plot(trace.t, op, color="black", lw=0.9, ls="--", label=f"response $\\hat f_{name}^{{op}}$ (RFOB)")
        if show_hand:
            ax.plot(trace.t, hand, color="tab:green", lw=0.8, alpha=0.7, label=f"hand $f_{name}^{{hand}}$")
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_ylim(*force_limits(trace.t, cmd, op))
    a1.set_ylabel("Translational force $f_v$ [N]")
    a2.set_ylabel("Angular force $f_\\omega$ [N]")
    _legend(a1, sh)
    _legend(a2, False)
    return _save(fig, path)


def force_limits(t: np.ndarray, cmd: np.ndarray, op: np.ndarray, *, skip_s: float = STARTUP_S) -> tuple[float, float]:
    """Force axis limits from the command and the 99th percentile of |response| after the first
    ``skip_s`` seconds (the device's start-up transient and single spikes do not set the axis;
    what lies beyond is clipped by the axes)."""
    late = np.asarray(t) >= (t[0] + skip_s if len(t) else 0.0)
    vals = [np.abs(cmd[np.isfinite(cmd)])]
    resp = np.abs(op[late & np.isfinite(op)])
    if resp.size:
        vals.append(np.array([np.percentile(resp, 99.0)]))
    top = max([1.0, *(float(v.max()) for v in vals if v.size)]) * 1.15
    return -top, top


def ttc_rows(ttc: np.ndarray, ttc_max: float = TTC_MAX_S) -> tuple[np.ndarray, np.ndarray]:
    """(finite, infinite) y-values of the TTC plot, NaN where the other one draws: a TTC above
    ``ttc_max`` or +inf (no collision predicted) goes to the "∞" row above the finite scale,
    every sample with a value (NaN: no TTC computed) is drawn in exactly one of the two."""
    ttc = np.asarray(ttc, dtype=float)
    beyond = ttc > ttc_max  # +inf included
    return np.where(beyond, np.nan, ttc), np.where(beyond, ttc_max * INF_ROW, np.nan)


INF_ROW = 1.06  # the "∞" row of the TTC plot, as a multiple of the finite scale's top


def plot_ttc(trace: RunTrace, path: str | Path, *, ttc_max: float = TTC_MAX_S) -> Path:
    """Fig. 10(b): TTC vs time on a 0..``ttc_max`` (14 s) scale; values above it, +inf
    included (no collision predicted), in a row labelled "∞" above the scale (:func:`ttc_rows`),
    not left out as a gap; dashed line at T_th; Case 1/2 shading."""
    fig, (ax,) = _time_axes(trace, 1, 3.4)
    fig.suptitle(_run_title(trace, "Time to collision"), fontsize=10)  # above the legend
    sh = _shade_cases(ax, trace)
    finite, inf = ttc_rows(trace.ttc, ttc_max)
    ax.plot(trace.t, finite, color="black", lw=1.0, label="$t_{ttc}^{res}$")
    ax.plot(
        trace.t,
        inf,
        color="0.35",
        lw=3.0,
        solid_capstyle="butt",
        label=f"∞ (no collision predicted) or > {ttc_max:g} s",
    )
    ax.axhline(ttc_max, color="0.5", lw=0.6)
    if trace.meta.get("T_th") is not None:
        ax.axhline(
            float(trace.meta["T_th"]),
            color="tab:red",
            ls="--",
            lw=1.0,
            label=f"$T_{{th}}$ = {float(trace.meta['T_th']):g} s",
        )
    ax.set_ylim(0.0, ttc_max * (2 * INF_ROW - 1))
    ticks = [v for v in range(0, int(ttc_max) + 1, 2)]
    ax.set_yticks([*ticks, ttc_max * INF_ROW], [*map(str, ticks), "∞"])
    ax.set_ylabel("TTC [s]")
    _legend(ax, sh)
    return _save(fig, path)


def plot_velocities(trace: RunTrace, path: str | Path, *, reversal_eps: float = 0.01) -> Path:
    """Fig. 9(b)/10(c): velocity commands (device, eq. 7–8) and robot responses, translational
    (top, reversals of v_cmd circled) and angular (bottom), with Case 1/2 shading."""
    fig, (a1, a2) = _time_axes(trace, 2, 5.5)
    fig.suptitle(_run_title(trace, "Velocity response"), fontsize=10)
    sh = _shade_cases(a1, trace)
    _shade_cases(a2, trace)
    a1.plot(trace.t, trace.v_cmd, color="tab:red", lw=1.1, label="command $v^{cmd}$")
    a1.plot(trace.t, trace.v, color="black", lw=0.9, ls="--", label="response $v^{res}$")
    ri = reversal_indices(trace.v_cmd, reversal_eps)
    if ri.size:
        a1.plot(trace.t[ri], trace.v_cmd[ri], "o", ms=8, mfc="none", mec="black", label="reversal ($v^{cmd}$ < 0)")
    a2.plot(trace.t, trace.omega_cmd, color="tab:red", lw=1.1, label="command $\\omega^{cmd}$")
    a2.plot(trace.t, trace.omega, color="black", lw=0.9, ls="--", label="response $\\omega^{res}$")
    for ax in (a1, a2):
        ax.axhline(0.0, color="0.5", lw=0.6)
    a1.set_ylabel("Translational velocity [m/s]")
    a2.set_ylabel("Angular velocity [rad/s]")
    _legend(a1, sh)
    _legend(a2, False)
    return _save(fig, path)


def _resolve_world(world):
    if world is None or hasattr(world, "segments"):
        return world
    from robot_sim.world import load_world

    return load_world(world)


def draw_world(ax, world) -> None:
    """Walls (black), boxes and circles (grey), movers' paths (orange, dashed), start line (green)
    and finish line (purple)."""
    if world is None:
        return
    segs = np.asarray(world.segments, dtype=float).reshape(-1, 4)
    if segs.size:
        ax.add_collection(LineCollection(segs.reshape(-1, 2, 2), colors="black", lw=1.4, zorder=2))
    from robot_sim.world import box_segments

    for cx, cy, sx, sy, yaw in np.asarray(getattr(world, "boxes", np.zeros((0, 5)))).reshape(-1, 5):
        corners = box_segments(cx, cy, sx, sy, yaw)[:, :2]
        ax.add_patch(Polygon(corners, closed=True, fc="0.75", ec="black", lw=1.0, zorder=1))
    for cx, cy, r in np.asarray(world.circles, dtype=float).reshape(-1, 3):
        ax.add_patch(Circle((cx, cy), r, fc="0.75", ec="black", lw=1.0, zorder=1))
    for i, m in enumerate(getattr(world, "movers", ())):  # where people and carts walk (robot_sim.movers)
        path = np.vstack([m.waypoints, m.waypoints[:1]]) if m.mode == "loop" else np.asarray(m.waypoints)
        ax.plot(*path.T, color="tab:orange", lw=1.0, ls="--", zorder=2, label="mover paths" if i == 0 else None)
    sl = np.asarray(world.start_line, dtype=float)
    fl = np.asarray(world.finish_line, dtype=float)
    ax.plot(sl[:, 0], sl[:, 1], color="tab:green", lw=3, zorder=3, label="start line")
    ax.plot(fl[:, 0], fl[:, 1], color="tab:purple", lw=3, zorder=3, label="finish line")


def plot_trajectories(
    traces: Sequence[RunTrace] | RunTrace,
    world,
    path: str | Path,
    *,
    title: str | None = None,
    labels: Sequence[str] | None = None,
    reversal_eps: float = 0.01,
) -> Path:
    """Fig. 11: trajectories (x, y) of several runs over the map.

    ``world`` is a :class:`robot_sim.world.World`, a name/path for ``load_world``, or None (no
    map).  Reversal points (where v_cmd fell below −eps, hysteresis rule of the metrics) are
    black open circles; collision onsets (rising edges of ``collided``) red crosses.  Labels
    default to the method when all runs share one subject, to ``"subject X"`` when they share
    one method, else ``"subject X, method"``.
    """
    if isinstance(traces, RunTrace):
        traces = [traces]
    traces = list(traces)
    world = _resolve_world(world)
    fig = Figure(figsize=(10.0, 6.4), layout="constrained")
    ax = fig.subplots()
    draw_world(ax, world)
    one_subject = len({tr.subject for tr in traces}) == 1
    one_method = len({tr.method for tr in traces}) == 1
    rev_done = col_done = False
    xs, ys = [], []
    for i, tr in enumerate(traces):
        lab = (
            labels[i]
            if labels is not None
            else (
                tr.method + (f" ({tr.meta['latency_ms']:g} ms)" if tr.meta.get("latency_ms") is not None else "")
                if one_subject
                else f"subject {tr.subject}"
                if one_method
                else tr.label
            )
        )
        color = (
            _method_color(tr.method, i) if one_subject and len(traces) <= 3 else _TRACE_COLORS[i % len(_TRACE_COLORS)]
        )
        ax.plot(tr.x, tr.y, color=color, lw=1.3, zorder=4, label=lab)
        xs.append(np.asarray(tr.x))
        ys.append(np.asarray(tr.y))
        ri = reversal_indices(tr.v_cmd, reversal_eps)
        if ri.size:
            ax.plot(
                tr.x[ri],
                tr.y[ri],
                "o",
                ms=11,
                mfc="none",
                mec="black",
                mew=1.6,
                zorder=6,
                label=None if rev_done else "reversal ($v^{cmd}$ < 0)",
            )
            rev_done = True
        ci = rising_edges(tr.collided)
        if ci.size:
            ax.plot(
                tr.x[ci],
                tr.y[ci],
                "x",
                ms=10,
                mew=2.2,
                color="crimson",
                zorder=7,
                label=None if col_done else "collision onset",
            )
            col_done = True
    lo = [np.nanmin(a) for a in xs if a.size], [np.nanmin(a) for a in ys if a.size]
    hi = [np.nanmax(a) for a in xs if a.size], [np.nanmax(a) for a in ys if a.size]
    xmin, xmax = min(lo[0], default=0.0), max(hi[0], default=1.0)
    ymin, ymax = min(lo[1], default=0.0), max(hi[1], default=1.0)
    if world is not None and (len(world.segments) or len(world.circles)):
        bx0, by0, bx1, by1 = world.bounds()
        xmin, ymin, xmax, ymax = min(xmin, bx0), min(ymin, by0), max(xmax, bx1), max(ymax, by1)
    m = 0.05 * max(xmax - xmin, ymax - ymin, 1e-3)
    ax.set_xlim(xmin - m, xmax + m)
    ax.set_ylim(ymin - m, ymax + m)
    ax.set_aspect("equal")
    # size the figure to the map's aspect so the equal-aspect box fills it (legend on the right)
    ratio = (ymax - ymin + 2 * m) / (xmax - xmin + 2 * m)
    fig.set_size_inches(min(max(5.4 / ratio, 3.0), 9.0) + 3.4, 6.4)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title is None:
        if one_subject and traces:
            title = f"Trajectories — subject {traces[0].subject}"
        elif one_method and traces:
            title = f"Trajectories — {traces[0].method} method"
        else:
            title = "Trajectories"
        if world is not None and getattr(world, "name", ""):
            title += f" ({world.name})"
    ax.set_title(title, fontsize=10)
    ax.grid(True, lw=0.3, alpha=0.4)
    h, lab = ax.get_legend_handles_labels()
    rank = {"start line": 3, "finish line": 4, "reversal ($v^{cmd}$ < 0)": 1, "collision onset": 2}
    order = sorted(range(len(lab)), key=lambda i: (rank.get(lab[i], 0), i))
    ax.legend(
        [h[i] for i in order],
        [lab[i] for i in order],
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        borderaxespad=0.0,
        fontsize=8,
    )
    return _save(fig, path)


def plot_run(trace: RunTrace, world, out_dir: str | Path, *, reversal_eps: float = 0.01) -> list[Path]:
    """All single-run figures in ``out_dir``: ``forces.png``, ``ttc.png``, ``velocities.png``,
    ``trajectory.png``.  ``world`` may be None, in which case ``load_world(meta["world"])`` is
    tried and the trajectory is drawn without a map if that fails."""
    out = Path(out_dir)
    if world is None:
        try:
            world = _resolve_world(trace.meta.get("world"))
        except (FileNotFoundError, ValueError, TypeError):
            world = None
    return [
        plot_forces(trace, out / RUN_FILES[0]),
        plot_ttc(trace, out / RUN_FILES[1]),
        plot_velocities(trace, out / RUN_FILES[2], reversal_eps=reversal_eps),
        plot_trajectories([trace], world, out / RUN_FILES[3], reversal_eps=reversal_eps),
    ]


# -- experiment --------------------------------------------------------------------------------
def _mean_sd(vals: Iterable[float]) -> tuple[float, float, int]:
    f = np.array([v for v in vals if math.isfinite(v)], dtype=float)
    if f.size == 0:
        return math.nan, math.nan, 0
    return float(f.mean()), (float(f.std(ddof=1)) if f.size > 1 else 0.0), int(f.size)


def test_ran(res: Mapping) -> bool:
    """Whether a paired test was run (a bracket is drawn only then): n >= 2 and not every
    difference zero (p = 1 by convention is no test)."""
    return res["n"] >= 2 and any(d != 0 for d in res["diffs"])


def plot_per_subject(
    rows: Sequence[Mapping],
    metric: str,
    path: str | Path,
    ylabel: str | None = None,
    *,
    tests: Mapping[str, Mapping] | None = None,
    methods: Sequence[str] | None = None,
    a: str = "proposed",
    b: str = "conventional",
    title: str | None = None,
    exclude_subjects: Iterable[str] = (),
) -> Path:
    """Fig. 12/13: bars per subject (one per method; repeated runs averaged; a missing value —
    e.g. an unfinished run's time — is marked "n/a"), and mean ± sd (over subjects) per method
    on the right.  A bracket between methods ``a`` and ``b`` carries "*" when
    ``tests[metric]["significant"]`` (p < 0.05), else "n.s."; the tests are computed with
    :func:`~daemon.report.stats.paired_tests` when ``tests`` is None or lacks the metric.
    ``exclude_subjects`` is passed to that computation only (all subjects are drawn)."""
    rows = list(rows)
    methods = list(methods) if methods is not None else method_order(r["method"] for r in rows)
    subjects = sorted({str(r["subject"]) for r in rows})
    if tests is None or metric not in tests:
        tests = paired_tests(rows, [metric], a, b, exclude_subjects=exclude_subjects)
    res = tests[metric]
    vals = {m: per_subject_values(rows, metric, m) for m in methods}
    ylabel = ylabel or METRIC_LABELS.get(metric, metric)

    fig = Figure(figsize=(9.0, 4.0), layout="constrained")
    gs = fig.add_gridspec(1, 2, width_ratios=[max(len(subjects), 1), max(1.3 * len(methods), 2.4)])
    ax = fig.add_subplot(gs[0, 0])
    axm = fig.add_subplot(gs[0, 1], sharey=ax)
    k = max(len(methods), 1)
    width = 0.8 / k
    x = np.arange(len(subjects), dtype=float)
    for j, m in enumerate(methods):
        hs = np.array([vals[m].get(s, math.nan) for s in subjects], dtype=float)
        pos = x - 0.4 + width * (j + 0.5)
        ok = np.isfinite(hs)
        ax.bar(pos[ok], hs[ok], width=width * 0.95, color=_method_color(m, j), label=m, edgecolor="black", lw=0.5)
        for p_, s in zip(pos[~ok], np.array(subjects)[~ok]):
            if s in vals[m]:
                ax.annotate(
                    "n/a",
                    xy=(p_, 0),
                    xytext=(0, 3),
                    textcoords="offset points",
                    rotation=90,
                    ha="center",
                    va="bottom",
                    fontsize=8,
                    color="0.3",
                )
    ax.set_xticks(x, subjects)
    ax.set_xlabel("Subject")
    ax.set_ylabel(ylabel)
    ax.legend(
        fontsize=8, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=len(methods), frameon=False
    )  # above the data
    ax.grid(True, axis="y", lw=0.4, alpha=0.5)

    top = 0.0
    for j, m in enumerate(methods):
        mu, sd, n = _mean_sd(vals[m].values())
        if n:
            axm.bar(j, mu, yerr=sd, capsize=5, width=0.6, color=_method_color(m, j), edgecolor="black", lw=0.5)
            top = max(top, mu + sd)
    for v in vals.values():
        f = [u for u in v.values() if math.isfinite(u)]
        top = max([top, *f])
    axm.set_xticks(range(len(methods)), methods, rotation=30, ha="right", rotation_mode="anchor")
    axm.set_title("mean ± sd", fontsize=9)
    axm.tick_params(labelleft=False)
    axm.grid(True, axis="y", lw=0.4, alpha=0.5)
    if a in methods and b in methods and test_ran(res):
        i, jj = methods.index(a), methods.index(b)
        h = top * 1.08 if top > 0 else 1.0
        axm.plot([i, i, jj, jj], [h * 0.97, h, h, h * 0.97], color="black", lw=1)
        p = res["p"]
        p_txt = "p < 0.001" if p < 0.001 else f"p = {p:.3g}"
        txt = ("*" if res["significant"] else "n.s.") + (f"\n{p_txt}" if math.isfinite(p) else "")
        axm.text((i + jj) / 2, h, txt, ha="center", va="bottom", fontsize=8 if res["significant"] else 7)
        ax.set_ylim(top=h * 1.3 if h > 0 else 1.0)
    ax.set_ylim(bottom=0.0 if all(u >= 0 for v in vals.values() for u in v.values() if math.isfinite(u)) else None)
    fig.suptitle(
        title or f"{METRIC_LABELS.get(metric, metric)} per subject ({a} vs {b}: Wilcoxon, n = {res['n']})", fontsize=10
    )
    return _save(fig, path)


def _pick(traces: Sequence[RunTrace], subject: str, method: str) -> RunTrace | None:
    c = [tr for tr in traces if tr.subject == subject and tr.method == method]
    c.sort(key=lambda tr: (float(tr.meta.get("latency_ms") or 0.0), int(tr.meta.get("seed", 0))))
    return c[0] if c else None


def plot_experiment(
    rows: Sequence[Mapping] | None,
    traces: Sequence[RunTrace],
    world,
    tests,
    out_dir: str | Path,
    *,
    subject: str = "B",
    a: str = "proposed",
    b: str = "conventional",
    reversal_eps: float = 0.01,
) -> list[Path]:
    """The Fig. 9–13 set of an experiment in ``out_dir``; returns the files written.

    The example subject is ``subject`` (default B, as in the paper) if it has traces for both
    ``a`` and ``b``; otherwise the first subject (sorted) that has both; otherwise the first
    subject with any trace.  With several traces of that subject and method, the one with the
    lowest (latency, seed) is used.  ``rows=None`` computes them from ``traces``; ``tests=None``
    (or a dict lacking a metric) computes the paired tests.  Files (``{a}``/``{b}`` are the
    method names, by default proposed/conventional; figures lacking data are skipped):

    - ``fig09_{b}_forces.png``, ``fig09_{b}_velocities.png`` — Fig. 9(a), (b)
    - ``fig10_{a}_forces.png``, ``fig10_{a}_ttc.png``, ``fig10_{a}_velocities.png`` — Fig. 10(a)–(c)
    - ``fig11a_{b}_trajectories.png`` (all subjects, method b), ``fig11b_{a}_trajectories.png``
      (all subjects, method a), ``fig11c_subject{S}_trajectories.png`` (subject S, every
      method) — Fig. 11(a)–(c)
    - ``fig12_reversals_per_subject.png`` — Fig. 12 (``reversals_cmd``)
    - ``fig13_time_per_subject.png`` — Fig. 13 (``time_s``)
    """
    out = Path(out_dir)
    traces = list(traces)
    rows = experiment_rows(traces, reversal_eps=reversal_eps) if rows is None else list(rows)
    world = _resolve_world(world)
    subjects = sorted({tr.subject for tr in traces})
    both = [s for s in subjects if _pick(traces, s, a) and _pick(traces, s, b)]
    subj = subject if subject in both else (both[0] if both else (subjects[0] if subjects else subject))
    written: list[Path] = []
    tb, ta = _pick(traces, subj, b), _pick(traces, subj, a)
    if tb is not None:
        written.append(plot_forces(tb, out / f"fig09_{b}_forces.png"))
        written.append(plot_velocities(tb, out / f"fig09_{b}_velocities.png", reversal_eps=reversal_eps))
    if ta is not None:
        written.append(plot_forces(ta, out / f"fig10_{a}_forces.png"))
        written.append(plot_ttc(ta, out / f"fig10_{a}_ttc.png"))
        written.append(plot_velocities(ta, out / f"fig10_{a}_velocities.png", reversal_eps=reversal_eps))
    for tag, m in (("fig11a", b), ("fig11b", a)):
        sel = [t for t in (_pick(traces, s, m) for s in subjects) if t is not None]
        if sel:
            written.append(
                plot_trajectories(
                    sel,
                    world,
                    out / f"{tag}_{m}_trajectories.png",
                    title=f"Trajectories — {m} method, all subjects",
                    reversal_eps=reversal_eps,
                )
            )
    methods = method_order(tr.method for tr in traces if tr.subject == subj)
    sel = [t for t in (_pick(traces, subj, m) for m in methods) if t is not None]
    if sel:
        written.append(
            plot_trajectories(sel, world, out / f"fig11c_subject{subj}_trajectories.png", reversal_eps=reversal_eps)
        )
    if rows:
        written.append(
            plot_per_subject(
                rows,
                "reversals_cmd",
                out / "fig12_reversals_per_subject.png",
                "Number of times $v^{cmd}$ < 0 [-]",
                tests=tests,
                a=a,
                b=b,
                title="Number of times the translational velocity fell below 0 m/s",
            )
        )
        written.append(
            plot_per_subject(
                rows,
                "time_s",
                out / "fig13_time_per_subject.png",
                "Time from start to finish [s]",
                tests=tests,
                a=a,
                b=b,
                title="Time from start to finish",
            )
        )
    return written


SWEEP_PANELS = (
    ("collisions", "Contact onsets per run [-]", True),
    ("collided_pct", "Runs with a collision [%]", False),
    ("reversals_cmd", "Reversals of $v^{cmd}$ [-]", True),
    ("time_censored_s", "Time start→finish [s]\n(unfinished: the limit)", True),
)


def _latency(r: Mapping) -> float:
    v = r.get("latency_ms")
    return 0.0 if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def sweep_curve(rows: Sequence[Mapping], method: str, compensation: bool, metric: str):
    """(delays, mean, sd) of ``metric`` over subjects for one method and compensation setting
    (a subject's repeated runs averaged first; sd NaN where no value is finite).  At 0 ms the
    compensated curve starts from the uncompensated runs when it has none of its own (the
    experiment does not repeat them: the prediction horizon is 0 s there)."""
    lats = sorted({_latency(r) for r in rows if r["method"] == method})
    mu, sd = [], []
    for L in lats:
        sub = [r for r in rows if _latency(r) == L and r["method"] == method]
        own = [r for r in sub if bool(r.get("compensation")) == compensation]
        a_, s_, n = _mean_sd(per_subject_values(own or (sub if L == 0 else []), metric, method).values())
        mu.append(a_)
        sd.append(s_ if n else math.nan)
    return lats, np.array(mu), np.array(sd)


def plot_sweep(rows: Sequence[Mapping], out_path: str | Path, *, methods: Sequence[str] | None = None) -> Path:
    """Latency sweep, 2×2 against the added delay ``latency_ms`` (missing/None = 0 ms): contact
    onsets per run, runs with a collision (%), reversals of v_cmd and time start→finish (an
    unfinished run at its limit).  One line per method and compensation setting (on: open
    squares), :func:`sweep_curve` with ± sd error bars (none for the percentage); a method run
    at one delay only (the no-assist arm: no delayed link) is a dotted horizontal reference.
    One legend below the panels, never over the data."""
    rows = [dict(r, collided_pct=100.0 * (float(r["collisions"]) > 0)) for r in rows]
    methods = list(methods) if methods is not None else method_order(r["method"] for r in rows)
    comps = sorted({bool(r.get("compensation")) for r in rows})
    lats_all = sorted({_latency(r) for r in rows})

    def arms_of(m):
        return [c for c in comps if any(r["method"] == m and bool(r.get("compensation")) == c for r in rows)]

    arms = [(m, c) for m in methods for c in arms_of(m)]
    flat = {m for m in methods if len({_latency(r) for r in rows if r["method"] == m}) == 1 < len(lats_all)}

    def label(m, c):
        if m in flat:
            return f"{m} (no delayed link: its {lats_all[0]:g} ms runs)"
        return m if len(comps) == 1 else f"{m}, compensation {'on' if c else 'off'}"

    def style(m, c):
        if m in flat:
            return {"color": _method_color(m, methods.index(m)), "ls": ":", "lw": 1.6}
        j = methods.index(m)
        return {"color": _method_color(m, j), "marker": "s" if c else "o", "mfc": "white" if c else None, "ms": 4}

    fig = Figure(figsize=(9.0, 6.5), layout="constrained")
    axs = fig.subplots(2, 2, sharex=True).ravel()
    curves = [a for a in arms if a[0] not in flat]
    dodge = 0.012 * (max(lats_all) - min(lats_all) or 1.0)  # side by side: error bars apart
    for ax, (metric, ylabel, bars) in zip(axs, SWEEP_PANELS):
        drawn = False
        for m, c in arms:
            lats, mu, sd = sweep_curve(rows, m, c, metric)
            if (m, c) in curves:
                lats = np.asarray(lats) + dodge * (curves.index((m, c)) - (len(curves) - 1) / 2)
            drawn |= bool(np.isfinite(mu).any())
            if m in flat:
                if np.isfinite(mu[0]):
                    ax.axhline(mu[0], **style(m, c))
            else:
                ax.errorbar(lats, mu, yerr=sd if bars else None, capsize=3, **style(m, c))
        if not drawn:
            ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", va="center", fontsize=9, color="0.4")
        ax.set_ylabel(ylabel)
        ax.grid(True, lw=0.4, alpha=0.5)
    handles = [Line2D([], [], label=label(m, c), **style(m, c)) for m, c in arms]
    fig.legend(handles=handles, fontsize=7, loc="outside lower center", ncol=min(len(handles), 3), frameon=False)
    for ax in axs[2:]:
        ax.set_xlabel("Added one-way delay on scan and force [ms]")
        ax.set_xticks(lats_all)
    n_subj = len({str(r.get("subject")) for r in rows})
    fig.suptitle(f"Latency sweep (mean ± sd over {n_subj} subjects)", fontsize=10)
    return _save(fig, out_path)
