"""The simulated operator's hand on one handle axis (stands in for the paper's subjects).

``f_h = K_h·(x_des − x) − B_h·ẋ``: the operator's intent sets ``x_des``; the grip is a
spring-damper, so a force assist ``f`` moves the handle by about ``f/K_h`` and a stiff grip
resists it.  ``f_h`` is the force the hand applies to the handle (positive toward +x).
"""

from __future__ import annotations

from .params import OperatorParams

__all__ = ["hand_force", "Hand", "OperatorParams"]


def hand_force(K_h: float, B_h: float, x_des: float, x: float, v: float) -> float:
    """``K_h·(x_des − x) − B_h·ẋ`` (N).  Runs in the 1 kHz path."""
    return K_h * (x_des - x) - B_h * v


class Hand:
    """Spring-damper hand with :class:`OperatorParams` (same for both axes)."""

    __slots__ = ("K_h", "B_h")

    def __init__(self, params: OperatorParams | None = None):
        p = params if params is not None else OperatorParams()
        self.K_h = p.K_h
        self.B_h = p.B_h

    def force(self, x_des: float, x: float, v: float) -> float:
        """Hand force on the handle (N).  Runs in the 1 kHz path."""
        return self.K_h * (x_des - x) - self.B_h * v
