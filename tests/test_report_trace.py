"""RunTrace: validation and npz round trip.  Also hosts the synthetic-run builder used by the
other ``test_report_*`` modules (``from test_report_trace import synth_trace``)."""

import json
import math

import numpy as np
import pytest

from daemon.report.trace import ARRAY_FIELDS, RunTrace
from robot_sim.world import load_world, segments_cross

_COURSE = None


def course():
    global _COURSE
    if _COURSE is None:
        _COURSE = load_world("course")
    return _COURSE


def synth_trace(
    subject="B",
    method="proposed",
    seed=0,
    *,
    duration=60.0,
    dt=0.01,
    speed=0.4,
    reversal_times=(),
    collision_times=(),
    latency_ms=None,
    world=None,
    T_th=10.0,
):
    """A plausible run along the course route: v_cmd dips below 0 at ``reversal_times``,
    contact for 0.3 s at ``collision_times``, Case 1/2 blocks with TTC dips, forces in them."""
    world = world or course()
    rng = np.random.default_rng(seed)
    n = int(round(duration / dt)) + 1
    t = np.arange(n) * dt
    v_cmd = speed + 0.03 * np.sin(2 * np.pi * t / 7.0) + 0.01 * rng.standard_normal(n)
    v_cmd[t < 1.0] = speed * t[t < 1.0]
    for tr in reversal_times:
        v_cmd[(t >= tr) & (t < tr + 0.4)] = -0.05
    v = np.maximum(v_cmd, 0.0)
    s = np.concatenate([[0.0], np.cumsum(v[:-1] * dt)])
    route = np.asarray(world.route)
    seg = np.hypot(*np.diff(route, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.minimum(s, cum[-1])
    x = np.interp(s, cum, route[:, 0]) + 0.02 * np.sin(t)
    y = np.interp(s, cum, route[:, 1])
    heading = np.unwrap(np.arctan2(*np.diff(route, axis=0).T[::-1]))
    theta = np.interp(s, cum[:-1] + 0.5 * seg, heading)
    omega = np.gradient(theta, dt)
    omega_cmd = omega + 0.02 * rng.standard_normal(n)
    case = np.zeros(n, dtype=int)
    ph = rng.uniform(0, 5)
    case[(np.sin(2 * np.pi * (t + ph) / 9.0) > 0.7)] = 1
    case[(np.sin(2 * np.pi * (t + ph) / 13.0) > 0.9)] = 2
    if method == "conventional":
        case[:] = 0
    f_cmd_omega = np.where(case > 0, 1.2 * np.sin(t), 0.0)
    f_cmd_v = np.where(case == 2, -2.0 - 0.5 * np.cos(t), 0.0)
    if method == "conventional":
        f_cmd_v = -1.5 * np.clip(v / speed, 0, 1) * (1 + 0.3 * np.sin(3 * t))
        f_cmd_omega = 0.8 * np.sin(0.7 * t)
    f_op_v = np.roll(f_cmd_v, 3) + 0.05 * rng.standard_normal(n)
    f_op_omega = np.roll(f_cmd_omega, 3) + 0.05 * rng.standard_normal(n)
    f_hand_v = 3.0 + f_op_v
    f_hand_omega = f_op_omega
    ttc = np.where(case > 0, 4.0 + 5.0 * rng.uniform(size=n), 18.0)
    ttc[(t % 11.0) < 2.0] = np.inf
    collided = np.zeros(n, dtype=bool)
    for tc in collision_times:
        collided[(t >= tc) & (t < tc + 0.3)] = True
    clearance = np.where(collided, 0.0, 0.3 + 0.2 * np.abs(np.sin(t)))
    clearance[::7] = np.nan
    events = []
    started = False
    for i in range(1, n):
        p0, p1 = (x[i - 1], y[i - 1]), (x[i], y[i])
        if not started and segments_cross(world.start_line, p0, p1):
            events.append({"t": t[i], "kind": "start_line", "x": x[i], "y": y[i]})
            started = True
        elif started and segments_cross(world.finish_line, p0, p1):
            events.append({"t": t[i], "kind": "finish_line", "x": x[i], "y": y[i]})
            break
    for i in np.flatnonzero(collided & ~np.concatenate([[False], collided[:-1]])):
        events.append({"t": t[i], "kind": "collision", "x": x[i], "y": y[i]})
    meta = {"subject": subject, "method": method, "world": world.name or "course", "T_th": T_th, "seed": seed}
    if latency_ms is not None:
        meta["latency_ms"] = latency_ms
    cols = dict(
        t=t,
        x=x,
        y=y,
        theta=theta,
        v=v,
        omega=omega,
        v_cmd=v_cmd,
        omega_cmd=omega_cmd,
        f_cmd_v=f_cmd_v,
        f_cmd_omega=f_cmd_omega,
        f_op_v=f_op_v,
        f_op_omega=f_op_omega,
        f_hand_v=f_hand_v,
        f_hand_omega=f_hand_omega,
        case=case,
        ttc=ttc,
        collided=collided,
        clearance=clearance,
    )
    return RunTrace.from_columns(meta, cols, events)


def synth_experiment(
    subjects="ABCDEF", methods=("proposed", "conventional"), *, duration=62.0, latency_ms=None, seed0=0
):
    """One run per subject and method; conventional gets more reversals and a collision."""
    out = []
    for k, s in enumerate(subjects):
        for j, m in enumerate(methods):
            nrev = (k % 3) if m == "proposed" else (k % 3) + 1 + (k % 2)
            rev = tuple(8.0 + 6.0 * i for i in range(nrev))
            col = (20.0,) if (m == "conventional" and k % 2 == 0) else ()
            sp = 0.42 if m == "proposed" else 0.36
            out.append(
                synth_trace(
                    s,
                    m,
                    seed0 + 10 * k + j,
                    duration=duration,
                    speed=sp,
                    reversal_times=rev,
                    collision_times=col,
                    latency_ms=latency_ms,
                )
            )
    return out


# ---------------------------------------------------------------------------------------------
def test_synth_trace_is_a_plausible_run():
    tr = synth_trace(duration=60.0, reversal_times=(10.0,), collision_times=(20.0,))
    assert len(tr) == 6001
    kinds = [e["kind"] for e in tr.events]
    assert kinds.count("start_line") == 1 and kinds.count("collision") == 1
    assert "finish_line" in kinds
    assert tr.case.dtype == np.int64 and tr.collided.dtype == bool
    assert not tr.t.flags.writeable


def test_npz_round_trip(tmp_path):
    tr = synth_trace(
        "C", "conventional", 3, duration=5.0, latency_ms=150, reversal_times=(2.0,), collision_times=(3.0,)
    )
    tr2 = RunTrace(
        **{
            **{k: getattr(tr, k) for k in ARRAY_FIELDS},
            "meta": {**tr.meta, "note": np.float64(1.5)},
            "events": tr.events,
            "extra": {"assist_state": np.arange(len(tr))},
        }
    )
    p = tr2.to_npz(tmp_path / "run")
    assert p.name == "run.npz" and p.is_file()
    back = RunTrace.from_npz(p)
    assert back.meta == {**tr.meta, "note": 1.5}
    assert back.events == tr.events
    for k in ARRAY_FIELDS:
        a, b = getattr(tr, k), getattr(back, k)
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    assert np.isinf(back.ttc).any() and np.isnan(back.clearance).any()
    np.testing.assert_array_equal(back.extra["assist_state"], np.arange(len(tr)))
    with np.load(p) as z:  # meta and events are plain JSON strings
        assert json.loads(str(z["meta_json"]))["subject"] == "C"


def test_from_records_and_events_sorted():
    recs = [{k: (0 if k in ("case", "collided") else float(i)) for k in ARRAY_FIELDS} for i in range(3)]
    tr = RunTrace.from_records(
        {"subject": "A", "method": "none", "world": "w", "T_th": 10, "seed": 1},
        recs,
        [{"t": 2, "kind": "finish_line", "x": None}, {"t": 1, "kind": "start_line"}],
    )
    assert [e["kind"] for e in tr.events] == ["start_line", "finish_line"]
    assert math.isnan(tr.events[0]["x"])
    assert tr.label == "subject A, none"


@pytest.mark.parametrize(
    "bad, msg",
    [
        ({"meta": {"subject": "A"}}, "missing"),
        ({"x": np.zeros(4)}, "length"),
        ({"t": np.array([0.0, 0.2, 0.1])}, "non-decreasing"),
        ({"y": np.zeros((3, 1))}, "1-D"),
        ({"events": [{"kind": "collision"}]}, "events"),
    ],
)
def test_validation(bad, msg):
    base = {k: np.zeros(3) for k in ARRAY_FIELDS}
    base["t"] = np.array([0.0, 0.01, 0.02])
    base["meta"] = {"subject": "A", "method": "proposed", "world": "course", "T_th": 10.0, "seed": 0}
    base.update(bad)
    with pytest.raises(ValueError, match=msg):
        RunTrace(**base)
