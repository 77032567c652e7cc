"""First-order low-pass filter g_LPF(s) = G / (s + G) (paper eq. 30), discretised exactly."""

from __future__ import annotations

import math


class FirstOrderLowPass:
    """y' = G (u - y), zero-order hold on u: y_k+1 = y_k + (1 - exp(-G dt)) (u_k - y_k).

    Exact for any step ``dt``, so the filter behaves the same whatever the scan rate or the
    jitter of the loop that calls it.

    Parameters
    ----------
    cutoff : float
        Cut-off G_LPF, rad/s (time constant 1 / G_LPF s).
    y0 : float, optional
        Initial output (the unit of the filtered signal, here N).
    """

    __slots__ = ("cutoff", "y")

    def __init__(self, cutoff: float, y0: float = 0.0):
        self.cutoff = float(cutoff)
        self.y = float(y0)

    def step(self, u: float, dt: float) -> float:
        """Advance by ``dt``.

        Parameters
        ----------
        u : float
            Input held over the step (here a force target, N).
        dt : float
            Step, s; <= 0 leaves the output unchanged.

        Returns
        -------
        float
            The output after the step.
        """
        if dt > 0.0:
            self.y += (1.0 - math.exp(-self.cutoff * dt)) * (u - self.y)  # eq. 30, exact for a held u
        return self.y

    def reset(self, y0: float = 0.0) -> None:
        """Set the output to ``y0``.

        Parameters
        ----------
        y0 : float, optional
            New output.
        """
        self.y = float(y0)
