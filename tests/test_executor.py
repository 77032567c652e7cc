"""Pluggable executors (in-process, process pool, Dask) give identical results in order."""

import csv
import io
import os
from contextlib import redirect_stderr
from pathlib import Path

import pytest

from daemon import cli, executor
from daemon.experiment import RunSpec, run_all

EXPERIMENT = ["experiment", "--subjects", "A,B", "--methods", "none,proposed", "--time-limit", "2"]


def busy(n: int) -> tuple[int, int]:
    """(n, checksum) after n iterations of arithmetic: a large n is a slow item."""
    acc = 0
    for i in range(n):
        acc = (acc + i * i) % 1000003
    return n, acc


def csv_without_wall_time(path: Path) -> str:
    rows = list(csv.reader(path.read_text().splitlines()))
    keep = [i for i, name in enumerate(rows[0]) if name != "wall_s"]
    return "\n".join(",".join(r[i] for i in keep) for r in rows)


@pytest.fixture(scope="module")
def dask_executor():
    """One Dask LocalCluster for the module (2 single-threaded worker processes), started by the
    executor itself (its LocalCluster branch); the other tests reach it by its address."""
    with executor.make("dask", 2) as ex:
        assert ex.address and ex.address.startswith("tcp://") and ex.workers == 2
        yield ex


def test_one_experiment_gives_the_same_csv_serially_on_the_pool_and_on_a_dask_local_cluster(dask_executor, tmp_path):
    """The real simulation (2 subjects x 2 methods, 2 s runs) through each executor, written by
    the experiment's CSV writer; the Dask runs go to the module's LocalCluster."""
    from daemon.report.metrics import run_metrics
    from daemon.report.tables import metrics_csv

    specs = [RunSpec(s, m, 0, time_limit_s=2.0) for m in ("none", "proposed") for s in "AB"]
    csvs = {}
    for kind, address in (("serial", None), ("pool", None), ("dask", dask_executor.address)):
        traces = run_all(specs, None, (), workers=2, executor=kind, address=address, progress=io.StringIO())
        assert [(t.subject, t.method) for t in traces] == [(s.subject, s.method) for s in specs], kind
        csvs[kind] = csv_without_wall_time(metrics_csv([run_metrics(t) for t in traces], tmp_path / f"{kind}.csv"))
    assert csvs["serial"].count("\n") == 4  # header + 2 subjects x 2 methods
    assert csvs["pool"] == csvs["serial"]
    assert csvs["dask"] == csvs["serial"]
    # the one column left out of the comparison is there (a wall-clock measurement, not a result)
    assert "wall_s" in (tmp_path / "serial.csv").read_text().splitlines()[0]


def test_results_come_back_in_submission_order_on_every_executor(dask_executor, monkeypatch):
    items = [1_000_000, 10, 20, 30, 40]  # the first is the slowest by far
    want = [busy(n) for n in items]
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", dask_executor.address)  # a running scheduler
    for kind in ("serial", "pool", "dask"):
        with executor.make(kind, 2) as ex:
            assert list(ex.map(busy, items)) == want, kind
            if kind == "dask":
                assert ex.address == dask_executor.address and ex.workers == 2


def test_a_failing_run_is_one_clear_error_naming_the_run_on_every_executor(dask_executor):
    specs = [RunSpec("A", "none", time_limit_s=1.0), RunSpec("B", "bogus", time_limit_s=1.0)]
    for kind, address in (("serial", None), ("pool", None), ("dask", dask_executor.address)):
        with pytest.raises(executor.RunFailed) as err:
            run_all(specs, None, (), workers=2, executor=kind, address=address, progress=io.StringIO())
        msg = str(err.value)
        assert msg.startswith("run 2 (RunSpec(subject='B', method='bogus'"), (kind, msg)
        assert "ConfigError" in msg and "assist.method: must be one of proposed, conventional, none" in msg
        assert "\n" not in msg and err.value.index == 1


@pytest.mark.parametrize(
    "options, expected",
    [
        (
            ["--executor", "pool", "--address", "tcp://127.0.0.1:8786"],
            "--address 'tcp://127.0.0.1:8786' needs --executor dask",
        ),
        (["--executor", "dask", "--address", "127.0.0.1:8786"], "--address: expected a scheduler address like tcp://"),
        (["--workers", "0"], "--workers: expected 1 to 512; got 0"),
    ],
)
def test_bad_executor_options_are_one_line_usage_errors(options, expected):
    err = io.StringIO()
    with redirect_stderr(err):
        code = cli.main([*EXPERIMENT, *options, "--out", os.devnull])
    assert code == 2
    assert err.getvalue().count("\n") == 1 and expected in err.getvalue()


def test_the_scheduler_address_comes_from_the_environment_only_for_dask(monkeypatch):
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "tcp://10.0.0.1:8786")
    assert executor.check("dask", 2, None) == ("dask", 2, "tcp://10.0.0.1:8786")
    assert executor.check("pool", 2, None) == ("pool", 2, None)  # the env does not redirect a pool
    assert executor.check(None, None, None)[0] == "pool"


def test_the_cost_measurement_counts_the_cpu_of_the_worker_processes():
    from daemon.bench.executors import measure
    from daemon.tune.study import run_row

    jobs = [(RunSpec(s, "proposed", 0, time_limit_s=2.0), None, ()) for s in "AB"]
    run_row(jobs[0])  # warm: imports and compiled kernels loaded (the forked workers inherit them)
    serial = measure("serial", 1, jobs)
    pool = measure("pool", 2, jobs)
    assert repr(pool["rows"]) == repr(serial["rows"])  # repr: NaN equals NaN
    # the runs' CPU is spent in the workers while this process waits: counted, it is about the
    # serial CPU; not counted, the pool's CPU would be this process's own small share
    assert pool["cpu_s"] - pool["own_cpu_s"] > 0.5 * serial["cpu_s"] > 0
