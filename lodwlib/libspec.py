"""What a LODW library holds: its grid, the settings it was built with, cell status codes.

A library is one configuration (:class:`ScanSpec`, :class:`VehicleLimits`,
:class:`Uncertainty`) and a grid over surface ``height`` (world z of the
contact point, m) x ``inclination`` (rad) [x ``surface_speed`` (m/s)].  Every
grid point (a *cell*) holds the Algorithm 1 chain for a surface at the
canonical horizontal position ``(0, 0)`` moving at the canonical velocity:
``ScanSpec.surface_velocity``, or ``surface_speed`` times its direction when
the library has a speed axis.  Property 2 moves a chain to any other
position and velocity exactly while no velocity limit is active; a speed axis
is for configurations where one can be.
"""

from __future__ import annotations

import enum
import hashlib
import json
import math
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .config import ScanSpec, Uncertainty, VehicleLimits, grid_values, load_config, resolve, write_toml
from .constants import HEIGHT_LIMIT
from .errors import InvalidInputError

__all__ = ["AXES", "PRESETS", "CellStatus", "LibrarySpec"]

#: Grid axes in file order; ``surface_speed`` is optional.
AXES = ("height", "inclination", "surface_speed")


class CellStatus(enum.IntEnum):
    """Outcome of Algorithm 1 for one library cell (stored as ``uint8``)."""

    #: A chain was found; ``lodw`` and ``cover`` hold it.
    VALID = 0
    #: Some link had no feasible (or no confirmed reachable) candidate.
    NO_FEASIBLE_WAYPOINT = 1
    #: The terminal centroid would be below ``ground_height + ground_clearance``.
    BELOW_GROUND_CLEARANCE = 2
    #: The terminal acceleration ``g Z_s - g e3`` is outside the acceleration box.
    PERCH_ACCELERATION_INFEASIBLE = 3


def _deg(*values: float) -> tuple[float, ...]:
    return tuple(math.radians(v) for v in values)


def _axis(value: Any, name: str) -> tuple[float, ...]:
    out = grid_values(value, name)
    if name == "inclination" and not (0.0 <= out[0] and out[-1] <= math.pi / 2):
        raise InvalidInputError(f"inclination values must be in [0, pi/2] rad, got {out}")
    if name == "height" and not all(-HEIGHT_LIMIT <= h <= HEIGHT_LIMIT for h in out):
        raise InvalidInputError(f"height values must be in [-{HEIGHT_LIMIT:g}, {HEIGHT_LIMIT:g}] m, got {out}")
    return out


@dataclass(frozen=True)
class LibrarySpec:
    """Grid and settings of a LODW library (what ``lodw build`` builds).

    Parameters
    ----------
    height : (H,) m
        Surface heights (world z of the contact point), strictly increasing
        after sorting; duplicates raise.
    inclination : (I,) rad
        Inclinations in ``[0, pi/2]``.
    surface_speed : (S,) m/s, optional
        Canonical surface speeds along the direction of
        ``scan.surface_velocity``; ``None`` (default): no speed axis, every cell
        uses ``scan.surface_velocity``.
    scan, limits, uncertainty
        The Algorithm 1 settings every cell is computed with.

    Examples
    --------
    >>> spec = LibrarySpec.preset("tiny")
    >>> spec.shape
    (2, 3)
    """

    height: tuple[float, ...]
    inclination: tuple[float, ...]
    surface_speed: tuple[float, ...] | None = None
    scan: ScanSpec = field(default_factory=ScanSpec)
    limits: VehicleLimits = field(default_factory=VehicleLimits)
    uncertainty: Uncertainty = field(default_factory=Uncertainty)

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "height", _axis(self.height, "height"))
        s(self, "inclination", _axis(self.inclination, "inclination"))
        if self.surface_speed is not None:
            s(self, "surface_speed", _axis(self.surface_speed, "surface_speed"))
        s(self, "scan", resolve(self.scan, ScanSpec, "scan"))
        s(self, "limits", resolve(self.limits, VehicleLimits, "limits"))
        s(self, "uncertainty", resolve(self.uncertainty, Uncertainty, "uncertainty"))
        if self.surface_speed is not None and not np.any(self.scan.surface_velocity):
            raise InvalidInputError(
                "a surface_speed axis needs a nonzero scan.surface_velocity (its direction)"
            )

    # ----------------------------------------------------------------- presets
    @classmethod
    def preset(cls, name: str) -> LibrarySpec:
        """A named configuration.

        ``"tiny"``: 2 heights x 3 inclinations around the car window (1.0,
        1.4 m; 60, 70, 80 degrees), for tests and CI (seconds).
        ``"default"``: heights 0.5-2.0 m every 0.1 m x inclinations 0-90
        degrees every 10 degrees (160 cells), the shipped library.

        Raises
        ------
        InvalidInputError
            Unknown name.
        """
        if name == "tiny":
            return cls(height=(1.0, 1.4), inclination=_deg(60.0, 70.0, 80.0))
        if name == "default":
            return cls(
                height=tuple(round(0.5 + 0.1 * i, 10) for i in range(16)),
                inclination=_deg(*range(0, 91, 10)),
            )
        raise InvalidInputError(f"unknown library preset {name!r}; known: {list(PRESETS)}")

    # -------------------------------------------------------------------- grid
    @property
    def axes(self) -> tuple[str, ...]:
        """Names of the grid axes, in array order."""
        return AXES if self.surface_speed is not None else AXES[:2]

    @property
    def grid(self) -> dict[str, np.ndarray]:
        """``{axis: coordinates}`` (1-D float64 arrays; heights m, inclinations rad, speeds m/s)."""
        return {a: np.asarray(getattr(self, a), dtype=np.float64) for a in self.axes}

    @property
    def shape(self) -> tuple[int, ...]:
        """Grid shape ``(H, I[, S])``."""
        return tuple(len(getattr(self, a)) for a in self.axes)

    @property
    def n_cells(self) -> int:
        """Number of grid cells."""
        return math.prod(self.shape)

    def cells(self) -> Iterator[tuple[int, ...]]:
        """Grid indices of all cells, in C order."""
        return iter(np.ndindex(*self.shape))

    def cell_surface(self, index: tuple[int, ...]) -> tuple[float, float, np.ndarray]:
        """``(height m, inclination rad, canonical surface velocity (3,) m/s)`` of a cell."""
        h = self.height[index[0]]
        phi = self.inclination[index[1]]
        return h, phi, self.canonical_velocity(None if self.surface_speed is None else self.surface_speed[index[2]])

    def canonical_velocity(self, speed: float | None) -> np.ndarray:
        """Canonical surface velocity (3,) m/s: ``scan.surface_velocity`` scaled to ``speed`` if given."""
        v = np.asarray(self.scan.surface_velocity, dtype=np.float64)
        if speed is None:
            return v
        return speed * v / np.linalg.norm(v)

    @property
    def speed_direction(self) -> np.ndarray:
        """Unit vector (3,) along ``scan.surface_velocity`` (what ``surface_speed`` measures)."""
        return self.canonical_velocity(1.0)

    # ----------------------------------------------------------- serialisation
    def to_dict(self) -> dict[str, Any]:
        """``{"grid": {...}, "scan": {...}, "limits": {...}, "uncertainty": {...}}`` (plain types)."""
        grid = {a: list(getattr(self, a)) for a in self.axes}
        return {
            "grid": grid,
            "scan": self.scan.to_dict(),
            "limits": self.limits.to_dict(),
            "uncertainty": self.uncertainty.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> LibrarySpec:
        """Inverse of :meth:`to_dict`; the settings tables may be dicts or settings objects."""
        unknown = sorted(set(data) - {"grid", "scan", "limits", "uncertainty"})
        if unknown:
            raise InvalidInputError(f"unknown library spec table(s) {unknown}; accepted: grid, scan, limits, "
                                    "uncertainty")
        grid = data.get("grid")
        if not isinstance(grid, Mapping):
            raise InvalidInputError("a library spec needs a [grid] table with height and inclination")
        extra = sorted(set(grid) - set(AXES))
        missing = [a for a in AXES[:2] if a not in grid]
        if extra or missing:
            raise InvalidInputError(
                f"[grid] must have height and inclination (rad) and may have surface_speed; "
                f"missing {missing}, unknown {extra}"
            )
        kw: dict[str, Any] = {a: grid[a] for a in grid}
        for key, settings_cls in (("scan", ScanSpec), ("limits", VehicleLimits), ("uncertainty", Uncertainty)):
            value = data.get(key)
            if isinstance(value, Mapping):
                value = settings_cls.from_dict(value)
            kw[key] = value
        return cls(**kw)

    def to_json(self) -> str:
        """Canonical JSON text of :meth:`to_dict` (sorted keys)."""
        return json.dumps(self.to_dict(), sort_keys=True)

    def digest(self) -> str:
        """SHA-256 hex digest of :meth:`to_json` (identifies a build's inputs)."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()

    def save(self, path: str | os.PathLike[str], header: str = "") -> None:
        """Write as TOML: ``[grid]`` (inclination in rad), ``[scan]``, ``[limits]``, ``[uncertainty]``."""
        write_toml(path, self.to_dict(), header)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> LibrarySpec:
        """Read a TOML file written by :meth:`save` (missing settings tables take defaults).

        Raises
        ------
        InvalidInputError
            Unreadable file, bad TOML, unknown tables or fields, bad values.
        """
        try:
            return cls.from_dict(load_config(path))
        except InvalidInputError as exc:
            msg = str(exc)
            where = os.fspath(path)
            raise InvalidInputError(msg if where in msg else f"{where}: {msg}") from exc


#: Names accepted by :meth:`LibrarySpec.preset`.
PRESETS = ("tiny", "default")
