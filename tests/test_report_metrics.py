"""run_metrics on a hand-built trace: every value checkable by hand.

dt = 1/128 s (exactly representable), 1281 samples, t = 0 .. 10 s, so every zero-order-hold
sum below is exact in floating point.
"""

import math

import numpy as np
import pytest

from daemon.report.metrics import (
    METRIC_KEYS,
    experiment_rows,
    hold_weights,
    integrate,
    reversal_indices,
    rising_edges,
    run_metrics,
)
from daemon.report.trace import ARRAY_FIELDS, RunTrace

DT = 1.0 / 128
N = 1281  # t = 0 .. 10 s


def hand_trace(**over):
    t = np.arange(N) * DT
    c = {k: np.zeros(N) for k in ARRAY_FIELDS}
    c["t"] = t
    c["x"] = 0.25 * t  # straight line at 0.25 m/s: polyline length 2.5 m
    c["v"] = np.full(N, 0.25)  # path 2.5 m
    v_cmd = np.full(N, 0.3)
    v_cmd[300:310] = -0.05  # one reversal ...
    v_cmd[310] = 0.005  # ... with an in-band sample (no re-arm) ...
    v_cmd[311:320] = -0.05  # ... so this is the same reversal
    v_cmd[500:511] = -0.005  # a shallow dip inside the band: not a reversal
    c["v_cmd"] = v_cmd
    collided = np.zeros(N, bool)
    collided[640:704] = True  # 64 samples = 0.5 s of contact, one onset
    c["collided"] = collided
    case = np.zeros(N, int)
    case[128:384] = 1  # 256 samples = 2 s in Case 1
    case[768:896] = 2  # 128 samples = 1 s in Case 2
    c["case"] = case
    c["f_cmd_v"] = np.where(case == 2, -2.0, 0.0)  # ∫|f_v| = 2 N·s, peak 2 N
    fw = np.where(case == 1, 1.5, np.where(case == 2, -0.5, 0.0))  # ∫|f_w| = 3 + 0.5 = 3.5 N·s
    fw[-1] = 3.0  # the last sample has zero weight but sets the peak
    c["f_cmd_omega"] = fw
    c["f_hand_v"] = np.full(N, 1.0)
    c["f_hand_omega"] = np.full(N, -0.25)  # effort = 1.25 N * 10 s
    c["ttc"] = np.full(N, np.inf)
    c["ttc"][700] = 7.5
    clr = np.full(N, np.nan)
    clr[[10, 650, 900]] = [0.4, 0.12, 0.3]
    c["clearance"] = clr
    events = [
        {"t": 0.5, "kind": "finish_line", "x": 0, "y": 0},  # before the start: ignored
        {"t": 1.0, "kind": "start_line", "x": 0.25, "y": 0},
        {"t": 5.0, "kind": "collision", "x": 1.25, "y": 0},
        {"t": 8.25, "kind": "finish_line", "x": 2.0625, "y": 0},
        {"t": 9.0, "kind": "finish_line", "x": 2.25, "y": 0},
    ]
    meta = {"subject": "B", "method": "proposed", "world": "course", "T_th": 10.0, "seed": 7, "operator": "sim"}
    c.update(over.pop("cols", {}))
    return RunTrace.from_columns({**meta, **over.pop("meta", {})}, c, over.pop("events", events))


def test_hand_checked_metrics():
    m = run_metrics(hand_trace())
    assert list(m)[:6] == ["subject", "method", "world", "T_th", "seed", "latency_ms"]
    assert (m["subject"], m["method"], m["seed"], m["latency_ms"], m["operator"]) == ("B", "proposed", 7, None, "sim")
    assert set(METRIC_KEYS) <= set(m)
    expected = {
        "completed": True,
        "t_start_s": 1.0,
        "t_finish_s": 8.25,
        "time_s": 7.25,
        "reversals_cmd": 1,
        "reversals_res": 0,
        "collisions": 1,
        "collision_events": 1,
        "contact_s": 0.5,
        "min_clearance_m": 0.12,
        "min_ttc_s": 7.5,
        "case1_s": 2.0,
        "case2_s": 1.0,
        "mean_abs_f_v": 0.2,
        "peak_abs_f_v": 2.0,
        "mean_abs_f_omega": 0.35,
        "peak_abs_f_omega": 3.0,
        "effort_Ns": 12.5,
        "path_m": 2.5,
        "path_xy_m": 2.5,
        "n_samples": N,
        "duration_s": 10.0,
    }
    for k, v in expected.items():
        assert m[k] == v, (k, m[k], v)
    assert isinstance(m["reversals_cmd"], int) and isinstance(m["completed"], bool)


def test_not_completed_and_contact_at_start():
    collided = np.zeros(N, bool)
    collided[:10] = True
    collided[20:30] = True
    m = run_metrics(
        hand_trace(
            cols={"collided": collided}, events=[{"t": 1.0, "kind": "start_line"}, {"t": 0.5, "kind": "finish_line"}]
        )
    )
    assert m["completed"] is False and math.isnan(m["time_s"]) and math.isnan(m["t_finish_s"])
    assert m["t_start_s"] == 1.0
    assert m["collisions"] == 2 and m["contact_s"] == 20 * DT and m["collision_events"] == 0
    m = run_metrics(hand_trace(events=[]))
    assert m["completed"] is False and math.isnan(m["t_start_s"])


def test_reversals_of_the_response_when_v_min_negative():
    v = np.full(N, 0.2)
    v[100:120] = -0.1
    v[200:230] = -0.1
    m = run_metrics(hand_trace(cols={"v": v}))
    assert m["reversals_res"] == 2
    assert m["path_m"] == pytest.approx(0.2 * 10 + (0.1 - 0.2) * 50 * DT, abs=1e-12)


def test_reversal_rule():
    v = np.array([0.0, -0.02, -0.02, 0.0, 0.005, -0.02, 0.02, -0.02, np.nan, 0.02, -0.5])
    np.testing.assert_array_equal(reversal_indices(v, 0.01), [1, 7, 10])
    np.testing.assert_array_equal(reversal_indices(v, 0.0), [1, 5, 7, 10])
    assert reversal_indices(np.array([-1.0, -1.0]), 0.01).tolist() == [0]  # starts armed
    assert reversal_indices(np.zeros(5)).size == 0
    with pytest.raises(ValueError):
        reversal_indices(v, -0.1)
    # a narrower band: the 0.005 sample re-arms (2 reversals there) and the shallow dip counts
    assert run_metrics(hand_trace(), reversal_eps=0.001)["reversals_cmd"] == 3


def test_integration_helpers():
    t = np.array([0.0, 1.0, 3.0, 3.5])
    np.testing.assert_array_equal(hold_weights(t), [1.0, 2.0, 0.5, 0.0])
    assert integrate(t, [1.0, 2.0, 4.0, 100.0]) == 1.0 + 4.0 + 2.0
    np.testing.assert_array_equal(rising_edges([True, True, False, True, False]), [0, 3])
    assert rising_edges([]).size == 0


def test_degenerate_traces():
    one = {k: np.zeros(1) for k in ARRAY_FIELDS}
    one["clearance"] = np.full(1, np.nan)
    tr = RunTrace.from_columns({"subject": "A", "method": "none", "world": "w", "T_th": 10, "seed": 0}, one)
    m = run_metrics(tr)
    assert m["duration_s"] == 0.0 and math.isnan(m["mean_abs_f_v"]) and math.isnan(m["min_clearance_m"])
    assert m["contact_s"] == 0.0 and m["path_xy_m"] == 0.0


def test_experiment_rows():
    rows = experiment_rows([hand_trace(), hand_trace(meta={"method": "conventional", "latency_ms": 50})])
    assert [r["method"] for r in rows] == ["proposed", "conventional"]
    assert rows[1]["latency_ms"] == 50


def test_force_against_the_assist_censored_time_and_pullbacks():
    m = run_metrics(hand_trace())
    # f_v: hand +1 N against -2 N for 1 s; f_omega: hand -0.25 N against +1.5 N for 2 s, with -0.5 N for 1 s
    assert m["against_assist_Ns"] == 1.0 + 0.5
    assert m["time_censored_s"] == m["time_s"] == 7.25
    assert math.isnan(m["pullbacks"]) and math.isnan(m["reversals_other"])  # no subject counts recorded
    unfinished = [{"t": 1.0, "kind": "start_line", "x": 0.25, "y": 0}]
    u = run_metrics(hand_trace(events=unfinished, meta={"time_limit_s": 60.0}))
    assert not u["completed"] and math.isnan(u["time_s"]) and u["time_censored_s"] == 59.0
    counts = {"pullbacks": np.where(np.arange(N) > 300, 1.0, 0.0), "stuck_pullbacks": np.zeros(N)}
    tr = hand_trace()
    p = run_metrics(RunTrace.from_columns(tr.meta, {k: getattr(tr, k) for k in ARRAY_FIELDS}, tr.events, counts))
    assert (p["pullbacks"], p["stuck_pullbacks"], p["reversals_other"]) == (1.0, 0.0, 0.0)
