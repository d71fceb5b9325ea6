"""Triple-integrator model, surface frame and heading, terminal state (eq. 1) and Property 2.

The state is ``x = [p(3), v(3), a(3)]`` (shape ``(9,)``); the model is
``x' = A x + B j`` with jerk input, ``A`` as in Property 1.  ``exp(A T)`` has
the closed form ``[[I, T I, T^2/2 I], [0, I, T I], [0, 0, I]]``.

A surface is ``(position, velocity, unit outward normal Z_s)`` in the world
frame (z up).  Its *heading* ``psi`` is the yaw of the car's direction of
travel, measured from +x: the direction of the horizontal part of ``-Z_s``
(from the velocity when the surface is nearly flat, see
:data:`HEADING_MIN_INCLINATION`).  The canonical surface of the paper drives
along +Y (``psi = pi/2``) with ``Z_s = (0, -sin phi, cos phi)``.  The *heading
frame* is the world rotated about z by ``psi - pi/2``
(``p_world = Rz(psi - pi/2) p_local``, :func:`heading_rotation`): the surface
is canonical in it.  Rotations about z commute with ``exp(A T)`` (it acts on
each axis alike), so Property 2 and the dynamics hold in either frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ._validation import as_finite_array, as_finite_float, as_normal, as_positive_float, as_state, as_vector3
from .config import ScanSpec
from .constants import GRAVITY
from .errors import InvalidInputError

__all__ = [
    "CANONICAL_HEADING",
    "HEADING_MIN_INCLINATION",
    "HEADING_MIN_SPEED",
    "heading_rotation",
    "inclination_of",
    "rotate_states",
    "surface_frame",
    "surface_heading",
    "surface_normal",
    "terminal_state",
    "transform_waypoints",
    "transition_matrix",
]

#: Heading (rad) of the canonical surface: the car drives along +Y.
CANONICAL_HEADING: float = math.pi / 2
#: Below this inclination (rad) the normal's horizontal part is too short to give the heading:
#: 0.5 deg of normal jitter at 2 deg inclination would swing it by ~14 deg.  The heading then
#: comes from the surface velocity (or is canonical).
HEADING_MIN_INCLINATION: float = math.radians(10.0)
#: Horizontal surface speed (m/s) below which the velocity gives no heading either (canonical then).
HEADING_MIN_SPEED: float = 1e-3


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


def yaw_matrix(angle: float) -> np.ndarray:
    """``Rz(angle)``, shape ``(3, 3)`` (no argument check; ``angle`` in rad)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def heading_rotation(heading: float) -> np.ndarray:
    """``Rz(heading - pi/2)``, shape ``(3, 3)``: heading frame -> world (``p_world = R p_local``).

    Parameters
    ----------
    heading : rad
        ``psi``, the yaw of the car's direction of travel from +x (canonical ``pi/2``: the identity).
    """
    psi = as_finite_float(heading, "heading")
    return yaw_matrix(psi - CANONICAL_HEADING)


def rotate_states(states: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Rotate every ``p, v, a`` block of states ``(..., 9)`` by ``rotation`` ``(3, 3)``; same shape.

    No argument check (the planner's and the lookup's hot path).
    """
    arr = np.asarray(states, dtype=np.float64)
    return (arr.reshape(arr.shape[:-1] + (3, 3)) @ rotation.T).reshape(arr.shape)


def surface_normal(inclination: float, heading: float = CANONICAL_HEADING) -> np.ndarray:
    """The outward unit normal ``(3,)`` of a surface of inclination ``phi`` whose car drives along ``psi``.

    ``Z_s = Rz(psi - pi/2) (0, -sin phi, cos phi)``; the canonical heading gives
    ``(0, -sin phi, cos phi)`` exactly.

    Parameters
    ----------
    inclination : rad
        ``phi_s`` in ``[0, pi/2]``.
    heading : rad
        ``psi`` (default ``pi/2``, the canonical +Y).
    """
    phi = as_finite_float(inclination, "inclination", 0.0, math.pi / 2)
    psi = as_finite_float(heading, "heading")
    canonical = np.array([0.0, -math.sin(phi), math.cos(phi)])
    delta = psi - CANONICAL_HEADING
    return canonical if delta == 0.0 else yaw_matrix(delta) @ canonical


def inclination_of(normal: object) -> float:
    """Inclination ``phi_s = acos(n_z)`` (rad, in ``[0, pi/2]``) of a unit outward normal ``(3,)``."""
    n = as_normal(normal, "normal")
    return math.acos(min(max(float(n[2]), 0.0), 1.0))


def surface_heading(normal: object, velocity: object = None) -> float:
    """Heading ``psi`` (rad, in ``(-pi, pi]``) of a surface: the yaw of the car's direction of travel.

    Parameters
    ----------
    normal : (3,)
        Unit outward normal ``Z_s`` (``n_z >= 0``).
    velocity : (3,) m/s, optional
        Surface velocity.

    Returns
    -------
    float
        ``atan2`` of the horizontal part of ``-Z_s`` when the inclination is at least
        :data:`HEADING_MIN_INCLINATION`; below it, ``atan2`` of the velocity's horizontal
        part if that is longer than :data:`HEADING_MIN_SPEED`, else :data:`CANONICAL_HEADING`.
    """
    n = as_normal(normal, "normal")
    v = None if velocity is None else as_vector3(velocity, "velocity")
    return heading_unchecked(n, v)


def heading_unchecked(n: np.ndarray, v: np.ndarray | None) -> float:
    """:func:`surface_heading` without argument checks (``n`` a checked normal)."""
    if math.acos(min(max(float(n[2]), 0.0), 1.0)) >= HEADING_MIN_INCLINATION:
        return math.atan2(-float(n[1]), -float(n[0]))
    if v is not None and math.hypot(float(v[0]), float(v[1])) > HEADING_MIN_SPEED:
        return math.atan2(float(v[1]), float(v[0]))
    return CANONICAL_HEADING


def local_normal_unchecked(n: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """The normal ``n`` seen in its heading frame (``rotation``: heading frame -> world), ``(3,)`` (no checks).

    When the heading is the normal's own (inclination at least :data:`HEADING_MIN_INCLINATION`)
    this is exactly ``(0, -|n_xy|, n_z)``, the canonical form, rather than ``rotation^T n``
    with its rounding in x: per-axis solvers (ruckig) treat an exactly zero acceleration
    differently from ``1e-17``, so the canonical form keeps a rotated problem the same problem.
    """
    if math.acos(min(max(float(n[2]), 0.0), 1.0)) >= HEADING_MIN_INCLINATION:
        return np.array([0.0, -math.hypot(float(n[0]), float(n[1])), float(n[2])])
    return rotation.T @ n


def tangent_unchecked(n: np.ndarray, heading: float) -> np.ndarray:
    """The tangent ``Y_s`` ``(3,)`` of a surface of normal ``n`` and heading ``psi`` (no checks).

    ``Y_s`` is the direction of travel ``u = (cos psi, sin psi, 0)`` projected onto the surface
    plane and normalised.  When the heading comes from the normal (inclination at least
    :data:`HEADING_MIN_INCLINATION`), ``u`` lies in the plane of ``n`` and ``e3``, so this is the
    unit vector of that plane perpendicular to ``n`` with positive z; for a flat roof it is ``u``.
    Below that inclination the plane of ``n`` and ``e3`` is set by the normal's jitter, and the
    projected direction of travel is used instead.
    """
    delta = heading - CANONICAL_HEADING  # u = Rz(delta) e_y, exactly e_y at the canonical heading
    u = np.array([-math.sin(delta), math.cos(delta), 0.0])
    y = u - float(u @ n) * n
    return y / math.sqrt(float(y @ y))


def surface_frame(inclination: float | None = None, *, normal: object = None,
                  velocity: object = None) -> tuple[np.ndarray, np.ndarray]:
    """Unit normal ``Z_s`` and tangent ``Y_s`` of a surface, world frame, ``(3,)`` each.

    Parameters
    ----------
    inclination : rad, optional
        ``phi_s`` in ``[0, pi/2]`` of a canonical surface (car along +Y):
        ``Z_s = (0, -sin phi_s, cos phi_s)``, ``Y_s = (0, cos phi_s, sin phi_s)``.
    normal : (3,), optional
        Instead of ``inclination``: the unit outward normal at any heading; ``Y_s`` is the
        tangent of :func:`tangent_unchecked` at :func:`surface_heading` ``(normal, velocity)``.
    velocity : (3,) m/s, optional
        The surface velocity (only used with ``normal``, for a nearly flat surface's heading).

    ``Z_s`` is the outward normal (thrust points along it at impact).  Exactly one of
    ``inclination`` and ``normal`` is given.
    """
    if (inclination is None) == (normal is None):
        raise InvalidInputError("give exactly one of inclination and normal")
    if normal is not None:
        n = as_normal(normal, "normal")
        v = None if velocity is None else as_vector3(velocity, "velocity")
        return n.copy(), tangent_unchecked(n, heading_unchecked(n, v))
    phi = as_finite_float(inclination, "inclination", 0.0, math.pi / 2)
    z_s = np.array([0.0, -math.sin(phi), math.cos(phi)])
    y_s = np.array([0.0, math.cos(phi), math.sin(phi)])
    return z_s, y_s


def terminal_state(
    surface_position: object,
    surface_velocity: object,
    inclination: float | None = None,
    scan: ScanSpec | None = None,
    *,
    normal: object = None,
) -> np.ndarray:
    """The quadrotor's terminal state at impact, eq. (1), shape ``(9,)``.

    ``p_T = p_s + l Z_s``, ``v_T = v_s - v_n Z_s + v_tau Y_s``, ``a_T = g Z_s - g e3``.

    Parameters
    ----------
    surface_position : (3,) m
        Contact point ``p_s`` on the surface (world frame).
    surface_velocity : (3,) m/s
        Surface velocity ``v_s``.
    inclination : rad, optional
        ``phi_s`` in ``[0, pi/2]`` of a canonical surface (car along +Y).
    scan : ScanSpec, optional
        Supplies ``l`` (``contact_offset``), ``v_n`` and ``v_tau``.
    normal : (3,), optional
        Instead of ``inclination``: the unit outward normal ``Z_s`` at any heading
        (``Y_s`` as in :func:`surface_frame`).  Exactly one of the two is given.

    Notes
    -----
    The paper prints ``p_T = p_s - l Z_s``.  With ``Z_s`` the outward normal
    (the thrust direction at impact, and ``v_n > 0`` moving into the surface so
    that the relative normal speed lies in the success range ``[-2, -0.5]``),
    that would put the centroid inside the car: a sign slip.  The centroid sits
    ``l`` outside the surface, ``p_s + l Z_s``.
    """
    if (inclination is None) == (normal is None):
        raise InvalidInputError("give exactly one of inclination and normal")
    scan = scan if scan is not None else ScanSpec()
    p_s = as_vector3(surface_position, "surface_position")
    v_s = as_vector3(surface_velocity, "surface_velocity")
    if normal is not None:
        z_s = as_normal(normal, "normal")
        return terminal_state_frame_unchecked(p_s, v_s, z_s, tangent_unchecked(z_s, heading_unchecked(z_s, v_s)),
                                              scan)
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


def terminal_state_frame_unchecked(p_s: np.ndarray, v_s: np.ndarray, z_s: np.ndarray, y_s: np.ndarray,
                                   scan: ScanSpec) -> np.ndarray:
    """Eq. (1) for any surface frame ``(Z_s, Y_s)`` ``(3,)`` each, shape ``(9,)`` (no argument checks)."""
    off, vn, vt = scan.contact_offset, scan.normal_speed, scan.tangential_speed
    out = np.empty(9)
    out[0:3] = p_s + off * z_s
    out[3:6] = v_s - vn * z_s + vt * y_s
    out[6:9] = GRAVITY * z_s
    out[8] -= GRAVITY
    return out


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
