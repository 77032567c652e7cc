"""Access control (topology c locked down): the shipped router-acl configuration, rendered for
loopback, with the real router and nodes.  Sessions that are not the device cannot drive the
robot, sessions that are not the assist cannot push the operator's hand, the CLI may read
status but only the operator identity may change parameters, and unknown credentials cannot
even connect — while the legitimate nodes drive the course with assist forces arriving."""

import json
import secrets
import threading
import time

import pytest

from daemon.messages import AssistForce, CmdVel
from daemon.net import acl, deploy
from daemon.remote import collect_status
from daemon.runtime.bus import BusError, ZenohBus
from system import wait_for

FOREIGN_SEQ = 10**12  # foreign messages carry huge sequence numbers: recognisable, never "old"


def _client(port, config_file):
    return ZenohBus({"mode": "client", "connect": [f"tcp/127.0.0.1:{port}"], "config_file": str(config_file)})


def _status(bus, ns, node):
    for _key, payload in bus.get(f"{ns}/{node}/status", timeout_s=1.0):
        return json.loads(payload)
    return None


def _alive(bus, ns):
    return {k.rsplit("/", 1)[-1] for k in bus.liveliness_get(f"{ns}/alive/*", timeout_s=1.0)}


@pytest.fixture
def acl_system(make_system, tmp_path):
    sut = make_system()
    port = sut.port_base
    passwords = {r: secrets.token_urlsafe(12) for r in acl.ROLES}
    site = deploy.Site(
        namespace=sut.namespace, router_host="127.0.0.1", router_port=port, etc=str(tmp_path), passwords=passwords
    )
    deploy.write(deploy.render("router-acl", site), tmp_path)
    # the observer (a recorder) has no shipped credentials file: the test writes one
    (tmp_path / "observer.json5").write_text(
        json.dumps({"transport": {"auth": {"usrpwd": {"user": "observer", "password": passwords["observer"]}}}})
    )
    (tmp_path / "stranger.json5").write_text(
        json.dumps({"transport": {"auth": {"usrpwd": {"user": "robot", "password": "not-the-password"}}}})
    )
    buses = []

    def client(role):
        bus = _client(port, tmp_path / f"{role}.json5")
        buses.append(bus)
        return bus

    sut.start("router", "--config", str(tmp_path / "router.toml"))
    yield sut, tmp_path, port, client
    for bus in buses:
        bus.close()


def test_acl_only_the_device_drives_and_only_the_assist_pushes(acl_system):
    sut, etc, port, client = acl_system
    ns = sut.namespace
    monitor = wait_for(lambda: client("monitor"), timeout_s=15, what="router accepting the monitor")
    sut.start("run", "robot", "--config", str(etc / "robot.toml"))
    sut.start("run", "assist", "--config", str(etc / "assist.toml"))
    wait_for(lambda: _alive(monitor, ns) >= {"robot", "assist"}, what="robot and assist alive through the router")

    # the observer records what actually travels on the two guarded keys
    observer = client("observer")
    seen = {"cmd": [], "force": []}
    cmd_box, force_box = observer.inbox(f"{ns}/device/cmd_vel", 4096), observer.inbox(f"{ns}/assist/force", 4096)

    def drain():
        for box, out, typ in ((cmd_box, seen["cmd"], CmdVel), (force_box, seen["force"], AssistForce)):
            while (got := box.try_recv()) is not None:
                out.append(typ.from_bytes(got[1]))

    # foreign sessions, each authenticated but with the wrong role for the key it writes
    intruders = {"monitor": monitor, "assist-as-driver": client("assist"), "device-as-assist": client("device")}
    stop = threading.Event()
    rounds = [0]  # rounds of foreign commands sent so far

    def attack():
        pubs = [
            (intruders["monitor"].publisher(f"{ns}/device/cmd_vel"), "cmd"),
            (intruders["assist-as-driver"].publisher(f"{ns}/device/cmd_vel"), "cmd"),
            (intruders["monitor"].publisher(f"{ns}/assist/force"), "force"),
            (intruders["device-as-assist"].publisher(f"{ns}/assist/force"), "force"),
        ]
        i = 0
        while not stop.is_set():
            i += 1
            rounds[0] = i
            t = time.monotonic_ns()
            for pub, kind in pubs:
                if kind == "cmd":
                    pub.put(CmdVel(seq=FOREIGN_SEQ + i, t=t, v=0.5, omega=0.3).to_bytes())
                else:
                    pub.put(
                        AssistForce(
                            seq=FOREIGN_SEQ + i,
                            t=t,
                            f_v=4.321,
                            f_omega=-1.234,
                            case=2,
                            ttc=0.1,
                            state="ok",
                            method="proposed",
                            scan_t=t,
                        ).to_bytes()
                    )
            stop.wait(0.02)

    attacker = threading.Thread(target=attack, daemon=True)
    attacker.start()
    try:
        wait_for(lambda: rounds[0] >= 75, what="75 rounds of foreign commands with no device running")
        robot = _status(monitor, ns, "robot")
        assert robot is not None, "robot status through the router"
        assert robot["distance_m"] == 0.0 and robot["v"] == 0.0, robot
        assert robot["links"]["device/cmd_vel"]["received"] == 0, robot["links"]

        # now the real device: it drives, and the assist's forces reach it
        sut.start("run", "device", "--config", str(etc / "device.toml"))
        robot = wait_for(
            lambda: (r := _status(monitor, ns, "robot")) and r["distance_m"] > 0.3 and r,
            what="the legitimate device drives the robot through the router",
        )
        device = wait_for(
            lambda: (
                (d := _status(monitor, ns, "device"))
                and d["links"]["assist/force"]["received"] > 20
                and d["assist"] == "fresh"
                and d
            ),
            what="assist forces arriving at the device",
        )
        # every subscription a node needs passes the ACL (the conventional method reads cmd_vel)
        wait_for(
            lambda: (
                (a := _status(monitor, ns, "assist"))
                and all(a["links"][k]["received"] > 0 for k in ("robot/scan", "robot/odom", "device/cmd_vel"))
                and a
            ),
            what="the assist receiving scans, odometry and the commanded velocity",
        )
        assert device["links"]["robot/odom"]["received"] > 0
        sent = rounds[0]
        wait_for(lambda: rounds[0] >= sent + 25, what="25 more foreign rounds while the real device drives")
    finally:
        stop.set()
        attacker.join(2)
    drain()
    assert seen["cmd"] and all(m.seq < FOREIGN_SEQ for m in seen["cmd"]), "a foreign cmd_vel got through"
    assert seen["force"] and all(m.seq < FOREIGN_SEQ for m in seen["force"]), "a foreign assist/force got through"
    assert all(abs(m.f_v) < 4.0 for m in seen["force"])
    assert (
        device["links"]["assist/force"]["out_of_order"] == 0 and robot["links"]["device/cmd_vel"]["out_of_order"] == 0
    )

    # status: the monitor may read it (through the real CLI, remote, as a client of the router)
    ep = f"tcp/127.0.0.1:{port}"
    proc = sut.cli("status", "--json", "--connect", ep, "--zenoh-config", str(etc / "monitor.json5"))
    st = json.loads(proc.stdout)
    assert all(st["nodes"][n]["alive"] for n in ("device", "robot", "assist")), proc.stdout[:2000]
    assert set(st["net"]) >= {"device", "robot", "assist", "router"}
    auth = {lk["auth"] for lk in st["net"]["router"]["links"]}
    assert auth == {None}, "usernames are not link identities (only TLS CNs are)"
    # ... but it may not change a parameter: the query is dropped, nobody answers
    proc = sut.cli("set", "assist.method", "none", "--connect", ep, "--zenoh-config", str(etc / "monitor.json5"))
    assert proc.returncode == 1 and "no running node answered" in proc.stderr, proc.stdout + proc.stderr
    assert _status(monitor, ns, "assist")["method"] == "proposed"
    # the operator may
    proc = sut.cli(
        "set", "assist.method", "conventional", "--connect", ep, "--zenoh-config", str(etc / "operator.json5")
    )
    assert proc.returncode == 0 and "conventional" in proc.stdout, proc.stdout + proc.stderr
    wait_for(lambda: _status(monitor, ns, "assist")["method"] == "conventional", what="operator's set applied")

    # unknown credentials cannot even open a session
    with pytest.raises(BusError):
        _client(port, etc / "stranger.json5")


def test_plain_router_topology_drives(make_system, tmp_path):
    """deploy/router (no authentication) rendered for loopback: three client nodes through
    `ttc-assist router`, started nodes first (they wait for the router), remote status."""
    sut = make_system()
    site = deploy.Site(namespace=sut.namespace, router_host="127.0.0.1", router_port=sut.port_base, etc=str(tmp_path))
    deploy.write(deploy.render("router", site), tmp_path)
    for node in ("device", "robot", "assist"):
        sut.start("run", node, "--config", str(tmp_path / f"{node}.toml"))
    # A deliberate head start, not a wait for a condition: the scenario is "clients started before
    # the router exists" (connect.timeout_ms -1 makes them wait); any delay here is that scenario.
    time.sleep(1.0)
    sut.start("router", "--config", str(tmp_path / "router.toml"))
    router = f"tcp/127.0.0.1:{sut.port_base}"

    def through_the_router(st):
        nodes = ("device", "robot", "assist")
        return (
            st["nodes"]["robot"]["status"]["distance_m"] > 0.3
            and all(st["net"][n]["mode"] == "client" and len(st["net"][n]["links"]) == 1 for n in nodes)
            and st["net"]["router"]["mode"] == "router"
        )

    # awaited from a session of the test's own (the queries `status --connect` sends), not by a
    # CLI process per poll (~0.4 CPU-s each); then the command itself, once
    monitor = wait_for(lambda: ZenohBus({"mode": "client", "connect": [router]}), what="a client of the router")
    try:
        wait_for(
            lambda: through_the_router(collect_status(monitor, sut.config, timeout_s=1.0, net=True)),
            timeout_s=40,
            interval_s=0.5,
            what="driving through the plain router",
        )
    finally:
        monitor.close()
    proc = sut.cli("status", "--json", "--connect", router)
    assert proc.returncode == 0, proc.stderr
    assert through_the_router(json.loads(proc.stdout)), proc.stdout
