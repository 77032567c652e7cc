"""The Optuna study behind ``ttc-assist tune``: resumable, seeded, one trial at a time.

- Storage: a standard Optuna RDB storage (``sqlite:///study.db``), so ``optuna-dashboard
  sqlite:///study.db`` shows it.  Rerunning the same command continues the study until it has
  ``--trials`` complete trials; a study made with another setup (course, population, seed,
  time limit, penalty, sampler, configuration) is refused with the keys that differ.
- A trial runs its population on the executor (daemon/executor.py) in parallel; trials run one
  after the other, and the sampler is re-seeded before each with ``seed + complete trials``, so
  an interrupted and resumed study samples the same sets as an uninterrupted one (failed
  trials are ignored by the samplers).
- Ctrl-C: the running trial is marked FAIL (its finished runs are discarded), the executor
  waits for the runs already executing and stops; the storage holds only complete or failed
  trials.  A tuner killed outright leaves its trial RUNNING: the next start marks it FAIL
  (one tuner per study).
- Before the first trial the same subjects and seeds are run with no assist (the constraint's
  reference) and with the declared defaults (the reference of the recommendation); both are
  stored in the study's user attributes.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from contextlib import contextmanager, nullcontext
from dataclasses import asdict, dataclass, field

from daemon.tune import objectives as obj
from daemon.tune import space

SAMPLERS = ("tpe", "nsga2")
STARTUP_TRIALS = 10  # random trials before TPE models the results (Optuna's default)
NSGA2_POPULATION = 10


class SetupError(ValueError):
    """The command does not match the stored study (or the storage cannot be opened)."""


@dataclass(frozen=True)
class Setup:
    world: str
    population: int
    seed: int = 0
    time_limit_s: float = 120.0
    penalty_s: float = obj.DEFAULT_PENALTY_S
    sampler: str = "tpe"
    config: str | None = None
    overrides: tuple[str, ...] = field(default_factory=tuple)

    def base_overrides(self) -> list[str]:
        return [*self.overrides, f"robot.world={self.world}"]

    def to_attr(self) -> dict:
        return {**asdict(self), "overrides": list(self.overrides), "space": [asdict(d) for d in space.SEARCH]}


def run_row(job) -> dict:
    """One run -> its metric row (in a worker): ``job = (RunSpec, config_path, overrides)``."""
    from daemon.experiment import simulate
    from daemon.report.metrics import run_metrics

    row = run_metrics(simulate(*job))
    row.pop("wall_s", None)  # wall-clock time is not a result
    return row


def jobs(setup: Setup, subjects: list[str], method: str, params: dict, seed: int | None = None) -> list[tuple]:
    from daemon.experiment import RunSpec

    seed = setup.seed if seed is None else seed
    overrides = tuple([*setup.base_overrides(), *space.overrides(params)])
    return [(RunSpec(s, method, seed, time_limit_s=setup.time_limit_s), setup.config, overrides) for s in subjects]


class Progress:
    """One line on stderr: a bar of runs done, trials, the best set so far and an ETA."""

    def __init__(self, total_runs: int, out=None):
        self.total, self.out = max(total_runs, 1), out or sys.stderr
        self.done, self.t0, self.best, self.trial_text = 0, time.monotonic(), "", ""

    def run_done(self) -> None:
        self.done += 1
        elapsed = time.monotonic() - self.t0
        eta = elapsed / self.done * max(self.total - self.done, 0)
        bar = "#" * int(24 * min(self.done / self.total, 1.0))
        print(
            f"\r[{bar:<24}] runs {self.done}/{self.total} {self.trial_text} best {self.best or '-'} "
            f"ETA {eta / 60:.1f} min ",
            end="",
            file=self.out,
            flush=True,
        )

    def finish(self) -> None:
        print(file=self.out, flush=True)


class InterruptGuard:
    """While installed, Ctrl-C (SIGINT) raises KeyboardInterrupt only inside :meth:`runs` (the
    executor's runs); one that lands elsewhere, in a storage write that Optuna/SQLAlchemy would
    turn into a storage error, is held until the next :meth:`runs` or the end of :meth:`installed`."""

    def __init__(self):
        self.pending, self.live = False, False

    def _on_sigint(self, signum, frame) -> None:
        if self.live:
            raise KeyboardInterrupt
        self.pending = True

    @contextmanager
    def installed(self):
        if threading.current_thread() is not threading.main_thread():  # signals: main thread only
            yield self
            return
        previous = signal.signal(signal.SIGINT, self._on_sigint)
        try:
            yield self
        finally:
            signal.signal(signal.SIGINT, previous)
        if self.pending:
            raise KeyboardInterrupt

    @contextmanager
    def runs(self):
        if self.pending:
            raise KeyboardInterrupt
        self.live = True
        try:
            yield
        finally:
            self.live = False


def run_rows(executor, job_list: list, progress: Progress, guard: InterruptGuard | None = None) -> list[dict]:
    rows = []
    with guard.runs() if guard else nullcontext():
        for row in executor.map(run_row, job_list):
            rows.append(row)
            progress.run_done()
    return rows


def _optuna():
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


CONSTRAINT = "collisions_minus_none"  # Trial.set_constraint: feasible when <= 0


def _constraint(trial) -> float:
    return trial.constraints.get(CONSTRAINT, math.inf)


def make_sampler(kind: str, seed: int):
    optuna = _optuna()
    if kind == "nsga2":
        return optuna.samplers.NSGAIISampler(population_size=NSGA2_POPULATION, seed=seed)
    return optuna.samplers.TPESampler(seed=seed, n_startup_trials=STARTUP_TRIALS, constant_liar=False)


def open_study(storage: str, name: str, setup: Setup):
    """Create the study or load it; refuse a different setup; fail trials left RUNNING."""
    optuna = _optuna()
    if storage.startswith("sqlite:///"):
        from pathlib import Path

        Path(storage[len("sqlite:///") :]).expanduser().parent.mkdir(parents=True, exist_ok=True)
    try:
        study = optuna.create_study(
            storage=storage,
            study_name=name,
            directions=["minimize"] * len(obj.OBJECTIVES),
            load_if_exists=True,
            sampler=make_sampler(setup.sampler, setup.seed),
        )
    except (ValueError, ImportError, optuna.exceptions.OptunaError) as err:
        raise SetupError(f"--storage {storage!r}: {err}") from None
    except Exception as err:  # sqlalchemy: unreachable database, not a database file, ...
        raise SetupError(f"--storage {storage!r}: cannot open: {type(err).__name__}: {str(err)[:200]}") from None
    if len(study.directions) != len(obj.OBJECTIVES):
        raise SetupError(f"--study {name!r}: has {len(study.directions)} objectives, not the tuner's study")
    stored = study.user_attrs.get("setup")
    if stored is None:
        study.set_user_attr("setup", setup.to_attr())
        study.set_user_attr("objectives", list(obj.OBJECTIVES))
    elif stored != setup.to_attr():
        now = setup.to_attr()
        diff = sorted(k for k in {*stored, *now} if stored.get(k) != now.get(k))
        raise SetupError(
            f"--study {name!r} in {storage} was made with another setup ("
            + "; ".join(f"{k}: stored {stored.get(k)!r}, now {now.get(k)!r}" for k in diff)
            + "); use another --study or the same options"
        )
    fail_running(study)
    return study


def fail_running(study) -> None:
    """Mark the trials left RUNNING as FAIL (one tuner per study): at start, and after Ctrl-C
    wherever it landed (inside ``study.ask`` too)."""
    optuna = _optuna()
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study.tell(t.number, state=optuna.trial.TrialState.FAIL)


def complete_trials(study) -> list:
    optuna = _optuna()
    return study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))


def baselines(study, setup: Setup, subjects: list[str], executor, progress: Progress, guard=None) -> dict:
    """{"none": scores, "defaults": scores}: run once per study, then read from its attributes."""
    if "baseline" in study.user_attrs:
        return study.user_attrs["baseline"]
    progress.trial_text = "(references: no assist, defaults)"
    n = len(subjects)
    both = jobs(setup, subjects, "none", {}) + jobs(setup, subjects, "proposed", space.defaults())
    rows = run_rows(executor, both, progress, guard)  # one batch: the workers never wait for a half
    refs = {"none": obj.score(rows[:n], setup.penalty_s), "defaults": obj.score(rows[n:], setup.penalty_s)}
    study.set_user_attr("baseline", refs)
    return refs


def best_text(study, refs: dict) -> str:
    rec = recommended(study, refs)
    if rec is None:
        return "(no feasible trial yet)"
    s = rec["scores"]
    return (
        f"#{rec['number']}: {s['collisions']:.2f} coll, {s['time_s']:.1f} s, {s['effort_Ns']:.0f} N·s, "
        f"{s['against_Ns']:.0f} N·s against"
    )


def trial_rows(study) -> list[dict]:
    """Every complete trial: number, parameters, scores, constraint, feasible, pareto."""
    pareto = {t.number for t in study.best_trials} if complete_trials(study) else set()
    rows = []
    for t in complete_trials(study):
        c = _constraint(t)
        rows.append(
            {
                "number": t.number,
                "params": dict(t.params),
                "scores": dict(t.user_attrs["scores"]),
                "constraint": c,
                "feasible": c <= 0,
                "pareto": t.number in pareto and c <= 0,
            }
        )
    return rows


def recommended(study, refs: dict) -> dict | None:
    front = [r for r in trial_rows(study) if r["pareto"]]
    pick = obj.recommend([{**r["scores"], "_row": r} for r in front], refs["defaults"])
    return None if pick is None else pick["_row"]


def optimise(study, setup: Setup, trials: int, executor, out=None) -> dict:
    """Run trials until the study has ``trials`` complete ones; returns the references."""
    optuna = _optuna()
    from device_sim.subjects import population

    subjects = population(setup.population)
    todo = max(trials - len(complete_trials(study)), 0)
    refs_runs = 0 if "baseline" in study.user_attrs else 2 * len(subjects)
    progress = Progress(refs_runs + todo * len(subjects), out)
    with InterruptGuard().installed() as guard, _finishing(progress):
        refs = baselines(study, setup, subjects, executor, progress, guard)
        progress.best = best_text(study, refs) if complete_trials(study) else ""
        while (n := len(complete_trials(study))) < trials:
            study.sampler = make_sampler(setup.sampler, setup.seed + n)
            trial = study.ask()
            progress.trial_text = f"trial {n + 1}/{trials}"
            try:
                params = space.suggest(trial)
                scores = obj.score(
                    run_rows(executor, jobs(setup, subjects, "proposed", params), progress, guard), setup.penalty_s
                )
                trial.set_user_attr("scores", scores)
                trial.set_constraint(CONSTRAINT, obj.constraint(scores, refs["none"]))
                study.tell(trial, [scores[k] for k in obj.OBJECTIVES])
            except BaseException:
                study.tell(trial, state=optuna.trial.TrialState.FAIL)
                raise
            progress.best = best_text(study, refs)
    return refs


@contextmanager
def _finishing(progress: Progress):
    try:
        yield
    finally:
        progress.finish()
