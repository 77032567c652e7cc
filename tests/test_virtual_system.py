"""The virtual-time executor: determinism, the closed loop on the course, latency injection,
staleness in virtual time, and the executor's own rules (tick rates, ordering, queries)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from daemon import config
from daemon.nodes.base import Task
from daemon.messages import AssistDebug, AssistForce, CmdVel, Odom, RobotEvent
from daemon.virtual import STANDARD_SIGNALS, VirtualSystem


def make(*overrides: str, seed: int | None = 0, **kw) -> VirtualSystem:
    return VirtualSystem(config.load(None, list(overrides)), seed=seed, **kw)


def probe(vs: VirtualSystem, suffix: str, size: int = 100_000):
    """An extra subscriber: every (key, payload, arrival_ns) on ``{ns}/suffix``."""
    return vs.bus().inbox(f"{vs.ns}/{suffix}", size=size)


def drain(box) -> list[tuple[str, bytes, int]]:
    out = []
    while (m := box.try_recv()) is not None:
        out.append(m)
    return out


# ------------------------------------------------------------------ determinism
def test_same_seed_and_config_give_bit_identical_runs():
    overrides = (
        'latency."robot/scan".jitter_ms=7',
        'latency."assist/force".loss=0.2',
        'latency."device/cmd_vel".delay_ms=3',
        'latency."robot/odom".jitter_ms=4',
    )
    runs = []
    for _ in range(2):
        vs = make(*overrides, seed=7)
        rec = vs.recorder(0.01)
        vs.run(20.0)
        runs.append((rec.data(), tuple(vs.robot.state_xy), vs.link_stats(), vs.assist.seq))
    (a, pose_a, links_a, seq_a), (b, pose_b, links_b, seq_b) = runs
    assert set(a) == set(b) == {"t", *STANDARD_SIGNALS}
    for name in a:
        assert a[name].tobytes() == b[name].tobytes(), name
    assert pose_a == pose_b and links_a == links_b and seq_a == seq_b
    assert len(a["t"]) == 2001 and a["distance_m"][-1] > 2.0  # it actually drove
    assert links_a["assist/force"].dropped > 0  # the seeded draws were exercised


def test_another_seed_changes_only_the_injected_draws():
    stats = []
    for seed in (1, 2):
        vs = make('latency."assist/force".loss=0.5', seed=seed)
        vs.run(3.0)
        stats.append(vs.link_stats()["assist/force"].dropped)
    assert stats[0] != stats[1]


# ------------------------------------------------------------------ the closed loop
def test_closed_loop_drives_around_the_course():
    vs = make()
    r = vs.run(70.0)
    robot = vs.status("robot")
    assert robot["distance_m"] > 15.0
    assert robot["lines_crossed"]["start_line"] >= 1
    assist = vs.status("assist")
    assert assist["links"]["robot/scan"]["received"] >= 0.95 * 70 * vs.config.lrf.rate_hz
    assert assist["assist_state"] == "ok" and vs.assist.seq > 2000
    assert vs.device.force_in.received > 2000  # the forces reached the device
    assert assist["case_time_s"][1] > 1.0  # and the assist acted on the way
    assert r.simulated_s == pytest.approx(70.0) and not r.stopped


def test_nodes_tick_at_their_own_rates():
    vs = make()
    assert {n: r.base_period_s for n, r in vs.runners.items()} == {"device": 0.001, "robot": 0.005, "assist": 0.005}
    seen = []
    runner = vs.runners["assist"]
    task = runner.tasks[0]
    assert task.name == "assist" and task.period_s == 0.005

    def probe_fn(t, dt, fn=task.fn):
        seen.append((t, dt))
        fn(t, dt)

    runner.tasks = [Task(task.name, task.period_s, probe_fn), *runner.tasks[1:]]
    vs.run(1.0)
    ticks = {n: r.ticks for n, r in vs.runners.items()}
    assert ticks == {"device": 1001, "robot": 201, "assist": 201}  # t = 0 ... 1 s inclusive
    assert [t for t, _ in seen] == [k * 5_000_000 for k in range(201)]
    assert all(dt == 0.005 for _, dt in seen)


def test_run_stops_on_the_predicate_and_continues_later():
    vs = make()
    r = vs.run(60.0, stop=lambda s: s.robot.distance_m > 1.0)
    assert r.stopped and 2.0 < r.t_s < 10.0 and vs.robot.distance_m > 1.0
    t_stop = vs.t_s
    r2 = vs.run_for(1.0)
    assert not r2.stopped and vs.t_s == pytest.approx(t_stop + 1.0)


def test_recorder_and_samplers_in_virtual_time():
    vs = make()
    seen = []
    h = vs.on_sample(0.1, lambda s: seen.append(s.t_s))
    rec = vs.recorder(0.05, signals=["x", "v", "case"], extra={"scans": lambda s: s.assist.scan_in.received})
    vs.at(0.25, lambda s: seen.append(-s.t_s))
    vs.run(1.0)
    h.cancel()
    vs.run(2.0)
    assert seen[:3] == [0.0, 0.1, 0.2] and -0.25 in seen and max(seen) == pytest.approx(1.0)
    d = rec.data()
    assert list(d) == ["t", "x", "v", "case", "scans"] and len(d["t"]) == 41
    np.testing.assert_allclose(np.diff(d["t"]), 0.05)
    assert d["scans"][-1] == vs.assist.scan_in.received > 70


# ------------------------------------------------------------------ latency injection
@pytest.mark.parametrize("delay_ms", [50.0, 0.0])
def test_scan_delay_is_measured_by_the_assist(delay_ms):
    vs = make(f'latency."robot/scan".delay_ms={delay_ms}')
    vs.run(3.0)
    link = vs.status("assist")["links"]["robot/scan"]
    assert link["received"] > 100
    if delay_ms:
        assert link["latency_ms_p50"] == pytest.approx(delay_ms, abs=1.0)
        assert link["latency_ms_p99"] == pytest.approx(delay_ms, abs=1.0)
    else:
        assert abs(link["latency_ms_p50"]) < 1e-6
    # the other links are untouched
    assert abs(vs.status("assist")["links"]["robot/odom"]["latency_ms_p50"]) < 1e-6


def test_loss_drops_about_half_of_the_forces():
    vs = make('latency."assist/force".loss=0.5', seed=3)
    vs.run(10.0)
    st = vs.link_stats()["assist/force"]
    assert st.sent == vs.assist.seq > 350
    assert st.dropped / st.sent == pytest.approx(0.5, abs=0.1)
    assert vs.device.force_in.received == st.delivered == st.sent - st.dropped


def test_jitter_never_reorders_a_link():
    vs = make('latency."robot/odom".delay_ms=5', 'latency."robot/odom".jitter_ms=30', seed=4)
    box = probe(vs, "robot/odom")
    vs.run(5.0)
    msgs = [(Odom.from_bytes(p), t) for _, p, t in drain(box)]
    seqs = [m.seq for m, _ in msgs]
    arrivals = [t for _, t in msgs]
    lat = np.array([(t - m.t) * 1e-6 for m, t in msgs])
    assert len(msgs) > 400 and seqs == sorted(set(seqs)) and seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert arrivals == sorted(arrivals)
    assert lat.min() >= 5.0 - 1e-9 and lat.max() <= 35.0 + 10.0 + 1e-9  # held back at most one period
    assert lat.max() - lat.min() > 10.0  # the jitter did something


def test_keys_without_a_latency_entry_arrive_at_send_time():
    vs = make('latency."robot/scan".delay_ms=20')
    box = probe(vs, "assist/debug")
    vs.run(1.0)
    got = drain(box)
    assert len(got) > 30 and all(t == AssistDebug.from_bytes(p).t for _, p, t in got)


def test_links_can_be_changed_at_run_time():
    vs = make()
    vs.run(1.0)
    vs.set_link("robot/scan", delay_ms=40.0)
    vs.run(3.0)
    assert vs.status("assist")["links"]["robot/scan"]["latency_ms_p50"] == pytest.approx(40.0, abs=1.0)
    vs.restore("robot/scan")
    assert vs.link_stats()["robot/scan"].max_delay_ms == pytest.approx(40.0)
    with pytest.raises(KeyError, match="unknown link"):
        vs.cut("robot/nothing")


# ------------------------------------------------------------------ staleness in virtual time
def test_robot_stops_when_cmd_vel_is_cut():
    vs = make()
    vs.run(15.0)
    s0 = vs.robot.state_xy
    assert s0.v > 0.1  # driving
    t_cut = vs.t_s
    vs.cut("device/cmd_vel")
    r = vs.config.robot
    timeout = vs.config.timeouts.cmd_vel
    period = 1.0 / r.motion_rate_hz
    decel = max(abs(s0.v) / r.dV_max, abs(s0.omega) / r.dOmega_max)
    # still executing the last command until the timeout
    vs.run(t_cut + 0.5 * timeout)
    assert vs.robot.state_xy.v > 0.1 and vs.status("robot")["cmd_fresh"]
    stopped_at = []
    vs.run(
        t_cut + timeout + period + decel + 0.5,
        stop=lambda s: (
            (s.robot.state_xy.v == 0.0 and s.robot.state_xy.omega == 0.0 and stopped_at.append(s.t_s))
            or bool(stopped_at)
        ),
        stop_period_s=0.001,
    )
    assert stopped_at, "the robot did not stop"
    assert stopped_at[0] <= t_cut + timeout + period + decel + 1e-6
    assert not vs.status("robot")["cmd_fresh"]
    vs.run_for(1.0)  # and stays stopped while nothing arrives
    assert vs.robot.state_xy.v == 0.0 and vs.robot.state_xy.omega == 0.0
    assert vs.link_stats()["device/cmd_vel"].dropped > 90


def test_device_ramps_the_force_down_when_the_assist_link_is_cut():
    vs = make()
    vs.run(8.0)
    vs.cut("assist/force")
    t_cut = vs.t_s
    vs.run(t_cut + vs.config.timeouts.force + vs.config.timeouts.force_ramp + 0.05)
    st = vs.status("device")
    assert st["assist"] == "stale" and st["force_scale"] == 0.0


# ------------------------------------------------------------------ queries and API
def test_status_and_config_queries_are_answered_in_virtual_time():
    vs = make()
    vs.run(0.1)
    t = vs.t_s
    bus = vs.bus()
    replies = bus.get(f"{vs.ns}/robot/status")
    assert len(replies) == 1 and json.loads(replies[0][1])["node"] == "robot"
    assert t < vs.t_s <= t + 0.06  # answered by the node's own service task (20 Hz)
    replies = bus.get(f"{vs.ns}/robot/config/timeouts/cmd_vel", payload=b"0.3")
    assert json.loads(replies[0][1])["ok"] is True
    assert vs.robot.config.timeouts.cmd_vel == 0.3


def test_subset_of_nodes_and_injected_messages():
    vs = make(nodes=("robot",))
    assert list(vs.nodes) == ["robot"]
    events = probe(vs, "robot/event")
    pub = vs.bus().publisher(f"{vs.ns}/device/cmd_vel")

    def drive(s):
        pub.put(CmdVel(seq=int(s.t_s * 100) + 1, t=s.now_ns, v=0.3, omega=0.0).to_bytes())

    vs.on_sample(0.01, drive)
    vs.run(5.0)
    assert vs.robot.distance_m > 1.0
    kinds = [RobotEvent.from_bytes(p).kind for _, p, _ in drain(events)]
    assert "start_line" in kinds
    with pytest.raises(KeyError):
        vs.device  # noqa: B018 - not part of this system


def test_close_stops_safely():
    vs = make()
    box = probe(vs, "assist/force")
    vs.run(2.0)
    vs.close()
    assert vs.robot.state_xy.v == 0.0 and vs.device.force_scale == 0.0
    assert vs.assist.state == "inactive"
    vs.run_for(0.01)  # the last messages are delivered
    assert AssistForce.from_bytes(drain(box)[-1][1]).state == "off"


def test_benchmark_reports_speed(capsys):
    from daemon.bench.virtual import benchmark_virtual, compare_kernels

    out = benchmark_virtual(sim_s=0.5, repeats=2)
    assert len(out["speeds"]) == 2 and out["median_speed"] > 0 and math.isfinite(out["median_cpu_speed"])
    assert "real time" in capsys.readouterr().out
    both = compare_kernels(sim_s=0.5, repeats=1, echo=None)
    assert both["same_pose"]  # the compiled kernels drive the same run
    assert both["ratio"] > 0 and len(both["readable"]["speeds"]) == len(both["compiled"]["speeds"]) == 1


def test_bench_parts_time_every_compiled_part_and_find_it_agrees_with_its_readable_twin():
    from daemon.bench.virtual import compare_parts

    parts = compare_parts(calls=4, seed=3)
    names = " | ".join(parts)
    for part in ("LRF ray caster", "footprint clearance", "assist step", "device tick"):
        assert part in names
    for name, r in parts.items():
        assert r["calls"] == 4 and r["readable_us"] > 0 and r["compiled_us"] > 0, name
        assert r["disagreements"] == 0, name  # same results on the same inputs (each twin keeps its own state)
