"""What a subject sees: the robot's forward camera on a monitor (pure math; time is an argument).

The paper's subjects "controlled the mobile robot using visual information displayed on a
monitor" (Sec. V-A).  A :class:`Camera` stands in for the camera, the video link and the
person's distance judgement:

* a forward view from the robot's front (the bumper, ``mount_x`` ahead of the centre) with a
  horizontal field of view ``fov_deg`` sampled by ``rays`` lines of sight;
* line of sight: each line stops at the first wall, box or pillar (what is behind is hidden);
* a range limit ``view_range``: nothing is seen beyond it (distance reported as ``inf``);
* video latency: a frame captured at ``t`` is on the monitor from ``t + latency`` on;
* distance judgement: ``d_seen = d·(1 + bias + noise·z)``: the error grows with the distance
  (bias and noise are fractions of it), ``z`` is standard normal, a mix of one error common to
  the whole view and one per line of sight and frame (``FRAME_SHARE`` of the variance is common:
  a person misjudges a whole scene's scale more than single points).  The common error drifts
  slowly (first-order Gauss-Markov, time constant ``SCALE_TAU_S``: a misjudged scale does not
  flicker from frame to frame); the marginal standard deviation of ``d_seen/d - 1 - bias`` is
  exactly ``noise``.

The decision logic (device_sim.subject) gets only :class:`View` objects: directions relative to
the robot's heading and judged distances.  No pose, no exact rays.  The camera itself renders
from the robot's pose (it is mounted on the robot), which is why it takes the pose as input.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from robot_sim.lrf import ray_ranges

FRAME_SHARE = 0.8  # share of the judgement variance common to all lines of sight of a frame
SCALE_TAU_S = 2.0  # time constant of the drift of that common error


@dataclass(frozen=True)
class View:
    """One frame as the subject judges it, in the robot's frame at capture time.

    Parameters
    ----------
    t_capture_ns : int
        When the frame was captured, ns.
    angles : numpy.ndarray, shape (N,)
        Lines of sight relative to the heading, rad, left positive.
    distances : numpy.ndarray, shape (N,)
        Judged distances from the camera, m (inf: nothing within range).
    """

    t_capture_ns: int
    angles: np.ndarray  # (N,) rad, relative to the heading, left positive
    distances: np.ndarray  # (N,) judged distances from the camera, m (inf: nothing in range)

    def free_along(self, heading: float, half_width: float) -> float:
        """Judged free distance (m) of a corridor ``2·half_width`` wide in direction ``heading``
        (relative to the robot's heading): the nearest seen point inside the corridor.

        Parameters
        ----------
        heading : float
            Direction of the corridor relative to the robot's heading, rad.
        half_width : float
            Half the corridor's width, m.

        Returns
        -------
        float
            Distance along the corridor to the nearest seen point in it, m (inf: none).
        """
        seen = np.isfinite(self.distances)
        d, rel = self.distances[seen], self.angles[seen] - heading
        along = d * np.cos(rel)
        inside = (along > 0.0) & (np.abs(d * np.sin(rel)) < half_width)
        return float(along[inside].min()) if inside.any() else math.inf


class Camera:
    """Forward camera + video latency + distance judgement of one subject.

    Parameters
    ----------
    fov_deg : float
        Horizontal field of view, deg, in (0, 360).
    view_range : float
        Nothing is seen beyond this distance, m (> 0).
    latency_s : float
        Video latency: capture to monitor, s (>= 0).
    bias : float
        Distance-judgement bias, a fraction of the distance (> -1).
    noise : float
        Standard deviation of the judgement error, a fraction of the distance (>= 0).
    rays : int
        Lines of sight across the field of view (>= 2).
    mount_x : float
        Camera ahead of the robot's centre, m.
    frame_period_s : float
        Time between frames, s (> 0).
    rng : numpy.random.Generator
        The subject's random stream (the judgement errors).
    ray_caster : callable, optional
        ``(origin, directions, segments, circles) -> (K,) ranges``: :func:`robot_sim.lrf.ray_ranges`
        (default) or its compiled twin :func:`robot_sim.lrf_numba.ray_ranges` (bit-identical), as
        :func:`robot_sim.lrf.caster` picks it.
    """

    def __init__(
        self,
        *,
        fov_deg: float,
        view_range: float,
        latency_s: float,
        bias: float,
        noise: float,
        rays: int,
        mount_x: float,
        frame_period_s: float,
        rng: np.random.Generator,
        ray_caster=ray_ranges,
    ):
        if not (
            0.0 < fov_deg < 360.0
            and view_range > 0.0
            and latency_s >= 0.0
            and rays >= 2
            and noise >= 0.0
            and bias > -1.0
            and frame_period_s > 0.0
        ):
            raise ValueError(
                "camera: fov_deg in (0, 360), view_range > 0, latency >= 0, rays >= 2, "
                "noise >= 0, bias > -1, frame_period_s > 0"
            )
        half = math.radians(fov_deg) / 2.0
        self.angles = np.linspace(-half, half, rays)
        self.view_range = float(view_range)
        self.latency_ns = int(round(latency_s * 1e9))
        self.bias, self.noise = float(bias), float(noise)
        self.mount_x = float(mount_x)
        self.frame_ns = int(round(frame_period_s * 1e9))
        self.rng = rng
        self.ray_caster = ray_caster
        self._rho = math.exp(-frame_period_s / SCALE_TAU_S)
        self._z_scale = float(rng.standard_normal())  # the common error, stationary from the start
        self._last_ns: int | None = None
        self._frames: collections.deque[View] = collections.deque()

    def exact(self, world, pose) -> np.ndarray:
        """True distances along the lines of sight from ``pose`` (inf beyond view_range).

        Parameters
        ----------
        world : robot_sim.world.World
            The obstacles (segments and circles, m).
        pose : tuple of float
            The robot's (x m, y m, theta rad), world frame.

        Returns
        -------
        numpy.ndarray, shape (rays,)
            Distances from the camera, m.
        """
        x, y, th = pose
        origin = (x + self.mount_x * math.cos(th), y + self.mount_x * math.sin(th))
        d = self.ray_caster(origin, th + self.angles, world.segments, world.circles)
        return np.where(d <= self.view_range, d, np.inf)

    def judge(self, d: np.ndarray) -> np.ndarray:
        """Judged distances of one frame: ``d·(1 + bias + noise·z)``, z ~ N(0, 1) (module doc).

        Parameters
        ----------
        d : numpy.ndarray, shape (rays,)
            True distances, m (inf: nothing in range).

        Returns
        -------
        numpy.ndarray, shape (rays,)
            Judged distances, m (inf where ``d`` is).
        """
        rho = self._rho
        self._z_scale = rho * self._z_scale + math.sqrt(1.0 - rho * rho) * self.rng.standard_normal()
        z = math.sqrt(FRAME_SHARE) * self._z_scale + math.sqrt(1.0 - FRAME_SHARE) * self.rng.standard_normal(d.shape)
        seen = d * np.maximum(0.05, 1.0 + self.bias + self.noise * z)
        return np.where(np.isfinite(d), seen, np.inf)

    def capture(self, t_ns: int, world, pose) -> None:
        """Take a frame at ``t_ns`` if one is due (every ``frame_period_s``).

        Parameters
        ----------
        t_ns : int
            Now, ns.
        world : robot_sim.world.World
            The obstacles.
        pose : tuple of float
            The robot's (x m, y m, theta rad), world frame.
        """
        if self._last_ns is not None and t_ns - self._last_ns < self.frame_ns:
            return
        self._last_ns = t_ns
        self._frames.append(View(t_ns, self.angles, self.judge(self.exact(world, pose))))

    def view(self, t_ns: int) -> View | None:
        """The newest frame on the monitor at ``t_ns`` (captured at or before t - latency).

        Parameters
        ----------
        t_ns : int
            Now, ns.

        Returns
        -------
        View or None
            The frame, or None before the first one reaches the monitor.
        """
        frames, cutoff = self._frames, t_ns - self.latency_ns
        while len(frames) > 1 and frames[1].t_capture_ns <= cutoff:
            frames.popleft()
        return frames[0] if frames and frames[0].t_capture_ns <= cutoff else None
