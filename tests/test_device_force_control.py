"""Force controller eq. 9-10 on the full device: force tracking, transparency, saturation."""

from __future__ import annotations

import math
import random

import pytest

from device_sim import DeviceParams, ForceController, HapticDevice, OperatorParams, saturate

P = DeviceParams()


def _device(K_h=300.0, B_h=5.0, params=P):
    dev = HapticDevice(params, OperatorParams(K_h=K_h, B_h=B_h), V_max=0.45, Omega_max=1.5)
    dev.activate()
    return dev


def _run(dev, T, f1, f2, xd1=0.0, xd2=0.0, dt=1e-3):
    outs = []
    for k in range(int(round(T / dt))):
        t = k * dt
        outs.append(
            dev.step(
                dt,
                f1(t) if callable(f1) else f1,
                f2(t) if callable(f2) else f2,
                xd1(t) if callable(xd1) else xd1,
                xd2(t) if callable(xd2) else xd2,
            )
        )
    return outs


def test_acc_ref_formula():
    fc = ForceController(P)
    # ẍ_ref = K_f·(f_cmd − f̂_ext) − B_v·ẋ/M_n
    assert fc.acc_ref(2.0, -0.5, 0.1) == pytest.approx(P.K_f * 2.5 - P.B_v * 0.1 / P.M_n)
    assert fc.limit_force(9.0) == P.f_max
    assert fc.limit_force(-9.0) == -P.f_max
    assert fc.limit_force(1.25) == 1.25
    assert fc.saturate_current(-100.0) == -P.I_max


def test_saturate_fails_safe_on_nan():
    assert saturate(float("nan"), 5.0) == 0.0
    assert saturate(float("inf"), 5.0) == 5.0
    assert saturate(float("-inf"), 5.0) == -5.0


@pytest.mark.parametrize("K_h", [300.0, 5000.0, 1.0e5])
@pytest.mark.parametrize("f_cmd", [2.0, -2.0, 4.5, -4.5])
def test_force_on_hand_converges_to_command(K_h, f_cmd):
    # Steady state of eq. 9-10: ẍ_ref = 0 ⇒ f̂_ext = f_cmd, and f̂_ext = −f_h ⇒ the device
    # pushes the hand with −f_h = f_cmd.  Axis 2 gets the opposite command.
    dev = _device(K_h=K_h)
    outs = _run(dev, 2.0, f_cmd, -f_cmd)
    last = outs[-1]
    assert -last.f_hand1 == pytest.approx(f_cmd, rel=0.02)
    assert -last.f_hand2 == pytest.approx(-f_cmd, rel=0.02)
    assert last.f_op_hat1 == pytest.approx(last.f_hand1, rel=0.02)  # RFOB agrees with truth
    assert last.f_cmd1 == f_cmd and last.f_cmd2 == -f_cmd
    # the handle gives way by f/K_h: positive command → positive displacement
    assert dev.axes[0].plant.x == pytest.approx(f_cmd / K_h, rel=0.03)


def test_force_command_is_saturated_at_f_max_and_current_at_i_max():
    dev = _device(K_h=3000.0)
    for k in range(1500):
        out = dev.step(1e-3, 50.0, -50.0, 0.2 * math.sin(20 * k * 1e-3), 0.0)
        assert abs(dev.axes[0].current) <= P.I_max and abs(dev.axes[1].current) <= P.I_max
    assert out.f_cmd1 == P.f_max and out.f_cmd2 == -P.f_max
    out = dev.step(1e-3, float("nan"), 0.0, 0.0, 0.0)
    assert out.f_cmd1 == 0.0


def test_transparent_when_assist_is_off():
    # f_cmd = 0: the operator steps x_des to 20 mm and the handle follows to it.
    dev = _device()
    outs = _run(dev, 1.5, 0.0, 0.0, 0.02, -0.02)
    assert dev.axes[0].plant.x == pytest.approx(0.02, abs=1e-4)  # 0.1 mm ↔ 0.03 N of hand force
    assert dev.axes[1].plant.x == pytest.approx(-0.02, abs=1e-4)
    assert abs(outs[-1].f_hand1) < 0.03
    assert outs[-1].v_cmd == pytest.approx(0.45 * 0.02 / P.L_max, rel=0.01)


def test_slow_motion_with_assist_off_needs_only_the_virtual_damping_force():
    # x_des = A·sin(ωt); the handle follows with a hand force ≈ apparent mass·ẍ + damping·ẋ:
    # |f_h| ≲ (1/K_f)·A·ω² + B_v/(K_f·M_n)·A·ω (friction is compensated by the RFOB model).
    A, w = 0.03, 2 * math.pi * 0.5
    dev = _device()
    outs = _run(dev, 4.0, 0.0, 0.0, lambda t: A * math.sin(w * t), 0.0)
    bound = (A * w * w) / P.K_f + P.B_v / (P.K_f * P.M_n) * A * w
    f_max_seen = max(abs(o.f_hand1) for o in outs[1000:])
    assert f_max_seen < 1.3 * bound
    # the passive device (motor off) needs the full friction instead
    passive = HapticDevice(P, OperatorParams(), V_max=0.45, Omega_max=1.5)
    p_outs = _run(passive, 4.0, 0.0, 0.0, lambda t: A * math.sin(w * t), 0.0)
    assert max(abs(o.f_hand1) for o in p_outs[1000:]) > P.coulomb_friction


def test_random_commands_stay_bounded():
    rng = random.Random(42)
    dev = _device(K_h=1000.0)
    f1 = f2 = 0.0
    for k in range(3000):
        if k % 100 == 0:
            f1, f2 = rng.uniform(-6, 6), rng.uniform(-6, 6)
        out = dev.step(1e-3, f1, f2, rng.gauss(0.0, 0.002), rng.gauss(0.0, 0.002))
        assert abs(out.x1) < P.L_max + 0.005 and abs(out.x2) < P.L_max + 0.005
        assert abs(out.f_cmd1) <= P.f_max and abs(out.f_cmd2) <= P.f_max


def test_default_gain_is_stable_where_mass_reduction_is_not():
    # Documents the K_f choice: K_f = 1/M_n holds a 1e4 N/m grip still; K_f = 2/M_n
    # (apparent mass halved) oscillates with growing amplitude against the same grip.
    from dataclasses import replace

    def spread(params):
        dev = _device(K_h=1.0e4, params=params)
        tail = _run(dev, 2.0, 5.0, -5.0)[-300:]
        return max(o.f_hand1 for o in tail) - min(o.f_hand1 for o in tail)

    assert spread(P) < 1e-3
    assert spread(replace(P, K_f=4.0)) > 10.0
