"""The simulated subject's hand on one handle axis (pure math; time is an argument).

Neuromuscular admittance (Abbink, Mulder & Boer 2012; values after van Beek et al. 2015, see
docs/subjects.md): the hand's mass ``M_h`` moves with the handle (the device carries it, see
``HapticDevice._carry_hand_mass``) and the arm pulls the handle toward the intent ``x_des``
through a spring-damper::

    (M + M_h)·ẍ = K_h·(x_des − x) − B_h·ẋ + f          (f: motor, friction, end stops)

so a force ``f`` moves the handle by ``f/K_h`` once settled (a relaxed grip yields, a stiff grip
resists).  :func:`step_response` is the closed form of that admittance for a force step (the
test reference).  ``f_h = K_h·(x_des − x) − B_h·ẋ`` is the force the arm applies.

On top of the passive admittance, :class:`ForceResponse` is the subject's *voluntary* answer to
the assist force it feels: the force the motor applies (not the handle's displacement, which
also carries the device's friction lag), seen through the reaction delay; once it exceeds the
detection threshold the hand's target moves by ``yield_gain·f/K_h`` (> 0 goes with the force,
< 0 pushes against it).
"""

from __future__ import annotations

import collections
import math

from .params import OperatorParams

__all__ = ["hand_force", "step_response", "Hand", "ForceResponse", "OperatorParams"]


def hand_force(K_h: float, B_h: float, x_des: float, x: float, v: float) -> float:
    """``K_h·(x_des − x) − B_h·ẋ`` (N).  Runs in the 1 kHz path.

    Parameters
    ----------
    K_h : float
        Arm stiffness, N/m.
    B_h : float
        Arm damping, N·s/m.
    x_des : float
        The hand's target handle position (the intent), m.
    x : float
        Handle position, m.
    v : float
        Handle velocity ẋ, m/s.

    Returns
    -------
    float
        The force the arm applies to the handle, N.
    """
    return K_h * (x_des - x) - B_h * v


def step_response(m: float, b: float, k: float, force: float, t: float) -> float:
    """Handle position (m) ``t`` s after a force step ``force`` (N) on ``m·ẍ + b·ẋ + k·x = f``
    from rest at 0: ``x = f/k·(1 − e^{−ζω t}(cos ω_d t + ζω/ω_d · sin ω_d t))`` (under-damped),
    with ``ω = √(k/m)``, ``ζ = b/(2√(km))``, ``ω_d = ω√(1 − ζ²)``; the critically and
    over-damped forms otherwise.

    Parameters
    ----------
    m : float
        Moving mass, kg (> 0).
    b : float
        Damping, N·s/m.
    k : float
        Stiffness, N/m (> 0).
    force : float
        Height of the force step, N.
    t : float
        Time since the step, s (<= 0: 0).

    Returns
    -------
    float
        Handle position, m (``force/k`` once settled).
    """
    if t <= 0.0:
        return 0.0
    w = math.sqrt(k / m)
    z = b / (2.0 * math.sqrt(k * m))
    x_inf = force / k
    if z < 1.0:
        wd = w * math.sqrt(1.0 - z * z)
        return x_inf * (1.0 - math.exp(-z * w * t) * (math.cos(wd * t) + z * w / wd * math.sin(wd * t)))
    if z == 1.0:
        return x_inf * (1.0 - math.exp(-w * t) * (1.0 + w * t))
    r1, r2 = -w * (z - math.sqrt(z * z - 1.0)), -w * (z + math.sqrt(z * z - 1.0))
    return x_inf * (1.0 + (r2 * math.exp(r1 * t) - r1 * math.exp(r2 * t)) / (r1 - r2))


class Hand:
    """Spring-damper arm of :class:`OperatorParams` (the mass is carried by the device's plant).

    Parameters
    ----------
    params : OperatorParams, optional
        The subject's parameters (``K_h`` N/m, ``B_h`` N·s/m); the defaults when None.
    """

    __slots__ = ("K_h", "B_h")

    def __init__(self, params: OperatorParams | None = None):
        p = params if params is not None else OperatorParams()
        self.K_h = p.K_h
        self.B_h = p.B_h

    def force(self, x_des: float, x: float, v: float) -> float:
        """Hand force on the handle (N): :func:`hand_force` with this arm.  Runs in the 1 kHz path.

        Parameters
        ----------
        x_des : float
            Target handle position, m.
        x : float
            Handle position, m.
        v : float
            Handle velocity, m/s.

        Returns
        -------
        float
            Force on the handle, N.
        """
        return self.K_h * (x_des - x) - self.B_h * v


class ForceResponse:
    """The subject's voluntary answer to the assist force it feels, per axis.

    ``offsets(t_ns, felt)``: ``felt`` = the assist force the motor applies on each axis now (N).
    The subject acts on what it felt ``reaction_delay`` ago; while that is above
    ``force_threshold`` the target offset is ``yield_gain·f/K_h`` (m), else 0.

    Parameters
    ----------
    params : OperatorParams
        ``reaction_delay`` (s), ``force_threshold`` (N), ``yield_gain`` (-) and ``K_h`` (N/m).
    """

    def __init__(self, params: OperatorParams):
        self.params = params
        self.delay_ns = int(round(params.reaction_delay * 1e9))
        self._felt: collections.deque = collections.deque()

    def offsets(self, t_ns: int, felt: tuple[float, float]) -> tuple[float, float]:
        """The target offsets (m) of the two handle axes at ``t_ns``, from the force felt a
        reaction delay before.

        Parameters
        ----------
        t_ns : int
            Now, ns.
        felt : tuple of float
            The assist force the motor applies now on (translational, angular) axis, N.

        Returns
        -------
        tuple of float
            (offset x1, offset x2), m; (0, 0) until a reaction delay of history is held.
        """
        p = self.params
        buf = self._felt
        buf.append((t_ns, felt))
        cutoff = t_ns - self.delay_ns
        while len(buf) > 1 and buf[1][0] <= cutoff:
            buf.popleft()
        if p.yield_gain == 0.0 or p.K_h == 0.0 or buf[0][0] > cutoff:
            return 0.0, 0.0
        f = buf[0][1]
        out = tuple(p.yield_gain * fi / p.K_h if abs(fi) >= p.force_threshold else 0.0 for fi in f)
        return out[0], out[1]
