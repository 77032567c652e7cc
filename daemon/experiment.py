"""``ttc-assist experiment``: simulated subjects × assist methods in virtual time.

Every run is the same node code as the real processes, in :class:`daemon.virtual.VirtualSystem`:
one subject preset (device_sim.subjects) drives one lap of the course with one method, from the
start pose until the finish line is crossed after the start line (or a time limit).  The run is
recorded at 100 Hz into a :class:`daemon.report.trace.RunTrace` (clearance at 10 Hz), its metrics
computed, and the set written as CSV, a Markdown summary with paired tests, and the Fig. 9–13
figures.  Runs are independent and deterministic (seeded), so they are spread over the machine's
cores with a process pool.
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from daemon import config as config_mod
from device_sim.subjects import subject, subject_overrides

RECORD_PERIOD_S = 0.01
CLEARANCE_PERIOD_S = 0.1  # clearance is a full footprint-vs-world distance: sampled at 10 Hz
TIME_LIMIT_S = 240.0
# The sweep's delay: one-way on the two links of the assist's loop, scan -> assist and force ->
# device.  The no-assist arm has neither in its loop (its subject sees the world through its own
# video latency, device_sim.perception), so it runs once, as the reference of every delay.
SWEEP_LINKS = ("robot/scan", "assist/force")
UNDELAYED = ("none",)
PAIRS = (("proposed", "conventional"), ("proposed", "none"), ("conventional", "none"))
NOT_TESTED = ("n_samples", "duration_s", "t_start_s", "t_finish_s", "collision_events", "path_xy_m")


@dataclass(frozen=True)
class RunSpec:
    subject: str
    method: str
    seed: int = 0  # added to the subject's seeds; a different seed is a different run
    latency_ms: float = 0.0
    compensation: bool | None = None  # None: as configured
    time_limit_s: float = TIME_LIMIT_S

    def overrides(self) -> list[str]:
        seed = (subject(self.subject)["seed"] + self.seed) % (2**31 - 1)
        out = [
            *subject_overrides(self.subject),
            f"assist.method={self.method}",
            f"operator.seed={seed}",
            f"lrf.seed={seed}",
        ]
        if self.latency_ms:
            out += [f"latency.{link}.delay_ms={self.latency_ms}" for link in SWEEP_LINKS]
        if self.compensation is not None:
            out.append(f"assist.latency_compensation={'true' if self.compensation else 'false'}")
        if self.compensation:  # the force link's delay is known to whoever sets the sweep
            out.append(f"assist.force_delay_ms={self.latency_ms}")
        return out


def sweep_specs(methods, subjects, delays, comps, seed: int, time_limit_s: float) -> list[RunSpec]:
    """Every (delay, compensation, method, subject) run but those that would repeat another:
    an UNDELAYED method runs only at the first delay without compensation (no swept link in its
    loop), and compensation is not run at 0 ms (in virtual time the scan then arrives with age 0
    and the force link has no delay: the prediction horizon is 0 s)."""
    return [
        RunSpec(s, m, seed, d, c, time_limit_s)
        for i, d in enumerate(delays)
        for c in comps
        for m in methods
        if (m not in UNDELAYED or (i == 0 and not c)) and not (c and d == 0)
        for s in subjects
    ]


def finished(system) -> bool:
    crossed = system.robot.crossed
    return crossed["start_line"] > 0 and crossed["finish_line"] > 0


def events_from(data: dict) -> list[dict]:
    """Robot events from the recorded counters: the first sample after each increment."""
    events = []
    for name, kind in (("start_line", "start_line"), ("finish_line", "finish_line"), ("collisions", "collision")):
        counts = data[name]
        for i in np.flatnonzero(np.diff(counts, prepend=0.0) > 0):
            events.append({"t": float(data["t"][i]), "kind": kind, "x": float(data["x"][i]), "y": float(data["y"][i])})
    return sorted(events, key=lambda e: e["t"])


def simulate(spec: RunSpec, config_path: str | None = None, base_overrides: tuple = (), record_dir: str | None = None):
    """One run in virtual time -> RunTrace (and, with ``record_dir``, an MCAP of the run)."""
    from daemon.report.trace import RunTrace
    from daemon.virtual import VirtualSystem
    from robot_sim.collision import clearance

    cfg = config_mod.load(config_path, [*base_overrides, *spec.overrides()])
    system = VirtualSystem(cfg, seed=spec.seed)
    op = system.device.operator
    rec = system.recorder(
        RECORD_PERIOD_S,
        extra={  # the subject's own counts (simulation truth)
            "pullbacks": lambda s: float(op.backoffs),
            "stuck_pullbacks": lambda s: float(op.stuck_backoffs),
        },
    )
    r = cfg.robot
    clear_t, clear_v = [], []

    def sample_clearance(s):
        clear_t.append(s.t_s)
        clear_v.append(clearance(s.robot.world, s.robot.state_xy.pose, r.D, r.length))

    system.on_sample(CLEARANCE_PERIOD_S, sample_clearance)
    mcap = None
    if record_dir:
        from daemon.viz.record import record_virtual_run

        name = f"{spec.subject}_{spec.method}_{spec.latency_ms:g}ms{'_comp' if spec.compensation else ''}.mcap"
        mcap = record_virtual_run(
            system,
            Path(record_dir) / name,
            metadata={"subject": spec.subject, "method": spec.method, "latency_ms": spec.latency_ms},
        )
    result = system.run(spec.time_limit_s, stop=finished)
    data = rec.data()
    system.close()
    if mcap is not None:
        mcap.close()  # after close(): the safe-stop messages are in the file too
    t = data["t"]
    clear = np.full(t.shape, np.nan)
    idx = np.clip(np.searchsorted(t, np.asarray(clear_t) - 1e-9), 0, max(len(t) - 1, 0))
    clear[idx] = clear_v
    columns = {**data, "collided": data["in_contact"] > 0.5, "clearance": clear, "case": data["case"].astype(int)}
    meta = {
        "subject": spec.subject,
        "method": spec.method,
        "world": cfg.robot.world,
        "T_th": cfg.proposed.T_th,
        "seed": spec.seed,
        "latency_ms": spec.latency_ms,
        "time_limit_s": spec.time_limit_s,
        "compensation": cfg.assist.latency_compensation if hasattr(cfg.assist, "latency_compensation") else False,
        "sim_s": result.simulated_s,
        "wall_s": result.wall_s,
    }
    extra = {k: data[k] for k in ("pullbacks", "stuck_pullbacks")}
    return RunTrace.from_columns(meta, columns, events_from(data), extra)


def _simulate_star(args):
    return simulate(*args)


def run_all(
    specs: list[RunSpec],
    config_path,
    base_overrides,
    *,
    workers: int,
    record_dir=None,
    progress=sys.stderr,
    executor: str | None = None,
    address: str | None = None,
):
    """Run every spec on ``executor`` (daemon/executor.py; default: the process pool when
    workers > 1, else in-process); returns the traces in spec order."""
    from daemon import executor as executor_mod

    jobs = [(s, config_path, tuple(base_overrides), record_dir) for s in specs]
    kind = executor or ("serial" if workers <= 1 else "pool")
    with executor_mod.make(kind, workers, address) as ex:
        return list(_progress(ex.map(_simulate_star, jobs), len(jobs), progress))


def _progress(traces, n: int, progress):
    """Print one progress line per finished run while passing the traces on."""
    from daemon.report.metrics import run_metrics

    t0 = time.monotonic()
    for k, trace in enumerate(traces, 1):
        m = run_metrics(trace)
        done = "completed in {:.1f} s".format(m["time_s"]) if m["completed"] else "NOT completed"
        bar = "#" * int(30 * k / n)
        print(
            f"\r[{bar:<30}] {k}/{n} subject {trace.subject} {trace.method:<12} "
            f"{'+%g ms ' % trace.meta['latency_ms'] if trace.meta['latency_ms'] else ''}{done}, "
            f"{m['collisions']} collisions, {m['reversals_cmd']} reversals  ({time.monotonic() - t0:.0f} s)",
            file=progress,
            flush=True,
        )
        yield trace


def run_experiment(
    config,
    config_path,
    base_overrides,
    *,
    methods,
    subjects,
    out_dir: Path,
    seed: int = 0,
    sweep: list[float] | None = None,
    compare_compensation: bool = False,
    workers: int | None = None,
    executor: str | None = None,
    address: str | None = None,
    save_traces: bool = True,
    time_limit_s: float = TIME_LIMIT_S,
    record: bool = False,
    progress=sys.stderr,
) -> dict:
    from daemon.report import figures, stats, tables
    from daemon.report.metrics import METRIC_KEYS, run_metrics
    from robot_sim.world import load_world

    out_dir.mkdir(parents=True, exist_ok=True)
    delays = sweep if sweep else [0.0]
    comps = [False, True] if compare_compensation else [None]
    specs = sweep_specs(methods, subjects, delays, comps, seed, time_limit_s)
    workers = workers or min(os.cpu_count() or 1, 2 if len(specs) > 1 else 1)
    traces = run_all(
        specs,
        config_path,
        base_overrides,
        workers=workers,
        record_dir=str(out_dir / "mcap") if record else None,
        progress=progress,
        executor=executor,
        address=address,
    )
    rows = [run_metrics(tr) for tr in traces]
    for row, tr in zip(rows, traces):
        row["compensation"] = tr.meta["compensation"]
    if save_traces:
        for tr in traces:
            tr.to_npz(
                out_dir / "runs" / f"{tr.subject}_{tr.method}_{tr.meta['latency_ms']:g}ms"
                f"{'_comp' if tr.meta['compensation'] else ''}.npz"
            )
    tables.metrics_csv(rows, out_dir / "metrics.csv")
    world = load_world(config.robot.world)
    written = [out_dir / "metrics.csv"]
    base_rows = [r for r, tr in zip(rows, traces) if tr.meta["latency_ms"] == delays[0] and not tr.meta["compensation"]]
    base_traces = [tr for tr in traces if tr.meta["latency_ms"] == delays[0] and not tr.meta["compensation"]]
    keys = [k for k in METRIC_KEYS if k in base_rows[0] and k not in NOT_TESTED]
    pairs = [(a, b) for a, b in PAIRS if a in methods and b in methods]
    all_tests = {f"{a} vs {b}": stats.paired_tests(base_rows, keys, a, b) for a, b in pairs}
    tests = all_tests.get("proposed vs conventional", next(iter(all_tests.values()), {}))
    md = tables.summary_markdown(base_rows, tests or None)
    md += "\n" + arms_markdown(base_rows, all_tests)
    if sweep:
        md += "\n\n" + sweep_markdown(rows)
        written.append(figures.plot_sweep(rows, out_dir / "sweep.png"))
    (out_dir / "summary.md").write_text(md)
    written.append(out_dir / "summary.md")
    written += figures.plot_experiment(base_rows, base_traces, world, tests or None, out_dir)
    return {"rows": rows, "tests": tests, "all_tests": all_tests, "written": written, "traces": traces}


def arms_markdown(rows: list[dict], all_tests: dict) -> str:
    """Per method: runs, completed, runs with a collision; then every further pair's tests and
    what the population size can detect."""
    from daemon.report import stats, tables

    lines = [
        "## Arms",
        "",
        "| method | runs | completed | runs with a collision | collisions (total) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for m in tables.method_order(r["method"] for r in rows):
        sel = [r for r in rows if r["method"] == m]
        lines.append(
            f"| {m} | {len(sel)} | {sum(bool(r['completed']) for r in sel)} | "
            f"{sum(r['collisions'] > 0 for r in sel)} | {sum(r['collisions'] for r in sel)} |"
        )
    n = len({r["subject"] for r in rows})
    lines += ["", f"Power: {stats.power_note(n)}.", ""]
    for name, tests in all_tests.items():
        if name != "proposed vs conventional":
            lines += [f"## Paired tests: {name} (per subject)", "", tables.significance_table(tests), ""]
    return "\n".join(lines)


def _condition(r: dict) -> tuple[float, str, bool]:
    return (float(r.get("latency_ms") or 0.0), r["method"], bool(r.get("compensation")))


def sweep_markdown(rows: list[dict]) -> str:
    """One row per condition (method, delay, compensation) over its subjects, then the paired
    differences of :func:`sweep_tests`.  Time is right-censored: an unfinished run counts from
    the start line up to its time limit (``time_censored_s``), and how many did is said."""
    from daemon.report import tables

    order = tables.method_order(r["method"] for r in rows)
    conds = sorted({_condition(r) for r in rows}, key=lambda k: (order.index(k[1]), k[0], k[2]))
    lines = [
        "## Latency sweep (one-way delay added on robot/scan and assist/force)",
        "",
        "Time: start line to finish line; an unfinished run counts up to its time limit (a lower"
        " bound), and the cell says how many did. "
        + ", ".join(UNDELAYED)
        + ": neither delayed link is in its loop; run once.",
        "",
        "| method | delay (ms) | compensation | runs | completed | runs with a collision | contact onsets"
        " (mean ± sd) | reversals of v_cmd (mean ± sd) | time (s, mean ± sd) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for d, m, c in conds:
        sel = [r for r in rows if _condition(r) == (d, m, c)]
        unfinished = sum(not r["completed"] for r in sel)
        col = lambda k: np.array([float(r[k]) for r in sel])  # noqa: E731
        time_cell = tables.fmt_pm(np.mean(col("time_censored_s")), _sd(col("time_censored_s")))
        lines.append(
            f"| {m} | {'any' if m in UNDELAYED else f'{d:g}'} | {'–' if m in UNDELAYED else 'on' if c else 'off'} | "
            f"{len(sel)} | {len(sel) - unfinished} | {sum(r['collisions'] > 0 for r in sel)} | "
            f"{tables.fmt_pm(np.mean(col('collisions')), _sd(col('collisions')))} | "
            f"{tables.fmt_pm(np.mean(col('reversals_cmd')), _sd(col('reversals_cmd')))} | "
            f"{time_cell}{f' ({unfinished} at the limit)' if unfinished else ''} |"
        )
    tests = sweep_tests(rows)
    if tests:
        lines += [
            "",
            "Paired by subject: mean difference [bootstrap 95 % interval], Wilcoxon signed-rank p.",
            "",
            "| method | comparison | n | contact onsets | p | reversals of v_cmd | p |"
            " time (s, unfinished at the limit) | p |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for (m, what), res in tests.items():
            cells = [f"{_diff_cell(res[k])} | {tables.fmt_p(res[k]['p'])}" for k in SWEEP_TESTED]
            lines.append(f"| {m} | {what} | {res['collisions']['n']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _sd(x: np.ndarray) -> float:
    return float(np.std(x, ddof=1)) if x.size > 1 else math.nan


def _diff_cell(res: dict) -> str:
    if not math.isfinite(res["mean_diff"]):
        return "–"
    ci = f" [{res['ci_low']:+.2f}, {res['ci_high']:+.2f}]" if math.isfinite(res["ci_low"]) else ""
    return f"{res['mean_diff']:+.2f}{ci}"


SWEEP_TESTED = ("collisions", "reversals_cmd", "time_censored_s")


def sweep_tests(rows: list[dict], keys=SWEEP_TESTED) -> dict:
    """``{(method, comparison): {metric: paired_test}}`` for every delayed method: each delay
    against the first delay (both without compensation), and compensation on against off at
    the same delay; pairs by subject."""
    from daemon.report.stats import paired_test, per_subject_values

    conds = {_condition(r) for r in rows}
    delays = sorted({d for d, _, _ in conds})
    out = {}

    def values(cond, key):
        return per_subject_values([r for r in rows if _condition(r) == cond], key, cond[1])

    for m in sorted({m for _, m, _ in conds} - set(UNDELAYED)):
        pairs = [((d, m, False), (delays[0], m, False), f"{d:g} vs {delays[0]:g} ms") for d in delays[1:]]
        pairs += [((d, m, True), (d, m, False), f"compensation on vs off at {d:g} ms") for d in delays]
        for a, b, what in pairs:
            if a in conds and b in conds:
                out[(m, what)] = {k: paired_test(values(a, k), values(b, k), metric=k, a=what, b="") for k in keys}
    return out
