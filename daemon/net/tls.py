"""A small PKI for Zenoh TLS links, made with the ``openssl`` command line.

:func:`make_pki` writes ``ca.pem``/``ca.key`` and one ``NAME.pem``/``NAME.key`` per name
(EC P-256, serverAuth + clientAuth, CN = the name).  The CN is what Zenoh reports as the peer's
identity on a mutual-TLS link and what the ACL's ``cert_common_names`` match.  A certificate
that a router presents must carry the address or DNS name the clients dial in its
subjectAltName (Zenoh verifies the name on connect unless ``verify_name_on_connect`` is false).

Zenoh 1.10 keys (``transport/link/tls/...``, verified by ``tests/test_net_tls.py``):

* ``root_ca_certificate`` — the CA that authenticates the other side (without it a client
  falls back to the WebPKI roots and refuses a private CA);
* ``listen_private_key``, ``listen_certificate`` — what a listener presents;
* ``connect_private_key``, ``connect_certificate`` — what a connecting side presents (mTLS);
* ``enable_mtls`` — on the listener: demand a client certificate signed by the CA; it must be
  true on the connecting side too, or the client sends no certificate and is refused.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Iterable

DEFAULT_DAYS = 825


class PkiError(RuntimeError):
    pass


def _openssl(*args: str, cwd: Path) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise PkiError("openssl is not installed")
    proc = subprocess.run([exe, *args], cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise PkiError(f"openssl {args[0]} failed: {proc.stderr.strip()[-400:]}")


def _new_key(name: str) -> tuple[str, ...]:
    """``openssl req`` arguments for a new unencrypted EC P-256 key written to ``NAME.key``."""
    return ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", f"{name}.key")


def make_ca(
    out: str | os.PathLike, cn: str = "ttc-assist CA", days: int = DEFAULT_DAYS, name: str = "ca"
) -> tuple[Path, Path]:
    """A self-signed CA: ``(out/NAME.pem, out/NAME.key)``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _openssl(
        "req",
        "-x509",
        *_new_key(name),
        "-out",
        f"{name}.pem",
        "-days",
        str(days),
        "-subj",
        f"/CN={cn}",
        "-addext",
        "basicConstraints=critical,CA:TRUE",
        "-addext",
        "keyUsage=critical,keyCertSign,cRLSign",
        cwd=out,
    )
    os.chmod(out / f"{name}.key", 0o600)
    return out / f"{name}.pem", out / f"{name}.key"


def make_cert(
    out: str | os.PathLike,
    name: str,
    cn: str | None = None,
    sans: Iterable[str] = (),
    ca: str = "ca",
    days: int = DEFAULT_DAYS,
) -> tuple[Path, Path]:
    """``(out/NAME.pem, out/NAME.key)`` signed by ``out/CA.pem``.  ``sans`` are subjectAltName
    entries such as ``DNS:robot.local`` or ``IP:192.168.10.20`` (bare addresses become IP:,
    bare names DNS:)."""
    out = Path(out)
    cn = cn or name
    if any(c in cn for c in "/\\=,+\n"):
        raise PkiError(f"common name must not contain / \\ = , + or newlines: {cn!r}")
    alt = [_san(s) for s in sans]
    ext = ["basicConstraints=CA:FALSE", "keyUsage=critical,digitalSignature", "extendedKeyUsage=serverAuth,clientAuth"]
    if alt:
        ext.append("subjectAltName=" + ",".join(alt))
    with tempfile.TemporaryDirectory() as tmp:
        extfile = Path(tmp) / "ext.cnf"
        extfile.write_text("\n".join(ext) + "\n")
        csr = Path(tmp) / "req.csr"
        _openssl(
            "req",
            "-new",
            *_new_key(name),
            "-subj",
            f"/CN={cn}",
            "-out",
            str(csr),
            cwd=out,
        )
        _openssl(
            "x509",
            "-req",
            "-in",
            str(csr),
            "-CA",
            f"{ca}.pem",
            "-CAkey",
            f"{ca}.key",
            "-CAcreateserial",
            "-days",
            str(days),
            "-out",
            f"{name}.pem",
            "-extfile",
            str(extfile),
            cwd=out,
        )
    os.chmod(out / f"{name}.key", 0o600)
    return out / f"{name}.pem", out / f"{name}.key"


def _san(s: str) -> str:
    if ":" in s and s.split(":", 1)[0] in ("DNS", "IP", "URI", "email"):
        return s
    parts = s.split(".")
    if (len(parts) == 4 and all(p.isdigit() for p in parts)) or ":" in s:
        return f"IP:{s}"
    return f"DNS:{s}"


def make_pki(
    out: str | os.PathLike,
    names: Iterable[str] = ("router", "device", "robot", "assist", "monitor", "operator"),
    sans: dict[str, Iterable[str]] | None = None,
    ca_cn: str = "ttc-assist CA",
    days: int = DEFAULT_DAYS,
) -> dict[str, tuple[Path, Path]]:
    """A CA and one certificate per name (CN = name); ``sans`` per name (the router's must name
    the address clients dial).  Returns ``{name: (pem, key)}`` including ``"ca"``."""
    sans = dict(sans or {})
    made = {"ca": make_ca(out, ca_cn, days)}
    for name in names:
        made[name] = make_cert(out, name, sans=sans.get(name, ()), days=days)
    return made
