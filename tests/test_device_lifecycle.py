"""HapticDevice lifecycle: configure() resets, activate() is bumpless, deactivate() zeroes."""

from __future__ import annotations

import pytest

from device_sim import DeviceOutput, DeviceParams, HapticDevice, OperatorParams

P = DeviceParams()


def _device(**kw):
    return HapticDevice(P, OperatorParams(**kw), V_max=0.45, Omega_max=1.5)


def test_output_fields():
    out = _device().step(1e-3, 0.0, 0.0, 0.0, 0.0)
    assert isinstance(out, DeviceOutput)
    for name in (
        "x1",
        "x2",
        "dx1",
        "dx2",
        "f_hand1",
        "f_hand2",
        "f_op_hat1",
        "f_op_hat2",
        "f_cmd1",
        "f_cmd2",
        "v_cmd",
        "omega_cmd",
        "active",
    ):
        assert hasattr(out, name)


def test_inactive_device_applies_no_current_and_no_force_command():
    dev = _device()
    for _ in range(200):
        out = dev.step(1e-3, 3.0, -3.0, 0.01, 0.0)
    assert not out.active
    assert out.f_cmd1 == 0.0 and out.f_cmd2 == 0.0
    assert dev.axes[0].current == 0.0 and dev.axes[1].current == 0.0
    assert out.v_cmd > 0.0  # the operator still moves the handle; publishing is gated on active


def test_configure_resets_plant_and_estimators():
    dev = _device()
    dev.activate()
    for _ in range(500):
        dev.step(1e-3, 4.0, -4.0, 0.03, -0.03)
    assert dev.axes[0].plant.x != 0.0 and dev.axes[0].rfob.f_hat != 0.0
    dev.configure()
    assert not dev.active
    assert dev.true_positions == (0.0, 0.0)
    assert dev.axes[0].plant.v == 0.0 and dev.axes[1].plant.v == 0.0
    assert dev.axes[0].current == dev.axes[1].current == 0.0
    for obs in [o for a in dev.axes for o in (a.dob, a.rfob)]:
        assert obs.f_hat == 0.0
    assert dev.axes[0].vel.v == 0.0 and dev.axes[0].vel.x_prev == 0.0
    out = dev.step(1e-3, 0.0, 0.0, 0.0, 0.0)
    assert out.x1 == 0.0 and out.dx1 == 0.0 and out.f_op_hat1 == 0.0
    # configure() at a position seeds the velocity filter with its measurement (no kick)
    dev.configure(0.02, -0.01)
    out = dev.step(1e-3, 0.0, 0.0, 0.02, -0.01)
    assert out.x1 == pytest.approx(0.02, abs=1e-6) and abs(out.dx1) < 1e-9


@pytest.mark.parametrize("explicit", [False, True])
def test_activate_is_bumpless(explicit):
    dev = _device()
    dev.configure(0.01, -0.005)
    xd1, xd2 = 0.01, -0.005  # the hand holds the handle where it is
    prev = None
    for _ in range(100):
        prev = dev.step(1e-3, 0.0, 0.0, xd1, xd2)
    if explicit:
        dev.activate(*dev.measure())
    else:
        dev.activate()
    out = dev.step(1e-3, 3.0, -3.0, xd1, xd2)
    assert out.active
    assert out.f_cmd1 == 0.0 and out.f_cmd2 == 0.0  # first active tick: faded in from 0
    assert abs(out.x1 - prev.x1) <= 2 * P.encoder_resolution
    assert abs(out.x2 - prev.x2) <= 2 * P.encoder_resolution
    assert abs(out.dx1) < 1e-3
    # the command ramps linearly over ramp_s, then is the full value
    n_ramp = round(P.ramp_s / 1e-3)
    f_seen = [out.f_cmd1]
    vs = [dev.axes[0].plant.v]
    for _ in range(n_ramp + 10):
        o = dev.step(1e-3, 3.0, -3.0, xd1, xd2)
        f_seen.append(o.f_cmd1)
        vs.append(dev.axes[0].plant.v)
    assert f_seen[1] == pytest.approx(3.0 / n_ramp, rel=1e-6)
    assert f_seen[n_ramp // 2] == pytest.approx(1.5, rel=1e-6)
    assert f_seen[-1] == 3.0
    assert all(b >= a for a, b in zip(f_seen, f_seen[1:]))
    # no jolt: an unfaded 3 N step would accelerate the handle at K_f·3 N ≈ 6 m/s² at once
    # (M_n-scaled); the fade keeps the peak at about half and starts from zero
    acc = [abs(b - a) / 1e-3 for a, b in zip(vs, vs[1:])]
    assert acc[0] < 0.1 * P.K_f * 3.0
    assert max(acc) < 0.6 * P.K_f * 3.0


def test_deactivate_zeroes_force_at_once():
    dev = _device(K_h=3000.0)
    dev.activate()
    for _ in range(1000):
        out = dev.step(1e-3, 4.0, -4.0, 0.0, 0.0)
    assert -out.f_hand1 == pytest.approx(4.0, rel=0.02)
    dev.deactivate()
    assert dev.axes[0].current == 0.0 and dev.axes[1].current == 0.0
    out = dev.step(1e-3, 4.0, -4.0, 0.0, 0.0)
    assert not out.active and out.f_cmd1 == 0.0 and out.f_cmd2 == 0.0
    for _ in range(1000):
        out = dev.step(1e-3, 4.0, -4.0, 0.0, 0.0)
    assert abs(out.f_hand1) < 0.35  # only the hand and friction remain (≤ F_c)
    assert dev.axes[0].current == 0.0
    # re-activation works again and starts from zero force
    dev.activate()
    assert dev.step(1e-3, 4.0, -4.0, 0.0, 0.0).f_cmd1 == 0.0


def test_step_rejects_nonpositive_dt():
    dev = _device()
    for dt in (0.0, -1e-3, float("nan")):
        with pytest.raises(ValueError):
            dev.step(dt, 0.0, 0.0, 0.0, 0.0)
