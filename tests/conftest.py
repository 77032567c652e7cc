import pytest

from system import System, wait_for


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

    def make(*overrides):
        sut = System(*overrides)
        made.append(sut)
        return sut

    yield make
    for sut in made:
        sut.close()


@pytest.fixture(scope="session")
def running_system():
    """One system of the three node processes (``run`` each, healthy), shared by the tests that
    only read it or send it input it must reject; under pytest-xdist, one per worker that runs
    such a test.  A test that changes the system (parameters, kills, injection) takes
    ``make_system`` instead."""
    sut = System()
    sut.run_nodes()
    wait_for(lambda: sut.status()["healthy"], what="the shared system healthy")
    yield sut
    sut.close()
