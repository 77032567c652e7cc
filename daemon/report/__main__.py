"""Re-plot saved runs: ``python -m daemon.report RUN.npz [RUN.npz ...] --out DIR``.

Writes ``DIR/metrics.csv``, ``DIR/summary.md``, the Fig. 9–13 set
(:func:`daemon.report.figures.plot_experiment`, from the runs at the lowest delay without
compensation), the sweep's table and ``DIR/sweep.png`` when the runs carry more than one
``latency_ms`` (runs of several sweep commands may be merged), and with ``--per-run`` the
single-run figures in ``DIR/runs/<subject>_<method>_<seed>[_<latency>ms]/``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import figures
from .metrics import experiment_rows
from .stats import paired_tests
from .tables import DEFAULT_TEST_METRICS, metrics_csv, summary_markdown
from .trace import RunTrace


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m daemon.report", description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="RunTrace .npz files")
    ap.add_argument("--out", type=Path, required=True, help="output directory")
    ap.add_argument("--world", default=None, help="world name or file (default: the runs' meta)")
    ap.add_argument("--subject", default="B", help="example subject of Fig. 9–11 (default B)")
    ap.add_argument("--exclude", default="", help="comma-separated subjects left out of the tests")
    ap.add_argument("--reversal-eps", type=float, default=0.01, help="reversal hysteresis (m/s)")
    ap.add_argument("--per-run", action="store_true", help="also write every run's own figures")
    a = ap.parse_args(argv)

    traces = [RunTrace.from_npz(p) for p in a.runs]
    world = a.world or traces[0].meta.get("world")
    rows = experiment_rows(traces, reversal_eps=a.reversal_eps)
    # a sweep (several commands' runs may be merged): the tests and Fig. 9-13 from the runs at
    # the lowest delay without compensation, the sweep's table and figure from all
    lat = [float(r.get("latency_ms") or 0.0) for r in rows]
    is_base = [x == min(lat) and not r.get("compensation") for x, r in zip(lat, rows)]
    base_rows = [r for r, b in zip(rows, is_base) if b]
    base_traces = [t for t, b in zip(traces, is_base) if b]
    excl = [s for s in a.exclude.split(",") if s]
    tests = paired_tests(base_rows, DEFAULT_TEST_METRICS, exclude_subjects=excl)
    a.out.mkdir(parents=True, exist_ok=True)
    written = [metrics_csv(rows, a.out / "metrics.csv")]
    md = a.out / "summary.md"
    text = summary_markdown(base_rows, tests)
    if len(set(lat)) > 1:
        from daemon.experiment import sweep_markdown

        text += "\n\n" + sweep_markdown(rows)
        written.append(figures.plot_sweep(rows, a.out / "sweep.png"))
    md.write_text(text, encoding="utf-8")
    written.insert(1, md)
    written += figures.plot_experiment(
        base_rows, base_traces, world, tests, a.out, subject=a.subject, reversal_eps=a.reversal_eps
    )
    if a.per_run:
        for tr in traces:
            name = f"{tr.subject}_{tr.method}_{tr.meta.get('seed')}"
            if tr.meta.get("latency_ms") is not None:
                name += f"_{float(tr.meta['latency_ms']):g}ms"
            written += figures.plot_run(tr, world, a.out / "runs" / name, reversal_eps=a.reversal_eps)
    for p in written:
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
