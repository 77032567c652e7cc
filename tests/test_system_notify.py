"""sd_notify from a real node process on a fake NOTIFY_SOCKET; the watchdog stops on a hang."""

import signal
import socket
import subprocess
import time

import pytest

from system import wait_for


@pytest.fixture
def notify_socket(tmp_path):
    path = tmp_path / "notify"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.setblocking(False)
    messages = []

    def drain():
        while True:
            try:
                messages.extend(sock.recv(4096).decode().splitlines())
            except BlockingIOError:
                return messages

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


def test_units_cli_prints_and_installs_verifiable_units(tmp_path):
    from system import ROOT
    import sys

    out = subprocess.run([sys.executable, "-m", "daemon", "units", "--install", str(tmp_path), "--bindir", "/usr/bin"],
                         capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["ttc-assist-assist.service", "ttc-assist-device.service", "ttc-assist-robot.service",
                     "ttc-assist.target"]
    text = (tmp_path / "ttc-assist-device.service").read_text()
    assert "Type=notify" in text and "ExecStart=/usr/bin/ttc-assist run device --config /etc/ttc-assist/config.toml" in text
    printed = subprocess.run([sys.executable, "-m", "daemon", "units"], capture_output=True, text=True, cwd=ROOT)
    assert printed.returncode == 0 and printed.stdout.count("# ---- ") == 4
