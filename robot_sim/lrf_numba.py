"""Compiled twin of :func:`robot_sim.lrf.ray_ranges` (numba), same signature and arithmetic.

The beam directions' cosines and sines are taken with numpy, as in the readable caster, so the
kernel sees the same operands; each (ray, obstacle) pair then performs the same IEEE operations
in the same order (no fast-math), so the ranges are bit-identical to the readable caster's
(tests/test_robot_lrf.py checks it on random scenes).  Chosen by the config's ``compiled`` switch (default off).
"""

from __future__ import annotations

import math

import numpy as np

from . import lrf
from .jit import available, njit

__all__ = ["available", "ray_ranges"]


@njit
def _ray_ranges(
    ox: float, oy: float, dx: np.ndarray, dy: np.ndarray, segments: np.ndarray, circles: np.ndarray
) -> np.ndarray:
    K = dx.shape[0]
    best = np.full(K, np.inf)
    for k in range(K):
        b = np.inf
        for j in range(segments.shape[0]):
            wx = segments[j, 0] - ox
            wy = segments[j, 1] - oy
            ex = segments[j, 2] - segments[j, 0]
            ey = segments[j, 3] - segments[j, 1]
            denom = dx[k] * ey - dy[k] * ex  # d x e
            if denom != 0.0:
                t = (wx * ey - wy * ex) / denom  # (w x e) / (d x e)
                u = (wx * dy[k] - wy * dx[k]) / denom  # (w x d) / (d x e)
                if t > 0.0 and u >= 0.0 and u <= 1.0 and t < b:
                    b = t
        for j in range(circles.shape[0]):
            wx = ox - circles[j, 0]
            wy = oy - circles[j, 1]
            r = circles[j, 2]
            c = (wx * wx + wy * wy) - r * r  # numpy's r**2 is r*r
            bb = dx[k] * wx + dy[k] * wy  # d . w
            disc = bb * bb - c
            if disc >= 0.0:
                sq = math.sqrt(disc)
                t1 = -bb - sq
                t2 = -bb + sq
                t = t1 if t1 > 0.0 else (t2 if t2 > 0.0 else np.inf)
                if t < b:
                    b = t
        best[k] = b
    return best


def ray_ranges(origin, directions: np.ndarray, segments: np.ndarray, circles: np.ndarray) -> np.ndarray:
    if not available():
        raise ImportError("numba is not installed: use robot_sim.lrf.ray_ranges")
    d = np.asarray(directions, dtype=float)
    seg = np.ascontiguousarray(segments, dtype=float).reshape(-1, 4)
    cir = np.ascontiguousarray(circles, dtype=float).reshape(-1, 3)
    return _ray_ranges(float(origin[0]), float(origin[1]), np.cos(d), np.sin(d), seg, cir)


# The same contract as the readable function, so the same documentation.
ray_ranges.__doc__ = lrf.ray_ranges.__doc__
