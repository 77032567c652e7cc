"""Unicycle kinematics (eq. 1-6) with the Table 1 limits."""

import math

import numpy as np
import pytest

from robot_sim.kinematics import RobotState, integrate_arc, step, stop_step, wrap_angle
from robot_sim.params import RobotParams

P = RobotParams()  # V 0..0.45 m/s, Omega -1.5..1.5 rad/s, dV 1.0 m/s^2, dOmega 2.0 rad/s^2


# (v0, w0, v_cmd, w_cmd, dt, expected v, expected omega, what)
LIMITS = [
    (0.45, 0.0, 1.00, 0.0, 0.01, 0.45, 0.0, "v saturates at V_max"),
    (0.40, 0.0, 9.00, 0.0, 0.10, 0.45, 0.0, "v: saturation before the rate limit"),
    (0.00, 0.0, -0.30, 0.0, 0.10, 0.00, 0.0, "v saturates at V_min = 0 (no reversing)"),
    (0.10, 0.0, -0.30, 0.0, 0.01, 0.09, 0.0, "v decelerates toward V_min"),
    (0.00, 1.5, 0.0, 3.0, 0.01, 0.0, 1.5, "omega saturates at Omega_max"),
    (0.00, -1.5, 0.0, -3.0, 0.01, 0.0, -1.5, "omega saturates at Omega_min"),
    (0.00, 1.4, 0.0, 9.0, 0.10, 0.0, 1.5, "omega: saturation before the rate limit"),
    (0.00, 0.0, 0.45, 0.0, 0.10, 0.10, 0.0, "acceleration limit dV_max*dt"),
    (0.45, 0.0, 0.00, 0.0, 0.10, 0.35, 0.0, "deceleration limit dV_max*dt"),
    (0.20, 0.0, 0.25, 0.0, 0.10, 0.25, 0.0, "small change passes through"),
    (0.00, 0.0, 0.0, 1.5, 0.10, 0.0, 0.20, "angular acceleration limit, CCW"),
    (0.00, 0.0, 0.0, -1.5, 0.10, 0.0, -0.20, "angular acceleration limit, CW"),
    (0.00, 1.5, 0.0, 0.0, 0.10, 0.0, 1.30, "angular deceleration from CCW"),
    (0.00, -1.5, 0.0, 0.0, 0.10, 0.0, -1.30, "angular deceleration from CW"),
    (0.00, -1.0, 0.0, 1.5, 0.10, 0.0, -0.80, "angular reversal is rate limited"),
    (0.30, 0.5, 0.0, 0.0, 0.01, 0.29, 0.48, "both axes decelerate at once"),
]


@pytest.mark.parametrize("v0, w0, vc, wc, dt, v_exp, w_exp, what", LIMITS, ids=[row[-1] for row in LIMITS])
def test_table1_limits(v0, w0, vc, wc, dt, v_exp, w_exp, what):
    s = step(RobotState(0.0, 0.0, 0.0, v0, w0), vc, wc, dt, P)
    assert s.v == pytest.approx(v_exp, abs=1e-12)
    assert s.omega == pytest.approx(w_exp, abs=1e-12)


def test_negative_v_min_allows_reversing():
    p = RobotParams(V_min=-0.2)
    s = step(RobotState(), -1.0, 0.0, 1.0, p)
    assert s.v == pytest.approx(-0.2)
    assert s.x == pytest.approx(-0.2)


def test_ramp_from_rest_follows_max_acceleration():
    s, dt = RobotState(), 0.01
    for k in range(1, 80):
        s = step(s, 5.0, 5.0, dt, P)
        assert s.v == pytest.approx(min(1.0 * k * dt, 0.45), abs=1e-12)
        assert s.omega == pytest.approx(min(2.0 * k * dt, 1.5), abs=1e-12)


def test_random_commands_never_exceed_limits():
    rng = np.random.default_rng(7)
    s, dt = RobotState(), 0.01
    for _ in range(2000):
        n = step(s, rng.uniform(-2, 2), rng.uniform(-5, 5), dt, P)
        assert P.V_min - 1e-12 <= n.v <= P.V_max + 1e-12
        assert P.Omega_min - 1e-12 <= n.omega <= P.Omega_max + 1e-12
        assert abs(n.v - s.v) <= P.dV_max * dt + 1e-12
        assert abs(n.omega - s.omega) <= P.dOmega_max * dt + 1e-12
        s = n


def test_stop_decelerates_at_max_and_hand_computed_distance():
    # from 0.45 m/s: after step k, v = 0.45 - 0.01 k; distance = 0.01 * sum_{k=1..45} v_k = 0.099 m
    s, dt = RobotState(0.0, 0.0, 0.0, 0.45, 0.0), 0.01
    for k in range(1, 46):
        s = stop_step(s, dt, P)
        assert s.v == pytest.approx(0.45 - 0.01 * k, abs=1e-12)
    assert s.v == pytest.approx(0.0, abs=1e-12)
    assert s.x == pytest.approx(0.099, abs=1e-12)
    s2 = stop_step(s, dt, P)
    assert s2.v == 0.0 and s2.x == s.x


def test_stop_spin_takes_omega_max_over_domega_max():
    s = RobotState(0.0, 0.0, 0.0, 0.0, 1.5)
    for k in range(75):  # 1.5 rad/s / 2.0 rad/s^2 = 0.75 s
        s = stop_step(s, 0.01, P)
    assert s.omega == pytest.approx(0.0, abs=1e-12)
    assert math.hypot(s.x, s.y) == 0.0  # spinning in place never translates


@pytest.mark.parametrize(
    "v, w, theta0",
    [
        (0.3, 0.5, 0.0),
        (0.45, -1.5, 1.0),
        (0.2, 1.5, -2.5),
        (0.1, 0.05, 3.0),
        (0.45, -0.01, 0.7),
    ],
)
def test_exact_arc(v, w, theta0):
    x0, y0, T, n = 1.0, -2.0, 10.0, 1000
    s = RobotState(x0, y0, theta0, v, w)
    for _ in range(n):
        s = step(s, v, w, T / n, P)
    r = v / w
    cx, cy = x0 - r * math.sin(theta0), y0 + r * math.cos(theta0)  # centre of the circle
    assert math.hypot(s.x - cx, s.y - cy) == pytest.approx(abs(r), abs=1e-9)
    assert s.x == pytest.approx(x0 + r * (math.sin(theta0 + w * T) - math.sin(theta0)), abs=1e-9)
    assert s.y == pytest.approx(y0 - r * (math.cos(theta0 + w * T) - math.cos(theta0)), abs=1e-9)
    assert s.theta == pytest.approx(wrap_angle(theta0 + w * T), abs=1e-9)
    # one big step lands on the same pose (the integration is exact, not just convergent)
    big = step(RobotState(x0, y0, theta0, v, w), v, w, T, P)
    assert (big.x, big.y) == pytest.approx((s.x, s.y), abs=1e-9)


@pytest.mark.parametrize("v, theta", [(0.4, 0.0), (0.45, 0.3), (0.25, -2.0)])
def test_straight_motion(v, theta):
    s, dt = RobotState(0.5, 0.5, theta, v, 0.0), 0.01
    for k in range(1, 301):
        s = step(s, v, 0.0, dt, P)
    t = 3.0
    assert s.x == pytest.approx(0.5 + v * t * math.cos(theta), abs=1e-12)
    assert s.y == pytest.approx(0.5 + v * t * math.sin(theta), abs=1e-12)
    assert s.theta == pytest.approx(theta, abs=1e-15)


@pytest.mark.parametrize("w", [0.0, 1e-12, 1e-7, -0.0199, 0.0199, 0.0201, 0.3, -1.5])
def test_arc_formula_matches_quadrature_across_the_straight_limit(w):
    # the series switch is at |w dt / 2| = 1e-4 (w = 0.02 rad/s for dt = 0.01 s); reference:
    # x = v * integral_0^dt cos(th + w s) ds by composite Simpson (no cancellation at small w)
    v, dt, th = 0.4, 0.01, 0.8
    x, y, theta = integrate_arc(0.0, 0.0, th, v, w, dt)
    s = np.linspace(0.0, dt, 2001)
    wts = np.ones(2001)
    wts[1:-1:2], wts[2:-1:2] = 4.0, 2.0
    h = dt / 2000 / 3.0
    assert x == pytest.approx(v * h * np.sum(wts * np.cos(th + w * s)), abs=1e-15)
    assert y == pytest.approx(v * h * np.sum(wts * np.sin(th + w * s)), abs=1e-15)
    assert theta == pytest.approx(th + w * dt, abs=1e-15)


def test_theta_wraps():
    s = step(RobotState(0, 0, 3.0, 0.0, 1.5), 0.0, 1.5, 1.0, P)
    assert s.theta == pytest.approx(4.5 - 2 * math.pi)
    assert -math.pi <= s.theta < math.pi


def test_zero_dt_and_bad_inputs():
    s = RobotState(1.0, 2.0, 0.5, 0.3, 0.2)
    assert step(s, 0.45, 1.5, 0.0, P) == s
    with pytest.raises(ValueError):
        step(s, 0.1, 0.0, -0.01, P)
    with pytest.raises(ValueError):
        step(s, float("nan"), 0.0, 0.01, P)
    with pytest.raises(ValueError):
        step(s, 0.1, float("inf"), 0.01, P)
