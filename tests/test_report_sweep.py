"""The latency sweep: which runs it makes, what compensation is told, and its table."""

import numpy as np

from daemon import config
from daemon.experiment import RunSpec, simulate, sweep_markdown, sweep_specs, sweep_tests


def test_the_sweep_runs_every_condition_once():
    specs = sweep_specs(["none", "conventional", "proposed"], ["A", "B"], [0.0, 50.0, 200.0], [False, True], 0, 9.0)
    conds = sorted({(s.method, s.latency_ms, bool(s.compensation)) for s in specs})
    assert conds == [
        ("conventional", 0.0, False),
        ("conventional", 50.0, False),
        ("conventional", 50.0, True),
        ("conventional", 200.0, False),
        ("conventional", 200.0, True),
        ("none", 0.0, False),
        ("proposed", 0.0, False),
        ("proposed", 50.0, False),
        ("proposed", 50.0, True),
        ("proposed", 200.0, False),
        ("proposed", 200.0, True),
    ]
    assert len(specs) == 2 * len(conds) and {s.time_limit_s for s in specs} == {9.0}


def test_compensation_is_told_the_force_link_delay():
    on = config.load(None, RunSpec("A", "proposed", 0, 200.0, True).overrides())
    off = config.load(None, RunSpec("A", "proposed", 0, 200.0, False).overrides())
    assert on.assist.latency_compensation and on.assist.force_delay_ms == 200.0
    assert not off.assist.latency_compensation and off.assist.force_delay_ms == 0.0
    for cfg in (on, off):
        assert cfg.latency.of("robot/scan").delay_ms == cfg.latency.of("assist/force").delay_ms == 200.0


def _same(a, b) -> bool:
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("x", "y", "v_cmd", "f_cmd_v", "f_cmd_omega"))


def test_the_runs_the_sweep_leaves_out_would_repeat_others():
    """No assist: the delayed links are not in its loop; 0 ms with compensation: nothing to
    predict.  Against a run that the delay does change (the proposed arm at 200 ms)."""
    run = lambda m, d, c: simulate(RunSpec("A", m, 0, d, c, 6.0))  # noqa: E731
    assert _same(run("none", 0.0, None), run("none", 200.0, None))
    base = run("proposed", 0.0, False)
    assert _same(base, run("proposed", 0.0, True))
    assert not _same(base, run("proposed", 200.0, False))


def rows():
    out = []
    for k, s in enumerate("ABCD"):
        out.append(
            dict(
                subject=s,
                method="none",
                latency_ms=0.0,
                compensation=False,
                completed=True,
                collisions=1,
                reversals_cmd=1,
                time_censored_s=60.0,
            )
        )
        for d, c, n, t in ((0.0, False, 0, 50.0), (200.0, False, 2, 70.0), (200.0, True, 1, 65.0)):
            done = not (d == 200.0 and not c and s == "A")
            out.append(
                dict(
                    subject=s,
                    method="proposed",
                    latency_ms=d,
                    compensation=c,
                    completed=done,
                    collisions=n + (k % 2),
                    reversals_cmd=k,
                    time_censored_s=t + k if done else 180.0,
                )
            )
    return out


def test_the_sweep_table_counts_unfinished_runs_at_their_limit_and_says_so():
    md = sweep_markdown(rows())
    assert "| none | any | – | 4 | 4 | 4 | 1.00 ± 0.00 |" in md
    assert "| proposed | 0 | off | 4 | 4 | 2 |" in md
    line = next(ln for ln in md.splitlines() if ln.startswith("| proposed | 200 | off |"))
    assert "| 4 | 3 | 4 |" in line and line.endswith(
        f"| {np.mean([180.0, 71.0, 72.0, 73.0]):.2f} ± "
        f"{np.std([180.0, 71.0, 72.0, 73.0], ddof=1):.2f} (1 at the limit) |"
    )
    assert "| proposed | 200 vs 0 ms | 4 | +2.00 [+2.00, +2.00] | 0.125 | +0.00 [+0.00, +0.00] | 1.000 |" in md
    assert "| proposed | compensation on vs off at 200 ms | 4 | -1.00 [-1.00, -1.00] |" in md


def test_the_sweep_pairs_by_subject():
    r = rows()
    r = [x for x in r if not (x["subject"] == "D" and x["latency_ms"] == 200.0 and x["compensation"])]
    tests = sweep_tests(r)
    assert set(tests) == {("proposed", "200 vs 0 ms"), ("proposed", "compensation on vs off at 200 ms")}
    assert tests[("proposed", "compensation on vs off at 200 ms")]["collisions"]["subjects"] == ["A", "B", "C"]
    assert tests[("proposed", "200 vs 0 ms")]["time_censored_s"]["diffs"] == [130.0, 20.0, 20.0, 20.0]
