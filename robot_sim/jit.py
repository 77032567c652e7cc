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
    """``fn`` compiled by ``numba.njit`` (GIL released), or ``fn`` itself without numba.

    Cached on disk where numba finds a writable cache directory; where it finds none (a
    read-only install, a systemd ``DynamicUser=`` unit with ``ProtectSystem=strict``) numba
    refuses ``cache=True`` with a RuntimeError at decoration, so the kernel is compiled at each
    start instead.

    Parameters
    ----------
    fn : callable
        A kernel written in the numba subset of Python.

    Returns
    -------
    callable
        The compiled kernel, or ``fn`` when numba is missing.
    """
    if numba is None:
        return fn
    try:
        return numba.njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return numba.njit(nogil=True)(fn)
