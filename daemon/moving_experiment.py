"""``ttc-assist moving-experiment``: does predicting moving obstacles help? (docs/moving.md)

Four arms on a course with movers (default ``crossing``), each the main experiment's run
(:func:`daemon.experiment.simulate`: the same node code in virtual time, one lap per subject,
seeded) with a method and overrides:

* ``none``: no assist;
* ``conventional``: the conventional method (section III);
* ``proposed-static``: the paper's proposed method, ``proposed.moving_obstacles = false``;
* ``proposed-moving``: the same with the moving-obstacle prediction on (docs/moving.md).

The metrics are :func:`daemon.report.metrics.run_metrics`' (collisions, minimum clearance, time,
hand effort, ...) plus the contact onsets split into those with a mover and those with the
static world (:func:`contact_kinds`), summarised and paired per subject by :mod:`daemon.report`
as in the main experiment (paired tests, confidence intervals), for the pairs in :data:`PAIRS`.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import sys
from pathlib import Path

import numpy as np

from daemon.experiment import NOT_TESTED, TIME_LIMIT_S, RunSpec, run_all

ARMS: dict[str, tuple[str, tuple[str, ...]]] = {
    "none": ("none", ()),
    "conventional": ("conventional", ()),
    "proposed-static": ("proposed", ("proposed.moving_obstacles=false",)),
    "proposed-moving": ("proposed", ("proposed.moving_obstacles=true",)),
}
PAIRS = (
    ("proposed-moving", "proposed-static"),
    ("proposed-moving", "none"),
    ("proposed-static", "none"),
    ("proposed-moving", "conventional"),
)
REPORTED = ("collisions", "contact_s", "min_clearance_m", "time_s", "effort_Ns", "case2_s", "reversals_cmd")


def run_arms(
    arms,
    subjects,
    *,
    world: str = "crossing",
    config_path=None,
    base_overrides=(),
    seed: int = 0,
    workers: int = 2,
    time_limit_s: float = TIME_LIMIT_S,
    progress=sys.stderr,
    executor: str | None = None,
    address: str | None = None,
) -> list:
    """Every subject with every arm -> RunTraces labelled with the arm (``trace.method``), run on
    ``executor`` (:func:`daemon.experiment.run_all`)."""
    traces = []
    for arm in arms:
        method, overrides = ARMS[arm]
        specs = [RunSpec(s, method, seed, time_limit_s=time_limit_s) for s in subjects]
        base = (*base_overrides, f"robot.world={world}", *overrides)
        for tr in run_all(
            specs, config_path, base, workers=workers, progress=progress, executor=executor, address=address
        ):
            traces.append(dataclasses.replace(tr, meta={**tr.meta, "method": arm}))
    return traces


def contact_kinds(trace, world, half_diagonal: float) -> tuple[int, int]:
    """Contact onsets with a mover and with the static world: an onset counts as a mover's when a
    mover's centre lies within its own half size + the footprint's half diagonal + 5 cm of the
    robot's centre at that moment (world time = run time in a virtual run).

    Parameters
    ----------
    trace : daemon.report.trace.RunTrace
        One run.
    world : robot_sim.world.World
        Its course, with the movers.
    half_diagonal : float
        sqrt((length/2)^2 + D^2) of the footprint, m.

    Returns
    -------
    mover, static : int
    """
    reach = np.array([0.5 * max(m.size) for m in world.movers]) + half_diagonal + 0.05
    mover = static = 0
    for ev in trace.events:
        if ev["kind"] != "collision":
            continue
        rows = world.mover_states(ev["t"])
        near = np.hypot(rows[:, 0] - ev["x"], rows[:, 1] - ev["y"]) <= reach if len(rows) else np.zeros(0, bool)
        mover, static = (mover + 1, static) if near.any() else (mover, static + 1)
    return mover, static


def summarise(rows: list[dict]) -> tuple[str, dict]:
    """Markdown (per-subject and per-arm tables, every pair's paired tests) and the tests."""
    from daemon.report import stats, tables
    from daemon.report.metrics import METRIC_KEYS

    extra = [k for k in ("mover_collisions", "static_collisions") if k in rows[0]]
    keys = [k for k in METRIC_KEYS if k in rows[0] and k not in NOT_TESTED] + extra
    arms = {r["method"] for r in rows}
    all_tests = {f"{a} vs {b}": stats.paired_tests(rows, keys, a, b) for a, b in PAIRS if a in arms and b in arms}
    first = next(iter(all_tests.values()), None)
    md = tables.summary_markdown(rows, first)
    n = len({r["subject"] for r in rows})
    md += f"\n\nPower: {stats.power_note(n)}.\n"
    for name, tests in list(all_tests.items())[1:]:  # the first pair is summary_markdown's own table
        md += f"\n## Paired tests: {name} (per subject)\n\n" + tables.significance_table(tests) + "\n"
    return md, all_tests


def cmd_moving_experiment(args, cfg) -> int:
    """Arms none / conventional / proposed-static / proposed-moving on a course with movers; write metrics.csv and summary.md."""
    from daemon.cli import UsageError
    from daemon.executor import check as check_executor
    from daemon.report import tables
    from daemon.report.metrics import run_metrics
    from device_sim.subjects import parse_subjects
    from robot_sim.course import CourseError, load_course
    from robot_sim.world import load_world

    arms = [a.strip() for a in args.arms.split(",") if a.strip()]
    unknown = [a for a in arms if a not in ARMS]
    if unknown or not arms:
        raise UsageError(f"--arms: expected a comma list of {', '.join(ARMS)}; got {args.arms!r}")
    try:
        subjects = parse_subjects(args.subjects)
        load_course(args.world, cfg.robot.D, cfg.robot.length)
    except (ValueError, CourseError) as err:
        raise UsageError(f"{err}") from None
    try:
        executor, workers, address = check_executor(args.executor, args.workers, args.address)
    except ValueError as err:
        raise UsageError(str(err)) from None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    traces = run_arms(
        arms,
        subjects,
        world=args.world,
        config_path=args.config,
        base_overrides=tuple(args.overrides),
        seed=args.seed,
        workers=workers,
        time_limit_s=args.time_limit,
        executor=executor,
        address=address,
    )
    rows = [run_metrics(tr) for tr in traces]
    world = load_world(args.world)
    half_diagonal = math.hypot(0.5 * cfg.robot.length, cfg.robot.D)
    for row, tr in zip(rows, traces):
        row["mover_collisions"], row["static_collisions"] = contact_kinds(tr, world, half_diagonal)
    tables.metrics_csv(rows, out / "metrics.csv")
    md, _ = summarise(rows)
    (out / "summary.md").write_text(md)
    print(f"wrote {out / 'metrics.csv'} and {out / 'summary.md'}")
    return 0


def register(subparsers, add_common) -> None:
    """The ``moving-experiment`` subcommand (through ``daemon.cli.EXTRA_COMMAND_MODULES``)."""
    p = subparsers.add_parser("moving-experiment", help=cmd_moving_experiment.__doc__)
    p.add_argument("--arms", default=",".join(ARMS), help=f"comma list of {', '.join(ARMS)} (default: all)")
    p.add_argument("--subjects", default="A-J", help="A-J, a range or a comma list (default A-J)")
    p.add_argument("--world", default="crossing", help="course with movers (default crossing)")
    importlib.import_module("daemon.executor").add_options(p)
    p.add_argument("--seed", type=int, default=0, help="added to every subject's seeds (default 0)")
    p.add_argument(
        "--time-limit", type=float, default=TIME_LIMIT_S, help="virtual seconds per run at most (default 240)"
    )
    p.add_argument("--out", default="out/moving", help="output folder (default out/moving)")
    add_common(p)
    p.set_defaults(func=cmd_moving_experiment)
