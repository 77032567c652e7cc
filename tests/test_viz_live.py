"""``ttc-assist view`` and ``up --foxglove``: a client speaking the Foxglove WebSocket protocol
connects to the live server, sees the channels advertised, subscribes and receives scans, and
setting a parameter through it changes the running system (through the nodes' validated path).

The client below is RFC 6455 by hand (stdlib only) and speaks what the Foxglove app speaks: the
handshake offering the ``foxglove.sdk.v1`` / ``foxglove.websocket.v1`` subprotocols, JSON control
messages and binary message data (opcode 1: uint32 subscription id, uint64 log time, payload).
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import signal
import socket
import struct
import time

from system import free_port_base, wait_for

GUID = "258EAFA5-E914-47DA-95CA-C5AB0DC85B11"
SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")


class FoxgloveWsClient:
    def __init__(self, host: str, port: int, timeout_s: float = 5.0):
        self.sock = socket.create_connection((host, port), timeout=timeout_s)
        key = base64.b64encode(os.urandom(16)).decode()
        req = (
            f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
            f"Sec-WebSocket-Protocol: {', '.join(SUBPROTOCOLS)}\r\n\r\n"
        )
        self.sock.sendall(req.encode())
        buf = b""
        while b"\r\n\r\n" not in buf:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("closed during the handshake")
            buf += chunk
        head, self._buf = buf.split(b"\r\n\r\n", 1)
        lines = head.decode().split("\r\n")
        if " 101 " not in lines[0] + " ":
            raise ConnectionError(f"handshake refused: {lines[0]}")
        headers = {k.strip().lower(): v.strip() for k, v in (ln.split(":", 1) for ln in lines[1:] if ":" in ln)}
        accept = base64.b64encode(hashlib.sha1((key + GUID).encode()).digest()).decode()
        if headers.get("sec-websocket-accept") != accept:
            raise ConnectionError("bad Sec-WebSocket-Accept")
        self.subprotocol = headers.get("sec-websocket-protocol")
        self.texts: list[dict] = []  # every JSON message received, in order
        self.binaries: list[tuple[int, int, bytes]] = []  # (subscription id, log time, payload)

    # ---- frames ---------------------------------------------------------------------------
    def _read(self, n: int) -> bytes:
        while len(self._buf) < n:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("connection closed")
            self._buf += chunk
        out, self._buf = self._buf[:n], self._buf[n:]
        return out

    def _frame(self) -> tuple[int, bool, bytes]:
        b0, b1 = self._read(2)
        n = b1 & 0x7F
        if n == 126:
            n = struct.unpack(">H", self._read(2))[0]
        elif n == 127:
            n = struct.unpack(">Q", self._read(8))[0]
        mask = self._read(4) if b1 & 0x80 else None
        data = self._read(n)
        if mask:
            data = bytes(c ^ mask[i % 4] for i, c in enumerate(data))
        return b0 & 0x0F, bool(b0 & 0x80), data

    def _send(self, opcode: int, data: bytes) -> None:
        mask = os.urandom(4)
        n = len(data)
        head = bytes([0x80 | opcode])
        if n < 126:
            head += bytes([0x80 | n])
        elif n < 65536:
            head += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            head += bytes([0x80 | 127]) + struct.pack(">Q", n)
        self.sock.sendall(head + mask + bytes(c ^ mask[i % 4] for i, c in enumerate(data)))

    def recv(self, timeout_s: float = 5.0):
        """The next message: a dict (JSON text) or (sub_id, log_time, payload) (binary op 1)."""
        self.sock.settimeout(timeout_s)
        opcode, parts = None, b""
        while True:
            op, fin, data = self._frame()
            if op == 0x9:  # ping
                self._send(0xA, data)
                continue
            if op == 0x8:
                raise ConnectionError("server closed the connection")
            if op in (0x1, 0x2):
                opcode, parts = op, data
            elif op == 0x0:
                parts += data
            if fin and opcode is not None:
                break
        if opcode == 0x1:
            msg = json.loads(parts)
            self.texts.append(msg)
            return msg
        if parts[0] == 1:
            sub, t = struct.unpack_from("<IQ", parts, 1)
            item = (sub, t, parts[13:])
            self.binaries.append(item)
            return item
        return ("binary-op", parts[0], parts[1:])

    def wait(self, pred, timeout_s: float = 10.0):
        """Receive until ``pred(message)`` is true; return that message."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no matching message")
            try:
                msg = self.recv(left)
            except socket.timeout:
                raise TimeoutError("no matching message") from None
            if pred(msg):
                return msg

    def send_json(self, obj) -> None:
        self._send(0x1, json.dumps(obj).encode())

    def close(self) -> None:
        try:
            self._send(0x8, b"")
        except OSError:
            pass
        self.sock.close()


# ================================================================== the tests
EXPECTED = {
    "/tf": "foxglove.FrameTransform",
    "/scan": "foxglove.LaserScan",
    "/world": "foxglove.SceneUpdate",
    "/world/movers": "foxglove.SceneUpdate",
    "/robot/movers": "ttc_assist.Movers",
    "/robot/footprint": "foxglove.SceneUpdate",
    "/robot/trail": "foxglove.SceneUpdate",
    "/assist/arcs": "foxglove.SceneUpdate",
    "/device/state": "ttc_assist.DeviceState",
    "/device/cmd_vel": "ttc_assist.CmdVel",
    "/robot/odom": "ttc_assist.Odom",
    "/robot/event": "ttc_assist.RobotEvent",
    "/assist/force": "ttc_assist.AssistForce",
    "/assist/debug": "ttc_assist.AssistDebug",
    "/system/params": "ttc_assist.Params",
}


def is_op(op, **fields):
    return lambda m: isinstance(m, dict) and m.get("op") == op and all(m.get(k) == v for k, v in fields.items())


def connect(port):
    client = wait_for(lambda: FoxgloveWsClient("127.0.0.1", port), what="Foxglove server accepting")
    info = client.wait(is_op("serverInfo"))
    adv = client.wait(is_op("advertise"))
    return client, info, {c["topic"]: c for c in adv["channels"]}


def param_values(client, request_id):
    msg = client.wait(is_op("parameterValues", id=request_id))
    return {p["name"]: p.get("value") for p in msg["parameters"]}


def test_live_view_advertises_streams_scans_and_sets_parameters(make_system):
    sut = make_system()
    sut.run_nodes()
    port = free_port_base(1)  # below the ephemeral range: no outgoing connection takes it
    view = sut.start("view", "--port", str(port))
    client, info, chans = connect(port)
    try:
        assert client.subprotocol in SUBPROTOCOLS
        assert "parameters" in info["capabilities"] and sut.namespace in info["name"]
        # the same channels and schemas as a recording
        assert {t: c["schemaName"] for t, c in chans.items() if t in EXPECTED} == EXPECTED
        assert chans["/scan"]["encoding"] == "protobuf" and chans["/robot/odom"]["encoding"] == "json"
        client.send_json(
            {
                "op": "subscribe",
                "subscriptions": [
                    {"id": 10, "channelId": chans["/scan"]["id"]},
                    {"id": 11, "channelId": chans["/assist/force"]["id"]},
                ],
            }
        )
        scans = []
        forces = []

        def got_enough(m):
            if isinstance(m, tuple):
                (scans if m[0] == 10 else forces).append(m)
            return len(scans) >= 5 and len(forces) >= 1

        client.wait(got_enough, timeout_s=15)
        t_now = time.time_ns()
        assert all(b"base_link" in payload and len(payload) > 1000 for _s, _t, payload in scans)
        assert all(0 < t_now - t < 30e9 for _s, t, _p in scans)  # log times on the wall clock
        assert [t for _s, t, _p in scans] == sorted(t for _s, t, _p in scans)
        force = json.loads(forces[0][2])
        assert force["method"] == "proposed" and force["case"] in (0, 1, 2)

        # parameters: read, set (validated by the node), refused, and an update from `ttc-assist set`
        client.send_json({"op": "getParameters", "parameterNames": [], "id": "all"})
        values = param_values(client, "all")
        assert values["assist.method"] == "proposed" and values["proposed.T_th"] == sut.config.proposed.T_th
        assert "latency.robot/scan.delay_ms" in values and "conventional.K_p" in values
        client.send_json({"op": "subscribeParameterUpdates", "parameterNames": ["assist.method"]})
        client.send_json(
            {"op": "setParameters", "id": "set1", "parameters": [{"name": "assist.method", "value": "conventional"}]}
        )
        assert param_values(client, "set1") == {"assist.method": "conventional"}
        wait_for(lambda: sut.node("assist")["method"] == "conventional", what="assist switched to conventional")
        wait_for(
            lambda: (
                forces.append(m := client.recv())
                or (isinstance(m, tuple) and m[0] == 11 and json.loads(m[2])["method"] == "conventional")
            ),
            what="forces from the conventional method",
        )

        client.send_json(
            {"op": "setParameters", "id": "bad", "parameters": [{"name": "assist.method", "value": "bogus"}]}
        )
        status = client.wait(is_op("status"))
        assert status["level"] == 2 and "refused" in status["message"] and "bogus" in status["message"]
        assert param_values(client, "bad") == {"assist.method": "conventional"}  # unchanged
        assert sut.node("assist")["method"] == "conventional"

        client.send_json(
            {"op": "setParameters", "id": "lat", "parameters": [{"name": "latency.robot/scan.delay_ms", "value": 30}]}
        )
        assert param_values(client, "lat") == {"latency.robot/scan.delay_ms": 30.0}
        assert sut.node("robot")["injected"]["robot/scan"]["delay_ms"] == 30.0

        assert sut.cli("set", "assist.method", "none").returncode == 0
        update = client.wait(
            lambda m: (
                isinstance(m, dict)
                and m.get("op") == "parameterValues"
                and "id" not in m
                and any(p["name"] == "assist.method" and p["value"] == "none" for p in m["parameters"])
            )
        )
        assert update
    finally:
        client.close()
    os.killpg(view.pid, signal.SIGTERM)
    assert view.wait(10) == 0
    assert "from Foxglove" in sut.outputs[view.pid].text()


def test_live_view_shows_the_movers_where_they_are(make_system):
    """On the crossing course the live view streams the movers' scene and their ground truth;
    each truth message is the world file's movers at the world time it carries."""
    import numpy as np

    from robot_sim.world import load_world

    sut = make_system("robot.world=crossing")
    sut.run_nodes()
    port = free_port_base(1)
    view = sut.start("view", "--port", str(port))
    client, _info, chans = connect(port)
    try:
        client.send_json(
            {
                "op": "subscribe",
                "subscriptions": [
                    {"id": 20, "channelId": chans["/world/movers"]["id"]},
                    {"id": 21, "channelId": chans["/robot/movers"]["id"]},
                ],
            }
        )
        got = {20: [], 21: []}

        def enough(m):
            if isinstance(m, tuple) and m[0] in got:
                got[m[0]].append(m[2])
            return len(got[20]) >= 5 and len(got[21]) >= 5

        client.wait(enough, timeout_s=20)
    finally:
        client.close()
    os.killpg(view.pid, signal.SIGTERM)
    assert view.wait(10) == 0
    spec = load_world("crossing")
    for payload in got[21]:
        doc = json.loads(payload)
        want = spec.mover_states(doc["world_t"])
        np.testing.assert_allclose(np.column_stack([doc["x"], doc["y"]]), want[:, :2], atol=1e-4)
    assert all(b"movers" in p and all(m.name.encode() in p for m in spec.movers) for p in got[20])


def test_up_with_foxglove_serves_the_system_it_starts(make_system):
    sut = make_system()
    port = free_port_base(1)  # below the ephemeral range: no outgoing connection takes it
    sut.start("up", "--foxglove", "--foxglove-port", str(port))
    client, _info, chans = connect(port)
    try:
        client.send_json({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": chans["/scan"]["id"]}]})
        sub, _t, payload = client.wait(lambda m: isinstance(m, tuple) and m[0] == 1, timeout_s=30)
        assert b"base_link" in payload
    finally:
        client.close()


def test_view_on_a_busy_port_is_one_clear_line(make_system):
    sut = make_system()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        proc = sut.cli("view", "--port", str(s.getsockname()[1]))
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].startswith("ttc-assist: error: cannot serve Foxglove WebSocket")
    assert "Traceback" not in proc.stderr
