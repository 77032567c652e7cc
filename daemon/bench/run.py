"""Run the benchmark sections in order and collect their results (``ttc-assist bench``)."""

from __future__ import annotations

import os
import platform
import time

from daemon.bench.result import Section

PARTS = ("system", "assist", "moving", "transport", "virtual", "executors")  # system = device loop, end to end, memory
VIRTUAL_GOALS = {"readable": 20.0, "compiled": 50.0}  # simulated seconds per CPU second


def virtual_section(quick: bool, overrides=(), echo=None) -> Section:
    """Simulated seconds per CPU second of the full closed loop (1 kHz device physics included),
    readable numpy code alone and with the compiled kernels, interleaved in one run."""
    from daemon.bench.virtual import COMPILED, READABLE, compare_kernels, compare_parts

    sim_s, repeats = (3.0, 1) if quick else (30.0, 5)
    r = compare_kernels(sim_s, repeats, overrides, echo=echo)
    s = Section("virtual time: full closed loop, 1 kHz device physics included")
    for kind, goal in VIRTUAL_GOALS.items():
        f = s.add(f"{kind} speed per CPU second", r[kind]["median_cpu_speed"], "x", "real time", 1.0, f">= {goal:.0f}x")
        f.met = r[kind]["median_cpu_speed"] >= goal
        s.add(f"{kind} speed per wall second", r[kind]["median_speed"], "x", "real time", 1.0)
    s.add("compiled / readable (CPU)", r["ratio"], "x", "readable", 1.0)
    for part, t in compare_parts().items():
        s.add(f"{part}, compiled", t["compiled_us"], "us", "readable", t["readable_us"])
    s.details = r
    s.notes.append(
        f"{repeats} rounds of one readable and one compiled fresh system x {sim_s:.0f} simulated s, "
        f"default config; readable = {', '.join(READABLE)}; compiled (the default) = {', '.join(COMPILED)}; same final pose: {r['same_pose']}; "
        f"load average {r['loadavg_before'][0]:.2f} before, {r['loadavg_after'][0]:.2f} after"
    )
    return s


def run_bench(
    parts=PARTS, quick: bool = False, duration_s: float = 20.0, config_path=None, overrides=(), echo=None
) -> dict:
    """Run ``parts`` (sequentially: each must have the machine to itself) and return
    ``{"machine": {...}, "sections": [Section, ...]}``."""
    unknown = [p for p in parts if p not in PARTS]
    if unknown:
        raise ValueError(f"unknown benchmark part(s) {', '.join(unknown)}; choose from {', '.join(PARTS)}")
    sections: list[Section] = []
    t0 = time.monotonic()
    load0 = os.getloadavg()
    for part in PARTS:
        if part not in parts:
            continue
        if part == "system":
            from daemon.bench import system

            sections += system.run(duration_s, overrides, echo=echo, quick=quick, config_path=config_path)
        elif part == "assist":
            from daemon.bench import assist

            sections.append(assist.run(quick=quick, echo=echo))
        elif part == "moving":
            from daemon.bench import moving

            sections.append(moving.run(quick=quick, echo=echo))
        elif part == "transport":
            from daemon.bench import transport

            sections.append(transport.run(quick=quick, echo=echo))
        elif part == "executors":
            from daemon.bench import executors

            sections.append(executors.run(quick=quick, echo=echo))
        else:
            sections.append(virtual_section(quick, overrides, echo=echo))
    machine = {
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "loadavg_before": load0,
        "loadavg_after": os.getloadavg(),
        "wall_s": time.monotonic() - t0,
        "quick": quick,
    }
    return {"machine": machine, "sections": sections}
