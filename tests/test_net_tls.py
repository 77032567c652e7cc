"""TLS links (topology d): a throwaway CA and certificates made with openssl; a client that does
not trust the CA cannot connect, one that does can; with mutual TLS a client must also present a
certificate signed by that CA, and its common name is the identity the router sees (and the ACL
matches).  Then the shipped router-tls topology end to end: router, three nodes and the CLI."""

import json
import math
import shutil
import socket
import threading

import pytest

from daemon.net import deploy
from daemon.net.tls import make_ca, make_cert, make_pki
from daemon.remote import collect_status
from daemon.runtime.bus import BusError, ZenohBus
from system import wait_for

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is not installed")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _bus(mode, tmp, name, endpoint, tls, listen=False):
    path = tmp / f"{name}.json5"
    path.write_text(json.dumps({"transport": {"link": {"tls": tls}}}))
    ep = {"listen": [endpoint]} if listen else {"connect": [endpoint]}
    return ZenohBus({"mode": mode, "config_file": str(path), **ep})


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki")
    made = make_pki(d, ("router", "device"), {"router": ["127.0.0.1", "localhost"]}, ca_cn="ttc-test CA")
    other = tmp_path_factory.mktemp("other-ca")
    make_ca(other, "somebody else's CA")
    make_cert(other, "device")  # a "device" certificate from the wrong CA
    return {"dir": d, "other": other, **{k: tuple(map(str, v)) for k, v in made.items()}}


@pytest.mark.parametrize("mtls", [False, True], ids=["server-auth", "mutual"])
def test_tls_trust_decides_who_connects(pki, tmp_path, mtls):
    d, other = pki["dir"], pki["other"]
    ep = f"tls/127.0.0.1:{_free_port()}"
    server = _bus(
        "router",
        tmp_path,
        "server",
        ep,
        {
            "root_ca_certificate": str(d / "ca.pem"),
            "listen_private_key": str(d / "router.key"),
            "listen_certificate": str(d / "router.pem"),
            "enable_mtls": mtls,
        },
        listen=True,
    )
    try:

        def connect(name, **tls):
            return _bus("client", tmp_path, name, ep, {**tls, **({"enable_mtls": True} if mtls else {})})

        # no trust configured (WebPKI roots only) or another CA: the router's certificate is refused
        with pytest.raises(BusError):
            connect("no-ca")
        with pytest.raises(BusError):
            connect("other-ca", root_ca_certificate=str(other / "ca.pem"))
        good_cert = {"connect_private_key": str(d / "device.key"), "connect_certificate": str(d / "device.pem")}
        if mtls:
            # trusting the CA is not enough: no client certificate, or one from another CA, is refused
            with pytest.raises(BusError):
                connect("ca-only", root_ca_certificate=str(d / "ca.pem"))
            with pytest.raises(BusError):
                connect(
                    "rogue",
                    root_ca_certificate=str(d / "ca.pem"),
                    connect_private_key=str(other / "device.key"),
                    connect_certificate=str(other / "device.pem"),
                )
        client = connect("trusted", root_ca_certificate=str(d / "ca.pem"), **(good_cert if mtls else {}))
        try:
            assert client.routers() == [server.zid()]
            # a round trip over the TLS link
            q = server.queryable("tls/probe")
            stop = threading.Event()

            def serve():
                while not stop.is_set():
                    if (query := q.try_recv()) is not None:
                        query.reply(b"over tls")
                    stop.wait(0.005)

            t = threading.Thread(target=serve, daemon=True)
            t.start()
            assert [p for _, p in client.get("tls/probe", timeout_s=2.0)] == [b"over tls"]
            stop.set()
            t.join(1)
            seen = {lk.auth_identifier for lk in server.session.info.links()}
            # with mutual TLS the router knows the client by its certificate's common name
            assert seen == ({"device"} if mtls else {None})
            assert {lk.auth_identifier for lk in client.session.info.links()} == {"router"}
        finally:
            client.close()
    finally:
        server.close()


def test_router_tls_topology_end_to_end(make_system, tmp_path):
    """deploy/router-tls rendered for loopback: `ttc-assist certs`, `ttc-assist router`, three
    client nodes over mutual TLS (ACL by certificate CN), remote `ttc-assist status`."""
    sut = make_system()
    port = sut.port_base
    site = deploy.Site(namespace=sut.namespace, router_host="127.0.0.1", router_port=port, etc=str(tmp_path))
    deploy.write(deploy.render("router-tls", site), tmp_path)
    made = sut.cli("certs", "--out", str(tmp_path / "tls"), "--san", "router=127.0.0.1,localhost", "--days", "2")
    assert made.returncode == 0, made.stderr
    sut.start("router", "--config", str(tmp_path / "router.toml"))
    for node in ("robot", "assist", "device"):
        sut.start("run", node, "--config", str(tmp_path / f"{node}.toml"))
    endpoint, monitor_json5 = f"tls/127.0.0.1:{port}", str(tmp_path / "monitor.json5")
    args = ("--connect", endpoint, "--zenoh-config", monitor_json5)

    def healthy(st):
        # (the router's net document comes from a second query, which can miss a loaded second)
        return st.get("healthy") and "router" in st.get("net", {})

    def rtt_device_robot(st):  # the nodes measure their round trips to each other through the router
        return st["net"]["device"]["rtt_ms"].get("robot", {}).get("ok", 0) > 0

    # awaited from a session of the test's own with the monitor's certificate (the queries
    # `status --connect` sends), not by a CLI process per poll (~0.4 CPU-s each); then the command
    monitor = wait_for(
        lambda: ZenohBus({"mode": "client", "connect": [endpoint], "config_file": monitor_json5}),
        what="the monitor's TLS session to the router",
    )
    try:
        wait_for(
            lambda: (
                healthy(st := collect_status(monitor, sut.config, timeout_s=2.0, net=True)) and rtt_device_robot(st)
            ),
            timeout_s=40,
            interval_s=0.5,
            what="healthy over TLS through the router, with device -> robot round trips",
        )
    finally:
        monitor.close()

    def command():  # once, as a rule: again only when its router query missed a loaded second
        proc = sut.cli("status", "--json", *args, timeout=30)
        st = json.loads(proc.stdout) if proc.stdout.strip() else {}
        return proc.returncode == 0 and healthy(st) and rtt_device_robot(st) and st

    st = wait_for(command, timeout_s=40, interval_s=0.5, what="`status --json --connect` over TLS agreeing")
    router_links = st["net"]["router"]["links"]
    assert {lk["auth"] for lk in router_links} >= {"device", "robot", "assist", "monitor"}, router_links
    assert all(lk["src"].startswith("tls/") for lk in router_links)
    row = st["net"]["device"]["rtt_ms"]["robot"]
    # round trips were measured over the TLS route: a coherent row (how long they took on a loaded
    # machine is not asserted: one CI run saw a single 214 ms sample)
    assert 0.0 < row["min_ms"] <= row["p50_ms"] <= row["max_ms"] < math.inf, row
    text = sut.cli("status", *args).stdout
    assert "device -> robot" in text and "via router" in text and "authenticated as" in text, text
