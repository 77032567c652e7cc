"""Velocity command generator, eq. 7-8 of Masaki & Motoi (2020).

::

    v^cmd = V^max·x_1^res/L^max          (7)
    ω^cmd = Ω^max·x_2^res/L^max          (8)

``x_1``/``x_2`` are the measured handle displacements (axis 1 forward → +v, axis 2 left → +ω,
counter-clockwise, a left turn).  The results are saturated to ±V^max and ±Ω^max here because
the handle can sit slightly beyond ±L^max in its end-stop pads.  The robot applies its own
Table 1 limits on top (V^min = 0 m/s, Ω^min = −1.5 rad/s, acceleration limits); this generator
deliberately does not clip at V^min so the robot side sees the operator's intent.
"""

from __future__ import annotations

__all__ = ["VelocityCommandGenerator"]


class VelocityCommandGenerator:
    """Maps handle displacements to (v^cmd, ω^cmd); V_max/Ω_max come from the robot section.

    Parameters
    ----------
    V_max : float
        Robot's maximum translational velocity, m/s (> 0).
    Omega_max : float
        Robot's maximum angular velocity, rad/s (> 0).
    L_max : float
        Handle stroke, m (> 0).
    """

    __slots__ = ("V_max", "Omega_max", "L_max", "_kv", "_kw")

    def __init__(self, V_max: float, Omega_max: float, L_max: float):
        if not (V_max > 0.0 and Omega_max > 0.0 and L_max > 0.0):
            raise ValueError(f"V_max, Omega_max and L_max must be > 0, got {V_max!r}, {Omega_max!r}, {L_max!r}")
        self.V_max = float(V_max)
        self.Omega_max = float(Omega_max)
        self.L_max = float(L_max)
        self._kv = self.V_max / self.L_max
        self._kw = self.Omega_max / self.L_max

    def command(self, x1: float, x2: float) -> tuple[float, float]:
        """Eq. 7-8, saturated.  Runs in the 1 kHz path.

        Parameters
        ----------
        x1, x2 : float
            Measured displacements of axis 1 and 2, m.

        Returns
        -------
        tuple of float
            ``(v^cmd, ω^cmd)`` in m/s and rad/s.
        """
        v = self._kv * x1  # (7)
        w = self._kw * x2  # (8)
        V = self.V_max
        W = self.Omega_max
        if v > V:
            v = V
        elif v < -V:
            v = -V
        if w > W:
            w = W
        elif w < -W:
            w = -W
        return v, w
