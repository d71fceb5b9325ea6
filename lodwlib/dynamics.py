"""Triple-integrator model, surface frame, terminal state (eq. 1) and Property 2.

The state is ``x = [p(3), v(3), a(3)]`` (shape ``(9,)``); the model is
``x' = A x + B j`` with jerk input, ``A`` as in Property 1.  ``exp(A T)`` has
the closed form ``[[I, T I, T^2/2 I], [0, I, T I], [0, 0, I]]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ._validation import as_finite_array, as_finite_float, as_positive_float, as_state, as_vector3
from .config import ScanSpec
from .constants import GRAVITY
from .errors import InvalidInputError

__all__ = [
    "surface_frame",
    "terminal_state",
    "transform_waypoints",
    "transition_matrix",
]


def transition_matrix(duration: float) -> np.ndarray:
    """``exp(A * duration)`` for the 3-axis triple integrator, shape ``(9, 9)``.

    ``duration`` may be negative (``exp(-A T)`` of Property 2).
    """
    t = float(duration)
    eye = np.eye(3)
    out = np.eye(9)
    out[0:3, 3:6] = t * eye
    out[0:3, 6:9] = 0.5 * t * t * eye
    out[3:6, 6:9] = t * eye
    return out


def surface_frame(inclination: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit normal ``Z_s`` and tangent ``Y_s`` of a surface of inclination ``phi_s`` (rad).

    ``Z_s = (0, -sin phi_s, cos phi_s)`` is the outward normal (thrust points
    along it at impact), ``Y_s = (0, cos phi_s, sin phi_s)``.
    """
    phi = as_finite_float(inclination, "inclination", 0.0, math.pi / 2)
    z_s = np.array([0.0, -math.sin(phi), math.cos(phi)])
    y_s = np.array([0.0, math.cos(phi), math.sin(phi)])
    return z_s, y_s


def terminal_state(
    surface_position: object,
    surface_velocity: object,
    inclination: float,
    scan: ScanSpec | None = None,
) -> np.ndarray:
    """The quadrotor's terminal state at impact, eq. (1), shape ``(9,)``.

    ``p_T = p_s + l Z_s``, ``v_T = v_s - v_n Z_s + v_tau Y_s``, ``a_T = g Z_s - g e3``.

    Parameters
    ----------
    surface_position : (3,) m
        Contact point ``p_s`` on the surface (world frame).
    surface_velocity : (3,) m/s
        Surface velocity ``v_s``.
    inclination : rad
        ``phi_s`` in ``[0, pi/2]``.
    scan : ScanSpec, optional
        Supplies ``l`` (``contact_offset``), ``v_n`` and ``v_tau``.

    Notes
    -----
    The paper prints ``p_T = p_s - l Z_s``.  With ``Z_s`` the outward normal
    (the thrust direction at impact, and ``v_n > 0`` moving into the surface so
    that the relative normal speed lies in the success range ``[-2, -0.5]``),
    that would put the centroid inside the car: a sign slip.  The centroid sits
    ``l`` outside the surface, ``p_s + l Z_s``.
    """
    scan = scan if scan is not None else ScanSpec()
    p_s = as_vector3(surface_position, "surface_position")
    v_s = as_vector3(surface_velocity, "surface_velocity")
    phi = as_finite_float(inclination, "inclination", 0.0, math.pi / 2)
    return terminal_state_unchecked(p_s, v_s, phi, scan)


def terminal_state_unchecked(p_s: Sequence[float] | np.ndarray, v_s: Sequence[float] | np.ndarray, phi: float,
                             scan: ScanSpec) -> np.ndarray:
    """:func:`terminal_state` without argument checks (for the runtime lookup's hot path)."""
    sin, cos = math.sin(phi), math.cos(phi)
    off, vn, vt = scan.contact_offset, scan.normal_speed, scan.tangential_speed
    # the same arithmetic as p_s + l Z_s, v_s - v_n Z_s + v_tau Y_s, g Z_s - g e3 (bitwise)
    return np.array([
        p_s[0], p_s[1] - off * sin, p_s[2] + off * cos,
        v_s[0], v_s[1] + vn * sin + vt * cos, v_s[2] - vn * cos + vt * sin,
        0.0, -GRAVITY * sin, GRAVITY * cos - GRAVITY,
    ])


def transform_waypoints(states: object, old_target: object, new_target: object, T: float) -> np.ndarray:
    """Property 2: move a LODW chain from ``old_target`` to ``new_target``.

    Parameters
    ----------
    states : (N+1, 9)
        ``states[k]`` is the waypoint ``k`` segments before the target
        (``states[0]`` the target itself).
    old_target, new_target : (9,)
        The target the chain was computed for and the new one.
    T : s
        Segment time, in ``(0, 10]``.

    Returns
    -------
    (N+1, 9) ndarray
        ``states[k] + exp(-A k T) (new_target - old_target)``; row 0 (the
        target) moves by the full difference.

    Notes
    -----
    The rule is exact (reachability and cover rates of every link preserved)
    while no state constraint is active.  It needs the accelerations to agree:
    with ``da != 0`` the formula is still applied as written (waypoints also
    get ``da`` and the velocity/position terms of ``exp(-A k T)``), but an
    acceleration change moves waypoints along the acceleration box, so the
    result is only a first guess; a change of inclination (the only source of
    ``da`` in eq. 1) is handled by the library's inclination axis instead.
    """
    arr = as_finite_array(states, "states", (-1, 9))
    if arr.shape[0] == 0:
        raise InvalidInputError("states must hold at least one state (the target)")
    old = as_state(old_target, "old_target")
    new = as_state(new_target, "new_target")
    t = as_positive_float(T, "T", 10.0)
    return shift_waypoints_unchecked(arr, new - old, t)


def shift_waypoints_unchecked(states: np.ndarray, d: np.ndarray, T: float) -> np.ndarray:
    """:func:`transform_waypoints` without argument checks: ``states[k] + exp(-A k T) d`` (the planner's hot path)."""
    dp, dv, da = d[0:3], d[3:6], d[6:9]
    k = np.arange(states.shape[0], dtype=np.float64)[:, None] * T  # (N+1, 1): elapsed k T
    out = states.copy()
    # exp(-A s) d with s = k T: [dp - s dv + s^2/2 da, dv - s da, da]
    out[:, 0:3] += dp - k * dv + 0.5 * k * k * da
    out[:, 3:6] += dv - k * da
    out[:, 6:9] += da
    return out
