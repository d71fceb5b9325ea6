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
"""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import shutil
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from . import _parallel, _ruckig
from ._version import __version__
from .dynamics import terminal_state
from .errors import BuildError, InvalidInputError, LibraryError
from .library import blend_chains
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

__all__ = ["BLEND_CHECK_WEIGHTS", "BuildReport", "CellResult", "build_library", "compute_cell",
           "edge_compatibility"]

#: Blend weights at which an edge's chains are checked for reachability.
BLEND_CHECK_WEIGHTS = (0.25, 0.5, 0.75)

_MANIFEST = "manifest.json"
_LOCK = "lock"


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
            index=tuple(index), status=status, lodw=arrays["lodw"].astype(np.float64),
            cover=arrays["cover"].astype(np.float64), target=arrays["target"].astype(np.float64),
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


def edge_compatibility(spec: LibrarySpec, lodw: np.ndarray, target: np.ndarray,
                       status: np.ndarray) -> dict[str, np.ndarray]:
    """Which grid edges may be blended at query time.

    An edge (two neighbouring cells along one axis) is compatible when both
    cells are valid and, at each of :data:`BLEND_CHECK_WEIGHTS`, the chain
    :func:`~lodwlib.library.blend_chains` makes for the intermediate surface
    is reachable segment by segment (ruckig oracle, ground included).

    Parameters
    ----------
    lodw : (*G, N+1, 9)
    target : (*G, 9)
    status : (*G,)

    Returns
    -------
    dict of axis -> uint8 array
        Grid shape with that axis one shorter.
    """
    T = spec.scan.segment_time
    coords = [getattr(spec, a) for a in spec.axes]
    valid = status == CellStatus.VALID
    out = {}
    for ax, name in enumerate(spec.axes):
        shape = list(spec.shape)
        shape[ax] -= 1
        comp = np.zeros(shape, dtype=np.uint8)
        for lo in np.ndindex(*shape):
            hi = lo[:ax] + (lo[ax] + 1,) + lo[ax + 1:]
            if not (valid[lo] and valid[hi]):
                continue
            ok = True
            for w in BLEND_CHECK_WEIGHTS:
                point = [c[i] for c, i in zip(coords, lo, strict=True)]
                point[ax] = (1.0 - w) * coords[ax][lo[ax]] + w * coords[ax][hi[ax]]
                speed = point[2] if len(point) > 2 else None
                new_target = terminal_state([0.0, 0.0, point[0]], spec.canonical_velocity(speed), point[1], spec.scan)
                chain = blend_chains(np.stack([lodw[lo], lodw[hi]]), np.stack([target[lo], target[hi]]),
                                     np.array([1.0 - w, w]), new_target, T)
                if not all(_ruckig.state_reachable(chain[k], chain[k - 1], T, spec.limits)
                           for k in range(1, chain.shape[0])):
                    ok = False
                    break
            comp[lo] = ok
        out[name] = comp
    return out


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


@contextlib.contextmanager
def _locked(partial: str) -> Iterator[None]:
    """Exclusive lock on the partial folder: two builds cannot write the same checkpoints."""
    fd = os.open(os.path.join(partial, _LOCK), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            import fcntl

            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:  # pragma: no cover - not POSIX
            pass
        except OSError as exc:
            raise BuildError(f"another build is writing {partial!r}") from exc
        yield
    finally:
        os.close(fd)


def _manifest(spec: LibrarySpec) -> dict[str, str]:
    return {"spec_digest": spec.digest(), "lodwlib_version": __version__, "spec_json": spec.to_json()}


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
    tmp = f"{mpath}.tmp-{os.getpid()}"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(want, fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, mpath)


def _scan_checkpoints(spec: LibrarySpec, partial: str) -> tuple[list[tuple[int, ...]], int]:
    """Cells still to compute, and how many checkpoints were corrupt (deleted)."""
    for name in os.listdir(partial):
        if ".tmp-" in name:
            os.unlink(os.path.join(partial, name))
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


def _clean_stale_outputs(out: str) -> None:
    folder, name = os.path.split(out)
    prefix = f".{name}.tmp-"
    for entry in os.listdir(folder):
        if entry.startswith(prefix):
            os.unlink(os.path.join(folder, entry))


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
    if resume and not force and not os.path.exists(partial) and os.path.exists(out):
        return _already_built(spec, out, t0)
    _prepare(spec, out, partial, resume, force)
    with _locked(partial):
        _clean_stale_outputs(out)
        todo, corrupt = _scan_checkpoints(spec, partial)
        reused = spec.n_cells - len(todo)
        show = sys.stderr.isatty() if progress is None else progress
        digest = spec.digest()
        done = 0
        results = _parallel.parallel_map(_run_cell, ((cell_function, spec, ix) for ix in todo),
                                         jobs=jobs, backend=backend, scheduler=scheduler)
        with tqdm(total=spec.n_cells, initial=reused, disable=not show, unit="cell", desc="lodw build",
                  file=sys.stderr) as bar:
            try:
                for index, cell, error in results:
                    if cell is None:
                        h, phi, _ = spec.cell_surface(index)
                        raise BuildError(
                            f"cell {list(index)} (height {h:g} m, inclination {np.degrees(phi):g} deg) failed: "
                            f"{error}; {reused + done} finished cells are kept in {partial!r}, rerun with --resume"
                        )
                    write_checkpoint(_checkpoint_path(partial, index), cell.to_arrays(digest))
                    done += 1
                    bar.update(1)
            except _parallel.WorkerDiedError as exc:
                raise BuildError(f"{exc}; {reused + done} finished cells are kept in {partial!r}, "
                                 "rerun with --resume") from exc
            finally:
                close = getattr(results, "close", None)
                if close is not None:
                    close()
        data, cell_seconds = _assemble(spec, partial)
        write_library(out, data)
        invalid = int(np.sum(data.status != CellStatus.VALID))
    shutil.rmtree(partial)
    return BuildReport(path=out, cells=spec.n_cells, computed=done, reused=reused, corrupt=corrupt,
                       invalid=invalid, cell_seconds=cell_seconds, wall_seconds=time.perf_counter() - t0)
