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
import queue
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from .errors import InvalidInputError, LodwError

__all__ = ["BACKENDS", "DASK_POLL_SECONDS", "SCHEDULER_CONNECT_TIMEOUT", "WorkerDiedError", "check_options",
           "parallel_map"]

#: Accepted values of ``backend``.
BACKENDS = ("loky", "dask")
#: How often (s) the dask path checks for tasks lost with their workers.
DASK_POLL_SECONDS = 0.5
#: How long (dask duration string) to wait when connecting to a dask scheduler.
SCHEDULER_CONNECT_TIMEOUT = "10s"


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
            client = Client(scheduler, timeout=SCHEDULER_CONNECT_TIMEOUT)
        except (OSError, TimeoutError, ValueError) as exc:
            raise LodwError(f"cannot connect to the dask scheduler at {scheduler!r}: {exc}") from exc
        with client:
            yield client
        return
    with LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with Client(cluster) as client:
            yield client


def _failed_by_dead_workers(client: Any) -> list[str]:
    """Keys of the client's tasks that dask gave up on because their workers died (``KilledWorker``)."""
    from distributed import KilledWorker

    out = []
    for key, state in list(client.futures.items()):
        if getattr(state, "status", None) == "error" and isinstance(getattr(state, "exception", None), KilledWorker):
            out.append(str(key))
    return out


def _dask_map(calls: Iterator[Any], jobs: int, scheduler: str | None) -> Iterator[Any]:
    """joblib's dask backend, watched: a task whose workers all died raises instead of hanging.

    joblib's dask backend never reports a task that dask marks failed with
    ``KilledWorker`` (the retrieval waits forever), so the results are pumped
    from a thread while this generator polls the client every
    :data:`DASK_POLL_SECONDS` for such tasks.
    """
    import joblib

    with _dask_client(jobs, scheduler) as client, joblib.parallel_config(backend="dask"):
        results = joblib.Parallel(n_jobs=-1, return_as="generator_unordered")(calls)
        box: queue.Queue[tuple[str, Any]] = queue.Queue()

        def pump() -> None:
            try:
                for item in results:
                    box.put(("result", item))
                box.put(("end", None))
            except BaseException as exc:  # noqa: BLE001 - handed to the consumer thread
                box.put(("error", exc))

        threading.Thread(target=pump, name="lodwlib-dask-pump", daemon=True).start()
        while True:
            try:
                kind, value = box.get(timeout=DASK_POLL_SECONDS)
            except queue.Empty:
                dead = _failed_by_dead_workers(client)
                if dead:
                    raise WorkerDiedError(f"dask gave up on {len(dead)} task(s) after their workers died "
                                          f"(KilledWorker: {dead[0]})") from None
                continue
            if kind == "result":
                yield value
            elif kind == "end":
                return
            else:
                raise value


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
    import joblib  # imported on use so that importing lodwlib (the runtime) does not load joblib
    from joblib.externals.loky.process_executor import TerminatedWorkerError

    calls = (joblib.delayed(fn)(*task) for task in tasks)
    try:
        if backend == "dask":
            yield from _dask_map(calls, jobs, scheduler)
        else:
            yield from joblib.Parallel(n_jobs=jobs, backend="loky", return_as="generator_unordered")(calls)
    except TerminatedWorkerError as exc:
        raise WorkerDiedError(f"a worker process died: {str(exc).splitlines()[0]}") from exc
