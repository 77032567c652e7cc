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

Time is always an argument (``dt``); nothing here reads a clock.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from daemon.params import ParamError, check

from .force_control import ForceController
from .hand import Hand
from .observers import DisturbanceObserver, ReactionForceObserver
from .params import DeviceParams, OperatorParams
from .plant import Encoder, LinearMotorAxis, PseudoDerivative
from .velocity_command import VelocityCommandGenerator

__all__ = ["DeviceOutput", "HapticDevice"]

_exp = math.exp
_tanh = math.tanh
_tuple_new = tuple.__new__  # DeviceOutput(...) without the NamedTuple __new__ frame
# round(q) (ties to even) as a float, without the int object: for |q| < 2^51, q + 1.5·2^52 lies
# in [2^52, 2^53), where doubles are the integers, so the addition rounds q to the nearest
# integer (ties to even, M being even) and subtracting M back is exact.  Then n·r is the same
# product as round(q)·r (int n converted exactly).  Other q (huge, inf, NaN) use round() itself.
_ROUND_MAGIC = 6755399441055744.0  # 1.5 * 2**52
_ROUND_LIMIT = 2.0 ** 51


def _check_coupled(p: DeviceParams, o: OperatorParams) -> None:
    """The simulated plant with the hand attached must stay stable at the 1/rate_hz sub-step."""
    h = 1.0 / p.rate_hz
    w = math.sqrt((p.end_stop_stiffness + o.K_h) / p.M)
    if w * h > 1.0:
        raise ParamError("operator.K_h", f"sqrt((k_stop + K_h)/M)/rate_hz = {w * h:.3g} > 1: hand "
                         "too stiff for the plant's integration step")
    c = p.coulomb_friction / p.friction_v_eps + p.viscous_friction + p.end_stop_damping + o.B_h
    if c * h / p.M > 1.0:
        raise ParamError("operator.B_h", f"damping·h/M = {c * h / p.M:.3g} > 1: hand damping too "
                         "high for the plant's integration step")


class DeviceOutput(NamedTuple):
    """What one tick of the device reports (SI units)."""

    x1: float          #: measured (encoder) position of axis 1, m
    x2: float          #: measured position of axis 2, m
    dx1: float         #: pseudo-derivative velocity of axis 1, m/s
    dx2: float         #: velocity of axis 2, m/s
    f_hand1: float     #: true hand force on axis 1 (simulation truth), N
    f_hand2: float     #: true hand force on axis 2, N
    f_op_hat1: float   #: RFOB operator-force estimate −f̂_ext of axis 1, N
    f_op_hat2: float   #: operator-force estimate of axis 2, N
    f_cmd1: float      #: force command actually applied on axis 1 (saturated, faded in), N
    f_cmd2: float      #: force command actually applied on axis 2, N
    v_cmd: float       #: eq. 7, m/s
    omega_cmd: float   #: eq. 8, rad/s
    active: bool       #: force control running (False: motor current off)


class HapticDevice:
    """Simulated two-axis linear-motor control device with force assist.

    ``V_max``/``Omega_max`` are the robot's Table 1 maxima used by eq. 7-8 (they belong to the
    robot section of the configuration, not to :class:`DeviceParams`).
    """

    __slots__ = ("params", "operator", "plant1", "plant2", "encoder", "vel1", "vel2",
                 "dob1", "dob2", "rfob1", "rfob2", "force", "vcmd", "hand",
                 "active", "current1", "current2", "t_active", "ramp_s", "_K_h", "_B_h",
                 "_dt", "_consts", "_one_substep")

    def __init__(self, params: DeviceParams | None = None, operator: OperatorParams | None = None,
                 *, V_max: float, Omega_max: float):
        p = params if params is not None else DeviceParams()
        o = operator if operator is not None else OperatorParams()
        check(p, "device")
        check(o, "operator")
        _check_coupled(p, o)
        self.params = p
        self.operator = o
        self.plant1 = LinearMotorAxis(p)
        self.plant2 = LinearMotorAxis(p)
        self.encoder = Encoder(p.encoder_resolution)
        self.vel1 = PseudoDerivative(p.g_vel)
        self.vel2 = PseudoDerivative(p.g_vel)
        self.dob1 = DisturbanceObserver(p.g_dob, p.M_n, p.K_tn)
        self.dob2 = DisturbanceObserver(p.g_dob, p.M_n, p.K_tn)
        fc = (p.fric_comp_coulomb, p.fric_comp_viscous, p.fric_comp_v_eps)
        self.rfob1 = ReactionForceObserver(p.g_rfob, p.M_n, p.K_tn, *fc)
        self.rfob2 = ReactionForceObserver(p.g_rfob, p.M_n, p.K_tn, *fc)
        self.force = ForceController(p)
        self.vcmd = VelocityCommandGenerator(V_max, Omega_max, p.L_max)
        self.hand = Hand(o)
        self._K_h = o.K_h
        self._B_h = o.B_h
        self.ramp_s = p.ramp_s
        self._dt = -1.0  # dt the per-tick constants below were gathered for (see _prepare)
        self._consts = ()
        self._one_substep = False
        self.configure()

    # --- lifecycle ----------------------------------------------------------------------
    def configure(self, x1: float = 0.0, x2: float = 0.0) -> None:
        """Reset plant (handle at rest at ``x1``, ``x2``, m) and estimators; motor off."""
        self.plant1.reset(x1)
        self.plant2.reset(x2)
        self._dt = -1.0  # gather step()'s constants again
        self.active = False
        self.current1 = 0.0
        self.current2 = 0.0
        self.t_active = 0.0
        self._seed(*self.measure())

    def measure(self) -> tuple[float, float]:
        """Current encoder readings ``(x1, x2)`` (m)."""
        return self.encoder.measure(self.plant1.x), self.encoder.measure(self.plant2.x)

    def _seed(self, x1: float, x2: float) -> None:
        self.vel1.reset(x1)
        self.vel2.reset(x2)
        for obs in (self.dob1, self.dob2, self.rfob1, self.rfob2):
            obs.reset()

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
        """
        if x1 is not None or x2 is not None:
            m1, m2 = self.measure()
            self._seed(m1 if x1 is None else float(x1), m2 if x2 is None else float(x2))
        self.current1 = 0.0
        self.current2 = 0.0
        self.t_active = 0.0
        self.active = True

    def set_operator(self, operator: OperatorParams) -> None:
        """Change the hand model at run time (validated against the plant's stability)."""
        check(operator, "operator")
        _check_coupled(self.params, operator)
        self.operator = operator
        self.hand = Hand(operator)
        self._K_h = operator.K_h
        self._B_h = operator.B_h
        self._dt = -1.0  # gather step()'s constants again

    def deactivate(self) -> None:
        """Zero force at once: force command 0 and motor current 0 from now on."""
        self.active = False
        self.current1 = 0.0
        self.current2 = 0.0

    # --- the 1 kHz tick -------------------------------------------------------------------
    def step(self, dt: float, f_cmd_v: float, f_cmd_omega: float,
             x_des1: float, x_des2: float) -> DeviceOutput:
        """Advance the device by ``dt`` seconds and run one control tick.  Runs in the 1 kHz path.

        ``f_cmd_v``/``f_cmd_omega`` (N): assist force commands (positive pushes the handle
        toward +x); ``x_des1``/``x_des2`` (m): where the operator's hand wants each handle.

        This is :meth:`_step_plain` with the component methods inlined (a dozen calls per tick
        cost more than the arithmetic): the same IEEE double operations in the same order on
        the same state, read from and written back to the components, so the output and the
        state are bit-identical (tests/test_virtual_fastpaths.py).  The constants of a tick
        (filter gains ``1 − e^{−g·dt}``, the plant sub-step rule, the components' parameters)
        are gathered once per distinct dt by :meth:`_prepare`.  A dt that needs more than one
        plant sub-step takes the plain path.
        """
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        if dt != self._dt:
            self._prepare(dt)
        if not self._one_substep:
            return self._step_plain(dt, f_cmd_v, f_cmd_omega, x_des1, x_des2)
        (a_vel1, a_vel2, a_dob1, a_dob2, a_rfob1, a_rfob2,
         K_t1, F_c1, v_eps1, B1, M1, L1, k_stop1, b_stop1,
         K_t2, F_c2, v_eps2, B2, M2, L2, k_stop2, b_stop2, res,
         dob1, dob2, rfob1, rfob2,
         f_max, M_n, K_f, c, K_tn, I_max, kv, kw, V_max, W_max) = self._consts
        K_h = self._K_h
        B_h = self._B_h
        i1 = self.current1
        i2 = self.current2
        # 1. world over dt, current held from the previous tick: LinearMotorAxis.advance with
        #    one sub-step h = dt (semi-implicit Euler; end stops are push-only pads; f_dist = 0)
        p = self.plant1
        x = p.x
        v = p.v
        f = K_t1 * i1 + K_h * x_des1 + 0.0 - K_h * x - B_h * v - F_c1 * _tanh(v / v_eps1) - B1 * v
        if x > L1:
            fs = -k_stop1 * (x - L1) - b_stop1 * v
            if fs < 0.0:
                f += fs
        elif x < -L1:
            fs = -k_stop1 * (x + L1) - b_stop1 * v
            if fs > 0.0:
                f += fs
        v += dt * f / M1
        x += dt * v
        p.x = x
        p.v = v
        fh1 = K_h * (x_des1 - x) - B_h * v
        p.f_hand = fh1
        xt1 = x
        p = self.plant2
        x = p.x
        v = p.v
        f = K_t2 * i2 + K_h * x_des2 + 0.0 - K_h * x - B_h * v - F_c2 * _tanh(v / v_eps2) - B2 * v
        if x > L2:
            fs = -k_stop2 * (x - L2) - b_stop2 * v
            if fs < 0.0:
                f += fs
        elif x < -L2:
            fs = -k_stop2 * (x + L2) - b_stop2 * v
            if fs > 0.0:
                f += fs
        v += dt * f / M2
        x += dt * v
        p.x = x
        p.v = v
        fh2 = K_h * (x_des2 - x) - B_h * v
        p.f_hand = fh2
        # 2. measurement: encoder counts · resolution (Encoder.measure: round(x/r)·r, see
        #    _ROUND_MAGIC), then the pseudo-derivative g·s/(s+g)
        q = xt1 / res
        x1 = (q + _ROUND_MAGIC - _ROUND_MAGIC) * res if -_ROUND_LIMIT < q < _ROUND_LIMIT else round(q) * res
        q = x / res
        x2 = (q + _ROUND_MAGIC - _ROUND_MAGIC) * res if -_ROUND_LIMIT < q < _ROUND_LIMIT else round(q) * res
        pd = self.vel1
        v1 = pd.v
        v1 += a_vel1 * ((x1 - pd.x_prev) / dt - v1)
        pd.x_prev = x1
        pd.v = v1
        pd = self.vel2
        v2 = pd.v
        v2 += a_vel2 * ((x2 - pd.x_prev) / dt - v2)
        pd.x_prev = x2
        pd.v = v2
        # 3. observers with the current that acted over the interval (_ForceObserver.update):
        #    f̂ += a·(K_tn·I − M_n·(v_k − v_{k−1})/dt − f̂_fric(v_k) − f̂); obs = (K_tn, M_n, F_c, B,
        #    v_eps, has friction model)
        K_tn_o, M_n_o, F_c_o, B_o, v_eps_o, fric_o = dob1
        fric = F_c_o * _tanh(v1 / v_eps_o) + B_o * v1 if fric_o else 0.0
        ob = self.dob1
        f = ob.f_hat
        f += a_dob1 * (K_tn_o * i1 - M_n_o * (v1 - ob.v_prev) / dt - fric - f)
        ob.v_prev = v1
        ob.f_hat = fdis1 = f
        K_tn_o, M_n_o, F_c_o, B_o, v_eps_o, fric_o = dob2
        fric = F_c_o * _tanh(v2 / v_eps_o) + B_o * v2 if fric_o else 0.0
        ob = self.dob2
        f = ob.f_hat
        f += a_dob2 * (K_tn_o * i2 - M_n_o * (v2 - ob.v_prev) / dt - fric - f)
        ob.v_prev = v2
        ob.f_hat = fdis2 = f
        K_tn_o, M_n_o, F_c_o, B_o, v_eps_o, fric_o = rfob1
        fric = F_c_o * _tanh(v1 / v_eps_o) + B_o * v1 if fric_o else 0.0
        ob = self.rfob1
        f = ob.f_hat
        f += a_rfob1 * (K_tn_o * i1 - M_n_o * (v1 - ob.v_prev) / dt - fric - f)
        ob.v_prev = v1
        ob.f_hat = fext1 = f
        K_tn_o, M_n_o, F_c_o, B_o, v_eps_o, fric_o = rfob2
        fric = F_c_o * _tanh(v2 / v_eps_o) + B_o * v2 if fric_o else 0.0
        ob = self.rfob2
        f = ob.f_hat
        f += a_rfob2 * (K_tn_o * i2 - M_n_o * (v2 - ob.v_prev) / dt - fric - f)
        ob.v_prev = v2
        ob.f_hat = fext2 = f
        # 4. force control (eq. 9-10) + acceleration control (DOB)
        if self.active:
            t = self.t_active
            ramp = self.ramp_s
            s = 1.0 if t >= ramp else t / ramp
            self.t_active = t + dt
            # saturate(f, f_max): clamp, NaN -> 0
            f1 = f_cmd_v if -f_max <= f_cmd_v <= f_max else (
                f_max if f_cmd_v > f_max else -f_max if f_cmd_v < -f_max else 0.0)
            f2 = f_cmd_omega if -f_max <= f_cmd_omega <= f_max else (
                f_max if f_cmd_omega > f_max else -f_max if f_cmd_omega < -f_max else 0.0)
            f1 = s * f1
            f2 = s * f2
            # ẍ_ref = K_f·(f_cmd − f̂_ext) − B_v·ẋ/M_n        (9), (10) + virtual damping; c = B_v/M_n
            a1 = K_f * (f1 - fext1) - c * v1
            a2 = K_f * (f2 - fext2) - c * v2
            # I_ref = (M_n·ẍ_ref + f̂_dis)/K_tn, |I| ≤ I_max   (acceleration control)
            u = (M_n * a1 + fdis1) / K_tn
            self.current1 = u if -I_max <= u <= I_max else I_max if u > I_max else -I_max if u < -I_max else 0.0
            u = (M_n * a2 + fdis2) / K_tn
            self.current2 = u if -I_max <= u <= I_max else I_max if u > I_max else -I_max if u < -I_max else 0.0
            active = True
        else:
            f1 = 0.0
            f2 = 0.0
            active = False
        # 5. eq. 7-8 from the measured positions, saturated at ±V_max, ±Ω_max
        vc = kv * x1  # (7)
        wc = kw * x2  # (8)
        if vc > V_max:
            vc = V_max
        elif vc < -V_max:
            vc = -V_max
        if wc > W_max:
            wc = W_max
        elif wc < -W_max:
            wc = -W_max
        return _tuple_new(DeviceOutput, (x1, x2, v1, v2, fh1, fh2, -fext1, -fext2, f1, f2, vc, wc, active))

    def _prepare(self, dt: float) -> None:
        """Constants of a tick of ``dt`` s for :meth:`step`: each filter's gain
        ``1 − e^{−g·dt}`` (also stored in the component's own cache, as its update would),
        whether one plant sub-step covers dt (LinearMotorAxis.advance's rule), and the
        components' parameters.  Those are fixed after construction (copied from the frozen
        DeviceParams; the hand's K_h, B_h, which set_operator changes, are read every tick), so
        they are gathered here, like the gains, rather than read attribute by attribute on
        every tick; :meth:`configure` and :meth:`set_operator` gather them again."""
        alphas = []
        for obj in (self.vel1, self.vel2, self.dob1, self.dob2, self.rfob1, self.rfob2):
            if dt != obj._dt:
                obj._dt = dt
                obj._a = 1.0 - _exp(-obj.g * dt)
            alphas.append(obj._a)
        p1, p2, fc, vg = self.plant1, self.plant2, self.force, self.vcmd
        obs = tuple((o.K_tn, o.M_n, o.F_c, o.B, o.v_eps, bool(o.F_c or o.B))
                    for o in (self.dob1, self.dob2, self.rfob1, self.rfob2))
        self._consts = (*alphas,
                        p1.K_t, p1.F_c, p1.v_eps, p1.B, p1.M, p1.L_max, p1.k_stop, p1.b_stop,
                        p2.K_t, p2.F_c, p2.v_eps, p2.B, p2.M, p2.L_max, p2.k_stop, p2.b_stop,
                        self.encoder.resolution, *obs,
                        fc.f_max, fc.M_n, fc.K_f, fc.B_v / fc.M_n, self.dob1.K_tn, fc.I_max,
                        vg._kv, vg._kw, vg.V_max, vg.Omega_max)
        self._one_substep = all(dt <= p.h_max * 1.000001 for p in (p1, p2))
        self._dt = dt

    def _step_plain(self, dt: float, f_cmd_v: float, f_cmd_omega: float,
                    x_des1: float, x_des2: float) -> DeviceOutput:
        """:meth:`step` through the component methods (the reference form; any dt)."""
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        K_h = self._K_h
        B_h = self._B_h
        i1 = self.current1
        i2 = self.current2
        # 1. world over dt, current held from the previous tick
        fh1 = self.plant1.advance(dt, i1, x_des1, K_h, B_h)
        fh2 = self.plant2.advance(dt, i2, x_des2, K_h, B_h)
        # 2. measurement
        enc = self.encoder
        x1 = enc.measure(self.plant1.x)
        x2 = enc.measure(self.plant2.x)
        v1 = self.vel1.update(x1, dt)
        v2 = self.vel2.update(x2, dt)
        # 3. observers with the current that acted over the interval
        fdis1 = self.dob1.update(i1, v1, dt)
        fdis2 = self.dob2.update(i2, v2, dt)
        fext1 = self.rfob1.update(i1, v1, dt)
        fext2 = self.rfob2.update(i2, v2, dt)
        # 4. force control (eq. 9-10) + acceleration control (DOB)
        if self.active:
            fc = self.force
            t = self.t_active
            ramp = self.ramp_s
            s = 1.0 if t >= ramp else t / ramp
            self.t_active = t + dt
            f1 = s * fc.limit_force(f_cmd_v)
            f2 = s * fc.limit_force(f_cmd_omega)
            M_n = fc.M_n
            K_f = fc.K_f
            c = fc.B_v / M_n
            K_tn = self.dob1.K_tn
            # ẍ_ref = K_f·(f_cmd − f̂_ext) − B_v·ẋ/M_n        (9), (10) + virtual damping
            a1 = K_f * (f1 - fext1) - c * v1
            a2 = K_f * (f2 - fext2) - c * v2
            # I_ref = (M_n·ẍ_ref + f̂_dis)/K_tn, |I| ≤ I_max   (acceleration control)
            self.current1 = fc.saturate_current((M_n * a1 + fdis1) / K_tn)
            self.current2 = fc.saturate_current((M_n * a2 + fdis2) / K_tn)
            active = True
        else:
            f1 = 0.0
            f2 = 0.0
            active = False
        # 5. eq. 7-8 from the measured positions
        vc, wc = self.vcmd.command(x1, x2)
        return DeviceOutput(x1, x2, v1, v2, fh1, fh2, -fext1, -fext2, f1, f2, vc, wc, active)

    # --- convenience ----------------------------------------------------------------------
    @property
    def true_positions(self) -> tuple[float, float]:
        """True (unquantised) handle positions (m), simulation truth."""
        return self.plant1.x, self.plant2.x

    def __repr__(self) -> str:
        return (f"HapticDevice(active={self.active}, x=({self.plant1.x:.4g}, {self.plant2.x:.4g}) m, "
                f"I=({self.current1:.3g}, {self.current2:.3g}) A)")

