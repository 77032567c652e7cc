"""The TTC of :mod:`daemon.assist.ttc` compiled point by point with numba (optional).

Same functions, same signatures, same results (to floating-point reordering: the reference is
:mod:`daemon.assist.ttc`, tests compare the two on seeded random scenes).  One arc and one point
at a time, in loops that numba compiles to machine code; the equations are those of the
reference module's docstrings.  :func:`available` tells whether numba imports; when it does
not, :func:`arcs_time_to_collision` raises ImportError and callers use the numpy version.
"""

from __future__ import annotations

import math

import numpy as np

from . import ttc
from .ttc import as_points

__all__ = ["available", "arcs_time_to_collision", "time_to_collision"]

try:
    import numba
except ImportError:  # optional: the numpy module is the fallback
    numba = None  # type: ignore[assignment]


def available() -> bool:
    """Whether numba imports (the compiled kernel can be used)."""
    return numba is not None


def _touched(xs, ys, half_width, half_len):
    for j in range(xs.shape[0]):
        if abs(xs[j]) <= half_len and abs(ys[j]) <= half_width:
            return True
    return False


def _straight_length(xs, ys, half_width):
    best = math.inf
    for j in range(xs.shape[0]):
        if -half_width < ys[j] < half_width and xs[j] > 0.0:  # eq. 14, eq. 15 (and ahead)
            best = min(best, xs[j])  # eq. 16
    return best


def _arc_length(xs, ys, r, half_width):
    abs_r = abs(r)
    inner = max(abs_r - half_width, 0.0)
    outer = abs_r + half_width
    sgn = 1.0 if r > 0.0 else -1.0
    best = math.inf
    for j in range(xs.shape[0]):
        dist2 = xs[j] * xs[j] + (ys[j] - r) ** 2
        if inner * inner < dist2 < outer * outer:  # eq. 18, eq. 19
            theta = sgn * math.atan2(ys[j] - r, xs[j]) + 0.5 * math.pi
            if theta < 0.0:  # the sum lies in [-pi/2, 3 pi/2]: mod 2 pi is one addition
                theta += 2.0 * math.pi
            best = min(best, theta)
    return abs_r * best  # eq. 20


def _arcs_ttc(xs, ys, v, omegas, half_width, omega_th, length, out):
    half_len = 0.5 * length
    touched = _touched(xs, ys, half_width, half_len)
    straight = math.nan
    for i in range(omegas.shape[0]):
        if not v > 0.0:
            out[i] = math.inf
            continue
        if touched:
            out[i] = 0.0
            continue
        if abs(omegas[i]) < omega_th:  # Fig. 5, Step 1-1
            if straight != straight:  # once per call
                straight = _straight_length(xs, ys, half_width)
            l = straight
        else:
            l = _arc_length(xs, ys, v / omegas[i], half_width)  # eq. 17
        out[i] = max(l - half_len, 0.0) / v  # eq. 21


if numba is not None:
    from robot_sim.jit import njit  # cached on disk where a cache directory is writable

    _touched = njit(_touched)
    _straight_length = njit(_straight_length)
    _arc_length = njit(_arc_length)
    _arcs_ttc = njit(_arcs_ttc)


def arcs_time_to_collision(
    points, v: float, omegas, *, half_width: float = 0.19, omega_th: float = 0.01, length: float = 0.0
) -> np.ndarray:
    if numba is None:
        raise ImportError("numba is not installed: use daemon.assist.ttc")
    pts = as_points(points)
    omegas = np.atleast_1d(np.asarray(omegas, dtype=float))
    out = np.empty(omegas.shape)
    xs, ys = np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1])
    _arcs_ttc(xs, ys, float(v), omegas, float(half_width), float(omega_th), float(length), out)
    return out


def time_to_collision(
    points, v: float, omega: float, *, half_width: float = 0.19, omega_th: float = 0.01, length: float = 0.0
) -> float:
    return float(arcs_time_to_collision(points, v, [omega], half_width=half_width, omega_th=omega_th, length=length)[0])


# The same contract as the readable functions, so the same documentation (compiled; ImportError without numba).
arcs_time_to_collision.__doc__ = ttc.arcs_time_to_collision.__doc__
time_to_collision.__doc__ = ttc.time_to_collision.__doc__
