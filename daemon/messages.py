"""Wire messages shared by the device, the robot and the assist.

One frozen dataclass per message.  Each field is declared with :func:`wire`, which gives its
short msgpack key and its *kind* (how it is checked and encoded); one generic encoder and one
generic decoder serve every message.

* ``to_bytes()`` packs a msgpack map ``{short_key: value}``.  Arrays travel as little-endian
  float32 bytes (msgpack ``bin``), never as lists.
* ``from_bytes(data)`` validates strictly and raises :class:`DecodeError` (a ``ValueError``)
  naming the field on: not msgpack, not a map, missing key, unknown key, wrong type (``bool``
  is not a number; ``int`` is accepted for ``float``), NaN/Inf where a finite number is
  required, arrays of the wrong length or with bad values.  It never raises anything else.
  Decoded arrays are read-only ``float32`` views of the payload (zero copy).

Every message carries ``seq`` (int >= 0) and ``t`` (int >= 0, stamp in ns on the sender's
clock).  Equality compares wire encodings (arrays compare by their float32 values).
"""

from __future__ import annotations

import dataclasses
import math
import threading
from typing import Any, ClassVar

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
    "MESSAGE_TYPES",
    "MAX_ARRAY_LEN",
]

MAX_ARRAY_LEN = 65536
_INF32 = np.float32(np.inf)
_F4 = np.dtype("<f4")  # arrays travel as little-endian float32 (a dtype object: no string to parse per call)
_min_reduce = np.minimum.reduce
_max_reduce = np.maximum.reduce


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


# --------------------------------------------------------------------------- field kinds
class _Kind:
    """How a field is checked on decode and converted on encode.

    ``fast`` (optional): a Python expression over ``{v}`` that is True exactly when ``check``
    would accept the value unchanged; the generated decoders use it inline and fall back to
    ``check`` (and its precise error) otherwise.
    """

    __slots__ = ("name", "check", "enc", "fast")

    def __init__(self, name, check, enc, fast=None):
        self.name, self.check, self.enc, self.fast = name, check, enc, fast


def _type_name(v: Any) -> str:
    return type(v).__name__


def _int_kind(lo: int | None = None, choices: tuple | None = None) -> _Kind:
    def check(v):
        if type(v) is not int:  # bool is a subclass of int: excluded by the exact check
            raise _Bad(f"expected an integer, got {_type_name(v)}")
        if lo is not None and v < lo:
            raise _Bad(f"must be >= {lo}, got {v}")
        if choices is not None and v not in choices:
            raise _Bad(f"must be one of {choices}, got {v}")
        return v

    fast = "type({v}) is int"
    if lo is not None:
        fast += f" and {{v}} >= {int(lo)!r}"
    if choices is not None and all(type(c) is int for c in choices):
        fast += f" and {{v}} in {tuple(choices)!r}"
    elif choices is not None:
        fast = None
    return _Kind("int", check, int, fast)


def _float_kind(allow_inf: bool = False, nonneg: bool = False) -> _Kind:
    def check(v):
        if type(v) is float:
            pass
        elif type(v) is int:
            v = float(v)
        else:
            raise _Bad(f"expected a number, got {_type_name(v)}")
        if math.isnan(v):
            raise _Bad("must not be NaN")
        if math.isinf(v) and not (allow_inf and v > 0):
            raise _Bad(f"must be finite, got {v}")
        if nonneg and v < 0:
            raise _Bad(f"must be >= 0, got {v}")
        return v

    # v - v == 0.0 is False for NaN and +-inf
    fast = "type({v}) is float and ({v} - {v} == 0.0" + (" or {v} == _INF)" if allow_inf else ")")
    if nonneg:
        fast += " and {v} >= 0.0"
    return _Kind("float", check, float, fast)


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

    fast = "type({v}) is str and {v} in " + repr(tuple(choices)) if all(type(c) is str for c in choices) else None
    return _Kind("str", check, str, fast)


def _array_kind(values: str = "finite") -> _Kind:
    """float32 array: ``finite``, ``positive`` (finite and > 0) or ``ttc`` (>= 0, +inf ok)."""

    accepted = [b""]  # the last bytes accepted by the fast test below (validity is a function of them)

    def check(v):
        if type(v) is not bytes:
            raise _Bad(f"expected float32 bytes, got {_type_name(v)}")
        if len(v) % 4:
            raise _Bad(f"byte length {len(v)} is not a multiple of 4")
        if len(v) > 4 * MAX_ARRAY_LEN:
            raise _Bad(f"length {len(v) // 4} exceeds {MAX_ARRAY_LEN}")
        a = np.frombuffer(v, _F4)
        if a.shape[0]:
            if v == accepted[0]:  # the same values as the last accepted array (a scan's angles)
                return a
            # fast acceptance: min/max propagate NaN, so one or two reductions decide validity;
            # anything they do not accept goes through the checks below (same errors).  The
            # ufunc reductions are a.min() / a.max() without their Python-level wrappers.
            lo = _min_reduce(a)
            if values == "ttc":
                if lo >= 0.0:
                    accepted[0] = v
                    return a
            elif values == "positive":
                if lo > 0.0 and _max_reduce(a) < _INF32:
                    accepted[0] = v
                    return a
            elif lo > -_INF32 and _max_reduce(a) < _INF32:
                accepted[0] = v
                return a
        if values == "ttc":
            if np.isnan(a).any() or (a < 0).any():
                raise _Bad("must hold values >= 0 or +inf (no NaN, no negatives)")
        elif not np.isfinite(a).all():
            raise _Bad("must hold finite values only")
        elif values == "positive" and not (a > 0).all():
            raise _Bad("must hold values > 0 only")
        return a

    def enc(a):
        b = np.asarray(a, _F4)
        if b.ndim != 1:
            b = b.reshape(-1)
        return b.tobytes()

    return _Kind("array", check, enc)


U64 = _int_kind(lo=0)
FINITE = _float_kind()
BOOL = _Kind("bool", _bool_check, bool, "type({v}) is bool")
ARRAY = _array_kind("finite")


def wire(key: str, kind: _Kind) -> Any:
    """Declare a message field: its short msgpack ``key`` and its ``kind``."""
    return dataclasses.field(metadata={"key": key, "kind": kind})


# --------------------------------------------------------------------------- base class
@dataclasses.dataclass(frozen=True, eq=False)
class Message:
    """Base of every message: ``seq`` and ``t`` plus one generic codec."""

    seq: int = wire("n", U64)
    t: int = wire("t", U64)

    # filled in by @_message: ((field, key, kind), ...), key -> field, equal-length groups
    _table: ClassVar[tuple] = ()
    _by_key: ClassVar[dict] = {}
    _equal_len: ClassVar[tuple] = ()

    def to_bytes(self) -> bytes:
        # the generic form; every @_message class gets a generated equivalent (_codegen)
        return msgpack.packb(
            {key: kind.enc(getattr(self, name)) for name, key, kind in self._table},
            use_bin_type=True,
        )

    @classmethod
    def from_bytes(cls, data: bytes | bytearray | memoryview):
        tname = cls.__name__
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise DecodeError("<payload>", f"expected bytes, got {_type_name(data)}", tname)
        try:
            obj = msgpack.unpackb(data, raw=False, use_list=False, strict_map_key=True)
        except Exception as e:  # msgpack raises a zoo of types: normalise them all
            raise DecodeError("<payload>", f"not msgpack ({type(e).__name__}: {e})", tname) from None
        if type(obj) is not dict:
            raise DecodeError("<payload>", f"expected a map, got {_type_name(obj)}", tname)
        return cls._from_map(obj)

    @classmethod
    def _from_map(cls, obj: dict):
        fast = cls.__dict__.get("_fast_fields")
        vals = fast(obj) if fast is not None else None
        if vals is None:
            return cls._from_map_checked(obj)
        tname = cls.__name__
        for group in cls._equal_len:
            n = {len(vals[f]) for f in group}
            if len(n) > 1:
                raise DecodeError(group[-1], f"length differs from {group[0]} ({' vs '.join(str(len(vals[f])) for f in group)})", tname)
        try:
            cls._check_extra(vals)
        except _Bad as e:
            raise DecodeError(e.args[0], e.args[1], tname) from None
        msg = object.__new__(cls)
        msg.__dict__.update(vals)
        return msg

    @classmethod
    def _from_map_checked(cls, obj: dict):
        """The generic decoder: every check, the precise error."""
        tname = cls.__name__
        by_key = cls._by_key
        for k in obj:
            if k not in by_key:
                raise DecodeError(str(k), f"unknown key {k!r}", tname)
        vals = {}
        for name, key, kind in cls._table:
            if key not in obj:
                raise DecodeError(name, f"missing key {key!r}", tname)
            try:
                vals[name] = kind.check(obj[key])
            except _Bad as e:
                raise DecodeError(name, str(e), tname) from None
        for group in cls._equal_len:
            n = {len(vals[f]) for f in group}
            if len(n) > 1:
                raise DecodeError(group[-1], f"length differs from {group[0]} ({' vs '.join(str(len(vals[f])) for f in group)})", tname)
        try:
            cls._check_extra(vals)
        except _Bad as e:
            raise DecodeError(e.args[0], e.args[1], tname) from None
        msg = object.__new__(cls)  # fields are already checked: skip the frozen __init__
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


def _message(cls):
    cls = dataclasses.dataclass(frozen=True, eq=False)(cls)
    table = tuple((f.name, f.metadata["key"], f.metadata["kind"]) for f in dataclasses.fields(cls))
    keys = [k for _, k, _ in table]
    assert len(set(keys)) == len(keys), f"duplicate wire key in {cls.__name__}"
    cls._table = table
    cls._by_key = {k: n for n, k, _ in table}
    _codegen(cls)
    return cls


# Generated codec per message class (speed only; same bytes, same values, same errors):
# * to_bytes: the field map built by straight-line code, packed by a reused (per-thread) Packer,
#   which gives the same bytes as msgpack.packb;
# * _fast_fields(obj): the decoded field values when the map has exactly the expected keys and
#   every value passes its kind's inline ``fast`` test (or its check), else None, and then the
#   generic _from_map_checked runs and raises its precise DecodeError;
# * __init__: the frozen dataclass __init__ (same signature) storing the fields straight into
#   the instance __dict__ instead of one object.__setattr__ call per field;
# * from_bytes remembers its last successful decode: the same bytes object (one payload
#   delivered to several subscribers of a process) gives the same immutable message again.
_tls = threading.local()


def _packer() -> msgpack.Packer:
    p = getattr(_tls, "packer", None)
    if p is None:
        p = _tls.packer = msgpack.Packer(use_bin_type=True)
    return p


def _codegen(cls) -> None:
    table = cls._table
    env: dict[str, Any] = {"_packer": _packer, "_Bad": _Bad, "_INF": math.inf}
    items = []
    for i, (name, key, kind) in enumerate(table):
        env[f"e{i}"] = kind.enc
        env[f"c{i}"] = kind.check
        items.append(f"{key!r}: e{i}(self.{name})")
    enc_src = "def to_bytes(self):\n    return _packer().pack({" + ", ".join(items) + "})\n"
    lines = ["def fast(obj):", f"    if len(obj) != {len(table)}:", "        return None", "    try:"]
    lines += [f"        v{i} = obj[{key!r}]" for i, (_, key, _) in enumerate(table)]
    lines += ["    except (KeyError, TypeError):", "        return None"]
    for i, (_, _, kind) in enumerate(table):
        if kind.fast:
            lines.append(f"    if not ({kind.fast.format(v=f'v{i}')}):")
            lines.append("        return None")
        else:
            lines += ["    try:", f"        v{i} = c{i}(v{i})", "    except _Bad:", "        return None"]
    lines.append("    return {" + ", ".join(f"{name!r}: v{i}" for i, (name, _, _) in enumerate(table)) + "}")
    fields = dataclasses.fields(cls)
    plain_init = any(f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
                     or not f.init or f.kw_only for f in fields) or hasattr(cls, "__post_init__")
    names = [f.name for f in fields]
    init_src = "" if plain_init else (
        f"def __init__(self, {', '.join(names)}):\n    d = self.__dict__\n"
        + "".join(f"    d[{n!r}] = {n}\n" for n in names))
    exec(compile(enc_src + "\n".join(lines) + "\n" + init_src, f"<codec {cls.__name__}>", "exec"), env)
    if init_src:
        init = env["__init__"]
        init.__qualname__ = f"{cls.__name__}.__init__"
        init.__doc__ = cls.__init__.__doc__
        init.__annotations__ = dict(cls.__init__.__annotations__)
        cls.__init__ = init
    to_bytes = env["to_bytes"]
    to_bytes.__doc__ = Message.to_bytes.__doc__
    to_bytes.__qualname__ = f"{cls.__name__}.to_bytes"
    cls.to_bytes = to_bytes
    fast = env["fast"]
    cls._fast_fields = staticmethod(fast)
    generic = Message.from_bytes.__func__
    equal_len = tuple(cls._equal_len)
    has_extra = cls._check_extra.__func__ is not Message._check_extra.__func__
    check_extra = cls._check_extra
    unpackb = msgpack.unpackb
    new = object.__new__
    last = [(None, None)]  # (payload, message) of the last successful fast decode

    def from_bytes(cls_, data):
        if type(data) is bytes and cls_ is cls:
            seen = last[0]
            if seen[0] is data:  # the same (immutable) payload object: the same message
                return seen[1]
            try:
                obj = unpackb(data, raw=False, use_list=False, strict_map_key=True)
            except Exception:
                obj = None
            if type(obj) is dict:
                vals = fast(obj)
                if vals is not None:
                    ok = True
                    for group in equal_len:
                        if len({len(vals[f]) for f in group}) > 1:
                            ok = False
                    if ok and has_extra:
                        try:
                            check_extra(vals)
                        except _Bad:
                            ok = False
                    if ok:
                        msg = new(cls)
                        msg.__dict__.update(vals)
                        last[0] = (data, msg)
                        return msg
        return generic(cls_, data)  # the generic decoder: precise errors, other input types

    from_bytes.__doc__ = Message.from_bytes.__doc__
    from_bytes.__qualname__ = f"{cls.__name__}.from_bytes"
    cls.from_bytes = classmethod(from_bytes)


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
    """Assist force command (N), its case and TTC (s, may be +inf), computed from scan ``scan_t``."""

    f_v: float = wire("fv", FINITE)
    f_omega: float = wire("fw", FINITE)
    case: int = wire("k", _int_kind(choices=(0, 1, 2)))
    ttc: float = wire("ttc", _float_kind(allow_inf=True, nonneg=True))
    state: str = wire("st", _str_kind(("ok", "stale", "off")))
    method: str = wire("m", _str_kind(("proposed", "conventional", "none")))
    scan_t: int = wire("sct", U64)


@_message
class AssistDebug(Message):
    """Candidate arcs (rad/s) and their TTCs (s, may be +inf); ``chosen`` index or -1."""

    arc_omega: np.ndarray = wire("aw", ARRAY)
    arc_ttc: np.ndarray = wire("at", _array_kind("ttc"))
    chosen: int = wire("ch", _int_kind(lo=-1))

    _equal_len = (("arc_omega", "arc_ttc"),)

    @classmethod
    def _check_extra(cls, vals):
        if vals["chosen"] >= len(vals["arc_omega"]):
            raise _Bad("chosen", f"index {vals['chosen']} out of range for {len(vals['arc_omega'])} arcs")


@_message
class RobotEvent(Message):
    """Something happened to the robot at (x, y) (m)."""

    kind: str = wire("k", _str_kind(("collision", "start_line", "finish_line")))
    x: float = wire("x", FINITE)
    y: float = wire("y", FINITE)


MESSAGE_TYPES: tuple[type[Message], ...] = (CmdVel, DeviceState, Odom, Scan, AssistForce, AssistDebug, RobotEvent)
