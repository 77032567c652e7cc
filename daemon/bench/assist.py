"""Benchmark section "assist step": one proposed-assist step per LRF scan, and its N x M scaling.

What is measured.  :meth:`daemon.assist.ProposedAssist.step` -- the TTC of the current motion,
the TTC of the N candidate arcs, the Case 0/1/2 logic with
hysteresis, the eq. 31-33 targets, saturation at f_max and the exact first-order LPF -- once per
scan, as the assist node calls it, with the configured defaults (N = 21) on realistic scans: the
LRF emulator's 270 deg / 0.25 deg scans (M = 1081 beams, no-return beams dropped like the node)
of the shipped course world and of a dead end built here, along short seeded drives (40 Hz,
0.025 s apart) chosen so that the current motion's TTC is mostly within T_th: the arcs are
evaluated (the expensive path), and the drives pass through Case 1 and Case 2.

Against what.  The same step with the TTC compiled point by point by numba
(``proposed.compiled = true``, :mod:`daemon.assist.ttc_numba`), the near-hardware floor the
readable numpy step should stay within 1.5x of.  Both run on every input, their outputs (f_v,
f_omega, case, ttc, arc_ttc, arc_omega, chosen, v_avo) are compared step by step to rtol 1e-9,
and any disagreement is a figure that misses its goal.

How.  The implementations are interleaved round-robin step by step (their order rotating from
one repetition to the next) so that drift of a shared machine hits all of them alike; each keeps
its own case and filter state along each drive.
Medians and 99th percentiles are per step, in CPU time of the timing thread
(``time.thread_time_ns``): on a loaded machine a wall-clock step also counts the time the
process waited for a core, which hits the longer step more often (at load ~9 the readable step's
wall-clock median was 6.2x the compiled one's, its CPU time 2.4x in the next run).  The scaling curve times the readable step alone
for M in {270, 1081, 4320} beams over the same 270 deg and N in {11, 21, 81, 181} arcs, checks
that it is linear in the work (least squares t = a + b M + c N + d N M) and that the largest
size fits one scan period.  Benchmarks are not tests: nothing here asserts a time.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from daemon import config as config_mod
from daemon.assist import ProposedAssist
from daemon.assist.output import AssistOutput
from daemon.assist import ttc_numba
from daemon.bench.result import Section
from daemon.laws import vars_of
from robot_sim.collision import collides
from robot_sim.kinematics import integrate_arc
from robot_sim.lrf import cast, scan_to_points
from robot_sim.world import World, load_world

__all__ = [
    "run",
    "compare_outputs",
    "interleave",
    "Impl",
    "report_disagreements",
    "plan_drives",
    "drive_scans",
    "dead_end_world",
    "Drive",
    "fit_linear",
    "RTOL",
]

NAME = "assist step"
RTOL = 1e-9  # agreement of every implementation with ProposedAssist
ATOL = 1e-12  # for values that are zero in one implementation and rounding noise in another
DT = 0.025  # s, one 40 Hz scan
FLOOR_GOAL = 1.5  # readable numpy step <= 1.5x the step with the compiled TTC
LINEAR_GOAL = 0.2  # max relative residual of the linear work model
GRID_M = (270, 1081, 4320)
GRID_N = (11, 21, 81, 181)


@dataclass(frozen=True)
class Drive:
    """A short seeded drive: poses and the velocities (v, omega) the assist sees at each scan."""

    name: str
    world: World
    poses: tuple  # ((x, y, theta), ...)
    velocities: tuple  # ((v, omega), ...)
    seed: int


@dataclass(frozen=True)
class _Plan:
    quick: bool
    course_drives: int
    dead_end_drives: int
    steps: int
    reps: int
    grid_m: tuple
    grid_n: tuple
    grid_drives: int
    grid_steps: int
    grid_reps: int


FULL = _Plan(False, 8, 3, 30, 12, GRID_M, GRID_N, 4, 20, 5)
QUICK = _Plan(True, 2, 1, 6, 3, GRID_M, (11, 181), 1, 4, 1)


# ---- inputs -------------------------------------------------------------------------------------


def dead_end_world() -> World:
    """A 1.2 m corridor closed by a wall 4 m ahead of the origin (the robot drives toward it)."""
    pts = [(-1.0, 0.6), (4.0, 0.6), (4.0, -0.6), (-1.0, -0.6)]
    segs = [(*a, *b) for a, b in zip(pts[:-1], pts[1:])]
    return World.from_arrays(
        segs, route=((0.0, 0.0), (4.0, 0.0)), name="dead end", description="a 1.2 m corridor closed 4 m ahead"
    )


def _drive(name, world, start, v, omega, steps, rng, footprint) -> Drive | None:
    """Integrate (v, omega), with a small random walk of both, from ``start`` for ``steps`` scans;
    None when the footprint collides on the way (or at the start)."""
    poses, vels = [], []
    pose = tuple(float(p) for p in start)
    for _ in range(steps):
        if collides(world, pose, *footprint):
            return None
        poses.append(pose)
        vels.append((v, omega))
        pose = integrate_arc(*pose, v, omega, DT)
        v = min(0.45, max(0.1, v + float(rng.normal(0.0, 0.01))))
        omega = min(1.0, max(-1.0, omega + float(rng.normal(0.0, 0.05))))
    return Drive(name, world, tuple(poses), tuple(vels), int(rng.integers(2**31)))


def _course_start(world: World, rng) -> tuple[float, float, float]:
    """A pose near the operator's route, heading roughly along it."""
    route = world.route
    i = int(rng.integers(len(route) - 1))
    a, b = route[i], route[i + 1]
    heading = math.atan2(b[1] - a[1], b[0] - a[0])
    x, y = a + float(rng.uniform()) * (b - a) + rng.normal(0.0, 0.12, 2)
    return float(x), float(y), heading + float(rng.normal(0.0, 0.35))


def _danger_fraction(drive: Drive, config, make) -> float:
    """Fraction of the drive's scans on which ProposedAssist evaluates the arcs (case != 0)."""
    law = make()
    cases = [law.step(pts, v, w, dt).case for pts, v, w, dt in drive_scans(drive, config.lrf)]
    return sum(c != 0 for c in cases) / len(cases)


def plan_drives(
    config, course_drives: int, dead_end_drives: int, steps: int, seed: int = 1, min_danger: float = 0.7
) -> list[Drive]:
    """Seeded drives in the course world and in :func:`dead_end_world`, each collision-free and
    with the arcs evaluated on at least ``min_danger`` of its scans (the expensive path)."""
    rng = np.random.default_rng(seed)
    footprint = (config.robot.D, config.robot.length)
    make = functools.partial(ProposedAssist, **assist_kwargs(config))
    course, dead_end = load_world("course"), dead_end_world()
    drives: list[Drive] = []
    for name, world, count in (("course", course, course_drives), ("dead end", dead_end, dead_end_drives)):
        found = 0
        for _attempt in range(200 * max(count, 1)):
            if found == count:
                break
            if world is course:
                start, v, w = _course_start(world, rng), float(rng.uniform(0.2, 0.45)), float(rng.uniform(-0.4, 0.4))
            else:
                start = (float(rng.uniform(2.7, 3.2)), float(rng.normal(0.0, 0.05)), float(rng.normal(0.0, 0.1)))
                v, w = float(rng.uniform(0.3, 0.45)), float(rng.normal(0.0, 0.05))
            d = _drive(f"{name} #{found + 1}", world, start, v, w, steps, rng, footprint)
            if d is not None and _danger_fraction(d, config, make) >= min_danger:
                drives.append(d)
                found += 1
    return drives


def drive_scans(drive: Drive, lrf, beams: int | None = None) -> list[tuple[np.ndarray, float, float, float]]:
    """(points, v, omega, dt) per scan of ``drive``: the LRF emulator's scan at each pose (with
    ``beams`` beams over the same FOV if given), no-return beams dropped, in the robot frame.
    dt is 0 at the first scan (as in the assist node), then one scan period."""
    if beams is not None:
        lrf = dataclasses.replace(lrf, beams=beams)
    rng = np.random.default_rng(drive.seed)
    out = []
    for k, (pose, (v, w)) in enumerate(zip(drive.poses, drive.velocities)):
        s = cast(drive.world, pose, lrf, rng)
        pts = scan_to_points(s.angles, s.ranges, lrf.mount_x, lrf.mount_y, lrf.mount_yaw)
        out.append((pts, v, w, 0.0 if k == 0 else DT))
    return out


# ---- agreement ----------------------------------------------------------------------------------


def _close(a: float, b: float, rtol: float) -> bool:
    if a == b or (math.isnan(a) and math.isnan(b)):
        return True
    return math.isfinite(a) and math.isfinite(b) and abs(a - b) <= max(ATOL, rtol * max(abs(a), abs(b)))


def compare_outputs(ref: AssistOutput, out: AssistOutput, rtol: float = RTOL) -> list[str]:
    """What differs between two step outputs (empty: they agree): case and chosen exactly,
    f_v, f_omega, ttc, v_avo and every arc's omega and TTC to ``rtol``."""
    diffs = []
    for name in ("case", "chosen"):
        if getattr(ref, name) != getattr(out, name):
            diffs.append(f"{name} {getattr(out, name)} != {getattr(ref, name)}")
    for name in ("f_v", "f_omega", "ttc", "v_avo"):
        a, b = float(getattr(ref, name)), float(getattr(out, name))
        if not _close(a, b, rtol):
            diffs.append(f"{name} {b!r} != {a!r}")
    for name in ("arc_omega", "arc_ttc"):
        a, b = [float(x) for x in getattr(ref, name)], [float(x) for x in getattr(out, name)]
        if len(a) != len(b):
            diffs.append(f"{name}: {len(b)} arcs != {len(a)}")
            continue
        bad = [i for i, (x, y) in enumerate(zip(a, b)) if not _close(x, y, rtol)]
        if bad:
            i = bad[0]
            diffs.append(f"{name}[{i}] {b[i]!r} != {a[i]!r} ({len(bad)} arcs)")
    return diffs


# ---- timing -------------------------------------------------------------------------------------


@dataclass
class Impl:
    """One implementation under test: a stateful law with ``reset()`` and ``step()``, the number
    of repetitions it runs, and its per-step times."""

    name: str
    law: object
    reps: int
    times_ns: list = dataclasses.field(default_factory=list)


def interleave(impls: list[Impl], inputs: list[list], reps: int, echo=None) -> dict:
    """Step every implementation through every drive, ``reps`` times, interleaved step by step
    (the order rotates each repetition); the first implementation is the reference the others
    are compared with.  Returns the case counts of the reference and the disagreements."""
    ref = impls[0].name
    cases = {0: 0, 1: 0, 2: 0}
    disagreements: list[str] = []
    clock = time.thread_time_ns  # CPU time of this thread: a step preempted by other work is not charged for it
    for rep in range(reps):
        order = impls[rep % len(impls) :] + impls[: rep % len(impls)]
        active = [im for im in order if rep < im.reps]
        for d, scans in enumerate(inputs):
            for im in active:
                im.law.reset()
            for k, (pts, v, w, dt) in enumerate(scans):
                outs = {}
                for im in active:
                    t0 = clock()
                    outs[im.name] = im.law.step(pts, v, w, dt)
                    im.times_ns.append(clock() - t0)
                if ref not in outs:
                    continue
                if rep == 0:
                    cases[outs[ref].case] += 1
                for name, out in outs.items():
                    diffs = compare_outputs(outs[ref], out) if name != ref else None
                    if diffs:
                        disagreements.append(f"{name} vs {ref}, drive {d} step {k} rep {rep}: {', '.join(diffs)}")
        if echo:
            echo(f"assist step: repetition {rep + 1}/{reps} done")
    return {"cases": cases, "disagreements": disagreements}


def _minor_faults() -> int:
    """Minor page faults of this process so far (0 where getrusage is missing): a step whose
    temporaries come fresh from the OS pays one per 4 KiB page, which shows in its time."""
    try:
        import resource
    except ImportError:
        return 0
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt


def _ms(times_ns: list, q: float) -> float:
    return float(np.percentile(np.asarray(times_ns, dtype=float), q)) * 1e-6 if times_ns else math.nan


def fit_linear(rows: list[dict]) -> dict:
    """Fit the median step time to the work of an N x M loop, t = a + b M + c N + d N M
    (per-scan, per-point, per-arc and per-pair costs; M = mean points per scan), and to the bare
    t = a + d N M, by least squares on the relative residuals (every cell counts alike, whatever
    its size).  Returns, for each model, the coefficients (ms), R^2 of the fit and the largest
    |fit - t| / t with the (M, N) cell where it occurs."""
    t = np.array([r["median_ms"] for r in rows])
    m = np.array([r["points"] for r in rows], dtype=float)
    n = np.array([r["N"] for r in rows], dtype=float)
    out = {}
    for key, cols in (("bilinear", [np.ones_like(t), m, n, n * m]), ("pairs", [np.ones_like(t), n * m])):
        x = np.column_stack(cols)
        coef = np.linalg.lstsq(x / t[:, None], np.ones_like(t), rcond=None)[0]
        fit = x @ coef
        rel = np.abs(fit - t) / t
        ss_tot = float(((t - t.mean()) ** 2).sum())
        worst = int(np.argmax(rel))
        out[key] = {
            "coef_ms": coef.tolist(),
            "r2": 1.0 - float(((t - fit) ** 2).sum()) / ss_tot if ss_tot > 0 else 1.0,
            "max_rel_residual": float(rel[worst]),
            "worst": (rows[worst]["M"], rows[worst]["N"]),
        }
    return out


def _scaling(config, drives: list[Drive], plan: _Plan, echo) -> list[dict]:
    """Median readable step time for every (M, N) of the plan's grid, cells interleaved."""
    cells = []
    for m in plan.grid_m:
        inputs = [drive_scans(d, config.lrf, beams=m)[: plan.grid_steps] for d in drives]
        for n in plan.grid_n:
            kw = assist_kwargs(config)
            kw["N"] = n
            cells.append(
                {
                    "M": m,
                    "N": n,
                    "law": ProposedAssist(**kw),
                    "inputs": inputs,
                    "times": [],
                    "evaluated": 0,
                    "steps": 0,
                    "faults": 0,
                }
            )
    clock = time.thread_time_ns  # CPU time of this thread: a step preempted by other work is not charged for it
    for rep in range(plan.grid_reps):
        for c in cells:
            law = c["law"]
            faults = _minor_faults()
            for scans in c["inputs"]:
                law.reset()
                for pts, v, w, dt in scans:
                    t0 = clock()
                    out = law.step(pts, v, w, dt)
                    c["times"].append(clock() - t0)
                    if rep == 0:
                        c["steps"] += 1
                        c["evaluated"] += out.case != 0
            c["faults"] += _minor_faults() - faults
        if echo:
            echo(f"assist step: scaling repetition {rep + 1}/{plan.grid_reps} done")
    rows = []
    for c in cells:
        points = [len(p) for scans in c["inputs"] for p, *_ in scans]
        rows.append(
            {
                "M": c["M"],
                "N": c["N"],
                "points": float(np.mean(points)),
                "median_ms": _ms(c["times"], 50),
                "p99_ms": _ms(c["times"], 99),
                "samples": len(c["times"]),
                "evaluated_fraction": c["evaluated"] / max(c["steps"], 1),
                "minor_faults_per_step": c["faults"] / max(len(c["times"]), 1),
            }
        )
    return rows


def report_disagreements(section: Section, disagreements: list[str]) -> None:
    """The agreement figure (goal: none), and, when some output differs, a note that says so
    first among the notes, with the first differences; all of them (up to 50) in details."""
    n = len(disagreements)
    section.add(f"disagreements with ProposedAssist (rtol {RTOL:g})", float(n), "outputs", goal="0", met=n == 0)
    if n:
        section.notes.insert(
            0, f"DISAGREEMENT: {n} outputs differ from ProposedAssist; first: " + "; ".join(disagreements[:3])
        )
    section.details["disagreements"] = disagreements[:50]


# ---- the section --------------------------------------------------------------------------------


def assist_kwargs(config, **changes) -> dict:
    """The keyword arguments :func:`daemon.laws.make_assist` gives ProposedAssist, with ``changes``."""
    kwargs = dict(
        half_width=config.robot.D, length=config.robot.length, f_max=config.device.f_max, **vars_of(config.proposed)
    )
    return {**kwargs, **changes}


def _implementations(config, plan: _Plan, section: Section, echo) -> list[Impl]:
    impls = [Impl("readable", ProposedAssist(**assist_kwargs(config, compiled=False)), plan.reps)]
    if not ttc_numba.available():
        section.notes.append("numba not installed: compiled kernel not measured")
        return impls
    if echo:
        echo("assist step: compiling the numba kernel")
    compiled = ProposedAssist(**assist_kwargs(config, compiled=True))
    t0 = time.perf_counter()
    compiled.step(np.array([[0.5, 0.0], [0.3, 0.4]]), 0.3, 0.2, DT)  # compiles every kernel
    compiled.reset()
    section.notes.append(f"numba kernel compiled in {time.perf_counter() - t0:.2f} s (before timing)")
    impls.append(Impl("compiled", compiled, plan.reps))
    return impls


def _add_step_figures(section: Section, impls: dict[str, Impl], evaluated: float) -> None:
    vec = impls["readable"].times_ns
    med, p99 = _ms(vec, 50), _ms(vec, 99)
    section.add("readable step, median", med, "ms")
    section.add("readable step, p99", p99, "ms")
    nb = impls.get("compiled")
    ref = _ms(nb.times_ns, 50) if nb is not None else math.nan
    section.add(
        "readable vs compiled TTC, median",
        med,
        "ms",
        "numba TTC kernel",
        ref,
        f"<= {FLOOR_GOAL:g}x of compiled",
        None if nb is None else med <= FLOOR_GOAL * ref,
    )
    if nb is not None:
        section.add("readable vs compiled TTC, p99", p99, "ms", "numba TTC kernel", _ms(nb.times_ns, 99))
    section.add("scans that evaluated the arcs", 100.0 * evaluated, "%")


def _add_scaling_figures(section: Section, rows: list[dict], period_ms: float) -> None:
    fit = fit_linear(rows)
    bil = fit["bilinear"]
    section.add(
        "scaling: max relative residual of t = a + bM + cN + dNM",
        100.0 * bil["max_rel_residual"],
        "%",
        goal=f"<= {100 * LINEAR_GOAL:.0f}% (linear in the work)",
        met=bil["max_rel_residual"] <= LINEAR_GOAL,
    )
    big = max(rows, key=lambda r: (r["M"] * r["N"], r["N"]))
    section.add(
        f"largest size (M={big['M']}, N={big['N']}), median",
        big["median_ms"],
        "ms",
        "one scan period",
        period_ms,
        "fits (ratio <= 1)",
        big["median_ms"] <= period_ms,
    )
    section.notes.append(
        f"scaling fit t = a + bM + cN + dNM (relative least squares): R^2 = {bil['r2']:.4f}, worst cell "
        f"(M, N) = {bil['worst']}, d = {bil['coef_ms'][3] * 1e6:.2f} ns per (arc, point) pair; bare t = a + dNM: "
        f"R^2 = {fit['pairs']['r2']:.4f}, max relative residual {100 * fit['pairs']['max_rel_residual']:.0f}% at "
        f"{fit['pairs']['worst']}; largest size p99 {big['p99_ms']:.2f} ms; minor page faults per step up to "
        f"{max(r['minor_faults_per_step'] for r in rows):.0f} (a cell)"
    )
    section.details["scaling"] = rows
    section.details["scaling_fit"] = fit


def run(quick: bool = False, echo: Callable[[str], None] | None = None) -> Section:
    """Measure the assist step (see the module docstring); ``quick``: a few seconds' worth."""
    plan = QUICK if quick else FULL
    config = config_mod.load(None)
    section = Section(NAME)
    if plan.quick:
        section.notes.append("quick run: few samples and a partial grid, the figures are indicative only")
    if echo:
        echo("assist step: planning the drives")
    drives = plan_drives(config, plan.course_drives, plan.dead_end_drives, plan.steps)
    inputs = [drive_scans(d, config.lrf) for d in drives]
    impls = _implementations(config, plan, section, echo)
    result = interleave(impls, inputs, plan.reps, echo)
    by_name = {im.name: im for im in impls}
    cases = result["cases"]
    steps = sum(cases.values())
    _add_step_figures(section, by_name, (cases[1] + cases[2]) / max(steps, 1))
    dis = result["disagreements"]
    report_disagreements(section, dis)
    points = [len(p) for scans in inputs for p, *_ in scans]
    section.notes.append(
        f"inputs: {len(drives)} drives ({sum(d.world.name == 'course' for d in drives)} in the course world), "
        f"{steps} scans of {min(points)}-{max(points)} points (of {config.lrf.beams} beams), N = {config.proposed.N}; "
        f"case 0/1/2 on {cases[0]}/{cases[1]}/{cases[2]} scans; samples per implementation: "
        + ", ".join(f"{im.name} {len(im.times_ns)}" for im in impls)
    )
    section.details["step_ms"] = {
        im.name: {"median": _ms(im.times_ns, 50), "p99": _ms(im.times_ns, 99), "samples": len(im.times_ns)}
        for im in impls
    }
    section.details["cases"] = cases
    period_ms = 1000.0 / config.lrf.rate_hz
    course = [d for d in drives if d.world.name == "course"]
    dead_end = [d for d in drives if d.world.name != "course"]
    rows = _scaling(config, course[: plan.grid_drives] + dead_end[-1:], plan, echo)
    _add_scaling_figures(section, rows, period_ms)
    return section
