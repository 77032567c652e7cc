"""Bus messages -> Foxglove channels.

One :class:`Converter` turns what crosses the bus (``{ns}/<suffix>`` payloads, decoded strictly
with :mod:`daemon.messages`) into messages on Foxglove channels.  The MCAP recorder and the live
WebSocket bridge both use it, so a recording and the live view have exactly the same channels
(:data:`CHANNELS`).

Well-known Foxglove schemas (protobuf, from ``foxglove-sdk``) where they fit:

==================  =======================  ==============================================
topic               schema                   content
==================  =======================  ==============================================
/tf                 foxglove.FrameTransform  ``world`` -> ``base_link`` from ``robot/odom``
/scan               foxglove.LaserScan       ``robot/scan`` in ``base_link`` (pose = LRF mount);
                                             the full beam grid, NaN where a beam had no return
/world              foxglove.SceneUpdate     walls, circles, start/finish lines, route
/world/movers       foxglove.SceneUpdate     moving obstacles from ``robot/movers`` (world frame):
                                             people as cylinders, carts as boxes, each with its
                                             velocity arrow (1 s of travel) and its name
/robot/footprint    foxglove.SceneUpdate     the footprint in ``base_link``, red while in contact
/robot/trail        foxglove.SceneUpdate     the path driven so far (world frame, 2 Hz)
/assist/arcs        foxglove.SceneUpdate     the N candidate arcs coloured by their TTC (red at 0,
                                             green at >= T_th), the chosen arc thick and cyan, the
                                             current motion's arc (yellow, to its collision point)
                                             and a "case / TTC" label
/assist/tracks      foxglove.SceneUpdate     the assist's tracks (proposed.moving_obstacles) in
                                             base_link: discs, velocity arrows, movers' paths
==================  =======================  ==============================================

Plottable JSON channels (JSON Schema), one per bus key, with the message's fields (``t`` is the
sender's stamp in ns; TTC +inf is ``null``): ``/device/state``, ``/device/cmd_vel``,
``/robot/odom``, ``/robot/event``, ``/robot/movers`` (ground truth), ``/assist/force`` (plus ``ttc_plot`` = TTC clipped at 14 s as
in the paper's Fig. 10(b), and ``T_th``), ``/assist/debug``, and ``/system/params`` (the
runtime parameters, nested by section, logged at the start and whenever they change).  A key
under the namespace that is none of these is recorded as schemaless JSON on ``/<suffix>``.

Times: every output carries ``log_time`` (when it reached the recorder, on the recording's
clock: wall-clock ns in real time, virtual ns in virtual time) and ``publish_time`` (the
sender's stamp moved onto the same clock by ``stamp_offset_ns``).  Timestamps inside the
Foxglove messages are publish times, so transforms, scans and arcs line up.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import math
from dataclasses import dataclass

import msgpack
import numpy as np
from foxglove import messages as fm

from daemon.messages import (
    AssistDebug,
    AssistForce,
    CmdVel,
    DecodeError,
    DeviceState,
    Movers,
    Odom,
    RobotEvent,
    Scan,
)

WORLD_FRAME = "world"
BASE_FRAME = "base_link"
TTC_PLOT_MAX_S = 14.0  # as daemon.report.figures.TTC_MAX_S: Fig. 10(b) shows TTC up to 14 s
TRAIL_PERIOD_NS = 500_000_000  # /robot/trail at 2 Hz
TRAIL_MIN_STEP_M = 0.02
TRAIL_MAX_POINTS = 4000
ARC_POINTS = 16
COLOR_LEVELS = 20  # TTC colour steps of T_th / 20


@dataclass(frozen=True)
class ChannelSpec:
    """One Foxglove channel: topic, encodings and schema (empty for schemaless JSON)."""

    topic: str
    message_encoding: str  # "protobuf" | "json"
    schema_name: str
    schema_encoding: str  # "protobuf" | "jsonschema" | ""
    schema_data: bytes
    source: str  # the bus key suffix it comes from, or what it is derived from
    doc: str = ""


@dataclass(frozen=True)
class Out:
    """One message for a channel."""

    topic: str
    data: bytes
    log_time: int
    publish_time: int


# --------------------------------------------------------------------------- channel table
def _proto(topic: str, cls: str, source: str, doc: str) -> ChannelSpec:
    s = getattr(fm, cls).get_schema()
    return ChannelSpec(topic, "protobuf", s.name, s.encoding, bytes(s.data), source, doc)


def _json(topic: str, title: str, props: dict, source: str, doc: str) -> ChannelSpec:
    schema = {
        "title": title,
        "description": doc,
        "type": "object",
        "properties": {k: (v if isinstance(v, dict) else {"type": v}) for k, v in props.items()},
    }
    return ChannelSpec(topic, "json", title, "jsonschema", json.dumps(schema).encode(), source, doc)


_NUM, _INT, _BOOL, _STR = "number", "integer", "boolean", "string"
_NUMS = {"type": "array", "items": {"type": "number"}}
_TTC = {"type": ["number", "null"], "description": "s; null = +inf (no collision predicted)"}


def _build_channels() -> dict[str, ChannelSpec]:
    specs = [
        _proto("/tf", "FrameTransform", "robot/odom", "robot pose: world -> base_link"),
        _proto("/scan", "LaserScan", "robot/scan", "LRF scan in base_link (pose = mount); NaN = no return"),
        _proto("/world", "SceneUpdate", "robot.world", "walls, circles, start/finish lines, route"),
        _proto("/world/movers", "SceneUpdate", "robot/movers", "moving obstacles with velocity arrows"),
        _proto("/robot/footprint", "SceneUpdate", "robot/odom", "footprint in base_link; red while in contact"),
        _proto("/robot/trail", "SceneUpdate", "robot/odom", "path driven so far"),
        _proto(
            "/assist/arcs", "SceneUpdate", "assist/debug", "candidate arcs coloured by TTC, chosen arc, current motion"
        ),
        _proto("/assist/tracks", "SceneUpdate", "assist/debug", "tracked obstacles, velocity arrows, predicted paths"),
        _json(
            "/device/state",
            "ttc_assist.DeviceState",
            {
                "t": _INT,
                "seq": _INT,
                "x1": _NUM,
                "x2": _NUM,
                "f_cmd_v": _NUM,
                "f_cmd_omega": _NUM,
                "f_op_v": _NUM,
                "f_op_omega": _NUM,
                "v_cmd": _NUM,
                "omega_cmd": _NUM,
            },
            "device/state",
            "handle positions (m), force command and RFOB operator force (N), velocity commands",
        ),
        _json(
            "/device/cmd_vel",
            "ttc_assist.CmdVel",
            {"t": _INT, "seq": _INT, "v": _NUM, "omega": _NUM},
            "device/cmd_vel",
            "velocity command (m/s, rad/s)",
        ),
        _json(
            "/robot/odom",
            "ttc_assist.Odom",
            {"t": _INT, "seq": _INT, "x": _NUM, "y": _NUM, "theta": _NUM, "v": _NUM, "omega": _NUM, "collided": _BOOL},
            "robot/odom",
            "robot pose (m, rad) and response velocities (m/s, rad/s)",
        ),
        _json(
            "/robot/event",
            "ttc_assist.RobotEvent",
            {"t": _INT, "seq": _INT, "kind": _STR, "x": _NUM, "y": _NUM},
            "robot/event",
            "collision, start_line, finish_line",
        ),
        _json(
            "/robot/movers",
            "ttc_assist.Movers",
            {"t": _INT, "seq": _INT, "world_t": _NUM, **{k: _NUMS for k in ("x", "y", "vx", "vy", "yaw")}},
            "robot/movers",
            "moving obstacles' ground truth at world time world_t (s): position (m), velocity (m/s), heading (rad)",
        ),
        _json(
            "/assist/force",
            "ttc_assist.AssistForce",
            {
                "t": _INT,
                "seq": _INT,
                "f_v": _NUM,
                "f_omega": _NUM,
                "case": _INT,
                "ttc": _TTC,
                "ttc_plot": {"type": "number", "description": f"TTC clipped at {TTC_PLOT_MAX_S:g} s"},
                "T_th": _NUM,
                "state": _STR,
                "method": _STR,
                "scan_t": _INT,
            },
            "assist/force",
            "assist force command (N), case, TTC (s)",
        ),
        _json(
            "/assist/debug",
            "ttc_assist.AssistDebug",
            {
                "t": _INT,
                "seq": _INT,
                "arc_omega": {"type": "array", "items": {"type": "number"}},
                "arc_ttc": {"type": "array", "items": _TTC},
                "chosen": _INT,
            },
            "assist/debug",
            "candidate arcs (rad/s) and their TTCs (s); chosen index or -1",
        ),
        _json("/system/params", "ttc_assist.Params", {}, "{node}/config", "runtime parameters by section"),
    ]
    return {s.topic: s for s in specs}


_CHANNELS: dict[str, ChannelSpec] | None = None


def channels() -> dict[str, ChannelSpec]:
    """Every known channel, by topic (built once; needs ``foxglove-sdk`` for the schemas)."""
    global _CHANNELS
    if _CHANNELS is None:
        _CHANNELS = _build_channels()
    return _CHANNELS


#: bus key suffix -> (message class, JSON topic)
KEY_TYPES = {
    "device/cmd_vel": CmdVel,
    "device/state": DeviceState,
    "robot/odom": Odom,
    "robot/scan": Scan,
    "robot/event": RobotEvent,
    "robot/movers": Movers,
    "assist/force": AssistForce,
    "assist/debug": AssistDebug,
}


def generic_spec(suffix: str) -> ChannelSpec:
    """A schemaless JSON channel for a key under the namespace that is not a known message."""
    return ChannelSpec("/" + suffix.strip("/"), "json", "", "", b"", suffix, "unknown key, msgpack as JSON")


# --------------------------------------------------------------------------- small helpers
def _ts(ns: int):
    ns = max(0, int(ns))
    return fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def _quat(yaw: float):
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))


def _pose(x=0.0, y=0.0, z=0.0, yaw=0.0):
    return fm.Pose(position=fm.Vector3(x=float(x), y=float(y), z=float(z)), orientation=_quat(yaw))


def _color(r, g, b, a=1.0):
    return fm.Color(r=float(r), g=float(g), b=float(b), a=float(a))


def _pt(x, y, z=0.0):
    return fm.Point3(x=float(x), y=float(y), z=float(z))


def _scene(t: int, frame_id: str, entity_id: str, **primitives) -> bytes:
    """An encoded SceneUpdate of one entity stamped ``t`` (ns)."""
    ent = fm.SceneEntity(timestamp=_ts(t), frame_id=frame_id, id=entity_id, **primitives)
    return fm.SceneUpdate(entities=[ent]).encode()


def _velocity_arrow(x, y, z, vx, vy, head: float, color) -> list:
    """An arrow from (x, y, z) along (vx, vy), as long as 1 s of travel (head ``head`` m long,
    shaft 0.3 and head 0.9 of it wide), or none below 1 mm/s (no direction to draw)."""
    speed = math.hypot(vx, vy)
    if speed <= 1e-3:
        return []
    return [
        fm.ArrowPrimitive(
            pose=_pose(x, y, z, math.atan2(vy, vx)),
            shaft_length=max(speed - head, 0.01),
            shaft_diameter=0.3 * head,
            head_length=head,
            head_diameter=0.9 * head,
            color=color,
        )
    ]


def tracks_scene(flat, t: int, horizon_s: float = 3.0) -> bytes:
    """The assist's tracks (:attr:`daemon.messages.AssistDebug.tracks`) in base_link: a disc of
    each track's radius (orange if predicted as a mover, grey if not), its velocity arrow (1 s of
    travel) and, for a mover, its predicted path over ``horizon_s`` (the [tracking] horizon)."""
    cylinders, arrows, lines = [], [], []
    for x, y, vx, vy, r, mover in np.asarray(flat, float).reshape(-1, 6).tolist():
        col = _color(1.0, 0.45, 0.1, 0.6) if mover else _color(0.6, 0.6, 0.6, 0.4)
        d = fm.Vector3(x=2 * r, y=2 * r, z=0.05)
        cylinders.append(
            fm.CylinderPrimitive(pose=_pose(x, y, 0.03), size=d, bottom_scale=1.0, top_scale=1.0, color=col)
        )
        arrows.extend(_velocity_arrow(x, y, 0.08, vx, vy, 0.08, col))
        if mover:
            end = _pt(x + vx * horizon_s, y + vy * horizon_s, 0.06)
            lines.append(
                fm.LinePrimitive(
                    type=fm.LinePrimitiveLineType.LineStrip, thickness=0.015, points=[_pt(x, y, 0.06), end], color=col
                )
            )
    return _scene(t, BASE_FRAME, "tracks", cylinders=cylinders, arrows=arrows, lines=lines)


def _finite_or_none(x: float):
    return float(x) if math.isfinite(x) else None


def ttc_color(ttc: float, t_th: float):
    """Red at TTC 0, through yellow, to green at TTC >= T_th."""
    s = 1.0 if not math.isfinite(ttc) else max(0.0, min(1.0, ttc / t_th if t_th > 0 else 1.0))
    return _color(min(1.0, 2.0 * (1.0 - s)), min(1.0, 2.0 * s), 0.1, 0.9)


def arc_points(curvature: float, length: float, n: int = ARC_POINTS, z: float = 0.02) -> list:
    """Points along an arc from the robot centre (base_link), curvature 1/m (+ = left)."""
    s = np.linspace(0.0, length, n)  # a negative length runs backwards
    if abs(curvature) < 1e-9:
        xs, ys = s, np.zeros_like(s)
    else:
        xs, ys = np.sin(curvature * s) / curvature, (1.0 - np.cos(curvature * s)) / curvature
    return [_pt(x, y, z) for x, y in zip(xs.tolist(), ys.tolist())]


def _jsonable(v):
    """msgpack-decoded value -> JSON (bytes: float32 list when the length fits, else base64)."""
    if isinstance(v, bytes):
        if len(v) % 4 == 0:
            return [_finite_or_none(x) for x in np.frombuffer(v, "<f4").tolist()]
        return base64.b64encode(v).decode()
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, float):
        return _finite_or_none(v)
    return v


def _grid_index(grid: np.ndarray, angles: np.ndarray) -> np.ndarray | None:
    """Index of each angle on an even grid, or None when some angle is off it."""
    n = grid.size
    if n == 1:
        return np.zeros(angles.size, np.int64) if np.allclose(angles, grid[0]) and angles.size == 1 else None
    inc = (grid[-1] - grid[0]) / (n - 1)
    if inc == 0:
        return None
    idx = np.rint((angles - grid[0]) / inc).astype(np.int64)
    if (idx < 0).any() or (idx >= n).any() or (np.abs(angles - (grid[0] + idx * inc)) > 0.25 * abs(inc)).any():
        return None
    return idx


def _own_grid(angles: np.ndarray) -> np.ndarray:
    """An even grid through a scan's own angles (smallest spacing), capped at 100000 beams."""
    lo, hi = float(angles.min()), float(angles.max())
    d = np.diff(np.unique(angles))
    d = d[d > 1e-9]
    if not d.size:
        return np.array([lo])
    inc = float(d.min())
    n = min(100000, int(round((hi - lo) / inc)) + 1)
    return np.linspace(lo, lo + inc * (n - 1), n)


def _dumps(obj) -> bytes:
    return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode()


def runtime_params_from_config(config) -> dict:
    """The runtime parameters as the nodes would report them, from a config (virtual runs)."""
    from daemon.config import LINKS
    from daemon.runtime.host import NODE_NAMES, node_class

    d = config.to_dict()
    out: dict = {}
    for name in NODE_NAMES:
        for section in node_class(name).runtime_sections:
            out[section] = d[section]
    out["latency"] = {link: dataclasses.asdict(config.latency.of(link)) for link in LINKS}
    return out


# --------------------------------------------------------------------------- the converter
class Converter:
    """Stateful conversion of one system's bus traffic (see the module doc).

    ``stamp_offset_ns`` moves the senders' stamps onto the recording's clock (real time: wall
    minus monotonic on this host; virtual time: 0).  ``convert`` returns the outputs for one
    sample; ``initial`` the static scene; ``params`` an update of ``/system/params``.
    Rejected payloads are counted in ``rejected`` per key and produce nothing.
    """

    def __init__(self, config, *, stamp_offset_ns: int = 0, world=None):
        from daemon.assist.proposed import candidate_curvatures, candidate_ranges
        from robot_sim.lrf import beam_angles

        self.config = config
        self.stamp_offset_ns = int(stamp_offset_ns)
        self._candidate = (candidate_curvatures, candidate_ranges)
        if world is None:
            from robot_sim.world import load_world

            try:
                world = load_world(config.robot.world)
            except (FileNotFoundError, ValueError):
                world = None
        self.world = world
        self.T_th = float(config.proposed.T_th)
        self.R_th = float(config.proposed.R_th)
        self.D = float(config.robot.D)
        self.length = float(config.robot.length)
        grid = np.asarray(beam_angles(config.lrf), dtype=float)
        self._grid = grid
        self._arc_cache: tuple | None = None
        self.last_odom: Odom | None = None
        self._collided: bool | None = None
        self._trail: list[tuple[float, float]] = []
        self._trail_pub = -(10**19)
        self._arcs_shown = False
        self._tracks_shown = False
        self.rejected: dict[str, int] = {}
        self.extra: dict[str, ChannelSpec] = {}  # schemaless channels met so far
        self.params_doc: dict | None = None

    # ---- entry points ---------------------------------------------------------------------
    def initial(self, log_time: int) -> list[Out]:
        """The static scene: world, footprint (not in contact)."""
        outs = []
        if self.world is not None:
            outs.append(Out("/world", self._world_scene(log_time), log_time, log_time))
        outs.append(Out("/robot/footprint", self._footprint(False, log_time), log_time, log_time))
        return outs

    def params(self, nested: dict, log_time: int) -> list[Out]:
        """``/system/params`` from the runtime parameters (nested by section); also picks up
        T_th and R_th for the plots and arcs."""
        self.params_doc = nested
        p = nested.get("proposed", {})
        if isinstance(p.get("T_th"), (int, float)) and p["T_th"] > 0:
            self.T_th = float(p["T_th"])
        if isinstance(p.get("R_th"), (int, float)) and p["R_th"] > 0 and p["R_th"] != self.R_th:
            self.R_th = float(p["R_th"])
            self._arc_cache = None
        return [Out("/system/params", _dumps(_jsonable(nested)), log_time, log_time)]

    def replay_static(self, log_time: int) -> list[Out]:
        """What a client joining late needs: world, footprint, trail, parameters."""
        outs = self.initial(log_time)
        if self._collided:
            outs[-1] = Out("/robot/footprint", self._footprint(True, log_time), log_time, log_time)
        if self._trail:
            outs.append(Out("/robot/trail", self._trail_scene(log_time), log_time, log_time))
        if self.params_doc is not None:
            outs.append(Out("/system/params", _dumps(_jsonable(self.params_doc)), log_time, log_time))
        return outs

    def convert(self, suffix: str, payload: bytes, log_time: int) -> list[Out]:
        cls = KEY_TYPES.get(suffix)
        if cls is None:
            return self._generic(suffix, payload, log_time)
        try:
            msg = cls.from_bytes(payload)
        except DecodeError:
            self.rejected[suffix] = self.rejected.get(suffix, 0) + 1
            return []
        return self.convert_message(suffix, msg, log_time)

    def convert_message(self, suffix: str, msg, log_time: int) -> list[Out]:
        """Outputs for one decoded message (``suffix`` = its key under the namespace)."""
        pub = msg.t + self.stamp_offset_ns
        if suffix == "robot/scan":
            return [Out("/scan", self._scan(msg, pub), log_time, pub)]
        if suffix == "robot/odom":
            return self._odom(msg, log_time, pub)
        if suffix == "device/state":
            return [
                Out(
                    "/device/state",
                    _dumps(
                        {
                            "t": msg.t,
                            "seq": msg.seq,
                            "x1": msg.x1,
                            "x2": msg.x2,
                            "f_cmd_v": msg.f_cmd_v,
                            "f_cmd_omega": msg.f_cmd_omega,
                            "f_op_v": msg.f_op_v,
                            "f_op_omega": msg.f_op_omega,
                            "v_cmd": msg.v_cmd,
                            "omega_cmd": msg.omega_cmd,
                        }
                    ),
                    log_time,
                    pub,
                )
            ]
        if suffix == "device/cmd_vel":
            return [
                Out(
                    "/device/cmd_vel",
                    _dumps({"t": msg.t, "seq": msg.seq, "v": msg.v, "omega": msg.omega}),
                    log_time,
                    pub,
                )
            ]
        if suffix == "assist/force":
            return self._force(msg, log_time, pub)
        if suffix == "assist/debug":
            return self._debug(msg, log_time, pub)
        if suffix == "robot/movers":
            return self._movers(msg, log_time, pub)
        if suffix == "robot/event":
            return [
                Out(
                    "/robot/event",
                    _dumps({"t": msg.t, "seq": msg.seq, "kind": msg.kind, "x": msg.x, "y": msg.y}),
                    log_time,
                    pub,
                )
            ]
        raise KeyError(suffix)

    # ---- per message ----------------------------------------------------------------------
    def _generic(self, suffix: str, payload: bytes, log_time: int) -> list[Out]:
        spec = self.extra.get(suffix)
        if spec is None:
            spec = self.extra[suffix] = generic_spec(suffix)
        try:
            obj = msgpack.unpackb(payload, raw=False, strict_map_key=False)
            doc = _jsonable(obj) if isinstance(obj, dict) else {"value": _jsonable(obj)}
        except Exception:  # not msgpack: keep the bytes
            doc = {"raw_base64": base64.b64encode(payload).decode()}
        t = doc.get("t") if isinstance(doc, dict) else None
        pub = int(t) + self.stamp_offset_ns if isinstance(t, int) and t >= 0 else log_time
        return [Out(spec.topic, _dumps(doc), log_time, pub)]

    def _scan(self, m: Scan, pub: int) -> bytes:
        start, end, ranges = self.beam_grid(np.asarray(m.angles, dtype=float), np.asarray(m.ranges, dtype=float))
        return fm.LaserScan(
            timestamp=_ts(pub),
            frame_id=BASE_FRAME,
            pose=_pose(m.mount_x, m.mount_y, 0.05, m.mount_yaw),
            start_angle=start,
            end_angle=end,
            ranges=ranges,
        ).encode()

    def beam_grid(self, angles: np.ndarray, ranges: np.ndarray) -> tuple[float, float, list]:
        """The returned beams on an evenly spaced grid (what LaserScan needs): the configured
        LRF's beam angles when the scan fits them, else a grid from the scan's own smallest
        spacing; beams without a return are NaN (Foxglove draws nothing for them)."""
        if angles.size == 0:
            g = self._grid
            return float(g[0]), float(g[-1]), [math.nan] * g.size
        for make in (lambda: self._grid, lambda: _own_grid(angles)):
            grid = make()
            idx = _grid_index(grid, angles)
            if idx is not None:
                full = np.full(grid.size, np.nan)
                full[idx] = ranges
                return float(grid[0]), float(grid[-1]), full.tolist()
        return float(angles[0]), float(angles[-1]), ranges.tolist()  # unreachable: own grid fits

    def _odom(self, m: Odom, log_time: int, pub: int) -> list[Out]:
        self.last_odom = m
        fm_ft = fm.FrameTransform(
            timestamp=_ts(pub),
            parent_frame_id=WORLD_FRAME,
            child_frame_id=BASE_FRAME,
            translation=fm.Vector3(x=m.x, y=m.y, z=0.0),
            rotation=_quat(m.theta),
        )
        outs = [
            Out(
                "/robot/odom",
                _dumps(
                    {
                        "t": m.t,
                        "seq": m.seq,
                        "x": m.x,
                        "y": m.y,
                        "theta": m.theta,
                        "v": m.v,
                        "omega": m.omega,
                        "collided": m.collided,
                    }
                ),
                log_time,
                pub,
            ),
            Out("/tf", fm_ft.encode(), log_time, pub),
        ]
        if m.collided != self._collided:
            self._collided = m.collided
            outs.append(Out("/robot/footprint", self._footprint(m.collided, pub), log_time, pub))
        tr = self._trail
        if not tr or math.hypot(m.x - tr[-1][0], m.y - tr[-1][1]) >= TRAIL_MIN_STEP_M:
            tr.append((m.x, m.y))
            if len(tr) > TRAIL_MAX_POINTS:
                del tr[1:-1:2]
        if log_time - self._trail_pub >= TRAIL_PERIOD_NS and len(tr) > 1:
            self._trail_pub = log_time
            outs.append(Out("/robot/trail", self._trail_scene(pub), log_time, pub))
        return outs

    def _force(self, m: AssistForce, log_time: int, pub: int) -> list[Out]:
        doc = {
            "t": m.t,
            "seq": m.seq,
            "f_v": m.f_v,
            "f_omega": m.f_omega,
            "case": m.case,
            "ttc": _finite_or_none(m.ttc),
            "ttc_plot": min(m.ttc, TTC_PLOT_MAX_S),
            "T_th": self.T_th,
            "state": m.state,
            "method": m.method,
            "scan_t": m.scan_t,
        }
        outs = [Out("/assist/force", _dumps(doc), log_time, pub)]
        outs.append(Out("/assist/arcs", self._motion_scene(m, pub), log_time, pub))
        if m.state != "ok" and self._arcs_shown:
            self._arcs_shown = False
            dele = fm.SceneEntityDeletion(timestamp=_ts(pub), id="arcs")
            outs.append(Out("/assist/arcs", fm.SceneUpdate(deletions=[dele]).encode(), log_time, pub))
        return outs

    def _debug(self, m: AssistDebug, log_time: int, pub: int) -> list[Out]:
        doc = {
            "t": m.t,
            "seq": m.seq,
            "arc_omega": [float(x) for x in np.asarray(m.arc_omega, float).tolist()],
            "arc_ttc": [_finite_or_none(x) for x in np.asarray(m.arc_ttc, float).tolist()],
            "chosen": m.chosen,
        }
        outs = [Out("/assist/debug", _dumps(doc), log_time, pub)]
        outs.append(Out("/assist/arcs", self._arcs_scene(m, pub), log_time, pub))
        if len(m.tracks) or self._tracks_shown:  # one empty update clears the last tracks
            outs.append(Out("/assist/tracks", tracks_scene(m.tracks, pub), log_time, pub))
            self._tracks_shown = bool(len(m.tracks))
        self._arcs_shown = True
        return outs

    def _movers(self, m: Movers, log_time: int, pub: int) -> list[Out]:
        cols = {k: np.asarray(getattr(m, k), float).tolist() for k in ("x", "y", "vx", "vy", "yaw")}
        doc = {"t": m.t, "seq": m.seq, "world_t": m.world_t, **cols}
        return [
            Out("/robot/movers", _dumps(doc), log_time, pub),
            Out("/world/movers", self._movers_scene(cols, pub), log_time, pub),
        ]

    # ---- scenes ---------------------------------------------------------------------------
    def _movers_scene(self, cols: dict, t: int) -> bytes:
        """People as cylinders, carts as boxes (shapes from the world file; a 0.3 m cylinder for
        a mover it does not list), each with a velocity arrow of 1 s of travel and its name."""
        known = self.world.movers if self.world is not None else ()
        col = _color(1.0, 0.45, 0.1, 0.9)
        cubes, cylinders, arrows, texts = [], [], [], []
        rows = zip(cols["x"], cols["y"], cols["vx"], cols["vy"], cols["yaw"])
        for i, (x, y, vx, vy, yaw) in enumerate(rows):
            mv = known[i] if i < len(known) else None
            sx, sy = mv.size if mv is not None else (0.3, 0.3)
            if mv is not None and mv.shape == "box":
                cubes.append(
                    fm.CubePrimitive(pose=_pose(x, y, 0.4, yaw), size=fm.Vector3(x=sx, y=sy, z=0.8), color=col)
                )
            else:
                size = fm.Vector3(x=sx, y=sy, z=1.7)
                cylinders.append(
                    fm.CylinderPrimitive(pose=_pose(x, y, 0.85), size=size, bottom_scale=1.0, top_scale=1.0, color=col)
                )
            arrows.extend(_velocity_arrow(x, y, 0.05, vx, vy, 0.1, _color(1.0, 0.85, 0.0, 1.0)))
            label = mv.name if mv is not None else f"mover {i}"
            texts.append(
                fm.TextPrimitive(
                    pose=_pose(x, y, 1.9),
                    billboard=True,
                    font_size=12.0,
                    scale_invariant=True,
                    color=col,
                    text=f"{label} {math.hypot(vx, vy):.1f} m/s",
                )
            )
        return _scene(t, WORLD_FRAME, "movers", cubes=cubes, cylinders=cylinders, arrows=arrows, texts=texts)

    def _world_scene(self, t: int) -> bytes:
        w = self.world
        grey = _color(0.55, 0.57, 0.62, 1.0)
        cubes = []
        for ax, ay, bx, by in np.asarray(w.segments, float).tolist():
            L = math.hypot(bx - ax, by - ay)
            if L <= 1e-9:
                continue
            cubes.append(
                fm.CubePrimitive(
                    pose=_pose(0.5 * (ax + bx), 0.5 * (ay + by), 0.1, math.atan2(by - ay, bx - ax)),
                    size=fm.Vector3(x=L, y=0.03, z=0.2),
                    color=grey,
                )
            )
        cylinders = [
            fm.CylinderPrimitive(
                pose=_pose(cx, cy, 0.1),
                size=fm.Vector3(x=2 * r, y=2 * r, z=0.2),
                bottom_scale=1.0,
                top_scale=1.0,
                color=grey,
            )
            for cx, cy, r in np.asarray(w.circles, float).tolist()
        ]
        lines, texts = [], []
        for name, seg, col in (
            ("start", w.start_line, _color(0.1, 0.8, 0.2)),
            ("finish", w.finish_line, _color(0.9, 0.2, 0.2)),
        ):
            (x0, y0), (x1, y1) = np.asarray(seg, float).tolist()
            lines.append(
                fm.LinePrimitive(
                    type=fm.LinePrimitiveLineType.LineStrip,
                    thickness=0.04,
                    points=[_pt(x0, y0, 0.01), _pt(x1, y1, 0.01)],
                    color=col,
                )
            )
            texts.append(
                fm.TextPrimitive(
                    pose=_pose(0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.3),
                    billboard=True,
                    font_size=14.0,
                    scale_invariant=True,
                    color=col,
                    text=name,
                )
            )
        route = np.asarray(w.route, float)
        if route.shape[0] > 1:
            lines.append(
                fm.LinePrimitive(
                    type=fm.LinePrimitiveLineType.LineStrip,
                    thickness=0.01,
                    points=[_pt(x, y, 0.005) for x, y in route.tolist()],
                    color=_color(0.4, 0.6, 1.0, 0.5),
                )
            )
        return _scene(t, WORLD_FRAME, "world", cubes=cubes, cylinders=cylinders, lines=lines, texts=texts)

    def _footprint(self, collided: bool, t: int) -> bytes:
        hx, hy = 0.5 * self.length, self.D
        rgb = (0.95, 0.15, 0.15) if collided else (0.2, 0.5, 1.0)
        col = _color(*rgb, 0.9)
        body = fm.CubePrimitive(
            pose=_pose(0.0, 0.0, 0.025), size=fm.Vector3(x=2 * hx, y=2 * hy, z=0.05), color=_color(*rgb, 0.35)
        )
        outline = fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineLoop,
            thickness=0.015,
            points=[_pt(hx, hy, 0.05), _pt(-hx, hy, 0.05), _pt(-hx, -hy, 0.05), _pt(hx, -hy, 0.05)],
            color=col,
        )
        heading = fm.ArrowPrimitive(
            pose=_pose(0.0, 0.0, 0.06),
            shaft_length=0.6 * hx,
            shaft_diameter=0.02,
            head_length=0.4 * hx,
            head_diameter=0.06,
            color=col,
        )
        lrf = self.config.lrf
        sensor = fm.CylinderPrimitive(
            pose=_pose(lrf.mount_x, lrf.mount_y, 0.05),
            size=fm.Vector3(x=0.06, y=0.06, z=0.05),
            bottom_scale=1.0,
            top_scale=1.0,
            color=_color(0.1, 0.1, 0.1, 1.0),
        )
        ent = fm.SceneEntity(
            timestamp=_ts(t),
            frame_id=BASE_FRAME,
            id="footprint",
            frame_locked=True,
            cubes=[body],
            lines=[outline],
            arrows=[heading],
            cylinders=[sensor],
        )
        return fm.SceneUpdate(entities=[ent]).encode()

    def _trail_scene(self, t: int) -> bytes:
        line = fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineStrip,
            thickness=0.02,
            points=[_pt(x, y, 0.01) for x, y in self._trail],
            color=_color(1.0, 0.5, 0.0, 0.9),
        )
        ent = fm.SceneEntity(timestamp=_ts(t), frame_id=WORLD_FRAME, id="trail", lines=[line])
        return fm.SceneUpdate(entities=[ent]).encode()

    def _arc_lines(self, n: int) -> list:
        """Per candidate arc: its points (base_link, static) and a cache of its line primitive
        per colour level, so a scene at 40 Hz costs list look-ups, not geometry."""
        key = (n, self.R_th, self.T_th)
        if self._arc_cache is None or self._arc_cache[0] != key:
            curv_fn, ranges_fn = self._candidate
            curv, lengths = curv_fn(n, self.R_th), ranges_fn(n, self.R_th) + 0.5 * self.length
            pts = [arc_points(float(curv[i]), float(lengths[i]), z=0.02) for i in range(n)]
            chosen = [
                fm.LinePrimitive(
                    type=fm.LinePrimitiveLineType.LineStrip,
                    thickness=0.035,
                    points=arc_points(float(curv[i]), float(lengths[i]), z=0.03),
                    color=_color(0.0, 0.9, 1.0, 1.0),
                )
                for i in range(n)
            ]
            self._arc_cache = (key, pts, chosen, {})
        return self._arc_cache

    def _arcs_scene(self, m: AssistDebug, t: int) -> bytes:
        n = len(m.arc_omega)
        lines = []
        if n >= 3:
            _key, pts, chosen_lines, by_level = self._arc_lines(n)
            ttc = np.asarray(m.arc_ttc, float)
            with np.errstate(invalid="ignore"):
                levels = (
                    np.where(
                        np.isfinite(ttc),
                        np.clip(np.rint(ttc / self.T_th * COLOR_LEVELS), 0, COLOR_LEVELS),
                        COLOR_LEVELS,
                    )
                    .astype(int)
                    .tolist()
                )
            for i in range(n):
                if i == m.chosen:
                    lines.append(chosen_lines[i])
                    continue
                line = by_level.get((i, levels[i]))
                if line is None:
                    line = by_level[(i, levels[i])] = fm.LinePrimitive(
                        type=fm.LinePrimitiveLineType.LineStrip,
                        thickness=0.012,
                        points=pts[i],
                        color=ttc_color(levels[i] / COLOR_LEVELS * self.T_th, self.T_th),
                    )
                lines.append(line)
        ent = fm.SceneEntity(timestamp=_ts(t), frame_id=BASE_FRAME, id="arcs", frame_locked=True, lines=lines)
        return fm.SceneUpdate(entities=[ent]).encode()

    def _motion_scene(self, m: AssistForce, t: int) -> bytes:
        """The current motion's arc, to its collision point (v * TTC; v * T_th if farther),
        and a label with the case and TTC."""
        lines, texts = [], []
        o = self.last_odom
        if o is not None and abs(o.v) > 1e-3:
            reach = abs(o.v) * (min(m.ttc, self.T_th) if math.isfinite(m.ttc) else self.T_th)
            k = o.omega / o.v
            pts = arc_points(k, math.copysign(min(reach, 5.0), o.v), z=0.04)  # reversing: drawn backwards
            lines.append(
                fm.LinePrimitive(
                    type=fm.LinePrimitiveLineType.LineStrip,
                    thickness=0.02,
                    points=pts,
                    color=_color(1.0, 0.85, 0.0, 1.0),
                )
            )
        ttc_txt = "inf" if not math.isfinite(m.ttc) else f"{m.ttc:.1f} s"
        texts.append(
            fm.TextPrimitive(
                pose=_pose(0.0, 0.0, 0.5),
                billboard=True,
                font_size=14.0,
                scale_invariant=True,
                color=_color(1.0, 1.0, 1.0, 1.0),
                text=f"{m.method} · case {m.case} · TTC {ttc_txt}" + ("" if m.state == "ok" else f" · {m.state}"),
            )
        )
        ent = fm.SceneEntity(
            timestamp=_ts(t), frame_id=BASE_FRAME, id="motion", frame_locked=True, lines=lines, texts=texts
        )
        return fm.SceneUpdate(entities=[ent]).encode()
