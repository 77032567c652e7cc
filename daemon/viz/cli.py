"""The viz subcommands of ``ttc-assist`` (registered through ``daemon.cli.EXTRA_COMMAND_MODULES``).

``record FILE.mcap [--duration S]``, ``view [--port P] [--host H]``, ``plot FILE.mcap [--out DIR]``,
``drive [--attach]``, ``layout [--out FILE]``, and ``--foxglove`` on ``up``.  Imports are lazy:
building the parser must stay cheap for every other command.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from daemon.viz import DEFAULT_HOST, DEFAULT_PORT

LAYOUT_NAME = "ttc-assist.json"


def layout_path() -> Path:
    """The shipped Foxglove layout (3D view + the paper's force/TTC/velocity plots)."""
    return Path(__file__).resolve().parent / "layouts" / LAYOUT_NAME


def _usage(msg: str):
    from daemon.cli import UsageError

    return UsageError(msg)


def _node_args(args, extra=()) -> list[str]:
    return ([f"--config={args.config}"] if args.config else []) + [f"--set={o}" for o in [*args.overrides, *extra]]


# --------------------------------------------------------------------------- commands
def cmd_record(args, cfg) -> int:
    """Record every key under the namespace into an MCAP file that opens in Foxglove."""
    from daemon.viz.record import RecordError, format_summary, record_live

    if args.duration is not None and not (args.duration > 0):
        raise _usage(f"--duration: must be > 0 s; got {args.duration}")
    if not str(args.file).endswith(".mcap"):
        raise _usage(f"{args.file}: the file name must end in .mcap")
    try:
        summary = record_live(cfg, args.file, duration_s=args.duration, out=sys.stderr)
    except RecordError as e:
        raise _usage(str(e)) from None
    print(format_summary(summary, summary["duration_s"]), file=sys.stderr)
    from daemon.viz.convert import KEY_TYPES

    from_bus = sum(n for t, n in summary["counts"].items() if t.lstrip("/") in KEY_TYPES or t == "/tf")
    if not from_bus:
        print(
            f"ttc-assist record: nothing arrived from {cfg.system.namespace} (is the system up?); "
            f"{args.file} holds only the world",
            file=sys.stderr,
        )
        return 1
    print(f"  open it in Foxglove (Open local file), layout: {layout_path()} (`ttc-assist layout`)", file=sys.stderr)
    return 0


def cmd_view(args, cfg) -> int:
    """Serve the running system live to Foxglove (WebSocket), runtime parameters included."""
    from daemon.viz.foxglove import BridgeError, serve

    if not (0 <= args.port <= 65535):
        raise _usage(f"--port: expected 0..65535; got {args.port}")
    try:
        return serve(
            cfg,
            host=args.host,
            port=args.port,
            out=sys.stderr,
            parent_pid=args.exit_with_parent,
            layout=str(layout_path()),
        )
    except BridgeError as e:
        raise _usage(str(e)) from None


def cmd_plot(args, cfg) -> int:
    """Paper-style figures (forces, TTC, velocities, trajectory) from a recording."""
    from daemon.viz.plot import PlotError, plot_recording

    try:
        written = plot_recording(args.file, args.out or str(Path(args.file).with_suffix("")) + "_plots")
    except PlotError as e:
        raise _usage(str(e)) from None
    print("ttc-assist plot: wrote\n" + "\n".join(f"  {p}" for p in written))
    return 0


def cmd_drive(args, cfg) -> int:
    """Drive the simulated robot from the terminal (keys move the intended handle positions)."""
    from daemon import config as config_mod
    from daemon.viz.drive import HOLD_OVERRIDES, DriveError, DriveFailed, run_drive

    extra = () if args.attach else HOLD_OVERRIDES
    cfg = config_mod.load(args.config, [*args.overrides, *extra])
    try:
        return run_drive(cfg, _node_args(args, extra), attach=args.attach)
    except DriveError as e:
        raise _usage(str(e)) from None
    except DriveFailed as e:
        print(f"ttc-assist: error: {e}", file=sys.stderr)
        return 1


def cmd_layout(args, cfg) -> int:
    """Print (or write) the shipped Foxglove layout."""
    text = layout_path().read_text()
    if args.out:
        try:
            Path(args.out).write_text(text)
        except OSError as e:
            raise _usage(f"{args.out}: cannot write ({e.strerror or e})") from None
        print(args.out)
    else:
        sys.stdout.write(text)
    return 0


def _wrap_up(sub) -> None:
    """``ttc-assist up --foxglove [--foxglove-port P]``: ``up`` plus a ``view`` child process."""
    p = sub.choices.get("up")
    if p is None:
        return
    p.add_argument("--foxglove", action="store_true", help="also serve the system live to Foxglove (as `view`)")
    p.add_argument(
        "--foxglove-port",
        type=int,
        default=DEFAULT_PORT,
        metavar="PORT",
        help=f"Foxglove WebSocket port (default {DEFAULT_PORT})",
    )
    p.add_argument(
        "--foxglove-host",
        default=DEFAULT_HOST,
        metavar="HOST",
        help=f"Foxglove WebSocket address (default {DEFAULT_HOST}, loopback)",
    )
    original = p.get_default("func")

    def cmd_up(args, cfg) -> int:
        if not args.foxglove:
            return original(args, cfg)
        view = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "daemon",
                "view",
                "--port",
                str(args.foxglove_port),
                "--host",
                args.foxglove_host,
                f"--exit-with-parent={os.getpid()}",
                *_node_args(args),
            ],
            stdin=subprocess.DEVNULL,
        )
        try:
            return original(args, cfg)
        finally:
            if view.poll() is None:
                view.terminate()
                try:
                    view.wait(5)
                except subprocess.TimeoutExpired:
                    view.kill()
                    view.wait()

    cmd_up.__doc__ = original.__doc__
    p.set_defaults(func=cmd_up)


def register(sub, add_common) -> None:
    """Add the viz subcommands to ``ttc-assist``'s subparsers."""
    p = sub.add_parser("record", help=cmd_record.__doc__)
    p.add_argument("file", metavar="FILE.mcap", help="output MCAP file (overwritten)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    add_common(p)
    p.set_defaults(func=cmd_record)

    p = sub.add_parser("view", help=cmd_view.__doc__)
    p.add_argument(
        "--port", type=int, default=DEFAULT_PORT, help=f"WebSocket port (default {DEFAULT_PORT}; 0 = any free)"
    )
    p.add_argument("--host", default=DEFAULT_HOST, help=f"address to listen on (default {DEFAULT_HOST}, loopback)")
    p.add_argument("--exit-with-parent", type=int, metavar="PID", help=argparse_suppress())
    add_common(p)
    p.set_defaults(func=cmd_view)

    p = sub.add_parser("plot", help=cmd_plot.__doc__)
    p.add_argument("file", metavar="FILE.mcap", help="a recording (ttc-assist record, or an experiment run)")
    p.add_argument("--out", metavar="DIR", help="output folder (default: FILE_plots/ beside the file)")
    add_common(p)
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("drive", help=cmd_drive.__doc__)
    p.add_argument("--attach", action="store_true", help="drive an already running system instead of starting one")
    add_common(p)
    p.set_defaults(func=cmd_drive)

    p = sub.add_parser("layout", help=cmd_layout.__doc__)
    p.add_argument("--out", metavar="FILE", help="write the layout JSON to FILE (default: print it)")
    add_common(p)
    p.set_defaults(func=cmd_layout)

    _wrap_up(sub)


def argparse_suppress():
    import argparse

    return argparse.SUPPRESS
