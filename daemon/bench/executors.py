"""``ttc-assist bench --only executors``: the cost of the executors of daemon/executor.py.

One invocation runs the same set of virtual-time runs (proposed assist, subjects A.., short
laps) on the serial executor, the process pool with 1 and 2 workers and a Dask LocalCluster
with 1 and 2 workers, one after the other, and reports

- runs per CPU-second of the whole process tree (this process + every worker, start-up
  included: a pool or a cluster costs its processes' imports), as a ratio to the serial run;
- the wall-clock scaling of the sweep from 1 to 2 workers (wall(1 worker) / wall(2 workers)) per
  executor kind, on a machine whose other load is stated (load average before and after);
- whether every executor returned the same results (it must: the runs are seeded).

This process has run one short lap before the measurement (imports, compiled kernels loaded),
so the serial run is warm; pool workers are forked from it (Linux) and start warm, Dask's
workers are spawned and pay their imports and kernel loading: that is part of their cost.
"""

from __future__ import annotations

import os
import resource
import time

from daemon.bench.result import Section

CONFIGS = (("serial", 1), ("pool", 1), ("pool", 2), ("dask", 1), ("dask", 2))


def _snapshot(proc) -> tuple[float, dict, float]:
    """(CPU s of this process, {pid: CPU s} of its live descendants, CPU s of reaped children)."""
    live = {}
    for c in proc.children(recursive=True):
        try:
            live[c.pid] = sum(c.cpu_times()[:2])
        except Exception:  # exited between the listing and the read: counted once reaped
            pass
    reaped = resource.getrusage(resource.RUSAGE_CHILDREN)
    return sum(proc.cpu_times()[:2]), live, reaped.ru_utime + reaped.ru_stime


def _cpu_between(a, b) -> float:
    return b[0] - a[0] + sum(v - a[1].get(pid, 0.0) for pid, v in b[1].items()) + b[2] - a[2]


def measure(kind: str, workers: int, job_list: list) -> dict:
    """Wall and CPU seconds of ``job_list`` on one executor, start-up included, shut-down not."""
    import psutil

    from daemon import executor
    from daemon.tune.study import run_row

    proc = psutil.Process()
    before, t0 = _snapshot(proc), time.monotonic()
    with executor.make(kind, workers) as ex:
        rows = list(ex.map(run_row, job_list))
        after, wall = _snapshot(proc), time.monotonic() - t0  # the workers are alive: read them now
    cpu, own = _cpu_between(before, after), after[0] - before[0]
    return {"kind": kind, "workers": workers, "wall_s": wall, "cpu_s": cpu, "own_cpu_s": own, "rows": rows}


def run(quick: bool = False, echo=None) -> Section:
    from daemon.experiment import RunSpec
    from device_sim.subjects import population

    n_runs, sim_s = (4, 4.0) if quick else (8, 20.0)
    job_list = [(RunSpec(s, "proposed", 0, time_limit_s=sim_s), None, ()) for s in population(n_runs)]
    from daemon.tune.study import run_row

    run_row((RunSpec("A", "proposed", 0, time_limit_s=1.0), None, ()))  # imports and kernels loaded once
    load0 = os.getloadavg()
    results = []
    for kind, workers in CONFIGS:
        if echo:
            echo(f"executors: {n_runs} runs of {sim_s:g} s on {kind} x {workers} ...")
        results.append(measure(kind, workers, job_list))
    load1 = os.getloadavg()
    by = {(r["kind"], r["workers"]): r for r in results}
    serial = by[("serial", 1)]
    s = Section("executors: runs per CPU-second and scaling from 1 to 2 workers")
    for r in results:
        s.add(
            f"{r['kind']} x {r['workers']}: runs per CPU-second",
            n_runs / r["cpu_s"],
            "1/s",
            "serial",
            n_runs / serial["cpu_s"],
        )
    for r in results:  # how much of the machine the runs got: 2 workers can only scale on 2 free cores
        s.add(f"{r['kind']} x {r['workers']}: cores used (CPU s / wall s)", r["cpu_s"] / r["wall_s"], "cores")
    for kind in ("pool", "dask"):
        w1, w2 = by[(kind, 1)]["wall_s"], by[(kind, 2)]["wall_s"]
        s.add(f"{kind}: wall time of the sweep, 2 workers", w2, "s", "1 worker", w1)
        s.add(f"{kind}: speed-up 1 -> 2 workers", w1 / w2, "x", "ideal", 2.0)
    same = all(repr(r["rows"]) == repr(serial["rows"]) for r in results)  # repr: NaN equals NaN
    s.notes.append(
        f"{n_runs} runs (subjects A..{population(n_runs)[-1]}, proposed, course, {sim_s:g} s laps) per executor, "
        f"one after the other in this order: {', '.join(f'{k} x {w}' for k, w in CONFIGS)}; CPU = this process + "
        f"its worker processes, start-up included, shut-down not; {os.cpu_count()} CPUs, load average {load0[0]:.2f} before, "
        f"{load1[0]:.2f} after (other work on the machine slows the 2-worker runs); same results on every executor: {same}"
    )
    s.details = {"runs": [{k: v for k, v in r.items() if k != "rows"} for r in results], "same_results": same}
    return s
