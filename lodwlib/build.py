"""Library build: Algorithm 1 for every grid cell, in parallel, resumable, atomic.

:func:`build_library` runs :func:`compute_cell` for every cell of a
:class:`LibrarySpec` through :func:`lodwlib._parallel.parallel_map` (joblib;
loky processes or a dask.distributed cluster), receives cells as they finish
and checkpoints each one durably in ``OUT.partial/`` (one ``.npz`` per cell,
written to a temporary name, fsynced and renamed).  When every cell is there
it decides which grid edges may be blended (:func:`edge_compatibility`),
writes the HDF5 library to a temporary file, verifies it and publishes it at
``OUT`` with :func:`os.replace`; then it removes the checkpoints.

Killed at any moment, ``resume=True`` validates every checkpoint (an
unreadable one is deleted and recomputed), recomputes only the missing cells
and produces datasets bitwise equal to an uninterrupted build: each cell is a
deterministic function of the spec, and assembly reads every cell back from
its checkpoint, whichever run computed it.

:data:`BACKENDS` (re-exported from ``_parallel``) lists the accepted ``backend`` values.
joblib and tqdm are imported only when a build runs, so importing this module is cheap.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import _parallel
from ._atomic import TEMP_MARK, atomic_path, exclusive_lock, remove_stale_temps, temp_path
from ._parallel import BACKENDS
from ._version import __version__
from .blending import edge_compatibility
from .dynamics import terminal_state
from .errors import BuildError, InvalidInputError, LibraryError, LodwError
from .libspec import CellStatus, LibrarySpec
from .storage import (
    LibraryData,
    empty_cell_arrays,
    read_checkpoint,
    read_library,
    write_checkpoint,
    write_library,
)
from .waypoints import InfeasibleSurfaceError, NoFeasibleWaypointError, compute_lodws

__all__ = ["BACKENDS", "BuildReport", "CellResult", "build_library", "compute_cell"]

_MANIFEST = "manifest.json"


@dataclass(frozen=True)
class CellResult:
    """Algorithm 1's outcome for one cell (what a checkpoint holds).

    Attributes
    ----------
    index : tuple of int
        Grid index.
    status : CellStatus
    lodw : (N+1, 9)
        The chain (NaN unless ``status`` is ``VALID``).
    cover : (N+1,)
        Its expected cover rates (NaN unless valid).
    target : (9,)
        Canonical target (eq. 1) of the cell.
    failed_link : int
        Link without a candidate (``NO_FEASIBLE_WAYPOINT``), else 0.
    candidates, feasible, fallback : (N,) int
        Algorithm 1 counts per link (0 for links not reached).
    seconds : s
        Wall time of the computation (not part of the library's datasets).
    """

    index: tuple[int, ...]
    status: CellStatus
    lodw: np.ndarray
    cover: np.ndarray
    target: np.ndarray
    failed_link: int
    candidates: np.ndarray
    feasible: np.ndarray
    fallback: np.ndarray
    seconds: float

    def to_arrays(self, digest: str) -> dict[str, np.ndarray]:
        """Arrays for :func:`~lodwlib.storage.write_checkpoint` (tagged with the spec digest)."""
        return {
            "digest": np.array(digest), "index": np.array(self.index, dtype=np.int64),
            "status": np.array(int(self.status), dtype=np.uint8), "lodw": self.lodw, "cover": self.cover,
            "target": self.target, "failed_link": np.array(self.failed_link, dtype=np.int16),
            "candidates": self.candidates.astype(np.int32), "feasible": self.feasible.astype(np.int32),
            "fallback": self.fallback.astype(np.int32), "seconds": np.array(self.seconds),
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], spec: LibrarySpec, index: tuple[int, ...]) -> CellResult:
        """Validate checkpoint arrays against the spec and the expected cell.

        Raises
        ------
        LibraryError
            Missing arrays, another spec or cell, wrong shapes, unknown
            status, non-finite values in a valid chain.
        """
        want = {name: arr.shape for name, arr in empty_cell_arrays((), spec.scan.n_waypoints).items()}
        want.update({"digest": (), "index": (len(index),), "seconds": ()})
        missing = sorted(set(want) - set(arrays))
        if missing:
            raise LibraryError(f"checkpoint lacks {missing}")
        for key, shape in want.items():
            if arrays[key].shape != shape:
                raise LibraryError(f"checkpoint array {key} has shape {arrays[key].shape}, expected {shape}")
        if str(arrays["digest"]) != spec.digest():
            raise LibraryError("checkpoint belongs to another spec")
        if tuple(int(i) for i in arrays["index"]) != tuple(index):
            raise LibraryError(f"checkpoint is for cell {arrays['index'].tolist()}, expected {list(index)}")
        try:
            status = CellStatus(int(arrays["status"]))
        except ValueError as exc:
            raise LibraryError(f"checkpoint has unknown status {int(arrays['status'])}") from exc
        if status == CellStatus.VALID and not (np.all(np.isfinite(arrays["lodw"]))
                                               and np.all(np.isfinite(arrays["cover"]))):
            raise LibraryError("checkpoint of a valid cell holds non-finite values")
        return cls(
            index=tuple(index), status=status, lodw=arrays["lodw"].astype(np.float64, copy=False),
            cover=arrays["cover"].astype(np.float64, copy=False),
            target=arrays["target"].astype(np.float64, copy=False),
            failed_link=int(arrays["failed_link"]), candidates=arrays["candidates"],
            feasible=arrays["feasible"], fallback=arrays["fallback"], seconds=float(arrays["seconds"]),
        )


def compute_cell(spec: LibrarySpec, index: tuple[int, ...]) -> CellResult:
    """Run Algorithm 1 for one cell; infeasible surfaces become status codes, not errors.

    Parameters
    ----------
    spec : LibrarySpec
    index : tuple of int
        Grid index of the cell.

    Returns
    -------
    CellResult
        ``VALID`` with the chain, or another status with NaN chain and cover.
    """
    t0 = time.perf_counter()
    h, phi, v_s = spec.cell_surface(index)
    scan = spec.scan.replace(surface_velocity=tuple(v_s))
    n = scan.n_waypoints
    target = terminal_state([0.0, 0.0, h], v_s, phi, scan)
    nan_chain, nan_cover, zeros = np.full((n + 1, 9), np.nan), np.full(n + 1, np.nan), np.zeros(n, dtype=np.int32)
    status, failed_link = CellStatus.VALID, 0
    try:
        seq = compute_lodws(h, phi, scan, limits=spec.limits, uncertainty=spec.uncertainty)
    except NoFeasibleWaypointError as exc:
        status, failed_link = CellStatus.NO_FEASIBLE_WAYPOINT, exc.link
    except InfeasibleSurfaceError as exc:
        status = (CellStatus.BELOW_GROUND_CLEARANCE if exc.reason == "ground"
                  else CellStatus.PERCH_ACCELERATION_INFEASIBLE)
    if status != CellStatus.VALID:
        return CellResult(tuple(index), status, nan_chain, nan_cover, target, failed_link, zeros, zeros, zeros,
                          time.perf_counter() - t0)
    return CellResult(
        index=tuple(index), status=status, lodw=np.array(seq.states), cover=np.array(seq.cover),
        target=np.array(seq.target), failed_link=0, candidates=seq.candidates.astype(np.int32),
        feasible=seq.feasible.astype(np.int32), fallback=seq.fallback.astype(np.int32),
        seconds=time.perf_counter() - t0,
    )


def _run_cell(fn: Callable[[LibrarySpec, tuple[int, ...]], CellResult], spec: LibrarySpec,
              index: tuple[int, ...]) -> tuple[tuple[int, ...], CellResult | None, str]:
    """Worker entry: never raises, so the writer learns which cell failed."""
    try:
        return index, fn(spec, index), ""
    except Exception as exc:  # noqa: BLE001 - reported to the user with the cell it came from
        return index, None, f"{type(exc).__name__}: {exc}"


@dataclass(frozen=True)
class BuildReport:
    """What :func:`build_library` did.

    Attributes
    ----------
    path : str
        The published library.
    cells : int
        Cells in the grid.
    computed : int
        Cells computed by this run.
    reused : int
        Cells taken from valid checkpoints (``resume``).
    corrupt : int
        Checkpoints found unreadable or inconsistent, deleted and recomputed.
    invalid : int
        Cells stored with a status other than ``VALID``.
    cell_seconds : s
        Sum over all cells of their computation time.
    wall_seconds : s
        Wall time of this run.
    """

    path: str
    cells: int
    computed: int
    reused: int
    corrupt: int
    invalid: int
    cell_seconds: float
    wall_seconds: float


def _checkpoint_path(partial: str, index: tuple[int, ...]) -> str:
    return os.path.join(partial, "cell-" + "-".join(str(i) for i in index) + ".npz")


def _manifest(spec: LibrarySpec) -> dict[str, str]:
    return {"spec_digest": spec.digest(), "lodwlib_version": __version__, "spec_json": spec.to_json()}


def _remove_trash(partial: str) -> None:
    """Delete partial folders left half-removed by a build killed during its final cleanup."""
    folder, name = os.path.split(partial)
    for entry in os.listdir(folder):
        if entry.startswith(f".{name}{TEMP_MARK}") and os.path.isdir(os.path.join(folder, entry)):
            shutil.rmtree(os.path.join(folder, entry))


def _prepare(spec: LibrarySpec, out: str, partial: str, resume: bool, force: bool) -> None:
    """Create (or check, when resuming) the partial folder; refuse to overwrite silently."""
    if not resume and not force:
        for path, what in ((out, "output"), (partial, "partial build")):
            if os.path.exists(path):
                raise BuildError(f"{what} {path!r} exists; pass --resume to continue a partial build "
                                 "or --force to overwrite")
    if force and os.path.exists(partial):
        shutil.rmtree(partial)
    want = _manifest(spec)
    mpath = os.path.join(partial, _MANIFEST)
    if os.path.isdir(partial) and os.path.exists(mpath):
        try:
            with open(mpath, encoding="utf-8") as fh:
                have = json.load(fh)
        except (OSError, ValueError) as exc:
            raise BuildError(f"partial build {partial!r} has an unreadable manifest ({exc}); use --force") from exc
        for key in ("spec_digest", "lodwlib_version"):
            if have.get(key) != want[key]:
                raise BuildError(f"partial build {partial!r} was made with another "
                                 f"{'spec' if key == 'spec_digest' else 'lodwlib version'}; use --force to restart")
        return
    os.makedirs(partial, exist_ok=True)
    with atomic_path(mpath) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        json.dump(want, fh)


def _scan_checkpoints(spec: LibrarySpec, partial: str) -> tuple[list[tuple[int, ...]], int]:
    """Cells still to compute, and how many checkpoints were corrupt (deleted)."""
    remove_stale_temps(partial)
    todo, corrupt = [], 0
    for index in spec.cells():
        path = _checkpoint_path(partial, index)
        if not os.path.exists(path):
            todo.append(index)
            continue
        try:
            CellResult.from_arrays(read_checkpoint(path), spec, index)
        except LibraryError:
            os.unlink(path)
            corrupt += 1
            todo.append(index)
    return todo, corrupt


def _run_cells(spec: LibrarySpec, partial: str, todo: list[tuple[int, ...]], reused: int, jobs: int, backend: str,
               scheduler: str | None, show: bool,
               cell_function: Callable[[LibrarySpec, tuple[int, ...]], CellResult]) -> int:
    """Compute ``todo`` in parallel, checkpointing each cell as it arrives; returns how many were computed.

    A cell that raises does not stop the others: every other result is still
    received and checkpointed, then one :class:`BuildError` lists the failures.
    """
    from tqdm import tqdm  # here, not at module level: the runtime never needs it

    digest = spec.digest()
    done = 0
    failures: list[str] = []
    results = _parallel.parallel_map(_run_cell, ((cell_function, spec, ix) for ix in todo),
                                     jobs=jobs, backend=backend, scheduler=scheduler)
    with tqdm(total=spec.n_cells, initial=reused, disable=not show, unit="cell", desc="lodw build",
              file=sys.stderr) as bar:
        try:
            for index, cell, error in results:
                if cell is None:
                    h, phi, _ = spec.cell_surface(index)
                    failures.append(f"cell {list(index)} (height {h:g} m, inclination {math.degrees(phi):g} deg) "
                                    f"failed: {error}")
                    continue
                write_checkpoint(_checkpoint_path(partial, index), cell.to_arrays(digest))
                done += 1
                bar.update(1)
        except _parallel.WorkerDiedError as exc:
            failures.append(str(exc))
    if failures:
        more = f" (and {len(failures) - 3} more)" if len(failures) > 3 else ""
        raise BuildError("; ".join(failures[:3]) + more + f"; {reused + done} finished cells are kept in "
                         f"{partial!r}, rerun with --resume")
    return done


def _assemble(spec: LibrarySpec, partial: str) -> tuple[LibraryData, float]:
    arr = empty_cell_arrays(spec.shape, spec.scan.n_waypoints)
    seconds = 0.0
    for index in spec.cells():
        cell = CellResult.from_arrays(read_checkpoint(_checkpoint_path(partial, index)), spec, index)
        for key in arr:
            arr[key][index] = getattr(cell, key)
        seconds += cell.seconds
    compatible = edge_compatibility(spec, arr["lodw"], arr["target"], arr["status"])
    meta = {
        "lodwlib_version": __version__,
        "created_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "build_seconds": seconds,
    }
    return LibraryData(spec=spec, compatible=compatible, meta=meta, **arr), seconds


def _already_built(spec: LibrarySpec, out: str, t0: float) -> BuildReport:
    """``resume`` with no partial build: accept an existing library of the same spec, else refuse."""
    try:
        data = read_library(out)
    except LibraryError as exc:
        raise BuildError(f"nothing to resume and {out!r} is not a valid library ({exc}); use --force") from exc
    if data.meta.get("spec_digest") != spec.digest():
        raise BuildError(f"nothing to resume and {out!r} holds a library of another spec; use --force")
    return BuildReport(path=out, cells=spec.n_cells, computed=0, reused=spec.n_cells, corrupt=0,
                       invalid=int(np.sum(data.status != CellStatus.VALID)),
                       cell_seconds=float(data.meta["build_seconds"]), wall_seconds=time.perf_counter() - t0)


def build_library(
    spec: LibrarySpec,
    out: str | os.PathLike[str],
    *,
    jobs: int = 1,
    backend: str = "loky",
    scheduler: str | None = None,
    resume: bool = False,
    force: bool = False,
    progress: bool | None = None,
    cell_function: Callable[[LibrarySpec, tuple[int, ...]], CellResult] = compute_cell,
) -> BuildReport:
    """Build the library of ``spec`` into the HDF5 file ``out``.

    Parameters
    ----------
    spec : LibrarySpec
    out : path
        Destination; it only ever holds a complete, verified library.
        Checkpoints go to ``out + ".partial"``.
    jobs : int
        Worker processes (loky), or LocalCluster workers (dask, no scheduler).
    backend : {"loky", "dask"}
    scheduler : str, optional
        Address of a dask.distributed scheduler (backend ``"dask"``).
    resume : bool
        Continue a partial build: valid checkpoints are kept, the rest computed.
    force : bool
        Discard an existing partial build and overwrite ``out``.
    progress : bool, optional
        tqdm progress bar on stderr; default: only when stderr is a terminal.
    cell_function : callable
        ``(spec, index) -> CellResult``, default :func:`compute_cell` (must
        be picklable for parallel backends).

    Returns
    -------
    BuildReport

    Raises
    ------
    BuildError
        An existing output or partial build without ``resume``/``force``; a
        partial build of another spec or lodwlib version; a cell that raised;
        a worker that died.  Finished cells stay checkpointed.
    InvalidInputError
        Bad options.
    """
    t0 = time.perf_counter()
    if not isinstance(spec, LibrarySpec):
        raise InvalidInputError(f"spec must be a LibrarySpec, got {type(spec).__name__}")
    _parallel.check_options(jobs, backend, scheduler)
    out = os.path.abspath(os.fspath(out))
    folder = os.path.dirname(out)
    if not os.path.isdir(folder):
        raise BuildError(f"output folder {folder!r} does not exist")
    partial = out + ".partial"
    # the lock sits beside the output, so that --force cannot delete a running build's checkpoints
    with exclusive_lock(out + ".lock", f"{out!r} (a build is running)", BuildError):
        _remove_trash(partial)
        remove_stale_temps(folder, os.path.basename(out))
        if resume and not force and not os.path.exists(partial) and os.path.exists(out):
            return _already_built(spec, out, t0)
        _prepare(spec, out, partial, resume, force)
        todo, corrupt = _scan_checkpoints(spec, partial)
        reused = spec.n_cells - len(todo)
        show = sys.stderr.isatty() if progress is None else progress
        try:
            done = _run_cells(spec, partial, todo, reused, jobs, backend, scheduler, show, cell_function)
        except LodwError:
            if not any(name.startswith("cell-") for name in os.listdir(partial)):
                shutil.rmtree(partial)  # nothing to resume: do not block the next plain build
            raise
        data, cell_seconds = _assemble(spec, partial)
        write_library(out, data)
        # rename first (atomic): a kill during the removal leaves no partial build to resume
        trash = temp_path(partial, hidden=True)
        os.replace(partial, trash)
        shutil.rmtree(trash)
    invalid = int(np.sum(data.status != CellStatus.VALID))
    return BuildReport(path=out, cells=spec.n_cells, computed=done, reused=reused, corrupt=corrupt,
                       invalid=invalid, cell_seconds=cell_seconds, wall_seconds=time.perf_counter() - t0)
