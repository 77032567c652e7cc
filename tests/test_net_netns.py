"""Topology (b) across real, separate network stacks.

The test builds its own little network: four network namespaces ``ttc-test-<tag>-{sw,op,rb,as}``
— a "switch" holding a Linux bridge, and three hosts (operator station: device; robot host:
robot; assist host: assist), each joined to the bridge by a veth pair and addressed in
``10.213.<k>.0/24`` (a private subnet that exists only inside these namespaces: nothing leaves
them).  Each host also gets its own UTS namespace, so its node reports its own hostname.  The
nodes run from the shipped peer-to-peer configuration (``deploy/peer-to-peer``), rendered for
these addresses: every node listens on its LAN address and on its own loopback.

Observation: a small observer process inside the robot host and one inside the operator
station, each a Zenoh client of its *local* node over loopback.  They keep seeing their own host
while the operator station's uplink is down (that is why every node also listens on loopback),
and both use the same monotonic clock as the test (network namespaces do not separate clocks),
so link-down times and arrival times compare directly.

The course is driven with assist forces arriving; then the operator station's uplink goes down
(``ip link set eth0 down`` inside its namespace): the robot stops, travelling no further than its
``cmd_vel`` timeout and braking at maximum deceleration allow (from its own stamps and poses), and
the device's assist force is zero once the device itself judged the force link older than its
timeout;
back up, the same processes (same pids) resume by themselves.  Everything made here is removed
in the fixture's finalizer, even on failure; the test skips where namespaces cannot be created.
"""

import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import threading
import time
import uuid

import pytest

from daemon import config as config_mod
from daemon.net import deploy
from system import ROOT, Output, wait_for

IP = shutil.which("ip")
HOSTS = {"op": "device", "rb": "robot", "as": "assist"}  # namespace suffix -> node

# run a ttc-assist command under its own hostname (a fresh UTS namespace from `unshare --uts`)
RUN_AS_HOST = (
    "import runpy, socket, sys; socket.sethostname(sys.argv[1]); "
    "sys.argv = ['ttc-assist'] + sys.argv[2:]; runpy.run_module('daemon', run_name='__main__')"
)

# the observer: a Zenoh client of the local node; one JSON line per sample on stdout
OBSERVER = r"""
import json, sys, time
from daemon.messages import Odom
from daemon.runtime.bus import BusError, ZenohBus
ns, ep, nodes = sys.argv[1], sys.argv[2], sys.argv[3].split(",")
deadline = time.monotonic() + 60
while True:  # the local node may not listen yet: a client cannot open before it does
    try:
        bus = ZenohBus({"mode": "client", "connect": [ep]})
        break
    except BusError:
        if time.monotonic() > deadline:
            raise
        time.sleep(0.2)
odom = bus.inbox(f"{ns}/robot/odom", 4096) if "robot" in nodes else None
while True:
    line = {"t": time.monotonic_ns()}
    for n in nodes:
        docs = [json.loads(p) for _, p in bus.get(f"{ns}/{n}/status", timeout_s=0.3)]
        line[n] = docs[0] if docs else None
    if odom is not None:
        out = []
        while (got := odom.try_recv()) is not None:
            m = Odom.from_bytes(got[1])
            out.append([got[2], m.v, m.t, m.x, m.y])  # arrival, v; the robot's stamp and position
        line["odom"] = out
    print(json.dumps(line), flush=True)
    time.sleep(0.04)  # the monitor's sampling period (25 Hz), not a wait for a condition
"""


def _ip(*args, check=True):
    return subprocess.run([IP, *args], capture_output=True, text=True, check=check, timeout=10)


class Net:
    """The namespaces, links and processes of one test; :meth:`close` removes all of it."""

    def __init__(self):
        self.tag = uuid.uuid4().hex[:6]
        self.k = random.randrange(1, 254)
        self.ns = {h: f"ttc-test-{self.tag}-{h}" for h in ("sw", *HOSTS)}
        self.addr = {h: f"10.213.{self.k}.{i}" for i, h in enumerate(HOSTS, start=1)}
        self.made: list[str] = []
        self.procs: list[subprocess.Popen] = []
        self.outputs: dict[int, Output] = {}
        self.labels: dict[int, str] = {}
        self.uts = shutil.which("unshare") is not None

    def build(self):
        sw = self.ns["sw"]
        for h, name in self.ns.items():
            proc = _ip("netns", "add", name, check=False)
            if proc.returncode != 0:
                return f"cannot create a network namespace ({proc.stderr.strip() or proc.returncode})"
            self.made.append(name)
            _ip("-n", name, "link", "set", "lo", "up")
        _ip("-n", sw, "link", "add", "br0", "type", "bridge")
        _ip("-n", sw, "link", "set", "br0", "up")
        for h in HOSTS:
            # veth pair created straight into the two namespaces: nothing appears on this host
            _ip("link", "add", "eth0", "netns", self.ns[h], "type", "veth", "peer", "name", f"p-{h}", "netns", sw)
            _ip("-n", sw, "link", "set", f"p-{h}", "master", "br0")
            _ip("-n", sw, "link", "set", f"p-{h}", "up")
            _ip("-n", self.ns[h], "addr", "add", f"{self.addr[h]}/24", "dev", "eth0")
            _ip("-n", self.ns[h], "link", "set", "eth0", "up")
        return None

    def hostname(self, h):
        return f"ttc-test-{h}"

    def popen(self, h, argv, stdout=subprocess.DEVNULL):
        cmd = [IP, "netns", "exec", self.ns[h]]
        if self.uts:
            cmd += ["unshare", "--uts", sys.executable, "-c", RUN_AS_HOST, self.hostname(h), *argv]
        else:
            cmd += [sys.executable, "-m", "daemon", *argv]
        return self._start(f"{h}: {' '.join(argv[:2])}", cmd, stdout)

    def python(self, h, label, code, *args):
        return self._start(
            f"{h}: {label}", [IP, "netns", "exec", self.ns[h], sys.executable, "-c", code, *args], subprocess.PIPE
        )

    def _start(self, label, cmd, stdout):
        proc = subprocess.Popen(
            cmd,
            cwd=ROOT,
            stdin=subprocess.DEVNULL,
            stdout=stdout,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        self.procs.append(proc)
        self.outputs[proc.pid] = Output(proc.stderr)
        self.labels[proc.pid] = label
        return proc

    def cli(self, h, *argv, timeout=30):
        return subprocess.run(
            [IP, "netns", "exec", self.ns[h], sys.executable, "-m", "daemon", *argv],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=timeout,
        )

    def logs(self) -> str:
        return "\n".join(f"--- {self.labels[p.pid]}: {self.outputs[p.pid].text()[-1500:]}" for p in self.procs)

    def link(self, h, state):
        _ip("-n", self.ns[h], "link", "set", "eth0", state)

    def close(self):
        for proc in self.procs:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        for proc in self.procs:
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5)
        for name in reversed(self.made):
            _ip("netns", "del", name, check=False)
        left = [n for n in self.made if n in _ip("netns", "list", check=False).stdout.split()]
        assert not left, f"namespaces left behind: {left}"


class Observer:
    """Reads an observer's JSON lines on a thread; ``history`` holds every sample."""

    def __init__(self, proc):
        self.history: list[dict] = []
        self._t = threading.Thread(target=self._read, args=(proc.stdout,), daemon=True)
        self._t.start()

    def _read(self, stream):
        for line in iter(stream.readline, ""):
            try:
                self.history.append(json.loads(line))
            except ValueError:
                pass

    def latest(self, node):
        for line in reversed(self.history):
            if line.get(node) is not None:
                return line[node]
        return None

    def odom(self):
        """(arrival ns, v) of every odometry message so far."""
        return [(o[0], o[1]) for line in self.history for o in line.get("odom", [])]

    def odom_stamped(self):
        """(the robot's stamp ns, v, x, y) of every odometry message so far, as the robot sent them."""
        return [(o[2], o[1], o[3], o[4]) for line in self.history for o in line.get("odom", [])]


@pytest.fixture
def net():
    if IP is None:
        pytest.skip("iproute2 (`ip`) is not installed")
    n = Net()
    try:
        reason = n.build()
        if reason:
            pytest.skip(
                f"{reason}: run as root (or with CAP_NET_ADMIN and CAP_SYS_ADMIN) to test across network namespaces"
            )
        yield n
    finally:
        n.close()


def test_three_hosts_drive_lose_the_link_stop_and_recover(net, tmp_path):
    ns = f"test/{uuid.uuid4().hex[:8]}"
    site = deploy.Site(
        namespace=ns, operator_host=net.addr["op"], robot_host=net.addr["rb"], assist_host=net.addr["as"]
    )
    cfg_dir = tmp_path
    try:
        deploy.write(deploy.render("peer-to-peer", site), cfg_dir)
        config = config_mod.load(str(cfg_dir / "robot.toml"))
        for h, node in HOSTS.items():
            net.popen(h, ["run", node, "--config", str(cfg_dir / f"{node}.toml")])
        robot_view = Observer(
            net.python("rb", "observer", OBSERVER, ns, f"tcp/127.0.0.1:{site.port('robot')}", "robot,assist")
        )
        op_view = Observer(net.python("op", "observer", OBSERVER, ns, f"tcp/127.0.0.1:{site.port('device')}", "device"))

        # --- driving, with assist forces arriving at the device
        wait_for(
            lambda: (r := robot_view.latest("robot")) and r["distance_m"] > 0.3 and r["v"] > 0.1,
            timeout_s=40,
            what="the robot driving the course (device on another host)",
        )
        dev = wait_for(
            lambda: (
                (d := op_view.latest("device"))
                and d["assist"] == "fresh"
                and max(abs(f) for f in d["force_cmd_N"]) > 1e-3
                and d["links"]["assist/force"]["received"] > 20
                and d
            ),
            timeout_s=30,
            what="assist forces arriving at the device across the network",
        )
        pids = {
            "device": dev["pid"],
            "robot": robot_view.latest("robot")["pid"],
            "assist": robot_view.latest("assist")["pid"],
        }

        # --- remote status from the operator station, through the robot host's address
        def op_status(*form: str):
            robot_ep = f"tcp/{net.addr['rb']}:{site.port('robot')}"
            return net.cli("op", "status", *form, "--set", f"system.namespace={ns}", "--connect", robot_ep)

        proc = op_status("--json")
        st = json.loads(proc.stdout)
        assert proc.returncode == 0 and st["healthy"], proc.stdout[-3000:] + proc.stderr
        for h, node in HOSTS.items():
            host = st["nodes"][node]["host"]
            assert net.addr[h] in host and (not net.uts or host.startswith(net.hostname(h))), (node, host)
        rtt = st["net"]["device"]["rtt_ms"]["robot"]
        # measured across the hosts' link: a coherent row (its wall-clock size is not asserted)
        assert rtt["ok"] > 0 and 0.0 < rtt["min_ms"] <= rtt["p50_ms"] <= rtt["max_ms"] < math.inf, rtt
        table = op_status().stdout
        assert "device -> robot" in table and f"tcp/{net.addr['op']}" in table and "[eth0]" in table, table

        # --- the operator station loses its link
        v_cut = robot_view.latest("robot")["v"]
        t_before = time.monotonic_ns()
        net.link("op", "down")
        t_cut = time.monotonic_ns()  # the link is down by now: no command reaches the robot after this
        timeouts, robot = config.timeouts, config.robot
        stopped_at = wait_for(
            lambda: next((t for t, v in robot_view.odom() if t > t_cut and v == 0.0), None),
            timeout_s=5,
            what="the robot stopping after the link went down",
        )
        # asserted on the robot's own odometry (stamps on the shared monotonic clock, poses), not
        # on when samples reached the observer: after t_cut the robot travels at most what the
        # physics allows, v * (cmd_vel timeout + one motion step) + v^2 / (2 dV_max), plus one
        # step of two periods (its steps are capped at that, so a stalled robot goes no further)
        after = [o for o in robot_view.odom_stamped() if o[0] >= t_cut]
        stop = next(i for i, o in enumerate(after) if o[1] == 0.0)
        v_max = max(o[1] for o in after[: stop + 1])
        travelled = sum(math.hypot(b[2] - a[2], b[3] - a[3]) for a, b in zip(after, after[1 : stop + 1]))
        step = 1.0 / robot.motion_rate_hz
        stop_within_m = v_max * (timeouts.cmd_vel + step) + v_max**2 / (2.0 * robot.dV_max) + v_max * 2.0 * step
        assert travelled <= stop_within_m, (travelled, stop_within_m)
        # it had been moving at the cut and stopped on its timeout, not at once: still moving after it
        assert v_cut > 0.0 and after[0][1] > 0.0, (v_cut, after[:3])
        dev = wait_for(
            lambda: (d := op_view.latest("device")) and d["force_cmd_N"] == [0.0, 0.0] and d["assist"] == "stale" and d,
            timeout_s=5,
            what="device assist force to zero",
        )
        # on the device's own clock: every status it gave once its force link was older than
        # timeouts.force (the age it judged itself, at the same tick as the force) shows zero force
        late = [
            d
            for line in op_view.history
            if line["t"] > t_before
            and (d := line.get("device"))
            and (d["links"]["assist/force"]["age_s"] or 0.0) > timeouts.force
        ]
        assert late and all(d["force_cmd_N"] == [0.0, 0.0] and d["force_scale"] == 0.0 for d in late), late[:3]
        zero_at = next(line["t"] for line in op_view.history if line["t"] > t_cut and line.get("device") in late)
        # observe the cut-off robot for 100 more odometry samples (1 s at 100 Hz): it must not move
        wait_for(
            lambda: sum(t > stopped_at for t, _ in robot_view.odom()) >= 100,
            timeout_s=10,
            what="odometry while cut off",
        )
        assert all(v == 0.0 for t, v in robot_view.odom() if t > stopped_at), "the robot moved while cut off"
        assert robot_view.latest("robot")["cmd_fresh"] is False and op_view.latest("device")["force_scale"] == 0.0

        # --- link back: the same processes resume by themselves
        t_up = time.monotonic_ns()
        net.link("op", "up")
        moving_at = wait_for(
            lambda: next((t for t, v in robot_view.odom() if t > t_up and v > 0.05), None),
            timeout_s=20,
            what="the robot driving again after the link came back",
        )
        wait_for(
            lambda: (d := op_view.latest("device")) and d["assist"] == "fresh" and d["force_scale"] > 0.0,
            timeout_s=20,
            what="assist forces back at the device",
        )
        st = wait_for(
            lambda: (p := op_status("--json")).returncode == 0 and json.loads(p.stdout),
            timeout_s=20,
            interval_s=0.5,
            what="healthy again",
        )
        assert {n: st["nodes"][n]["status"]["pid"] for n in pids} == pids, "a node was restarted"
        assert all(p.poll() is None for p in net.procs), "a process died"
        print(f"\n{table}")
        print(
            f"\nnetns: v at cut {v_cut:.2f} m/s; robot stopped {(stopped_at - t_cut) * 1e-9:.3f} s after the cut, "
            f"{travelled:.3f} m (bound {stop_within_m:.3f} m); device force zero seen {(zero_at - t_cut) * 1e-9:.3f} s "
            f"after; robot moving {(moving_at - t_up) * 1e-9:.2f} s after "
            f"link up; device->robot rtt p50 {rtt['p50_ms']:.2f} ms"
        )
    except AssertionError as err:
        raise AssertionError(f"{err}\nprocess output:\n{net.logs()}") from None
