"""Argument checks shared by the public functions (internal).

Every public entry point converts and checks its inputs here, before anything
reaches ruckig or the numerics, so that bad input always ends in an
:class:`~lodwlib.errors.InvalidInputError` naming the argument.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .errors import InvalidInputError

__all__ = [
    "NORMAL_UNIT_TOL",
    "as_finite_array",
    "as_normal",
    "as_positive_float",
    "as_finite_float",
    "as_state",
    "as_vector3",
]


def as_finite_array(value: Any, name: str, shape: Sequence[int] | None = None) -> np.ndarray:
    """Return ``value`` as a float64 array, checking shape and finiteness.

    Parameters
    ----------
    value
        Anything :func:`numpy.asarray` accepts.
    name
        Argument name used in the error message.
    shape
        Required shape; ``-1`` entries match any length.
    """
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be an array of real numbers, got {value!r}") from exc
    if shape is not None:
        ok = arr.ndim == len(shape) and all(
            want in (-1, got) for want, got in zip(shape, arr.shape, strict=True)
        )
        if not ok:
            want_txt = "(" + ", ".join("N" if s == -1 else str(s) for s in shape) + ")"
            raise InvalidInputError(f"{name} must have shape {want_txt}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name} must be finite (no NaN or inf), got {value!r}")
    return arr


def as_state(value: Any, name: str) -> np.ndarray:
    """A state ``[p(3), v(3), a(3)]`` of shape ``(9,)``."""
    return as_finite_array(value, name, (9,))


def as_vector3(value: Any, name: str) -> np.ndarray:
    """A 3-vector; a scalar is broadcast to all three axes."""
    arr = as_finite_array(value, name)
    if arr.ndim == 0:
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise InvalidInputError(f"{name} must be a scalar or have shape (3,), got {arr.shape}")
    return arr


#: A surface normal may differ from unit length by this much (it is used as given, not renormalised).
NORMAL_UNIT_TOL: float = 1e-6


def as_normal(value: Any, name: str) -> np.ndarray:
    """A unit outward surface normal ``(3,)``: finite, ``| |n| - 1 | <= NORMAL_UNIT_TOL``, ``n_z >= 0``.

    A flat roof (``n = e3``) and a vertical wall (``n_z = 0``) are valid; a downward normal is not.
    """
    n = as_finite_array(value, name, (3,))
    norm = math.sqrt(float(n @ n))
    if abs(norm - 1.0) > NORMAL_UNIT_TOL:
        raise InvalidInputError(f"{name} must be a unit vector (|n| within {NORMAL_UNIT_TOL:g} of 1), "
                                f"got |n| = {norm:.9g}")
    if n[2] < 0.0:
        raise InvalidInputError(f"{name} must point up or sideways (n_z >= 0; an outward normal of a surface "
                                f"a quadrotor can perch on), got n_z = {n[2]:g}")
    return n


def as_finite_float(value: Any, name: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    """A finite real scalar within ``[lo, hi]``."""
    if isinstance(value, bool):
        raise InvalidInputError(f"{name} must be a real number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be a real number, got {value!r}") from exc
    if not math.isfinite(x):
        raise InvalidInputError(f"{name} must be finite, got {value!r}")
    if not lo <= x <= hi:
        raise InvalidInputError(f"{name} must be in [{lo:g}, {hi:g}], got {x:g}")
    return x


def as_positive_float(value: Any, name: str, hi: float = math.inf) -> float:
    """A finite scalar ``> 0`` (and ``<= hi``)."""
    x = as_finite_float(value, name)
    if not 0.0 < x <= hi:
        raise InvalidInputError(f"{name} must be in (0, {hi:g}], got {x:g}")
    return x
