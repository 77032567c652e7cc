"""The compiled device tick (device_sim/device_numba.py) against the readable components.

Tolerance: none.  The kernel performs the same IEEE operations in the same order as the
readable plant, encoder, filter, observers and force controller (no fast-math), so every output
and every state variable must be bit-identical over a seeded random input sequence that also
runs the lifecycle (configure, activate with and without first readings, deactivate, a new
grip) and tick lengths above the plant's sub-step.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from device_sim import DeviceParams, HapticDevice, OperatorParams

import numba  # noqa: E402, F401  (a test dependency: without it this module errors, it does not skip)


def _device(compiled: bool, **kw) -> HapticDevice:
    return HapticDevice(
        dataclasses.replace(DeviceParams(), compiled=compiled), OperatorParams(**kw), V_max=0.45, Omega_max=1.5
    )


def _script(seed: int, ticks: int):
    """Seeded ticks (dt, f_v, f_omega, x_des1, x_des2) with lifecycle events between them."""
    rng = np.random.default_rng(seed)
    events = {
        int(k): str(e)
        for k, e in zip(rng.integers(1, ticks, 12), rng.choice(["act", "act_at", "deact", "conf", "grip"], 12))
    }
    for k in range(ticks):
        dt = float(rng.choice([1e-3, 1e-3, 1e-3, rng.uniform(2e-4, 1e-3), rng.uniform(1e-3, 4.5e-3)]))
        f = rng.normal(0.0, 3.0, 2) if rng.uniform() < 0.97 else np.array([np.nan, 40.0])  # NaN and over f_max too
        x_des = 0.03 * np.sin(0.002 * k + np.array([0.0, 1.3])) + rng.normal(0.0, 0.004, 2)
        yield events.get(k), (dt, float(f[0]), float(f[1]), float(x_des[0]), float(x_des[1])), rng


def _state(dev: HapticDevice) -> list[tuple]:
    return [axis.state() for axis in dev.axes]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_tick_is_bit_identical_to_the_readable_one_through_the_lifecycle(seed):
    readable, compiled = _device(False), _device(True)
    assert compiled.compiled and not readable.compiled
    for dev in (readable, compiled):
        dev.activate()
    ticks = 6000
    for event, u, rng in _script(seed, ticks):
        if event == "act":
            readable.activate(), compiled.activate()
        elif event == "act_at":
            x1, x2 = (float(v) for v in rng.normal(0.0, 0.01, 2))
            readable.activate(x1, x2), compiled.activate(x1, x2)
        elif event == "deact":
            readable.deactivate(), compiled.deactivate()
        elif event == "conf":
            readable.configure(0.01, -0.02), compiled.configure(0.01, -0.02)
        elif event == "grip":
            grip = OperatorParams(M_h=float(rng.uniform(0.0, 0.6)), K_h=float(rng.uniform(80, 400)))
            readable.set_operator(grip), compiled.set_operator(grip)
        a, b = readable.step(*u), compiled.step(*u)
        assert a == b or np.array_equal(np.array(a, float), np.array(b, float), equal_nan=True), (event, u, a, b)
    assert _state(readable) == _state(compiled)
    assert readable.true_positions == compiled.true_positions


def test_axes_read_after_compiled_steps_are_current_and_writes_reach_the_next_tick():
    dev = _device(True)
    dev.activate()
    for _ in range(300):
        out = dev.step(1e-3, 2.0, -1.0, 0.02, -0.01)
    assert dev.axes[0].vel.x_prev == out.x1 and dev.axes[1].vel.v == out.dx2  # the axes see the kernel's state
    assert -dev.axes[0].rfob.f_hat == out.f_op_hat1
    ref = _device(False)
    ref.activate()
    for _ in range(300):
        ref.step(1e-3, 2.0, -1.0, 0.02, -0.01)
    for d in (dev, ref):
        d.axes[0].plant.x = 0.04  # a test pushes the handle: the next compiled tick starts there
    assert dev.step(1e-3, 2.0, -1.0, 0.02, -0.01) == ref.step(1e-3, 2.0, -1.0, 0.02, -0.01)


@pytest.mark.parametrize("compiled", [False, True])
@pytest.mark.parametrize("dt", [0.0, -1e-3, float("nan"), float("inf")])
def test_a_tick_length_that_is_not_finite_and_positive_is_refused_by_both_paths(compiled, dt):
    dev = _device(compiled)
    dev.activate()
    before = [axis.state() for axis in dev.axes]
    with pytest.raises(ValueError, match="dt must be finite and > 0"):
        dev.step(dt, 1.0, 1.0, 0.01, 0.01)
    assert [axis.state() for axis in dev.axes] == before  # nothing reached the plant


def test_the_kernel_is_ready_after_construction_and_int_inputs_compile_nothing_new():
    """The 1 kHz loop never waits for numba: the device compiles (or loads) its kernel when it is
    built, and ticks with int arguments run the same float version."""
    from device_sim import device_numba

    dev = _device(True)
    built = list(device_numba.tick.signatures)
    assert built  # compiled (or loaded from the cache) by the constructor
    dev.activate()
    for _ in range(3):
        dev.step(1e-3, 1, -1, 0, 0)  # ints where floats are expected
    dev.set_operator(OperatorParams(K_h=200.0, B_h=10.0))
    dev.step(1e-3, 0.5, 0.5, 0.01, 0.01)
    assert list(device_numba.tick.signatures) == built
