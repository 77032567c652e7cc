"""Plant integration, friction, end stops, encoder quantisation, hand law."""

from __future__ import annotations

import math
import random
from dataclasses import replace

import pytest

from device_sim import DeviceParams, HapticDevice, OperatorParams
from device_sim.hand import Hand, hand_force
from device_sim.plant import Encoder, LinearMotorAxis, plant_friction

P = DeviceParams()


def test_constant_current_frictionless_matches_semi_implicit_euler():
    # v_n = n·A·h, x_n = A·h²·n(n+1)/2 with A = K_t·I/M (hand-derived for v += h·a; x += h·v).
    p = replace(P, coulomb_friction=0.0, viscous_friction=0.0)
    ax = LinearMotorAxis(p)
    I, h = 0.1, 1e-3
    A = p.K_t * I / p.M
    for n in range(1, 51):
        ax.advance(h, I)
        assert ax.v == pytest.approx(n * A * h, rel=1e-12)
        assert ax.x == pytest.approx(A * h * h * n * (n + 1) / 2, rel=1e-12)
    # and the continuous answer ½·A·t² within the O(h) error of the scheme
    assert ax.x == pytest.approx(0.5 * A * 0.05**2, rel=0.03)


def test_viscous_terminal_velocity():
    # M·v' = K_t·I − F_c·tanh(v/ε) − B·v → v∞ solves K_t·I = F_c·tanh(v/ε) + B·v; with
    # v∞ ≫ ε, tanh ≈ 1: v∞ = (K_t·I − F_c)/B.  Remove the end stops by a long stroke.
    p = replace(P, L_max=1.0)
    ax = LinearMotorAxis(p)
    I = 0.05  # 0.4 N drive → 0.05 m/s; time constant M/B = 0.275 s, run 18 of them
    for _ in range(5000):
        ax.advance(1e-3, I)
    assert ax.v == pytest.approx((p.K_t * I - p.coulomb_friction) / p.viscous_friction, rel=1e-6)


def test_friction_is_smooth_and_odd():
    assert plant_friction(0.0, 0.3, 2.0, 0.002) == 0.0
    assert plant_friction(0.1, 0.3, 2.0, 0.002) == pytest.approx(0.3 + 0.2, rel=1e-9)
    assert plant_friction(-0.1, 0.3, 2.0, 0.002) == -plant_friction(0.1, 0.3, 2.0, 0.002)


def test_substeps_equal_repeated_small_steps():
    a, b = LinearMotorAxis(P), LinearMotorAxis(P)
    for _ in range(3):
        a.advance(0.01, 0.3, 0.02, 300.0, 5.0)
        for _ in range(10):
            b.advance(0.001, 0.3, 0.02, 300.0, 5.0)
    assert a.x == pytest.approx(b.x, rel=1e-12)
    assert a.v == pytest.approx(b.v, rel=1e-12)


def test_advance_returns_hand_force_of_the_new_state():
    ax = LinearMotorAxis(P)
    f = ax.advance(1e-3, 0.0, 0.01, 300.0, 5.0)
    assert f == pytest.approx(hand_force(300.0, 5.0, 0.01, ax.x, ax.v), rel=1e-15)
    assert Hand(OperatorParams(K_h=300.0, B_h=5.0)).force(0.01, ax.x, ax.v) == f
    # hand law: K_h·(x_des − x) − B_h·ẋ
    assert hand_force(300.0, 5.0, 0.02, 0.01, 0.1) == pytest.approx(300 * 0.01 - 5 * 0.1)


def _max_penetration_bound(K_h, x_des, L, k):
    """Energy bound: ½·k·p² ≤ ½·K_h·(x_des² − (x_des − L − p)²) (friction only dissipates)."""
    lo, hi = 0.0, 1.0
    for _ in range(80):
        p = 0.5 * (lo + hi)
        if 0.5 * k * p * p <= 0.5 * K_h * (x_des**2 - (x_des - L - p) ** 2):
            lo = p
        else:
            hi = p
    return lo


@pytest.mark.parametrize("active", [False, True])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_end_stops_hold_the_handle_under_a_large_push(active, sign):
    # The hand (300 N/m) pulls toward 0.15 m, three stroke lengths out: 30 N at the stop.
    K_h, x_des = 300.0, 0.15
    dev = HapticDevice(P, OperatorParams(K_h=K_h, B_h=5.0), V_max=0.45, Omega_max=1.5)
    if active:
        dev.activate()
    xs = []
    for _ in range(1500):
        dev.step(1e-3, 0.0, 0.0, sign * x_des, -sign * x_des)
        xs.append(dev.axes[0].plant.x * sign)
        assert dev.axes[1].plant.x * -sign == pytest.approx(xs[-1], abs=1e-12)  # axes identical
    L, k = P.L_max, P.end_stop_stiffness
    assert max(xs) <= L + _max_penetration_bound(K_h, x_des, L, k)
    # static equilibrium K_h·(x_des − x) = k·(x − L): penetration K_h·(x_des − L)/(k + K_h)
    p_static = K_h * (x_des - L) / (k + K_h)
    assert xs[-1] - L == pytest.approx(p_static, rel=0.02)
    assert p_static < 0.002  # "small": 1 mm for a 30 N push


def test_released_handle_pushed_by_force_command_rests_in_the_pad():
    dev = HapticDevice(P, OperatorParams(K_h=0.0, B_h=0.0), V_max=0.45, Omega_max=1.5)
    dev.activate()
    for _ in range(2000):
        out = dev.step(1e-3, 5.0, -5.0, 0.0, 0.0)
    # nothing but the pad holds the handle: penetration f/k (force loop stable in stiff contact)
    assert dev.axes[0].plant.x - P.L_max == pytest.approx(5.0 / P.end_stop_stiffness, rel=0.02)
    assert dev.axes[1].plant.x + P.L_max == pytest.approx(-5.0 / P.end_stop_stiffness, rel=0.02)
    assert abs(dev.axes[0].plant.v) < 1e-6
    assert out.v_cmd == pytest.approx(0.45)  # saturated although x1 > L_max
    assert out.omega_cmd == pytest.approx(-1.5)


def test_encoder_quantises_to_multiples_of_the_resolution():
    rng = random.Random(1234)
    for res in (1e-6, 5e-7, 2.5e-5):
        enc = Encoder(res)
        for _ in range(500):
            x = rng.uniform(-0.06, 0.06)
            m = enc.measure(x)
            q = m / res
            assert abs(q - round(q)) < 1e-6
            assert round(q) == enc.counts(x)
            assert abs(m - x) <= 0.5 * res * (1 + 1e-9)
    with pytest.raises(ValueError):
        Encoder(0.0)


def test_device_reports_quantised_positions():
    rng = random.Random(99)
    dev = HapticDevice(P, OperatorParams(), V_max=0.45, Omega_max=1.5)
    dev.activate()
    res = P.encoder_resolution
    for _ in range(300):
        out = dev.step(1e-3, rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03))
        for x, xt in ((out.x1, dev.axes[0].plant.x), (out.x2, dev.axes[1].plant.x)):
            assert abs(x / res - round(x / res)) < 1e-6
            assert abs(x - xt) <= 0.5 * res * (1 + 1e-9)


def test_large_dt_is_substepped_and_stays_stable():
    # A stalled loop (dt = 0.1 s) must not blow up the simulated plant in an end stop.
    dev = HapticDevice(P, OperatorParams(), V_max=0.45, Omega_max=1.5)
    dev.activate()
    for _ in range(100):
        dev.step(1e-3, 0.0, 0.0, 0.2, -0.2)
    out = dev.step(0.1, 0.0, 0.0, 0.2, -0.2)
    for _ in range(100):
        out = dev.step(1e-3, 0.0, 0.0, 0.2, -0.2)
    assert math.isfinite(out.x1) and abs(out.x1) < P.L_max + 0.01
