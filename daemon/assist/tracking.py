"""Tracking moving obstacles from the scan alone (beyond the paper; docs/moving.md).

Frame: the robot frame Sigma_LC of the *current* scan (x forward, y left).  A track's state is
(x, y, vx, vy): the obstacle's centre in the current robot frame, m, and its velocity over the
ground (world-fixed) expressed in the current robot frame, m/s.  Every scan the tracks are
predicted over dt with a constant-velocity model, then carried into the new robot frame by the
odometry's motion over dt (ego-motion compensation), then associated with the scan's clusters.

Rules (the parameters are :class:`TrackerParams`):

* Segmentation: scan points in beam order split where consecutive points lie farther apart than
  ``cluster_gap`` (the conventional method's :func:`cluster_starts`).  A cluster is a *candidate*
  when it has at least ``min_points`` points, its chord (first to last point) is at most
  ``max_extent`` and its nearest point lies within ``max_range``.  Longer clusters are static
  structure (walls, shelves) and are never tracked; their points stay static obstacles.
* Measurement: a candidate's centre is its mean point pushed away from the robot by
  (pi/4) rho, rho = half the chord: the mean of points spread evenly across a circle's visible
  half lies (pi/4) rho in front of its centre.  rho (clipped to [radius_min, radius_max]) is
  the measured radius; a track keeps the largest it has seen.
* Association: Mahalanobis distance d^2 = nu^T S^-1 nu of the innovation nu; pairs with
  d^2 > ``gate`` are forbidden; the remaining ones are assigned optimally
  (``scipy.optimize.linear_sum_assignment`` on d^2).
* Birth: every candidate left unassigned and not occluded (no neighbouring point in beam order,
  within ``occlusion_angle`` in bearing, nearer by more than ``cluster_gap``: a piece of wall
  seen between two people is no object)
  starts a tentative track (velocity 0, std ``velocity_sigma0``), at most ``max_tracks``
  tracks in all (nearest candidates first).
* Confirmation: a tentative track is confirmed once it was assigned in ``confirm_hits`` of its
  last ``confirm_window`` scans; one that is not confirmed ``confirm_window`` scans after its
  birth is deleted.  A confirmed track stays confirmed.
* Deletion: a track unseen for more than ``delete_after`` s is deleted; a step with
  dt > ``max_dt`` (a gap in the scans) deletes every track.
* Mover: a confirmed track whose speed lies in [``mover_speed``, ``max_speed``], that has
  travelled ``mover_travel`` over the ground since its birth (a standing box whose visible
  faces change seems to move a little) and was seen within the last ``mover_unseen`` (a track
  coasting after a merge or an occlusion keeps a velocity nobody checks).  Movers are predicted by the moving TTC
  (:mod:`daemon.assist.ttc_moving`) in addition to the scan's points, which all stay static
  obstacles as in the paper.

Pure numpy/scipy; time is an argument (dt), nothing reads a clock.  scipy.optimize (~0.5-1.5 s to
import) is imported when a :class:`Tracker` is built, not with this module: a process that never
tracks (the CLI, the config loader) does not pay it, and one that does pays it at start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from daemon.params import ParamError, check, param

from .compensation import predicted_motion
from .conventional import cluster_starts

__all__ = ["TrackerParams", "Clusters", "Tracks", "Tracker", "segment", "ego_transform"]


@dataclass(frozen=True)
class TrackerParams:
    """The tracker and the moving-obstacle prediction (section [tracking])."""

    cluster_gap: float = param(
        0.2, unit="m", lo=0.01, hi=2.0, doc="consecutive scan points farther apart start a new cluster"
    )
    occlusion_angle: float = param(
        0.02,
        unit="rad",
        lo=0.0,
        hi=0.5,
        doc="a nearer point at most this far in bearing beside a cluster's end occludes it",
    )
    min_points: int = param(3, unit="", lo=1, hi=1000, doc="fewest points of a cluster that can be tracked")
    max_extent: float = param(
        1.2,
        unit="m",
        lo=0.05,
        hi=5.0,
        doc="longest chord of a trackable cluster; longer ones are static structure (walls)",
    )
    max_range: float = param(8.0, unit="m", lo=0.1, hi=30.0, doc="clusters farther than this are not tracked")
    radius_min: float = param(0.1, unit="m", lo=0.0, hi=1.0, doc="smallest radius of a tracked obstacle")
    radius_max: float = param(0.4, unit="m", lo=0.0, hi=2.0, doc="largest radius of a tracked obstacle")
    meas_sigma: float = param(
        0.05, unit="m", lo=1e-4, hi=1.0, doc="standard deviation of a cluster centre's measurement"
    )
    accel_sigma: float = param(
        1.5, unit="m/s^2", lo=1e-3, hi=20.0, doc="white-acceleration noise of the constant-velocity model"
    )
    velocity_sigma0: float = param(1.0, unit="m/s", lo=1e-3, hi=10.0, doc="velocity standard deviation of a new track")
    gate: float = param(
        13.8,
        unit="",
        lo=0.1,
        hi=1000.0,
        doc="association gate on the squared Mahalanobis distance (13.8: chi^2, 2 dof, 0.999)",
    )
    confirm_hits: int = param(3, unit="", lo=1, hi=30, doc="hits in the last confirm_window scans that confirm a track")
    confirm_window: int = param(5, unit="", lo=1, hi=30, doc="scans in which a track must collect confirm_hits")
    delete_after: float = param(0.5, unit="s", lo=0.0, hi=10.0, doc="a track unseen this long is deleted")
    max_dt: float = param(
        0.5, unit="s", lo=0.0, lo_open=True, hi=10.0, doc="a longer gap between scans deletes every track"
    )
    max_tracks: int = param(64, unit="", lo=1, hi=1024, doc="most tracks kept (bounds the cost per scan)")
    mover_speed: float = param(
        0.25,
        unit="m/s",
        lo=0.0,
        hi=5.0,
        doc="a confirmed track at least this fast is a moving obstacle and is predicted",
    )
    mover_travel: float = param(
        0.2, unit="m", lo=0.0, hi=10.0, doc="a mover must also have moved this far over the ground since its birth"
    )
    mover_unseen: float = param(
        0.1, unit="s", lo=0.0, hi=10.0, doc="a track unseen longer than this (coasting) is not predicted as a mover"
    )
    max_speed: float = param(
        2.5,
        unit="m/s",
        lo=0.0,
        lo_open=True,
        hi=10.0,
        doc="a track faster than this is an association error, not a mover",
    )
    horizon: float = param(
        3.0, unit="s", lo=0.0, hi=30.0, doc="a mover moves at its velocity for this long, then is held where it got to"
    )
    step: float = param(0.1, unit="s", lo=0.005, hi=1.0, doc="time step of the moving-obstacle prediction")

    def validate(self) -> None:
        """Raise :class:`ParamError` on contradicting bounds."""
        if self.radius_max < self.radius_min:
            raise ParamError("radius_max", f"must be >= radius_min ({self.radius_min}); got {self.radius_max}")
        if self.confirm_hits > self.confirm_window:
            raise ParamError(
                "confirm_hits", f"must be <= confirm_window ({self.confirm_window}); got {self.confirm_hits}"
            )
        if self.horizon / self.step > 1000:
            raise ParamError(
                "step", f"horizon / step must be <= 1000 prediction steps; got {self.horizon / self.step:.0f}"
            )


@dataclass(frozen=True)
class Clusters:
    """The candidate clusters of one scan.

    Parameters
    ----------
    centres : numpy.ndarray, shape (C, 2)
        Measured centres, robot frame, m.
    radii : numpy.ndarray, shape (C,)
        Measured radii, m.
    starts, stops : numpy.ndarray of int, shape (C,)
        The scan points of cluster c are ``points[starts[c]:stops[c]]``.
    occluded : numpy.ndarray of bool, shape (C,)
        A neighbouring point in beam order, close in bearing, lies nearer by more than the
        cluster gap (the cluster may continue behind it).
    """

    centres: np.ndarray
    radii: np.ndarray
    starts: np.ndarray
    stops: np.ndarray
    occluded: np.ndarray


def segment(points: np.ndarray, p: TrackerParams) -> Clusters:
    """Split the scan into clusters and keep the trackable ones (module rules).

    Parameters
    ----------
    points : numpy.ndarray, shape (M, 2)
        Scan points in beam order, robot frame, m.
    p : TrackerParams
        Gap, size and range limits.

    Returns
    -------
    Clusters
        The candidates, nearest first.
    """
    m = points.shape[0]
    starts = cluster_starts(points, p.cluster_gap)
    stops = np.append(starts[1:], m).astype(int)
    if m == 0:
        return Clusters(np.zeros((0, 2)), np.zeros(0), starts, stops, np.zeros(0, dtype=bool))
    dist = np.hypot(points[:, 0], points[:, 1])
    nearest = np.minimum.reduceat(dist, starts)
    chord = np.hypot(*(points[stops - 1] - points[starts]).T)
    keep = (stops - starts >= p.min_points) & (chord <= p.max_extent) & (nearest <= p.max_range)
    order = np.flatnonzero(keep)[np.argsort(nearest[keep], kind="stable")]  # only these go on
    starts, stops, chord = starts[order], stops[order], chord[order]
    total = np.vstack([np.zeros((1, 2)), np.cumsum(points, axis=0)])
    mean = (total[stops] - total[starts]) / (stops - starts)[:, None]
    rho = 0.5 * chord
    away = mean / np.maximum(np.hypot(mean[:, 0], mean[:, 1]), 1e-9)[:, None]
    centres = mean + (0.25 * math.pi) * rho[:, None] * away  # mean of a half circle: (pi/4) rho in front
    prev, nxt = np.maximum(starts - 1, 0), np.minimum(stops, m - 1)
    near_prev = (starts > 0) & (_bearing_gap(points[starts], points[prev]) <= p.occlusion_angle)
    near_next = (stops < m) & (_bearing_gap(points[stops - 1], points[nxt]) <= p.occlusion_angle)
    occluded = (near_prev & (dist[prev] < dist[starts] - p.cluster_gap)) | (
        near_next & (dist[nxt] < dist[stops - 1] - p.cluster_gap)
    )
    radii = np.clip(rho, p.radius_min, p.radius_max)
    return Clusters(centres, radii, starts, stops, occluded)


def _bearing_gap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|bearing(a) - bearing(b)| of (K, 2) points seen from the robot, rad in [0, pi]."""
    return np.abs(np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], np.einsum("ij,ij->i", a, b)))


def ego_transform(v: float, omega: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The map from the previous robot frame into the current one after dt at (v, omega).

    Parameters
    ----------
    v, omega : float
        Odometry over the last dt, m/s and rad/s.
    dt : float
        Time step, s.

    Returns
    -------
    rot : numpy.ndarray, shape (2, 2)
        R(-dtheta): p_now = rot @ (p_prev - shift), u_now = rot @ u_prev.
    shift : numpy.ndarray, shape (2,)
        The robot's displacement over dt in the previous frame, m.
    """
    dx, dy, dth = predicted_motion(v, omega, dt)
    c, s = math.cos(dth), math.sin(dth)
    return np.array([[c, s], [-s, c]]), np.array([dx, dy])


@dataclass(frozen=True)
class Tracks:
    """The tracks after a step (T of them), in the current robot frame.

    Parameters
    ----------
    state : numpy.ndarray, shape (T, 4)
        x, y (m), vx, vy (m/s, velocity over the ground).
    cov : numpy.ndarray, shape (T, 4, 4)
        State covariance.
    radius : numpy.ndarray, shape (T,)
        Radius, m.
    ident : numpy.ndarray of int, shape (T,)
        Track id (unique over the tracker's life).
    confirmed, mover : numpy.ndarray of bool, shape (T,)
        Confirmed; predicted as a moving obstacle (module rules).
    cluster : numpy.ndarray of int, shape (T,)
        Index into this scan's :class:`Clusters` assigned to the track, -1 if none.
    """

    state: np.ndarray
    cov: np.ndarray
    radius: np.ndarray
    ident: np.ndarray
    confirmed: np.ndarray
    mover: np.ndarray
    cluster: np.ndarray


_H = np.eye(2, 4)  # the measurement takes the position


class Tracker:
    """Constant-velocity Kalman tracks over scans: call :meth:`step` once per scan.

    Parameters
    ----------
    params : TrackerParams, optional
        The rules' parameters (validated).
    """

    def __init__(self, params: TrackerParams | None = None):
        self.params = params or TrackerParams()
        check(self.params)
        from scipy.optimize import linear_sum_assignment

        self._assign = linear_sum_assignment
        self._next_id = 0
        self.reset()

    def reset(self) -> None:
        """Forget every track."""
        self._x = np.zeros((0, 4))
        self._p = np.zeros((0, 4, 4))
        self._radius = np.zeros(0)
        self._ident = np.zeros(0, dtype=int)
        self._hits = np.zeros(0, dtype=int)  # bit k: assigned k scans ago
        self._age = np.zeros(0, dtype=int)  # scans since birth
        self._unseen = np.zeros(0)  # s since last assigned
        self._origin = np.zeros((0, 2))  # where it was born, carried into the current frame
        self._confirmed = np.zeros(0, dtype=bool)

    def step(self, points: np.ndarray, v: float, omega: float, dt: float) -> tuple[Tracks, Clusters]:
        """Predict, compensate the ego-motion, segment, associate, update, birth and delete.

        Parameters
        ----------
        points : numpy.ndarray, shape (M, 2)
            Scan points in beam order, current robot frame, m (finite).
        v, omega : float
            The robot's velocity over the last dt (odometry), m/s and rad/s.
        dt : float
            Time since the previous scan, s (<= 0: no prediction; > max_dt: every track is deleted).

        Returns
        -------
        tracks : Tracks
            The surviving tracks.
        clusters : Clusters
            This scan's candidates (what ``tracks.cluster`` indexes).
        """
        p = self.params
        if dt > p.max_dt:
            self.reset()
        elif dt > 0.0:
            self._predict(dt)
            self._compensate(v, omega, dt)
        clusters = segment(points, p)
        track_of, cluster_of = self._associate(clusters)
        self._update(clusters, track_of, cluster_of)
        assigned = np.full(self._x.shape[0], -1)
        assigned[track_of] = cluster_of
        self._age += 1
        self._unseen[track_of] = 0.0
        hit = np.zeros(self._x.shape[0], dtype=int)
        hit[track_of] = 1
        self._hits = ((self._hits << 1) | hit) & ((1 << p.confirm_window) - 1)
        self._confirmed |= _popcount(self._hits) >= p.confirm_hits
        keep = (self._unseen <= p.delete_after) & (self._confirmed | (self._age < p.confirm_window))
        self._select(keep)
        assigned = assigned[keep]
        free = ~clusters.occluded
        free[cluster_of] = False
        new = np.flatnonzero(free)  # nearest first
        new = new[: max(p.max_tracks - self._x.shape[0], 0)]
        self._birth(clusters, new)
        assigned = np.concatenate([assigned, new])
        return self._tracks(assigned), clusters

    # -- the Kalman filter (eq. of the constant-velocity model in docs/moving.md) --

    def _predict(self, dt: float) -> None:
        f = np.array([[1.0, 0.0, dt, 0.0], [0.0, 1.0, 0.0, dt], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
        a, b, c = dt**3 / 3.0, dt**2 / 2.0, dt  # white acceleration: Q per axis [[dt^3/3, dt^2/2], [dt^2/2, dt]] q
        q = (
            np.array([[a, 0.0, b, 0.0], [0.0, a, 0.0, b], [b, 0.0, c, 0.0], [0.0, b, 0.0, c]])
            * self.params.accel_sigma**2
        )
        self._x = self._x @ f.T  # x <- F x
        self._p = f @ self._p @ f.T + q  # P <- F P F^T + Q
        self._unseen += dt

    def _compensate(self, v: float, omega: float, dt: float) -> None:
        rot, shift = ego_transform(v, omega, dt)
        t = np.zeros((4, 4))
        t[:2, :2] = t[2:, 2:] = rot
        self._x = (self._x - np.concatenate([shift, [0.0, 0.0]])) @ t.T  # p' = R (p - d), u' = R u
        self._origin = (self._origin - shift) @ rot.T
        self._p = t @ self._p @ t.T

    def _associate(self, clusters: Clusters) -> tuple[np.ndarray, np.ndarray]:
        n_t, n_c = self._x.shape[0], clusters.centres.shape[0]
        if n_t == 0 or n_c == 0:
            return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
        s = self._p[:, :2, :2] + self.params.meas_sigma**2 * np.eye(2)  # S = H P H^T + R
        nu = clusters.centres[None, :, :] - self._x[:, None, :2]  # (T, C, 2) innovations
        d2 = np.einsum("tci,tij,tcj->tc", nu, np.linalg.inv(s), nu)  # nu^T S^-1 nu
        cost = np.where(d2 <= self.params.gate, d2, 1e12)
        rows, cols = self._assign(cost)
        ok = cost[rows, cols] <= self.params.gate
        return rows[ok], cols[ok]

    def _update(self, clusters: Clusters, track_of: np.ndarray, cluster_of: np.ndarray) -> None:
        if track_of.size == 0:
            return
        x, pc = self._x[track_of], self._p[track_of]
        s = pc[:, :2, :2] + self.params.meas_sigma**2 * np.eye(2)
        gain = pc[:, :, :2] @ np.linalg.inv(s)  # K = P H^T S^-1
        nu = clusters.centres[cluster_of] - x[:, :2]
        self._x[track_of] = x + np.einsum("tij,tj->ti", gain, nu)  # x <- x + K nu
        ikh = np.eye(4) - gain @ _H  # Joseph form: P <- (I - K H) P (I - K H)^T + K R K^T
        self._p[track_of] = ikh @ pc @ ikh.transpose(0, 2, 1) + self.params.meas_sigma**2 * gain @ gain.transpose(
            0, 2, 1
        )
        self._radius[track_of] = np.maximum(self._radius[track_of], clusters.radii[cluster_of])

    def _select(self, keep: np.ndarray) -> None:
        for name in ("_x", "_p", "_radius", "_ident", "_hits", "_age", "_unseen", "_origin", "_confirmed"):
            setattr(self, name, getattr(self, name)[keep])

    def _birth(self, clusters: Clusters, new: np.ndarray) -> None:
        n = new.size
        x = np.zeros((n, 4))
        x[:, :2] = clusters.centres[new]
        p0 = np.zeros((n, 4, 4))
        p0[:, 0, 0] = p0[:, 1, 1] = self.params.meas_sigma**2
        p0[:, 2, 2] = p0[:, 3, 3] = self.params.velocity_sigma0**2
        ones = self.params.confirm_hits <= 1
        self._x = np.concatenate([self._x, x])
        self._p = np.concatenate([self._p, p0])
        self._radius = np.concatenate([self._radius, clusters.radii[new]])
        self._ident = np.concatenate([self._ident, self._next_id + np.arange(n)])
        self._next_id += n
        self._hits = np.concatenate([self._hits, np.ones(n, dtype=int)])
        self._age = np.concatenate([self._age, np.ones(n, dtype=int)])
        self._unseen = np.concatenate([self._unseen, np.zeros(n)])
        self._origin = np.concatenate([self._origin, clusters.centres[new]])
        self._confirmed = np.concatenate([self._confirmed, np.full(n, ones)])

    def _tracks(self, assigned: np.ndarray) -> Tracks:
        p = self.params
        u = self._x[:, 2:]
        speed = np.hypot(u[:, 0], u[:, 1])
        travel = np.hypot(*(self._x[:, :2] - self._origin).T)
        mover = self._confirmed & (speed >= p.mover_speed) & (speed <= p.max_speed)
        mover &= (travel >= p.mover_travel) & (self._unseen <= p.mover_unseen)
        return Tracks(
            self._x.copy(),
            self._p.copy(),
            self._radius.copy(),
            self._ident.copy(),
            self._confirmed.copy(),
            mover,
            assigned.astype(int),
        )


def _popcount(bits: np.ndarray) -> np.ndarray:
    """Number of set bits of small non-negative ints (confirm_window <= 30)."""
    count = np.zeros_like(bits)
    b = bits.copy()
    while b.any():
        count += b & 1
        b >>= 1
    return count
