"""Exact-duration reachability (Definition 1) through the ruckig oracle.

``reachable(x0, x_target, T)`` asks whether the state ``x_target`` can be
reached from ``x0`` in exactly ``T`` seconds under the per-axis box limits of
:class:`~lodwlib.config.VehicleLimits` (velocity, asymmetric acceleration,
jerk) and above the ground plus clearance.  With per-axis boxes and a shared
duration the 9-D question splits into three 1-D ones; ruckig answers each with
``minimum_duration = T`` (reachable iff the returned duration is ``T``: it
skips blocked intervals, so some ``T`` are unreachable although the minimum
time is shorter).

What it models exactly: the box limits.  What it does not: the coupled
thrust-norm and body-rate limits (the planner post-checks those); and the
ground is checked on ruckig's returned z trajectory only (ruckig's free version
ignores position limits), which is conservative: another trajectory of the
same duration could stay above the ground.
"""

from __future__ import annotations

from . import _ruckig
from ._validation import as_positive_float, as_state
from .config import VehicleLimits, resolve

__all__ = ["reachable"]


def reachable(x0: object, x_target: object, T: float, limits: VehicleLimits | None = None) -> bool:
    """Whether ``x_target`` is reachable from ``x0`` in exactly ``T`` (Definition 1).

    Parameters
    ----------
    x0, x_target : (9,)
        States ``[p, v, a]`` (m, m/s, m/s^2).
    T : s
        Duration in ``(0, 10]``.
    limits : VehicleLimits, optional
        Default :class:`VehicleLimits()`.

    Returns
    -------
    bool
        Never raises for valid input: a ruckig error means unreachable.
    """
    x = as_state(x0, "x0")
    xt = as_state(x_target, "x_target")
    t = as_positive_float(T, "T", 10.0)
    return _ruckig.state_reachable(x, xt, t, resolve(limits, VehicleLimits, "limits"))
