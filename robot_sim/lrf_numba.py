"""Compiled twin of :func:`robot_sim.lrf.ray_ranges` (numba), same signature and arithmetic.

The same culling as the readable caster (:func:`robot_sim.lrf.candidate_pairs`: the rays sorted
by bearing once, each segment's angular extent seen from the origin, widened by
:data:`robot_sim.lrf.CULL_MARGIN`, cut out of them by binary search), then the same hit test on
the surviving (ray, segment) pairs and on every (ray, circle) pair.  The beam directions'
cosines and sines are taken with numpy, as in the readable caster, so the kernel sees the same
operands; each pair performs the same IEEE operations in the same order (no fast-math), and the
culling only drops pairs that cannot meet, so the ranges are bit-identical to the readable
caster's (tests/test_robot_lrf.py checks both against a brute force on random and degenerate
scenes).  Chosen by the config's ``compiled`` switch.
"""

from __future__ import annotations

import math

import numpy as np

from . import lrf
from .jit import available, njit

__all__ = ["available", "ray_ranges"]


@njit
def _segment_arc(ox: float, oy: float, segment: np.ndarray, ref: float, margin: float) -> tuple[float, float]:
    """Bearings [lo, hi] (rad, relative to ``ref``, lo in [-margin, 2 pi)) that can meet the
    segment seen from (ox, oy): the shorter arc between its end points' bearings, widened by
    ``margin``; the whole turn when that arc is near pi (as candidate_pairs)."""
    two_pi = 2.0 * math.pi
    phi_a = math.atan2(segment[1] - oy, segment[0] - ox)
    phi_b = math.atan2(segment[3] - oy, segment[2] - ox)
    span = (phi_b - phi_a) % two_pi  # arc a -> b, CCW
    width = min(span, two_pi - span)  # the shorter arc
    if width > math.pi - margin:
        return -1.0, two_pi + 1.0
    start = ((phi_a if span <= math.pi else phi_b) - ref) % two_pi
    return start - margin, start + width + margin


@njit
def _bearing_order(rel: np.ndarray) -> np.ndarray:
    """Indices sorting ``rel`` ascending (a scan's bearings usually are already: no sort then)."""
    for k in range(1, rel.shape[0]):
        if rel[k] < rel[k - 1]:
            return np.argsort(rel)
    return np.arange(rel.shape[0])


@njit
def _ray_ranges(
    ox: float,
    oy: float,
    directions: np.ndarray,
    dx: np.ndarray,
    dy: np.ndarray,
    segments: np.ndarray,
    circles: np.ndarray,
    margin: float,
) -> np.ndarray:
    K = dx.shape[0]
    best = np.full(K, np.inf)
    if K and segments.shape[0]:
        two_pi = 2.0 * math.pi
        ref = directions[0]
        rel = (directions - ref) % two_pi  # bearings in [0, 2 pi)
        order = _bearing_order(rel)
        rel = rel[order]
        for j in range(segments.shape[0]):
            wx = segments[j, 0] - ox
            wy = segments[j, 1] - oy
            ex = segments[j, 2] - segments[j, 0]
            ey = segments[j, 3] - segments[j, 1]
            num_t = wx * ey - wy * ex  # w x e
            lo, hi = _segment_arc(ox, oy, segments[j], ref, margin)
            for shift in (-two_pi, 0.0, two_pi):  # arcs across the 0 / 2 pi seam
                first = np.searchsorted(rel, lo + shift, side="left")
                last = np.searchsorted(rel, hi + shift, side="right")
                for m in range(first, last):
                    k = order[m]
                    denom = dx[k] * ey - dy[k] * ex  # d x e
                    if denom != 0.0:
                        t = num_t / denom  # (w x e) / (d x e)
                        u = (wx * dy[k] - wy * dx[k]) / denom  # (w x d) / (d x e)
                        if t > 0.0 and u >= 0.0 and u <= 1.0 and t < best[k]:
                            best[k] = t
    for k in range(K):
        b = best[k]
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
    d = np.ascontiguousarray(directions, dtype=float)
    seg = np.ascontiguousarray(segments, dtype=float).reshape(-1, 4)
    cir = np.ascontiguousarray(circles, dtype=float).reshape(-1, 3)
    return _ray_ranges(float(origin[0]), float(origin[1]), d, np.cos(d), np.sin(d), seg, cir, lrf.CULL_MARGIN)


# The same contract as the readable function, so the same documentation.
ray_ranges.__doc__ = lrf.ray_ranges.__doc__
