"""``ttc-assist drive``: a person drives the simulated robot from a terminal.

For people without a haptic device.  ``drive`` starts the three nodes itself (the same
supervisor as ``ttc-assist up``; their log goes to a file, not the screen) with the device's
simulated operator in ``operator.intent = hold``, so the operator's hand holds the handles where
``operator.hold_v`` / ``operator.hold_omega`` ask; the keys change those two runtime parameters
(the same validated queries as ``ttc-assist set``).  The assist still pushes the handles: the
screen shows the intended and the actual handle positions, the force pushing them, the TTC,
the case and a small top view (walls ``#``, moving obstacles ``@``, scan returns ``+``, the
current motion's arc ``.``, the robot as an arrow).  ``--attach`` drives an already running system instead: it switches
the device's operator to ``hold`` and, on quitting, after the robot has stopped, gives back the
operator's intent and hold velocities as they were before it attached.

Keys: up/w faster, down/s slower, left/a turn left, right/d turn right, c straight, space or x
stop, m next assist method, q (or Ctrl-C, Esc) quit.  Quitting asks for zero velocity, waits
until the robot has stopped (3 s at most), and then stops the nodes that ``drive`` started.
"""

from __future__ import annotations

import math
import os
import select
import signal
import sys
import tempfile
import termios
import time
import tty

from daemon.messages import AssistForce, DecodeError, DeviceState, Movers, Odom, RobotEvent, Scan

STEP_V = 0.05  # m/s per key press
STEP_OMEGA = 0.15  # rad/s per key press
FRAME_S = 0.05  # screen refresh / key poll
READY_TIMEOUT_S = 40.0
STOP_WAIT_S = 3.0
STOPPED_V = 0.005
METHODS = ("proposed", "conventional", "none")
VIEW_W, VIEW_H = 49, 15  # top view, characters
VIEW_DX, VIEW_DY = 0.1, 0.2  # metres per column / row (terminal cells are about 1:2)
HOLD_OVERRIDES = ("operator.intent=hold", "operator.hold_v=0.0", "operator.hold_omega=0.0")

KEYS = {
    "\x1b[A": "up",
    "\x1bOA": "up",
    "w": "up",
    "W": "up",
    "k": "up",
    "\x1b[B": "down",
    "\x1bOB": "down",
    "s": "down",
    "S": "down",
    "j": "down",
    "\x1b[D": "left",
    "\x1bOD": "left",
    "a": "left",
    "A": "left",
    "h": "left",
    "\x1b[C": "right",
    "\x1bOC": "right",
    "d": "right",
    "D": "right",
    "l": "right",
    " ": "stop",
    "x": "stop",
    "X": "stop",
    "c": "straight",
    "C": "straight",
    "m": "method",
    "M": "method",
    "q": "quit",
    "Q": "quit",
    "\x03": "quit",
    "\x1b": "quit",
    "\x04": "quit",
}


class DriveError(RuntimeError):
    """drive cannot run here (no terminal): a usage error."""


class DriveFailed(RuntimeError):
    """The system did not start, or could not be taken over."""


def parse_keys(data: str) -> list[str]:
    """Key names from what the terminal sent (escape sequences for the arrows)."""
    out, i = [], 0
    while i < len(data):
        for n in (3, 1):
            chunk = data[i : i + n]
            if chunk in KEYS and (n == 3 or chunk != "\x1b" or i + 1 >= len(data) or data[i + 1] not in "[O"):
                out.append(KEYS[chunk])
                i += n
                break
        else:
            i += 1  # an unknown byte or sequence start: skip it
    return out


def _quiet_supervisor_class():
    from daemon.supervisor import Supervisor

    class QuietSupervisor(Supervisor):
        """The ``up`` supervisor with the children's stdout/stderr in a log file (not on the
        screen the driver draws): fds 1 and 2 point at the log while a child is spawned."""

        def __init__(self, node_args, log, **kw):
            super().__init__(node_args, out=log, **kw)
            self._log_fd = log.fileno()

        def spawn(self, c):
            saved = os.dup(1), os.dup(2)
            try:
                os.dup2(self._log_fd, 1)
                os.dup2(self._log_fd, 2)
                super().spawn(c)
            finally:
                os.dup2(saved[0], 1)
                os.dup2(saved[1], 2)
                os.close(saved[0])
                os.close(saved[1])

    return QuietSupervisor


class Terminal:
    """cbreak mode without signals (Ctrl-C is a key), alternate screen, hidden cursor."""

    def __init__(self, fd_in: int, out):
        self.fd, self.out = fd_in, out
        self._saved = None

    def __enter__(self):
        self._saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)
        attrs = termios.tcgetattr(self.fd)
        attrs[3] &= ~termios.ISIG
        termios.tcsetattr(self.fd, termios.TCSANOW, attrs)
        self.out.write("\x1b[?1049h\x1b[?25l\x1b[2J")
        self.out.flush()
        return self

    def __exit__(self, *exc):
        self.out.write("\x1b[?25h\x1b[?1049l")
        self.out.flush()
        if self._saved is not None:
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)

    def keys(self, timeout: float) -> list[str]:
        r, _, _ = select.select([self.fd], [], [], timeout)
        if not r:
            return []
        data = os.read(self.fd, 256)
        if not data:
            return ["quit"]  # the terminal went away
        return parse_keys(data.decode(errors="ignore"))

    def draw(self, lines: list[str]) -> None:
        self.out.write("\x1b[H" + "\x1b[K\n".join(lines) + "\x1b[K\x1b[J")
        self.out.flush()


# --------------------------------------------------------------------------- the model
class Driver:
    """What the keys do and what the screen shows; talks to the system over one client bus."""

    def __init__(self, config, bus):
        from robot_sim.world import load_world

        self.config, self.bus = config, bus
        ns = config.system.namespace
        r = config.robot
        self.v_lim = (float(r.V_min), float(r.V_max))
        self.w_lim = (float(r.Omega_min), float(r.Omega_max))
        self.v = self.omega = 0.0
        self.method = config.assist.method
        self.message = ""
        keys = ("device/state", "assist/force", "robot/odom", "robot/scan", "robot/movers")
        self.boxes = {k: bus.latest(f"{ns}/{k}") for k in keys}
        self.events = bus.inbox(f"{ns}/robot/event", size=64)
        self.types = {
            "device/state": DeviceState,
            "assist/force": AssistForce,
            "robot/odom": Odom,
            "robot/scan": Scan,
            "robot/movers": Movers,
        }
        self.latest: dict = {}
        self.collisions = 0
        try:
            self.world = load_world(r.world)
        except (FileNotFoundError, ValueError):
            self.world = None
        self._wall_cells = None
        self.sent = {"operator.hold_v": None, "operator.hold_omega": None}

    # ---- input ----------------------------------------------------------------------------
    def press(self, key: str) -> bool:
        """Apply one key; False when it asks to quit."""
        if key == "quit":
            return False
        if key == "up":
            self.v = min(self.v_lim[1], round(self.v + STEP_V, 3))
        elif key == "down":
            self.v = max(self.v_lim[0], round(self.v - STEP_V, 3))
        elif key == "left":
            self.omega = min(self.w_lim[1], round(self.omega + STEP_OMEGA, 3))
        elif key == "right":
            self.omega = max(self.w_lim[0], round(self.omega - STEP_OMEGA, 3))
        elif key == "straight":
            self.omega = 0.0
        elif key == "stop":
            self.v = self.omega = 0.0
        elif key == "method":
            nxt = METHODS[(METHODS.index(self.method) + 1) % len(METHODS)] if self.method in METHODS else METHODS[0]
            self._set("assist.method", nxt)
        return True

    def _set(self, dotted: str, value) -> bool:
        from daemon.viz.params import ParamError, set_param, toml_literal

        try:
            new = set_param(self.bus, self.config, dotted, toml_literal(value))
        except (ParamError, ValueError) as e:
            self.message = f"refused: {e}"
            return False
        if dotted == "assist.method":
            self.method = new
        self.message = f"{dotted} = {new}"
        return True

    def sync(self) -> None:
        """Send the intended velocities that changed (operator.hold_v / hold_omega)."""
        for name, value in (("operator.hold_v", self.v), ("operator.hold_omega", self.omega)):
            if self.sent[name] != value and self._set(name, float(value)):
                self.sent[name] = value

    def stop_robot(self) -> None:
        self.v = self.omega = 0.0
        self.sent = {k: None for k in self.sent}
        self.sync()

    # ---- state ----------------------------------------------------------------------------
    def poll(self) -> None:
        for k, box in self.boxes.items():
            got = box.take()
            if got:
                try:
                    self.latest[k] = self.types[k].from_bytes(got[0])
                except DecodeError:
                    pass
        while (ev := self.events.try_recv()) is not None:
            try:
                if RobotEvent.from_bytes(ev[1]).kind == "collision":
                    self.collisions += 1
            except DecodeError:
                pass
        f = self.latest.get("assist/force")
        if f is not None and f.method in METHODS:
            self.method = f.method

    @property
    def robot_speed(self) -> float | None:
        o = self.latest.get("robot/odom")
        return None if o is None else abs(o.v) + 0.1 * abs(o.omega)

    # ---- screen ---------------------------------------------------------------------------
    def render(self, width: int = 80, status: str = "") -> list[str]:
        from device_sim.operator import handle_targets

        c = self.config
        L = float(c.device.L_max)
        d, f, o = self.latest.get("device/state"), self.latest.get("assist/force"), self.latest.get("robot/odom")
        ix1, ix2 = handle_targets(self.v, self.omega, c.robot.V_max, c.robot.Omega_max, L)
        lines = [
            f"ttc-assist drive   {c.system.namespace}   assist: {self.method} (m: next)   q: quit",
            "keys: up/w faster  down/s slower  left/a left  right/d right  c straight  space stop",
            "",
            f"intent       v {self.v:+.2f} m/s        omega {self.omega:+.2f} rad/s",
        ]
        for name, actual, intended in (("x1 (v)", d.x1 if d else None, ix1), ("x2 (omega)", d.x2 if d else None, ix2)):
            lines.append(
                f"handle {name:<11}{_bar(actual, intended, L)} {_num(actual, '+.4f')} m  intended {intended:+.4f} m"
            )
        if d is not None:
            fv, fw = d.f_cmd_v, d.f_cmd_omega
            lines.append(
                f"assist force f_v {fv:+.2f} N {_arrow(fv, c.device.f_max, '<', '>')}   "
                f"f_omega {fw:+.2f} N {_arrow(fw, c.device.f_max, 'R', 'L')}   {_push_words(fv, fw)}"
            )
        else:
            lines.append("assist force (waiting for the device)")
        if f is not None:
            ttc = "inf" if not math.isfinite(f.ttc) else f"{f.ttc:.1f} s"
            lines.append(
                f"TTC          {ttc:<8} (T_th {c.proposed.T_th:g} s)   {_case_words(f.case)}"
                + ("" if f.state == "ok" else f"   [assist {f.state}]")
            )
        else:
            lines.append("TTC          (waiting for the assist)")
        if o is not None:
            lines.append(
                f"robot        ({o.x:5.2f}, {o.y:5.2f}) theta {o.theta:+.2f}   v {o.v:+.2f} m/s   "
                f"omega {o.omega:+.2f} rad/s   collisions {self.collisions}" + ("   IN CONTACT" if o.collided else "")
            )
        else:
            lines.append("robot        (waiting for odometry)")
        lines.append((status + "   " if status else "") + self.message)
        lines += self.top_view()
        return [ln[:width] for ln in lines]

    def _walls(self):
        """World obstacle cells (sampled once): a set of (ix, iy) on a 0.05 m grid."""
        if self._wall_cells is None:
            cells = set()
            w = self.world
            if w is not None:
                for ax, ay, bx, by in w.segments.tolist():
                    n = max(1, int(math.hypot(bx - ax, by - ay) / 0.05))
                    for k in range(n + 1):
                        cells.add((round((ax + (bx - ax) * k / n) / 0.05), round((ay + (by - ay) * k / n) / 0.05)))
                for cx, cy, r in w.circles.tolist():
                    n = max(8, int(2 * math.pi * r / 0.05))
                    for k in range(n):
                        a = 2 * math.pi * k / n
                        cells.add((round((cx + r * math.cos(a)) / 0.05), round((cy + r * math.sin(a)) / 0.05)))
            self._wall_cells = cells
        return self._wall_cells

    def top_view(self) -> list[str]:
        o = self.latest.get("robot/odom")
        if o is None:
            return []
        grid = [[" "] * VIEW_W for _ in range(VIEW_H)]
        cx, cy = VIEW_W // 2, VIEW_H // 2

        def put(x, y, ch):
            col = cx + int(round((x - o.x) / VIEW_DX))
            row = cy - int(round((y - o.y) / VIEW_DY))
            if 0 <= col < VIEW_W and 0 <= row < VIEW_H:
                grid[row][col] = ch

        half_w, half_h = VIEW_W * VIEW_DX / 2 + 0.1, VIEW_H * VIEW_DY / 2 + 0.1
        for ix, iy in self._walls():
            x, y = ix * 0.05, iy * 0.05
            if abs(x - o.x) <= half_w and abs(y - o.y) <= half_h:
                put(x, y, "#")
        s = self.latest.get("robot/scan")
        if s is not None:
            c, sn = math.cos(o.theta), math.sin(o.theta)
            mx, my = o.x + c * s.mount_x - sn * s.mount_y, o.y + sn * s.mount_x + c * s.mount_y
            for a, r in zip(s.angles[::3].tolist(), s.ranges[::3].tolist()):
                g = o.theta + s.mount_yaw + a
                put(mx + r * math.cos(g), my + r * math.sin(g), "+")
        if abs(o.v) > 1e-3:
            k = o.omega / o.v
            for i in range(1, 16):
                sl = 0.1 * i * (1 if o.v > 0 else -1)
                lx, ly = (sl, 0.0) if abs(k) < 1e-6 else (math.sin(k * sl) / k, (1 - math.cos(k * sl)) / k)
                put(
                    o.x + math.cos(o.theta) * lx - math.sin(o.theta) * ly,
                    o.y + math.sin(o.theta) * lx + math.cos(o.theta) * ly,
                    ".",
                )
        m = self.latest.get("robot/movers")
        if m is not None:
            for x, y in zip(m.x.tolist(), m.y.tolist()):
                put(x, y, "@")
        grid[cy][cx] = "→↗↑↖←↙↓↘"[int(round(o.theta / (math.pi / 4))) % 8]
        border = "+" + "-" * VIEW_W + "+"
        title = f" top view, {VIEW_DX:g} m per column, {VIEW_DY:g} m per row "
        return [border[:2] + title + border[2 + len(title) :]] + ["|" + "".join(r) + "|" for r in grid] + [border]


def _num(x, spec) -> str:
    return "   -   " if x is None else format(x, spec)


def _bar(actual, intended, L: float, n: int = 25) -> str:
    """[----|--+o---]: '|' centre, '+' intended, 'o' actual handle position ('O' both)."""
    cells = ["-"] * n
    cells[n // 2] = "|"

    def pos(x):
        return max(0, min(n - 1, int(round((x / L + 1.0) * 0.5 * (n - 1)))))

    pi = pos(intended)
    cells[pi] = "+"
    if actual is not None:
        pa = pos(actual)
        cells[pa] = "O" if pa == pi else "o"
    return "[" + "".join(cells) + "]"


def _arrow(f: float, f_max: float, neg: str, pos: str, n: int = 5) -> str:
    k = int(round(min(1.0, abs(f) / f_max * 4) * n)) if f_max > 0 else 0  # full bar at a quarter of f_max
    return (pos if f > 0 else neg) * k + " " * (n - k)


def _push_words(fv: float, fw: float, eps: float = 0.02) -> str:
    words = []
    if fv < -eps:
        words.append("slow down")
    elif fv > eps:
        words.append("speed up")
    if fw > eps:
        words.append("turn left")
    elif fw < -eps:
        words.append("turn right")
    return ("pushing: " + " and ".join(words)) if words else "no push"


def _case_words(case: int) -> str:
    return {
        0: "case 0: no assist (TTC above T_th)",
        1: "case 1: a turn suffices (angular force only)",
        2: "case 2: slow down and turn",
    }.get(case, f"case {case}")


# --------------------------------------------------------------------------- the command
RESTORED = ("hold_v", "hold_omega", "intent")  # the intent last: the hold velocities are set first


def _operator_before(bus, config) -> dict:
    """The operator's intent and hold velocities of the running system, before ``--attach``."""
    from daemon.viz.params import fetch

    op = fetch(bus, config).get("operator", {})
    return {k: op[k] for k in RESTORED if k in op}


def _give_back(bus, config, before: dict) -> str:
    """Set the operator's parameters back to ``before``; the words for the goodbye line."""
    from daemon.viz.params import ParamError, set_param, toml_literal

    failed = []
    for k in RESTORED:
        if k in before:
            try:
                set_param(bus, config, f"operator.{k}", toml_literal(before[k]))
            except (ParamError, ValueError):
                failed.append(k)
    if failed:
        return f"; could not give back operator.{', operator.'.join(failed)} (still in hold: `ttc-assist set` them)"
    return f"; operator.intent back to {before.get('intent', '?')}"


def run_drive(config, node_args: list[str], *, attach: bool = False, stdin=None, stdout=None) -> int:
    """Start the nodes (unless ``attach``), drive until quit, stop the robot, stop the nodes."""
    from daemon.remote import open_client

    stdin = stdin or sys.stdin
    stdout = stdout or sys.stdout
    if not (stdin.isatty() and stdout.isatty()):
        raise DriveError("drive needs a terminal (stdin and stdout must be a TTY)")
    sup = log = None
    bus = None
    final = ""
    restore: dict = {}

    def interrupted(*_):  # SIGTERM: unwind like Ctrl-C (terminal restored, nodes stopped below)
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupted)
    try:
        if not attach:
            log = tempfile.NamedTemporaryFile("w", prefix="ttc-assist-drive-", suffix=".log", delete=False)
            sup = _quiet_supervisor_class()(node_args, log)
            print(f"ttc-assist drive: starting device, robot, assist (log: {log.name}) ...", file=stdout, flush=True)
            sup.start()
            deadline = time.monotonic() + READY_TIMEOUT_S
            while not sup.all_ready and time.monotonic() < deadline:
                sup.poll()
                time.sleep(0.05)
            if not sup.all_ready:
                raise DriveFailed(f"the nodes did not all become ready within {READY_TIMEOUT_S:g} s; see {log.name}")
        bus = open_client(config)
        drv = Driver(config, bus)
        if attach:
            restore = _operator_before(bus, config)
            if not drv._set("operator.intent", "hold"):
                raise DriveFailed(f"cannot take over the device ({drv.message}); is the system up?")
        drv.stop_robot()
        with Terminal(stdin.fileno(), stdout) as term:
            running = True
            while running:
                for key in term.keys(FRAME_S):
                    if not drv.press(key):
                        running = False
                        break
                if running:
                    drv.sync()
                if sup is not None:
                    sup.poll()
                drv.poll()
                size = os.get_terminal_size(stdout.fileno()) if stdout.isatty() else os.terminal_size((80, 24))
                term.draw(drv.render(size.columns))
            # quit: zero velocity, wait until the robot has stopped
            drv.stop_robot()
            deadline = time.monotonic() + STOP_WAIT_S
            while time.monotonic() < deadline:
                drv.poll()
                term.draw(drv.render(80, status="stopping the robot ..."))
                sp = drv.robot_speed
                if sp is not None and sp < STOPPED_V:
                    break
                time.sleep(FRAME_S)
        o = drv.latest.get("robot/odom")
        sp = drv.robot_speed
        if o is not None:
            final = (
                f"ttc-assist drive: robot {'stopped' if sp is not None and sp < STOPPED_V else 'stopping'} "
                f"at ({o.x:.2f}, {o.y:.2f}), v {o.v:+.3f} m/s; collisions {drv.collisions}"
            )
        else:
            final = "ttc-assist drive: no odometry was received"
    finally:
        if bus is not None:
            if restore:
                final = (final or "ttc-assist drive: quit") + _give_back(bus, config, restore)
            bus.close()
        if sup is not None:
            sup.shutdown()
        if log is not None:
            log.close()
    if final:
        print(final + ("; nodes stopped" if sup is not None else ""), file=stdout, flush=True)
    return 0
