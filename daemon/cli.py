"""``ttc-assist``: the command line.

Every command takes ``--config FILE`` (default: $TTC_ASSIST_CONFIG, else the built-in
defaults, which equal the shipped config.toml) and ``--set section.key=value`` (repeatable).
Errors are one line on stderr: exit 2 for bad configuration or input, 1 for a failure.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys

from daemon import config as config_mod

# Modules that add commands: each has ``register(subparsers, add_common_options)``.
EXTRA_COMMAND_MODULES = (
    "daemon.viz.cli",
    "daemon.net.cli",
    "daemon.bench.cli",
    "daemon.tune",
    "daemon.moving_experiment",
)

EXIT_FAILURE = 1
EXIT_USAGE = 2


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit status 2."""


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--config",
        metavar="FILE",
        default=os.environ.get("TTC_ASSIST_CONFIG"),
        help="configuration file (TOML); default: $TTC_ASSIST_CONFIG or built-in defaults",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        metavar="SECTION.KEY=VALUE",
        action="append",
        default=[],
        help="override one configuration key (repeatable)",
    )


def cmd_config(args, cfg) -> int:
    """Print the effective configuration (TOML, or JSON with --json)."""
    if args.json:
        print(json.dumps(cfg.to_dict(), indent=2, default=str))
    else:
        print(f"# effective configuration from {cfg.source}")
        print(config_mod.to_toml(cfg, with_doc=not args.bare))
    return 0


def cmd_ttc(args, cfg) -> int:
    """TTC, case and forces for the scene in a JSON scenario file."""
    from daemon.scenario import ScenarioError, evaluate, load_scenario

    try:
        scenario = load_scenario(args.scenario, cfg)
    except ScenarioError as err:
        raise UsageError(str(err)) from None
    print(json.dumps(evaluate(scenario, cfg), indent=2))
    return 0


def cmd_replay(args, cfg) -> int:
    """Run the proposed and conventional assists over a recorded laser log."""
    from daemon import replay
    from daemon.laws import make_assist

    try:
        scans = replay.read_carmen(args.log)
    except replay.LogError as err:
        raise UsageError(str(err)) from None
    rows = replay.replay(scans, lambda m: make_assist(cfg, m))
    summary = replay.summarise(rows, t_th=cfg.proposed.T_th)
    summary["log"] = args.log
    if args.csv:
        replay.write_csv(rows, args.csv)
        summary["csv"] = args.csv
    print(json.dumps(summary, indent=2) if args.json else format_replay(summary))
    return 0


def format_replay(s: dict) -> str:
    lines = [f"{s['log']}: {s['scans']} scans over {s['duration_s']:.0f} s"]
    for m, r in s["methods"].items():
        share = r["time_share_case"]
        t = r["ttc"]
        lines.append(
            f"  {m:<12} case 0/1/2 {100 * share['0']:5.1f} / {100 * share['1']:5.1f} / {100 * share['2']:5.1f} % of time"
            f" | TTC p10/p50/p90 {t['p10']:.1f} / {t['p50']:.1f} / {t['p90']:.1f} s, below T_th {100 * t['below_T_th_share']:.1f} %"
            f" | peak |f_v| {r['peak_abs_f_v']:.2f} N, |f_omega| {r['peak_abs_f_omega']:.2f} N"
        )
    if "csv" in s:
        lines.append(f"  timeline written to {s['csv']}")
    return "\n".join(lines)


def cmd_run(args, cfg) -> int:
    """Run one node as a process (what a systemd unit calls)."""
    from daemon.runtime.host import run_node

    return run_node(args.node, cfg)


def cmd_up(args, cfg) -> int:
    """Start device, robot and assist as child processes; restart any that dies."""
    from daemon.supervisor import Supervisor

    node_args = ([f"--config={args.config}"] if args.config else []) + [f"--set={o}" for o in args.overrides]
    if not args.ros2:
        return Supervisor.from_config(cfg, node_args).run()
    # --ros2: the ros2 bridge too; a ROS 2 robot (ros2.source = "ros2") replaces the simulated one
    robot = ("robot",) if cfg.ros2.source == "sim" else ()
    return Supervisor.from_config(cfg, node_args, nodes=("device", *robot, "assist", "ros2")).run()


def cmd_demo(args, cfg) -> int:
    """Drive the course once over the real three processes with the assist; write the run."""
    from pathlib import Path

    from daemon.demo import demo_overrides, run_demo

    overrides = [*args.overrides, *demo_overrides(args.method)]
    cfg = config_mod.load(args.config, overrides)
    node_args = ([f"--config={args.config}"] if args.config else []) + [f"--set={o}" for o in overrides]
    return run_demo(cfg, node_args, Path(args.out), duration_s=args.duration, out=sys.stdout)


def cmd_experiment(args, cfg) -> int:
    """Run simulated subjects x methods in virtual time; write CSV, summary, tests and figures."""
    from pathlib import Path

    from daemon.experiment import run_experiment
    from device_sim.subjects import parse_subjects, population

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    bad = [m for m in methods if m not in ("proposed", "conventional", "none")]
    if bad or not methods:
        raise UsageError(f"--methods: expected a comma list of proposed, conventional, none; got {args.methods!r}")
    try:
        subjects = population(args.population) if args.population else parse_subjects(args.subjects)
        sweep = [float(x) for x in args.latency_sweep.split(",")] if args.latency_sweep else None
    except ValueError as err:
        raise UsageError(f"{err}") from None
    if sweep and any(not (0.0 <= d <= 10000.0) or d != d for d in sweep):
        raise UsageError("--latency-sweep: delays must be numbers of ms in [0, 10000]")
    try:
        importlib.import_module("daemon.executor").check(args.executor, args.workers, args.address)
    except ValueError as err:
        raise UsageError(str(err)) from None
    overrides = list(args.overrides)
    if args.world:
        from robot_sim.course import CourseError, load_course

        try:
            load_course(args.world, cfg.robot.D, cfg.robot.length)
        except CourseError as err:
            raise UsageError(f"--world: {err}") from None
        overrides.append(f"robot.world={args.world}")
        cfg = config_mod.load(args.config, overrides)
    out = Path(args.out)
    result = run_experiment(
        cfg,
        args.config,
        overrides,
        methods=methods,
        subjects=subjects,
        out_dir=out,
        seed=args.seed,
        sweep=sweep,
        compare_compensation=args.compare_compensation,
        workers=args.workers,
        executor=args.executor,
        address=args.address,
        time_limit_s=args.time_limit,
        record=args.record,
    )
    print(f"\nttc-assist experiment: {len(result['rows'])} runs; wrote:")
    for path in result["written"]:
        print(f"  {path}")
    return 0


def cmd_status(args, cfg) -> int:
    """Query every node: liveliness, loop timing, links, node state (exit 1 unless healthy)."""
    from daemon.remote import status

    return status(cfg, args.json, args.watch, sys.stdout)


def cmd_get(args, cfg) -> int:
    """Read a runtime parameter from the running nodes (e.g. assist.method)."""
    return _get_or_set(cfg, args.key, None)


def cmd_set(args, cfg) -> int:
    """Change a runtime parameter in the running nodes; an invalid value is refused."""
    return _get_or_set(cfg, args.key, args.value)


def _get_or_set(cfg, key, value) -> int:
    from daemon.remote import get_or_set

    try:
        code, lines = get_or_set(cfg, key, value)
    except ValueError as err:
        raise UsageError(str(err)) from None
    print("\n".join(lines), file=sys.stdout if code == 0 else sys.stderr)
    return code


def cmd_units(args, cfg) -> int:
    """Print the systemd unit files, or install them into a directory."""
    from daemon.runtime.units import detect_installation, install, render_units

    try:
        inst = detect_installation(args.bindir, os.path.abspath(args.unit_config))
        if args.install:
            for path in install(args.install, inst, config_mod.to_toml(cfg) + "\n"):
                print(path)
        else:
            for name, text in render_units(
                inst.bindir, inst.config_path, protect_home=inst.protect_home, user=inst.user
            ).items():
                print(f"# ---- {name}\n{text}")
    except ValueError as err:
        raise UsageError(str(err)) from None
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ttc-assist", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("config", help=cmd_config.__doc__)
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--bare", action="store_true", help="no unit/doc comments")
    _common(p)
    p.set_defaults(func=cmd_config)

    p = sub.add_parser("ttc", help=cmd_ttc.__doc__)
    p.add_argument("--scenario", required=True, metavar="FILE", help="JSON scene: v, omega, points or scan")
    _common(p)
    p.set_defaults(func=cmd_ttc)

    p = sub.add_parser("replay", help=cmd_replay.__doc__)
    p.add_argument("log", help="CARMEN log (.log or .log.gz)")
    p.add_argument("--csv", metavar="FILE", help="write the per-scan timeline")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    _common(p)
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("run", help=cmd_run.__doc__)
    p.add_argument(
        "node",
        choices=("device", "robot", "assist", "ros2"),
        help="which node this process runs (ros2: the ROS 2 bridge, [ros2])",
    )
    _common(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("up", help=cmd_up.__doc__)
    _common(p)
    p.add_argument(
        "--ros2",
        action="store_true",
        help="also run the ros2 bridge ([ros2]); without the simulated robot when ros2.source = ros2",
    )
    p.set_defaults(func=cmd_up)

    p = sub.add_parser("demo", help=cmd_demo.__doc__)
    p.add_argument(
        "--method",
        default="proposed",
        choices=("proposed", "conventional", "none"),
        help="force assist law of the run (default proposed)",
    )
    p.add_argument("--out", default="out/demo", metavar="DIR", help="where the run is written (default out/demo)")
    p.add_argument("--duration", type=float, default=180.0, metavar="S", help="time limit (default 180 s)")
    _common(p)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("experiment", help=cmd_experiment.__doc__)
    p.add_argument("--methods", default="conventional,proposed", help="comma list (default conventional,proposed)")
    p.add_argument("--subjects", default="A-J", help="A-J, a range or a comma list (default A-J)")
    p.add_argument(
        "--population",
        type=int,
        metavar="N",
        help="the first N subjects of the seeded population (A-J are the first ten)",
    )
    p.add_argument("--world", metavar="FILE", help="course file or shipped course name (default robot.world)")
    p.add_argument("--out", default="out/experiment", metavar="DIR", help="output folder (default out/experiment)")
    p.add_argument("--seed", type=int, default=0, help="added to every subject's seeds (default 0)")
    p.add_argument("--latency-sweep", metavar="MS,MS,...", help="one-way delays on the scan and force links")
    p.add_argument("--compare-compensation", action="store_true", help="also run with assist.latency_compensation")
    importlib.import_module("daemon.executor").add_options(p)
    p.add_argument(
        "--time-limit", type=float, default=240.0, metavar="S", help="virtual seconds per run at most (default 240)"
    )
    p.add_argument(
        "--record", action="store_true", help="also record every run as MCAP into OUT/mcap/ (opens in Foxglove)"
    )
    _common(p)
    p.set_defaults(func=cmd_experiment)

    p = sub.add_parser("status", help=cmd_status.__doc__)
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--watch", type=float, nargs="?", const=1.0, metavar="S", help="refresh every S seconds")
    _common(p)
    p.set_defaults(func=cmd_status)

    p = sub.add_parser("get", help=cmd_get.__doc__)
    p.add_argument("key", help="section.key, e.g. assist.method")
    _common(p)
    p.set_defaults(func=cmd_get)

    p = sub.add_parser("set", help=cmd_set.__doc__)
    p.add_argument("key", help="section.key, e.g. assist.method")
    p.add_argument("value", help="new value (TOML syntax; bare words are strings)")
    _common(p)
    p.set_defaults(func=cmd_set)

    for module in EXTRA_COMMAND_MODULES:
        importlib.import_module(module).register(sub, _common)

    p = sub.add_parser("units", help=cmd_units.__doc__)
    p.add_argument("--install", metavar="DIR", help="write the units into DIR (e.g. /etc/systemd/system)")
    p.add_argument("--bindir", help="directory of the ttc-assist executable (default: this one's)")
    p.add_argument(
        "--unit-config",
        default="/etc/ttc-assist/config.toml",
        help="config path the units pass (--install creates it from this config when missing)",
    )
    _common(p)
    p.set_defaults(func=cmd_units)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        cfg = config_mod.load(args.config, args.overrides)
        return args.func(args, cfg)
    except (config_mod.ConfigError, UsageError) as err:
        print(f"ttc-assist: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0
    except Exception as err:  # one clear line, never a traceback; TTC_ASSIST_DEBUG=1 shows it
        if os.environ.get("TTC_ASSIST_DEBUG"):
            raise
        print(f"ttc-assist: error: {type(err).__name__}: {err}", file=sys.stderr)
        return EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main())
