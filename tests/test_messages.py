"""Wire messages: round trips, strict rejection naming the field, fuzzing."""

from __future__ import annotations

import math
import random

import msgpack
import numpy as np
import pytest

from daemon.messages import (
    MAX_ARRAY_LEN,
    MESSAGE_TYPES,
    CLOCK_DOMAIN,
    INCARNATION,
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

INF = math.inf
NAN = math.nan

SAMPLES = [
    CmdVel(seq=1, t=1_000_000, v=0.25, omega=-0.5),
    DeviceState(
        seq=2,
        t=2_000_000,
        x1=0.01,
        x2=-0.02,
        f_cmd_v=1.5,
        f_cmd_omega=-0.25,
        f_op_v=0.75,
        f_op_omega=0.125,
        v_cmd=0.3,
        omega_cmd=-0.1,
    ),
    Odom(seq=3, t=3_000_000, x=1.0, y=-2.0, theta=0.5, v=0.2, omega=0.0, collided=True),
    Scan(
        seq=4,
        t=4_000_000,
        angles=np.linspace(-1.5, 1.5, 7),
        ranges=np.arange(1, 8) * 0.5,
        mount_x=0.1,
        mount_y=0.0,
        mount_yaw=0.0,
    ),
    AssistForce(
        seq=5, t=5_000_000, f_v=-1.25, f_omega=0.5, case=2, ttc=1.5, state="ok", method="proposed", scan_t=4_000_000
    ),
    AssistForce(seq=6, t=6_000_000, f_v=0.0, f_omega=0.0, case=0, ttc=INF, state="stale", method="none", scan_t=0),
    AssistDebug(seq=7, t=7_000_000, arc_omega=[-1.0, 0.0, 1.0], arc_ttc=[0.5, INF, 2.0], chosen=1),
    AssistDebug(seq=8, t=8_000_000, arc_omega=[], arc_ttc=[], chosen=-1),
    RobotEvent(seq=9, t=9_000_000, kind="finish_line", x=10.0, y=0.5),
    Movers(
        seq=10, t=10_000_000, world_t=1.5, x=[1.0, 2.0], y=[0.5, 3.0], vx=[1.0, 0.0], vy=[0.0, -0.5], yaw=[0.0, -1.5]
    ),
]


def _id(m):
    return type(m).__name__


def raw(msg) -> dict:
    """The wire map of a message (to be mutated into bad payloads)."""
    return msgpack.unpackb(msg.to_bytes())


def pack(d) -> bytes:
    return msgpack.packb(d, use_bin_type=True)


def f32(*xs) -> bytes:
    return np.asarray(xs, "<f4").tobytes()


# ------------------------------------------------------------------ round trips
@pytest.mark.parametrize("msg", SAMPLES, ids=_id)
def test_round_trip(msg):
    data = msg.to_bytes()
    assert isinstance(data, bytes)
    back = type(msg).from_bytes(data)
    assert type(back) is type(msg)
    assert back == msg
    assert back.to_bytes() == data
    for name, _, kind in type(msg)._table:
        a, b = getattr(msg, name), getattr(back, name)
        if kind.name == "array":
            assert b.dtype == np.float32 and not b.flags.writeable
            np.testing.assert_array_equal(b, np.asarray(a, np.float32))
        else:
            assert type(b) is type(kind.enc(a)) and b == a


@pytest.mark.parametrize("msg", SAMPLES, ids=_id)
def test_wire_format_is_a_map_with_short_keys_and_f32_bytes(msg):
    d = raw(msg)
    assert isinstance(d, dict)
    assert set(d) == {k for _, k, _ in type(msg)._table}
    assert all(len(k) <= 3 for k in d)
    assert d["n"] == msg.seq and d["t"] == msg.t
    for name, key, kind in type(msg)._table:
        if kind.name == "array":
            assert isinstance(d[key], bytes)
            np.testing.assert_array_equal(np.frombuffer(d[key], "<f4"), np.asarray(getattr(msg, name), "<f4"))


def test_ints_accepted_for_floats_and_bytes_like_input():
    d = raw(SAMPLES[0])
    d["v"], d["w"] = 1, -2
    m = CmdVel.from_bytes(bytearray(pack(d)))
    assert m.v == 1.0 and type(m.v) is float and m.omega == -2.0
    assert CmdVel.from_bytes(memoryview(SAMPLES[0].to_bytes())) == SAMPLES[0]


def test_equality_and_validate():
    assert SAMPLES[0] == CmdVel(1, 1_000_000, 0.25, -0.5)
    assert SAMPLES[0] != CmdVel(2, 1_000_000, 0.25, -0.5)
    assert SAMPLES[0].validate() == SAMPLES[0]
    with pytest.raises(DecodeError, match="omega"):
        CmdVel(1, 2, 0.0, NAN).validate()


def test_decode_error_is_a_value_error_naming_the_field():
    with pytest.raises(ValueError) as ei:
        CmdVel.from_bytes(pack({**raw(SAMPLES[0]), "v": NAN}))
    e = ei.value
    assert isinstance(e, DecodeError)
    assert e.field == "v" and e.msg_type == "CmdVel" and "CmdVel.v" in str(e) and "NaN" in str(e)


# ------------------------------------------------------------------ rejections
def with_(msg, **changes):
    """The wire map of ``msg`` with wire keys changed (value ``...`` deletes the key)."""
    d = raw(msg)
    for k, v in changes.items():
        if v is ...:
            del d[k]
        else:
            d[k] = v
    return pack(d)


CMD, DEV, ODOM, SCAN, FORCE, _, DEBUG, _, EVENT, MOVERS = SAMPLES

REJECT = [
    # (case id, message class, payload, field named, words in the reason)
    ("empty", CmdVel, b"", "<payload>", "below the smallest valid encoding (20)"),
    ("garbage", CmdVel, b"\xc1\xc1", "<payload>", "below the smallest"),
    ("garbage-long", CmdVel, b"\xc1" * 40, "<payload>", "first byte 0xc1"),
    ("map-header-then-garbage", CmdVel, b"\x86" + b"\xc1" * 40, "<payload>", "not msgpack"),
    ("strided-view", CmdVel, memoryview(b"\x86" * 80)[::2], "<payload>", "contiguous"),
    ("truncated", Scan, SCAN.to_bytes()[:-3], "<payload>", "not msgpack"),
    ("trailing", CmdVel, CMD.to_bytes() + b"\x00", "<payload>", "not msgpack"),
    ("not-bytes", CmdVel, "hello", "<payload>", "expected bytes"),
    ("list", CmdVel, pack([1, 2, 3]), "<payload>", "below the smallest"),
    ("long-list", CmdVel, pack(list(range(30))), "<payload>", "first byte 0xdc"),
    ("scalar", CmdVel, pack(3.0), "<payload>", "below the smallest"),
    ("string-payload", CmdVel, pack("x" * 40), "<payload>", "first byte 0xd9"),
    ("int-map-key", CmdVel, pack({**raw(CMD), 1: 2}), "<payload>", "not msgpack"),
    ("missing", CmdVel, with_(CMD, w=...), "omega", "missing"),
    ("missing-seq", Odom, with_(ODOM, n=...), "seq", "missing"),
    ("unknown", CmdVel, with_(CMD, zz=1), "zz", "unknown"),
    ("unknown-long-name", CmdVel, with_(CMD, omega=1.0), "omega", "unknown"),
    ("str-for-float", CmdVel, with_(CMD, v="1.0"), "v", "number"),
    ("none-for-float", DeviceState, with_(DEV, fow=None), "f_op_omega", "number"),
    ("bool-for-float", CmdVel, with_(CMD, v=True), "v", "number"),
    ("bool-for-int", CmdVel, with_(CMD, n=True), "seq", "integer"),
    ("float-for-int", CmdVel, with_(CMD, t=1.0), "t", "integer"),
    ("negative-seq", CmdVel, with_(CMD, n=-1), "seq", ">= 0"),
    ("negative-stamp", Odom, with_(ODOM, t=-5), "t", ">= 0"),
    ("nan", CmdVel, with_(CMD, v=NAN), "v", "NaN"),
    ("inf", CmdVel, with_(CMD, w=INF), "omega", "finite"),
    ("neg-inf", DeviceState, with_(DEV, x1=-INF), "x1", "finite"),
    ("int-for-bool", Odom, with_(ODOM, c=1), "collided", "bool"),
    ("list-for-array", Scan, with_(SCAN, a=[0.0] * 7), "<payload>", "max_array_len"),
    ("str-for-array", Scan, with_(SCAN, a="abcd" * 7), "angles", "float32 bytes"),
    ("array-odd-bytes", Scan, with_(SCAN, a=f32(*range(7)) + b"\x00"), "angles", "multiple of 4"),
    (
        "array-too-long",
        Scan,
        with_(SCAN, a=f32(*[0.0] * (MAX_ARRAY_LEN + 1)), r=f32(*[1.0] * (MAX_ARRAY_LEN + 1))),
        "<payload>",
        "exceeds",
    ),
    ("seq-2^63", CmdVel, with_(CMD, n=2**63), "seq", "<= 9223372036854775807"),
    ("stamp-2^64-1", CmdVel, with_(CMD, t=2**64 - 1), "t", "<= 9223372036854775807"),
    ("scan-stamp-2^63", AssistForce, with_(FORCE, sct=2**63), "scan_t", "<="),
    ("incarnation-missing", CmdVel, with_(CMD, i=...), "incarnation", "missing"),
    ("clock-2^63", Odom, with_(ODOM, ck=2**63), "clock", "<="),
    ("nested-map", CmdVel, with_(CMD, v={"a": {}}), "<payload>", "nested map"),
    ("oversized", CmdVel, with_(CMD, v=b"x" * 200), "<payload>", "exceeds the bound"),
    ("ext", CmdVel, with_(CMD, v=msgpack.ExtType(1, b"ab")), "<payload>", "max_ext_len"),
    ("long-string", AssistForce, with_(FORCE, st="o" * 65), "<payload>", "exceeds the bound"),
    ("string-in-a-scan", Scan, with_(SCAN, zz="o" * 65), "<payload>", "max_str_len"),
    ("array-nan", Scan, with_(SCAN, a=f32(0, 0, 0, NAN, 0, 0, 0)), "angles", "finite"),
    ("array-inf", Scan, with_(SCAN, a=f32(0, 0, 0, INF, 0, 0, 0)), "angles", "finite"),
    ("range-zero", Scan, with_(SCAN, r=f32(1, 1, 1, 0, 1, 1, 1)), "ranges", "> 0"),
    ("range-negative", Scan, with_(SCAN, r=f32(1, 1, 1, -2, 1, 1, 1)), "ranges", "> 0"),
    ("range-inf", Scan, with_(SCAN, r=f32(1, 1, 1, INF, 1, 1, 1)), "ranges", "finite"),
    ("lengths-differ", Scan, with_(SCAN, r=f32(1, 2)), "ranges", "length"),
    ("case-out-of-set", AssistForce, with_(FORCE, k=3), "case", "one of"),
    ("case-bool", AssistForce, with_(FORCE, k=True), "case", "integer"),
    ("ttc-nan", AssistForce, with_(FORCE, ttc=NAN), "ttc", "NaN"),
    ("ttc-negative", AssistForce, with_(FORCE, ttc=-0.5), "ttc", ">= 0"),
    ("ttc-neg-inf", AssistForce, with_(FORCE, ttc=-INF), "ttc", "finite"),
    ("state-unknown", AssistForce, with_(FORCE, st="fine"), "state", "one of"),
    ("state-bytes", AssistForce, with_(FORCE, st=b"ok"), "state", "string"),
    ("method-unknown", AssistForce, with_(FORCE, m="magic"), "method", "one of"),
    ("scan-stamp-negative", AssistForce, with_(FORCE, sct=-1), "scan_t", ">= 0"),
    ("arc-omega-inf", AssistDebug, with_(DEBUG, aw=f32(0, INF, 1)), "arc_omega", "finite"),
    ("arc-ttc-nan", AssistDebug, with_(DEBUG, at=f32(0, NAN, 1)), "arc_ttc", "NaN"),
    ("arc-ttc-negative", AssistDebug, with_(DEBUG, at=f32(0, -1, 1)), "arc_ttc", "negative"),
    ("arc-ttc-neg-inf", AssistDebug, with_(DEBUG, at=f32(0, -INF, 1)), "arc_ttc", "negative"),
    ("arcs-lengths-differ", AssistDebug, with_(DEBUG, at=f32(0, 1)), "arc_ttc", "length"),
    ("chosen-below", AssistDebug, with_(DEBUG, ch=-2), "chosen", ">= -1"),
    ("chosen-out-of-range", AssistDebug, with_(DEBUG, ch=3), "chosen", "out of range"),
    ("event-kind", RobotEvent, with_(EVENT, k="explosion"), "kind", "one of"),
    ("movers-lengths-differ", Movers, with_(MOVERS, vy=f32(0)), "yaw", "length differs from x"),
    ("movers-world-t-negative", Movers, with_(MOVERS, wt=-1.0), "world_t", ">= 0"),
    ("movers-oversized", Movers, with_(MOVERS, x=f32(*[0.0] * 1000)), "<payload>", "exceeds the bound"),
    (
        "movers-too-many",
        Movers,
        with_(MOVERS, **{k: f32(*[0.0] * 65) for k in ("x", "y", "vx", "vy", "yaw")}),
        "x",
        "length 65 exceeds 64",
    ),
]


@pytest.mark.parametrize("cls,payload,field,words", [r[1:] for r in REJECT], ids=[r[0] for r in REJECT])
def test_rejects_naming_the_field(cls, payload, field, words):
    with pytest.raises(DecodeError) as ei:
        cls.from_bytes(payload)
    e = ei.value
    assert e.field == field, str(e)
    assert field in str(e)
    assert words in e.reason, str(e)


def test_inf_allowed_where_documented():
    assert AssistForce.from_bytes(with_(FORCE, ttc=INF)).ttc == INF
    arc = AssistDebug.from_bytes(with_(DEBUG, at=f32(INF, INF, INF)))
    assert np.isinf(arc.arc_ttc).all()
    n = MAX_ARRAY_LEN
    big = Scan.from_bytes(with_(SCAN, a=f32(*[0.0] * n), r=f32(*[1.0] * n)))
    assert len(big.angles) == n


def test_stamps_up_to_2_63_minus_1_are_accepted():
    top = 2**63 - 1
    m = CmdVel.from_bytes(with_(CMD, n=top, t=top, i=top, ck=top))
    assert (m.seq, m.t, m.incarnation, m.clock) == (top, top, top, top)


def test_every_message_carries_this_process_incarnation_and_clock():
    for msg in SAMPLES:
        d = raw(msg)
        assert d["i"] == INCARNATION and d["ck"] == CLOCK_DOMAIN
        assert type(msg).from_bytes(msg.to_bytes()).incarnation == INCARNATION
    other = CmdVel(seq=0, t=0, v=0.0, omega=0.0, incarnation=5, clock=7)
    assert (CmdVel.from_bytes(other.to_bytes()).incarnation, CmdVel.from_bytes(other.to_bytes()).clock) == (5, 7)


def test_the_largest_valid_message_fits_its_bound():
    """``max_bytes`` is checked before parsing: it must not refuse a valid message."""
    n = MAX_ARRAY_LEN
    top = 2**63 - 1
    big = Scan(
        seq=top,
        t=top,
        angles=np.zeros(n),
        ranges=np.full(n, 1e30),
        mount_x=-1e300,
        mount_y=1e300,
        mount_yaw=0.1,
        incarnation=top,
        clock=top,
    )
    assert len(big.to_bytes()) <= Scan.max_bytes
    assert len(Scan.from_bytes(big.to_bytes()).ranges) == n
    for msg in SAMPLES:
        assert len(msg.to_bytes()) <= type(msg).max_bytes <= 6 * 4 * MAX_ARRAY_LEN


def _smallest_map(cls) -> dict:
    """The wire map of ``cls`` with every value in its shortest valid encoding."""
    smallest = {"int": 0, "float": 0, "bool": False, "array": b""}
    d = {}
    for _, key, kind in cls._table:
        if cls is AssistDebug and key == "ch":
            d[key] = -1  # no arcs, none chosen
        elif kind.name == "str":
            d[key] = min(
                (
                    c
                    for c in (
                        "ok",
                        "none",
                        "collision",
                        "start_line",
                        "finish_line",
                        "stale",
                        "off",
                        "proposed",
                        "conventional",
                    )
                    if _accepts(kind, c)
                ),
                key=len,
            )
        else:
            d[key] = smallest[kind.name]
    return d


def _accepts(kind, v) -> bool:
    try:
        kind.check(v)
        return True
    except Exception:
        return False


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=lambda c: c.__name__)
def test_the_smallest_valid_message_meets_its_lower_bound(cls):
    """``min_bytes`` is checked before parsing: the smallest valid encoding is exactly that long
    and accepted, one byte fewer is refused before msgpack."""
    payload = pack(_smallest_map(cls))
    assert len(payload) == cls.min_bytes
    assert cls.from_bytes(payload).seq == 0
    for msg in SAMPLES:
        assert len(msg.to_bytes()) >= type(msg).min_bytes
    assert "below the smallest" in cls.precheck(payload[:-1])


def test_a_nested_decode_bomb_is_refused_without_building_it():
    """10 MB of nested maps: refused by the size bound; a bomb within the bound of a Scan is
    refused at the first nested map (the parse stops there)."""
    bomb = b"\x81\xa1a" * 3_000_000 + b"\x80"
    with pytest.raises(DecodeError, match="exceeds the bound"):
        AssistForce.from_bytes(bomb)
    inner = b"\x81\xa1a" * 1000 + b"\x80"  # 1000 levels
    wide = b"\x87" + b"".join(bytes([0xA1, ord(k)]) + inner for k in "abcdefg")
    assert len(wide) < Scan.max_bytes
    with pytest.raises(DecodeError, match="nested map"):
        Scan.from_bytes(wide)


# ------------------------------------------------------------------ fuzzing
def _only_decode_errors(cls, payload):
    try:
        m = cls.from_bytes(payload)
    except DecodeError:
        return False
    # accepted: must be a faithful, re-encodable message
    assert type(cls.from_bytes(m.to_bytes())) is cls
    return True


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=lambda c: c.__name__)
def test_fuzz_random_bytes(cls):
    rng = random.Random(20240611)
    for _ in range(1500):
        n = rng.choice([0, 1, 2, 3, 5, 8, 16, 33, 64, 120])
        _only_decode_errors(cls, bytes(rng.getrandbits(8) for _ in range(n)))


def _random_value(rng: random.Random, depth=0):
    r = rng.random()
    choices = [
        lambda: rng.randint(-3, 3),
        lambda: rng.choice([0, 1, 2, -1, 2**63 - 1, 2**64 - 1, -(2**63)]),
        lambda: rng.uniform(-10, 10),
        lambda: rng.choice([NAN, INF, -INF, -0.0, 1e308, 5e-324]),
        lambda: rng.choice([True, False, None]),
        lambda: rng.choice(["ok", "stale", "off", "proposed", "conventional", "none", "collision", "", "x" * 40]),
        lambda: f32(*[rng.choice([0.0, 1.0, -1.0, NAN, INF, -INF, 0.5]) for _ in range(rng.randint(0, 6))]),
        lambda: bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 13))),
    ]
    if depth < 2:
        choices.append(lambda: [_random_value(rng, depth + 1) for _ in range(rng.randint(0, 3))])
        choices.append(
            lambda: {str(rng.randint(0, 9)): _random_value(rng, depth + 1) for _ in range(rng.randint(0, 3))}
        )
    return choices[int(r * len(choices))]()


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=lambda c: c.__name__)
def test_fuzz_random_maps(cls):
    rng = random.Random(7 + len(cls.__name__))
    keys = [k for _, k, _ in cls._table]
    accepted = 0
    for _ in range(1500):
        mode = rng.random()
        if mode < 0.5:  # a valid message with a few fields replaced by random values
            d = raw(next(m for m in SAMPLES if type(m) is cls))
            for k in rng.sample(keys, rng.randint(1, 2)):
                d[k] = _random_value(rng)
        else:  # random subsets of the right keys, plus stray ones
            d = {k: _random_value(rng) for k in keys if rng.random() < 0.9}
            if rng.random() < 0.2:
                d[rng.choice(["zz", "", "seq", "N"])] = _random_value(rng)
        try:
            payload = pack(d)
        except (TypeError, ValueError, OverflowError):
            continue
        accepted += _only_decode_errors(cls, payload)
    assert accepted < 1500


@pytest.mark.parametrize("msg", SAMPLES, ids=_id)
def test_fuzz_mutated_valid_payloads(msg):
    rng = random.Random(99)
    good = msg.to_bytes()
    for _ in range(800):
        b = bytearray(good)
        for _ in range(rng.randint(1, 3)):
            op = rng.random()
            if op < 0.6 and b:
                b[rng.randrange(len(b))] = rng.getrandbits(8)
            elif op < 0.8 and b:
                del b[rng.randrange(len(b)) :]
            else:
                b.insert(rng.randrange(len(b) + 1), rng.getrandbits(8))
        _only_decode_errors(type(msg), bytes(b))
