"""The proposed force assist (paper Fig. 6, eq. 22-33): Cases 0 / 1 / 2 with an LPF.

Interpretations of the paper (all in docs/interpretation.md):

* Angular force in curvature terms: f_omega = K_omega * LPF(omega_p - omega_res) instead of
  K_omega * LPF(r_p - r_res) (eq. 29, 33).  The radius form is singular when the robot goes
  straight and pushes the handle the wrong way in a left turn; the angular-velocity form
  always pushes toward the chosen arc and stays bounded.
* Gains in newtons.  K_v = 3.0e6 only makes sense in the paper's device units; here K_v is in
  N per (m/s), chosen so that a full-speed Case 2 correction (0.45 m/s) asks 2.7 N, the order of
  the conventional method's K_p*L_p*D_p = 2.45 N per obstacle.  K_omega keeps the paper's
  number 1.7, now in N per (rad/s).
* The LPF filters the force target (K * error), not the error: identical for constant gains,
  but a gain changed at run time then reaches the hand through the filter, without a step.
  When the case returns to 0 the target is 0 and the force decays through the filter.
* Candidate arcs (eq. 24-27) are evaluated within the operating range R_th: arc i only sees
  obstacles within the centre-path length of its chord of length R_th,
  R_th * theta_i / sin(theta_i) ("By setting R_th to a high value, the measurement area is
  increased", section IV).  ``arc_range = "full"`` evaluates them over the whole scan instead.
* Hysteresis against chatter: entering the assist needs TTC_res <= T_th, leaving it needs
  TTC_res > (1 + hysteresis) * T_th; while in Case 2 an arc must reach (1 + hysteresis) * T_th
  to count as safe again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from daemon.params import ParamError, check, param

from .lpf import FirstOrderLowPass
from .output import AssistOutput
from .ttc import PreparedPoints, arcs_time_to_collision, time_to_collision


@dataclass(frozen=True)
class ProposedParams:
    """Table 2 of the paper (gains re-derived in newtons, see the module docstring)."""

    Omega_th: float = param(0.01, unit="rad/s", lo=0.0, lo_open=True, doc="straight-motion threshold on |omega| (Fig. 5, Step 1-1)")
    K_v: float = param(6.0, unit="N/(m/s)", lo=0.0, doc="translational force gain (eq. 32); paper 3.0e6 in device units")
    K_omega: float = param(1.7, unit="N/(rad/s)", lo=0.0, doc="angular force gain (eq. 29, 33), applied to omega_p - omega_res")
    R_th: float = param(0.7, unit="m", lo=0.0, lo_open=True, doc="operating range of the candidate arcs (eq. 25)")
    N: int = param(21, unit="", lo=3, hi=1001, doc="number of candidate arcs (eq. 24); odd so that the straight line is one")
    T_th: float = param(10.0, unit="s", lo=0.0, lo_open=True, doc="time threshold for safe operation (Fig. 6, Step 2 and 4)")
    G_LPF: float = param(1.0, unit="rad/s", lo=0.0, lo_open=True, doc="cut-off of the force low-pass filter (eq. 30)")
    hysteresis: float = param(0.1, unit="", lo=0.0, hi=1.0, doc="relative band above T_th before a case is left (anti-chatter)")
    arc_range: str = param("R_th", choices=("R_th", "full"), doc="candidate arcs see obstacles within R_th, or the full scan")

    def validate(self) -> None:
        if self.N % 2 == 0:
            raise ParamError("N", f"must be odd so that the straight line is a candidate; got {self.N}")


def candidate_angles(n: int) -> np.ndarray:
    """Eq. 24: theta_i = pi * i / (N - 1) - pi / 2, i = 0 .. N-1."""
    return math.pi * np.arange(n) / (n - 1) - 0.5 * math.pi


def candidate_curvatures(n: int, r_th: float) -> np.ndarray:
    """Eq. 25 inverted: 1 / r_i = 2 sin(theta_i) / R_th (0 for the straight line, no 1/0)."""
    return 2.0 * np.sin(candidate_angles(n)) / r_th


def candidate_ranges(n: int, r_th: float) -> np.ndarray:
    """Centre-path length from the robot to the end of arc i's chord of length R_th."""
    theta = candidate_angles(n)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(theta == 0.0, 1.0, theta / np.sin(theta))
    return r_th * ratio


class ProposedAssist:
    """Stateful proposed assist: call :meth:`step` once per scan.

    ``half_width`` (D, Table 1) and ``length`` describe the footprint; ``f_max`` is the
    device's force limit, applied to both outputs.  Other keyword arguments are
    :class:`ProposedParams` fields.
    """

    def __init__(self, *, half_width: float = 0.19, length: float = 0.0, f_max: float = math.inf, **params):
        self.half_width = float(half_width)
        self.length = float(length)
        self.f_max = float(f_max)
        self.params = ProposedParams(**params)
        self._lpf_v = FirstOrderLowPass(self.params.G_LPF)
        self._lpf_omega = FirstOrderLowPass(self.params.G_LPF)
        self.configure(self.params)

    def configure(self, params: ProposedParams | None = None) -> None:
        """Apply (validated) parameters and reset the case and the filters."""
        self.update_params(self.params if params is None else params)
        self.reset()

    def update_params(self, params: ProposedParams) -> None:
        """Change parameters at run time without resetting the filters (bumpless)."""
        check(params)
        self.params = params
        self._curvature = candidate_curvatures(params.N, params.R_th)
        # The operating range is measured from the front edge of the footprint, like the TTC itself:
        # centre-path limit = chord arc length + length/2 (= R_th ahead of the bumper going straight).
        self._ranges = (candidate_ranges(params.N, params.R_th) + 0.5 * self.length
                        if params.arc_range == "R_th" else math.inf)
        self._lpf_v.cutoff = self._lpf_omega.cutoff = params.G_LPF

    def reset(self) -> None:
        self.case = 0
        self._lpf_v.reset()
        self._lpf_omega.reset()

    def step(self, points, v_res: float, omega_res: float, dt: float) -> AssistOutput:
        p = self.params
        pts = PreparedPoints(points)  # validated once for both TTC evaluations below
        kw = dict(half_width=self.half_width, omega_th=p.Omega_th, length=self.length)
        # Step 0-1 (eq. 22-23): TTC of the current motion over the whole scan.
        ttc_res = time_to_collision(pts, v_res, omega_res, **kw)
        band = 1.0 + p.hysteresis
        # Step 2: no force while the collision possibility is low.
        in_danger = ttc_res <= (p.T_th * band if self.case != 0 else p.T_th)
        arc_omega = v_res * self._curvature  # eq. 26: omega_i = v_res / r_i
        chosen, v_avo = -1, math.nan
        target_v = target_omega = 0.0
        if not in_danger:
            self.case = 0
            arc_ttc = np.full(arc_omega.shape, math.inf)
        else:
            # Step 3 (eq. 24-27): TTC of every candidate arc at the same v_res.
            arc_ttc = arcs_time_to_collision(pts, v_res, arc_omega, max_length=self._ranges, **kw)
            # Step 4, with hysteresis when coming out of Case 2.
            thr = p.T_th * band if self.case == 2 else p.T_th
            w_res = float(omega_res)
            ttcs, oms = arc_ttc.tolist(), arc_omega.tolist()
            change = [abs(w - w_res) for w in oms]
            if math.isfinite(sum(change)) and not math.isnan(sum(ttcs)):
                # on the N arcs as Python floats: the same comparisons and differences as the
                # array form below, and with finite changes (and no NaN TTC) min() and max()
                # pick what argmin and .max() pick: min keeps the first of equal changes
                safe = [i for i, t in enumerate(ttcs) if t >= thr]
                if safe:
                    # Case 1 (eq. 28-29): the safe arc closest to the current motion.
                    self.case = 1
                    chosen = min(safe, key=change.__getitem__)
                else:
                    # Case 2 (eq. 31-33): the arc with the largest TTC (ties: least change).
                    self.case = 2
                    top = max(ttcs)
                    chosen = min((i for i, t in enumerate(ttcs) if t == top), key=change.__getitem__)
                arc_ttc_chosen, omega_chosen = ttcs[chosen], oms[chosen]
            else:
                safe = arc_ttc >= thr
                change = np.abs(arc_omega - omega_res)
                if safe.any():
                    self.case = 1
                    chosen = int(np.argmin(np.where(safe, change, np.inf)))
                else:
                    self.case = 2
                    best = arc_ttc == arc_ttc.max()
                    chosen = int(np.argmin(np.where(best, change, np.inf)))
                arc_ttc_chosen, omega_chosen = float(arc_ttc[chosen]), float(arc_omega[chosen])
            if self.case == 2:
                # and the speed at which that TTC would equal T_th: eq. 31, capped at v_res
                # (inside the hysteresis band TTC_q may exceed T_th, and Case 2 must never push
                # toward more speed).
                v_avo = v_res * min(arc_ttc_chosen / p.T_th, 1.0)
                target_v = p.K_v * (v_avo - v_res)  # eq. 32
            target_omega = p.K_omega * (omega_chosen - w_res)  # eq. 29 / 33
        # Targets are saturated before the filter, so the filtered force never exceeds f_max.
        f_v = self._lpf_v.step(self._saturate(target_v), dt)
        f_omega = self._lpf_omega.step(self._saturate(target_omega), dt)
        return AssistOutput(f_v, f_omega, self.case, ttc_res, arc_omega, arc_ttc, chosen, v_avo)

    def _saturate(self, f: float) -> float:
        return max(-self.f_max, min(self.f_max, f))
