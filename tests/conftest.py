import fcntl
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

import pytest

from system import System, wait_for


# The suite's schedule on a few cores (pytest-xdist, ``--dist loadgroup`` in pyproject.toml).
# Modules whose tests share one expensive module-scoped fixture (a system of node processes,
# a Dask cluster, a benchmark run): all their tests go to one worker, which builds it once.
SHARED_FIXTURE_MODULES = (
    "test_tune.py",  # a study of 3 trials (~5 CPU-s; built on both workers before it was grouped)
    "test_hostile.py",  # three node processes under attack
    "test_system_cli.py",  # three node processes
    "test_runtime_zenoh.py",  # three node processes, driving
    "test_executor.py",  # a Dask LocalCluster
    "test_bench_transport.py",  # a quick transport benchmark
    "test_bench_assist.py",  # seeded scans
    "test_report_figures.py",  # a synthetic experiment
)
# Modules started first, the longest first (per-module sums of --durations, -n 2), so that no
# long test starts last while the other worker has nothing left; the rest follow as collected.
LONGEST_FIRST = (
    "test_tune.py",
    "test_hostile.py",
    "test_executor.py",
    "test_faults.py",
    "test_system_processes.py",
    "test_ros2_system.py",
    "test_viz_record.py",
    "test_underload.py",
    "test_supervisor.py",
    "test_viz_drive.py",
    "test_virtual_system.py",
    "test_experiment.py",
    "test_sim_state.py",
    "test_fuzz.py",
    "test_viz_live.py",
    "test_bench_system.py",
    "test_system_notify.py",
    "test_system_cli.py",
    "test_net_acl.py",
    "test_runtime_zenoh.py",
    "test_net_netns.py",
    "test_net_tls.py",
    "test_bench_transport.py",
)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Order the modules longest first (a stable sort: each module's tests stay together and in
    order, so a module-scoped fixture is set up once) and group the tests of a shared fixture:
    ``running_system`` and the modules of SHARED_FIXTURE_MODULES."""
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))
    for item in items:
        if item.path.name in SHARED_FIXTURE_MODULES:
            item.add_marker(pytest.mark.xdist_group(item.path.name))
        elif "running_system" in item.fixturenames:
            item.add_marker(pytest.mark.xdist_group("running_system"))


LOCK_DIR = pytest.StashKey[str]()  # the controller's folder of the two lock files below
LOCK_DIR_INPUT = "ttc_assist_lock_dir"  # its name in each xdist worker's workerinput


def pytest_configure(config):
    config.addinivalue_line(
        "markers",
        "realtime: judges a 1 kHz loop in real time (against a reference loop or a rate); under "
        "xdist it runs alone: no other test of the suite runs on another worker meanwhile",
    )
    if not hasattr(config, "workerinput"):  # the controller, or a run without xdist
        config.stash[LOCK_DIR] = tempfile.mkdtemp(prefix="ttc-assist-tests-")


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node):
    """xdist, in the controller: tell each worker where the lock files are."""
    node.workerinput[LOCK_DIR_INPUT] = node.config.stash[LOCK_DIR]


def pytest_unconfigure(config):
    if LOCK_DIR in config.stash:  # the controller, after every worker has ended
        shutil.rmtree(config.stash[LOCK_DIR], ignore_errors=True)


@contextmanager
def machine_share(lock_dir: str | None, alone: bool):
    """Hold the suite's share of the machine for one test: shared by every test, exclusive for a
    ``realtime`` one, across the xdist workers of one run (two ``flock`` files in ``lock_dir``,
    the controller's temporary folder).  A realtime test waits for the tests running on the
    other workers to end and none starts until it has ended; a turnstile taken first by every
    test lets a waiting realtime test in before later shared ones (a writer-preferring lock).
    Without xdist (``lock_dir`` None) there is one process: nothing to take."""
    if lock_dir is None:
        yield
        return
    base = Path(lock_dir)
    with open(base / "turnstile", "a") as turnstile, open(base / "room", "a") as room:
        fcntl.flock(turnstile, fcntl.LOCK_EX)
        if not alone:
            fcntl.flock(turnstile, fcntl.LOCK_UN)
        fcntl.flock(room, fcntl.LOCK_EX if alone else fcntl.LOCK_SH)
        if alone:
            fcntl.flock(turnstile, fcntl.LOCK_UN)
        yield  # both released when the files close


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Each test (with the set-up and teardown of the fixtures it opens or closes) inside its
    share of the machine: the load a realtime test's reference loop shares with it is then the
    VM's and the test's own, not that of another test of the suite."""
    lock_dir = getattr(item.config, "workerinput", {}).get(LOCK_DIR_INPUT)
    with machine_share(lock_dir, item.get_closest_marker("realtime") is not None):
        return (yield)


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    """Keep each phase's report on the test item (``item.rep_call``): a fixture can then tell
    at teardown whether the test itself passed (pytest's documented recipe)."""
    rep = yield
    setattr(item, f"rep_{rep.when}", rep)
    return rep


@pytest.fixture
def system():
    """A fresh system under test (free ports, own namespace); every process is stopped after."""
    sut = System()
    yield sut
    sut.close()


@pytest.fixture
def make_system():
    made = []

    def make(*overrides, compiled=False):
        sut = System(*overrides, compiled=compiled)
        made.append(sut)
        return sut

    yield make
    for sut in made:
        sut.close()


@pytest.fixture(scope="module")
def running_system():
    """One system of the three node processes (``run`` each, healthy), shared by the tests of a
    module that only read it or send it input it must reject (grouped on one xdist worker).  A
    test that changes the system (parameters, kills, injection) takes ``make_system`` instead.
    It runs the shipped default (the compiled kernels).  Module-scoped, not session-scoped: idle,
    the three nodes still cost ~0.4 of a core (measured at load 7), which a session fixture paid
    from its first test to the end of the run."""
    sut = System(compiled=True)
    try:  # stopped also when it never comes up: a failed set-up runs no teardown after its yield
        sut.run_nodes()
        wait_for(lambda: sut.status()["healthy"], what="the shared system healthy")
        yield sut
    finally:
        sut.close()
