"""Adapter around ruckig, the one place that imports it (internal).

Ruckig computes jerk-limited trajectories between full states under per-axis
velocity, acceleration and jerk limits.  With ``minimum_duration = T`` it
returns a trajectory of duration exactly ``T`` when one exists and otherwise a
longer one (the time-optimal duration, or the end of a blocked interval), so
"reachable in exactly T" is "ruckig's duration equals T".  Ruckig also raises
``RuckigError`` for some inputs (e.g. a target acceleration outside the box,
or a target it would have to undercut a velocity limit to reach); here that
always means "unreachable".

Objects are cached per thread: ruckig instances are not thread-safe.
"""

from __future__ import annotations

import threading

import numpy as np
import ruckig

from .config import VehicleLimits
from .constants import DURATION_TOL

__all__ = ["axis_reachable", "plan", "state_reachable", "RUCKIG_VERSION"]

RUCKIG_VERSION: str = getattr(ruckig, "__version__", "unknown")

_local = threading.local()


def _objects(dofs: int) -> tuple[ruckig.Ruckig, ruckig.InputParameter, ruckig.Trajectory]:
    cache = getattr(_local, "cache", None)
    if cache is None:
        cache = _local.cache = {}
    objs = cache.get(dofs)
    if objs is None:
        objs = cache[dofs] = (ruckig.Ruckig(dofs), ruckig.InputParameter(dofs), ruckig.Trajectory(dofs))
    return objs


def axis_reachable(
    p0: float, v0: float, a0: float,
    pT: float, vT: float, aT: float,
    T: float,
    vmax: float, amin: float, amax: float, jmax: float,
    pmin: float | None = None,
) -> bool:
    """1-D exact-duration reachability with ruckig (all floats, SI units).

    ``pmin`` (optional) is a lower position bound checked on ruckig's returned
    trajectory (its position extrema); it is conservative: another trajectory
    of the same duration might stay above it.
    """
    otg, inp, traj = _objects(1)
    inp.current_position = [p0]
    inp.current_velocity = [v0]
    inp.current_acceleration = [a0]
    inp.target_position = [pT]
    inp.target_velocity = [vT]
    inp.target_acceleration = [aT]
    inp.max_velocity = [vmax]
    inp.max_acceleration = [amax]
    inp.min_acceleration = [amin]
    inp.max_jerk = [jmax]
    inp.minimum_duration = T
    try:
        result = otg.calculate(inp, traj)
    except ruckig.RuckigError:
        return False
    if result != ruckig.Result.Working or traj.duration > T + DURATION_TOL:
        return False
    if pmin is not None and traj.position_extrema[0].min < pmin:
        return False
    return True


def _set_limits(inp: ruckig.InputParameter, limits: VehicleLimits) -> None:
    inp.max_velocity = list(limits.max_velocity)
    inp.max_acceleration = list(limits.max_acceleration)
    inp.min_acceleration = list(limits.min_acceleration)
    inp.max_jerk = list(limits.max_jerk)


def _set_states(inp: ruckig.InputParameter, x0: np.ndarray, xT: np.ndarray) -> None:
    inp.current_position = x0[0:3].tolist()
    inp.current_velocity = x0[3:6].tolist()
    inp.current_acceleration = x0[6:9].tolist()
    inp.target_position = xT[0:3].tolist()
    inp.target_velocity = xT[3:6].tolist()
    inp.target_acceleration = xT[6:9].tolist()


def state_reachable(x0: np.ndarray, xT: np.ndarray, T: float, limits: VehicleLimits) -> bool:
    """3-DoF exact-duration reachability (validated ``(9,)`` float arrays)."""
    jm = limits.max_jerk
    vm = limits.max_velocity
    am = limits.max_acceleration
    an = limits.min_acceleration
    for i in range(3):
        pmin = limits.min_height if i == 2 else None
        if not axis_reachable(
            float(x0[i]), float(x0[3 + i]), float(x0[6 + i]),
            float(xT[i]), float(xT[3 + i]), float(xT[6 + i]),
            T, vm[i], an[i], am[i], jm[i], pmin,
        ):
            return False
    return True


def plan(
    x0: np.ndarray, xT: np.ndarray, limits: VehicleLimits, minimum_duration: float | None = None
) -> ruckig.Trajectory | None:
    """A synchronised 3-DoF trajectory from ``x0`` to ``xT`` (``None`` if ruckig fails).

    The returned object is a fresh ``ruckig.Trajectory`` (safe to keep).
    """
    otg, inp, _ = _objects(3)
    _set_limits(inp, limits)
    _set_states(inp, x0, xT)
    if minimum_duration is None:
        inp.minimum_duration = None
    else:
        inp.minimum_duration = float(minimum_duration)
    traj = ruckig.Trajectory(3)
    try:
        result = otg.calculate(inp, traj)
    except ruckig.RuckigError:
        return None
    if result != ruckig.Result.Working:
        return None
    return traj


def axis_phases(traj: ruckig.Trajectory, t0: float) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Constant-jerk phases of each axis of a ruckig trajectory that starts at absolute time ``t0``.

    Returns, per axis, ``(knots (P+1,), starts (P, 3), jerks (P,))``: phase
    boundaries (s, absolute; the last is the end), the ``[p, v, a]`` at the start
    of each phase, and its jerk.  A braking pre-trajectory (ruckig's
    ``brake`` profile, when the start is outside the limits) comes first.
    Zero-length phases are dropped.
    """
    out = []
    for prof in traj.profiles[0]:
        brake = prof.brake
        ts, js, ps, vs, acs = [], [], [], [], []
        if brake.duration > 0.0:
            ts += brake.t
            js += brake.j
            ps += brake.p
            vs += brake.v
            acs += brake.a
        ts += prof.t
        js += prof.j
        ps += prof.p[:7]
        vs += prof.v[:7]
        acs += prof.a[:7]
        dur = np.array(ts)
        keep = dur > 0.0
        knots = t0 + np.concatenate([[0.0], np.cumsum(dur[keep])])
        starts = np.column_stack([ps, vs, acs])[keep]
        if not keep.any():  # a zero-duration trajectory: one empty phase at the start state
            knots = np.array([t0, t0])
            starts = np.array([[prof.p[0], prof.v[0], prof.a[0]]])
            out.append((knots, starts, np.zeros(1)))
            continue
        out.append((knots, starts, np.array(js)[keep]))
    return out
