"""Optional compiled (numba) kernels beside the readable numpy implementations.

A hot function may have at most one compiled twin with the same signature, in a ``*_numba.py``
module next to it (``lrf.py`` / ``lrf_numba.py``, as ir-sim ships ``ray_casting_2d.py`` beside
``ray_casting_2d_numba.py``).  The readable function is the reference: the tests compare the
kernel against it, and it is what runs when numba is missing or when the environment variable
``TTC_ASSIST_KERNELS=python`` is set (read once per process; ``numba``, the default, uses a
kernel where one exists and numba imports).
"""

from __future__ import annotations

import importlib
import os
from typing import Callable

__all__ = ["KERNELS_ENV", "mode", "pick"]

KERNELS_ENV = "TTC_ASSIST_KERNELS"
_MODES = ("numba", "python")


def mode() -> str:
    """The kernel choice of this process: ``"numba"`` or ``"python"`` (``$TTC_ASSIST_KERNELS``).

    Returns
    -------
    str
        ``"numba"`` (default) or ``"python"``; raises ValueError naming the variable for any
        other value.
    """
    value = os.environ.get(KERNELS_ENV, "numba").strip().lower() or "numba"
    if value not in _MODES:
        raise ValueError(f"{KERNELS_ENV}={value!r}: expected one of {', '.join(_MODES)}")
    return value


def pick(readable: Callable, module: str) -> Callable:
    """The function to call for ``readable``: its compiled twin of the same name in ``module``,
    resolved on the first call, or ``readable`` itself.

    Parameters
    ----------
    readable : callable
        The numpy reference implementation.
    module : str
        Dotted name of the module holding the twin (imported lazily: node processes that never
        call it do not pay numba's import).

    Returns
    -------
    callable
        A function with the signature of ``readable``.
    """
    if mode() == "python":
        return readable
    chosen: list[Callable] = []

    def call(*args, **kwargs):
        if not chosen:
            try:
                chosen.append(getattr(importlib.import_module(module), readable.__name__))
            except ImportError:  # numba not installed: the readable one
                chosen.append(readable)
        return chosen[0](*args, **kwargs)

    call.__name__ = readable.__name__
    call.__doc__ = readable.__doc__
    return call
