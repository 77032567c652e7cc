"""Pluggable executors for independent runs: in-process, the local process pool, or Dask.

One interface: :meth:`Executor.map` submits a list of picklable items to a picklable top-level
function and yields the results **in submission order**, whichever order they finish in.  The
experiment runner (``ttc-assist experiment``, its latency sweep) and the tuner
(``ttc-assist tune``) use it; ``--executor``, ``--workers`` and ``--address`` pick one:

- ``serial``: in this process, one after the other (the reference; no pickling);
- ``pool`` (default): :class:`concurrent.futures.ProcessPoolExecutor` with ``workers`` processes;
- ``dask``: a ``dask.distributed`` client — a ``LocalCluster`` of ``workers`` single-threaded
  worker processes, or, with ``--address tcp://host:8786`` (or ``$DASK_SCHEDULER_ADDRESS``), the
  scheduler of a real cluster whose workers have ttc-assist installed and can read the
  configuration and course files named on the command line.

Runs are seeded and deterministic, so the same items give the same results on every executor
(tests/test_executor.py compares the CSVs byte for byte).  A run that raises is reported once,
as :class:`RunFailed` naming the run and its error; the remaining runs are cancelled.  The error
is caught inside the worker and sent back as text, so an exception that does not pickle cannot
break the pool.
"""

from __future__ import annotations

import os
import signal
import traceback
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator

KINDS = ("serial", "pool", "dask")
MAX_WORKERS = 512
ADDRESS_SCHEMES = ("tcp://", "tls://", "inproc://", "ucx://", "ws://", "wss://")


class RunFailed(RuntimeError):
    """One run raised: ``index`` is its position in the submitted list."""

    def __init__(self, index: int, item_text: str, error: str):
        super().__init__(f"run {index + 1} ({item_text}) failed: {error}")
        self.index, self.item_text, self.error = index, item_text, error


@dataclass(frozen=True)
class _Failure:
    error: str
    trace: str


def _describe(item) -> str:
    text = repr(item[0] if isinstance(item, tuple) and item else item)
    return text if len(text) <= 200 else text[:197] + "..."


def _guarded(fn: Callable, item):
    """Run ``fn(item)`` in a worker; an exception comes back as a picklable :class:`_Failure`."""
    try:
        return fn(item)
    except Exception as err:  # reported by the parent as one RunFailed
        return _Failure(f"{type(err).__name__}: {err}", traceback.format_exc())


class _Guard:
    """``_guarded`` bound to ``fn`` (a picklable callable for both pool and Dask)."""

    def __init__(self, fn: Callable):
        self.fn = fn

    def __call__(self, item):
        return _guarded(self.fn, item)


def _checked(index: int, item, result):
    if isinstance(result, _Failure):
        raise RunFailed(index, _describe(item), result.error)
    return result


def _ignore_sigint() -> None:
    """Pool workers leave Ctrl-C to the parent, which cancels the runs and stops cleanly."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class Executor:
    """Base: a context manager whose :meth:`map` yields results in submission order."""

    kind = "serial"
    workers = 1

    def map(self, fn: Callable, items: Iterable) -> Iterator:
        raise NotImplementedError

    def close(self) -> None:
        """Release the workers (idempotent)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SerialExecutor(Executor):
    """In this process, in order: the reference every other executor must equal."""

    def map(self, fn, items):
        for i, item in enumerate(items):
            yield _checked(i, item, _guarded(fn, item))


class PoolExecutor(Executor):
    """The local process pool (``workers`` processes, started on first use)."""

    kind = "pool"

    def __init__(self, workers: int):
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None

    def map(self, fn, items):
        items = list(items)
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.workers, initializer=_ignore_sigint)
        futures = [self._pool.submit(_guarded, fn, item) for item in items]
        try:
            for i, (item, fut) in enumerate(zip(items, futures)):
                yield _checked(i, item, fut.result())
        finally:
            for fut in futures:
                fut.cancel()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskExecutor(Executor):
    """A ``dask.distributed`` client: a LocalCluster of ``workers`` processes, or ``address``."""

    kind = "dask"

    def __init__(self, workers: int, address: str | None = None):
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise RuntimeError("--executor dask needs dask.distributed: pip install 'ttc-assist[tune]'") from None
        import logging

        self.address = address
        self._cluster = None
        if address:
            self._client = Client(address, timeout="30s")
            self.workers = len(self._client.scheduler_info().get("workers", {})) or workers
        else:
            self._cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.CRITICAL,  # a worker's heartbeat error while the cluster closes is noise
            )
            self._client = Client(self._cluster)
            self.workers = workers
            self.address = self._cluster.scheduler_address  # other clients may share this cluster

    def map(self, fn, items):
        from dask.distributed import as_completed

        items = list(items)
        futures = self._client.map(_Guard(fn), items, pure=False)
        index = {fut.key: i for i, fut in enumerate(futures)}
        done: dict[int, object] = {}
        nxt = 0
        try:
            for fut, result in as_completed(futures, with_results=True):
                done[index[fut.key]] = result
                while nxt in done:  # reorder: yield by submission index
                    yield _checked(nxt, items[nxt], done.pop(nxt))
                    nxt += 1
        finally:
            self._client.cancel(futures)

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None


def default_workers(n_items: int = 2) -> int:
    """Up to two cores (the machine is shared), one when there is one item."""
    return min(os.cpu_count() or 1, 2 if n_items > 1 else 1)


def check(kind: str | None = "pool", workers: int | None = None, address: str | None = None) -> tuple:
    """Validated ``(kind, workers, address)``; ``kind`` None is ``pool``; ``address`` defaults to
    $DASK_SCHEDULER_ADDRESS (used with ``--executor dask``).  Raises ValueError naming the bad option."""
    kind = kind or "pool"
    if kind not in KINDS:
        raise ValueError(f"--executor: expected one of {', '.join(KINDS)}; got {kind!r}")
    if workers is not None and not 1 <= workers <= MAX_WORKERS:
        raise ValueError(f"--workers: expected 1 to {MAX_WORKERS}; got {workers}")
    if address and kind != "dask":
        raise ValueError(f"--address {address!r} needs --executor dask (got --executor {kind})")
    address = (address or os.environ.get("DASK_SCHEDULER_ADDRESS") or None) if kind == "dask" else None
    if address and not address.startswith(ADDRESS_SCHEMES):
        raise ValueError(f"--address: expected a scheduler address like tcp://host:8786; got {address!r}")
    return kind, workers or default_workers(), address


def make(kind: str | None = "pool", workers: int | None = None, address: str | None = None) -> Executor:
    """The executor named ``kind`` (options as :func:`check`)."""
    kind, workers, address = check(kind, workers, address)
    if kind == "serial":
        return SerialExecutor()
    if kind == "pool":
        return PoolExecutor(workers)
    return DaskExecutor(workers, address)


def add_options(parser) -> None:
    """``--executor``, ``--workers``, ``--address`` on an argparse parser."""
    parser.add_argument(
        "--executor", choices=KINDS, default=None, help="where runs execute (default pool; serial for one worker)"
    )
    parser.add_argument("--workers", type=int, default=None, help="parallel runs (default: up to 2 cores)")
    parser.add_argument(
        "--address",
        metavar="URL",
        default=None,
        help="Dask scheduler, e.g. tcp://host:8786 (default $DASK_SCHEDULER_ADDRESS; else a LocalCluster)",
    )
