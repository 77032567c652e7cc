"""Virtual-time speed: simulated seconds per wall (and CPU) second of the full closed loop.

The same default configuration runs with every compiled (numba) kernel switched off (the readable
numpy code alone, the fallback) and on (``[lrf] compiled``, ``[robot] compiled``, ``[proposed]
compiled``, ``[device] compiled``, the default), the two interleaved run by run in this process, so both see the same machine load; the ratio
compiled / readable is the figure that means something on a shared VM.  The compiled kernels
are warmed up (compiled or loaded from numba's cache) by a short run before the measured ones.

``python -m daemon.bench.virtual [--sim-s S] [--repeats N] [--set k=v] [--profile]``.
"""

from __future__ import annotations

import os
import statistics
from typing import Callable, Iterable

__all__ = ["COMPILED", "READABLE", "benchmark_virtual", "compare_kernels", "compare_parts"]

COMPILED = ("lrf.compiled=true", "robot.compiled=true", "proposed.compiled=true", "device.compiled=true")  # the default
READABLE = (
    "lrf.compiled=false",
    "robot.compiled=false",
    "proposed.compiled=false",
    "device.compiled=false",
)  # the fallback


def _one_run(cfg, sim_s: float, seed: int):
    from daemon.virtual import VirtualSystem

    system = VirtualSystem(cfg, seed=seed)
    return system, system.run(sim_s)


def benchmark_virtual(
    sim_s: float = 30.0,
    repeats: int = 5,
    overrides: Iterable[str] = (),
    seed: int = 0,
    echo: Callable[[str], None] | None = print,
) -> dict:
    """Simulated seconds per wall second of ``repeats`` fresh systems of ``sim_s`` virtual
    seconds each (one configuration).

    Parameters
    ----------
    sim_s : float, optional
        Virtual seconds per run.
    repeats : int, optional
        Fresh systems to run.
    overrides : iterable of str, optional
        Config overrides ``section.key=value``.
    seed : int, optional
        Latency-injection seed.
    echo : callable, optional
        Prints one line per run (None: silent).

    Returns
    -------
    dict
        ``speeds``/``cpu_speeds`` per run, their medians, the load average before and after.
    """
    from daemon import config as cfgmod

    cfg = cfgmod.load(None, list(overrides))
    load0 = os.getloadavg()
    speeds, cpu_speeds = [], []
    for i in range(repeats):
        system, r = _one_run(cfg, sim_s, seed)
        speeds.append(r.speed)
        cpu_speeds.append(r.cpu_speed)
        if echo:
            echo(
                f"run {i + 1}/{repeats}: {r.simulated_s:.1f} s simulated in {r.wall_s:.2f} s wall "
                f"= {r.speed:.1f}x real time ({r.cpu_speed:.1f}x per CPU second; {r.events} events; robot travelled "
                f"{system.robot.distance_m:.1f} m)"
            )
    out = {
        "sim_s": sim_s,
        "speeds": speeds,
        "median_speed": statistics.median(speeds),
        "cpu_speeds": cpu_speeds,
        "median_cpu_speed": statistics.median(cpu_speeds),
        "loadavg_before": load0,
        "loadavg_after": os.getloadavg(),
        "cpus": os.cpu_count(),
    }
    if echo:
        echo(
            f"median {out['median_speed']:.1f}x real time ({out['median_cpu_speed']:.1f}x per CPU second) over "
            f"{repeats} runs; load average {load0[0]:.2f} before, {out['loadavg_after'][0]:.2f} after"
        )
    return out


def compare_kernels(
    sim_s: float = 30.0,
    repeats: int = 5,
    overrides: Iterable[str] = (),
    seed: int = 0,
    echo: Callable[[str], None] | None = print,
) -> dict:
    """Readable vs compiled, interleaved: ``repeats`` rounds of one readable and one compiled
    run of ``sim_s`` virtual seconds each.

    Parameters
    ----------
    sim_s, repeats, overrides, seed, echo
        As for :func:`benchmark_virtual`.

    Returns
    -------
    dict
        ``readable`` and ``compiled``: the :func:`benchmark_virtual` dict of each (speeds per
        run in round order); ``ratio``: median compiled / median readable CPU speed;
        ``same_pose``: whether both ended at the same robot pose (same seed, same config).
    """
    from daemon import config as cfgmod

    cfgs = {
        "readable": cfgmod.load(None, [*READABLE, *overrides]),
        "compiled": cfgmod.load(None, [*COMPILED, *overrides]),
    }
    _one_run(cfgs["compiled"], min(1.0, sim_s), seed)  # warm-up: numba compiles or loads its cache
    runs: dict[str, list] = {k: [] for k in cfgs}
    poses: dict[str, tuple] = {}
    load0 = os.getloadavg()
    for i in range(repeats):
        for kind, cfg in cfgs.items():
            system, r = _one_run(cfg, sim_s, seed)
            runs[kind].append(r)
            poses[kind] = tuple(system.robot.state_xy)
            if echo:
                echo(
                    f"round {i + 1}/{repeats} {kind:8s}: {r.simulated_s:.1f} s simulated in {r.wall_s:.2f} s wall = "
                    f"{r.speed:.1f}x real time ({r.cpu_speed:.1f}x per CPU second)"
                )
    out = {
        "sim_s": sim_s,
        "repeats": repeats,
        "loadavg_before": load0,
        "loadavg_after": os.getloadavg(),
        "cpus": os.cpu_count(),
    }
    for kind, rs in runs.items():
        out[kind] = {
            "speeds": [r.speed for r in rs],
            "cpu_speeds": [r.cpu_speed for r in rs],
            "median_speed": statistics.median(r.speed for r in rs),
            "median_cpu_speed": statistics.median(r.cpu_speed for r in rs),
        }
    out["ratio"] = out["compiled"]["median_cpu_speed"] / out["readable"]["median_cpu_speed"]
    out["same_pose"] = poses["readable"] == poses["compiled"]
    if echo:
        echo(
            f"median per CPU second: readable {out['readable']['median_cpu_speed']:.1f}x, compiled "
            f"{out['compiled']['median_cpu_speed']:.1f}x real time (ratio {out['ratio']:.2f}); same final pose: "
            f"{out['same_pose']}; load average {load0[0]:.2f} before, {out['loadavg_after'][0]:.2f} after"
        )
    return out


DEVICE_BATCH = 50  # device ticks per timed sample (one tick is a few µs: the timer's own cost stays small)


def compare_parts(calls: int = 400, seed: int = 0) -> dict:
    """CPU time per call of each compiled part against its readable twin, interleaved call by
    call on the same inputs (robot poses drawn over the shipped course, default parameters).

    Parts: the LRF ray caster, the footprint clearance, the proposed assist step (N arcs and
    the current motion on the scan at the pose, its own case and filters per implementation)
    and the device tick (both axes; timed over batches of :data:`DEVICE_BATCH` ticks of seeded
    force commands and hand targets, each device keeping its own state).

    Parameters
    ----------
    calls : int, optional
        Calls of each implementation per part.
    seed : int, optional
        Seed of the poses and of the device inputs.

    Returns
    -------
    dict
        ``{part: {"readable_us", "compiled_us", "ratio", "calls", "disagreements"}}`` (medians
        per call, CPU µs; ratio = readable / compiled; disagreements: calls whose results differ,
        bit for bit for the caster and the device, to 1e-12 for the clearance, to
        :data:`daemon.bench.assist.RTOL` for the assist step).
    """
    import dataclasses
    import math
    import operator
    import time

    import numpy as np

    from daemon import config as cfgmod
    from daemon.laws import vars_of
    from daemon.assist import ProposedAssist
    from daemon.bench.assist import compare_outputs
    from device_sim.device import HapticDevice
    from robot_sim import collision, collision_numba, lrf, lrf_numba
    from robot_sim.world import load_world

    cfg = cfgmod.load(None, [])
    world, r, p = load_world(cfg.robot.world), cfg.robot, cfg.lrf
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = world.bounds()
    poses = [(rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(-np.pi, np.pi)) for _ in range(calls)]
    angles = lrf.beam_angles(p)

    def rays(impl, i):
        sx, sy, sth = lrf.sensor_pose(poses[i], p)
        return impl((sx, sy), sth + angles, world.segments, world.circles)

    scans = []
    for pose in poses:
        s = lrf.cast(world, pose, p, rng)
        pts = lrf.scan_to_points(s.angles, s.ranges, p.mount_x, p.mount_y, p.mount_yaw)
        scans.append((pts, float(rng.uniform(0.1, 0.45)), float(rng.uniform(-0.5, 0.5)), 0.025))
    kinds = ("readable", "compiled")
    params = vars_of(cfg.proposed)
    laws = {
        k: ProposedAssist(
            half_width=r.D, length=r.length, f_max=cfg.device.f_max, **{**params, "compiled": k == "compiled"}
        )
        for k in kinds
    }
    devices = {
        k: HapticDevice(
            dataclasses.replace(cfg.device, compiled=k == "compiled"),
            cfg.operator,
            V_max=r.V_max,
            Omega_max=r.Omega_max,
        )
        for k in kinds
    }
    for dev in devices.values():
        dev.activate()
    dt = 1.0 / cfg.device.rate_hz
    forces = rng.normal(0.0, 1.5, (calls, DEVICE_BATCH, 2)).tolist()
    targets = rng.normal(0.0, 0.02, (calls, DEVICE_BATCH, 2)).tolist()

    def device(k, i):
        step = devices[k].step
        for (f1, f2), (x1, x2) in zip(forces[i], targets[i]):
            out = step(dt, f1, f2, x1, x2)
        return out

    parts = {
        f"LRF ray caster ({p.beams} beams, {world.segments.shape[0]} segments, {world.circles.shape[0]} circles)": (
            lambda i: rays(lrf.ray_ranges, i),
            lambda i: rays(lrf_numba.ray_ranges, i),
            1,
            np.array_equal,  # bit-identical
        ),
        "footprint clearance": (
            lambda i: collision.clearance(world, poses[i], r.D, r.length),
            lambda i: collision_numba.clearance(world, poses[i], r.D, r.length),
            1,
            lambda a, b: math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-15),
        ),
        f"assist step (N = {cfg.proposed.N} arcs and the current motion, the scan at the pose)": (
            lambda i: laws["readable"].step(*scans[i]),
            lambda i: laws["compiled"].step(*scans[i]),
            1,
            lambda a, b: not compare_outputs(a, b),  # rtol 1e-9, case and arc exactly
        ),
        "device tick (both axes: plant, encoder, filter, DOB, RFOB, force control)": (
            lambda i: device("readable", i),
            lambda i: device("compiled", i),
            DEVICE_BATCH,
            operator.eq,  # bit-identical
        ),
    }
    out = {}
    for name, (readable, compiled, per_sample, agree) in parts.items():
        readable(0), compiled(0)  # numba compiles or loads its cache; both stateful twins advance alike
        times: dict[str, list[float]] = {"readable": [], "compiled": []}
        disagreements = 0
        for i in range(calls):
            got = {}
            for kind, fn in (("readable", readable), ("compiled", compiled)):
                c0 = time.thread_time_ns()
                got[kind] = fn(i)
                times[kind].append((time.thread_time_ns() - c0) * 1e-3 / per_sample)
            disagreements += not agree(got["readable"], got["compiled"])
        med = {k: statistics.median(v) for k, v in times.items()}
        out[name] = {
            "readable_us": med["readable"],
            "compiled_us": med["compiled"],
            "ratio": med["readable"] / med["compiled"] if med["compiled"] > 0 else float("inf"),
            "calls": calls,
            "disagreements": disagreements,
        }
    return out


def _main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(
        prog="python -m daemon.bench.virtual",
        description="Virtual-time speed of the closed loop: readable vs compiled kernels.",
    )
    ap.add_argument("--sim-s", type=float, default=30.0, help="virtual seconds per run")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="config override a.b=value")
    ap.add_argument("--profile", action="store_true", help="cProfile one run, top 30 by own time")
    args = ap.parse_args(argv)
    if args.profile:
        import cProfile
        import pstats

        from daemon import config as cfgmod
        from daemon.virtual import VirtualSystem

        system = VirtualSystem(cfgmod.load(None, args.overrides))
        prof = cProfile.Profile()
        prof.enable()
        system.run(args.sim_s)
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(30)
        return 0
    for name, r in compare_parts().items():
        print(
            f"{name}: readable {r['readable_us']:.1f} us, compiled {r['compiled_us']:.1f} us, ratio {r['ratio']:.1f}, "
            f"{r['disagreements']} of {r['calls']} calls disagree"
        )
    compare_kernels(args.sim_s, args.repeats, args.overrides)
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
