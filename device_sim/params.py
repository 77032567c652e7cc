"""Parameters of the simulated control device (``[device]``) and operator hand (``[operator]``).

The paper (Masaki & Motoi 2020, section II-C/D) uses two linear motors as the control device but
gives none of their parameters.  The defaults below are plausible values for a small
voice-coil / linear-motor haptic handle (≈ 0.5 kg moving mass, ±50 mm stroke, a few newtons of
continuous force) controlled at 1 kHz with observer cut-offs of a few hundred rad/s.  Every
value is declared exactly once here; ``config.toml`` mirrors these sections.

Sign conventions used throughout :mod:`device_sim`:

* axis position ``x`` is positive away from the centre in the "+" direction; axis 1 forward
  (→ +v), axis 2 left (→ +ω, counter-clockwise turn);
* plant: ``M·ẍ = K_t·I + f_h − f_fric(ẋ)``, with ``f_h`` the force the operator's hand applies
  to the handle (positive = pushes toward +x);
* observers use the Ohnishi convention ``M·ẍ = K_t·I − f_ext`` so ``f_ext = −f_h`` and the
  operator-force estimate is ``−f̂_ext``;
* a positive force command ``f_cmd`` makes the device push the hand toward +x (the hand has to
  push back with ``f_h = −f_cmd`` to hold the handle), i.e. it nudges the operator toward a
  larger ``v`` (axis 1) or a left turn (axis 2).  An assist that must slow the robot down is a
  negative ``f_cmd`` on axis 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from daemon.params import ParamError, param

__all__ = ["DeviceParams", "OperatorParams"]


@dataclass(frozen=True)
class DeviceParams:
    """One linear-motor axis of the control device (both axes share these values), ``[device]``."""

    rate_hz: float = param(
        1000.0,
        unit="Hz",
        lo=100.0,
        hi=20000.0,
        doc="nominal control rate; the paper's device runs a 1 kHz loop. Also the plant's "
        "largest integration sub-step (1/rate_hz)",
    )
    # --- plant (the simulated truth) -------------------------------------------------------
    M: float = param(
        0.55,
        unit="kg",
        lo=0.0,
        lo_open=True,
        hi=50.0,
        doc="true moving mass of slider + handle; a small linear-motor handle weighs ~0.5 kg "
        "(10 % above M_n so the observers are exercised with a model error)",
    )
    M_n: float = param(
        0.5,
        unit="kg",
        lo=0.0,
        lo_open=True,
        hi=50.0,
        doc="nominal mass used by DOB/RFOB/current reference; the identified value",
    )
    K_t: float = param(
        8.0,
        unit="N/A",
        lo=0.0,
        lo_open=True,
        hi=1000.0,
        doc="true thrust (force) constant; typical for a small moving-coil linear motor",
    )
    K_tn: float = param(
        8.0,
        unit="N/A",
        lo=0.0,
        lo_open=True,
        hi=1000.0,
        doc="nominal thrust constant used by the controller; a K_t error scales the RFOB "
        "estimate by K_tn/K_t at steady state, so it is taken equal to K_t by default",
    )
    coulomb_friction: float = param(
        0.3,
        unit="N",
        lo=0.0,
        hi=100.0,
        doc="Coulomb friction of the linear guide (true plant), smoothed as F_c·tanh(v/v_eps)",
    )
    viscous_friction: float = param(
        2.0, unit="N*s/m", lo=0.0, hi=1000.0, doc="viscous friction of guide and back-EMF (true plant)"
    )
    friction_v_eps: float = param(
        0.002,
        unit="m/s",
        lo=0.0,
        lo_open=True,
        hi=1.0,
        doc="velocity below which plant Coulomb friction is smoothed (tanh), so it is defined "
        "at v = 0 and the explicit integration stays stable",
    )
    L_max: float = param(
        0.05,
        unit="m",
        lo=0.0,
        lo_open=True,
        hi=1.0,
        doc="stroke half-length: end stops at ±L_max and the L^max of eq. 7-8 (full command)",
    )
    end_stop_stiffness: float = param(
        3.0e4,
        unit="N/m",
        lo=0.0,
        lo_open=True,
        hi=1.0e7,
        doc="stiffness of the rubber end-stop pads (spring-damper contact, push only); 20 N penetrates < 1 mm",
    )
    end_stop_damping: float = param(
        60.0,
        unit="N*s/m",
        lo=0.0,
        hi=1.0e5,
        doc="damping of the end-stop pads (active only while penetrating, never pulls)",
    )
    encoder_resolution: float = param(
        1.0e-6,
        unit="m",
        lo=0.0,
        lo_open=True,
        hi=1.0e-3,
        doc="linear encoder resolution; 1 µm is a common optical linear scale",
    )
    # --- observers and controller (the design) --------------------------------------------
    g_vel: float = param(
        600.0,
        unit="rad/s",
        lo=0.0,
        lo_open=True,
        doc="cut-off of the pseudo-derivative g·s/(s+g) that gives the velocity; above the "
        "observer cut-offs so the observers see an almost unfiltered velocity",
    )
    g_dob: float = param(
        300.0,
        unit="rad/s",
        lo=0.0,
        lo_open=True,
        doc="DOB cut-off (Ohnishi 1996); a few hundred rad/s at 1 kHz keeps g·dt ≈ 0.3",
    )
    g_rfob: float = param(
        300.0,
        unit="rad/s",
        lo=0.0,
        lo_open=True,
        doc="RFOB cut-off (Murakami 1993); bandwidth of the operator-force estimate",
    )
    K_f: float = param(
        2.0,
        unit="1/kg",
        lo=0.0,
        lo_open=True,
        hi=100.0,
        doc="force gain of eq. 9-10 (m/s^2 per N). K_f = 1/M_n: the hand feels the mass M_n "
        "and, with g_rfob = g_dob, the loop is stable against any hand or end-stop stiffness. "
        "Linearised at 1 kHz, K_f·M_n > ~1.2 loses stability against 3e4 N/m contact "
        "(friction masks it up to ~1.5 in simulation; K_f = 4 diverges with a 1e4 N/m grip)",
    )
    B_v: float = param(
        4.0,
        unit="N*s/m",
        lo=0.0,
        hi=1000.0,
        doc="virtual damping, an addition to eq. 9-10: x_ref'' -= B_v·x'/M_n; the hand feels "
        "B_v/(K_f·M_n) = 4 N*s/m. Damps hand-handle ringing (decay (K_f·B_h + B_v/M_n)/2 = "
        "9 1/s) and stops a released handle (time constant M_n/B_v = 0.125 s)",
    )
    fric_comp_coulomb: float = param(
        0.3, unit="N", lo=0.0, hi=100.0, doc="Coulomb friction model subtracted inside the RFOB (identified value)"
    )
    fric_comp_viscous: float = param(
        2.0, unit="N*s/m", lo=0.0, hi=1000.0, doc="viscous friction model subtracted inside the RFOB (identified value)"
    )
    fric_comp_v_eps: float = param(
        0.002,
        unit="m/s",
        lo=0.0,
        lo_open=True,
        hi=1.0,
        doc="smoothing velocity of the RFOB Coulomb model F_c·tanh(v/v_eps), identified equal "
        "to the plant's; at mm/s speeds a 2.5x wider model already biases the RFOB by ~5 %",
    )
    f_max: float = param(
        5.0,
        unit="N",
        lo=0.0,
        lo_open=True,
        hi=1000.0,
        doc="limit of the assist force command |f_cmd| (every force command is saturated here); "
        "well above the conventional method's ~2.5 N per obstacle",
    )
    I_max: float = param(
        2.5,
        unit="A",
        lo=0.0,
        lo_open=True,
        hi=100.0,
        doc="current limit of the amplifier; K_t·I_max = 20 N leaves headroom over f_max for "
        "friction and inertia compensation",
    )
    ramp_s: float = param(
        0.05,
        unit="s",
        lo=0.0,
        hi=10.0,
        doc="after activate() the force command is faded in linearly over this time so the "
        "operator feels no step (0 disables the fade)",
    )
    compiled: bool = param(
        True,
        doc="run the 1 kHz tick with the numba kernel (device_sim/device_numba.py) when numba imports; "
        "else (or false) the readable components (the same arithmetic)",
    )

    def validate(self) -> None:
        """Cross-field checks: the motor covers f_max, the plant model is stable at 1/rate_hz."""
        h = 1.0 / self.rate_hz
        if self.K_t * self.I_max < self.f_max:
            raise ParamError(
                "device.I_max", f"K_t*I_max = {self.K_t * self.I_max:g} N cannot produce f_max = {self.f_max:g} N"
            )
        # Semi-implicit Euler of the plant: end-stop oscillation ω·h must stay well below 2.
        w_stop = math.sqrt(self.end_stop_stiffness / self.M)
        if w_stop * h > 1.0:
            raise ParamError(
                "device.end_stop_stiffness",
                f"sqrt(k/M)/rate_hz = {w_stop * h:.3g} > 1: the simulated end stop is too stiff "
                "for the integration step",
            )
        # ... and the steepest damping (smoothed Coulomb slope + viscous + pad) c·h/M < 1.
        c = self.coulomb_friction / self.friction_v_eps + self.viscous_friction + self.end_stop_damping
        if c * h / self.M > 1.0:
            raise ParamError(
                "device.friction_v_eps",
                f"friction slope·h/M = {c * h / self.M:.3g} > 1: Coulomb smoothing too sharp for the integration step",
            )
        nyquist = math.pi * self.rate_hz
        for name in ("g_vel", "g_dob", "g_rfob"):
            if getattr(self, name) > nyquist:
                raise ParamError(
                    f"device.{name}",
                    f"{getattr(self, name):g} rad/s is above the Nyquist rate π·rate_hz = {nyquist:.4g}",
                )


@dataclass(frozen=True)
class OperatorParams:
    """The simulated subject, ``[operator]`` (device_sim.subject; ranges and sources in
    docs/subjects.md).

    Hand: a mass-damper-spring admittance ``M_h·ẍ = K_h·(x_des − x) − B_h·ẋ + f`` between the
    intent ``x_des`` and the handle (the hand's mass moves with the handle), so a force ``f``
    moves the handle by ``f/K_h`` at rest.  Eyes: the robot's forward camera on a monitor.
    """

    M_h: float = param(
        0.0,
        unit="kg",
        lo=0.0,
        hi=5.0,
        doc="hand/arm mass moving with the handle (van Beek et al. 2015: 0.554 kg; the "
        "simulated subjects draw 0.45-0.65; 0 = a massless grip)",
    )
    K_h: float = param(
        250.0,
        unit="N/m",
        lo=0.0,
        hi=1.0e5,
        doc="hand/arm stiffness: relaxed ~100-150, stiff grip ~400 N/m, so the 5 N assist moves "
        "the handle 12-50 mm at rest",
    )
    B_h: float = param(8.0, unit="N*s/m", lo=0.0, hi=100.0, doc="hand/arm damping, 5-15 N*s/m")
    intent: str = param(
        "course",
        choices=("course", "hold"),
        doc="what the simulated subject wants: drive the course by what the camera shows, or hold "
        "the handles at hold_v / hold_omega",
    )
    speed: float = param(
        0.3, unit="m/s", lo=0.0, hi=10.0, doc="preferred translational speed where the way looks clear"
    )
    loop: bool = param(True, doc="after the finish, drive the course again (false: stop at the finish)")
    hold_v: float = param(0.0, unit="m/s", lo=-10.0, hi=10.0, doc="intent = hold: the velocity the hand asks for")
    hold_omega: float = param(
        0.0, unit="rad/s", lo=-10.0, hi=10.0, doc="intent = hold: the angular velocity the hand asks for"
    )
    fov_deg: float = param(75.0, unit="deg", lo=10.0, hi=180.0, doc="horizontal field of view of the robot's camera")
    view_range: float = param(
        4.0, unit="m", lo=0.5, hi=30.0, doc="farthest distance the subject can judge on the monitor"
    )
    video_latency: float = param(0.15, unit="s", lo=0.0, hi=2.0, doc="camera to monitor delay")
    dist_bias: float = param(
        0.0,
        unit="-",
        lo=-0.5,
        hi=0.5,
        doc="distance judgement bias, a fraction of the distance (< 0: things look nearer)",
    )
    dist_noise: float = param(
        0.15, unit="-", lo=0.0, hi=0.5, doc="distance judgement noise (standard deviation), a fraction of the distance"
    )
    reaction_delay: float = param(0.3, unit="s", lo=0.0, hi=2.0, doc="from seeing a frame to acting on it")
    surprise_delay: float = param(
        1.0, unit="s", lo=0.0, hi=3.0, doc="reaction delay when something appears close and unexpected"
    )
    correction_period: float = param(
        0.4, unit="s", lo=0.05, hi=2.0, doc="intermittent control: the subject revises its intent this often"
    )
    preview: float = param(
        1.5, unit="m", lo=0.2, hi=5.0, doc="how far along the course's centreline the subject thinks ahead"
    )
    margin: float = param(
        0.1, unit="m", lo=0.0, hi=1.0, doc="room the subject wants beside the robot when picking a gap"
    )
    narrow_width: float = param(
        1.2, unit="m", lo=0.4, hi=5.0, doc="a passage narrower than this looks narrow: the subject slows down"
    )
    steer_gain: float = param(
        1.5, unit="1/s", lo=0.1, hi=10.0, doc="turn rate asked per radian of heading error toward the chosen gap"
    )
    panic_dist: float = param(
        0.3, unit="m", lo=0.0, hi=2.0, doc="judged free distance ahead below which the subject pulls back; 0 = never"
    )
    back_speed: float = param(0.1, unit="m/s", lo=0.0, hi=1.0, doc="speed the subject asks for when pulling back")
    back_time: float = param(0.8, unit="s", lo=0.0, hi=10.0, doc="how long the subject keeps pulling back once scared")
    force_threshold: float = param(0.5, unit="N", lo=0.0, hi=20.0, doc="assist force the subject notices")
    yield_gain: float = param(
        0.0,
        unit="-",
        lo=-1.0,
        hi=2.0,
        doc="voluntary response to a noticed assist force: the hand's target moves by yield_gain·f/K_h "
        "(> 0 goes with the force, < 0 resists it; 0 = passive hand)",
    )
    seed: int = param(0, unit="-", lo=0, hi=2**31 - 1, doc="seed of the subject's perception noise")
