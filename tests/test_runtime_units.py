"""systemd units: rendering, `systemd-analyze verify` (silent), `security` (exposure <= 4.9),
and that the Python stack runs under a write-xor-execute memory policy."""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess
import sys
import textwrap

import pytest

from daemon.runtime.units import UNIT_NAMES, render_units, units_dir, write_units

SERVICES = [n for n in UNIT_NAMES if n.endswith(".service")]
ANALYZE = shutil.which("systemd-analyze")
needs_analyze = pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze is not installed")


def directives(text: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for line in text.splitlines():
        line = line.strip()
        if not line or line[0] in "#;[":
            continue
        k, _, v = line.partition("=")
        out.setdefault(k.strip(), []).append(v.strip())
    return out


@pytest.fixture
def installed(tmp_path):
    """Units rendered into tmp_path/units with ExecStart pointing at a real executable."""
    bindir = tmp_path / "bin"
    bindir.mkdir()
    exe = bindir / "ttc-assist"
    exe.write_text("#!/bin/sh\nexit 0\n")
    exe.chmod(0o755)
    config = tmp_path / "config.toml"
    config.write_text("")
    paths = write_units(tmp_path / "units", bindir, config)
    return {p.name: p for p in paths}, bindir, config


def test_render_substitutes_placeholders():
    units = render_units("/opt/ttc/bin", "/etc/ttc-assist/config.toml")
    assert set(units) == set(UNIT_NAMES)
    for name, text in units.items():
        assert "@BINDIR@" not in text and "@CONFIG@" not in text, name
    for node in ("device", "robot", "assist"):
        d = directives(units[f"ttc-assist-{node}.service"])
        assert d["ExecStart"] == [
            f"/opt/ttc/bin/ttc-assist run {node} --config /etc/ttc-assist/config.toml --set zenoh.local=tcp"
        ]
        assert d["RuntimeDirectory"] == [f"ttc-assist-{node}"] and d["RuntimeDirectoryPreserve"] == ["restart"]
    with pytest.raises(ValueError):
        render_units("relative/bin", "/etc/x.toml")
    with pytest.raises(ValueError):
        render_units("/opt/my bin", "/etc/x.toml")
    # the templates on disk keep their placeholders
    assert "@BINDIR@" in (units_dir() / "ttc-assist-robot.service").read_text()


@pytest.mark.parametrize("name", SERVICES)
def test_service_directives(name):
    d = directives(render_units()[name])
    expect = {
        "Type": "notify",
        "NotifyAccess": "main",
        "WatchdogSec": "2",
        "Restart": "on-failure",
        "RestartSec": "1",
        "TimeoutStopSec": "3",
        "PartOf": "ttc-assist.target",
        "WantedBy": "ttc-assist.target",
        "DynamicUser": "yes",
        "NoNewPrivileges": "yes",
        "ProtectSystem": "strict",
        "ProtectHome": "yes",
        "PrivateTmp": "yes",
        "PrivateDevices": "yes",
        "ProtectKernelTunables": "yes",
        "ProtectKernelModules": "yes",
        "ProtectKernelLogs": "yes",
        "RestrictAddressFamilies": "AF_UNIX AF_INET AF_INET6 AF_NETLINK",
        "CapabilityBoundingSet": "",
        "MemoryDenyWriteExecute": "yes",
        "LockPersonality": "yes",
        "RestrictRealtime": "yes",
    }
    for k, v in expect.items():
        assert d.get(k) == [v], (name, k, d.get(k))
    assert "@system-service" in d["SystemCallFilter"]
    if "device" in name:
        assert d["CPUSchedulingPolicy"] == ["fifo"]
    else:
        assert "CPUSchedulingPolicy" not in d


def test_target_wants_the_three():
    d = directives(render_units()["ttc-assist.target"])
    assert set(d["Wants"][0].split()) == set(SERVICES)


@needs_analyze
def test_systemd_analyze_verify_prints_nothing(installed):
    paths, _, _ = installed
    r = subprocess.run([ANALYZE, "verify", *map(str, paths.values())], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout == "" and r.stderr == "", f"systemd-analyze verify is not silent:\n{r.stdout}{r.stderr}"


def test_a_home_or_private_installation_relaxes_exactly_protect_home_and_dynamic_user(tmp_path):
    from daemon.runtime.units import Installation, detect_installation, install

    home = render_units(protect_home="read-only", user="nobody")
    for name in SERVICES:
        d = directives(home[name])
        assert d["ProtectHome"] == ["read-only"] and d["User"] == ["nobody"] and "DynamicUser" not in d
        assert {k: v for k, v in d.items() if k not in ("ProtectHome", "User")} == {
            k: v for k, v in directives(render_units()[name]).items() if k not in ("ProtectHome", "DynamicUser")
        }
    with pytest.raises(ValueError):
        render_units(protect_home="no")
    with pytest.raises(ValueError):
        render_units(user="root\nExecStartPre=/bin/sh")
    # a private directory (0700) on the way to the executable: run as its owner
    private = tmp_path / "private"
    (private / "bin").mkdir(parents=True)
    (private / "bin" / "ttc-assist").write_text("#!/bin/sh\n")
    private.chmod(0o700)
    assert detect_installation(str(private / "bin"), str(tmp_path / "c.toml")).user is not None
    inst = Installation(str(private / "bin"), str(tmp_path / "etc" / "c.toml"), "read-only", "nobody")
    written = install(tmp_path / "units", inst, "[system]\n")
    assert (tmp_path / "etc" / "c.toml").read_text() == "[system]\n" and len(written) == 5


@needs_analyze
@pytest.mark.parametrize("name", SERVICES)
def test_home_installation_units_verify_silently_and_stay_ok(tmp_path, name):
    bindir = tmp_path / "bin"
    bindir.mkdir()
    (bindir / "ttc-assist").write_text("#!/bin/sh\nexit 0\n")
    (bindir / "ttc-assist").chmod(0o755)
    import pwd

    me = pwd.getpwuid(os.getuid()).pw_name  # a real user (verify warns about "nobody")
    paths = {
        p.name: p
        for p in write_units(tmp_path / "units", bindir, tmp_path / "c.toml", protect_home="read-only", user=me)
    }
    r = subprocess.run([ANALYZE, "verify", str(paths[name])], capture_output=True, text=True, timeout=60)
    assert (r.returncode, r.stdout, r.stderr) == (0, "", ""), r.stdout + r.stderr
    r = subprocess.run(
        [ANALYZE, "security", "--offline=yes", str(paths[name])], capture_output=True, text=True, timeout=60
    )
    m = re.search(r"Overall exposure level for \S+: ([0-9.]+) (\w+)", r.stdout + r.stderr)
    assert m and float(m.group(1)) <= 4.9, r.stdout + r.stderr


@needs_analyze
def test_verify_would_catch_a_typo(installed, tmp_path):
    """The check above is meaningful: an unknown key makes verify print (while exiting 0)."""
    paths, _, _ = installed
    bad = tmp_path / "units" / "ttc-assist-robot.service"
    bad.write_text(bad.read_text().replace("WatchdogSec=2", "WatchdogSec=2\nWatchDogSecs=2"))
    r = subprocess.run([ANALYZE, "verify", str(bad)], capture_output=True, text=True, timeout=60)
    assert "WatchDogSecs" in r.stdout + r.stderr


@needs_analyze
@pytest.mark.parametrize("name", SERVICES)
def test_security_exposure_ok(installed, name):
    paths, _, _ = installed
    r = subprocess.run(
        [ANALYZE, "security", "--offline=yes", str(paths[name])], capture_output=True, text=True, timeout=60
    )
    m = re.search(r"Overall exposure level for \S+: ([0-9.]+) (\w+)", r.stdout + r.stderr)
    if m is None and "--offline" in r.stderr:
        pytest.skip(f"this systemd-analyze has no offline security mode: {r.stderr.strip()}")
    assert m, r.stdout + r.stderr
    exposure, rating = float(m.group(1)), m.group(2)
    assert exposure <= 4.9 and rating in ("SAFE", "OK"), (name, exposure, rating)


def _mdwe_supported() -> bool:
    if not sys.platform.startswith("linux"):
        return False
    libc = ctypes.CDLL(None, use_errno=True)
    return libc.prctl(66, 0, 0, 0, 0) >= 0  # PR_GET_MDWE (Linux >= 6.3)


@pytest.mark.skipif(not _mdwe_supported(), reason="prctl(PR_SET_MDWE) needs Linux >= 6.3")
def test_stack_runs_with_memory_deny_write_execute(tmp_path):
    """MemoryDenyWriteExecute=yes: numpy, msgpack, zenoh and our code under PR_SET_MDWE."""
    code = textwrap.dedent(
        """
        import ctypes, mmap, sys
        libc = ctypes.CDLL(None, use_errno=True)
        assert libc.prctl(65, 1, 0, 0, 0) == 0          # PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN
        try:
            mmap.mmap(-1, 4096, prot=mmap.PROT_READ | mmap.PROT_WRITE | mmap.PROT_EXEC)
            sys.exit("W+X mapping was allowed: the policy is not active")
        except OSError:
            pass
        import numpy as np, msgpack
        from daemon.messages import Scan
        from daemon.runtime.bus import ZenohBus
        from daemon.runtime.clock import RealClock
        a = np.random.default_rng(0).normal(size=(200, 200))
        assert np.isfinite(np.linalg.svd(a)[1]).all()
        s = Scan(1, 2, np.linspace(-1, 1, 100), np.ones(100), 0.0, 0.0, 0.0)
        assert Scan.from_bytes(s.to_bytes()) == s
        c = RealClock(); c.sleep_until(c.now_ns() + 100_000)
        bus = ZenohBus({})
        box = bus.latest("mdwe/x")
        bus.publisher("mdwe/x").put(b"ok")
        import time
        end = time.monotonic() + 10
        while box.take() is None:
            assert time.monotonic() < end, "no local delivery"
            time.sleep(0.01)
        bus.close()
        print("MDWE-OK")
        """
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=os.getcwd())
    assert r.returncode == 0 and "MDWE-OK" in r.stdout, r.stdout + r.stderr
