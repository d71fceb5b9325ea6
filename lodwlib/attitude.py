"""Attitude conventions of the runtime: unit quaternions, thrust direction, yaw, body rates.

Quaternions are scalar last ``[x, y, z, w]`` (scipy's and RotorPy's convention) and rotate
body to world; the body frame is FLU (x forward, y left, z up: the thrust axis ``b3``), the
world frame ENU (z up).  A flight controller's attitude setpoint is built from a desired
thrust direction ``b3`` and a yaw ``psi`` as in the geometric controllers of the field
(Lee, Leok and McClamroch; Mellinger and Kumar): ``b2 = b3 x x_c / |b3 x x_c|`` with
``x_c = (cos psi, sin psi, 0)``, ``b1 = b2 x b3``, ``R = [b1 b2 b3]``.  For ``psi = 0`` and
``b3 = (0, -sin phi, cos phi)`` this is the paper's roll ``R_x(phi)``.

Plain float arithmetic on small arrays (these run every control cycle).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "attitude_error",
    "attitude_from_thrust",
    "body_axis",
    "body_rate_feedforward",
    "integrate_attitude",
    "matrix_to_quaternion",
    "quaternion_product",
    "quaternion_to_matrix",
    "rotation_quaternion",
    "tilt_in_plane",
    "yaw_of",
]

#: Below this ``|b3 x x_c|`` (the thrust axis nearly along the yaw direction) the yaw is taken
#: from ``y_c = (-sin psi, cos psi, 0)`` instead.
YAW_SINGULARITY_TOL: float = 1e-6
#: Thrust accelerations below this norm (m/s^2) give no body-rate feed-forward (free fall).
MIN_THRUST_ACCEL: float = 1e-3


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix ``(3, 3)`` of a quaternion ``[x, y, z, w]`` (normalised here)."""
    x, y, z, w = (float(c) for c in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
        [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
        [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
    ])


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Quaternion ``[x, y, z, w]`` (``w >= 0``) of a rotation matrix ``(3, 3)`` (Shepperd's method)."""
    m = R
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    out = np.array(q)
    out /= math.sqrt(float(out @ out))
    return -out if out[3] < 0.0 else out


def body_axis(q: np.ndarray) -> np.ndarray:
    """The thrust axis ``b3`` (third column of the rotation), ``(3,)``, of a quaternion ``[x, y, z, w]``."""
    x, y, z, w = (float(c) for c in q)
    n2 = x * x + y * y + z * z + w * w
    return np.array([2.0 * (x * z + y * w) / n2, 2.0 * (y * z - x * w) / n2, 1.0 - 2.0 * (x * x + y * y) / n2])


def tilt_in_plane(b3: np.ndarray, direction: np.ndarray) -> float:
    """Angle (rad) of a thrust axis ``b3`` in the vertical plane along the horizontal unit ``direction``:
    ``atan2(-b3 . u, b3_z)`` (the paper's roll ``phi`` for ``u = +Y``, ``b3 = (0, -sin phi, cos phi)``)."""
    return math.atan2(-float(b3[0] * direction[0] + b3[1] * direction[1]), float(b3[2]))


def yaw_of(q: np.ndarray) -> float:
    """Yaw (rad) of the body x axis projected on the horizontal plane (``atan2(R10, R00)``)."""
    R = quaternion_to_matrix(q)
    return math.atan2(float(R[1, 0]), float(R[0, 0]))


def attitude_from_thrust(direction: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """The attitude whose thrust axis is ``direction`` with the body x axis's heading at ``yaw``.

    Parameters
    ----------
    direction : (3,)
        Desired thrust axis (any positive length; e.g. the thrust acceleration ``a + g e3``).
    yaw : rad

    Returns
    -------
    q : (4,)
        Quaternion ``[x, y, z, w]``, body (FLU) to world.
    R : (3, 3)
        The same rotation as a matrix (columns ``b1, b2, b3``).
    """
    b3 = np.asarray(direction, dtype=np.float64)
    b3 = b3 / math.sqrt(float(b3 @ b3))
    c, s = math.cos(yaw), math.sin(yaw)
    b2 = np.cross(b3, np.array([c, s, 0.0]))
    n = math.sqrt(float(b2 @ b2))
    if n < YAW_SINGULARITY_TOL:  # thrust along the yaw direction: use y_c
        b1 = np.cross(np.array([-s, c, 0.0]), b3)
        b1 /= math.sqrt(float(b1 @ b1))
        b2 = np.cross(b3, b1)
    else:
        b2 /= n
        b1 = np.cross(b2, b3)
    R = np.column_stack([b1, b2, b3])
    return matrix_to_quaternion(R), R


def body_rate_feedforward(R: np.ndarray, thrust_accel: np.ndarray, jerk: np.ndarray) -> np.ndarray:
    """Body rates (rad/s, body FLU axes) that turn the thrust axis as the planned jerk does (no yaw rate).

    With ``c = a + g e3`` and ``b3 = c / |c|``, ``b3' = (I - b3 b3^T) j / |c|`` and the world
    rate is ``w = b3 x b3'``; returned in body axes, ``R^T w``.  Zero below
    :data:`MIN_THRUST_ACCEL`.
    """
    c = np.asarray(thrust_accel, dtype=np.float64)
    n = math.sqrt(float(c @ c))
    if n < MIN_THRUST_ACCEL:
        return np.zeros(3)
    b3 = c / n
    j = np.asarray(jerk, dtype=np.float64)
    db3 = (j - float(j @ b3) * b3) / n
    return R.T @ np.cross(b3, db3)


def quaternion_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a b`` of quaternions ``[x, y, z, w]``."""
    ax, ay, az, aw = (float(c) for c in a)
    bx, by, bz, bw = (float(c) for c in b)
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


def rotation_quaternion(r: np.ndarray) -> np.ndarray:
    """The unit quaternion ``[x, y, z, w]`` of the rotation vector ``r`` ``(3,)`` (rad): ``exp([r]x)``."""
    angle = math.sqrt(float(r @ r))
    if angle < 1e-12:  # sin(a/2)/a -> 1/2 (error below 1e-25)
        return np.array([0.5 * r[0], 0.5 * r[1], 0.5 * r[2], 1.0])
    k = math.sin(0.5 * angle) / angle
    return np.array([k * r[0], k * r[1], k * r[2], math.cos(0.5 * angle)])


def integrate_attitude(q: np.ndarray, body_rate: np.ndarray, h: float) -> np.ndarray:
    """The attitude ``[x, y, z, w]`` after turning at the constant body rate ``body_rate`` (rad/s, FLU) for ``h`` s.

    ``q exp(h w / 2)``: exact for a constant body rate; normalised.
    """
    out = quaternion_product(np.asarray(q, dtype=np.float64),
                             rotation_quaternion(np.asarray(body_rate, dtype=np.float64) * float(h)))
    return out / math.sqrt(float(out @ out))


def attitude_error(q: np.ndarray, q_desired: np.ndarray) -> np.ndarray:
    """The rotation (rad, body FLU axes of ``q``) from ``q`` to ``q_desired``: ``2 vec(q^-1 q_d)`` (shortest way).

    Its norm is ``2 sin(angle / 2)``: the rotation angle for small errors, at most 2 (for a half turn);
    a body-rate command ``k`` times it is the attitude law of PX4's multicopter attitude controller
    (without its yaw weighting).
    """
    qc = np.asarray(q, dtype=np.float64)
    inv = np.array([-qc[0], -qc[1], -qc[2], qc[3]]) / float(qc @ qc)
    e = quaternion_product(inv, np.asarray(q_desired, dtype=np.float64))
    return 2.0 * e[:3] if e[3] >= 0.0 else -2.0 * e[:3]
