"""The tracker against the simulator's ground truth (tables in docs/moving.md).

A robot drives a constant (v, omega) through a world with movers (:mod:`robot_sim.movers`);
every scan is cast by the LRF emulation (:func:`robot_sim.lrf.cast`, with its range noise) from
the robot's exact pose, turned into robot-frame points and fed to
:class:`daemon.assist.tracking.Tracker` with the odometry (v, omega, dt).  The truth
(:meth:`robot_sim.world.World.mover_states`) is taken into the robot frame
(:func:`robot_sim.movers.to_robot_frame`) and compared with the tracks:

* a mover is *seen* in a scan when it lies within the tracker's ``max_range`` and at least
  ``min_points`` scan points lie within its radius + 0.05 m of its centre; it is *due* once it has been seen in each of the last 10 scans;
* tracks and movers are matched one to one (``linear_sum_assignment`` on the distance, at most
  ``MATCH_DIST``); a due mover walking at ``mover_speed`` or faster that is not matched to a
  track predicted as a mover (:attr:`Tracks.mover`) is *missed*; a track predicted as a mover
  matched to no mover is *false*;
* position and velocity errors are over the matched pairs of confirmed tracks.

Time is the scan counter times the scan period: nothing here reads a clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from daemon.assist.tracking import Tracker, TrackerParams
from robot_sim import lrf as lrf_mod
from robot_sim.kinematics import integrate_arc
from robot_sim.movers import Mover, to_robot_frame
from robot_sim.params import LrfParams
from robot_sim.world import World

MATCH_DIST = 0.5  # m: a track farther than this from every mover is not that mover
DUE_SCANS = 10  # a mover seen in this many consecutive scans should be tracked


@dataclass(frozen=True)
class Drive:
    """A test drive: a world, the robot's start pose and constant (v m/s, omega rad/s), its length (s)."""

    name: str
    world: World
    v: float
    omega: float
    duration: float


@dataclass(frozen=True)
class Score:
    """Counts over the scans and errors over the matched pairs (m, m/s)."""

    scans: int
    due: int
    due_moving: int
    missed: int
    false: int
    pairs: int
    pos_median: float
    pos_p95: float
    vel_median: float
    vel_p95: float

    def row(self) -> str:
        """One Markdown table row."""
        return (
            f"| {self.scans} | {self.due} | {self.due_moving} | {self.missed} ({100 * self.missed / max(self.due_moving, 1):.1f} %) | "
            f"{self.false} | "
            f"{self.pairs} | {self.pos_median:.3f} | {self.pos_p95:.3f} | {self.vel_median:.3f} | {self.vel_p95:.3f} |"
        )


def person(
    name: str, waypoints, speed: float, mode: str = "back_and_forth", delay: float = 0.0, phase: float = 0.0
) -> Mover:
    """A person: a circle of 0.3 m diameter."""
    return Mover(name, "circle", (0.3, 0.3), np.asarray(waypoints, dtype=float), speed, mode, delay, phase)


def cart(name: str, waypoints, speed: float, mode: str = "back_and_forth") -> Mover:
    """A cart: a 0.8 m x 0.5 m box."""
    return Mover(name, "box", (0.8, 0.5), np.asarray(waypoints, dtype=float), speed, mode)


def corridor_drive(n_people: int = 2, seed: int = 0) -> Drive:
    """Straight at 0.3 m/s down a 5 m wide corridor: one person walking toward the robot, a cart
    crossing, ``n_people`` people crossing at 0.3-1.5 m/s (seeded), one static box."""
    rng = np.random.default_rng(seed)
    walls = [(-1.0, 2.5, 16.0, 2.5), (-1.0, -2.5, 16.0, -2.5)]
    box = [(7.0, -1.5, 7.6, -1.5), (7.6, -1.5, 7.6, -1.1), (7.6, -1.1, 7.0, -1.1), (7.0, -1.1, 7.0, -1.5)]
    movers = [person("toward", [(12.0, 0.6), (1.5, 0.6)], 0.8, "once"), cart("cart", [(9.0, 2.0), (9.0, -2.0)], 0.5)]
    for i in range(n_people):
        x = rng.uniform(3.0, 12.0)
        movers.append(person(f"cross{i}", [(x, 2.1), (x, -2.1)], rng.uniform(0.3, 1.5), phase=rng.uniform(0.0, 4.0)))
    world = World.from_arrays(walls + box, movers=movers, name="corridor")
    return Drive("corridor", world, 0.3, 0.0, 12.0)


def turning_drive() -> Drive:
    """An arc (0.25 m/s, 0.15 rad/s) in an open 12 m x 12 m room with three people walking diagonals."""
    walls = [(-6.0, -6.0, 6.0, -6.0), (6.0, -6.0, 6.0, 6.0), (6.0, 6.0, -6.0, 6.0), (-6.0, 6.0, -6.0, -6.0)]
    movers = [
        person("p0", [(4.0, -3.0), (1.0, 4.0)], 0.7),
        person("p1", [(5.0, 3.0), (-2.0, 5.0)], 1.2),
        person("p2", [(3.0, 0.5), (5.0, -4.0)], 0.4),
    ]
    world = World.from_arrays(walls, movers=movers, start_pose=(-3.0, -2.0, 0.0), name="room")
    return Drive("room", world, 0.25, 0.15, 12.0)


def evaluate(drive: Drive, params: TrackerParams | None = None, lrf: LrfParams | None = None) -> Score:
    """Drive, track and score (module doc).

    Parameters
    ----------
    drive : Drive
        World, motion and duration.
    params : TrackerParams, optional
        The tracker's parameters.
    lrf : LrfParams, optional
        The scanner (default: the shipped one, numpy caster, seed 0).

    Returns
    -------
    Score
    """
    lrf = lrf or LrfParams(compiled=False)
    tracker = Tracker(params)
    rng = lrf_mod.make_rng(lrf)
    dt = 1.0 / lrf.rate_hz
    pose = tuple(drive.world.start_pose)
    seen_run = np.zeros(len(drive.world.movers), dtype=int)
    radius = np.array([0.5 * max(m.size) for m in drive.world.movers])
    due = due_moving = missed = false = 0
    pos_err, vel_err = [], []
    n_scans = int(round(drive.duration / dt))
    for k in range(n_scans):
        t = k * dt
        if k:
            pose = integrate_arc(*pose, drive.v, drive.omega, dt)
        scan = lrf_mod.cast(drive.world.at(t), pose, lrf, rng)
        pts = lrf_mod.scan_to_points(scan.angles, scan.ranges, lrf.mount_x, lrf.mount_y, lrf.mount_yaw)
        tracks, _ = tracker.step(pts, drive.v, drive.omega, dt if k else 0.0)
        truth = to_robot_frame(drive.world.mover_states(t), pose)
        near = np.linalg.norm(pts[None, :, :] - truth[:, None, :2], axis=2) <= (radius + 0.05)[:, None]
        in_range = np.hypot(truth[:, 0], truth[:, 1]) - radius <= tracker.params.max_range
        seen = (near.sum(axis=1) >= tracker.params.min_points) & in_range
        seen_run = np.where(seen, seen_run + 1, 0)
        is_due = seen_run >= DUE_SCANS
        conf = np.flatnonzero(tracks.confirmed)
        dist = np.linalg.norm(tracks.state[conf, None, :2] - truth[None, :, :2], axis=2)
        rows, cols = linear_sum_assignment(np.where(dist <= MATCH_DIST, dist, 1e9)) if dist.size else ((), ())
        ok = [(r, c) for r, c in zip(rows, cols) if dist[r, c] <= MATCH_DIST]
        matched_track = {conf[r] for r, _ in ok}
        due += int(is_due.sum())
        moving = np.hypot(truth[:, 2], truth[:, 3]) >= tracker.params.mover_speed
        predicted = {c for r, c in ok if tracks.mover[conf[r]]}
        missed += sum(1 for i in np.flatnonzero(is_due & moving) if i not in predicted)
        due_moving += int((is_due & moving).sum())
        false += sum(1 for i in np.flatnonzero(tracks.mover) if i not in matched_track)
        for r, c in ok:
            pos_err.append(dist[r, c])
            vel_err.append(float(np.linalg.norm(tracks.state[conf[r], 2:] - truth[c, 2:])))
    pe, ve = np.asarray(pos_err), np.asarray(vel_err)
    q = lambda a, p: float(np.percentile(a, p)) if a.size else math.nan  # noqa: E731
    return Score(n_scans, due, due_moving, missed, false, pe.size, q(pe, 50), q(pe, 95), q(ve, 50), q(ve, 95))


TABLE_HEAD = (
    "| drive | scans | movers due | moving | missed | false movers | pairs | pos. median m | pos. p95 m | vel. median m/s | vel. p95 m/s |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|"
)


def main() -> None:  # pragma: no cover - writes the table of docs/moving.md
    """Print the ground-truth table of docs/moving.md."""
    print(TABLE_HEAD)
    for drive in (corridor_drive(2), corridor_drive(5, seed=1), turning_drive()):
        print(f"| {drive.name} ({len(drive.world.movers)} movers) " + evaluate(drive).row())


if __name__ == "__main__":  # pragma: no cover
    main()
