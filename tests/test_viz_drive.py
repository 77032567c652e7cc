"""``ttc-assist drive`` under a pseudo-terminal: a key moves the robot, 'q' stops it and the nodes."""

import fcntl
import json
import os
import struct
import subprocess
import sys
import termios
import threading

from daemon.messages import Odom
from daemon.viz.drive import parse_keys
from system import ROOT, wait_for


class Pty:
    """A child process on a pseudo-terminal (80x40); everything it writes is collected."""

    def __init__(self, argv, env=None):
        master, slave = os.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 100, 0, 0))
        self.proc = subprocess.Popen(
            argv,
            cwd=ROOT,
            stdin=slave,
            stdout=slave,
            stderr=slave,
            close_fds=True,
            env={**os.environ, "TERM": "xterm", **(env or {})},
            start_new_session=True,
        )
        os.close(slave)
        self.master = master
        self.buf = bytearray()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        while True:
            try:
                data = os.read(self.master, 65536)
            except OSError:
                return
            if not data:
                return
            self.buf.extend(data)

    def text(self) -> str:
        return self.buf.decode(errors="replace")

    def send(self, keys: bytes) -> None:
        os.write(self.master, keys)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        os.close(self.master)


def test_drive_moves_the_robot_on_a_key_and_stops_it_on_quit(make_system):
    sut = make_system()
    odom_box = sut.bus.inbox(sut.key("robot/odom"), size=100000)
    odoms = []

    def take():
        while (item := odom_box.try_recv()) is not None:
            odoms.append(Odom.from_bytes(item[1]))
        return odoms

    term = Pty([sys.executable, "-m", "daemon", "drive", *sut.args()])
    try:
        wait_for(lambda: "top view" in term.text(), timeout_s=60, what="the drive screen")
        assert "TTC" in term.text() and "handle x1" in term.text()
        wait_for(take, what="odometry reaching the test's own client")
        assert abs(odoms[-1].v) < 1e-6  # standing still until a key is pressed
        term.send(b"\x1b[A" + b"ww")  # arrow up + w w: 3 x 0.05 m/s
        wait_for(lambda: take() and odoms[-1].v > 0.1, timeout_s=30, what="the robot driving")
        wait_for(lambda: "v +0.15 m/s" in term.text(), what="the intent on screen")
        term.send(b"q")
        assert term.proc.wait(30) == 0
        wait_for(lambda: "robot stopped" in term.text(), timeout_s=5, what="the goodbye line")
        take()
        # the robot came to rest before the nodes stopped: the last odometry has zero velocity,
        # and so had the ones just before the safe stop (it decelerated on the zero intent)
        assert odoms[-1].v == 0.0
        moving = max(i for i, o in enumerate(odoms) if o.v > 0.1)
        assert any(abs(o.v) < 0.005 for o in odoms[moving:-1])
        assert "nodes stopped" in term.text()
    finally:
        term.close()
    wait_for(
        lambda: not any(sut.status()["nodes"][n]["alive"] for n in ("device", "robot", "assist")),
        what="the nodes drive started are gone",
    )


def test_drive_without_a_terminal_is_one_clear_line(make_system):
    sut = make_system()
    proc = subprocess.run(
        [sys.executable, "-m", "daemon", "drive", *sut.args()],
        cwd=ROOT,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == "ttc-assist: error: drive needs a terminal (stdin and stdout must be a TTY)"


def test_keys_are_parsed_from_escape_sequences():
    assert parse_keys("\x1b[A\x1b[Bwasd q") == ["up", "down", "up", "left", "down", "right", "stop", "quit"]
    assert parse_keys("\x1bOC\x1b[Zm\x03") == ["right", "method", "quit"]  # unknown sequences are skipped
    assert parse_keys("\x1b") == ["quit"]


def test_drive_attach_gives_the_operator_back_when_it_quits(make_system):
    """--attach switches a running system's operator to hold; quitting must not leave it there."""
    sut = make_system("operator.hold_v=0.1")
    sut.run_nodes()
    wait_for(lambda: sut.status()["healthy"], what="healthy")

    def operator(key):  # read over the bus, as `ttc-assist get` does (a CLI process per poll cost ~0.4 CPU-s)
        ((_, payload),) = sut.set_param(f"operator.{key}", "")  # only the device owns [operator]
        return json.loads(payload)[f"operator.{key}"]

    assert operator("intent") == "course"
    term = Pty([sys.executable, "-m", "daemon", "drive", "--attach", *sut.args()])
    try:
        wait_for(lambda: "top view" in term.text(), timeout_s=60, what="the drive screen")
        wait_for(lambda: operator("intent") == "hold", what="the operator taken over")
        term.send(b"w")
        wait_for(lambda: "v +0.05 m/s" in term.text(), what="the intent on screen")
        term.send(b"q")
        assert term.proc.wait(30) == 0
        wait_for(lambda: "operator.intent back to course" in term.text(), timeout_s=5, what="the goodbye line")
    finally:
        term.close()
    assert operator("intent") == "course" and operator("hold_v") == 0.1
    assert all(sut.status()["nodes"][n]["alive"] for n in ("device", "robot", "assist"))  # attach stops nothing


def test_the_top_view_shows_the_movers_where_they_are():
    """The terminal's top view draws each mover ``@`` at its cell, from ``robot/movers``."""
    from daemon import config
    from daemon.viz.drive import VIEW_DX, VIEW_DY, VIEW_H, VIEW_W, Driver
    from daemon.virtual import VirtualSystem

    vs = VirtualSystem(config.load(None, ["robot.world=crossing"]), seed=0, nodes=("robot",))
    driver = Driver(vs.config, vs.bus())
    vs.run(1.0)
    driver.poll()
    o, m = driver.latest["robot/odom"], driver.latest["robot/movers"]
    rows = driver.top_view()[1:-1]
    seen = {(r, c) for r, line in enumerate(rows) for c, ch in enumerate(line[1:-1]) if ch == "@"}
    want = set()
    for x, y in zip(m.x.tolist(), m.y.tolist()):
        col, row = VIEW_W // 2 + round((x - o.x) / VIEW_DX), VIEW_H // 2 - round((y - o.y) / VIEW_DY)
        if 0 <= col < VIEW_W and 0 <= row < VIEW_H:
            want.add((row, col))
    assert want and seen == want  # crossing-top, 1.9 m ahead of the start, is in view
