"""Time to collision with tracked moving obstacles (beyond the paper; docs/moving.md).

Frame and motions as :mod:`daemon.assist.ttc`: the robot frame, motions (v, omega_i) along
circular arcs.  The paper's TTC (eq. 14-21) is, per obstacle point p, the time
tau(p) = max(l(p) - length/2, 0) / v at which the footprint's front reaches p along the arc
(l: the centre-path length of eq. 16 or eq. 20), minimised over the points.  Everything the robot
sweeps by time t is {p : tau(p) <= t}.  A tracked obstacle is a disc of radius rho whose centre
moves at constant velocity u: c(t) = c + u t.  Its TTC is the first t at which the footprint,
inflated by rho, reaches the centre where it then is,

    tau(c(t)) = t,     with tau computed for half width D + rho and length length + 2 rho,

found on a grid t_k = k step (k = 0..K, t_K = horizon) by linear interpolation of tau between
the two samples that bracket the crossing; rho is grown by |u| step / 2, the distance the disc
moves in half a step, so that a contact shorter than a step is not missed between samples.  A crossing counts when the centre lies inside the
region the footprint covers at t_k (up to one step of slack): tau <= t_k <= tau_rear + slack,
tau_rear = tau + length'/v when the rear edge passes it ((x + length'/2)/v for a centre inside
today's footprint); an obstacle that enters the swept band behind the rear edge is not a
collision.  After the
horizon the obstacle is held where it got to: when no crossing was found and tau(c(t_K)) > t_K,
the TTC is tau(c(t_K)).

With u = 0 and rho = 0 tau(c(t)) is the constant tau(c): the interpolation returns it exactly,
so :func:`moving_arcs_time_to_collision` equals :func:`daemon.assist.ttc.arcs_time_to_collision`
(tested bit for bit).  :func:`arrival_times` is eq. 14-21 per (motion, point) pair: its minimum
over the points is the paper's TTC.

Pure numpy; nothing here reads a clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from . import ttc
from .tracking import Tracker, TrackerParams, Tracks

__all__ = ["arrival_times", "inside_footprint", "moving_arcs_time_to_collision", "MovingScene", "MovingObstacles"]


def arrival_times(points, v: float, omegas, *, half_width, omega_th: float, length) -> np.ndarray:
    """Time at which the footprint's front reaches each point along each motion (eq. 14-21 per pair).

    Parameters
    ----------
    points : array_like, shape (M, 2)
        Obstacle points in the robot frame, m.
    v : float
        Translational velocity, m/s.
    omegas : array_like, shape (N,)
        Angular velocities, rad/s.
    half_width, length : float or numpy.ndarray, shape (M,)
        Half width D and footprint length, m, per point (a disc's radius inflates them).
    omega_th : float
        Straight-motion threshold Omega_th, rad/s (Fig. 5, Step 1-1).

    Returns
    -------
    numpy.ndarray, shape (N, M)
        tau in s: 0 for a point inside the footprint, ``inf`` when the motion never sweeps it or v <= 0.
    """
    pts = ttc.as_points(points)
    omegas = np.atleast_1d(np.asarray(omegas, dtype=float))
    n, m = omegas.shape[0], pts.shape[0]
    if not v > 0.0:
        return np.full((n, m), math.inf)
    d = np.broadcast_to(np.asarray(half_width, dtype=float), (m,))
    half_len = 0.5 * np.broadcast_to(np.asarray(length, dtype=float), (m,))
    x, y = pts[:, 0], pts[:, 1]
    lengths = np.full((n, m), math.inf)
    straight = np.abs(omegas) < omega_th  # Fig. 5, Step 1-1
    in_band = (y > -d) & (y < d) & (x > 0.0)  # eq. 14, eq. 15 (and ahead)
    lengths[straight] = np.where(in_band, x, math.inf)  # eq. 16: l = x
    if not straight.all():
        r = (v / omegas[~straight])[:, None]  # eq. 17
        dy = y - r
        dist2 = dy * dy
        dist2 += x * x
        inner = np.maximum(np.abs(r) - d, 0.0)
        outer = np.abs(r) + d
        swept = (dist2 > inner * inner) & (dist2 < outer * outer)  # eq. 18, eq. 19
        theta = np.sign(r) * np.arctan2(dy, x) + 0.5 * math.pi
        theta[theta < 0.0] += 2.0 * math.pi
        lengths[~straight] = np.where(swept, np.abs(r) * theta, math.inf)  # eq. 20: l = |r| theta
    tau = np.maximum(lengths - half_len, 0.0) / v  # eq. 21, from the front edge
    tau[:, inside_footprint(pts, d, half_len)] = 0.0
    return tau


def inside_footprint(points: np.ndarray, half_width, half_length) -> np.ndarray:
    """Whether each point lies in the rectangle |x| <= half_length, |y| <= half_width.

    Parameters
    ----------
    points : numpy.ndarray, shape (M, 2)
        Points in the robot frame, m.
    half_width, half_length : float or numpy.ndarray, shape (M,)
        Half sizes of the rectangle, per point, m.

    Returns
    -------
    numpy.ndarray of bool, shape (M,)
    """
    return (np.abs(points[:, 0]) <= half_length) & (np.abs(points[:, 1]) <= half_width)


def moving_arcs_time_to_collision(
    centres,
    velocities,
    radii,
    v: float,
    omegas,
    *,
    half_width: float,
    omega_th: float,
    length: float,
    horizon: float,
    step: float,
) -> np.ndarray:
    """TTC of N motions against M discs moving at constant velocity (module doc).

    Parameters
    ----------
    centres, velocities : array_like, shape (M, 2)
        Disc centres (m) and velocities over the ground (m/s), both in the robot frame now.
    radii : array_like, shape (M,)
        Disc radii, m.
    v : float
        Translational velocity, m/s.
    omegas : array_like, shape (N,)
        Angular velocities, rad/s.
    half_width, omega_th, length : float
        As :func:`daemon.assist.ttc.arcs_time_to_collision`.
    horizon, step : float
        Prediction horizon and grid step, s.

    Returns
    -------
    numpy.ndarray, shape (N,)
        TTC_i in s (``inf`` when no disc is reached, or v <= 0).
    """
    c = ttc.as_points(centres)
    u = ttc.as_points(velocities).reshape(c.shape)
    speed = np.hypot(u[:, 0], u[:, 1])
    # a disc sampled every step is grown by the half step it moves between two samples
    rho = np.broadcast_to(np.asarray(radii, dtype=float), (c.shape[0],)) + 0.5 * step * speed
    omegas = np.atleast_1d(np.asarray(omegas, dtype=float))
    if c.shape[0] == 0 or not v > 0.0:
        return np.full(omegas.shape, math.inf)
    k_max = max(int(math.ceil(horizon / step - 1e-9)), 1)
    t = np.minimum(np.arange(k_max + 1) * step, horizon)  # t_0 = 0 ... t_K = horizon
    pos = c[None, :, :] + t[:, None, None] * u[None, :, :]  # (K+1, M, 2): c + u t
    d, ln = half_width + rho, length + 2.0 * rho  # the footprint inflated by the disc
    tau = arrival_times(
        pos.reshape(-1, 2), v, omegas, half_width=np.tile(d, t.size), omega_th=omega_th, length=np.tile(ln, t.size)
    ).reshape(omegas.size, t.size, c.shape[0])
    g = tau - t[None, :, None]  # > 0: the front has not reached c(t_k) yet
    # the rear edge passes c(t_k) length'/v after the front; for a centre inside today's
    # footprint, when the rear reaches its x: (x + length'/2) / v
    inside = inside_footprint(pos.reshape(-1, 2), np.tile(d, t.size), np.tile(0.5 * ln, t.size)).reshape(t.size, -1)
    rear = np.where(inside, np.maximum(pos[:, :, 0] + 0.5 * ln, 0.0) / v, tau + ln / v)
    hit = (g <= 0.0) & (t[None, :, None] <= rear + step * (1.0 + speed / v))  # c(t_k) under the footprint
    k = np.argmax(hit, axis=1)  # (N, M): first hit
    found = hit.any(axis=1)
    kp = np.maximum(k - 1, 0)
    take = lambda a, idx: np.take_along_axis(a, idx[:, None, :], axis=1)[:, 0, :]  # noqa: E731
    g0, g1, tau0, tau1 = take(g, kp), take(g, k), take(tau, kp), take(tau, k)
    bracket = (k > 0) & np.isfinite(g0) & (g0 > 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        crossing = tau0 + (tau1 - tau0) * (g0 / (g0 - g1))  # tau(t) linear between t_{k-1}, t_k; tau(t*) = t*
    entered = np.maximum(tau1, t[kp] * (k > 0))  # came into the band within the step
    at_hit = np.where(bracket, crossing, entered)
    held = np.where(g[:, -1, :] > 0.0, tau[:, -1, :], math.inf)  # after the horizon: held at c(t_K)
    return np.min(np.where(found, at_hit, held), axis=1)


@dataclass(frozen=True)
class MovingScene:
    """The TTC of one scan: the points by the paper's TTC (``base``), the movers by
    :func:`moving_arcs_time_to_collision`, the smaller of the two.  Same call signatures as
    :mod:`daemon.assist.ttc`.

    Parameters
    ----------
    base : module
        The static TTC (:mod:`daemon.assist.ttc` or its compiled twin).
    centres, velocities : numpy.ndarray, shape (K, 2)
        The movers' centres (m) and velocities over the ground (m/s), robot frame.
    radii : numpy.ndarray, shape (K,)
        Their radii, m.
    horizon, step : float
        Prediction horizon and grid step, s.
    """

    base: ModuleType
    centres: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray
    horizon: float
    step: float

    def arcs_time_to_collision(self, points, v, omegas, *, half_width, omega_th, length) -> np.ndarray:
        """TTC of N motions: as :func:`daemon.assist.ttc.arcs_time_to_collision`, movers included.

        Parameters
        ----------
        points : array_like, shape (M, 2)
            The scan's points, robot frame, m.
        v : float
            Translational velocity, m/s.
        omegas : array_like, shape (N,)
            Angular velocities, rad/s.
        half_width, omega_th, length : float
            Half width D (m), straight-motion threshold (rad/s), footprint length (m).

        Returns
        -------
        numpy.ndarray, shape (N,)
            TTC_i, s.
        """
        static = self.base.arcs_time_to_collision(
            points, v, omegas, half_width=half_width, omega_th=omega_th, length=length
        )
        moving = moving_arcs_time_to_collision(
            self.centres, self.velocities, self.radii, v, omegas,
            half_width=half_width, omega_th=omega_th, length=length, horizon=self.horizon, step=self.step,
        )  # fmt: skip
        return np.minimum(static, moving)

    def time_to_collision(self, points, v, omega, *, half_width, omega_th, length) -> float:
        """TTC of one motion (v, omega), movers included.

        Parameters
        ----------
        points : array_like, shape (M, 2)
            The scan's points, robot frame, m.
        v, omega : float
            The motion, m/s and rad/s.
        half_width, omega_th, length : float
            As :meth:`arcs_time_to_collision`.

        Returns
        -------
        float
            TTC, s.
        """
        kw = dict(half_width=half_width, omega_th=omega_th, length=length)
        return float(self.arcs_time_to_collision(points, v, [omega], **kw)[0])


class MovingObstacles:
    """The tracker feeding the moving TTC: the hook of :class:`daemon.assist.proposed.ProposedAssist`.

    Parameters
    ----------
    params : TrackerParams, optional
        Tracker and prediction parameters.
    """

    def __init__(self, params: TrackerParams | None = None):
        self.tracker = Tracker(params)
        self.tracks: Tracks | None = None

    def reset(self) -> None:
        """Forget every track."""
        self.tracker.reset()
        self.tracks = None

    def rows(self) -> np.ndarray:
        """The last tracks as (T, 6) rows x, y, vx, vy, radius, mover (robot frame; m, m/s; 1 or 0),
        what :class:`daemon.messages.AssistDebug` carries."""
        t = self.tracks
        if t is None:
            return np.zeros((0, 6))
        return np.column_stack([t.state[:, :4], t.radius, t.mover.astype(float)])

    def scene(self, points, v: float, omega: float, dt: float, base) -> MovingScene:
        """Track one scan and return its TTC: every scan point static (the paper's TTC) plus
        every mover predicted, so a track can only make a TTC shorter, never hide an obstacle.

        Parameters
        ----------
        points : array_like, shape (M, 2)
            The scan's points, robot frame, m (validated here).
        v, omega, dt : float
            Odometry over the last dt (ego-motion) and dt, s.
        base : module
            The static TTC (:mod:`daemon.assist.ttc` or its compiled twin).

        Returns
        -------
        MovingScene
            ``arcs_time_to_collision`` / ``time_to_collision`` over the scan's points and the movers.
        """
        tracks, _ = self.tracker.step(ttc.as_points(points), v, omega, dt)
        self.tracks = tracks
        m = tracks.mover
        p = self.tracker.params
        return MovingScene(base, tracks.state[m, :2], tracks.state[m, 2:], tracks.radius[m], p.horizon, p.step)
