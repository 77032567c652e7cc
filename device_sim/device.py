"""The two-axis haptic control device: plant + encoder + DOB + RFOB + force controller.

Axis 1 → translational velocity (eq. 7, force command f_v), axis 2 → angular velocity
(eq. 8, force command f_ω).  One :meth:`HapticDevice.step` is one control tick:

1. the world advances by ``dt`` with the current computed at the previous tick (held) and the
   operator's hand pulling toward ``x_des``;
2. the encoders are read, the pseudo-derivative gives the velocities;
3. DOB and RFOB update with the current that acted over the interval;
4. force control (eq. 9-10 + virtual damping) gives ``ẍ_ref``; acceleration control
   ``I = (M_n·ẍ_ref + f̂_dis)/K_tn``, saturated at ±I_max, is the current for the next interval;
5. eq. 7-8 give the velocity commands from the measured positions.

Lifecycle: :meth:`configure` resets plant and estimators, seeding them from the first encoder
measurement (motor off); :meth:`activate` starts force control without a bump and fades the
force command in over ``ramp_s``;
:meth:`deactivate` switches the motor current off (zero force) at once.  While inactive the
plant, encoders, velocity filters and observers keep running (the operator can still move the
handle and its position/velocity/force estimates stay valid) but no current flows.  The
velocity commands are always computed; whoever publishes them gates on ``active``.

Steps 1-4 run either on the readable component objects (:class:`DeviceAxis`) or, with
``[device] compiled`` (the default) where numba imports, as one compiled call for both axes
(:func:`device_sim.device_numba.tick`, the same arithmetic on the same state, bit-identical).

Time is always an argument (``dt``); nothing here reads a clock.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import numpy as np

from daemon.params import ParamError, check

from .force_control import ForceController
from .hand import Hand
from .observers import DisturbanceObserver, ReactionForceObserver
from .params import DeviceParams, OperatorParams
from .plant import Encoder, LinearMotorAxis, PseudoDerivative
from .velocity_command import VelocityCommandGenerator

__all__ = ["DeviceAxis", "DeviceOutput", "HapticDevice"]


def _check_coupled(p: DeviceParams, o: OperatorParams) -> None:
    """The simulated plant with the hand attached must stay stable at the 1/rate_hz sub-step."""
    h = 1.0 / p.rate_hz
    w = math.sqrt((p.end_stop_stiffness + o.K_h) / p.M)
    if w * h > 1.0:
        raise ParamError(
            "operator.K_h",
            f"sqrt((k_stop + K_h)/M)/rate_hz = {w * h:.3g} > 1: hand too stiff for the plant's integration step",
        )
    c = p.coulomb_friction / p.friction_v_eps + p.viscous_friction + p.end_stop_damping + o.B_h
    if c * h / p.M > 1.0:
        raise ParamError(
            "operator.B_h",
            f"damping·h/M = {c * h / p.M:.3g} > 1: hand damping too high for the plant's integration step",
        )


def _compiled():
    """:mod:`device_sim.device_numba` when numba imports, else None (the readable components run).

    Imported here, not at the top: numba's import costs ~0.4 s that a process which never builds
    a compiled device should not pay.
    """
    from . import device_numba

    return device_numba if device_numba.available() else None


class DeviceOutput(NamedTuple):
    """What one tick of the device reports (SI units)."""

    x1: float  #: measured (encoder) position of axis 1, m
    x2: float  #: measured position of axis 2, m
    dx1: float  #: pseudo-derivative velocity of axis 1, m/s
    dx2: float  #: velocity of axis 2, m/s
    f_hand1: float  #: true hand force on axis 1 (simulation truth), N
    f_hand2: float  #: true hand force on axis 2, N
    f_op_hat1: float  #: RFOB operator-force estimate −f̂_ext of axis 1, N
    f_op_hat2: float  #: operator-force estimate of axis 2, N
    f_cmd1: float  #: force command actually applied on axis 1 (saturated, faded in), N
    f_cmd2: float  #: force command actually applied on axis 2, N
    v_cmd: float  #: eq. 7, m/s
    omega_cmd: float  #: eq. 8, rad/s
    active: bool  #: force control running (False: motor current off)


class DeviceAxis:
    """One axis of the device: plant, velocity filter, DOB, RFOB and the current driving it.

    Parameters
    ----------
    params : DeviceParams
        Plant, filter and observer parameters (shared by both axes).

    Attributes
    ----------
    plant : LinearMotorAxis
        The simulated truth of the axis (position m, velocity m/s).
    vel : PseudoDerivative
        Velocity from the measured position, ``g_vel·s/(s+g_vel)``.
    dob : DisturbanceObserver
        Disturbance estimate ``f̂_dis`` (N) for acceleration control.
    rfob : ReactionForceObserver
        External-force estimate ``f̂_ext`` (N, Ohnishi sign: ``−f_h``).
    current : float
        Current (A) computed at the last tick, held over the next interval.
    """

    __slots__ = ("plant", "vel", "dob", "rfob", "current")

    def __init__(self, params: DeviceParams):
        p = params
        self.plant = LinearMotorAxis(p)
        self.vel = PseudoDerivative(p.g_vel)
        self.dob = DisturbanceObserver(p.g_dob, p.M_n, p.K_tn)
        self.rfob = ReactionForceObserver(
            p.g_rfob, p.M_n, p.K_tn, p.fric_comp_coulomb, p.fric_comp_viscous, p.fric_comp_v_eps
        )
        self.current = 0.0

    def seed(self, x: float) -> None:
        """Seed the velocity filter at a measured position, at rest, and zero both observers'
        estimates.

        Parameters
        ----------
        x : float
            Measured position, m.
        """
        self.vel.reset(x)
        self.dob.reset()
        self.rfob.reset()

    def state(self) -> tuple[float, ...]:
        """The axis's state as one row, in the order of :data:`device_sim.device_numba.STATE`.

        Returns
        -------
        tuple of float
            Plant x (m), v (m/s); filter's measured x (m) and velocity (m/s); DOB previous
            velocity (m/s) and estimate (N); RFOB previous velocity and estimate; current (A);
            hand force (N).
        """
        pl, vel, dob, rfob = self.plant, self.vel, self.dob, self.rfob
        return (pl.x, pl.v, vel.x_prev, vel.v, dob.v_prev, dob.f_hat, rfob.v_prev, rfob.f_hat, self.current, pl.f_hand)

    def load(self, row) -> None:
        """Set the axis's state from a row of :meth:`state`'s layout (the compiled tick's result).

        Parameters
        ----------
        row : sequence of float
            As returned by :meth:`state`.
        """
        pl, vel, dob, rfob = self.plant, self.vel, self.dob, self.rfob
        pl.x, pl.v, vel.x_prev, vel.v, dob.v_prev, dob.f_hat, rfob.v_prev, rfob.f_hat, self.current, pl.f_hand = row

    def sense(self, dt: float, encoder: Encoder, x_des: float, K_h: float, B_h: float) -> tuple[float, float, float]:
        """Steps 1-3 of a tick: the world over ``dt`` s with :attr:`current` held, the encoder,
        the velocity filter and both observers.

        Parameters
        ----------
        dt : float
            Tick length, s.
        encoder : Encoder
            Quantises the true position.
        x_des : float
            Where the operator's hand wants the handle, m.
        K_h, B_h : float
            The hand's stiffness (N/m) and damping (N·s/m).

        Returns
        -------
        x : float
            Measured position, m.
        v : float
            Pseudo-derivative velocity, m/s.
        f_hand : float
            True hand force at the new state (simulation truth), N.
        """
        i = self.current
        f_hand = self.plant.advance(dt, i, x_des, K_h, B_h)
        x = encoder.measure(self.plant.x)
        v = self.vel.update(x, dt)
        self.dob.update(i, v, dt)
        self.rfob.update(i, v, dt)
        return x, v, f_hand

    def control(self, force: ForceController, f_cmd: float, v: float) -> None:
        """Step 4 of a tick: force control (eq. 9-10) realised by acceleration control.

        Parameters
        ----------
        force : ForceController
            Gains and saturations.
        f_cmd : float
            Force command (N), already saturated and faded in.
        v : float
            Velocity of this tick (m/s) from :meth:`sense`.
        """
        acc = force.acc_ref(f_cmd, self.rfob.f_hat, v)  # eq. 9-10 + virtual damping
        self.current = force.saturate_current(self.dob.current_ref(acc))


class HapticDevice:
    """Simulated two-axis linear-motor control device with force assist.

    Parameters
    ----------
    params : DeviceParams, optional
        Plant, observer and controller parameters (default: :class:`DeviceParams`).
    operator : OperatorParams, optional
        The simulated hand's grip (default: :class:`OperatorParams`).
    V_max : float
        Robot's maximum translational velocity (m/s, Table 1) used by eq. 7.
    Omega_max : float
        Robot's maximum angular velocity (rad/s, Table 1) used by eq. 8.

    Attributes
    ----------
    axes : tuple of DeviceAxis
        Axis 1 (translation, index 0) and axis 2 (rotation, index 1).
    active : bool
        Force control running; False means zero current.

    Notes
    -----
    ``V_max``/``Omega_max`` belong to the robot section of the configuration, not to
    :class:`DeviceParams`.
    """

    __slots__ = (
        "params", "operator", "_axes", "encoder", "force", "vcmd", "hand", "active", "t_active", "ramp_s", "_tick",
        "_p", "_state", "_in_state",
    )  # fmt: skip

    def __init__(
        self,
        params: DeviceParams | None = None,
        operator: OperatorParams | None = None,
        *,
        V_max: float,
        Omega_max: float,
    ):
        p = params if params is not None else DeviceParams()
        o = operator if operator is not None else OperatorParams()
        check(p, "device")
        check(o, "operator")
        _check_coupled(p, o)
        self.params = p
        self.operator = o
        self._axes = (DeviceAxis(p), DeviceAxis(p))
        self._in_state = False  # the compiled tick's state array is newer than the axes' objects
        self.encoder = Encoder(p.encoder_resolution)
        self.force = ForceController(p)
        self.vcmd = VelocityCommandGenerator(V_max, Omega_max, p.L_max)
        self.hand = Hand(o)
        self._tick: Callable[..., None] | None = None  # the compiled tick, None: the readable components
        self._p = np.zeros(0)  # its parameter row
        self._state = np.zeros((2, 0))  # its state rows of both axes
        kernel = _compiled() if p.compiled else None
        if kernel is not None:
            self._tick = kernel.tick
            self._state = np.zeros((2, len(kernel.STATE)))
        self._carry_hand_mass()
        if self._tick is not None:  # compile (or load from numba's cache) now, not in the first 1 kHz tick
            self._tick(self._p, np.zeros_like(self._state), 1.0 / p.rate_hz, False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self.ramp_s = p.ramp_s
        self.configure()

    @property
    def compiled(self) -> bool:
        """Whether :meth:`step` runs the compiled tick (:mod:`device_sim.device_numba`)."""
        return self._tick is not None

    @property
    def axes(self) -> tuple[DeviceAxis, DeviceAxis]:
        """Axis 1 (translation) and axis 2 (rotation), up to date.

        The compiled tick keeps both axes' state in one array from step to step; reading the
        axes copies it back into their objects, which are the truth again until the next step.
        """
        if self._in_state:
            for axis, row in zip(self._axes, self._state.tolist()):
                axis.load(row)
            self._in_state = False
        return self._axes

    # --- lifecycle ----------------------------------------------------------------------
    def configure(self, x1: float = 0.0, x2: float = 0.0) -> None:
        """Reset the plant and the estimators; motor off.

        Parameters
        ----------
        x1, x2 : float, optional
            Where the handles rest, m.
        """
        for axis, x in zip(self.axes, (x1, x2)):
            axis.plant.reset(x)
            axis.current = 0.0
        self.active = False
        self.t_active = 0.0
        self._seed(*self.measure())

    def measure(self) -> tuple[float, float]:
        """Current encoder readings ``(x1, x2)`` (m)."""
        x1, x2 = (self.encoder.measure(axis.plant.x) for axis in self.axes)
        return x1, x2

    def _seed(self, x1: float, x2: float) -> None:
        for axis, x in zip(self.axes, (x1, x2)):
            axis.seed(x)

    def activate(self, x1: float | None = None, x2: float | None = None) -> None:
        """Start force control bumplessly from the first measurement ``(x1, x2)`` (m).

        Given explicit encoder readings (a real device's first sample), the velocity filters
        are seeded with them at zero velocity and the observers with a zero estimate, so no
        derivative kick appears.  With ``None`` (the simulated device) the estimators have
        been tracking the encoders since :meth:`configure` (seeded there from the first
        measurement, then updated every tick with the zero current that flowed) and are kept
        as they are.  Either way the current starts from the observers' friction/inertia
        balance (≈ 0 at rest) and the force command is faded in from 0 over ``ramp_s``: the
        first active tick outputs ``f_cmd = 0``.

        Parameters
        ----------
        x1, x2 : float, optional
            First encoder readings of axis 1 and 2 (m); None keeps the tracking estimators.
        """
        if x1 is not None or x2 is not None:
            m1, m2 = self.measure()
            self._seed(m1 if x1 is None else float(x1), m2 if x2 is None else float(x2))
        for axis in self.axes:
            axis.current = 0.0
        self.t_active = 0.0
        self.active = True

    def set_operator(self, operator: OperatorParams) -> None:
        """Change the hand model at run time (validated against the plant's stability).

        Parameters
        ----------
        operator : OperatorParams
            The new grip; raises :class:`~daemon.params.ParamError` when it is out of bounds or
            too stiff for the plant's integration step.
        """
        check(operator, "operator")
        _check_coupled(self.params, operator)
        self.operator = operator
        self.hand = Hand(operator)
        self._carry_hand_mass()

    def _carry_hand_mass(self) -> None:
        """The hand's mass moves with the handle: each plant carries M + M_h."""
        for axis in self.axes:
            axis.plant.M = self.params.M + self.operator.M_h
        if self._tick is not None:
            from .device_numba import params_row

            self._p = params_row(self.axes[0], self.encoder, self.force)

    def deactivate(self) -> None:
        """Zero force at once: force command 0 and motor current 0 from now on."""
        self.active = False
        for axis in self.axes:
            axis.current = 0.0

    # --- the 1 kHz tick -------------------------------------------------------------------
    def step(self, dt: float, f_cmd_v: float, f_cmd_omega: float, x_des1: float, x_des2: float) -> DeviceOutput:
        """Advance the device by ``dt`` seconds and run one control tick (steps 1-5 of the
        module doc).  Runs in the 1 kHz path.

        Parameters
        ----------
        dt : float
            Tick length, s (finite, > 0; anything else raises ValueError).
        f_cmd_v, f_cmd_omega : float
            Assist force commands of axis 1 and 2, N (positive pushes the handle toward +x);
            saturated at ±f_max, NaN → 0.
        x_des1, x_des2 : float
            Where the operator's hand wants each handle, m.

        Returns
        -------
        DeviceOutput
            Measurements, estimates, applied forces and the eq. 7-8 velocity commands.
        """
        if not 0.0 < dt < math.inf:
            raise ValueError(f"dt must be finite and > 0, got {dt!r}")
        if self.active:
            t = self.t_active
            s = 1.0 if t >= self.ramp_s else t / self.ramp_s  # fade-in over ramp_s
            self.t_active = t + dt
            f1 = s * self.force.limit_force(f_cmd_v)
            f2 = s * self.force.limit_force(f_cmd_omega)
        else:
            f1 = f2 = 0.0
        hand = self.hand
        if self._tick is not None:  # the same tick compiled, on the same state
            st = self._state
            if not self._in_state:
                st[0], st[1] = (axis.state() for axis in self._axes)
                self._in_state = True
            # floats as at the warm-up call: an int argument would make numba compile another version
            args = (float(dt), self.active, f1, f2, float(x_des1), float(x_des2), float(hand.K_h), float(hand.B_h))
            self._tick(self._p, st, *args)
            r1, r2 = st.tolist()
            x1, v1, fh1, fr1, x2, v2, fh2, fr2 = r1[2], r1[3], r1[9], r1[7], r2[2], r2[3], r2[9], r2[7]
        else:
            a1, a2 = self._axes
            x1, v1, fh1 = a1.sense(dt, self.encoder, x_des1, hand.K_h, hand.B_h)
            x2, v2, fh2 = a2.sense(dt, self.encoder, x_des2, hand.K_h, hand.B_h)
            if self.active:
                a1.control(self.force, f1, v1)
                a2.control(self.force, f2, v2)
            fr1, fr2 = a1.rfob.f_hat, a2.rfob.f_hat
        vc, wc = self.vcmd.command(x1, x2)  # eq. 7-8 from the measured positions
        return DeviceOutput(x1, x2, v1, v2, fh1, fh2, -fr1, -fr2, f1, f2, vc, wc, self.active)

    # --- convenience ----------------------------------------------------------------------
    @property
    def true_positions(self) -> tuple[float, float]:
        """True (unquantised) handle positions (m), simulation truth."""
        return self.axes[0].plant.x, self.axes[1].plant.x

    def __repr__(self) -> str:
        (x1, x2), (i1, i2) = self.true_positions, (a.current for a in self.axes)
        return f"HapticDevice(active={self.active}, x=({x1:.4g}, {x2:.4g}) m, I=({i1:.3g}, {i2:.3g}) A)"
