"""Runtime lookup: open a LODW library and fetch the chain for a detected surface.

:meth:`Library.open` validates a file and loads all of it into numpy arrays
(h5py is never touched afterwards: it serialises threads, and a damaged file
could crash the interpreter in the middle of a control loop).
:meth:`Library.query` (and :meth:`Library.lookup`, the same without warnings)
then works on memory only and makes no reachability calls:

0. a surface given by its normal (any heading) is rotated into its heading
   frame (:func:`lodwlib.dynamics.heading_rotation`), where it is canonical;
   the result is rotated back to the world frame;
1. the query's grid coordinates are ``(height = surface_position z,
   inclination[, surface_speed = surface_velocity . direction])``; outside
   the grid they are clamped and the result is flagged ``extrapolated``
   (:meth:`Library.query` also warns, :class:`~lodwlib.errors.LodwWarning`);
2. the neighbouring cells (multilinear weights) are blended when every cell
   is valid and every grid edge between them was found *compatible* at build
   time (chains blended along the edge stay reachable segment by segment);
   otherwise the better neighbour (highest ``cover[1]``, then the nearest)
   is used alone, flagged :attr:`LookupKind.FALLBACK`;
3. Property 2 moves the result to the query's exact target (eq. 1 at the
   detected position, velocity and inclination): waypoint ``k`` moves by
   ``exp(-A k T) [dp, dv, 0]``, and ``states[0]`` is the exact target.

:func:`lodwlib.blending.blend_chains` is the one implementation of steps
2-3 (the build uses it when it decides compatibility); a query computes the
same with per-cell precomputed ``chain - M target`` (see its Notes).
"""

from __future__ import annotations

import bisect
import dataclasses
import importlib.resources
import itertools
import math
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ._validation import as_finite_array, as_finite_float, as_normal
from .blending import finish_blend, shift_matrix
from .dynamics import (
    CANONICAL_HEADING,
    heading_unchecked,
    local_normal_unchecked,
    rotate_states,
    tangent_unchecked,
    terminal_state_frame_unchecked,
    terminal_state_unchecked,
    yaw_matrix,
)
from .errors import InvalidInputError, LodwError, LodwWarning
from .libspec import CellStatus, LibrarySpec
from .storage import LibraryData, read_library
from .waypoints import LodwSequence, LookupKind

__all__ = ["Library", "NoLibraryEntryError", "default_library_path"]


#: Bound on each coordinate of a queried surface position (m); beyond it the arithmetic loses meaning.
MAX_QUERY_POSITION = 1e6
#: Bound on each component of a queried surface velocity (m/s).
MAX_QUERY_SPEED = 1e3


def _vector3(value: Any, name: str, bound: float) -> list[float]:
    """A finite 3-vector with ``|x_i| <= bound``, as floats (fast path of :func:`as_finite_array`)."""
    if isinstance(value, np.ndarray) and value.shape == (3,) and value.dtype.kind in "fiu":
        xyz = value.tolist()
    elif isinstance(value, (list, tuple)) and len(value) == 3 and all(type(c) in (float, int) for c in value):
        xyz = list(value)
    else:
        xyz = as_finite_array(value, name, (3,)).tolist()
    x, y, z = (float(c) for c in xyz)
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        as_finite_array(value, name, (3,))  # raises with the standard message
    if max(abs(x), abs(y), abs(z)) > bound:
        raise InvalidInputError(f"{name} components must be within +-{bound:g}, got {[x, y, z]}")
    return [x, y, z]


class NoLibraryEntryError(LodwError):
    """Every library cell around the queried surface is invalid (no chain exists there)."""


def default_library_path() -> Path:
    """Path of the shipped default library (``data/default.h5``, installed as package ``lodwlib_data``)."""
    return Path(str(importlib.resources.files("lodwlib_data") / "default.h5"))


class Library:
    """A LODW library loaded into memory.  Create it with :meth:`open`.

    (``Library(data)`` also works on a :class:`~lodwlib.storage.LibraryData`;
    its arrays are made read-only, since the lookup tables are derived from them.)

    Attributes
    ----------
    spec : LibrarySpec
        Grid and settings it was built with.
    grid : dict of axis -> (K,) ndarray
        Grid coordinates (height m, inclination rad[, surface_speed m/s]).
    segment_time : s
        ``T`` of every chain.
    data : LibraryData
        All arrays of the file (read-only).
    path : str or None
        The file it was read from.
    """

    def __init__(self, data: LibraryData) -> None:
        self.data = data
        self.spec: LibrarySpec = data.spec
        self.grid: dict[str, np.ndarray] = data.spec.grid
        self.segment_time: float = data.spec.scan.segment_time
        self.path: str | None = data.meta.get("path")
        for arr in (*data.arrays().values(), *self.grid.values()):
            arr.flags.writeable = False
        shape = data.spec.shape
        n_cells = int(np.prod(shape))
        n1 = data.lodw.shape[-2]
        self._n1 = n1
        self._shift = shift_matrix(n1, self.segment_time)
        chains = data.lodw.reshape(n_cells, n1 * 9)
        #: per cell ``chain - M target`` (see :func:`blend_chains`)
        self._anchored = chains - data.target.reshape(n_cells, 9) @ self._shift.T
        self._coords = [g.tolist() for g in self.grid.values()]
        self._cover = data.cover.reshape(n_cells, -1)
        self._valid = (data.status == CellStatus.VALID).reshape(-1).tolist()
        # cover[1] ranks fallback candidates; invalid cells (NaN) are never candidates, -1 just keeps it a float
        self._cover1 = np.nan_to_num(self._cover[:, 1], nan=-1.0).tolist()
        self._strides = [int(s) for s in np.cumprod((1,) + shape[::-1])[-2::-1]]
        self._compatible = [data.compatible[a] for a in data.spec.axes]
        self._direction = data.spec.speed_direction if data.spec.surface_speed is not None else None
        self._stats = (data.candidates.reshape(n_cells, -1), data.feasible.reshape(n_cells, -1),
                       data.fallback.reshape(n_cells, -1))
        # Blendability of each full grid block, by the flat index of its lower corner.
        self._block_ok = [False] * n_cells
        if all(k >= 2 for k in shape):
            for lo in np.ndindex(*(k - 1 for k in shape)):
                per_axis = [[(i, 0.5), (i + 1, 0.5)] for i in lo]
                flats = [self._flat(c) for c in itertools.product(*per_axis)]
                self._block_ok[flats[0]] = self._blendable(per_axis, flats)

    def _flat(self, corner: tuple[tuple[int, float], ...]) -> int:
        return sum(ix * s for (ix, _), s in zip(corner, self._strides, strict=True))

    @classmethod
    def open(cls, path: str | os.PathLike[str] | None = None) -> Library:
        """Validate and load a library file; ``None`` opens the shipped default library.

        Raises
        ------
        LibraryError
            Missing, not HDF5, truncated or damaged file, wrong ``schema_version``,
            missing datasets, NaN in valid cells (the message names the file).
        """
        return cls(read_library(default_library_path() if path is None else path))

    def __repr__(self) -> str:
        grid = " x ".join(f"{a}[{len(g)}]" for a, g in self.grid.items())
        return f"<Library {self.path or '(memory)'}: {grid}, N={self.spec.scan.n_waypoints}>"

    # ------------------------------------------------------------------ lookup
    def _locate(self, coords: list[float]) -> tuple[list[list[tuple[int, float]]], bool]:
        """Per axis, the ``(index, weight)`` pairs of the bracketing grid points (zero weights dropped)."""
        out = []
        extrapolated = False
        for x, g in zip(coords, self._coords, strict=True):
            if x < g[0] or x > g[-1]:
                extrapolated = True
                x = min(max(x, g[0]), g[-1])
            if len(g) == 1:
                out.append([(0, 1.0)])
                continue
            i = min(max(bisect.bisect_right(g, x) - 1, 0), len(g) - 2)
            t = (x - g[i]) / (g[i + 1] - g[i])
            pairs = [(i, 1.0 - t), (i + 1, t)]
            out.append([p for p in pairs if p[1] > 0.0])
        return out, extrapolated

    def _blendable(self, per_axis: list[list[tuple[int, float]]], flats: list[int]) -> bool:
        if not all(self._valid[f] for f in flats):
            return False
        for ax, pairs in enumerate(per_axis):
            if len(pairs) < 2:
                continue
            lo = pairs[0][0]
            others = [[p[0] for p in per_axis[b]] if b != ax else [lo] for b in range(len(per_axis))]
            for idx in itertools.product(*others):
                if not self._compatible[ax][idx]:
                    return False
        return True

    def query(self, surface_position: Any, surface_velocity: Any, inclination: float | None = None, *,
              normal: Any = None) -> LodwSequence:
        """The LODW chain for a detected surface, world frame; warns when the result is doubtful.

        Parameters
        ----------
        surface_position : (3,) m
            Detected contact point ``p_s`` (its z is the grid's height).
        surface_velocity : (3,) m/s
            Detected surface velocity.
        inclination : rad, optional
            ``phi_s`` in ``[0, pi/2]`` of a canonical surface (car along +Y).
        normal : (3,), optional
            Instead of ``inclination``: the unit outward normal at any heading
            (``n_z >= 0``).  The chain is looked up in the surface's heading frame
            (where the speed-axis coordinate, if the library has one, is taken) and
            rotated back.  Exactly one of the two is given.

        Returns
        -------
        LodwSequence
            ``states[0]`` is the exact target (eq. 1) for this surface;
            ``cover`` is the weighted blend of the cells' stored cover rates
            (an estimate); ``cells`` lists ``(grid index, weight)``;
            ``extrapolated`` is set when the query was clamped to the grid;
            ``lookup`` is ``INTERPOLATED`` or ``FALLBACK``; ``inclination`` is
            ``acos(n_z)`` for a normal.

        Warns
        -----
        LodwWarning
            The query was clamped to the grid (``extrapolated``), or some waypoint is
            below ``limits.ground_height``.

        Raises
        ------
        InvalidInputError
            Bad shapes, NaN/inf, inclination outside ``[0, pi/2]``, a downward or
            non-unit normal, not exactly one of ``inclination`` and ``normal``.
        NoLibraryEntryError
            Every neighbouring cell is invalid.
        """
        seq = self.lookup(surface_position, surface_velocity, inclination, normal=normal)
        if seq.extrapolated:
            warnings.warn(f"library query at height {seq.surface_position[2]:.4g} m, inclination "
                          f"{math.degrees(seq.inclination):.4g} deg is outside the grid: clamped to it (extrapolated)",
                          LodwWarning, stacklevel=2)
        ground = self.spec.limits.ground_height
        low = float(seq.states[:, 2].min())
        if low < ground:
            warnings.warn(f"library query: a waypoint is below the ground (z {low:.3g} m < ground_height "
                          f"{ground:g} m)", LodwWarning, stacklevel=2)
        return seq

    def lookup(self, surface_position: Any, surface_velocity: Any, inclination: float | None = None, *,
               normal: Any = None) -> LodwSequence:
        """:meth:`query` without its warnings (for a caller that checks ``extrapolated`` itself: the planner).

        Same parameters, result and exceptions as :meth:`query`.
        """
        p = _vector3(surface_position, "surface_position", MAX_QUERY_POSITION)
        v = _vector3(surface_velocity, "surface_velocity", MAX_QUERY_SPEED)
        if (inclination is None) == (normal is None):
            raise InvalidInputError("give exactly one of inclination and normal")
        if normal is None:
            phi = as_finite_float(inclination, "inclination", 0.0, math.pi / 2)
            return self._lookup(p, v, phi, None, None)
        n = as_normal(normal, "normal")
        phi = math.acos(min(max(float(n[2]), 0.0), 1.0))
        pa, va = np.array(p), np.array(v)
        delta = heading_unchecked(n, va) - CANONICAL_HEADING
        if delta == 0.0:
            return self._lookup(p, v, phi, n, None)
        rot = yaw_matrix(delta)
        local = self._lookup((rot.T @ pa).tolist(), (rot.T @ va).tolist(), phi, local_normal_unchecked(n, rot), rot)
        return dataclasses.replace(local, surface_position=pa, surface_velocity=va)

    def _lookup(self, p: list[float], v: list[float], phi: float, normal: np.ndarray | None,
                rot: np.ndarray | None) -> LodwSequence:
        """The lookup in the heading frame (``p, v, normal`` local); states rotated by ``rot`` if given."""
        coords = [p[2], phi]
        if self._direction is not None:
            coords.append(float(self._direction @ v))
        per_axis, extrapolated = self._locate(coords)
        corners = list(itertools.product(*per_axis))
        flats = [self._flat(c) for c in corners]
        weights = [math.prod(w for _, w in c) for c in corners]
        if len(corners) == 1 << len(per_axis):
            blend = self._block_ok[flats[0]]
        else:  # on a grid line or point: check the edges actually used
            blend = self._blendable(per_axis, flats)
        if blend:
            kind = LookupKind.INTERPOLATED
        else:
            usable = [j for j, f in enumerate(flats) if self._valid[f]]
            if not usable:
                where = ", ".join(f"{a} {x:.4g}" for a, x in zip(self.spec.axes, coords, strict=True))
                raise NoLibraryEntryError(f"no valid library cell around {where}: no chain exists there")
            best = max(usable, key=lambda j: (self._cover1[flats[j]], weights[j]))
            flats, weights, corners = [flats[best]], [1.0], [corners[best]]
            kind = LookupKind.FALLBACK
        w = np.array(weights)
        pa, va = np.array(p), np.array(v)
        if normal is None:
            target = terminal_state_unchecked(p, v, phi, self.spec.scan)
        else:
            target = terminal_state_frame_unchecked(pa, va, normal, tangent_unchecked(normal, CANONICAL_HEADING),
                                                    self.spec.scan)
        states = finish_blend(w @ self._anchored[flats], self._shift, target, self._n1)
        if rot is not None:
            states = rotate_states(states, rot)
        cover = w @ self._cover[flats]
        main = flats[max(range(len(weights)), key=weights.__getitem__)]
        states.flags.writeable = False
        cover.flags.writeable = False
        cells = tuple((tuple(ix for ix, _ in c), wt) for c, wt in zip(corners, weights, strict=True))
        return LodwSequence(
            states=states, cover=cover, segment_time=self.segment_time, surface_position=pa,
            surface_velocity=va, inclination=phi, candidates=self._stats[0][main],
            feasible=self._stats[1][main], fallback=self._stats[2][main], extrapolated=extrapolated,
            cells=cells, lookup=kind,
        )

    def chain(self, index: tuple[int, ...]) -> LodwSequence:
        """The stored chain of one cell, at its canonical target.

        Parameters
        ----------
        index : tuple of int
            Grid index ``(height, inclination[, surface_speed])``.

        Raises
        ------
        NoLibraryEntryError
            The cell is invalid (its status names why).
        """
        index = tuple(int(i) for i in index)
        status = CellStatus(int(self.data.status[index]))
        if status != CellStatus.VALID:
            raise NoLibraryEntryError(f"library cell {index} is invalid: {status.name}")
        h, phi, v_s = self.spec.cell_surface(index)
        return LodwSequence(
            states=self.data.lodw[index], cover=self.data.cover[index], segment_time=self.segment_time,
            surface_position=np.array([0.0, 0.0, h]), surface_velocity=v_s, inclination=phi,
            candidates=self.data.candidates[index], feasible=self.data.feasible[index],
            fallback=self.data.fallback[index], cells=((index, 1.0),), lookup=LookupKind.INTERPOLATED,
        )

    # ----------------------------------------------------------------- summary
    def summary(self) -> dict[str, Any]:
        """Spec, grid, cell counts by status, compatible edges, file size and build time (plain types)."""
        status = self.data.status
        counts = {s.name: int(np.sum(status == s)) for s in CellStatus}
        edges = {a: [int(c.sum()), int(c.size)] for a, c in self.data.compatible.items()}
        meta = self.data.meta
        return {
            "path": self.path,
            "file_bytes": meta.get("file_bytes"),
            "lodwlib_version": meta.get("lodwlib_version"),
            "created_utc": meta.get("created_utc"),
            "build_seconds": meta.get("build_seconds"),
            "spec_digest": meta.get("spec_digest"),
            "axes": list(self.spec.axes),
            "shape": list(self.spec.shape),
            "grid": {a: g.tolist() for a, g in self.grid.items()},
            "cells": int(status.size),
            "valid": counts["VALID"],
            "invalid": int(status.size) - counts["VALID"],
            "status_counts": counts,
            "compatible_edges": edges,
            "segment_time": self.segment_time,
            "n_waypoints": self.spec.scan.n_waypoints,
            "spec": self.spec.to_dict(),
        }
