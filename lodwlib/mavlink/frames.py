"""ENU / FLU (lodwlib) <-> NED / FRD (MAVLink, PX4): the one module that converts.

lodwlib's world frame is ENU (x east, y north, z up), its body frame FLU (x forward, y left,
z up: the thrust axis), and its quaternions are scalar last ``[x, y, z, w]``, body to world
(:mod:`lodwlib.attitude`).  MAVLink's local frame is NED (x north, y east, z down), its body
frame FRD, and its quaternions are scalar first ``[w, x, y, z]``, body to local (PX4's
``ATTITUDE_QUATERNION`` and ``SET_ATTITUDE_TARGET``).

* vectors: ``v_ned = P v_enu`` with ``P = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]`` (its own inverse);
  body vectors ``v_frd = B v_flu`` with ``B = diag(1, -1, -1)`` (also its own inverse);
* attitudes: ``R_ned_frd = P R_enu_flu B``;
* the surface (``LANDING_TARGET`` in ``MAV_FRAME_LOCAL_NED`` with ``position_valid = 1``): its
  ``q`` rotates the target frame to local NED and the surface's outward normal is that frame's
  ``-z`` axis, so a flat pad has ``q = [1, 0, 0, 0]`` and a normal pointing up.

Every function takes a single vector/quaternion or a stack (``(..., 3)`` / ``(..., 4)``) and
returns a new float array.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..attitude import matrix_to_quaternion, quaternion_to_matrix
from ..errors import InvalidInputError

__all__ = [
    "ENU_TO_NED",
    "FLU_TO_FRD",
    "body_flu_to_frd",
    "body_frd_to_flu",
    "enu_to_ned",
    "landing_target_normal",
    "landing_target_quaternion",
    "ned_to_enu",
    "quaternion_enu_to_ned",
    "quaternion_ned_to_enu",
]

#: ``v_ned = ENU_TO_NED @ v_enu`` (and back: the matrix is its own inverse).
ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
ENU_TO_NED.flags.writeable = False
#: ``v_frd = FLU_TO_FRD @ v_flu`` (its own inverse).
FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])
FLU_TO_FRD.flags.writeable = False
#: A normal shorter than this (or a quaternion of smaller norm) is refused.
MIN_NORM: float = 1e-9


def _array(value: Any, size: int, name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be numeric, got {value!r}") from exc
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise InvalidInputError(f"{name} must have shape (..., {size}), got {arr.shape}")
    return arr


def enu_to_ned(v: Any) -> np.ndarray:
    """World vector(s) ``(..., 3)`` ENU -> NED: ``(x, y, z) -> (y, x, -z)``."""
    a = _array(v, 3, "vector")
    return np.stack([a[..., 1], a[..., 0], -a[..., 2]], axis=-1)


def ned_to_enu(v: Any) -> np.ndarray:
    """World vector(s) ``(..., 3)`` NED -> ENU (the same swap: it is its own inverse)."""
    return enu_to_ned(v)


def body_flu_to_frd(v: Any) -> np.ndarray:
    """Body vector(s) ``(..., 3)`` (rates, forces) FLU -> FRD: ``(x, y, z) -> (x, -y, -z)``."""
    a = _array(v, 3, "vector")
    return np.stack([a[..., 0], -a[..., 1], -a[..., 2]], axis=-1)


def body_frd_to_flu(v: Any) -> np.ndarray:
    """Body vector(s) ``(..., 3)`` FRD -> FLU (its own inverse)."""
    return body_flu_to_frd(v)


def _rotate(q: np.ndarray, src_first: bool) -> np.ndarray:
    """``R' = P R B`` for one quaternion; ``src_first``: the input is scalar first (MAVLink)."""
    n = float(np.linalg.norm(q))
    if not math.isfinite(n) or n < MIN_NORM:
        raise InvalidInputError(f"quaternion must be finite and non-zero, got {q.tolist()}")
    xyzw = np.array([q[1], q[2], q[3], q[0]]) if src_first else q
    R = ENU_TO_NED @ quaternion_to_matrix(xyzw) @ FLU_TO_FRD
    out = matrix_to_quaternion(R)
    return np.array([out[3], out[0], out[1], out[2]]) if not src_first else out


def _per_quaternion(q: Any, src_first: bool) -> np.ndarray:
    a = _array(q, 4, "quaternion")
    flat = a.reshape(-1, 4)
    return np.array([_rotate(row, src_first) for row in flat]).reshape(a.shape)


def quaternion_enu_to_ned(q: Any) -> np.ndarray:
    """Attitude(s) ``(..., 4)``: lodwlib's ``[x, y, z, w]`` FLU -> ENU to MAVLink's ``[w, x, y, z]`` FRD -> NED.

    The result has ``w >= 0`` (a quaternion and its negative are the same attitude).
    """
    return _per_quaternion(q, src_first=False)


def quaternion_ned_to_enu(q: Any) -> np.ndarray:
    """Attitude(s) ``(..., 4)``: MAVLink's ``[w, x, y, z]`` FRD -> NED to lodwlib's ``[x, y, z, w]`` FLU -> ENU."""
    return _per_quaternion(q, src_first=True)


def landing_target_normal(q: Any) -> np.ndarray:
    """The surface's outward unit normal (ENU, ``(3,)``) from a ``LANDING_TARGET`` ``q`` (``[w, x, y, z]``).

    ``q`` rotates the target frame to local NED; the normal is the target frame's ``-z`` axis.
    """
    a = _array(q, 4, "quaternion")
    if a.shape != (4,):
        raise InvalidInputError(f"quaternion must have shape (4,), got {a.shape}")
    n = float(np.linalg.norm(a))
    if not math.isfinite(n) or n < MIN_NORM:
        raise InvalidInputError(f"quaternion must be finite and non-zero, got {a.tolist()}")
    R = quaternion_to_matrix(np.array([a[1], a[2], a[3], a[0]]))
    return enu_to_ned(-R[:, 2])


def landing_target_quaternion(normal: Any, forward: Any = None) -> np.ndarray:
    """A ``LANDING_TARGET`` ``q`` (``[w, x, y, z]``, target frame -> local NED) for an ENU outward ``normal``.

    The target frame's ``-z`` is the normal; its ``x`` is ``forward`` (ENU; default: north, so that a flat
    pad has the identity) projected onto the surface plane (north, or east, where that is degenerate).  The inverse of
    :func:`landing_target_normal` up to that free rotation about the normal.
    """
    nz = _array(normal, 3, "normal")
    if nz.shape != (3,):
        raise InvalidInputError(f"normal must have shape (3,), got {nz.shape}")
    nn = float(np.linalg.norm(nz))
    if not math.isfinite(nn) or nn < MIN_NORM:
        raise InvalidInputError(f"normal must be finite and non-zero, got {nz.tolist()}")
    z_ned = -enu_to_ned(nz / nn)  # the target frame's +z, in NED
    f = enu_to_ned(_array(forward, 3, "forward")) if forward is not None else np.array([1.0, 0.0, 0.0])
    x = f - (f @ z_ned) * z_ned
    if float(np.linalg.norm(x)) < 1e-6:  # forward along the normal: north, or east if that is too
        f = np.array([1.0, 0.0, 0.0]) if abs(z_ned[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = f - (f @ z_ned) * z_ned
    x /= float(np.linalg.norm(x))
    R = np.column_stack([x, np.cross(z_ned, x), z_ned])
    xyzw = matrix_to_quaternion(R)
    return np.array([xyzw[3], xyzw[0], xyzw[1], xyzw[2]])
