"""systemd unit files shipped in ``daemon/units/``, rendered for an installation.

The files hold two placeholders: ``@BINDIR@`` (directory of the ``ttc-assist`` executable)
and ``@CONFIG@`` (path of ``config.toml``).  :func:`render_units` substitutes them;
:func:`write_units` writes the result into a directory (e.g. ``/etc/systemd/system``).

The shipped files assume a system-wide installation (``/usr``, ``/opt``): ``DynamicUser=yes``
and ``ProtectHome=yes``.  :func:`detect_installation` looks at the installation the command runs
from and relaxes exactly what it needs: ``ProtectHome=read-only`` when any of its files (the
executable, the interpreter, the package, the config) lies under ``/home``, ``/root`` or
``/run/user`` (a venv under ``$HOME``), and ``User=<owner>`` instead of ``DynamicUser=yes`` when
one of them cannot be read by other users (a transient user could not run it).
"""

from __future__ import annotations

import dataclasses
import os
import pwd
import stat
import sys
from pathlib import Path

__all__ = ["UNIT_NAMES", "Installation", "detect_installation", "install", "units_dir", "render_units", "write_units"]
HOME_DIRS = ("/home", "/root", "/run/user")  # what ProtectHome= hides

UNIT_NAMES = (
    "ttc-assist-device.service",
    "ttc-assist-robot.service",
    "ttc-assist-assist.service",
    "ttc-assist.target",
)


def units_dir() -> Path:
    """Where the unit templates live (``daemon/units``)."""
    return Path(__file__).resolve().parent.parent / "units"


def _check_path(what: str, p: str) -> str:
    p = os.fspath(p)
    if not os.path.isabs(p):
        raise ValueError(f"{what} must be an absolute path, got {p!r}")
    if any(c.isspace() for c in p) or any(c in p for c in "%$\\\"'"):
        # systemd would need quoting/escaping for these; refuse rather than mis-render
        raise ValueError(f"{what} must not contain whitespace, quotes, '%', '$' or '\\': {p!r}")
    return p.rstrip("/") or "/"


@dataclasses.dataclass(frozen=True)
class Installation:
    """What the rendered units need to know about the installation they start."""

    bindir: str = "/usr/bin"
    config_path: str = "/etc/ttc-assist/config.toml"
    protect_home: str = "yes"  # "read-only" when a file of the installation is under a home
    user: str | None = None  # None: DynamicUser=yes; else User= (files not readable by others)


def _under_home(path: str) -> bool:
    return any(path == h or path.startswith(h + "/") for h in HOME_DIRS)


def _readable_by_others(path: str) -> bool:
    """Every directory on the way is o+x and ``path`` itself o+r (a transient user can read it)."""
    p = Path(path)
    for d in p.parents:
        if d.exists() and not d.stat().st_mode & stat.S_IXOTH:
            return False
    return not p.exists() or bool(p.stat().st_mode & stat.S_IROTH)


def _interpreter(script: Path) -> str | None:
    try:
        first = script.read_bytes()[:256].split(b"\n", 1)[0]
    except OSError:
        return None
    return first[2:].decode(errors="replace").split()[0] if first.startswith(b"#!") and len(first) > 2 else None


def detect_installation(bindir: str | None = None, config_path: str = "/etc/ttc-assist/config.toml") -> Installation:
    """The installation this process runs from: the directory of its ``ttc-assist`` executable
    (the venv's ``bin``; ``bindir`` overrides), and whether it lives under a home directory or
    is unreadable to other users (see the module doc)."""
    if bindir is None:
        here = Path(sys.executable).parent  # the venv's bin (not resolved: the venv's python)
        bindir = str(here if (here / "ttc-assist").exists() else Path(sys.argv[0]).resolve().parent)
    bindir, config_path = _check_path("bindir", bindir), _check_path("config_path", config_path)
    exe = Path(bindir) / "ttc-assist"
    package = Path(__file__).resolve().parent.parent
    files = [str(exe), str(package), config_path, os.path.realpath(sys.executable), sys.base_prefix]
    interp = _interpreter(exe)
    if interp:
        files += [interp, os.path.realpath(interp)]
    files = [os.path.realpath(f) for f in files] + files
    home = any(_under_home(f) for f in files)
    private = [f for f in files if not _readable_by_others(f)]
    user = pwd.getpwuid(package.stat().st_uid).pw_name if private else None
    return Installation(bindir, config_path, "read-only" if home else "yes", user)


def render_units(
    bindir: str | os.PathLike = "/usr/bin",
    config_path: str | os.PathLike = "/etc/ttc-assist/config.toml",
    *,
    protect_home: str = "yes",
    user: str | None = None,
) -> dict[str, str]:
    """``{unit file name: text}`` with ``@BINDIR@`` and ``@CONFIG@`` substituted, and
    ``ProtectHome=`` / ``DynamicUser=`` as :class:`Installation` says."""
    bindir = _check_path("bindir", bindir)
    config_path = _check_path("config_path", config_path)
    if protect_home not in ("yes", "read-only"):
        raise ValueError(f"protect_home must be yes or read-only, got {protect_home!r}")
    if user is not None and not user.replace("-", "").replace("_", "").isalnum():
        raise ValueError(f"user must be a plain user name, got {user!r}")
    out = {}
    for name in UNIT_NAMES:
        text = (units_dir() / name).read_text(encoding="utf-8")
        text = text.replace("@BINDIR@", bindir).replace("@CONFIG@", config_path)
        if protect_home != "yes":
            text = text.replace(
                "\nProtectHome=yes\n",
                f"\n# the installation lies under a home directory: visible, read-only\nProtectHome={protect_home}\n",
            )
        if user is not None:
            text = text.replace(
                "\nDynamicUser=yes\n",
                f"\n# the installation is not readable by other users: run as its owner\nUser={user}\n",
            )
        out[name] = text
    return out


def install(dest: str | os.PathLike, inst: Installation, config_text: str) -> list[Path]:
    """Write the units for ``inst`` into ``dest``; create ``inst.config_path`` from
    ``config_text`` (mode 0644) when it does not exist.  Returns the written paths."""
    paths = write_units(dest, inst.bindir, inst.config_path, protect_home=inst.protect_home, user=inst.user)
    cfg = Path(inst.config_path)
    if not cfg.exists():
        try:
            cfg.parent.mkdir(parents=True, exist_ok=True)
            cfg.write_text(config_text, encoding="utf-8")
            cfg.chmod(0o644)
        except OSError as e:
            raise ValueError(
                f"cannot create the units' config {cfg} ({e.strerror or e}); create it or pass --unit-config"
            ) from None
        paths.append(cfg)
    return paths


def write_units(
    dest: str | os.PathLike,
    bindir: str | os.PathLike = "/usr/bin",
    config_path: str | os.PathLike = "/etc/ttc-assist/config.toml",
    **kw,
) -> list[Path]:
    """Render the units (``kw``: see :func:`render_units`) and write them into ``dest``; return
    the written paths."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in render_units(bindir, config_path, **kw).items():
        p = dest / name
        p.write_text(text, encoding="utf-8")
        paths.append(p)
    return paths
