"""The reference loop: only sleeps to the same deadlines as a node loop, does nothing else.

``python -m daemon.bench.refloop --period-us 1000 --duration 20 --spin-us 0`` runs the project's
:class:`~daemon.runtime.loop.LoopRunner` on the same :class:`~daemon.runtime.clock.RealClock`
(same timer slack, same spin, same scheduling policy) with an empty step, in its own process, and prints one JSON
object: the runner's statistics over the whole run plus the process's CPU share.  Run next to
the real device process, its wake-up latency is what the machine alone costs a 1 kHz loop at
that moment; the device loop's excess over it is what the node (its step, its Zenoh threads,
its GIL) costs.  With ``--samples`` each line read on standard input is answered at once with one
JSON line of the loop's running totals (``ticks_total``, ``missed_total``): a test reads them at
the edges of its own windows, so the reference is judged over exactly those windows; the end of
standard input then ends the run before ``--duration``.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

from daemon.runtime.clock import RealClock
from daemon.runtime.loop import LoopRunner


def answer_samples(loop: LoopRunner, lines, out) -> None:
    """For each line of ``lines``, write the loop's running totals to ``out`` as one JSON line."""
    for _ in lines:
        json.dump({"ticks_total": loop.ticks_total, "missed_total": loop.missed_total}, out)
        out.write("\n")
        out.flush()


def run_reference_loop(
    period_s: float, duration_s: float, spin_us: int, rt_priority: int = 0, samples: bool = False
) -> dict:
    """Run the empty loop for ``duration_s`` and return its stats (window = the whole run);
    with ``samples``, answer standard input's lines meanwhile (:func:`answer_samples`) and end
    at its end if that comes first."""
    loop = LoopRunner(
        RealClock(spin_ns=spin_us * 1000),
        period_s,
        lambda t_ns, dt: None,
        name="ref-loop",
        window_s=duration_s + 1.0,
        rt_priority=rt_priority,
    )
    stop = threading.Event()
    cpu0, wall0 = time.process_time(), time.monotonic()
    thread = loop.start_thread(stop)
    if samples:  # the end of standard input ends the run early

        def answer_then_stop():
            answer_samples(loop, sys.stdin, sys.stdout)
            stop.set()

        threading.Thread(target=answer_then_stop, daemon=True).start()
    stop.wait(duration_s)
    stop.set()
    thread.join()
    stats = loop.stats()
    stats["cpu_pct"] = 100.0 * (time.process_time() - cpu0) / (time.monotonic() - wall0)
    return stats


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m daemon.bench.refloop", description=__doc__.splitlines()[0])
    ap.add_argument("--period-us", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=10.0, help="seconds")
    ap.add_argument("--spin-us", type=int, default=0)
    ap.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority of the loop thread (0: normal)")
    ap.add_argument("--samples", action="store_true", help="answer each line on stdin with the running totals")
    args = ap.parse_args(argv)
    if not (
        args.period_us > 0 and args.duration > 0 and 0 <= args.spin_us < args.period_us and 0 <= args.rt_priority <= 99
    ):
        print(
            "refloop: need --period-us > 0, --duration > 0, 0 <= --spin-us < --period-us, 0 <= --rt-priority <= 99",
            file=sys.stderr,
        )
        return 2
    json.dump(
        run_reference_loop(args.period_us * 1e-6, args.duration, args.spin_us, args.rt_priority, args.samples),
        sys.stdout,
    )
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
