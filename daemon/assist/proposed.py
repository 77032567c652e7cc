"""The proposed force assist (paper Fig. 6, eq. 22-33): Cases 0 / 1 / 2 with an LPF.

Interpretations of the paper (all in docs/interpretation.md):

* Angular force in curvature terms: f_omega = K_omega * LPF(omega_p - omega_res) instead of
  K_omega * LPF(r_p - r_res) (eq. 29, 33).  The radius form is singular when the robot goes
  straight and pushes the handle the wrong way in a left turn; the angular-velocity form
  always pushes toward the chosen arc and stays bounded.
* Gains in newtons (the paper's K_v = 3.0e6 is in its own device units), derived from the
  device's stroke, the velocity mapping of eq. 7-8 and a relaxed human arm's stiffness.
* The LPF filters the force target (K * error), not the error: identical for constant gains,
  but a gain changed at run time then reaches the hand through the filter, without a step.
  When the case returns to 0 the target is 0 and the force decays through the filter.
* One horizon: the current motion (Step 1) and every candidate arc (Step 3) are judged by the
  same TTC over the whole scan.  R_th keeps its role of eq. 25: it shapes the arcs (radius
  R_th / (2 sin theta_i)).  An arc is safe when its TTC reaches the threshold AND exceeds
  TTC_res, so the chosen arc is never the motion that triggered the assist.
* Hysteresis against chatter: entering the assist needs TTC_res <= T_th, leaving it needs
  TTC_res > (1 + hysteresis) * T_th; while in Case 2 an arc must reach (1 + hysteresis) * T_th
  to count as safe again.  Eq. 31 aims at (1 + hysteresis) T_th, the TTC at which the assist
  releases, so that v_avo < v_res in every Case 2 step, inside the band too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from daemon.params import ParamError, check, param

from .lpf import FirstOrderLowPass
from .output import AssistOutput
from . import ttc
from .tracking import TrackerParams
from .ttc_moving import MovingObstacles


@dataclass(frozen=True)
class ProposedParams:
    """Table 2 of the paper (gains re-derived in newtons, see docs/interpretation.md)."""

    Omega_th: float = param(
        0.01, unit="rad/s", lo=0.0, lo_open=True, doc="straight-motion threshold on |omega| (Fig. 5, Step 1-1)"
    )
    K_v: float = param(
        7.5,
        unit="N/(m/s)",
        lo=0.0,
        doc="translational force gain (eq. 32): a relaxed arm (135 N/m) yields half the asked speed change through eq. 7; paper 3.0e6 in device units",
    )
    K_omega: float = param(
        2.25,
        unit="N/(rad/s)",
        lo=0.0,
        doc="angular force gain (eq. 29, 33) on omega_p - omega_res: a relaxed arm (135 N/m) yields half the asked change through eq. 8",
    )
    R_th: float = param(
        0.7,
        unit="m",
        lo=0.0,
        lo_open=True,
        doc="operating range: chord length of the candidate arcs, r_i = R_th / (2 sin theta_i) (eq. 25)",
    )
    N: int = param(
        21, unit="", lo=3, hi=1001, doc="number of candidate arcs (eq. 24); odd so that the straight line is one"
    )
    T_th: float = param(
        10.0, unit="s", lo=0.0, lo_open=True, doc="time threshold for safe operation (Fig. 6, Step 2 and 4)"
    )
    G_LPF: float = param(1.0, unit="rad/s", lo=0.0, lo_open=True, doc="cut-off of the force low-pass filter (eq. 30)")
    hysteresis: float = param(
        0.1, unit="", lo=0.0, hi=1.0, doc="relative band above T_th before a case is left (anti-chatter)"
    )
    moving_obstacles: bool = param(
        False,
        doc="predict tracked moving obstacles ([tracking], docs/moving.md): each TTC is the smaller of the paper's over the scan and the movers' at constant velocity; false is the paper",
    )
    compiled: bool = param(
        True,
        doc="evaluate the TTC with the numba kernel (daemon/assist/ttc_numba.py) when numba imports; else (or false) the numpy one",
    )

    def validate(self) -> None:
        """Raise :class:`daemon.params.ParamError` naming N when N is even."""
        if self.N % 2 == 0:
            raise ParamError("N", f"must be odd so that the straight line is a candidate; got {self.N}")


def candidate_angles(n: int) -> np.ndarray:
    """Chord angles of the candidate arcs (eq. 24).

    Parameters
    ----------
    n : int
        Number N of candidate arcs (odd: theta = 0 is one of them).

    Returns
    -------
    numpy.ndarray, shape (N,)
        theta_i = pi i / (N - 1) - pi / 2, rad, from -pi/2 (right) to pi/2 (left).
    """
    return math.pi * np.arange(n) / (n - 1) - 0.5 * math.pi  # eq. 24


def candidate_curvatures(n: int, r_th: float) -> np.ndarray:
    """Curvatures 1 / r_i of the candidate arcs (eq. 25 inverted, no 1/0 for the straight one).

    Parameters
    ----------
    n : int
        Number N of candidate arcs.
    r_th : float
        Operating range R_th, m: the chord length of every arc.

    Returns
    -------
    numpy.ndarray, shape (N,)
        1 / r_i = 2 sin(theta_i) / R_th, 1/m (positive: left).
    """
    return 2.0 * np.sin(candidate_angles(n)) / r_th  # eq. 25: r_i = R_th / (2 sin theta_i)


def candidate_ranges(n: int, r_th: float) -> np.ndarray:
    """Centre-path length from the robot to the end of each arc's chord of length R_th
    (where Fig. 7 draws the arcs; the assist judges them over the whole scan).

    Parameters
    ----------
    n : int
        Number N of candidate arcs.
    r_th : float
        Operating range R_th, m.

    Returns
    -------
    numpy.ndarray, shape (N,)
        R_th theta_i / sin(theta_i), m (R_th for the straight line).
    """
    theta = candidate_angles(n)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(theta == 0.0, 1.0, theta / np.sin(theta))
    return r_th * ratio


def choose_arc(
    arc_ttc: np.ndarray, arc_omega: np.ndarray, omega_res: float, threshold: float, ttc_res: float
) -> tuple[int, int]:
    """Pick the case and the arc (Fig. 6, Step 4-5).

    Parameters
    ----------
    arc_ttc : numpy.ndarray, shape (N,)
        TTC of every candidate arc, s.
    arc_omega : numpy.ndarray, shape (N,)
        Angular velocity of every candidate arc, rad/s.
    omega_res : float
        Angular velocity of the current motion, rad/s.
    threshold : float
        TTC an arc needs to count as safe, s.
    ttc_res : float
        TTC of the current motion, s: a safe arc must also do better than it.

    Returns
    -------
    case : int
        1 when some arc is safe, TTC_i >= threshold and TTC_i > ttc_res (eq. 28-29), else 2
        (eq. 31-33).
    chosen : int
        Case 1: p, the safe arc with the least change |omega_i - omega_res| (first on ties);
        Case 2: q, the arc with the largest TTC (ties: least change, then first).
    """
    change = np.abs(arc_omega - omega_res)
    safe = (arc_ttc >= threshold) & (arc_ttc > ttc_res)  # Step 4
    if safe.any():
        return 1, int(np.where(safe, change, math.inf).argmin())
    best = arc_ttc == arc_ttc.max()
    return 2, int(np.where(best, change, math.inf).argmin())


def _compiled_ttc():
    """The numba TTC (:mod:`daemon.assist.ttc_numba`) when numba imports, else :mod:`daemon.assist.ttc`.

    Imported here, not at the top: numba's import costs ~0.7 s that a process which never builds
    a compiled law (the CLI, the config loader) should not pay.

    Returns
    -------
    module
        A module with ``time_to_collision`` and ``arcs_time_to_collision``.
    """
    from . import ttc_numba

    return ttc_numba if ttc_numba.available() else ttc


class ProposedAssist:
    """The proposed assist, stateful (case and filters): call :meth:`step` once per scan.

    Parameters
    ----------
    half_width : float, optional
        Half width D of the robot, m (Table 1).
    length : float, optional
        Footprint length along x, m, centred on the robot centre.
    f_max : float, optional
        Device force limit, N, applied to both force targets before the filter.
    tracking : TrackerParams, optional
        The tracker's parameters when ``moving_obstacles`` is on.
    **params
        :class:`ProposedParams` fields.
    """

    def __init__(
        self,
        *,
        half_width: float = 0.19,
        length: float = 0.0,
        f_max: float = math.inf,
        tracking: TrackerParams | None = None,
        **params,
    ):
        self.tracking = tracking or TrackerParams()
        self.moving: MovingObstacles | None = None  # the tracker while moving_obstacles is on
        self.half_width = float(half_width)
        self.length = float(length)
        self.f_max = float(f_max)
        self.params = ProposedParams(**params)
        self._lpf_v = FirstOrderLowPass(self.params.G_LPF)
        self._lpf_omega = FirstOrderLowPass(self.params.G_LPF)
        self.update_params(self.params)
        self.reset()

    def update_params(self, params: ProposedParams) -> None:
        """Change parameters at run time without resetting the filters (bumpless).

        Parameters
        ----------
        params : ProposedParams
            The new parameters; validated first (:class:`daemon.params.ParamError` names a bad one).
        """
        check(params)
        self.params = params
        self._curvature = candidate_curvatures(params.N, params.R_th)
        self._lpf_v.cutoff = self._lpf_omega.cutoff = params.G_LPF
        self._ttc = _compiled_ttc() if params.compiled else ttc
        if params.moving_obstacles != (self.moving is not None):
            self.moving = MovingObstacles(self.tracking) if params.moving_obstacles else None

    def reset(self) -> None:
        """Back to Case 0 with both filters at zero force."""
        self.case = 0
        self._lpf_v.reset()
        self._lpf_omega.reset()
        if self.moving is not None:
            self.moving.reset()

    def step(self, points, v_res: float, omega_res: float, dt: float) -> AssistOutput:
        """One scan of the proposed method (Fig. 6).

        Parameters
        ----------
        points : array_like, shape (M, 2)
            Obstacle points in the robot frame, m.
        v_res : float
            Translational velocity response of the robot, m/s (eq. 22).
        omega_res : float
            Angular velocity response, rad/s (eq. 23).
        dt : float
            Time since the previous step, s (the filters advance by it; <= 0 holds them).

        Returns
        -------
        AssistOutput
            Filtered force commands f_v, f_omega (N, within +-f_max), the case, TTC_res (s),
            the N arcs' omega_i (rad/s) and TTC_i (s), the chosen arc and v_avo (m/s, Case 2).
        """
        p = self.params
        kw = dict(half_width=self.half_width, omega_th=p.Omega_th, length=self.length)
        # Step 0 (eq. 22, eq. 23: v_set = v_res, omega_set = omega_res); eq. 26: omega_i = v_res / r_i.
        arc_omega = v_res * self._curvature
        # Step 1 (TTC_res) and Step 3 (eq. 27: TTC_i of every arc at the same v_res) in one call
        # over the whole scan: the points are checked and the footprint judged once.
        # moving_obstacles: the same TTC over the scan, plus the tracked movers (docs/moving.md)
        ttc_of = self._ttc if self.moving is None else self.moving.scene(points, v_res, omega_res, dt, self._ttc)
        ttcs = ttc_of.arcs_time_to_collision(points, v_res, np.concatenate(([omega_res], arc_omega)), **kw)
        ttc_res = float(ttcs[0])
        band = 1.0 + p.hysteresis
        in_danger = ttc_res <= (p.T_th * band if self.case != 0 else p.T_th)  # Step 2
        # An arc counts as safe from T_th, or from (1 + hysteresis) T_th while in Case 2.
        threshold = p.T_th * band if self.case == 2 else p.T_th
        arc_ttc = np.full(arc_omega.shape, math.inf)  # Case 0 reports no arc
        chosen, v_avo, target_omega = -1, math.nan, 0.0
        target_v = 0.0  # eq. 28 (Case 1) and Step 2's no force (Case 0)
        if not in_danger:
            self.case = 0
        else:
            arc_ttc = ttcs[1:]
            self.case, chosen = choose_arc(arc_ttc, arc_omega, omega_res, threshold, ttc_res)  # Step 4
            if self.case == 2:
                # eq. 31, aiming at the TTC where the assist releases, (1 + hysteresis) T_th: no arc
                # is safe, so TTC_q <= TTC_res or TTC_q < threshold, both at most that TTC, and
                # v_avo < v_res (Case 2 always slows down, also inside the hysteresis band)
                v_avo = v_res * arc_ttc[chosen] / (p.T_th * band)
                target_v = p.K_v * (v_avo - v_res)  # eq. 32
            target_omega = p.K_omega * (arc_omega[chosen] - omega_res)  # eq. 29, eq. 33
        # Targets are saturated before the filter, so the filtered force never exceeds f_max.
        f_v = self._lpf_v.step(self._saturate(target_v), dt)  # eq. 30: g_LPF(s) of eq. 32
        f_omega = self._lpf_omega.step(self._saturate(target_omega), dt)  # eq. 30: g_LPF(s) of eq. 29, 33
        tracks = self.moving.rows() if self.moving is not None else np.zeros((0, 6))
        return AssistOutput(f_v, f_omega, self.case, ttc_res, arc_omega, arc_ttc, chosen, float(v_avo), tracks)

    def _saturate(self, f: float) -> float:
        return max(-self.f_max, min(self.f_max, float(f)))
