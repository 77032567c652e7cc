"""A simulated subject: what stands in for a person at the monitor and the haptic device.

Eyes: the robot's forward camera on a monitor (device_sim.perception: field of view, line of
sight, range, video latency, distance judgement with bias and noise).  Knowledge: which way the
course goes (its centreline, device_sim.operator.CourseTracker): from the place the monitor
shows, the subject knows the direction of the centreline ``preview`` m further on, relative to
the robot's heading, with an error of ``COURSE_DIR_NOISE_RAD``.  That direction is all the
decision logic gets besides the judged view: no pose, no exact rays, no route.

Decision (every ``correction_period``: intermittent corrections, acted on ``reaction_delay``
later, or ``surprise_delay`` later when something appears close that the previous look did not
show):

* pick a gap: among the directions in view whose judged free corridor, as wide as the robot,
  reaches ``PASS_M``, the best trade of openness and closeness to the course direction; if none
  does, the most open direction (a person judges whether the robot fits against its width);
* steer toward it (``steer_gain`` per radian), slow down in proportion to the heading change,
  where the judged free distance along the gap is short, and where the passage ahead looks
  narrower than ``narrow_width``, down to a creep (``MIN_SPEED_FRACTION``) where it leaves less
  than ``margin`` on each side of the robot;
* pull back (ask for ``-back_speed`` for ``back_time``, turning toward the side that looks more
  open) when the judged free distance straight ahead is below ``panic_dist``, or when the robot
  has not got on along the course for ``STUCK_S`` while the subject asks it to move or faces
  something closer than ``BACK_OPEN_M`` (the picture stands still: stuck, or facing a wall).

Hand: device_sim.hand (admittance + voluntary response to the assist force).  These are models
standing in for people, not people: they do not learn, tire or adapt to the assist.  Pure math;
time is an argument.
"""

from __future__ import annotations

import collections
import math

import numpy as np

from robot_sim.lrf import ray_ranges

from .hand import ForceResponse
from .operator import CourseTracker
from .params import OperatorParams
from .perception import Camera, View

CAMERA_RAYS = 61  # lines of sight across the field of view
FRAME_PERIOD_S = 0.05  # 20 frames per second reach the monitor
CANDIDATE_STEP = 2  # gaps are judged every 2nd line of sight
OPEN_M = 2.5  # a gap counts as fully open when its judged free corridor reaches this far
PASS_M = 0.8  # a gap whose judged free corridor is shorter than this is not taken (if any other is)
GAP_COURSE_WEIGHT = 1.0  # per radian away from the course direction, against openness (0..1)
BACK_OPEN_M = 0.8  # a pull-back ends when the way ahead looks this free
BACK_FLIP_S = 6.0  # turning one way this long without success: try the other way
BACK_AWAY_RAD = math.pi / 2  # ... or once the course lies this far to the other side
STRAIGHT_RAD = math.radians(10.0)  # the course counts as straight ahead within this angle
STUCK_S = 2.0  # asking to move this long without getting on along the course: stuck
STUCK_PROGRESS_M = 0.05
STUCK_SPEED = 0.05  # m/s asked: "asking to move" (or facing something closer than BACK_OPEN_M)
SLOW_DIST_M = 1.0  # below this judged free distance (beyond panic_dist) the subject slows down
NEAR_AHEAD_M = 1.0  # the passage width is judged from what is seen this far ahead
MIN_SPEED_FRACTION = 0.3  # a narrow passage is crept through, not stopped in
SURPRISE_DROP_M = 0.6  # the free distance ahead fell by this much more than the motion explains
SURPRISE_NEAR_M = 1.2  # ... and is now this close: a surprise
TURN_AWAY_RAD_S = 0.6  # turn rate while pulling back
MOVE_TAU_S = 0.1  # a hand movement toward a new intent: ~0.3 s to 95 % (submovement durations)
COURSE_DIR_NOISE_RAD = math.radians(8.0)  # error of the subject's sense of where the course goes
SEED_STREAM = 1  # the camera's RNG stream (the course-direction error draws from stream 2)


def wrap(a: float) -> float:
    """The angle ``a`` (rad) wrapped to [-pi, pi].

    Parameters
    ----------
    a : float
        Angle, rad.

    Returns
    -------
    float
        The same direction in [-pi, pi], rad.
    """
    return math.atan2(math.sin(a), math.cos(a))


class DelayedPlace:
    """The robot's place as the monitor shows it: ``delay_s`` old.

    Parameters
    ----------
    delay_s : float
        Video latency, s.
    """

    def __init__(self, delay_s: float):
        self.delay_ns = int(round(delay_s * 1e9))
        self._buf: collections.deque = collections.deque()

    def push(self, t_ns: int, pose) -> None:
        """Keep the robot's pose at ``t_ns``.

        Parameters
        ----------
        t_ns : int
            Now, ns.
        pose : tuple of float
            The robot's (x m, y m, theta rad), world frame.
        """
        self._buf.append((t_ns, pose))

    def seen(self, t_ns: int):
        """The pose the monitor shows at ``t_ns``: the newest one at least ``delay_s`` old.

        Parameters
        ----------
        t_ns : int
            Now, ns.

        Returns
        -------
        tuple of float or None
            (x m, y m, theta rad), or None before the first pose is that old.
        """
        cutoff, buf = t_ns - self.delay_ns, self._buf
        while len(buf) > 1 and buf[1][0] <= cutoff:
            buf.popleft()
        return buf[0][1] if buf and buf[0][0] <= cutoff else None


def passage_width(view: View) -> float:
    """Judged width of the passage just ahead: nearest seen point on the left plus on the right
    among those less than ``NEAR_AHEAD_M`` ahead (inf when one side shows nothing).

    Parameters
    ----------
    view : View
        The frame the subject looks at.

    Returns
    -------
    float
        Judged width, m.
    """
    d, a = view.distances, view.angles
    ok = np.isfinite(d)
    along, side = d[ok] * np.cos(a[ok]), d[ok] * np.sin(a[ok])
    near = (along > 0.0) & (along < NEAR_AHEAD_M)
    left, right = side[near & (side > 0)], -side[near & (side < 0)]
    return float(left.min() + right.min()) if left.size and right.size else math.inf


class SimulatedOperator:
    """``see(t_ns, pose)`` feeds the camera; ``intend(t_ns)`` -> (v_des, omega_des);
    ``hand_targets(t_ns, intended, felt)`` -> where the hand holds the handles.

    Parameters
    ----------
    world : robot_sim.world.World
        The course (obstacles and the route it follows), m.
    params : OperatorParams
        The subject's parameters (docs/subjects.md).
    omega_max : float
        The largest turn rate the subject asks for, rad/s.
    half_width : float
        The robot's half-width, m: what the subject judges passages against.
    length : float
        The robot's length, m (the camera sits at its front).
    ray_caster : callable, optional
        The camera's ray caster (:class:`device_sim.perception.Camera`); default the readable
        :func:`robot_sim.lrf.ray_ranges`.
    """

    def __init__(
        self,
        world,
        params: OperatorParams,
        *,
        omega_max: float,
        half_width: float,
        length: float,
        ray_caster=ray_ranges,
    ):
        p = params
        self.world, self.params = world, p
        self.omega_max, self.half_width = float(omega_max), float(half_width)
        self.follower = CourseTracker(world.route)
        self.camera = Camera(
            fov_deg=p.fov_deg,
            view_range=p.view_range,
            latency_s=p.video_latency,
            bias=p.dist_bias,
            noise=p.dist_noise,
            rays=CAMERA_RAYS,
            mount_x=0.5 * length,
            frame_period_s=FRAME_PERIOD_S,
            rng=np.random.default_rng([p.seed, SEED_STREAM]),
            ray_caster=ray_caster,
        )
        self.place = DelayedPlace(p.video_latency)
        self.course_rng = np.random.default_rng([p.seed, SEED_STREAM + 1])
        self.force = ForceResponse(p)
        self.pending: collections.deque = collections.deque()  # (t_apply_ns, (v, omega))
        self.current = (0.0, 0.0)
        self.applied: collections.deque = collections.deque([(0, 0.0)])  # (t_ns, omega) asked from then on
        self.next_look_ns: int | None = None
        self.progress_mark = (0.0, 0.0)  # course progress and when it was last seen to grow
        self.back: list | None = None  # pull-back episode: [start s, turn start s, turn rad/s]
        self.last_ahead = (math.inf, 0)  # judged free distance ahead at the last look, its time
        self.backoffs = 0  # pull-back episodes: scared by the view, or ...
        self.stuck_backoffs = 0  # ... (of those) stuck: the robot did not get on
        self.surprises = 0
        self.done = False
        self._moved = [0.0, 0.0]  # where the hand's movement toward the intent has got (m)
        self._move_t_ns: int | None = None

    def see(self, t_ns: int, pose) -> None:
        """Feed the camera and the monitor's delayed place with the robot's pose at ``t_ns``.

        Parameters
        ----------
        t_ns : int
            Now, ns.
        pose : tuple of float
            The robot's (x m, y m, theta rad), world frame.
        """
        self.camera.capture(t_ns, self.world, pose)
        self.place.push(t_ns, pose)

    # ---- decisions -----------------------------------------------------------------------
    def course_direction(self, t_ns: int) -> float | None:
        """Where the course goes, relative to the heading the monitor shows (rad), or None.

        Parameters
        ----------
        t_ns : int
            Now, ns.

        Returns
        -------
        float or None
            Direction, rad (left positive); None before the monitor shows the robot or once
            the course is done.
        """
        pose = self.place.seen(t_ns)
        if pose is None:
            return None
        x, y, th = pose
        trk = self.follower
        trk.update(x, y)
        if trk.at_end():
            if not self.params.loop:
                self.done = True
                return None
            trk.restart()
        tx, ty = trk.point_at(trk.progress + self.params.preview)
        return wrap(math.atan2(ty - y, tx - x) - th + COURSE_DIR_NOISE_RAD * self.course_rng.standard_normal())

    def turn_to_come(self, t0_ns: int, t1_ns: int) -> float:
        """Efference copy: how far (rad) the subject's own asked turn rates, applied and pending,
        turn the robot between ``t0_ns`` (the frame it looks at) and ``t1_ns`` (when its new
        decision takes effect).

        Parameters
        ----------
        t0_ns, t1_ns : int
            Start and end of the interval, ns.

        Returns
        -------
        float
            Turn, rad.
        """
        steps = [*self.applied, *((t, cmd[1]) for t, cmd in self.pending), (t1_ns, 0.0)]
        total = 0.0
        for (ta, w), (tb, _) in zip(steps[:-1], steps[1:]):
            lo, hi = max(ta, t0_ns), min(tb, t1_ns)
            if hi > lo:
                total += w * (hi - lo) * 1e-9
        return total

    def choose(self, t_ns: int, view: View, course_dir: float, t_apply_ns: int) -> tuple[tuple[float, float], bool]:
        """(v, omega) from one look, and whether the look was a surprise.

        Parameters
        ----------
        t_ns : int
            Now, ns.
        view : View
            The frame on the monitor.
        course_dir : float
            Where the course goes relative to the shown heading, rad.
        t_apply_ns : int
            When the decision will take effect, ns.

        Returns
        -------
        tuple
            ((v m/s, omega rad/s), surprise: bool).
        """
        p, hw = self.params, self.half_width
        ahead = view.free_along(0.0, hw)
        last, t_last = self.last_ahead
        moved = max(self.current[0], 0.0) * (t_ns - t_last) * 1e-9
        surprise = ahead < SURPRISE_NEAR_M and ahead < last - moved - SURPRISE_DROP_M
        self.last_ahead = (ahead, t_ns)
        cands = view.angles[::CANDIDATE_STEP]
        free = np.array([view.free_along(float(a), hw) for a in cands])  # does the robot fit
        back = self.pull_back(t_ns, ahead, cands, free, course_dir)
        if back is not None:
            return back, surprise
        # the gap: open (judged free up to OPEN_M) and close to where the course goes
        score = np.minimum(free, OPEN_M) / OPEN_M - GAP_COURSE_WEIGHT * np.abs(cands - course_dir)
        passable = free >= PASS_M
        a = float(cands[passable][np.argmax(score[passable])] if passable.any() else cands[np.argmax(free)])
        # what is still to be turned once this decision acts: the view is from the frame's time
        a_left = wrap(a - self.turn_to_come(view.t_capture_ns, t_apply_ns))
        gain = min(p.steer_gain, 1.0 / p.correction_period)  # at most the whole turn in one period
        omega = max(-self.omega_max, min(self.omega_max, gain * a_left))
        along = view.free_along(a, hw)
        room = min(1.0, max(0.0, (along - p.panic_dist) / SLOW_DIST_M))
        width = passage_width(view)
        fits = 2.0 * (hw + p.margin)  # the robot with its margin on each side
        narrow = min(1.0, max(MIN_SPEED_FRACTION, (width - fits) / max(p.narrow_width - fits, 1e-6)))
        v = p.speed * room * narrow * max(0.0, math.cos(a_left))
        return (v, omega), surprise

    def stuck(self, t: float, ahead: float) -> bool:
        """The robot does not get on although the subject asks it to, or faces something closer
        than ``BACK_OPEN_M`` (the monitor's picture stands still: stuck, or creeping at a wall):
        no progress along the course for ``STUCK_S`` meanwhile.

        Parameters
        ----------
        t : float
            Now, s.
        ahead : float
            Judged free distance straight ahead, m.

        Returns
        -------
        bool
            Whether the subject judges the robot stuck.
        """
        prog, t_mark = self.progress_mark
        trying = self.current[0] >= STUCK_SPEED or ahead < BACK_OPEN_M
        if self.follower.progress > prog + STUCK_PROGRESS_M or not trying:
            self.progress_mark = (self.follower.progress, t)
            return False
        return t - t_mark > STUCK_S

    def pull_back(self, t_ns: int, ahead: float, cands: np.ndarray, free: np.ndarray, course_dir: float):
        """The pull-back episode: started when the judged free distance ahead is below
        ``panic_dist`` or the robot is stuck; ``-back_speed`` for ``back_time``, turning toward
        the course's direction (toward the side that looks more open when the course is
        straight ahead; the other way after ``BACK_FLIP_S`` without success, or once the
        course lies more than ``BACK_AWAY_RAD`` to the other side: a person does not turn its
        back on where it is going) until the way ahead looks open again.  None when not
        pulling back.

        Parameters
        ----------
        t_ns : int
            Now, ns.
        ahead : float
            Judged free distance straight ahead, m.
        cands : numpy.ndarray, shape (C,)
            Candidate directions relative to the heading, rad.
        free : numpy.ndarray, shape (C,)
            Judged free distance along each candidate, m.
        course_dir : float
            Where the course goes relative to the shown heading, rad.

        Returns
        -------
        tuple of float or None
            (v m/s, omega rad/s) while pulling back, else None.
        """
        p = self.params
        t = t_ns * 1e-9
        if self.back is None:
            scared = p.panic_dist > 0.0 and ahead < p.panic_dist
            if not (scared or self.stuck(t, ahead)):
                return None
            self.stuck_backoffs += not scared
            left = float(np.mean(np.minimum(free[cands > 0], OPEN_M)))
            right = float(np.mean(np.minimum(free[cands < 0], OPEN_M)))
            side = course_dir if abs(course_dir) > STRAIGHT_RAD else left - right
            self.back = [t, t, TURN_AWAY_RAD_S if side >= 0.0 else -TURN_AWAY_RAD_S]
            self.progress_mark = (self.follower.progress, t)
            self.backoffs += 1
        start, turn_start, turn = self.back
        if t - start >= p.back_time and ahead >= BACK_OPEN_M:
            self.back = None
            return None
        away = abs(course_dir) > BACK_AWAY_RAD and turn * course_dir < 0.0  # turning its back on the course
        if t - turn_start > BACK_FLIP_S or away:
            self.back = [start, t, -turn]
        return (-p.back_speed if t - start < p.back_time else 0.0), self.back[2]

    def intend(self, t_ns: int) -> tuple[float, float]:
        """The velocities the subject wants at ``t_ns``: a new look every correction period,
        acting a reaction delay later (later after a surprise).

        Parameters
        ----------
        t_ns : int
            Now, ns.

        Returns
        -------
        tuple of float
            (v_des m/s, omega_des rad/s).
        """
        p = self.params
        while self.pending and self.pending[0][0] <= t_ns:
            t_apply, self.current = self.pending.popleft()
            self.applied.append((t_apply, self.current[1]))
        while len(self.applied) > 1 and self.applied[1][0] < t_ns - 3_000_000_000:
            self.applied.popleft()  # older than any frame the subject can still be looking at
        if self.next_look_ns is None or t_ns >= self.next_look_ns:
            self.next_look_ns = t_ns + int(round(p.correction_period * 1e9))
            course_dir = self.course_direction(t_ns)
            view = self.camera.view(t_ns)
            if self.done:
                self.pending.clear()
                self.current = (0.0, 0.0)
            elif view is not None and course_dir is not None:
                t_apply = t_ns + int(round(p.reaction_delay * 1e9))
                if self.pending:
                    t_apply = max(t_apply, self.pending[-1][0])
                cmd, surprise = self.choose(t_ns, view, course_dir, t_apply)
                if surprise:  # frozen for longer: the decision acts later
                    self.surprises += 1
                    t_apply = max(t_apply, t_ns + int(round(p.surprise_delay * 1e9)))
                self.pending.append((t_apply, cmd))
        return self.current

    # ---- hand ------------------------------------------------------------------------------
    def hand_targets(self, t_ns: int, intended: tuple[float, float], felt: tuple[float, float]) -> tuple[float, float]:
        """The intended handle positions, reached by a smooth movement (first-order, time constant
        ``MOVE_TAU_S``: a correction is a submovement, not a step), plus the voluntary answer to
        the felt assist force.

        Parameters
        ----------
        t_ns : int
            Now, ns.
        intended : tuple of float
            Handle positions (x1, x2) that command the intended velocities, m.
        felt : tuple of float
            The assist force the motor applies now on each axis, N.

        Returns
        -------
        tuple of float
            Target handle positions (x1, x2), m.
        """
        if self._move_t_ns is None:
            self._moved = list(intended)
        else:
            a = 1.0 - math.exp(-(t_ns - self._move_t_ns) * 1e-9 / MOVE_TAU_S)
            for i in range(2):
                self._moved[i] += a * (intended[i] - self._moved[i])
        self._move_t_ns = t_ns
        d1, d2 = self.force.offsets(t_ns, felt)
        return self._moved[0] + d1, self._moved[1] + d2
