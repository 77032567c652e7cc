"""First-order low-pass filter g_LPF(s) = G / (s + G) (paper eq. 30), discretised exactly."""

from __future__ import annotations

import math


class FirstOrderLowPass:
    """y' = G (u - y), zero-order hold on u: y_k+1 = y_k + (1 - exp(-G dt)) (u_k - y_k).

    Exact for any step ``dt``, so the filter behaves the same whatever the scan rate or the
    jitter of the loop that calls it.
    """

    __slots__ = ("cutoff", "y")

    def __init__(self, cutoff: float, y0: float = 0.0):
        self.cutoff = float(cutoff)
        self.y = float(y0)

    def step(self, u: float, dt: float) -> float:
        if dt > 0.0:
            self.y += (1.0 - math.exp(-self.cutoff * dt)) * (u - self.y)
        return self.y

    def reset(self, y0: float = 0.0) -> None:
        self.y = float(y0)
