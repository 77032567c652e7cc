"""Compiled twin of the readable device tick (numba): both axes' plant, encoder, velocity filter,
DOB, RFOB and force control in one call.

The readable path is :meth:`device_sim.device.DeviceAxis.sense` and
:meth:`~device_sim.device.DeviceAxis.control` on the component objects of
:mod:`device_sim.plant`, :mod:`device_sim.observers` and :mod:`device_sim.force_control`; their
docstrings carry the equations (eq. 9-10 and the observer/plant models).  :func:`tick` performs
the same IEEE operations in the same order on the same state, which the device keeps in its
components: :meth:`~device_sim.device.DeviceAxis.state` reads one axis's state as a row,
:meth:`~device_sim.device.DeviceAxis.load` writes it back.  tests/test_device_compiled.py checks
that the two paths agree over seeded random input sequences.  Chosen by ``[device] compiled``
(default on) when numba imports; :func:`available` tells.
"""

from __future__ import annotations

import math

import numpy as np

from robot_sim.jit import available, njit

from .force_control import saturate

__all__ = ["STATE", "PARAMS", "available", "params_row", "tick"]

#: Columns of one axis's state row (SI units): true position and velocity of the plant, the
#: velocity filter's last measured position and velocity, DOB and RFOB previous velocity and
#: estimate, the current held over the next interval, the hand force at the last state.
STATE = ("x", "v", "x_meas", "v_meas", "dob_v_prev", "dob_f_hat", "rfob_v_prev", "rfob_f_hat", "current", "f_hand")
#: The parameters :func:`tick` reads, in this order (:func:`params_row` builds the row).
PARAMS = (
    "M", "K_t", "F_c", "B", "v_eps", "L_max", "k_stop", "b_stop", "h_max", "resolution", "g_vel",
    "g_dob", "g_rfob", "M_n", "K_tn", "fc_coulomb", "fc_viscous", "fc_v_eps", "K_f", "B_v", "I_max",
)  # fmt: skip


def params_row(axis, encoder, force) -> np.ndarray:
    """The parameters of :data:`PARAMS` from the readable components (one axis; both share them).

    Parameters
    ----------
    axis : device_sim.device.DeviceAxis
        Its plant, velocity filter and observers give the plant and filter parameters.
    encoder : device_sim.plant.Encoder
        Its resolution, m.
    force : device_sim.force_control.ForceController
        Gains and the current limit.

    Returns
    -------
    numpy.ndarray, shape (len(PARAMS),)
        float64, in the order of :data:`PARAMS`.
    """
    pl, dob, rfob = axis.plant, axis.dob, axis.rfob
    return np.array(
        [
            pl.M, pl.K_t, pl.F_c, pl.B, pl.v_eps, pl.L_max, pl.k_stop, pl.b_stop, pl.h_max, encoder.resolution,
            axis.vel.g, dob.g, rfob.g, dob.M_n, dob.K_tn, rfob.F_c, rfob.B, rfob.v_eps, force.K_f, force.B_v,
            force.I_max,
        ],
        dtype=np.float64,
    )  # fmt: skip


def _axis(p, s, dt, active, f_cmd, x_des, K_h, B_h):
    """One axis: plant over dt with the held current, encoder, velocity filter, DOB, RFOB, and
    (active) force control; ``s`` is the axis's state row, updated in place."""
    M, K_t, F_c, B, v_eps, L, k, b, h_max = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8]
    res, g_vel, g_dob, g_rfob, M_n, K_tn = p[9], p[10], p[11], p[12], p[13], p[14]
    fc_c, fc_b, fc_eps, K_f, B_v, I_max = p[15], p[16], p[17], p[18], p[19], p[20]
    current = s[8]
    # plant (LinearMotorAxis.advance): semi-implicit Euler, sub-steps <= 1/rate_hz
    if dt <= h_max * 1.000001:
        n = 1
        h = dt
    else:
        n = math.ceil(dt / h_max)
        h = dt / n
    f_const = K_t * current + K_h * x_des
    x = s[0]
    v = s[1]
    for _ in range(n):
        f = f_const - K_h * x - B_h * v - F_c * math.tanh(v / v_eps) - B * v
        if x > L:
            fs = -k * (x - L) - b * v
            if fs < 0.0:
                f += fs
        elif x < -L:
            fs = -k * (x + L) - b * v
            if fs > 0.0:
                f += fs
        v += h * f / M
        x += h * v
    s[0] = x
    s[1] = v
    s[9] = K_h * (x_des - x) - B_h * v
    # encoder (Encoder.measure) and velocity filter (PseudoDerivative.update)
    xm = np.round(x / res) * res
    vm = s[3]
    vm += (1.0 - math.exp(-g_vel * dt)) * ((xm - s[2]) / dt - vm)
    s[2] = xm
    s[3] = vm
    # DOB and RFOB (_ForceObserver.update): the DOB has no friction model
    fd = s[5]
    fd += (1.0 - math.exp(-g_dob * dt)) * (K_tn * current - M_n * (vm - s[4]) / dt - fd)
    s[4] = vm
    s[5] = fd
    fric = fc_c * math.tanh(vm / fc_eps) + fc_b * vm if (fc_c != 0.0 or fc_b != 0.0) else 0.0
    fr = s[7]
    fr += (1.0 - math.exp(-g_rfob * dt)) * (K_tn * current - M_n * (vm - s[6]) / dt - fric - fr)
    s[6] = vm
    s[7] = fr
    if active:
        # force control (ForceController.acc_ref, eq. 9-10 + virtual damping) by acceleration
        # control (DisturbanceObserver.current_ref), saturated at +-I_max
        acc = K_f * (f_cmd - fr) - B_v / M_n * vm
        s[8] = _saturate((M_n * acc + fd) / K_tn, I_max)


def tick(p, state, dt, active, f_cmd_v, f_cmd_omega, x_des1, x_des2, K_h, B_h):
    """One device tick of both axes (steps 1-4 of :mod:`device_sim.device`), state in place.

    Parameters
    ----------
    p : numpy.ndarray, shape (len(PARAMS),)
        :func:`params_row`.
    state : numpy.ndarray, shape (2, len(STATE))
        Axis 1 and axis 2 state rows (:data:`STATE`), updated in place.
    dt : float
        Tick length, s (> 0).
    active : bool
        Force control running (False: the current is left as it is, zero after deactivate).
    f_cmd_v, f_cmd_omega : float
        Force commands of axis 1 and 2, N, already saturated and faded in.
    x_des1, x_des2 : float
        Where the hand wants each handle, m.
    K_h, B_h : float
        The hand's stiffness (N/m) and damping (N·s/m).
    """
    _axis(p, state[0], dt, active, f_cmd_v, x_des1, K_h, B_h)
    _axis(p, state[1], dt, active, f_cmd_omega, x_des2, K_h, B_h)


_saturate = saturate  # the readable clamp (NaN -> 0), compiled below
if available():
    _saturate = njit(saturate)
    _axis = njit(_axis)
    tick = njit(tick)
