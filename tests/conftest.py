import pytest

from system import System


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
