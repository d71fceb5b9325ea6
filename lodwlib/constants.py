"""Physical constants and named numerical tolerances used across lodwlib."""

from __future__ import annotations

__all__ = [
    "DURATION_TOL",
    "GRAVITY",
    "HEIGHT_LIMIT",
    "INTERVAL_TOL",
]

#: Gravitational acceleration (m/s^2); gravity is ``-GRAVITY * e3`` in the world frame.
GRAVITY: float = 9.81

#: Absolute tolerance (s) when comparing a ruckig duration with the requested one:
#: a target is reachable in exactly ``T`` iff ruckig's duration is ``<= T + DURATION_TOL``.
DURATION_TOL: float = 1e-9

#: Largest accepted |surface height| (m), a sanity bound on inputs.
HEIGHT_LIMIT: float = 1e4

#: Absolute tolerance (m) on the ends of a reachable position interval found by bisection.
INTERVAL_TOL: float = 1e-7
