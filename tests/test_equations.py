"""docs/equations.md: every equation 1-33 of the paper has one row, every row names code that
exists, and that code carries the equation's number."""

import importlib
import inspect
import re
from pathlib import Path

import pytest

TABLE = Path(__file__).resolve().parents[1] / "docs" / "equations.md"
ROW = re.compile(r"^\|\s*(\d+)\s*\|(.*)$")


def rows() -> dict[int, str]:
    out: dict[int, str] = {}
    for line in TABLE.read_text().splitlines():
        m = ROW.match(line)
        if m:
            n = int(m.group(1))
            assert n not in out, f"equation {n} has two rows"
            out[n] = m.group(2)
    return out


def resolve(name: str):
    """The object a dotted name points at: the longest importable module prefix, then attributes."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(name)


def names(cells: str) -> list[str]:
    """The dotted names in the "implemented by" column (cells split at unescaped pipes)."""
    return re.findall(r"`([A-Za-z_][\w.]*\.[\w]+)`", re.split(r"(?<!\\)\|", cells)[1])


def mentions(source: str, n: int, exact: bool) -> bool:
    """``eq. n`` (also in a list such as ``eq. 29, 33``); outside daemon.assist also ``(n)`` and
    a range ``eq. a-b`` around n."""
    if re.search(rf"eq\. (\d+, )*{n}\b(?!-)", source):
        return True
    if exact:
        return False
    if re.search(rf"\({n}\)", source):
        return True
    return any(int(a) <= n <= int(b) for a, b in re.findall(r"eq\. (\d+)-(\d+)", source))


def test_every_equation_of_the_paper_has_exactly_one_row():
    assert sorted(rows()) == list(range(1, 34))


@pytest.mark.parametrize("n", range(1, 34))
def test_each_row_names_code_that_exists_and_carries_the_number(n):
    cells = rows()[n]
    found = names(cells)
    if not found:
        assert "not implemented:" in cells, f"eq. {n}: neither a function nor 'not implemented: why'"
        return
    for name in found:
        obj = resolve(name)
        assert callable(obj), name
    first = resolve(found[0])
    exact = found[0].startswith("daemon.assist.")
    # the function itself, or (outside daemon.assist) its module, names the equation
    where = inspect.getsource(first) if exact else inspect.getsource(inspect.getmodule(first))
    assert mentions(where, n, exact), f"eq. {n}: {found[0]} does not say 'eq. {n}'"


def test_the_checker_catches_a_missing_number():
    assert mentions("x = 1  # eq. 29, 33", 33, True) and mentions("# eq. 18, eq. 19", 19, True)
    assert not mentions("# eq. 22-23", 22, True) and mentions("# eq. 22-23", 22, False)
    assert not mentions("# eq. 3", 33, True) and not mentions("# eq. 33", 3, True)
    with pytest.raises((ImportError, AttributeError)):
        resolve("daemon.assist.ttc.no_such_function")
