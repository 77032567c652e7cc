"""``ttc-assist tune``: search the proposed assist's parameters on a course and a population.

    ttc-assist tune --world course --population 4 --trials 40 \\
        --storage sqlite:///out/tune/study.db --study course4 --seed 0

Optuna (seeded multi-objective TPE, or NSGA-II) over the declared parameters of
daemon/tune/space.py, objectives and constraint of daemon/tune/objectives.py, resumable study of
daemon/tune/study.py; the outputs of daemon/tune/report.py go to ``--out`` (default
out/tune/STUDY).  Registered through ``daemon.cli.EXTRA_COMMAND_MODULES``; docs/tuning.md.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

MAX_TRIALS = 100000
MAX_POPULATION = 999


def _check_args(args, cfg):
    """Validated Setup from the arguments (UsageError naming the option otherwise)."""
    from daemon.cli import UsageError
    from daemon import executor as executor_mod
    from daemon.tune.study import SAMPLERS, Setup
    from robot_sim.course import CourseError, load_course

    checks = [
        ("--trials", 1 <= args.trials <= MAX_TRIALS, f"1 to {MAX_TRIALS}"),
        ("--population", 1 <= args.population <= MAX_POPULATION, f"1 to {MAX_POPULATION}"),
        ("--check-population", 2 <= args.check_population <= MAX_POPULATION, f"2 to {MAX_POPULATION}"),
        ("--time-limit", math.isfinite(args.time_limit) and 1.0 <= args.time_limit <= 3600.0, "1 to 3600 s"),
        ("--penalty", math.isfinite(args.penalty) and 0.0 <= args.penalty <= 3600.0, "0 to 3600 s"),
        ("--seed", 0 <= args.seed < 2**31 - 1, "0 to 2^31 - 2"),
        ("--check-seed", args.check_seed is None or 0 <= args.check_seed < 2**31 - 1, "0 to 2^31 - 2"),
        ("--sampler", args.sampler in SAMPLERS, ", ".join(SAMPLERS)),
        (
            "--study",
            1 <= len(args.study) <= 128 and args.study.isprintable(),
            "a name of 1 to 128 printable characters",
        ),
    ]
    for name, ok, want in checks:
        if not ok:
            raise UsageError(f"{name}: expected {want}; got {getattr(args, name[2:].replace('-', '_'))!r}")
    try:
        executor_mod.check(args.executor, args.workers, args.address)
        for world in (args.world, *([] if args.no_check else [args.check_world])):
            load_course(world, cfg.robot.D, cfg.robot.length)
    except (ValueError, CourseError) as err:
        raise UsageError(str(err)) from None
    return Setup(
        world=args.world,
        population=args.population,
        seed=args.seed,
        time_limit_s=args.time_limit,
        penalty_s=args.penalty,
        sampler=args.sampler,
        config=args.config,
        overrides=tuple(args.overrides),
    )


def cmd_tune(args, cfg) -> int:
    """Search the proposed assist's parameters (Optuna); write the front, a TOML set and a held-out check."""
    from daemon import executor as executor_mod
    from daemon.cli import UsageError
    from daemon.tune.study import SetupError, open_study, optimise

    setup = _check_args(args, cfg)
    try:
        study = open_study(args.storage, args.study, setup)
    except SetupError as err:
        raise UsageError(str(err)) from None
    out = Path(args.out or f"out/tune/{args.study}")
    try:
        with executor_mod.make(args.executor, args.workers, args.address) as ex:
            refs = optimise(study, setup, args.trials, ex)
            written = write_outputs(study, setup, refs, out, args, ex)
    except KeyboardInterrupt:
        from daemon.tune.study import complete_trials, fail_running

        fail_running(study)
        print(
            f"\nttc-assist tune: interrupted; the running trial was discarded, {len(complete_trials(study))} "
            f"complete trials are in {args.storage} (study {args.study}); run the same command to resume",
            file=sys.stderr,
        )
        return 130
    print(f"ttc-assist tune: study {args.study}: {args.trials} trials; wrote:")
    for path in written:
        print(f"  {path}")
    return 0


def write_outputs(study, setup, refs: dict, out: Path, args, executor) -> list[Path]:
    """trials.csv, pareto.md, pareto.png, recommended.toml and (unless --no-check) the held-out check."""
    from daemon.tune import report
    from daemon.tune.study import recommended, trial_rows

    out.mkdir(parents=True, exist_ok=True)
    rows, rec = trial_rows(study), recommended(study, refs)
    written = [report.write_trials_csv(rows, out / "trials.csv")]
    (out / "pareto.md").write_text(report.pareto_markdown(rows, refs, rec))
    written += [out / "pareto.md", report.plot_pareto(rows, refs, rec, out / "pareto.png")]
    if rec is None:
        print("ttc-assist tune: no feasible trial: no recommended set, no held-out check", file=sys.stderr)
        return written
    (out / "recommended.toml").write_text(report.recommended_toml(rec, args.study, setup))
    written.append(out / "recommended.toml")
    if not args.no_check:
        written += write_heldout(rec["params"], setup, out, args, executor)
    return written


def write_heldout(rec_params: dict, setup, out: Path, args, executor) -> list[Path]:
    """Run the held-out check and write heldout.csv and heldout.md."""
    from daemon.report.tables import metrics_csv
    from daemon.tune import report
    from daemon.tune.study import Progress

    seed = args.check_seed if args.check_seed is not None else setup.seed + 1000
    worlds = list(dict.fromkeys([setup.world, args.check_world]))
    progress = Progress(2 * len(worlds) * args.check_population)
    progress.trial_text = "(held-out check)"
    try:
        by_world = report.heldout(
            setup, rec_params, executor, progress, worlds=worlds, seed=seed, population=args.check_population
        )
    finally:
        progress.finish()
    (out / "heldout.md").write_text(report.heldout_markdown(by_world, seed))
    return [metrics_csv([r for rows in by_world.values() for r in rows], out / "heldout.csv"), out / "heldout.md"]


def register(subparsers, add_common) -> None:
    from daemon import executor as executor_mod

    p = subparsers.add_parser("tune", help=cmd_tune.__doc__)
    p.add_argument("--world", default="course", metavar="FILE", help="course to tune on (default course)")
    p.add_argument("--population", type=int, default=4, metavar="N", help="the first N subjects (default 4)")
    p.add_argument(
        "--trials", type=int, default=40, metavar="K", help="complete trials wanted in the study (default 40)"
    )
    p.add_argument(
        "--storage",
        default="sqlite:///out/tune/study.db",
        metavar="URL",
        help="Optuna RDB storage (default sqlite:///out/tune/study.db); rerun to resume",
    )
    p.add_argument("--study", default="tune", metavar="NAME", help="study name in the storage (default tune)")
    p.add_argument("--seed", type=int, default=0, help="sampler seed and the runs' seed offset (default 0)")
    p.add_argument("--sampler", default="tpe", help="tpe (multi-objective TPE, default) or nsga2")
    p.add_argument("--time-limit", type=float, default=120.0, metavar="S", help="virtual seconds per run (default 120)")
    p.add_argument(
        "--penalty",
        type=float,
        default=30.0,
        metavar="S",
        help="added to an unfinished run's censored time (default 30)",
    )
    p.add_argument("--out", metavar="DIR", help="output folder (default out/tune/STUDY)")
    p.add_argument("--check-world", default="narrow", metavar="FILE", help="held-out course (default narrow)")
    p.add_argument("--check-seed", type=int, default=None, help="held-out seed offset (default seed + 1000)")
    p.add_argument("--check-population", type=int, default=10, metavar="M", help="held-out subjects (default 10)")
    p.add_argument("--no-check", action="store_true", help="skip the held-out check")
    executor_mod.add_options(p)
    add_common(p)
    p.set_defaults(func=cmd_tune)
