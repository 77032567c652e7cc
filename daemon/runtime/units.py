"""systemd unit files shipped in ``daemon/units/``, rendered for an installation.

The files hold two placeholders: ``@BINDIR@`` (directory of the ``ttc-assist`` executable)
and ``@CONFIG@`` (path of ``config.toml``).  :func:`render_units` substitutes them;
:func:`write_units` writes the result into a directory (e.g. ``/etc/systemd/system``).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["UNIT_NAMES", "units_dir", "render_units", "write_units"]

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


def render_units(bindir: str | os.PathLike = "/usr/bin", config_path: str | os.PathLike = "/etc/ttc-assist/config.toml") -> dict[str, str]:
    """``{unit file name: text}`` with ``@BINDIR@`` and ``@CONFIG@`` substituted."""
    bindir = _check_path("bindir", bindir)
    config_path = _check_path("config_path", config_path)
    out = {}
    for name in UNIT_NAMES:
        text = (units_dir() / name).read_text(encoding="utf-8")
        out[name] = text.replace("@BINDIR@", bindir).replace("@CONFIG@", config_path)
    return out


def write_units(dest: str | os.PathLike, bindir: str | os.PathLike = "/usr/bin", config_path: str | os.PathLike = "/etc/ttc-assist/config.toml") -> list[Path]:
    """Render the units and write them into ``dest``; return the written paths."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in render_units(bindir, config_path).items():
        p = dest / name
        p.write_text(text, encoding="utf-8")
        paths.append(p)
    return paths
