"""One simulated axis of the linear-motor control device, its encoder and velocity filter.

Plant (the simulated truth, paper section II-D "each linear motor")::

    M·ẍ = K_t·I + f_h + f_dist − f_fric(ẋ) + f_stop(x, ẋ)
    f_fric(ẋ) = F_c·tanh(ẋ/v_eps) + B·ẋ           Coulomb smoothed near 0, plus viscous

* ``I`` is the current reference; the current amplifier is taken as ideal (its loop is orders
  of magnitude faster than 1 kHz), so the commanded current flows.
* End stops at ±L_max are a stiff, damped, push-only spring (rubber pads):
  ``f_stop = −k·(x ∓ L_max) − b·ẋ`` while penetrating, clipped so the pad never pulls.
  The handle can therefore overshoot L_max by a small penetration (≈ force/k).
* Integration: semi-implicit (symplectic) Euler, ``v += h·a; x += h·v``, with sub-steps
  ``h ≤ 1/rate_hz``; the current is held over the step (zero-order hold, like a real DAC).

Measurement: the encoder quantises the position to a multiple of its resolution; the velocity
is the pseudo-derivative ``g·s/(s+g)`` of the measured position.
"""

from __future__ import annotations

import math

from .params import DeviceParams

__all__ = ["LinearMotorAxis", "Encoder", "PseudoDerivative", "plant_friction"]

_tanh = math.tanh
_exp = math.exp
_ceil = math.ceil


def plant_friction(v: float, coulomb: float, viscous: float, v_eps: float) -> float:
    """Friction force opposing motion: ``F_c·tanh(v/v_eps) + B·v`` (runs in the 1 kHz path).

    Parameters
    ----------
    v : float
        Velocity, m/s.
    coulomb : float
        Coulomb friction F_c, N.
    viscous : float
        Viscous friction B, N·s/m.
    v_eps : float
        Velocity scale of the smoothed Coulomb term, m/s.

    Returns
    -------
    float
        Friction force, N.
    """
    return coulomb * _tanh(v / v_eps) + viscous * v


class LinearMotorAxis:
    """One axis of the device: mass on a linear guide with end stops, driven by current.

    State ``x`` (m) and ``v`` (m/s) are the true values; ``f_hand`` is the hand force at the
    end of the last :meth:`advance`.

    Parameters
    ----------
    params : DeviceParams
        Mass, motor constant, friction, stroke and end stops of the axis.
    """

    __slots__ = ("M", "K_t", "F_c", "B", "v_eps", "L_max", "k_stop", "b_stop", "h_max", "x", "v", "f_hand")

    def __init__(self, params: DeviceParams):
        self.M = params.M
        self.K_t = params.K_t
        self.F_c = params.coulomb_friction
        self.B = params.viscous_friction
        self.v_eps = params.friction_v_eps
        self.L_max = params.L_max
        self.k_stop = params.end_stop_stiffness
        self.b_stop = params.end_stop_damping
        self.h_max = 1.0 / params.rate_hz
        self.reset()

    def reset(self, x: float = 0.0, v: float = 0.0) -> None:
        """Put the handle at ``x`` moving at ``v``.

        Parameters
        ----------
        x : float, optional
            Position, m.
        v : float, optional
            Velocity, m/s.
        """
        self.x = float(x)
        self.v = float(v)
        self.f_hand = 0.0

    def advance(
        self, dt: float, current: float, x_des: float = 0.0, K_h: float = 0.0, B_h: float = 0.0, f_dist: float = 0.0
    ) -> float:
        """Integrate the axis over ``dt`` seconds; return the hand force at the new state.

        Runs in the 1 kHz path.  ``current`` (A) is held over the step; the operator's hand is
        the spring-damper ``K_h·(x_des − x) − B_h·ẋ`` (same law as :func:`device_sim.hand.hand_force`),
        re-evaluated at every sub-step; ``f_dist`` (N) is an extra constant external force
        (tests).  Sub-steps are no longer than ``1/rate_hz``.

        Parameters
        ----------
        dt : float
            Step, s.
        current : float
            Motor current held over the step, A.
        x_des : float, optional
            Where the hand wants the handle, m.
        K_h : float, optional
            Hand stiffness, N/m.
        B_h : float, optional
            Hand damping, N·s/m.
        f_dist : float, optional
            Extra constant external force, N.

        Returns
        -------
        float
            Hand force at the new state, N.
        """
        h_max = self.h_max
        if dt <= h_max * 1.000001:
            n = 1
            h = dt
        else:
            n = _ceil(dt / h_max)
            h = dt / n
        M = self.M
        L = self.L_max
        k = self.k_stop
        b = self.b_stop
        F_c = self.F_c
        B = self.B
        v_eps = self.v_eps
        # Forces that do not depend on the state within the step.
        f_const = self.K_t * current + K_h * x_des + f_dist
        x = self.x
        v = self.v
        for _ in range(n):
            # M·ẍ = K_t·I + f_h + f_dist − f_fric
            f = f_const - K_h * x - B_h * v - F_c * _tanh(v / v_eps) - B * v
            if x > L:
                fs = -k * (x - L) - b * v
                if fs < 0.0:  # push-only pad
                    f += fs
            elif x < -L:
                fs = -k * (x + L) - b * v
                if fs > 0.0:
                    f += fs
            v += h * f / M  # semi-implicit Euler: velocity first ...
            x += h * v  # ... then position with the new velocity
        self.x = x
        self.v = v
        f_h = K_h * (x_des - x) - B_h * v
        self.f_hand = f_h
        return f_h


class Encoder:
    """Linear encoder: position quantised to a multiple of ``resolution``.

    Parameters
    ----------
    resolution : float
        One count, m (> 0).
    """

    __slots__ = ("resolution",)

    def __init__(self, resolution: float):
        if not resolution > 0.0:
            raise ValueError(f"encoder resolution must be > 0, got {resolution!r}")
        self.resolution = float(resolution)

    def counts(self, x: float) -> int:
        """Integer encoder count of a true position (nearest count).

        Parameters
        ----------
        x : float
            True position, m.

        Returns
        -------
        int
            The count.
        """
        return round(x / self.resolution)

    def measure(self, x: float) -> float:
        """Measured position ``counts(x)·resolution``; runs in the 1 kHz path.

        Parameters
        ----------
        x
            True position (m), as for :meth:`counts`.

        Returns
        -------
        float
            Measured position, m.
        """
        r = self.resolution
        return round(x / r) * r


class PseudoDerivative:
    """Velocity from position by the pseudo-derivative ``g·s/(s+g)``, exact for each ``dt``.

    ``g·s/(s+g) = g/(s+g) · s``: the first-order low-pass applied to the derivative of the
    position.  Between two samples the position is taken as linear, so its derivative is the
    constant ``(x_k − x_{k−1})/dt`` over the interval; the low-pass driven by a constant input
    has the exact (step-invariant) solution ``v_k = v_{k−1} + (1 − e^{−g·dt})·(u − v_{k−1})``.
    A ramp ``x = V·t`` therefore gives exactly the continuous response ``V·(1 − e^{−g·t})``
    and no steady-state bias, for any dt.

    Parameters
    ----------
    g : float
        Cut-off, rad/s.
    """

    __slots__ = ("g", "x_prev", "v", "_dt", "_a")

    def __init__(self, g: float):
        self.g = float(g)
        self._dt = -1.0
        self._a = 0.0
        self.reset(0.0)

    def reset(self, x: float, v: float = 0.0) -> None:
        """Seed the filter with a measured position ``x`` (m) and a velocity ``v`` (m/s).

        Parameters
        ----------
        x, v
            As for :meth:`LinearMotorAxis.reset` (``x`` required here).
        """
        self.x_prev = float(x)
        self.v = float(v)

    def update(self, x: float, dt: float) -> float:
        """Feed the new measured position.  Runs in the 1 kHz path.

        Parameters
        ----------
        x : float
            Measured position, m.
        dt : float
            Time since the previous position, s.

        Returns
        -------
        float
            Velocity, m/s.
        """
        if dt != self._dt:
            self._dt = dt
            self._a = 1.0 - _exp(-self.g * dt)
        v = self.v
        v += self._a * ((x - self.x_prev) / dt - v)
        self.x_prev = x
        self.v = v
        return v
