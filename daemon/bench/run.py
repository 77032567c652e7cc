"""Run the benchmark sections in order and collect their results (``ttc-assist bench``)."""

from __future__ import annotations

import os
import platform
import time

from daemon.bench.result import Section

PARTS = ("system", "assist", "transport", "virtual")  # system = device loop, end to end, memory
VIRTUAL_GOAL = 20.0  # simulated seconds per wall second (issue 6)


def virtual_section(quick: bool, overrides=(), echo=None) -> Section:
    """Simulated seconds per wall second of the full closed loop (1 kHz device physics included)."""
    from daemon.virtual import benchmark_virtual

    sim_s, repeats = (5.0, 1) if quick else (30.0, 5)
    r = benchmark_virtual(sim_s, repeats, overrides, echo=echo)
    s = Section("virtual time: full closed loop, 1 kHz device physics included")
    f = s.add("speed (median of runs)", r["median_speed"], "x", "real time", 1.0, f">= {VIRTUAL_GOAL:.0f}x")
    f.met = r["median_speed"] >= VIRTUAL_GOAL
    s.add("speed per CPU second", r["median_cpu_speed"], "x", "real time", 1.0)
    s.details = r
    s.notes.append(f"{repeats} fresh systems x {sim_s:.0f} simulated s, default config; load average "
                   f"{r['loadavg_before'][0]:.2f} before, {r['loadavg_after'][0]:.2f} after")
    return s


def run_bench(parts=PARTS, quick: bool = False, duration_s: float = 20.0, config_path=None, overrides=(),
              echo=None) -> dict:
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
        elif part == "transport":
            from daemon.bench import transport

            sections.append(transport.run(quick=quick, echo=echo))
        else:
            sections.append(virtual_section(quick, overrides, echo=echo))
    machine = {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(),
               "loadavg_before": load0, "loadavg_after": os.getloadavg(), "wall_s": time.monotonic() - t0,
               "quick": quick}
    return {"machine": machine, "sections": sections}
