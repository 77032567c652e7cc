"""``ttc-assist bench`` (registered through ``daemon.cli.EXTRA_COMMAND_MODULES``)."""

from __future__ import annotations

import json
import sys

from daemon.bench.run import PARTS


def cmd_bench(args, cfg) -> int:
    """Measure timing figures, each next to a reference run at the same time (ratios; see README)."""
    from daemon.bench.result import format_sections
    from daemon.bench.run import run_bench
    from daemon.cli import UsageError

    parts = tuple(p.strip() for p in args.only.split(",") if p.strip()) if args.only else PARTS
    if not (args.duration > 0):
        raise UsageError(f"--duration: must be > 0 s; got {args.duration}")
    try:
        out = run_bench(
            parts,
            quick=args.quick,
            duration_s=args.duration,
            config_path=args.config,
            overrides=args.overrides,
            echo=lambda s: print(s, file=sys.stderr),
        )
    except ValueError as e:
        raise UsageError(str(e)) from None
    sections = out["sections"]
    if args.json:
        json.dump(
            {"machine": out["machine"], "sections": [s.to_dict() for s in sections]},
            sys.stdout,
            indent=1,
            default=float,
        )
        print()
    else:
        m = out["machine"]
        print(
            f"# {m['cpus']} CPUs, Python {m['python']}, load average {m['loadavg_before'][0]:.2f} -> "
            f"{m['loadavg_after'][0]:.2f}, {m['wall_s']:.0f} s{' (quick)' if m['quick'] else ''}\n"
        )
        print(format_sections(sections))
    return 0


def register(subparsers, add_common) -> None:
    p = subparsers.add_parser("bench", help=cmd_bench.__doc__)
    p.add_argument("--json", action="store_true", help="one JSON document on stdout (progress on stderr)")
    p.add_argument("--only", metavar="PARTS", help=f"comma list of {', '.join(PARTS)} (default: all)")
    p.add_argument("--quick", action="store_true", help="short runs (seconds, not minutes): numbers are rough")
    p.add_argument("--duration", type=float, default=20.0, help="seconds of device-loop measurement (default 20)")
    add_common(p)
    p.set_defaults(func=cmd_bench)
