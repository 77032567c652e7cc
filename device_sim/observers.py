"""Disturbance observer (acceleration control) and reaction force observer.

Convention (Ohnishi): ``M_n·ẍ = K_tn·I − f``.  Every force the nominal model does not explain
lumps into ``f``.  For the simulated plant ``M·ẍ = K_t·I + f_h − f_fric(ẋ)``::

    f_dis = K_tn·I − M_n·ẍ = f_fric(ẋ) − f_h + (M − M_n)·ẍ + (K_tn − K_t)·I

**DOB** (Ohnishi et al. 1996)::

    f̂_dis = g/(s+g)·(K_tn·I − M_n·s·ẋ) = LPF_g(K_tn·I + g·M_n·ẋ) − g·M_n·ẋ
    I_ref  = (M_n·ẍ_ref + f̂_dis)/K_tn          ⇒  ẍ ≈ ẍ_ref inside the DOB bandwidth

(continuous-time identity ``g/(s+g)·s = g − g²/(s+g)``; see the discretisation note below).

**RFOB** (Murakami et al. 1993): the same structure with the known friction model removed
inside the filter, so what is left is the external (reaction) force::

    f̂_ext = LPF_g(K_tn·I + g·M_n·ẋ − f̂_fric(ẋ)) − g·M_n·ẋ   →  f_ext = −f_h

so the operator-force estimate is ``−f̂_ext``.

Discretisation: the LPF is exact for the actual step, ``y += (1 − e^{−g·dt})·(u − y)``, applied
to an input that really is constant over the interval: the current that acted during it
(zero-order hold) and the acceleration ``(v_k − v_{k−1})/dt`` (velocity linear over the
interval, as in the pseudo-derivative).  This is the same transfer function as the velocity form
above, but the velocity form, discretised literally as ``LPF(K_tn·I + g·M_n·v_k) − g·M_n·v_k``,
feeds the LPF a ramp as if it were held and underestimates the inertial term by the factor
``(1−a)·g·dt/a`` (0.86 at g·dt = 0.3); the acceleration form has unit DC gain for any dt.
"""

from __future__ import annotations

import math

__all__ = ["lpf_alpha", "LowPass", "DisturbanceObserver", "ReactionForceObserver"]

_exp = math.exp
_tanh = math.tanh


def lpf_alpha(g: float, dt: float) -> float:
    """Exact discrete gain of ``g/(s+g)`` over ``dt`` for a held input: ``1 − e^{−g·dt}``.

    Parameters
    ----------
    g : float
        Cut-off, rad/s.
    dt : float
        Step, s.

    Returns
    -------
    float
        The gain, in [0, 1).
    """
    return 1.0 - _exp(-g * dt)


class LowPass:
    """First-order low-pass ``g/(s+g)``, exact for an input held constant over each step.

    Parameters
    ----------
    g : float
        Cut-off, rad/s.
    y0 : float, optional
        Initial output (the input's unit).
    """

    __slots__ = ("g", "y", "_dt", "_a")

    def __init__(self, g: float, y0: float = 0.0):
        self.g = float(g)
        self.y = float(y0)
        self._dt = -1.0
        self._a = 0.0

    def reset(self, y0: float = 0.0) -> None:
        """Set the output.

        Parameters
        ----------
        y0 : float, optional
            New output (the input's unit).
        """
        self.y = float(y0)

    def update(self, u: float, dt: float) -> float:
        """``y += (1 − e^{−g·dt})·(u − y)``; runs in the 1 kHz path.

        Parameters
        ----------
        u : float
            Input held over the step.
        dt : float
            Step, s.

        Returns
        -------
        float
            The new output.
        """
        if dt != self._dt:
            self._dt = dt
            self._a = 1.0 - _exp(-self.g * dt)
        y = self.y + self._a * (u - self.y)
        self.y = y
        return y


class _ForceObserver:
    """Shared DOB/RFOB core: ``f̂ = g/(s+g)·(K_tn·I − M_n·ẍ − f̂_fric(ẋ))``.

    The friction model ``F_c·tanh(ẋ/v_eps) + B·ẋ`` (identified coefficients) is zero for the
    DOB, which lumps friction into the disturbance it cancels.
    """

    __slots__ = ("g", "M_n", "K_tn", "F_c", "B", "v_eps", "v_prev", "f_hat", "_dt", "_a")

    def __init__(
        self, g: float, M_n: float, K_tn: float, coulomb: float = 0.0, viscous: float = 0.0, v_eps: float = 1e-3
    ):
        self.g = float(g)
        self.M_n = float(M_n)
        self.K_tn = float(K_tn)
        self.F_c = float(coulomb)
        self.B = float(viscous)
        self.v_eps = float(v_eps)
        self._dt = -1.0
        self._a = 0.0
        self.reset()

    def reset(self, v: float = 0.0, f_hat: float = 0.0) -> None:
        """Restart the estimate.

        Parameters
        ----------
        v : float, optional
            Measured velocity now, m/s.
        f_hat : float, optional
            Estimate, N.
        """
        self.v_prev = float(v)
        self.f_hat = float(f_hat)

    def update(self, current: float, v: float, dt: float) -> float:
        """New estimate from the current applied over the last ``dt`` and the velocity now.

        Runs in the 1 kHz path.

        Parameters
        ----------
        current : float
            Current that flowed over the interval, A.
        v : float
            Measured velocity now, m/s.
        dt : float
            Interval, s.

        Returns
        -------
        float
            The estimate ``f̂``, N.
        """
        if dt != self._dt:
            self._dt = dt
            self._a = 1.0 - _exp(-self.g * dt)
        fric = self.F_c * _tanh(v / self.v_eps) + self.B * v if (self.F_c or self.B) else 0.0
        # f̂ = g/(s+g)·(K_tn·I − M_n·ẍ − f̂_fric), ẍ = (v_k − v_{k−1})/dt held over the interval
        f = self.f_hat
        f += self._a * (self.K_tn * current - self.M_n * (v - self.v_prev) / dt - fric - f)
        self.v_prev = v
        self.f_hat = f
        return f


class DisturbanceObserver(_ForceObserver):
    """DOB for acceleration control of one axis (Ohnishi 1996).

    ``f_hat`` is the lumped disturbance in the convention ``M_n·ẍ = K_tn·I − f_dis``.

    Parameters
    ----------
    g : float
        Observer cut-off, rad/s.
    M_n : float
        Nominal mass, kg.
    K_tn : float
        Nominal force constant, N/A.
    """

    __slots__ = ()

    def __init__(self, g: float, M_n: float, K_tn: float):
        super().__init__(g, M_n, K_tn)

    def current_ref(self, acc_ref: float) -> float:
        """Acceleration control: ``I_ref = (M_n·ẍ_ref + f̂_dis)/K_tn``, unsaturated.

        Runs in the 1 kHz path.

        Parameters
        ----------
        acc_ref : float
            Acceleration reference ẍ_ref, m/s².

        Returns
        -------
        float
            Current reference, A.
        """
        return (self.M_n * acc_ref + self.f_hat) / self.K_tn


class ReactionForceObserver(_ForceObserver):
    """RFOB of one axis (Murakami 1993): external force ``f̂_ext`` (Ohnishi sign, = −f_h).

    The friction model is removed inside the filter.  :attr:`operator_force` is ``−f̂_ext``,
    the estimate of the hand's force.

    Parameters
    ----------
    g, M_n, K_tn
        As for :class:`DisturbanceObserver`.
    coulomb : float, optional
        Identified Coulomb friction, N.
    viscous : float, optional
        Identified viscous friction, N·s/m.
    v_eps : float, optional
        Velocity scale of the smoothed Coulomb term, m/s.
    """

    __slots__ = ()

    @property
    def operator_force(self) -> float:
        """Estimated hand force ``−f̂_ext`` (N)."""
        return -self.f_hat
