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


@pytest.fixture
def made(monkeypatch):
    """The Figures the plotting functions build (still written to their files)."""
    figs = []
    save = F._save

    def keep(fig, path):
        figs.append(fig)
        return save(fig, path)

    monkeypatch.setattr(F, "_save", keep)
    return figs


def data_overlaps(fig) -> list[str]:
    """Legends whose box overlaps the data area of any axes of the rendered figure."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()  # the layout as saved
    r = canvas.get_renderer()
    legends = [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend() is not None)]
    out = []
    for leg in legends:
        box = leg.get_window_extent(r).shrunk(0.99, 0.99)
        out += [f"{leg.texts[0].get_text()!r} over {ax.get_ylabel()!r}" for ax in fig.axes if box.overlaps(ax.bbox)]
    return out


def test_no_legend_over_the_data(tmp_path, made, run, experiment):
    rows = experiment_rows(experiment)
    F.plot_run(run, course(), tmp_path)
    F.plot_forces(run, tmp_path / "hand.png", show_hand=True)
    F.plot_per_subject(rows + [dict(rows[1], method="none")], "reversals_cmd", tmp_path / "r.png")
    sweep = [dict(r, latency_ms=lat, compensation=c) for r in rows for lat, c in ((0.0, False), (200.0, True))]
    F.plot_sweep(sweep + [dict(r, method="none") for r in rows[:3]], tmp_path / "s.png")
    assert len(made) == 7
    for fig in made:
        assert not data_overlaps(fig), data_overlaps(fig)


def test_a_legend_over_the_data_is_seen(tmp_path, made, run):
    """The check above can fail: the same figure with its legend moved inside the axes."""
    F.plot_ttc(run, tmp_path / "t.png")
    fig = made[0]
    fig.axes[0].legend(loc="upper left")
    assert data_overlaps(fig)


def test_infinite_ttc_is_a_row_labelled_infinity_above_the_scale(tmp_path, made, run):
    ttc = np.array([1.0, np.inf, 20.0, 14.0, np.nan, 5.0, np.inf])
    finite, inf = F.ttc_rows(ttc, 14.0)
    assert np.isnan(finite[[1, 2, 4, 6]]).all() and finite[[0, 3, 5]].tolist() == [1.0, 14.0, 5.0]
    assert np.isnan(inf[[0, 3, 4, 5]]).all() and (inf[[1, 2, 6]] > 14.0).all()  # no gap, no overlap
    F.plot_ttc(run, tmp_path / "ttc.png")
    ax = made[0].axes[0]
    labels = {t.get_text(): y for t, y in zip(ax.get_yticklabels(), ax.get_yticks())}
    assert labels["∞"] > 14.0 >= labels["14"] and ax.get_ylim()[1] > labels["∞"]
    assert np.isposinf(run.ttc).any()  # the example run has infinite TTC to draw


def test_no_bracket_in_the_figure_where_no_test_ran(tmp_path, made, experiment):
    rows = experiment_rows(experiment)
    one = [r for r in rows if r["subject"] == "A"]
    for i, sel in enumerate((one, rows)):
        F.plot_per_subject(sel, "reversals_cmd", tmp_path / f"r{i}.png")
    marks = [{t.get_text().split("\n")[0] for t in fig.axes[1].texts} & {"*", "n.s."} for fig in made]
    assert marks == [set(), {"*"}]


def test_the_no_assist_arm_is_one_reference_line_and_compensation_starts_from_0_ms():
    rows = [
        {"subject": s, "method": m, "latency_ms": lat, "compensation": c, "collisions": n}
        for s in "AB"
        for m, lat, c, n in (("none", 0.0, False, 3), ("proposed", 0.0, False, 2), ("proposed", 200.0, True, 1))
    ]
    assert F.sweep_curve(rows, "none", False, "collisions")[0] == [0.0]
    lats, mu, _ = F.sweep_curve(rows, "proposed", True, "collisions")
    assert lats == [0.0, 200.0] and mu.tolist() == [2.0, 1.0]  # 0 ms: the uncompensated runs
