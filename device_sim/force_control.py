"""Force controller of the device, eq. 9-10 of Masaki & Motoi (2020), plus virtual damping.

Per axis (i = 1 translational, i = 2 angular)::

    ẍ_i^ref = K_f·(f_i^cmd − f̂_i^ext) − B_v·ẋ_i/M_n                       (9), (10) + damping

``f̂^ext`` comes from the RFOB (Ohnishi sign: ``f_ext = −f_h``) and the acceleration reference
is realised by the DOB.  With ideal observers ``ẍ = ẍ^ref`` and ``f̂^ext = −f_h``, so the
handle obeys ``(1/K_f)·ẍ + B_v/(K_f·M_n)·ẋ = f^cmd + f_h``: the hand feels an apparent mass
``1/K_f`` and damping ``B_v/(K_f·M_n)``, and at rest ``f_h = −f^cmd`` — the device pushes the
hand with exactly ``f^cmd``.

The ``−B_v·ẋ/M_n`` term is NOT in the paper: it is light virtual damping added for stability
(a released handle, a stiff grip or the end stops otherwise ring with the observer lags).  It
does not change the steady-state force.  ``f^cmd`` is saturated at ±f_max; the current
(:meth:`saturate_current`) at ±I_max.
"""

from __future__ import annotations

from .params import DeviceParams

__all__ = ["ForceController", "saturate"]


def saturate(u: float, limit: float) -> float:
    """Clamp ``u`` to ``[−limit, limit]``; a NaN becomes 0 (fail safe).  Runs in the 1 kHz path.

    Parameters
    ----------
    u : float
        Value (any unit).
    limit : float
        Bound (the same unit, >= 0).

    Returns
    -------
    float
        The clamped value.
    """
    if -limit <= u <= limit:
        return u
    if u > limit:
        return limit
    if u < -limit:
        return -limit
    return 0.0  # NaN


class ForceController:
    """Acceleration reference of eq. 9-10 with virtual damping and saturations.

    Parameters
    ----------
    params : DeviceParams
        ``K_f``, ``B_v``, ``M_n``, ``f_max`` and ``I_max`` are used.
    """

    __slots__ = ("K_f", "B_v", "M_n", "f_max", "I_max")

    def __init__(self, params: DeviceParams):
        self.K_f = params.K_f
        self.B_v = params.B_v
        self.M_n = params.M_n
        self.f_max = params.f_max
        self.I_max = params.I_max

    def limit_force(self, f_cmd: float) -> float:
        """Force command saturated at ±f_max; NaN → 0.  Runs in the 1 kHz path.

        Parameters
        ----------
        f_cmd : float
            Force command, N.

        Returns
        -------
        float
            Saturated command, N.
        """
        return saturate(f_cmd, self.f_max)

    def acc_ref(self, f_cmd: float, f_ext_hat: float, v: float) -> float:
        """``ẍ_ref = K_f·(f_cmd − f̂_ext) − B_v·ẋ/M_n`` (m/s²), eq. 9-10 + virtual damping.

        ``f_cmd`` is used as given (saturate it with :meth:`limit_force` first).  Runs in the
        1 kHz path.

        Parameters
        ----------
        f_cmd : float
            Force command, N.
        f_ext_hat : float
            RFOB estimate f̂_ext, N (Ohnishi sign).
        v : float
            Handle velocity, m/s.

        Returns
        -------
        float
            Acceleration reference, m/s².
        """
        return self.K_f * (f_cmd - f_ext_hat) - self.B_v / self.M_n * v  # c·ẋ with c = B_v/M_n

    def saturate_current(self, current: float) -> float:
        """Current reference clamped at ±I_max; NaN → 0.  Runs in the 1 kHz path.

        Parameters
        ----------
        current : float
            Current reference, A.

        Returns
        -------
        float
            Saturated current, A.
        """
        return saturate(current, self.I_max)
