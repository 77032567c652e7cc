"""The proposed assist step written point by point: the plain reference and its compiled twin.

:class:`daemon.assist.ProposedAssist` evaluates the TTC with numpy over all N arcs x M points at
once.  This module writes the same step (paper Fig. 5-6, eq. 14-33, with the interpretations of
docs/interpretation.md) the obvious way: one arc, one point at a time, in plain Python loops on
floats with the math module only.  It is the yardstick of the assist-step benchmark
(:mod:`daemon.bench.assist`) twice over:

* run as Python (:class:`PlainAssist`), it is the "plain per-point implementation" that the
  vectorised one must beat by >= 100x and agree with to rtol 1e-9;
* compiled by numba's ``@njit`` (:class:`NumbaAssist`), the very same source is the
  near-hardware floor: the same loop as machine code.

The kernels are built by :func:`make_step` from one source, so the two cannot drift apart; the
plain build passes lists, the numba build numpy arrays (both index the same way).  Nothing is
compiled or cached at import: :func:`compile_numba` compiles a fresh kernel and says how long it
took.  numba is optional; :func:`numba_available` tells whether it imports.

Floating-point operations follow the formulas of the docstrings of daemon/assist/ttc.py in the
same order (e.g. the annulus test on squared distances), so agreement is to the last bit in
practice; the benchmark checks it to rtol 1e-9 on every input.
"""

from __future__ import annotations

import math
import time

from daemon.assist.output import AssistOutput

__all__ = ["PlainAssist", "NumbaAssist", "candidate_arcs", "make_step", "numba_available",
           "compile_numba", "assist_kwargs"]

# Indices into the filter/case state vector shared with the kernel (a list for the plain build,
# a float64 array for numba): [case, y of the f_v filter, y of the f_omega filter].
_CASE, _Y_V, _Y_OMEGA = 0, 1, 2


def candidate_arcs(n: int, r_th: float, length: float, arc_range: str) -> tuple[list, list]:
    """Curvatures 1/r_i (eq. 24-25) and centre-path ranges of the N candidate arcs, as floats.

    theta_i = pi i / (N - 1) - pi / 2 (eq. 24); the chord of length R_th at angle theta_i ends
    on the circle of radius r_i = R_th / (2 sin theta_i) (eq. 25), so 1/r_i = 2 sin theta_i / R_th
    (0 for the straight line).  Arc i sees obstacles up to its chord's arc length
    R_th theta_i / sin theta_i from the front edge, i.e. that + length/2 from the centre
    ("full": the whole scan).
    """
    curv, ranges = [], []
    for i in range(n):
        theta = math.pi * i / (n - 1) - 0.5 * math.pi
        curv.append(2.0 * math.sin(theta) / r_th)
        ratio = 1.0 if theta == 0.0 else theta / math.sin(theta)
        ranges.append(r_th * ratio + 0.5 * length if arc_range == "R_th" else math.inf)
    return curv, ranges


def make_step(jit=None):
    """Build the per-point step kernel; ``jit`` (e.g. ``numba.njit``) compiles every function.

    Returns ``step(xs, ys, v_res, omega_res, dt, curv, ranges, prm, state, arc_omega, arc_ttc,
    skip_far) -> (f_v, f_omega, case, ttc_res, chosen, v_avo)``.  ``xs``, ``ys``: the M points'
    coordinates in the robot frame; ``curv``, ``ranges``: :func:`candidate_arcs`; ``prm``: the
    floats (D, length, f_max, Omega_th, K_v, K_omega, T_th, G_LPF, hysteresis); ``state``: [case,
    y_v, y_omega], updated in place; ``arc_omega``, ``arc_ttc``: N outputs written in place.
    ``skip_far``: skip, for arc i, the points farther than its range + D from the robot centre
    before the annulus test (they cannot be the first obstacle within the range, see
    daemon.assist.ttc._arcs_ttc); it changes no result, only the work.
    """
    jit = jit if jit is not None else (lambda f: f)

    @jit
    def touched(xs, ys, half_width, half_len):
        # the footprint |x| <= length/2, |y| <= D already contains a point: TTC = 0
        for j in range(len(xs)):
            if abs(xs[j]) <= half_len and abs(ys[j]) <= half_width:
                return True
        return False

    @jit
    def straight_length(xs, ys, half_width):
        # eq. 14-16: straight motion, l = min x over the points in the band |y| < D with x > 0
        best = math.inf
        for j in range(len(xs)):
            x = xs[j]
            if abs(ys[j]) < half_width and x > 0.0 and x < best:
                best = x
        return best

    @jit
    def arc_length(xs, ys, r, half_width, reach2):
        # eq. 17-20: arc of signed radius r (centre (0, r)); a point is swept when it lies in
        # the annulus (|r| - D)^2 < x^2 + (y - r)^2 < (|r| + D)^2 (inner radius 0 if |r| < D);
        # its swept angle from the robot, in the direction of motion, is
        # theta = (sign(r) atan2(y - r, x) + pi/2) mod 2 pi, and l = |r| min theta (eq. 20).
        abs_r = abs(r)
        inner = max(abs_r - half_width, 0.0)
        outer = abs_r + half_width
        inner2, outer2 = inner * inner, outer * outer
        sgn = 1.0 if r > 0.0 else -1.0
        best = math.inf
        for j in range(len(xs)):
            x, y = xs[j], ys[j]
            if x * x + y * y > reach2:  # beyond the arc's operating range (reach2 = inf: never)
                continue
            ymr = y - r
            d2 = ymr * ymr + x * x
            if d2 > inner2 and d2 < outer2:
                theta = sgn * math.atan2(ymr, x) + 0.5 * math.pi
                if theta < 0.0:  # the sum lies in [-pi/2, 3 pi/2]: mod 2 pi is one addition
                    theta += 2.0 * math.pi
                if theta < best:
                    best = theta
        return abs_r * best

    @jit
    def path_ttc(xs, ys, v, omega, half_width, half_len, omega_th, limit, reach2):
        # TTC of the motion (v, omega) with centre-path range ``limit`` (eq. 21): v <= 0 never
        # approaches (forward LRF), a touching footprint gives 0, else (l - length/2) / v.
        if not v > 0.0 or len(xs) == 0:
            return math.inf
        if touched(xs, ys, half_width, half_len):
            return 0.0
        if abs(omega) < omega_th:  # Fig. 5 Step 1-1: straight motion
            l = straight_length(xs, ys, half_width)
        else:
            l = arc_length(xs, ys, v / omega, half_width, reach2)  # eq. 17: r = v / omega
        if not (l <= limit and l < math.inf):
            return math.inf
        return max(l - half_len, 0.0) / v

    @jit
    def choose(arc_ttc, arc_omega, omega_res, thr):
        # Fig. 6 Step 4-5.  Case 1 (eq. 28): some arc has TTC >= threshold; p = the safe arc
        # closest to the current motion (least |omega_i - omega_res|, first on ties).
        # Case 2 (eq. 31): none is safe; q = the arc with the largest TTC (ties: least change).
        best, chosen = math.inf, -1
        for i in range(len(arc_ttc)):
            change = abs(arc_omega[i] - omega_res)
            if arc_ttc[i] >= thr and change < best:
                best, chosen = change, i
        if chosen >= 0:
            return 1, chosen
        top = -math.inf
        for i in range(len(arc_ttc)):
            top = max(top, arc_ttc[i])
        for i in range(len(arc_ttc)):
            change = abs(arc_omega[i] - omega_res)
            if arc_ttc[i] == top and change < best:
                best, chosen = change, i
        return 2, chosen

    @jit
    def lowpass(y, u, cutoff, dt):
        # eq. 30, g = G / (s + G), exact for a zero-order hold: y += (1 - exp(-G dt)) (u - y)
        if dt > 0.0:
            y += (1.0 - math.exp(-cutoff * dt)) * (u - y)
        return y

    @jit
    def step(xs, ys, v_res, omega_res, dt, curv, ranges, prm, state, arc_omega, arc_ttc, skip_far):
        half_width, half_len, f_max, omega_th = prm[0], 0.5 * prm[1], prm[2], prm[3]
        k_v, k_omega, t_th, cutoff, band = prm[4], prm[5], prm[6], prm[7], 1.0 + prm[8]
        case = int(state[_CASE])
        # Step 0-1 (eq. 22-23): TTC of the current motion over the whole scan.
        ttc_res = path_ttc(xs, ys, v_res, omega_res, half_width, half_len, omega_th, math.inf, math.inf)
        # Step 2, with hysteresis: enter at TTC <= T_th, leave only above (1 + hysteresis) T_th.
        in_danger = ttc_res <= (t_th * band if case != 0 else t_th)
        chosen, v_avo, target_v, target_omega = -1, math.nan, 0.0, 0.0
        for i in range(len(curv)):
            arc_omega[i] = v_res * curv[i]  # eq. 26-27: omega_i = v_res / r_i
            arc_ttc[i] = math.inf
        if not in_danger:
            case = 0
        else:
            # Step 3: TTC of every candidate arc at v_res, within its operating range.
            for i in range(len(curv)):
                reach = (ranges[i] + half_width) * (1.0 + 1e-9) + 1e-9 if skip_far else math.inf
                arc_ttc[i] = path_ttc(xs, ys, v_res, arc_omega[i], half_width, half_len, omega_th,
                                      ranges[i], reach * reach)
            # Step 4: in Case 2 an arc must reach (1 + hysteresis) T_th to count as safe again.
            case, chosen = choose(arc_ttc, arc_omega, omega_res, t_th * band if case == 2 else t_th)
            if case == 2:
                # eq. 31: the speed at which TTC_q would equal T_th (TTC ~ 1/v), capped at v_res;
                # eq. 32: f_v = K_v (v_avo - v_res).
                v_avo = v_res * min(arc_ttc[chosen] / t_th, 1.0)
                target_v = k_v * (v_avo - v_res)
            target_omega = k_omega * (arc_omega[chosen] - omega_res)  # eq. 29 / 33
        # saturation at the device limit before the filter, then eq. 30
        target_v = max(-f_max, min(f_max, target_v))
        target_omega = max(-f_max, min(f_max, target_omega))
        state[_Y_V] = lowpass(state[_Y_V], target_v, cutoff, dt)
        state[_Y_OMEGA] = lowpass(state[_Y_OMEGA], target_omega, cutoff, dt)
        state[_CASE] = case
        return state[_Y_V], state[_Y_OMEGA], case, ttc_res, chosen, v_avo

    return step


def assist_kwargs(config) -> dict:
    """The keyword arguments daemon.laws.make_assist gives ProposedAssist for ``config``."""
    return dict(half_width=config.robot.D, length=config.robot.length, f_max=config.device.f_max,
                **{k: getattr(config.proposed, k) for k in config.proposed.__dataclass_fields__})


class _PerPointAssist:
    """A stateful assist around a :func:`make_step` kernel, with ProposedAssist's constructor
    and ``step`` signature (same keywords, same AssistOutput fields)."""

    def __init__(self, *, half_width: float = 0.19, length: float = 0.0, f_max: float = math.inf,
                 Omega_th: float = 0.01, K_v: float = 6.0, K_omega: float = 1.7, R_th: float = 0.7,
                 N: int = 21, T_th: float = 10.0, G_LPF: float = 1.0, hysteresis: float = 0.1,
                 arc_range: str = "R_th", skip_far: bool = False):
        self.n = int(N)
        self.skip_far = bool(skip_far)
        self._curv, self._ranges = candidate_arcs(self.n, float(R_th), float(length), arc_range)
        self._prm = [float(half_width), float(length), float(f_max), float(Omega_th), float(K_v),
                     float(K_omega), float(T_th), float(G_LPF), float(hysteresis)]
        self.reset()

    @property
    def case(self) -> int:
        return int(self._state[_CASE])

    def reset(self) -> None:
        self._state = self._vector([0.0, 0.0, 0.0])


class PlainAssist(_PerPointAssist):
    """The proposed step in plain Python, one point at a time (the benchmark's reference (a))."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._step = make_step()

    @staticmethod
    def _vector(values: list) -> list:
        return list(values)

    def step(self, points, v_res: float, omega_res: float, dt: float) -> AssistOutput:
        # the (M, 2) scan as two lists of floats: the conversion of the input, not the work
        rows = points.tolist() if hasattr(points, "tolist") else [tuple(p) for p in points]
        xs = [p[0] for p in rows]
        ys = [p[1] for p in rows]
        arc_omega, arc_ttc = [0.0] * self.n, [0.0] * self.n
        f_v, f_omega, case, ttc, chosen, v_avo = self._step(
            xs, ys, float(v_res), float(omega_res), float(dt), self._curv, self._ranges, self._prm,
            self._state, arc_omega, arc_ttc, self.skip_far)
        return AssistOutput(f_v, f_omega, case, ttc, tuple(arc_omega), tuple(arc_ttc), chosen, v_avo)


def numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def compile_numba():
    """A freshly compiled numba build of :func:`make_step` and the compile time in seconds
    (compiled eagerly on a two-point scene, every branch type-checked).  ImportError without
    numba."""
    import numba
    import numpy as np

    kernel = make_step(numba.njit(cache=False))
    t0 = time.perf_counter()
    pts = np.array([[0.5, 0.0], [0.3, 0.4]])
    probe = NumbaAssist(kernel=kernel)
    probe.step(pts, 0.3, 0.0, 0.025)
    probe.step(pts, 0.3, 0.2, 0.025)
    return kernel, time.perf_counter() - t0


class NumbaAssist(_PerPointAssist):
    """The same per-point step compiled by numba (the benchmark's floor (b)).

    ``kernel``: from :func:`compile_numba` (pass one kernel to many instances to compile once).
    """

    def __init__(self, *, kernel, **kwargs):
        import numpy as np

        self._np = np
        super().__init__(**kwargs)
        self._kernel = kernel
        self._curv = np.array(self._curv)
        self._ranges = np.array(self._ranges)
        self._prm = np.array(self._prm)

    def _vector(self, values: list):
        return self._np.array(values, dtype=float)

    def step(self, points, v_res: float, omega_res: float, dt: float) -> AssistOutput:
        np = self._np
        cols = np.asarray(points, dtype=float).reshape(-1, 2).T.copy()  # contiguous x and y
        arc_omega, arc_ttc = np.empty(self.n), np.empty(self.n)
        f_v, f_omega, case, ttc, chosen, v_avo = self._kernel(
            cols[0], cols[1], float(v_res), float(omega_res), float(dt), self._curv, self._ranges,
            self._prm, self._state, arc_omega, arc_ttc, self.skip_far)
        return AssistOutput(f_v, f_omega, case, ttc, arc_omega, arc_ttc, chosen, v_avo)
