"""Commands of :mod:`daemon.net`, registered into ``ttc-assist`` (``daemon.cli.EXTRA_COMMAND_MODULES``):

* ``ttc-assist router [--listen EP]...`` — a Zenoh router (topologies c, d);
* ``ttc-assist acl [--by usernames|cert_common_names|interfaces] [--id ROLE=VALUE[,VALUE]]`` —
  print the ``access_control`` section for the configured namespace (and ``[ros2]`` keys);
* ``ttc-assist certs --out DIR [--san NAME=SAN[,SAN]]`` — a CA and one certificate per identity;
* ``ttc-assist net-config TOPOLOGY --out DIR [--operator-host ...]`` — the files of a topology;
* ``--connect EP`` (repeatable), ``--mode``, ``--zenoh-config FILE`` on ``status``, ``get`` and
  ``set``: query a remote system through any node or router it can reach.
"""

from __future__ import annotations

import secrets
import sys

from daemon.net import acl as acl_mod
from daemon.net import deploy

REMOTE_COMMANDS = ("status", "get", "set")


def _usage(msg: str):
    from daemon.cli import UsageError

    return UsageError(msg)


def remote_config(cfg, connect=(), mode: str | None = None, zenoh_config: str | None = None):
    """``cfg`` with the CLI's session pointed at ``connect`` (as a client unless ``mode``)."""
    changes: dict = {}
    if connect:
        changes.update(connect=list(connect), listen=[], mode=mode or "client")
    elif mode:
        changes["mode"] = mode
    if zenoh_config:
        changes["config_file"] = zenoh_config
    return cfg.replace("zenoh", **changes) if changes else cfg


def _remote(func):
    def run(args, cfg):
        cfg = remote_config(cfg, args.connect or (), args.zenoh_mode, args.zenoh_config)
        return func(args, cfg)

    run.__doc__ = func.__doc__
    return run


def add_remote_options(parser) -> None:
    parser.add_argument(
        "--connect",
        metavar="ENDPOINT",
        action="append",
        default=[],
        help="reach the system through this Zenoh endpoint (a node or the router), "
        "e.g. tcp/192.168.10.20:7462 or tls/robot.local:7447 (repeatable)",
    )
    parser.add_argument(
        "--mode",
        dest="zenoh_mode",
        choices=("client", "peer"),
        help="session mode with --connect (default client: one connection, routed by it)",
    )
    parser.add_argument(
        "--zenoh-config",
        metavar="FILE",
        help="Zenoh JSON5 file for this session: TLS keys, user/password (as zenoh.config_file)",
    )


def cmd_router(args, cfg) -> int:
    """Run a Zenoh router (clients and peers meet through it; ACL and TLS from zenoh.config_file)."""
    from daemon.net.router import run_router

    return run_router(cfg, args.listen or None)


def _split_ids(items) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for item in items:
        role, sep, values = item.partition("=")
        if not sep or not values:
            raise _usage(f"--id: expected ROLE=VALUE[,VALUE...], got {item!r}")
        out.setdefault(role.strip(), []).extend(v.strip() for v in values.split(",") if v.strip())
    return out


def cmd_acl(args, cfg) -> int:
    """Print the Zenoh access_control section for this namespace (default deny, one subject per role)."""
    try:
        section = deploy.acl_section(cfg.system.namespace, args.by, cfg.ros2, _split_ids(args.id))
    except ValueError as err:
        raise _usage(str(err)) from None
    if not section["subjects"]:
        raise _usage("no subject: with --by interfaces give --id ROLE=IFACE for each role")
    print(acl_mod.to_json5(section, f"ttc-assist acl --by {args.by} (namespace {cfg.system.namespace})"), end="")
    return 0


def cmd_certs(args, cfg) -> int:
    """Make a CA and one certificate per identity (CN = name) with openssl."""
    from daemon.net.tls import PkiError, make_pki

    names = [n.strip() for n in args.names.split(",") if n.strip()]
    sans = _split_ids(args.san)
    unknown = sorted(set(sans) - set(names))
    if unknown:
        raise _usage(f"--san for unknown name(s) {', '.join(unknown)} (names: {', '.join(names)})")
    try:
        made = make_pki(args.out, names, sans, days=args.days)
    except PkiError as err:
        print(f"ttc-assist: error: {err}", file=sys.stderr)
        return 1
    for name, (pem, key) in made.items():
        print(f"{name}: {pem} {key}")
    return 0


def cmd_net_config(args, cfg) -> int:
    """Write the configuration files of one deployment topology (see deploy/README.md)."""
    ports = tuple(int(p) for p in args.ports.split(",")) if args.ports else deploy.Site.ports
    if len(ports) != 3:
        raise _usage("--ports: expected three ports DEVICE,ROBOT,ASSIST")
    roles = (*acl_mod.ROLES, *deploy.ros2_acl.ROS2_ROLES)
    passwords = {r: secrets.token_urlsafe(18) for r in roles} if args.random_passwords else {}
    site = deploy.Site(
        namespace=cfg.system.namespace,
        operator_host=args.operator_host,
        robot_host=args.robot_host,
        assist_host=args.assist_host or "",
        router_host=args.router_host or "",
        router_port=args.router_port,
        ports=ports,
        etc=args.etc,
        passwords=passwords,
        ros2=cfg.ros2,
    )
    try:
        files = deploy.render(args.topology, site)
    except ValueError as err:
        raise _usage(str(err)) from None
    for path in deploy.write(files, args.out):
        print(path)
    return 0


def register(subparsers, add_common) -> None:
    for name in REMOTE_COMMANDS:  # remote status/get/set: options added to the existing commands
        p = subparsers.choices.get(name)
        if p is not None and p.get_default("func") is not None:
            add_remote_options(p)
            p.set_defaults(func=_remote(p.get_default("func")))

    p = subparsers.add_parser("router", help=cmd_router.__doc__)
    p.add_argument(
        "--listen",
        metavar="ENDPOINT",
        action="append",
        default=[],
        help="listen here (repeatable; default zenoh.listen, else tcp/0.0.0.0:7447)",
    )
    add_common(p)
    p.set_defaults(func=cmd_router)

    p = subparsers.add_parser("acl", help=cmd_acl.__doc__)
    p.add_argument(
        "--by",
        default="usernames",
        choices=acl_mod.IDENTITY_KINDS,
        help="how identities are matched (default usernames)",
    )
    p.add_argument(
        "--id",
        metavar="ROLE=VALUE[,VALUE]",
        action="append",
        default=[],
        help=f"identity of a role (roles: {', '.join((*acl_mod.ROLES, *deploy.ros2_acl.ROS2_ROLES))}; default: the role's name)",
    )
    add_common(p)
    p.set_defaults(func=cmd_acl)

    p = subparsers.add_parser("certs", help=cmd_certs.__doc__)
    p.add_argument("--out", required=True, metavar="DIR", help="where ca.pem, ca.key and NAME.pem/.key go")
    p.add_argument(
        "--names",
        default="router,device,robot,assist,ros2,monitor,operator,ros2_robot",
        help="comma list of identities (default router,device,robot,assist,ros2,monitor,operator,ros2_robot)",
    )
    p.add_argument(
        "--san",
        metavar="NAME=SAN[,SAN]",
        action="append",
        default=[],
        help="subjectAltName entries, e.g. router=192.168.10.20,robot.local (the address clients dial)",
    )
    p.add_argument("--days", type=int, default=825, help="validity (default 825 days)")
    add_common(p)
    p.set_defaults(func=cmd_certs)

    p = subparsers.add_parser("net-config", help=cmd_net_config.__doc__)
    p.add_argument("topology", choices=tuple(deploy.RENDER))
    p.add_argument(
        "--out", required=True, metavar="DIR", help="directory the topology's files are written to (created)"
    )
    site = deploy.Site()
    p.add_argument(
        "--operator-host", default=site.operator_host, help=f"device host address (default {site.operator_host})"
    )
    p.add_argument("--robot-host", default=site.robot_host, help=f"robot host address (default {site.robot_host})")
    p.add_argument("--assist-host", default="", help="assist host address (default: the robot host)")
    p.add_argument("--router-host", default="", help="router address (default: the robot host)")
    p.add_argument("--router-port", type=int, default=site.router_port, help=f"default {site.router_port}")
    p.add_argument("--ports", default="", help="peer-to-peer ports DEVICE,ROBOT,ASSIST (default 7461,7462,7463)")
    p.add_argument("--etc", default=site.etc, help=f"install directory the files refer to (default {site.etc})")
    p.add_argument("--random-passwords", action="store_true", help="router-acl: fresh random passwords")
    add_common(p)
    p.set_defaults(func=cmd_net_config)
