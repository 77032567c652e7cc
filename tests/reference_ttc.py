"""A plain, per-point implementation of the paper's TTC (eq. 14-21), written independently
of daemon.assist.ttc to cross-check the vectorised one.  Slow on purpose: one point at a time."""

import math


def reference_ttc(points, v, omega, half_width=0.19, omega_th=0.01, length=0.0, max_length=math.inf):
    if not v > 0.0 or len(points) == 0:
        return math.inf
    half_len = length / 2.0
    for x, y in points:
        if abs(x) <= half_len and abs(y) <= half_width:
            return 0.0
    best = math.inf
    if abs(omega) < omega_th:
        for x, y in points:  # eq. 14-16
            if -half_width < y < half_width and x > 0.0:
                best = min(best, x)
    else:
        r = v / omega  # eq. 17
        inner = max(abs(r) - half_width, 0.0)
        outer = abs(r) + half_width
        for x, y in points:  # eq. 18-20
            d = math.hypot(x, y - r)
            if inner < d < outer:
                # swept angle from the robot to the point, walking around the centre (0, r)
                start = math.atan2(-r, 0.0)
                here = math.atan2(y - r, x)
                sweep = here - start if r > 0 else start - here
                sweep %= 2.0 * math.pi
                best = min(best, abs(r) * sweep)
    if best > max_length:
        return math.inf
    return max(best - half_len, 0.0) / v  # eq. 21
