"""LPF / pseudo-derivative discretisation, DOB disturbance rejection, RFOB force estimation."""

from __future__ import annotations

import math
import random

import pytest

from device_sim.force_control import saturate
from device_sim.observers import DisturbanceObserver, LowPass, ReactionForceObserver, lpf_alpha
from device_sim.params import DeviceParams
from device_sim.plant import Encoder, LinearMotorAxis, PseudoDerivative

P = DeviceParams()


# --- discretisation ----------------------------------------------------------------------


@pytest.mark.parametrize("dt", [1e-4, 5e-4, 1e-3, 2e-3, 1e-2])
@pytest.mark.parametrize("g", [1.0, 300.0, 600.0])
def test_lowpass_step_response_is_exact_at_samples(dt, g):
    lp = LowPass(g)
    for k in range(1, 400):
        y = lp.update(1.0, dt)
        assert y == pytest.approx(1.0 - math.exp(-g * k * dt), rel=1e-12, abs=1e-14)


def test_lowpass_exact_for_irregular_steps():
    # A held unit input is constant, so the exact update stays exact whatever the step sizes.
    rng = random.Random(7)
    g = 300.0
    lp = LowPass(g)
    t = 0.0
    for _ in range(500):
        dt = rng.uniform(2e-4, 3e-3)
        t += dt
        assert lp.update(1.0, dt) == pytest.approx(1.0 - math.exp(-g * t), rel=1e-12, abs=1e-14)


def test_lpf_alpha_formula():
    assert lpf_alpha(300.0, 1e-3) == pytest.approx(1.0 - math.exp(-0.3), rel=1e-15)
    assert 0.0 < lpf_alpha(1e6, 1.0) <= 1.0


@pytest.mark.parametrize("dt", [2e-4, 1e-3, 2e-3])
def test_pseudo_derivative_of_ramp_equals_continuous_response(dt):
    # g·s/(s+g) applied to x = V·t gives V·(1 − e^{−g·t}) in continuous time; the FOH-exact
    # discretisation reproduces it at the samples and has no steady-state bias.
    g, V = 600.0, 0.07
    pd = PseudoDerivative(g)
    pd.reset(0.0)
    for k in range(1, 300):
        v = pd.update(V * k * dt, dt)
        assert v == pytest.approx(V * (1.0 - math.exp(-g * k * dt)), rel=1e-9, abs=1e-13)
    assert v == pytest.approx(V, rel=1e-9)


# --- helpers -----------------------------------------------------------------------------


def _held_axis(T, f_dist_fn, *, use_dob=True, Kp=400.0, Kd=40.0, dt=1e-3, hand=(0.0, 0.0, 0.0), acc_loop=True):
    """One axis under DOB acceleration control with a PD position loop (or ẍ_ref = 0)."""
    plant = LinearMotorAxis(P)
    enc = Encoder(P.encoder_resolution)
    vel = PseudoDerivative(P.g_vel)
    dob = DisturbanceObserver(P.g_dob, P.M_n, P.K_tn)
    rfob = ReactionForceObserver(P.g_rfob, P.M_n, P.K_tn, P.fric_comp_coulomb, P.fric_comp_viscous, P.fric_comp_v_eps)
    x_des, K_h, B_h = hand
    current = 0.0
    log = []
    for k in range(int(round(T / dt))):
        t = k * dt
        f_d = f_dist_fn(t)
        f_h = plant.advance(dt, current, x_des, K_h, B_h, f_d)
        x = enc.measure(plant.x)
        v = vel.update(x, dt)
        f_dis = dob.update(current, v, dt)
        f_ext = rfob.update(current, v, dt)
        acc = (-Kp * x - Kd * v) if acc_loop else 0.0
        if use_dob:
            current = saturate(dob.current_ref(acc), P.I_max)
        else:
            current = saturate(P.M_n * acc / P.K_tn, P.I_max)
        log.append((t + dt, plant.x, plant.v, v, f_dis, f_ext, f_h + f_d))
    return log


# --- DOB ---------------------------------------------------------------------------------


def test_dob_rejects_step_disturbance_with_pd_loop():
    F, t0 = 2.0, 0.2
    log = _held_axis(1.5, lambda t: F if t >= t0 else 0.0)
    # Ideal DOB + PD (Kp = 400, Kd = 40 → double pole at 20 rad/s): the DOB error force is
    # F·e^{−g t} (area F/g), so x = (F/M_n)/((s+g)(s+20)²): peak ≤ F/(M_n·g)·max(t·e^{−20t})
    # = F/(M_n·g)/(20e) ≈ 0.25 mm, and x → 0.
    bound = F / (P.M_n * P.g_dob) / (20.0 * math.e)
    peak = max(abs(r[1]) for r in log)
    assert 0.2 * bound < peak < 1.5 * bound
    assert abs(log[-1][1]) < 5e-6  # decayed (a few encoder counts)
    # At rest the lumped disturbance is −F (Ohnishi sign; friction vanishes at v = 0).
    assert log[-1][4] == pytest.approx(-F, rel=0.02)


def test_without_dob_the_same_loop_has_a_static_error():
    F = 2.0
    log = _held_axis(2.0, lambda t: F, use_dob=False)
    # M·ẍ = K_t·I + F with I = M_n·(−Kp·x)/K_tn at rest: x = F/(M_n·Kp) (K_t = K_tn) = 10 mm.
    assert log[-1][1] == pytest.approx(F / (P.M_n * 400.0), rel=0.03)


def test_dob_alone_turns_the_axis_into_a_damper():
    # ẍ_ref = 0 ⇒ K_tn·I_k = f̂_k.  The DOB update f̂_k = f̂_{k−1} + a·(K_tn·I_{k−1} − M_n·Δv/dt
    # − f̂_{k−1}) then reduces to f̂_k = f̂_{k−1} − a·M_n·Δv/dt, i.e. K_tn·I = −c·v with
    # c = M_n·(1 − e^{−g·dt})/dt (→ g·M_n for dt → 0): the axis behaves as a damper, and a
    # constant push F gives the terminal velocity of F = c·v + F_c·tanh(v/ε) + B·v.
    F, dt = 2.0, 1e-3
    log = _held_axis(0.5, lambda t: F, acc_loop=False, dt=dt)
    v_true = sum(r[2] for r in log[-100:]) / 100
    c = P.M_n * (1.0 - math.exp(-P.g_dob * dt)) / dt
    lo, hi = 0.0, F / c
    for _ in range(60):  # bisection of the terminal-velocity equation
        mid = 0.5 * (lo + hi)
        r = c * mid + P.coulomb_friction * math.tanh(mid / P.friction_v_eps) + P.viscous_friction * mid - F
        lo, hi = (mid, hi) if r < 0 else (lo, mid)
    assert v_true == pytest.approx(lo, rel=0.01)
    # f̂_dis equals the true lumped disturbance (friction − push) at that speed.
    f_dis_avg = sum(r[4] for r in log[-100:]) / 100
    true = P.coulomb_friction * math.tanh(lo / P.friction_v_eps) + P.viscous_friction * lo - F
    assert f_dis_avg == pytest.approx(true, rel=0.02)


def test_dob_estimates_inertial_force_without_bias():
    # Constant current on a frictionless plant with M = M_n: constant acceleration A = K_t·I/M,
    # so f_dis = K_tn·I − M_n·A = 0 exactly; the estimate must not keep an inertial bias.
    from dataclasses import replace

    p = replace(P, M=0.5, coulomb_friction=0.0, viscous_friction=0.0)
    plant = LinearMotorAxis(p)
    vel = PseudoDerivative(p.g_vel)
    dob = DisturbanceObserver(p.g_dob, p.M_n, p.K_tn)
    I, dt = 0.05, 1e-3
    for _ in range(100):
        plant.advance(dt, I)
        dob.update(I, vel.update(plant.x, dt), dt)
    assert abs(dob.f_hat) < 1e-6 * p.K_tn * I
    assert plant.v == pytest.approx(p.K_t * I / p.M * 0.1, rel=1e-9)


# --- RFOB --------------------------------------------------------------------------------


def test_rfob_estimates_constant_hand_force():
    # The axis is held at 0 by the DOB position loop; a stiff hand (3000 N/m) anchored at
    # 0.5 mm pushes 1.5 N.  The estimate −f̂_ext must match the true hand force.
    log = _held_axis(1.0, lambda t: 0.0, hand=(0.0005, 3000.0, 5.0))
    f_true = log[-1][6]
    assert f_true == pytest.approx(1.5, rel=0.01)  # handle held near 0
    assert -log[-1][5] == pytest.approx(f_true, rel=0.01)


def test_rfob_estimates_constant_push_with_mass_error():
    log = _held_axis(1.0, lambda t: -1.5 if t > 0.1 else 0.0)
    assert -log[-1][5] == pytest.approx(-1.5, rel=0.01)


def _fit_sinusoid(ts, ys, w):
    """Least-squares ``y ≈ a·sin(wt) + b·cos(wt) + c``; returns (amplitude, phase, residual rms)."""
    n = len(ts)
    S = [math.sin(w * t) for t in ts]
    C = [math.cos(w * t) for t in ts]
    # normal equations of a 3-parameter linear fit, solved by Cramer's rule
    m = [[sum(a * b for a, b in zip(u, v)) for v in (S, C, [1.0] * n)] for u in (S, C, [1.0] * n)]
    r = [sum(a * y for a, y in zip(u, ys)) for u in (S, C, [1.0] * n)]

    def det(q):
        return (
            q[0][0] * (q[1][1] * q[2][2] - q[1][2] * q[2][1])
            - q[0][1] * (q[1][0] * q[2][2] - q[1][2] * q[2][0])
            + q[0][2] * (q[1][0] * q[2][1] - q[1][1] * q[2][0])
        )

    d = det(m)
    coef = []
    for j in range(3):
        q = [row[:] for row in m]
        for i in range(3):
            q[i][j] = r[i]
        coef.append(det(q) / d)
    a, b, c = coef
    res = [y - (a * sn + b * cs + c) for y, sn, cs in zip(ys, S, C)]
    return math.hypot(a, b), math.atan2(b, a), math.sqrt(sum(e * e for e in res) / n)


def test_rfob_tracks_slow_sinusoid_with_small_lag():
    # A 1 Hz, 1.5 N push on the position-held axis.  The RFOB is a first-order lag: amplitude
    # ratio g/√(ω²+g²) ≈ 0.9998 and phase lag atan(ω/g) ≈ 0.021 rad (3.3 ms), plus about one
    # sample of delay from the held current (ω·dt ≈ 0.006 rad).  The 1 µm encoder adds
    # broadband noise; the fit separates it from the lag.
    A, w = 1.5, 2 * math.pi * 1.0
    log = _held_axis(3.0, lambda t: A * math.sin(w * t))
    tail = [r for r in log if r[0] > 1.0]
    ts = [r[0] for r in tail]
    amp_t, ph_t, _ = _fit_sinusoid(ts, [r[6] for r in tail], w)
    amp_e, ph_e, rms = _fit_sinusoid(ts, [-r[5] for r in tail], w)
    assert amp_t == pytest.approx(A, rel=1e-3)
    assert amp_e == pytest.approx(amp_t, rel=0.02)
    lag = ph_t - ph_e
    expected_lag = math.atan(w / P.g_rfob) + w * 1e-3
    assert 0.0 < lag < 1.5 * expected_lag
    assert rms < 0.05 * A  # quantisation noise stays small
