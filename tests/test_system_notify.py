"""sd_notify from a real node process on a fake NOTIFY_SOCKET; the watchdog stops on a hang."""

import signal
import subprocess
import time

import pytest

from system import fake_notify_socket, wait_for


@pytest.fixture
def notify_socket(tmp_path):
    path = tmp_path / "notify"
    sock, drain = fake_notify_socket(path)
    yield str(path), drain
    sock.close()


@pytest.mark.parametrize("node", ["device", "robot", "assist"])
def test_notify_order_and_watchdog_stops_when_the_loop_hangs(make_system, notify_socket, node):
    path, drain = notify_socket
    sut = make_system()
    proc = sut.start("run", node, env={"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "200000"})
    wait_for(lambda: sum(m == "WATCHDOG=1" for m in drain()) >= 3, what="READY then watchdog pets")
    msgs = drain()
    assert msgs[0].startswith("READY=1")
    wait_for(lambda: any(m.startswith("STATUS=") for m in drain()), what="a STATUS= line")
    # the node was serving when it said READY: it answers a status query
    assert sut.node(node)["state"] == "active"
    # make the loop hang: petting stops (the process is still alive)
    proc.send_signal(signal.SIGUSR2)
    pets_at_hang = sum(m == "WATCHDOG=1" for m in drain())
    t_hang = time.monotonic()
    # within one watchdog interval the pets stop for good: watch for 1 s (5 intervals)
    counts = []
    while time.monotonic() - t_hang < 1.0:
        counts.append(sum(m == "WATCHDOG=1" for m in drain()))
        time.sleep(0.02)
    assert counts[-1] - counts[len(counts) // 3] == 0, "still petting while the loop hangs"
    assert counts[-1] - pets_at_hang <= 2
    assert proc.poll() is None
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(5) == 0
    assert drain()[-1] == "STOPPING=1"


def test_units_cli_prints_and_installs_units_for_this_installation(tmp_path):
    """`units --install` run from this venv: ExecStart is this venv's ttc-assist, the config the
    units pass is created (from the effective config) when missing, and the result passes
    `systemd-analyze verify` with no output at all."""
    import shutil
    import sys
    from pathlib import Path

    from daemon import config
    from daemon.runtime.units import detect_installation
    from system import ROOT

    conf = tmp_path / "etc" / "config.toml"
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "daemon",
            "units",
            "--install",
            str(tmp_path / "units"),
            "--unit-config",
            str(conf),
            "--set",
            "system.namespace=site/a",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert out.returncode == 0, out.stderr
    units = tmp_path / "units"
    names = sorted(p.name for p in units.iterdir())
    assert names == [
        "ttc-assist-assist.service",
        "ttc-assist-device.service",
        "ttc-assist-robot.service",
        "ttc-assist.target",
    ]
    assert config.load(conf).system.namespace == "site/a"  # created, and it loads
    inst = detect_installation(None, str(conf))
    exe = Path(sys.executable).parent / "ttc-assist"
    assert inst.bindir == str(exe.parent) and exe.exists()
    text = (units / "ttc-assist-device.service").read_text()
    assert f"ExecStart={exe} run device --config {conf} --set zenoh.local=tcp\n" in text and "Type=notify" in text
    assert f"ProtectHome={inst.protect_home}\n" in text
    assert (f"User={inst.user}\n" in text) if inst.user else ("DynamicUser=yes\n" in text)
    conf.write_text('[system]\nnamespace = "kept"\n')  # an existing config is never overwritten
    again = subprocess.run(
        [sys.executable, "-m", "daemon", "units", "--install", str(units), "--unit-config", str(conf)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert again.returncode == 0 and str(conf) not in again.stdout and "kept" in conf.read_text()
    if shutil.which("systemd-analyze"):
        r = subprocess.run(
            ["systemd-analyze", "verify", *map(str, sorted(units.iterdir()))],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert (r.returncode, r.stdout, r.stderr) == (0, "", ""), r.stdout + r.stderr
    printed = subprocess.run([sys.executable, "-m", "daemon", "units"], capture_output=True, text=True, cwd=ROOT)
    assert printed.returncode == 0 and printed.stdout.count("# ---- ") == 4
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "daemon",
            "units",
            "--install",
            str(units),
            "--unit-config",
            "/proc/no/such/config.toml",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "cannot create" in bad.stderr, bad.stderr
