"""Benchmark section "moving obstacles": tracking plus the moving TTC per scan against the static step.

What is measured.  :meth:`daemon.assist.ProposedAssist.step` with ``proposed.moving_obstacles =
true`` (the tracker of :mod:`daemon.assist.tracking` on every scan, then the paper's TTC over
the scan and the moving TTC of :mod:`daemon.assist.ttc_moving` over every mover, for the current
motion and the N = 21 arcs), once per scan as the assist node calls it, on the LRF emulator's
scans (1081 beams, noise on, no-return beams dropped) of a 16 m x 10 m hall crossed by 0, 5 and
20 people (:mod:`robot_sim.movers`, seeded back-and-forth walks at 0.3-1.5 m/s across the
robot's way), the robot driving straight through at 0.3 m/s, 40 Hz.

Against what.  The same step with the prediction off (the paper's method, today's step) on the
same scans, at the same time: the two laws are stepped alternately scan by scan (which one goes
first alternating), so that drift of a shared machine hits both alike.  The figures are the
moving step's median and 99th percentile per scan in thread CPU time (what the step costs,
whatever else the machine runs) and in wall time (what it takes on this machine now), each
against the static step; the goal is on the CPU p99: at most 20 % of the 25 ms scan period, a
5x margin.  The number of movers actually
predicted per scan (mean) is reported next to it: the 20 people are not all in view at once.
Benchmarks are not tests: nothing here asserts a time.
"""

from __future__ import annotations

import math
import time

import numpy as np

from daemon import config as config_mod
from daemon.bench.result import Section
from daemon.laws import make_assist
from daemon.tracking_eval import person
from robot_sim.kinematics import integrate_arc
from robot_sim.lrf import cast, make_rng, scan_to_points
from robot_sim.world import World

CROWDS = (0, 5, 20)
PERIOD_S = 0.025  # the LRF's 40 Hz
GOAL_SHARE = 0.2  # of the scan period


def hall(n_people: int, seed: int = 0) -> World:
    """A 16 m x 10 m hall with ``n_people`` walking back and forth across the robot's way
    (x in [1.5, 12] m, lines 3-7 m long, 0.3-1.5 m/s, seeded phases)."""
    rng = np.random.default_rng(seed)
    walls = [(-2.0, -5.0, 14.0, -5.0), (14.0, -5.0, 14.0, 5.0), (14.0, 5.0, -2.0, 5.0), (-2.0, 5.0, -2.0, -5.0)]
    movers = []
    for i in range(n_people):
        x, y = rng.uniform(1.5, 12.0), rng.uniform(-1.0, 1.0)
        half, yaw = 0.5 * rng.uniform(3.0, 7.0), rng.uniform(-0.6, 0.6) + 0.5 * math.pi
        a = (x - half * math.cos(yaw), y - half * math.sin(yaw))
        b = (x + half * math.cos(yaw), y + half * math.sin(yaw))
        movers.append(person(f"p{i}", [a, b], rng.uniform(0.3, 1.5), phase=rng.uniform(0.0, 2.0 * half)))
    return World.from_arrays(walls, movers=movers, start_pose=(0.0, 0.0, 0.0), name=f"hall-{n_people}")


def scans(world: World, n: int, cfg) -> list[tuple[np.ndarray, float, float, float]]:
    """``n`` scans along a straight 0.3 m/s drive: (points, v, omega, dt) as the node passes them."""
    lrf = cfg.lrf
    rng = make_rng(lrf)
    pose = tuple(world.start_pose)
    out = []
    for k in range(n):
        scan = cast(world.at(k * PERIOD_S), pose, lrf, rng)
        out.append(
            (scan_to_points(scan.angles, scan.ranges, lrf.mount_x, lrf.mount_y, lrf.mount_yaw), 0.3, 0.0, PERIOD_S)
        )
        pose = integrate_arc(*pose, 0.3, 0.0, PERIOD_S)
    return out


def measure(inputs, cfg) -> dict:
    """Step the static and the moving law alternately over ``inputs``; wall and thread-CPU times in us."""
    laws = {"static": make_assist(cfg.replace("proposed", moving_obstacles=False)), "moving": make_assist(cfg)}
    times = {f"{name}_{kind}": [] for name in laws for kind in ("wall", "cpu")}
    movers = []
    for k, (pts, v, w, dt) in enumerate(inputs):
        for name in ("static", "moving") if k % 2 == 0 else ("moving", "static"):
            c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
            laws[name].step(pts, v, w, dt)
            t1, c1 = time.perf_counter_ns(), time.thread_time_ns()
            times[f"{name}_wall"].append((t1 - t0) / 1000.0)
            times[f"{name}_cpu"].append((c1 - c0) / 1000.0)
        movers.append(int(laws["moving"].moving.tracks.mover.sum()))
    warm = min(40, len(inputs) // 4)  # the first second: tracks are born and confirmed
    return {
        **{
            f"{n}_{q}": float(np.percentile(t[warm:], p))
            for n, t in times.items()
            for q, p in (("median", 50), ("p99", 99))
        },
        "movers_mean": float(np.mean(movers[warm:])),
        "movers_max": int(np.max(movers[warm:])),
    }


def run(quick: bool = False, echo=None) -> Section:
    """The section (module doc)."""
    cfg = config_mod.load().replace("proposed", moving_obstacles=True)
    n_scans = 120 if quick else 800
    s = Section("moving obstacles: tracking + moving TTC per scan (proposed step, N = 21, 1081 beams)")
    details = {}
    for crowd in CROWDS:
        r = measure(scans(hall(crowd), n_scans, cfg), cfg)
        details[crowd] = r
        pre = f"{crowd} people: moving step"
        s.add(f"{pre} CPU, median", r["moving_cpu_median"], "us", "static step", r["static_cpu_median"])
        f = s.add(f"{pre} CPU, p99", r["moving_cpu_p99"], "us", "static step", r["static_cpu_p99"])
        f.goal, f.met = f"<= {GOAL_SHARE:.0%} of the 25 ms period", r["moving_cpu_p99"] <= GOAL_SHARE * PERIOD_S * 1e6
        s.add(f"{pre} wall, median", r["moving_wall_median"], "us", "static step", r["static_wall_median"])
        s.add(f"{pre} wall, p99", r["moving_wall_p99"], "us", "static step", r["static_wall_p99"])
        s.add(f"{crowd} people: movers predicted per scan (mean, max {r['movers_max']})", r["movers_mean"], "")
        if echo:
            echo(f"moving obstacles: {crowd} people done")
    s.details = details
    s.notes.append(f"{n_scans} scans per crowd, the first {min(40, n_scans // 4)} (tracks being born) not counted")
    return s
