"""What every assist law returns (:class:`AssistOutput`) and the interface it implements
(:class:`AssistLaw`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

_EMPTY = np.zeros(0)
_NO_TRACKS = np.zeros((0, 6))


@dataclass(frozen=True)
class AssistOutput:
    """Force commands for the device and what led to them.

    Parameters
    ----------
    f_v, f_omega : float
        Force commands, N, saturated at the device limit; positive pushes the handle toward
        more forward speed / more left turn.
    case : int
        0 (no assist), 1 (angular only), 2 (both; the conventional method reports 2 whenever
        it pushes).
    ttc : float
        TTC of the current motion, s.
    arc_omega : numpy.ndarray, shape (N,)
        Angular velocities of the candidate arcs, rad/s (proposed method; else empty).
    arc_ttc : numpy.ndarray, shape (N,)
        TTC of the candidate arcs, s (``inf`` where not evaluated).
    chosen : int
        Index of the chosen arc, -1 when none.
    v_avo : float
        Case 2 avoidance speed of eq. 31, m/s (NaN otherwise).
    tracks : numpy.ndarray, shape (T, 6)
        The tracked obstacles the step predicted (rows x, y, vx, vy, radius m, mover 1/0; robot
        frame; m, m/s), empty unless the proposed law's ``moving_obstacles`` is on.
    """

    f_v: float = 0.0
    f_omega: float = 0.0
    case: int = 0
    ttc: float = math.inf
    arc_omega: np.ndarray = field(default_factory=lambda: _EMPTY)
    arc_ttc: np.ndarray = field(default_factory=lambda: _EMPTY)
    chosen: int = -1
    v_avo: float = math.nan
    tracks: np.ndarray = field(default_factory=lambda: _NO_TRACKS)


class AssistLaw(Protocol):
    """The interface of the proposed, conventional and no-assist laws."""

    case: int

    def step(self, points: np.ndarray, v: float, omega: float, dt: float) -> AssistOutput:
        """One scan.

        Parameters
        ----------
        points : numpy.ndarray, shape (M, 2)
            Obstacle points in the robot frame, m.
        v : float
            Translational velocity the law works on, m/s.
        omega : float
            Angular velocity, rad/s.
        dt : float
            Time since the previous step, s.

        Returns
        -------
        AssistOutput
        """
        ...

    def reset(self) -> None:
        """Forget the case and the filters' state (force back to zero)."""
        ...

    def update_params(self, params: Any) -> None:
        """Apply new parameters, keeping the filters (bumpless).

        Parameters
        ----------
        params : dataclass
            The law's own parameters (:class:`ProposedParams`, :class:`ConventionalParams`).
        """
        ...
