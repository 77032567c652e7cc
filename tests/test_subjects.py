"""Simulated subjects: the hand's admittance against its closed form, the response to the
assist force, the population draw, and the decision model's reactions."""

import numpy as np
import pytest

from daemon import config
from device_sim.device import HapticDevice
from device_sim.hand import ForceResponse, step_response
from device_sim.params import DeviceParams, OperatorParams
from device_sim.subject import SimulatedOperator
from device_sim.subjects import RANGES, draw, parse_subjects, population, subject_overrides
from robot_sim.world import World


@pytest.mark.parametrize("K_h, B_h, M_h", [(120.0, 6.0, 0.55), (400.0, 15.0, 0.45), (250.0, 30.0, 0.6)])
def test_admittance_step_response_matches_the_closed_form(K_h, B_h, M_h):
    """A step of the intent x_des (a force step K_h·x_des) moves the handle of the real plant
    (motor off, friction off) as (M + M_h)·ẍ + (B_h + B)·ẋ + K_h·x = K_h·x_des."""
    dev_p = DeviceParams(coulomb_friction=0.0, encoder_resolution=1e-9)
    hand = OperatorParams(K_h=K_h, B_h=B_h, M_h=M_h)
    dev = HapticDevice(dev_p, hand, V_max=0.45, Omega_max=1.5)
    step = 0.01
    dt = 1.0 / dev_p.rate_hz
    m, b = dev_p.M + M_h, B_h + dev_p.viscous_friction
    worst = 0.0
    for k in range(1, 1501):
        dev.step(dt, 0.0, 0.0, step, 0.0)
        x = dev.true_positions[0]
        worst = max(worst, abs(x - step_response(m, b, K_h, K_h * step, k * dt)))
    assert worst < 0.01 * step  # within 1 % of the step (semi-implicit Euler at 1 kHz)
    assert dev.true_positions[0] == pytest.approx(step, rel=0.01)
    # and the hand's mass matters: without it the response is a different one
    light = [step_response(dev_p.M, b, K_h, K_h * step, t) for t in (0.05, 0.1)]
    heavy = [step_response(m, b, K_h, K_h * step, t) for t in (0.05, 0.1)]
    assert max(abs(a - c) for a, c in zip(light, heavy)) > 0.05 * step


def test_the_voluntary_response_reacts_to_the_assist_force_after_the_delay_above_the_threshold():
    p = OperatorParams(K_h=200.0, reaction_delay=0.3, force_threshold=0.5, yield_gain=1.0)
    r = ForceResponse(p)
    ms = 1_000_000
    assert r.offsets(0, (2.0, 0.3)) == (0.0, 0.0)  # nothing yet: the reaction delay
    assert r.offsets(299 * ms, (2.0, 0.3)) == (0.0, 0.0)
    d1, d2 = r.offsets(300 * ms, (0.0, 0.0))  # now acting on what was felt at t = 0
    assert d1 == pytest.approx(2.0 / 200.0) and d2 == 0.0  # 0.3 N is below the threshold
    resist = ForceResponse(OperatorParams(K_h=200.0, reaction_delay=0.0, force_threshold=0.5, yield_gain=-0.5))
    assert resist.offsets(0, (-3.0, 1.0)) == pytest.approx((0.5 * 3.0 / 200.0, -0.5 * 1.0 / 200.0))
    passive = ForceResponse(OperatorParams(yield_gain=0.0, reaction_delay=0.0))
    assert passive.offsets(0, (5.0, 5.0)) == (0.0, 0.0)


def test_population_draw_is_deterministic_nested_and_within_the_ranges():
    a = [draw(i) for i in range(10)]
    assert a == [draw(i) for i in range(10)]  # same seed, same subjects
    assert draw(0) != draw(1) and draw(0, population_seed=7) != draw(0)
    assert population(10) == parse_subjects("A-J") == list("ABCDEFGHIJ")
    names = population(40)
    assert names[:10] == list("ABCDEFGHIJ") and names[26] == "S027" and names[-1] == "S040"
    assert parse_subjects("S027-S029,B") == ["S027", "S028", "S029", "B"]
    big = [draw(i) for i in range(200)]
    for key, (kind, lo, hi) in RANGES.items():
        values = np.array([s[key] for s in big])
        mag = np.abs(values) if kind == "signed" else values
        assert mag.min() >= lo - 1e-4 and mag.max() <= hi + 1e-4, key
        assert mag.max() - mag.min() > 0.5 * (hi - lo), key  # the range is used, not one value
    # every drawn subject is a valid configuration
    cfg = config.load(None, subject_overrides("S100"))
    assert cfg.operator.K_h == draw(99)["K_h"]
    with pytest.raises(ValueError, match="subject 'a'"):
        parse_subjects("a")


def corridor(obstacles=(), circles=(), length=8.0):
    walls = [[-1.0, 0.6, length, 0.6], [-1.0, -0.6, length, -0.6]]
    return World.from_arrays([*walls, *obstacles], circles, route=((0.0, 0.0), (length, 0.0)))


def subject(world, **kw):
    base = dict(
        fov_deg=80.0,
        view_range=4.0,
        video_latency=0.1,
        dist_bias=0.0,
        dist_noise=0.1,
        reaction_delay=0.3,
        surprise_delay=1.2,
        correction_period=0.3,
        panic_dist=0.3,
        loop=False,
        seed=3,
    )
    base.update(kw)
    return SimulatedOperator(world, OperatorParams(**base), omega_max=1.5, half_width=0.19, length=0.45)


def look(op, pose, t_s):
    """Feed the camera the same pose for t_s seconds at 100 Hz; return the last intent."""
    out = (0.0, 0.0)
    for k in range(int(t_s * 100)):
        op.see(k * 10_000_000, pose)
        out = op.intend(k * 10_000_000)
    return out


def test_a_clear_corridor_is_driven_at_the_preferred_speed_after_the_delays():
    op = subject(corridor(), speed=0.3, narrow_width=1.0)
    assert look(op, (0.0, 0.0, 0.0), 0.35) == (0.0, 0.0)  # video latency + reaction delay: nothing yet
    v, w = look(subject(corridor(), speed=0.3, narrow_width=1.0), (0.0, 0.0, 0.0), 1.5)
    assert v == pytest.approx(0.3, rel=0.05) and abs(w) < 0.3


def test_a_post_ahead_is_passed_on_the_free_side_and_a_narrow_passage_slows_down():
    post = corridor(circles=[[1.8, 0.3, 0.25]])  # blocks the left half 1.8 m ahead
    v, w = look(subject(post), (0.0, 0.0, 0.0), 1.5)
    assert w < -0.05  # turns right, toward the open side
    wide = look(subject(corridor(), narrow_width=1.0), (0.0, 0.0, 0.0), 1.5)[0]
    narrow = look(subject(corridor(), narrow_width=2.5), (0.0, 0.0, 0.0), 1.5)[0]
    assert narrow < 0.7 * wide


def test_a_wall_too_close_makes_the_subject_pull_back():
    wall = corridor(obstacles=[[0.45, -0.6, 0.45, 0.6]])  # 0.225 m ahead of the bumper
    op = subject(wall)
    assert look(op, (0.0, 0.0, 0.0), 1.2) == (0.0, 0.0)  # a surprise: frozen for surprise_delay
    assert op.surprises == 1 and op.backoffs == 1
    op = subject(wall, surprise_delay=0.3)  # (once the freeze is over it acts on the newest look)
    v, _ = look(op, (0.0, 0.0, 0.0), 0.7)
    assert v < 0.0


def test_course_progress_does_not_jump_to_another_corridor():
    """A robot that backs a little in the right corridor of the loop stays in it (the bottom
    corridor is closer in arc length than in space)."""
    from device_sim.operator import CourseTracker

    trk = CourseTracker([[1.0, 5.1], [7.1, 5.1], [7.1, 0.9], [0.9, 0.9]])
    for x, y in ((3.0, 5.1), (5.5, 5.1), (7.0, 4.9)):
        trk.update(x, y)
    assert trk.update(6.77, 3.80) == pytest.approx(7.4)
    assert trk.update(6.77, 3.82) == pytest.approx(7.4)  # slid back 2 cm: progress kept
    assert trk.update(6.9, 2.0) == pytest.approx(6.1 + 3.1)
