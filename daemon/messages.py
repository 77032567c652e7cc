"""Wire messages shared by the device, the robot and the assist.

One frozen dataclass per message.  Each field is declared with :func:`wire`, which gives its
short msgpack key and its *kind* (how it is checked and encoded); one generic encoder and one
generic decoder serve every message.

* ``to_bytes()`` packs a msgpack map ``{short_key: value}``.  Arrays travel as little-endian
  float32 bytes (msgpack ``bin``), never as lists.
* ``from_bytes(data)`` validates strictly and raises :class:`DecodeError` (a ``ValueError``)
  naming the field on: not bytes, longer than the message's bound, not msgpack, not a map, a
  nested container (message maps are flat), missing key, unknown key, wrong type (``bool`` is
  not a number; ``int`` is accepted for ``float``), an integer outside its range, NaN/Inf where
  a finite number is required, arrays of the wrong length or with bad values.  It never raises
  anything else.  Decoded arrays are read-only ``float32`` views of the payload (zero copy).

Limits, checked before and while parsing (a decode bomb costs at most the bound):
:meth:`Message.precheck` refuses, without parsing and without raising, a payload longer than
``max_bytes`` of its message (the largest valid encoding, from the field kinds), shorter than
``min_bytes`` (the smallest valid one: each value in its shortest form) or not starting with a
msgpack map header (fixmap, map16, map32); the unpacker itself refuses arrays, ext types, strings
longer than 64 bytes, binaries longer than :data:`MAX_ARRAY_LEN` float32 and maps with more
entries than the message has fields (+8, so that a stray key is still named); the first nested
map aborts the parse.

Every message carries

* ``seq`` and ``t``: integers in [0, 2**63) (sequence number; stamp in ns on the sender's clock),
  so that nothing downstream (int64 statistics) can overflow on a decoded value;
* ``incarnation``: a random 63-bit id the sending process draws once at start
  (:data:`INCARNATION`); receivers order messages per incarnation (``daemon.nodes.base``);
* ``clock``: the id of the clock ``t`` was read from (:data:`CLOCK_DOMAIN`: the host's boot id
  and the process's time namespace).  A receiver compares a stamp with its own clock only when
  the ids are equal.

``incarnation`` and ``clock`` are keyword-only with the process's values as defaults, so a
sender never passes them.  Equality compares wire encodings (arrays by their float32 values).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import sys
from typing import Any, ClassVar, dataclass_transform

import msgpack
import numpy as np

__all__ = [
    "DecodeError",
    "Message",
    "CmdVel",
    "DeviceState",
    "Odom",
    "Scan",
    "AssistForce",
    "AssistDebug",
    "RobotEvent",
    "Movers",
    "MESSAGE_TYPES",
    "MAX_ARRAY_LEN",
    "MAX_STAMP",
    "INCARNATION",
    "CLOCK_DOMAIN",
]

MAX_ARRAY_LEN = 8192  # float32 values per array field: the densest 2-D laser scanners return fewer
# (0.05 deg over 360 deg = 7200 beams); a larger scan at 40 Hz is refused before parsing, so that a
# valid-looking 512 kB scan cannot occupy the receiver (it starved the real scans at 65536)
MAX_STAMP = 2**63  # seq, t and the ids lie in [0, MAX_STAMP): they fit an int64
MAX_STR_LEN = 64  # bytes of a string field (they are short enumerations)
EXTRA_KEYS = 8  # map entries allowed beyond the fields, so that a stray key is named, not counted
_F4 = np.dtype("<f4")  # arrays travel as little-endian float32
_INF32 = np.float32(np.inf)
_min, _max = np.minimum.reduce, np.maximum.reduce
_MAP_HEADERS = frozenset([*range(0x80, 0x90), 0xDE, 0xDF])  # first byte of a msgpack map: fixmap, map16, map32


def _random_id() -> int:
    return int.from_bytes(os.urandom(8), "little") >> 1


def _clock_domain() -> int:
    """Id of this process's monotonic clock: equal for two processes exactly when they read the
    same CLOCK_MONOTONIC (same boot of the same host, same time namespace).  Without /proc the
    id is random: no other process is assumed to share the clock."""
    try:
        with open("/proc/sys/kernel/random/boot_id", "rb") as f:
            boot = f.read().strip()
        ns = os.stat("/proc/self/ns/time").st_ino
    except OSError:
        return _random_id()
    return int.from_bytes(hashlib.blake2b(boot + b"/%d" % ns, digest_size=8).digest(), "little") >> 1


INCARNATION: int = _random_id()  # this process's sender incarnation
CLOCK_DOMAIN: int = _clock_domain()  # this process's clock


class DecodeError(ValueError):
    """A payload was rejected; ``field`` names the offending field (or ``<payload>``)."""

    def __init__(self, field: str, reason: str, msg_type: str | None = None):
        where = f"{msg_type}.{field}" if msg_type else field
        super().__init__(f"{where}: {reason}")
        self.field = field
        self.reason = reason
        self.msg_type = msg_type


class _Bad(Exception):
    """Internal: a value failed its kind check (turned into DecodeError with the field)."""


class _Nested(Exception):
    """Internal: a map inside the message map."""


def _flat(d: dict) -> dict:
    # object_hook of the unpacker: called for every map, innermost first, so the first map
    # holding a map stops the parse before the rest of a nested payload is built
    for v in d.values():
        if type(v) is dict:
            raise _Nested
    return d


# --------------------------------------------------------------------------- field kinds
@dataclasses.dataclass(frozen=True)
class _Kind:
    """How a field is checked on decode (``check``: value -> value, raises ``_Bad``) and
    converted on encode (``enc``); ``max_packed``/``min_packed``: bytes of its largest/smallest
    valid msgpack encoding."""

    name: str
    check: Any
    enc: Any
    max_packed: int
    min_packed: int = 1  # a fixint (accepted for int and float), a bool


def _type_name(v: Any) -> str:
    return type(v).__name__


def _int_kind(lo: int = 0, hi: int = MAX_STAMP - 1, choices: tuple | None = None) -> _Kind:
    def check(v):
        if type(v) is not int:  # bool is a subclass of int: excluded by the exact check
            raise _Bad(f"expected an integer, got {_type_name(v)}")
        if not lo <= v <= hi:
            raise _Bad(f"must be >= {lo}, got {v}" if v < lo else f"must be <= {hi}, got {v}")
        if choices is not None and v not in choices:
            raise _Bad(f"must be one of {choices}, got {v}")
        return v

    return _Kind("int", check, int, 9)


def _float_kind(allow_inf: bool = False, nonneg: bool = False) -> _Kind:
    # the valid values as one closed interval: [lo, hi] holds no NaN, no -inf, and +inf only
    # when allowed, so that one chained comparison accepts a value (a NaN fails every comparison)
    lo = 0.0 if nonneg else -sys.float_info.max
    hi = math.inf if allow_inf else sys.float_info.max

    def check(v):
        if type(v) is int:
            v = float(v)  # msgpack ints are < 2**64: always representable
        elif type(v) is not float:
            raise _Bad(f"expected a number, got {_type_name(v)}")
        if not lo <= v <= hi:
            if math.isnan(v):
                raise _Bad("must not be NaN")
            raise _Bad(f"must be >= 0, got {v}" if math.isfinite(v) else f"must be finite, got {v}")
        return v

    return _Kind("float", check, float, 9)


def _bool_check(v):
    if type(v) is not bool:
        raise _Bad(f"expected a bool, got {_type_name(v)}")
    return v


def _str_kind(choices: tuple[str, ...]) -> _Kind:
    def check(v):
        if type(v) is not str:
            raise _Bad(f"expected a string, got {_type_name(v)}")
        if v not in choices:
            raise _Bad(f"must be one of {choices}, got {v!r}")
        return v

    lens = [len(c.encode()) for c in choices]
    return _Kind("str", check, str, 2 + max(lens), 1 + min(lens))


def _array_kind(values: str = "finite", max_len: int = MAX_ARRAY_LEN) -> _Kind:
    """float32 array of at most ``max_len`` values: ``finite``, ``positive`` (finite and > 0) or
    ``ttc`` (>= 0, +inf ok)."""

    def check(v):
        if type(v) is not bytes:
            raise _Bad(f"expected float32 bytes, got {_type_name(v)}")
        if len(v) % 4:
            raise _Bad(f"byte length {len(v)} is not a multiple of 4")
        if len(v) > 4 * max_len:
            raise _Bad(f"length {len(v) // 4} exceeds {max_len}")
        a = np.frombuffer(v, _F4)
        if not a.size:
            return a
        lo, hi = _min(a), _max(a)  # NaN propagates through both: every comparison below fails
        if values == "ttc":
            if not lo >= 0:
                raise _Bad("must hold values >= 0 or +inf (no NaN, no negatives)")
        elif not (-_INF32 < lo and hi < _INF32):
            raise _Bad("must hold finite values only")
        elif values == "positive" and not lo > 0:
            raise _Bad("must hold values > 0 only")
        return a

    def enc(a):
        return np.asarray(a, _F4).reshape(-1).tobytes()

    return _Kind("array", check, enc, 5 + 4 * max_len, 2)  # bin8 of 0 bytes


U63 = _int_kind()
FINITE = _float_kind()
BOOL = _Kind("bool", _bool_check, bool, 1)
ARRAY = _array_kind("finite")


def wire(key: str, kind: _Kind, **field_kw) -> Any:
    """Declare a message field: its short msgpack ``key`` and its ``kind``."""
    return dataclasses.field(metadata={"key": key, "kind": kind}, **field_kw)


# --------------------------------------------------------------------------- base class
@dataclasses.dataclass(frozen=True, eq=False)
class Message:
    """Base of every message: ``seq``, ``t``, ``incarnation``, ``clock`` and one generic codec."""

    seq: int = wire("n", U63)
    t: int = wire("t", U63)
    incarnation: int = wire("i", U63, default=INCARNATION, kw_only=True)
    clock: int = wire("ck", U63, default=CLOCK_DOMAIN, kw_only=True)

    # filled in by @_message: ((field, key, kind), ...), key -> field, the payload bounds
    _table: ClassVar[tuple] = ()
    _checks: ClassVar[tuple] = ()  # ((field, key, kind.check), ...)
    _encoders: ClassVar[tuple] = ()  # ((field, key, kind.enc), ...)
    _by_key: ClassVar[dict] = {}
    _equal_len: ClassVar[tuple] = ()
    max_bytes: ClassVar[int] = 0
    min_bytes: ClassVar[int] = 0

    def to_bytes(self) -> bytes:
        """The msgpack map ``{short_key: value}`` of this message."""
        values = self.__dict__
        return msgpack.packb({key: enc(values[name]) for name, key, enc in self._encoders}, use_bin_type=True)

    @classmethod
    def precheck(cls, data) -> str | None:
        """Why ``data`` cannot be this message, judged without parsing it (type, size bounds, a
        map header first), or None if it must be parsed.  It never raises: a receiver refuses
        most junk here for a fraction of a parse (see ``daemon.nodes.subscription``)."""
        if not isinstance(data, (bytes, bytearray, memoryview)):
            return f"expected bytes, got {_type_name(data)}"
        if type(data) is not bytes:  # a bytearray or a view of any format and shape: its bytes
            mv = memoryview(data)
            if not mv.c_contiguous:
                return "expected a contiguous byte buffer"
            data = mv.cast("B")
        size = len(data)
        if size > cls.max_bytes:
            return f"{size} bytes exceeds the bound of {cls.max_bytes}"
        if size < cls.min_bytes:
            return f"{size} bytes is below the smallest valid encoding ({cls.min_bytes})"
        if data[0] not in _MAP_HEADERS:
            return f"expected a msgpack map, got first byte 0x{data[0]:02x}"
        return None

    @classmethod
    def from_bytes(cls, data: bytes | bytearray | memoryview):
        """The message in ``data``, checked field by field; :class:`DecodeError` otherwise."""
        tname = cls.__name__
        reason = cls.precheck(data)
        if reason is not None:
            raise DecodeError("<payload>", reason, tname)
        try:
            obj = msgpack.unpackb(
                data,
                raw=False,
                use_list=False,
                strict_map_key=True,
                object_hook=_flat,
                max_str_len=MAX_STR_LEN,
                max_bin_len=4 * MAX_ARRAY_LEN,
                max_array_len=0,
                max_map_len=len(cls._table) + EXTRA_KEYS,
                max_ext_len=0,
            )
        except _Nested:
            raise DecodeError("<payload>", "nested map (message maps are flat)", tname) from None
        except Exception as e:  # msgpack raises a zoo of types: normalise them all
            raise DecodeError("<payload>", f"not msgpack within limits ({type(e).__name__}: {e})", tname) from None
        return cls._from_map(obj)  # a map: the first byte is a map header and nothing may follow it

    @classmethod
    def _from_map(cls, obj: dict):
        tname = cls.__name__
        if obj.keys() != cls._by_key.keys():  # name the first unknown, else the first missing key
            for k in obj:
                if k not in cls._by_key:
                    raise DecodeError(str(k), f"unknown key {k!r}", tname)
            name, key = next((n, k) for n, k, _ in cls._table if k not in obj)
            raise DecodeError(name, f"missing key {key!r}", tname)
        vals = {}
        try:
            for name, key, check in cls._checks:
                vals[name] = check(obj[key])
        except _Bad as e:
            raise DecodeError(name, str(e), tname) from None
        for group in cls._equal_len:
            lengths = [len(vals[f]) for f in group]
            if len(set(lengths)) > 1:
                raise DecodeError(
                    group[-1], f"length differs from {group[0]} ({' vs '.join(map(str, lengths))})", tname
                )
        try:
            cls._check_extra(vals)
        except _Bad as e:
            raise DecodeError(e.args[0], e.args[1], tname) from None
        msg = object.__new__(cls)  # every field is checked: skip the frozen __init__
        msg.__dict__.update(vals)
        return msg

    @classmethod
    def _check_extra(cls, vals: dict) -> None:
        """Cross-field checks; raise ``_Bad(field, reason)``."""

    def validate(self):
        """Check this (sender-side) message as a receiver would; return the decoded copy."""
        return type(self).from_bytes(self.to_bytes())

    def __eq__(self, other):
        if type(other) is not type(self):
            return NotImplemented
        return self.to_bytes() == other.to_bytes()

    __hash__ = None  # arrays are not hashable


@dataclass_transform(frozen_default=True, eq_default=False, field_specifiers=(wire, dataclasses.field))
def _message(cls):
    cls = dataclasses.dataclass(frozen=True, eq=False)(cls)
    table = tuple((f.name, f.metadata["key"], f.metadata["kind"]) for f in dataclasses.fields(cls))
    keys = [k for _, k, _ in table]
    assert len(set(keys)) == len(keys), f"duplicate wire key in {cls.__name__}"
    cls._table = table
    cls._checks = tuple((name, key, kind.check) for name, key, kind in table)
    cls._encoders = tuple((name, key, kind.enc) for name, key, kind in table)
    cls._by_key = {k: n for n, k, _ in table}
    # the largest valid encoding: a map32 header, then per field its key (fixstr) and value;
    # the smallest: a fixmap (map16 beyond 15 fields) header, each key as fixstr, each value smallest
    cls.max_bytes = 5 + sum(1 + len(k) + kind.max_packed for _, k, kind in table)
    cls.min_bytes = (1 if len(table) <= 15 else 3) + sum(1 + len(k) + kind.min_packed for _, k, kind in table)
    return cls


# --------------------------------------------------------------------------- messages
@_message
class CmdVel(Message):
    """Velocity command from the device: ``v`` (m/s), ``omega`` (rad/s)."""

    v: float = wire("v", FINITE)
    omega: float = wire("w", FINITE)


@_message
class DeviceState(Message):
    """Haptic device state: handle positions (m), forces (N), velocity commands."""

    x1: float = wire("x1", FINITE)
    x2: float = wire("x2", FINITE)
    f_cmd_v: float = wire("fcv", FINITE)
    f_cmd_omega: float = wire("fcw", FINITE)
    f_op_v: float = wire("fov", FINITE)
    f_op_omega: float = wire("fow", FINITE)
    v_cmd: float = wire("vc", FINITE)
    omega_cmd: float = wire("wc", FINITE)


@_message
class Odom(Message):
    """Robot pose (m, rad), velocities (m/s, rad/s) and whether it is in collision."""

    x: float = wire("x", FINITE)
    y: float = wire("y", FINITE)
    theta: float = wire("th", FINITE)
    v: float = wire("v", FINITE)
    omega: float = wire("w", FINITE)
    collided: bool = wire("c", BOOL)


@_message
class Scan(Message):
    """Returned LRF beams (sensor frame: angle rad, range m > 0) and the LRF mount pose."""

    angles: np.ndarray = wire("a", ARRAY)
    ranges: np.ndarray = wire("r", _array_kind("positive"))
    mount_x: float = wire("mx", FINITE)
    mount_y: float = wire("my", FINITE)
    mount_yaw: float = wire("mth", FINITE)

    _equal_len = (("angles", "ranges"),)


@_message
class AssistForce(Message):
    """Assist force command (N), its case and TTC (s, may be +inf), computed from the scan stamped
    ``scan_t`` on the robot's clock ``scan_clock``."""

    f_v: float = wire("fv", FINITE)
    f_omega: float = wire("fw", FINITE)
    case: int = wire("k", _int_kind(choices=(0, 1, 2)))
    ttc: float = wire("ttc", _float_kind(allow_inf=True, nonneg=True))
    state: str = wire("st", _str_kind(("ok", "stale", "off")))
    method: str = wire("m", _str_kind(("proposed", "conventional", "none")))
    scan_t: int = wire("sct", U63)
    scan_clock: int = wire("sck", U63, default=CLOCK_DOMAIN, kw_only=True)  # the clock of scan_t


TRACK_FIELDS = 6  # AssistDebug.tracks: x, y, vx, vy, radius, mover per track


@_message
class AssistDebug(Message):
    """Candidate arcs (rad/s) and their TTCs (s, may be +inf); ``chosen`` index or -1.  ``tracks``:
    the tracker's tracks when ``proposed.moving_obstacles`` is on (else empty), TRACK_FIELDS values
    per track in the robot frame: centre x, y (m), velocity over the ground vx, vy (m/s), radius
    (m), 1 if predicted as a mover else 0 (daemon/assist/tracking.py)."""

    arc_omega: np.ndarray = wire("aw", ARRAY)
    arc_ttc: np.ndarray = wire("at", _array_kind("ttc"))
    chosen: int = wire("ch", _int_kind(lo=-1))
    tracks: np.ndarray = wire("tk", ARRAY, default=(), kw_only=True)

    _equal_len = (("arc_omega", "arc_ttc"),)

    @classmethod
    def _check_extra(cls, vals):
        if vals["chosen"] >= len(vals["arc_omega"]):
            raise _Bad("chosen", f"index {vals['chosen']} out of range for {len(vals['arc_omega'])} arcs")
        if len(vals["tracks"]) % TRACK_FIELDS:
            raise _Bad("tracks", f"length {len(vals['tracks'])} is not a multiple of {TRACK_FIELDS}")


@_message
class RobotEvent(Message):
    """Something happened to the robot at (x, y) (m)."""

    kind: str = wire("k", _str_kind(("collision", "start_line", "finish_line")))
    x: float = wire("x", FINITE)
    y: float = wire("y", FINITE)


MAX_MOVERS = 64  # robot_sim.movers.MAX_MOVERS
_MOVER_ARRAY = _array_kind("finite", MAX_MOVERS)  # so a payload beyond 64 movers is refused unparsed


@_message
class Movers(Message):
    """Simulation truth: the world's moving obstacles at world time ``world_t`` (s, robot_sim.movers)
    in the world file's order: position (m), velocity (m/s), heading (rad), in Sigma_GL."""

    world_t: float = wire("wt", _float_kind(nonneg=True))
    x: np.ndarray = wire("x", _MOVER_ARRAY)
    y: np.ndarray = wire("y", _MOVER_ARRAY)
    vx: np.ndarray = wire("vx", _MOVER_ARRAY)
    vy: np.ndarray = wire("vy", _MOVER_ARRAY)
    yaw: np.ndarray = wire("yaw", _MOVER_ARRAY)

    _equal_len = (("x", "y", "vx", "vy", "yaw"),)


MESSAGE_TYPES: tuple[type[Message], ...] = (
    CmdVel,
    DeviceState,
    Odom,
    Scan,
    AssistForce,
    AssistDebug,
    RobotEvent,
    Movers,
)
