"""Every figure function writes a non-blank PNG under 200 KB, from seeded synthetic runs."""

from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from daemon.report import figures as F
from daemon.report.metrics import experiment_rows
from daemon.report.stats import paired_tests
from daemon.report.trace import RunTrace
from test_report_trace import course, synth_experiment, synth_trace

PNG_SIG = b"\x89PNG\r\n\x1a\n"


def check_png(p):
    data = p.read_bytes()
    assert data[:8] == PNG_SIG, p
    assert 0 < len(data) < 200_000, (p, len(data))
    img = mpimg.imread(p)
    assert img.ndim == 3 and float(np.var(img)) > 0, p


@pytest.fixture(scope="module")
def experiment():
    return synth_experiment("ABCDEF")


@pytest.fixture(scope="module")
def run():
    return synth_trace("B", "proposed", 1, reversal_times=(12.0, 30.0), collision_times=(25.0,))


def test_single_run_figures(tmp_path, run):
    # (plot_ttc and plot_velocities are covered by test_plot_run_from_saved_run)
    p = F.plot_forces(run, tmp_path / "x" / "fh.png", show_hand=True)
    assert p == tmp_path / "x" / "fh.png"
    check_png(p)
    check_png(F.plot_trajectories([run], None, tmp_path / "nomap.png"))


def test_case_spans():
    t = np.arange(8) * 0.5
    case = np.array([0, 1, 1, 2, 2, 0, 1, 1])
    assert F.case_spans(t, case) == [(0.5, 1.5, 1), (1.5, 2.5, 2), (3.0, 3.5, 1)]
    assert F.case_spans(t[:0], case[:0]) == []


def test_plot_run_from_saved_run(tmp_path, run):
    back = RunTrace.from_npz(run.to_npz(tmp_path / "run.npz"))
    paths = F.plot_run(back, None, tmp_path / "plots")  # world loaded from meta["world"]
    assert paths == [tmp_path / "plots" / n for n in F.RUN_FILES]
    for p in paths:
        check_png(p)


def test_plot_experiment(tmp_path, experiment):
    rows = experiment_rows(experiment)
    assert all(r["completed"] for r in rows)
    tests = paired_tests(rows, ["reversals_cmd", "time_s"])
    paths = F.plot_experiment(rows, experiment, course(), tests, tmp_path)
    assert [p.name for p in paths] == [
        "fig09_conventional_forces.png",
        "fig09_conventional_velocities.png",
        "fig10_proposed_forces.png",
        "fig10_proposed_ttc.png",
        "fig10_proposed_velocities.png",
        "fig11a_conventional_trajectories.png",
        "fig11b_proposed_trajectories.png",
        "fig11c_subjectB_trajectories.png",
        "fig12_reversals_per_subject.png",
        "fig13_time_per_subject.png",
    ]
    for p in paths:
        check_png(p)


def test_plot_experiment_subject_fallback(tmp_path, experiment, monkeypatch):
    # no subject B: falls back to the first subject with both methods; rows/tests computed.
    # (Figures are built but not rendered, to keep the test fast.)
    monkeypatch.setattr(F, "_save", lambda fig, path: Path(path))
    traces = [t for t in experiment if t.subject != "B" and not (t.subject == "A" and t.method == "proposed")]
    paths = F.plot_experiment(None, traces, "course", None, tmp_path)
    names = [p.name for p in paths]
    assert "fig11c_subjectC_trajectories.png" in names and len(names) == 10
    only_conv = [t for t in experiment if t.method == "conventional"]
    names = [p.name for p in F.plot_experiment(None, only_conv, None, None, tmp_path)]
    assert not any(n.startswith("fig10") or n.startswith("fig11b") for n in names)
    assert "fig11c_subjectA_trajectories.png" in names


def test_plot_per_subject_variants(tmp_path, experiment):
    rows = experiment_rows(experiment)
    rows[0] = dict(rows[0], time_s=float("nan"), completed=False)  # an unfinished run
    rows.append(dict(rows[1], method="none"))  # a third method
    check_png(F.plot_per_subject(rows, "time_s", tmp_path / "t.png", "Time [s]"))
    tests = paired_tests(rows, ["reversals_cmd"])
    assert tests["reversals_cmd"]["significant"]
    check_png(F.plot_per_subject(rows, "reversals_cmd", tmp_path / "r.png", tests=tests))


def test_plot_sweep(tmp_path):
    traces = []
    for lat in (0, 200):
        traces += synth_experiment("AB", duration=8.0, latency_ms=lat, seed0=lat)
    rows = experiment_rows(traces)
    rows.append(dict(rows[0], latency_ms=None))  # missing latency counts as 0 ms
    p = F.plot_sweep(rows, tmp_path / "sweep.png")
    check_png(p)


def test_the_sweep_keeps_compensation_on_and_off_apart(tmp_path):
    """A --compare-compensation sweep: the runs with and without compensation are two curves,
    not averaged into one."""
    rows = [
        {"subject": s, "method": "proposed", "latency_ms": lat, "compensation": comp, "collisions": float(n)}
        for s in "AB"
        for lat, comp, n in ((0.0, False, 1), (0.0, True, 1), (200.0, False, 4), (200.0, True, 0))
    ]
    assert F.sweep_curve(rows, "proposed", False, "collisions")[1].tolist() == [1.0, 4.0]
    assert F.sweep_curve(rows, "proposed", True, "collisions")[1].tolist() == [1.0, 0.0]
    check_png(F.plot_sweep(rows, tmp_path / "sweep.png"))


def test_no_significance_bracket_where_no_test_ran():
    from daemon.report.figures import test_ran

    assert not test_ran({"n": 1, "diffs": [3.0]})
    assert not test_ran({"n": 5, "diffs": [0.0] * 5})  # p = 1 by convention: no test
    assert test_ran({"n": 3, "diffs": [0.0, 1.0, -2.0]})


def test_the_start_up_transient_and_single_spikes_do_not_set_the_force_axis():
    from daemon.report.figures import force_limits

    t = np.arange(0.0, 10.0, 0.01)
    cmd = np.where((t > 3) & (t < 6), 2.0, 0.0)
    op = 0.5 * np.sin(t)
    op[20] = 9.0  # start-up transient at 0.2 s
    op[500] = -50.0  # one spike
    lo, hi = force_limits(t, cmd, op)
    assert lo == -hi and 2.0 < hi < 3.0
