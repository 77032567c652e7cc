"""numba, optional: :func:`njit` compiles a kernel when numba imports and leaves it as plain
Python otherwise; :func:`available` says which (the ``*_numba`` twins refuse to run without it,
so a missing numba never passes for a compiled run)."""

from __future__ import annotations

from typing import Callable

try:
    import numba
except ImportError:  # optional: the readable functions run instead
    numba = None  # type: ignore[assignment]

__all__ = ["available", "njit"]


def available() -> bool:
    """Whether numba imports (the compiled kernels can be used).

    Returns
    -------
    bool
        True when numba is installed.
    """
    return numba is not None


def njit(fn: Callable) -> Callable:
    """``fn`` compiled by ``numba.njit`` (cached on disk, GIL released), or ``fn`` itself.

    Parameters
    ----------
    fn : callable
        A kernel written in the numba subset of Python.

    Returns
    -------
    callable
        The compiled kernel, or ``fn`` when numba is missing.
    """
    return fn if numba is None else numba.njit(cache=True, nogil=True)(fn)
