"""`ttc-assist tune` — declared bounds, objectives, resumable seeded study, outputs."""

import csv
import io
import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import optuna
import pytest

from daemon import cli, config
from daemon.params import ParamError
from daemon.tune import objectives as obj
from daemon.tune import space
from daemon.tune.study import InterruptGuard, Setup, SetupError, open_study

ROOT = Path(__file__).resolve().parent.parent
SMALL = ["--population", "2", "--time-limit", "2", "--check-population", "2"]  # 2 s runs still differ


def tune(*args: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = cli.main(["tune", *SMALL, *args])
    return code, out.getvalue(), err.getvalue()


def trials_of(storage: str, name: str, state=optuna.trial.TrialState.COMPLETE) -> list:
    return optuna.load_study(study_name=name, storage=storage).get_trials(states=(state,))


# --- search space -------------------------------------------------------------------------


def test_every_searched_range_lies_inside_the_declared_bounds_and_one_outside_is_refused():
    assert {d.key for d in space.dimensions()} >= {
        "proposed.T_th",
        "proposed.R_th",
        "proposed.N",
        "proposed.K_v",
        "proposed.K_omega",
        "proposed.G_LPF",
    }
    with pytest.raises(ParamError, match=r"proposed\.N: must be >= 3"):
        space.dimensions((space.Dim("proposed.N", 1, 41, step=2),))
    with pytest.raises(ParamError, match=r"proposed\.hysteresis: must be <= 1.0"):
        space.dimensions((space.Dim("proposed.hysteresis", 0.0, 2.0),))
    with pytest.raises(ParamError, match=r"proposed\.G_LPF: must be > 0.0"):
        space.dimensions((space.Dim("proposed.G_LPF", 0.0, 4.0),))


def test_every_sampled_set_is_inside_its_ranges_and_loads_through_the_config_loader():
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=3))
    for _ in range(200):
        params = space.suggest(study.ask())
        cfg = config.load(None, space.overrides(params))
        for d in space.SEARCH:
            value = getattr(cfg.proposed, d.name)
            assert value == params[d.key] and d.lo <= value <= d.hi
        assert cfg.proposed.N % 2 == 1


def test_the_defaults_of_table_2_lie_inside_the_search_space():
    for d in space.SEARCH:
        assert d.lo <= space.defaults()[d.key] <= d.hi, d.key


# --- objectives ----------------------------------------------------------------------------


def row(completed, time_s, censored, collisions=0, effort=10.0, against=1.0):
    return {
        "completed": completed,
        "time_s": time_s,
        "time_censored_s": censored,
        "collisions": collisions,
        "effort_Ns": effort,
        "against_assist_Ns": against,
    }


def test_an_unfinished_run_counts_its_censored_time_plus_the_penalty():
    rows = [row(True, 50.0, 50.0, collisions=1), row(False, math.nan, 100.0, collisions=2, effort=20.0, against=3.0)]
    s = obj.score(rows, penalty_s=30.0)
    assert s == {
        "collisions": 1.5,
        "time_s": (50.0 + 130.0) / 2,
        "effort_Ns": 15.0,
        "against_Ns": 2.0,
        "completed": 0.5,
    }
    assert obj.constraint(s, {"collisions": 1.5}) == 0.0  # as many as no assist: feasible
    assert obj.constraint(s, {"collisions": 1.0}) > 0  # more than no assist: infeasible
    with pytest.raises(ValueError, match="not finite: effort_Ns"):
        obj.score([row(True, 50.0, 50.0, effort=math.nan)])


def test_the_recommendation_is_the_fewest_collisions_then_the_best_relative_to_the_defaults():
    ref = {"collisions": 1.0, "time_s": 100.0, "effort_Ns": 100.0, "against_Ns": 10.0}
    a = {"collisions": 0.5, "time_s": 90.0, "effort_Ns": 200.0, "against_Ns": 10.0}  # 0.9 + 2 + 1
    b = {"collisions": 0.5, "time_s": 110.0, "effort_Ns": 100.0, "against_Ns": 5.0}  # 1.1 + 1 + 0.5
    c = {"collisions": 0.25, "time_s": 200.0, "effort_Ns": 300.0, "against_Ns": 30.0}
    assert obj.recommend([a, b], ref) is b
    assert obj.recommend([a, b, c], ref) is c  # collisions first
    assert obj.recommend([], ref) is None


# --- the study -----------------------------------------------------------------------------


def test_a_stored_study_refuses_another_setup_naming_what_differs(tmp_path):
    storage = f"sqlite:///{tmp_path / 's.db'}"
    open_study(storage, "x", Setup(world="course", population=2))
    open_study(storage, "x", Setup(world="course", population=2))  # the same setup: loads
    with pytest.raises(SetupError, match=r"population: stored 2, now 3"):
        open_study(storage, "x", Setup(world="course", population=3))
    code, _, err = tune("--storage", "nonsense://", "--study", "x", "--trials", "1")
    assert code == 2 and err.count("\n") == 1 and "--storage 'nonsense://'" in err


def test_bad_tune_options_are_one_line_errors():
    for args, expected in (
        (["--trials", "0"], "--trials: expected 1 to 100000; got 0"),
        (["--world", "nowhere.toml"], "nowhere.toml"),
        (["--sampler", "grid"], "--sampler: expected tpe, nsga2; got 'grid'"),
        (["--time-limit", "nan"], "--time-limit: expected 1 to 3600 s"),
        (["--study", "x" * 129], "--study: expected a name of 1 to 128 printable characters"),
    ):
        code, _, err = tune("--storage", "sqlite:///:memory:", *args)
        assert code == 2 and err.count("\n") == 1 and expected in err, (args, err)


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    """An uninterrupted study of 3 trials (serial), with its outputs and held-out check."""
    d = tmp_path_factory.mktemp("tune")
    storage = f"sqlite:///{d / 'ref.db'}"
    code, out, err = tune(
        "--storage", storage, "--study", "ref", "--trials", "3", "--out", str(d / "out"), "--executor", "serial"
    )
    assert code == 0, err
    return storage, d / "out", err


def test_outputs_pareto_front_figure_toml_that_config_accepts_and_a_held_out_check(small_study):
    storage, out, err = small_study
    assert "ETA" in err and "runs 10/10" in err and "best #" in err  # 2 x 2 references + 3 x 2 trial runs
    rows = list(csv.DictReader((out / "trials.csv").read_text().splitlines()))
    assert len(rows) == 3
    feasible = [r for r in rows if r["feasible"] == "True"]
    front = [r for r in feasible if r["pareto"] == "True"]

    def vals(r):
        return [float(r[k]) for k in obj.OBJECTIVES]

    def dominates(a, b):
        return all(x <= y for x, y in zip(vals(a), vals(b))) and vals(a) != vals(b)

    assert front and all(not dominates(o, f) for f in front for o in feasible)
    assert all(any(dominates(f, r) or vals(f) == vals(r) for f in front) for r in feasible if r not in front)
    assert (out / "pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "pareto.md").read_text()
    assert "| no assist |" in md and "| defaults (Table 2) |" in md and "**recommended**" in md
    cfg = config.load(out / "recommended.toml")  # the fragment --config accepts
    rec = next(r for r in rows if f"trial {r['trial']} **recommended**" in md)
    for d in space.SEARCH:
        assert getattr(cfg.proposed, d.name) == pytest.approx(float(rec[d.key]), rel=1e-12)
    held = list(csv.DictReader((out / "heldout.csv").read_text().splitlines()))
    assert {(r["check_world"], r["method"]) for r in held} == {
        (w, m) for w in ("course", "narrow") for m in ("tuned", "default")
    }
    assert {r["seed"] for r in held} == {"1000"}  # seeds the study never ran
    assert {r["T_th"] for r in held if r["method"] == "default"} == {"10.0"}
    assert {float(r["T_th"]) for r in held if r["method"] == "tuned"} == {float(rec["proposed.T_th"])}
    text = (out / "heldout.md").read_text()
    assert "### course" in text and "### narrow" in text and "Wilcoxon p" in text


def test_ctrl_c_outside_the_runs_is_held_until_the_next_runs_start():
    """A SIGINT that lands in a storage write must not break it: held, then raised at the runs."""
    guard, before, held = InterruptGuard(), signal.getsignal(signal.SIGINT), []
    with pytest.raises(KeyboardInterrupt):
        with guard.installed():
            os.kill(os.getpid(), signal.SIGINT)  # between runs: held (no exception here)
            held.append(guard.pending)
            with guard.runs():  # the next trial's runs: raised before any starts
                pytest.fail("the runs started after a held Ctrl-C")
    assert held == [True]
    assert signal.getsignal(signal.SIGINT) is before  # the handler restored
    with pytest.raises(KeyboardInterrupt):  # inside the runs: at once
        with InterruptGuard().installed() as g, g.runs():
            os.kill(os.getpid(), signal.SIGINT)
            pytest.fail("a Ctrl-C inside the runs was held")  # not reached: raised at the kill


def states_in(db: Path) -> dict[str, int]:
    """{trial state: count} read straight from the SQLite file (cheap enough to poll)."""
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1.0) as con:
            return dict(con.execute("SELECT state, COUNT(*) FROM trials GROUP BY state").fetchall())
    except sqlite3.OperationalError:  # not created yet, or locked by the writer for a moment
        return {}


def test_ctrl_c_discards_the_running_trial_and_the_rerun_resumes_to_the_same_study(small_study, tmp_path):
    """Interrupted (SIGINT) on the pool while a trial is RUNNING, resumed (the same command, run
    serially here: the executor is not part of the study): the same parameter sets and values as
    the uninterrupted serial study (the sampler is re-seeded per trial), the interrupted trial
    left FAIL, none RUNNING."""
    ref_storage = small_study[0]
    db = tmp_path / "cut.db"
    storage = f"sqlite:///{db}"
    args = ["--storage", storage, "--study", "cut", "--no-check", "--out", str(tmp_path / "out")]
    cmd = [sys.executable, "-m", "daemon", "tune", *SMALL, *args, "--executor", "pool", "--workers", "1"]
    proc = subprocess.Popen(
        [*cmd, "--trials", "20"],
        cwd=ROOT,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # not ignored (a background job's)
    )
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and proc.poll() is None:
        states = states_in(db)
        if states.get("COMPLETE", 0) >= 1 and states.get("RUNNING", 0):
            break
        time.sleep(0.01)  # polling the storage for the condition, not a timed wait
    assert proc.poll() is None, proc.stderr.read()
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=600)[1]
    assert proc.returncode == 130, err
    assert "interrupted; the running trial was discarded" in err and "run the same command to resume" in err
    done = len(trials_of(storage, "cut"))
    assert 1 <= done < 3
    assert not trials_of(storage, "cut", optuna.trial.TrialState.RUNNING)
    assert len(trials_of(storage, "cut", optuna.trial.TrialState.FAIL)) == 1

    code, _, err = tune(*args, "--executor", "serial", "--trials", "3")
    assert code == 0, err
    resumed = [t.params for t in trials_of(storage, "cut")]
    assert len(resumed) == 3
    assert resumed == [t.params for t in trials_of(ref_storage, "ref")]
    assert [t.values for t in trials_of(storage, "cut")] == [t.values for t in trials_of(ref_storage, "ref")]
    assert os.path.exists(tmp_path / "out" / "recommended.toml")
