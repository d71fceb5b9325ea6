"""lodwlib: perching on moving inclined surfaces with local optimal dexterous waypoints.

Implements Liu et al., "Perching on Moving Inclined Surfaces using Uncertainty
Tolerant Planner and Thrust Regulation": the reachability oracle and cover
rates (Definitions 1-3), the transformation rule (Property 2) and the LODW
search (Algorithm 1).  See ``docs/numerical-core.md``.
"""

from __future__ import annotations

from .config import ScanSpec, Uncertainty, VehicleLimits, load_config, save_config
from .constants import GRAVITY
from .cover import cover_rate, expected_cover_rate
from .dynamics import surface_frame, terminal_state, transform_waypoints, transition_matrix
from .errors import InvalidInputError, LibraryError, LodwError
from .reachability import reachable
from .waypoints import LodwSequence, NoFeasibleWaypointError, compute_lodws

__version__ = "0.1.0"

__all__ = [
    "GRAVITY",
    "InvalidInputError",
    "LibraryError",
    "LodwError",
    "LodwSequence",
    "NoFeasibleWaypointError",
    "ScanSpec",
    "Uncertainty",
    "VehicleLimits",
    "__version__",
    "compute_lodws",
    "cover_rate",
    "expected_cover_rate",
    "load_config",
    "reachable",
    "save_config",
    "surface_frame",
    "terminal_state",
    "transform_waypoints",
    "transition_matrix",
]
