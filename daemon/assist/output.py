"""The result of one assist step, common to every method."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

_EMPTY = np.zeros(0)


@dataclass(frozen=True)
class AssistOutput:
    """Force commands for the device and what led to them.

    f_v, f_omega: N, saturated at the device limit; positive pushes the handle toward more
    forward speed / more left turn.  case: 0 (no assist), 1 (angular only), 2 (both; the
    conventional method reports 2 whenever it pushes).  ttc: TTC of the current motion (s).
    """

    f_v: float = 0.0
    f_omega: float = 0.0
    case: int = 0
    ttc: float = math.inf
    arc_omega: np.ndarray = field(default_factory=lambda: _EMPTY)
    arc_ttc: np.ndarray = field(default_factory=lambda: _EMPTY)
    chosen: int = -1
    v_avo: float = math.nan
