"""The one place joblib enters: a parallel map that yields results as they finish (internal).

Used by the library build and the simulation runner.  Two backends:

* ``"loky"`` (default): ``jobs`` worker processes on this machine
  (``jobs = 1`` runs in the calling process, in order).
* ``"dask"``: the same tasks on a dask.distributed cluster through joblib's
  dask backend (extra ``lodwlib[dask]``): the scheduler at ``scheduler``
  (e.g. ``"tcp://10.0.0.5:8786"``), or a ``LocalCluster`` of ``jobs``
  single-threaded worker processes when none is given.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import joblib
from joblib.externals.loky.process_executor import TerminatedWorkerError

from .errors import InvalidInputError, LodwError

__all__ = ["BACKENDS", "WorkerDiedError", "parallel_map"]

#: Accepted values of ``backend``.
BACKENDS = ("loky", "dask")


class WorkerDiedError(LodwError):
    """A worker process died (killed, out of memory, crashed) while running a task."""


def check_options(jobs: int, backend: str, scheduler: str | None) -> None:
    """Raise :class:`InvalidInputError` for a bad combination of parallel options."""
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise InvalidInputError(f"jobs must be an integer >= 1, got {jobs!r}")
    if backend not in BACKENDS:
        raise InvalidInputError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if scheduler is not None and backend != "dask":
        raise InvalidInputError("a scheduler address needs backend 'dask'")


@contextlib.contextmanager
def _dask_client(jobs: int, scheduler: str | None) -> Iterator[Any]:
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as exc:
        raise LodwError("backend 'dask' needs dask.distributed: pip install 'lodwlib[dask]'") from exc
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise LodwError(f"cannot connect to the dask scheduler at {scheduler!r}: {exc}") from exc
        with client:
            yield client
        return
    with LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with Client(cluster) as client:
            yield client


def parallel_map(
    fn: Callable[..., Any],
    tasks: Iterable[tuple[Any, ...]],
    *,
    jobs: int = 1,
    backend: str = "loky",
    scheduler: str | None = None,
) -> Iterator[Any]:
    """Yield ``fn(*task)`` for every task, in the order they finish.

    Parameters
    ----------
    fn
        A module-level (picklable) function.
    tasks
        Argument tuples.
    jobs
        Worker processes (loky), or LocalCluster workers (dask without scheduler).
    backend, scheduler
        See the module docstring.

    Raises
    ------
    WorkerDiedError
        A worker process died; results already yielded stay valid.
    Exception
        Whatever ``fn`` raised (re-raised in the caller by joblib).
    """
    check_options(jobs, backend, scheduler)
    calls = (joblib.delayed(fn)(*task) for task in tasks)
    try:
        if backend == "dask":
            with _dask_client(jobs, scheduler), joblib.parallel_config(backend="dask"):
                yield from joblib.Parallel(n_jobs=-1, return_as="generator_unordered")(calls)
        else:
            yield from joblib.Parallel(n_jobs=jobs, backend="loky", return_as="generator_unordered")(calls)
    except TerminatedWorkerError as exc:
        raise WorkerDiedError(f"a worker process died: {str(exc).splitlines()[0]}") from exc
