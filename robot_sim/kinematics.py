"""Unicycle kinematics of the mobile robot (paper eq. 1-6) with the Table 1 limits.

One motion step, in this order:

1. saturate the commands: v to [V_min, V_max], omega to [Omega_min, Omega_max];
2. rate-limit: v and omega move toward the saturated commands by at most dV_max*dt and
   dOmega_max*dt, in both directions (a stop command decelerates at the maximum deceleration);
3. integrate the pose exactly along the arc driven at the new, constant (v, omega) for dt.

Step 3 uses the chord form of the exact solution: the robot moves a distance
``v*dt*sinc(omega*dt/2)`` in the direction ``theta + omega*dt/2``, which is exact for any omega and
tends smoothly to the straight line ``v*dt`` as omega -> 0 (a series is used when
``|omega*dt/2| < 1e-4``, where it is exact to machine precision).  Time is always an argument.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol


class Limits(Protocol):
    """What :func:`step` needs; :class:`robot_sim.params.RobotParams` provides it."""

    V_max: float
    V_min: float
    Omega_max: float
    Omega_min: float
    dV_max: float
    dOmega_max: float


class RobotState(NamedTuple):
    """Pose in the global frame Sigma_GL and current velocities.

    Attributes
    ----------
    x, y : float
        Position, m.
    theta : float
        Heading, rad, wrapped to [-pi, pi).
    v : float
        Translational velocity, m/s.
    omega : float
        Angular velocity, rad/s (CCW positive).
    """

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0
    v: float = 0.0
    omega: float = 0.0

    @property
    def pose(self) -> tuple[float, float, float]:
        """(x, y, theta): m, m, rad."""
        return self[0:3]


def wrap_angle(a: float) -> float:
    """Wrap an angle to [-pi, pi).

    Parameters
    ----------
    a : float
        Angle, rad.

    Returns
    -------
    float
        The same direction in [-pi, pi), rad.
    """
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def saturate(v_cmd: float, omega_cmd: float, limits: Limits) -> tuple[float, float]:
    """Commands clipped to [V_min, V_max] and [Omega_min, Omega_max] (Table 1).

    Parameters
    ----------
    v_cmd : float
        Translational velocity command, m/s.
    omega_cmd : float
        Angular velocity command, rad/s.
    limits : Limits
        The Table 1 limits (:class:`robot_sim.params.RobotParams`).

    Returns
    -------
    tuple of float
        ``(v, omega)`` in m/s and rad/s.
    """
    return (_clip(v_cmd, limits.V_min, limits.V_max), _clip(omega_cmd, limits.Omega_min, limits.Omega_max))


def _sinc(u: float) -> float:
    """sin(u)/u, exact to machine precision near 0."""
    if abs(u) < 1e-4:
        return 1.0 - u * u / 6.0
    return math.sin(u) / u


def integrate_arc(x: float, y: float, theta: float, v: float, omega: float, dt: float) -> tuple[float, float, float]:
    """Exact pose after driving constant (v, omega) for dt from (x, y, theta) (eq. 1-6).

    Parameters
    ----------
    x, y : float
        Start position, m.
    theta : float
        Start heading, rad.
    v : float
        Translational velocity, m/s.
    omega : float
        Angular velocity, rad/s.
    dt : float
        Duration, s.

    Returns
    -------
    tuple of float
        ``(x, y, theta)``: m, m, rad (theta wrapped to [-pi, pi)).
    """
    half = 0.5 * omega * dt
    chord = v * dt * _sinc(half)
    heading = theta + half
    return (x + chord * math.cos(heading), y + chord * math.sin(heading), wrap_angle(theta + omega * dt))


def step(state: RobotState, v_cmd: float, omega_cmd: float, dt: float, limits: Limits) -> RobotState:
    """Advance ``state`` by ``dt`` seconds under commands (v_cmd, omega_cmd); see module doc.

    Parameters
    ----------
    state : RobotState
        Pose and velocities now.
    v_cmd : float
        Translational velocity command, m/s (finite).
    omega_cmd : float
        Angular velocity command, rad/s (finite).
    dt : float
        Step, s (finite, >= 0).
    limits : Limits
        The Table 1 limits.

    Returns
    -------
    RobotState
        The state after ``dt``; ValueError for a non-finite command or dt.
    """
    if not (math.isfinite(v_cmd) and math.isfinite(omega_cmd)):
        raise ValueError(f"commands must be finite, got v_cmd={v_cmd!r}, omega_cmd={omega_cmd!r}")
    if not (math.isfinite(dt) and dt >= 0.0):
        raise ValueError(f"dt must be finite and >= 0, got {dt!r}")
    v_sat, w_sat = saturate(v_cmd, omega_cmd, limits)
    dv = limits.dV_max * dt
    dw = limits.dOmega_max * dt
    v = state.v + _clip(v_sat - state.v, -dv, dv)
    w = state.omega + _clip(w_sat - state.omega, -dw, dw)
    x, y, theta = integrate_arc(state.x, state.y, state.theta, v, w, dt)
    return RobotState(x, y, theta, v, w)


def stop_step(state: RobotState, dt: float, limits: Limits) -> RobotState:
    """One step of a safe stop: command (0, 0), i.e. decelerate at the maximum rates.

    Parameters
    ----------
    state : RobotState
        Pose and velocities now.
    dt : float
        Step, s.
    limits : Limits
        The Table 1 limits.

    Returns
    -------
    RobotState
        The state after ``dt``.
    """
    return step(state, 0.0, 0.0, dt, limits)
