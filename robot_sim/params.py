"""Parameters of the simulated robot (config section ``[robot]``) and its LRF (``[lrf]``).

Each parameter is declared once, here, with its unit, bounds and meaning (see
:func:`daemon.params.param`).  The names of the Table 1 parameters are the paper's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from daemon.params import ParamError, param


@dataclass(frozen=True)
class RobotParams:
    """Mobile robot specification (Masaki & Motoi 2020, Table 1) plus simulation settings."""

    V_max: float = param(
        0.45, unit="m/s", lo=0.0, lo_open=True, hi=10.0, doc="maximum translational velocity V^max (Table 1)"
    )
    V_min: float = param(
        0.0, unit="m/s", lo=-10.0, hi=10.0, doc="minimum translational velocity V^min (Table 1; 0 = no reversing)"
    )
    Omega_max: float = param(1.5, unit="rad/s", lo=-20.0, hi=20.0, doc="maximum angular velocity Omega^max (Table 1)")
    Omega_min: float = param(-1.5, unit="rad/s", lo=-20.0, hi=20.0, doc="minimum angular velocity Omega^min (Table 1)")
    dV_max: float = param(
        1.0,
        unit="m/s^2",
        lo=0.0,
        lo_open=True,
        hi=100.0,
        doc="maximum translational acceleration (and deceleration) dV^max (Table 1)",
    )
    dOmega_max: float = param(
        2.0,
        unit="rad/s^2",
        lo=0.0,
        lo_open=True,
        hi=200.0,
        doc="maximum angular acceleration (and deceleration) dOmega^max (Table 1)",
    )
    D: float = param(0.19, unit="m", lo=0.0, lo_open=True, hi=5.0, doc="half width of the mobile robot D (Table 1)")
    length: float = param(
        0.45,
        unit="m",
        lo=0.0,
        lo_open=True,
        hi=10.0,
        doc="footprint length along x, centred on the robot centre (collision only)",
    )
    motion_rate_hz: float = param(
        100.0, unit="Hz", lo=0.0, lo_open=True, hi=10000.0, doc="rate of the motion (kinematics) loop"
    )
    compiled: bool = param(
        True,
        doc="footprint clearance by the numba kernel (robot_sim/collision_numba.py) "
        "when numba imports; else (or false) the numpy one (the same answer)",
    )
    world: str = param(
        "course", doc="world file: a shipped world's name (robot_sim/worlds/NAME.toml) or a path to a .toml world file"
    )

    def validate(self) -> None:
        """Cross-field checks (the bounds of each field are checked by :func:`daemon.params.check`):
        V_min < V_max, Omega_min < Omega_max, a world is named; :class:`ParamError` otherwise."""
        if not self.V_min < self.V_max:
            raise ParamError("robot.V_min", f"must be < V_max ({self.V_max} m/s); got {self.V_min}")
        if not self.Omega_min < self.Omega_max:
            raise ParamError("robot.Omega_min", f"must be < Omega_max ({self.Omega_max} rad/s); got {self.Omega_min}")
        if not self.world.strip():
            raise ParamError("robot.world", "must not be empty")


@dataclass(frozen=True)
class LrfParams:
    """Laser range finder (a Hokuyo UTM-30LX-like 2-D scanner) and its mount on the robot."""

    fov_deg: float = param(
        270.0, unit="deg", lo=0.0, lo_open=True, hi=360.0, doc="field of view, centred on the sensor's x axis"
    )
    beams: int = param(
        1081,
        lo=1,
        hi=8192,  # hi: messages.MAX_ARRAY_LEN
        doc="number of beams, evenly spaced over the FOV including both ends",
    )
    rate_hz: float = param(40.0, unit="Hz", lo=0.0, lo_open=True, hi=1000.0, doc="scan rate")
    range_min: float = param(0.02, unit="m", lo=0.0, hi=1000.0, doc="shortest valid range; nearer returns are dropped")
    range_max: float = param(
        30.0,
        unit="m",
        lo=0.0,
        lo_open=True,
        hi=1000.0,
        doc="longest valid range; farther returns (and no return) are dropped",
    )
    noise_sigma: float = param(
        0.01, unit="m", lo=0.0, hi=10.0, doc="standard deviation of the Gaussian range noise (0 = exact)"
    )
    seed: int = param(0, lo=0, hi=2**63 - 1, doc="seed of the range-noise generator")
    mount_x: float = param(
        0.15, unit="m", lo=-10.0, hi=10.0, doc="sensor position in the robot frame, forward of the robot centre"
    )
    mount_y: float = param(
        0.0, unit="m", lo=-10.0, hi=10.0, doc="sensor position in the robot frame, left of the robot centre"
    )
    mount_yaw: float = param(
        0.0, unit="rad", lo=-math.pi, hi=math.pi, doc="sensor yaw in the robot frame (CCW positive)"
    )
    compiled: bool = param(
        True,
        doc="cast the rays with the numba kernel (robot_sim/lrf_numba.py) when "
        "numba imports; else (or false) the numpy one (bit-identical ranges)",
    )

    def validate(self) -> None:
        """Cross-field check: range_min < range_max; :class:`ParamError` otherwise."""
        if not self.range_min < self.range_max:
            raise ParamError("lrf.range_min", f"must be < range_max ({self.range_max} m); got {self.range_min}")
