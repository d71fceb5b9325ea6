"""Quadrotor plants for the closed-loop simulation, behind one small interface.

A plant takes a collective-thrust and attitude-quaternion command (the ``cmd_ctatt``
interface of a flight controller: the plant closes its own attitude loop) and
advances by one integration step.  The simulation loop calls :meth:`Plant.step`
at the integration rate (>= 500 Hz) and checks contact after every step.

:class:`SagittalPlant` is the embedded default: a rigid body in a vertical plane (``s, z,
phi``, ``s`` along a horizontal direction, by default +Y: the paper's Y-Z plane) with thrust and
moment limits, a first-order motor lag, a PD attitude loop, linear drag towards the wind,
integrated with fixed-step RK4.
The RotorPy plant (``lodwlib.sim.rotorpy_plant``) implements the same interface.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np

from .._validation import as_finite_float, as_positive_float
from ..attitude import body_axis, tilt_in_plane
from ..config import SettingsBase
from ..constants import GRAVITY
from ..dynamics import heading_rotation
from .world import sinusoid_wind

__all__ = ["Plant", "PlantState", "SagittalParams", "SagittalPlant", "roll_heading_quaternion"]

_EY = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class PlantState:
    """What a plant reports (world frame ENU, SI units): its truth, before any sensor model.

    Attributes
    ----------
    position, velocity, acceleration : (3,)
        Centroid; ``acceleration`` is the current ``f/m b3 - g e3`` plus disturbances.
    attitude : (4,)
        Unit quaternion ``[x, y, z, w]``, body (FLU) to world.
    body_rate : (3,) rad/s
        Body rates in body axes.
    thrust : N
        Actual collective thrust (after the motor lag; for logs only: a controller is not told it).
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    attitude: np.ndarray
    body_rate: np.ndarray
    thrust: float

    @property
    def state9(self) -> np.ndarray:
        """``[p, v, a]``, shape ``(9,)``, as the planner takes it."""
        return np.concatenate([self.position, self.velocity, self.acceleration])

    @property
    def body_axis(self) -> np.ndarray:
        """Thrust direction ``b3`` (third column of the attitude), ``(3,)``."""
        return body_axis(self.attitude)

    @property
    def roll(self) -> float:
        """Angle of the thrust axis in the world Y-Z plane, ``atan2(-b3_y, b3_z)`` (rad; the paper's roll)."""
        return tilt_in_plane(self.body_axis, _EY)

    @property
    def roll_rate(self) -> float:
        """Body rate about body x (rad/s; the roll rate of a pure roll)."""
        return float(self.body_rate[0])

    def plane_angle(self, direction: np.ndarray) -> float:
        """Angle of the thrust axis in the vertical plane along the horizontal unit ``direction``:
        ``atan2(-b3 . u, b3_z)`` (rad; the roll of the paper's model in the heading frame)."""
        return tilt_in_plane(self.body_axis, direction)


class Plant(Protocol):
    """The interface the simulation drives (the sagittal and the RotorPy plant).

    Commands are what a flight controller's offboard attitude mode takes: a collective thrust
    and an attitude quaternion (the plant closes its own attitude loop).
    """

    mass: float

    def reset(self, position: np.ndarray, velocity: np.ndarray, attitude: np.ndarray, thrust: float) -> None:
        """Start at this centroid position/velocity, attitude ``[x, y, z, w]`` and thrust (N), at rest otherwise."""

    def step(self, thrust_cmd: float, attitude_cmd: np.ndarray, dt: float, wind: np.ndarray,
             body_rate: np.ndarray | None = None) -> None:
        """Advance by ``dt`` (s) under a collective-thrust (N) and attitude command and a wind (3,) m/s.

        ``body_rate`` (3,) rad/s, body FLU, is an optional rate command: what the plant does with it
        is its own (the sagittal and RotorPy plants ignore it; the PX4 plant's rate mode flies it).
        """

    def state(self) -> PlantState:
        """The current state."""

    def make_wind(self, mean: float, direction: np.ndarray, seed: int) -> Callable[[float], np.ndarray]:
        """The wind model this plant is simulated with: ``wind(t) -> (3,)`` m/s, mean ``mean`` along
        the unit ``direction``, gusts seeded by ``seed``."""


def roll_heading_quaternion(roll: float, yaw: float = 0.0) -> np.ndarray:
    """Quaternion ``[x, y, z, w]`` of ``R_z(yaw) R_x(roll)`` (exactly ``[sin(roll/2), 0, 0, cos(roll/2)]`` at yaw 0)."""
    sr, cr = math.sin(0.5 * roll), math.cos(0.5 * roll)
    if yaw == 0.0:
        return np.array([sr, 0.0, 0.0, cr])
    sy, cy = math.sin(0.5 * yaw), math.cos(0.5 * yaw)
    return np.array([cy * sr, sy * sr, sy * cr, cy * cr])


@dataclass(frozen=True)
class SagittalParams(SettingsBase):
    """Parameters of :class:`SagittalPlant` (a ~1 kg quadrotor).

    Parameters
    ----------
    mass : kg
    inertia : kg m^2
        ``J`` about the roll axis.
    max_thrust : N
        Upper bound of the collective thrust (``thrust_to_weight`` 2.5 of the default limits).
    max_moment : N m
        Bound of the roll moment ``|M|``.
    motor_time_constant : s
        First-order lag from commanded to actual thrust.
    attitude_kp, attitude_kd : 1/s^2, 1/s
        PD attitude loop: ``M = J (kp (phi_cmd - phi) - kd omega)``, clipped.
    drag : kg/s
        Linear drag coefficient: force ``drag (wind - v)``.
    """

    mass: float = 1.0
    inertia: float = 0.0025
    max_thrust: float = 2.5 * GRAVITY
    max_moment: float = 0.6
    motor_time_constant: float = 0.02
    attitude_kp: float = 900.0
    attitude_kd: float = 60.0
    drag: float = 0.05

    _table: ClassVar[str] = "sagittal"

    def __post_init__(self) -> None:
        s = object.__setattr__
        for name in ("mass", "inertia", "max_thrust", "max_moment", "motor_time_constant", "attitude_kp",
                     "attitude_kd"):
            s(self, name, as_positive_float(getattr(self, name), name))
        s(self, "drag", as_finite_float(self.drag, "drag", 0.0))


class SagittalPlant:
    """Rigid body in a vertical plane with a PD attitude loop, thrust/moment limits and a motor lag.

    The plane holds the horizontal unit ``u`` of ``heading`` (the car's direction of travel,
    default +Y) and ``e3``; state ``(s, z, v_s, v_z, phi, omega, f)`` with ``s`` along ``u``;
    dynamics ``s'' = (-f sin phi + D_s) / m``, ``z'' = (f cos phi + D_z) / m - g``,
    ``phi'' = M / J`` with ``M = clip(J (kp (phi_cmd - phi) - kd omega), +-M_max)``,
    ``f' = (clip(f_cmd, 0, f_max) - f) / tau``, drag ``D = drag (wind - v)`` (in-plane parts).
    The attitude is ``R_z(heading - pi/2) R_x(phi)``; an attitude command is reduced to the
    angle of its thrust axis in the plane, ``phi_cmd = atan2(-b3 . u, b3_z)`` (its out-of-plane
    part is ignored: the body cannot leave the plane).  One :meth:`step` is one RK4 step.
    """

    def __init__(self, params: SagittalParams | None = None, heading: float = math.pi / 2) -> None:
        self.params = params if params is not None else SagittalParams()
        self.mass = self.params.mass
        H = heading_rotation(heading)
        self._u = H[:, 1].copy()  # along the track (+Y at the canonical heading)
        self._yaw = math.atan2(float(H[1, 0]), float(H[0, 0]))  # of the body x axis (0 at the canonical heading)
        self._origin = np.zeros(3)  # the across-track offset of the plane
        self._x = [0.0] * 7
        self._wind = (0.0, 0.0)

    def nominal(self) -> SagittalPlant:
        """A fresh plant of the same parameters at the canonical heading (its roll is about body x only
        there): what a plant's measured response is taken on (:func:`~lodwlib.sim.trial.plant_attitude_lag`)."""
        return SagittalPlant(self.params)

    @property
    def thrust_time_constant(self) -> float:
        """The motor lag (s): a vehicle parameter a controller may model."""
        return self.params.motor_time_constant

    def make_wind(self, mean: float, direction: np.ndarray, seed: int) -> Callable[[float], np.ndarray]:
        """Sinusoidal gusts (:func:`~lodwlib.sim.world.sinusoid_wind`)."""
        return sinusoid_wind(mean, direction, seed)

    def reset(self, position: np.ndarray, velocity: np.ndarray, attitude: np.ndarray, thrust: float) -> None:
        u = self._u
        p = np.asarray(position, dtype=np.float64)
        v = np.asarray(velocity, dtype=np.float64)
        along = float(p[0] * u[0] + p[1] * u[1])
        self._origin = np.array([p[0] - along * u[0], p[1] - along * u[1], 0.0])
        self._x = [along, float(p[2]), float(v[0] * u[0] + v[1] * u[1]), float(v[2]), self._angle(attitude), 0.0,
                   float(thrust)]
        self._wind = (0.0, 0.0)

    def _angle(self, attitude: np.ndarray) -> float:
        return tilt_in_plane(body_axis(attitude), self._u)

    def _rhs(self, x: list[float], f_cmd: float, phi_cmd: float, wy: float, wz: float) -> list[float]:
        p = self.params
        _, _, vy, vz, phi, om, f = x
        moment = p.inertia * (p.attitude_kp * (phi_cmd - phi) - p.attitude_kd * om)
        moment = min(max(moment, -p.max_moment), p.max_moment)
        s, c = math.sin(phi), math.cos(phi)
        return [vy, vz, (-f * s + p.drag * (wy - vy)) / p.mass, (f * c + p.drag * (wz - vz)) / p.mass - GRAVITY,
                om, moment / p.inertia, (f_cmd - f) / p.motor_time_constant]

    def step(self, thrust_cmd: float, attitude_cmd: np.ndarray, dt: float, wind: np.ndarray,
             body_rate: np.ndarray | None = None) -> None:
        """One RK4 step (``body_rate`` is accepted and ignored: the PD loop takes no rate feed-forward)."""
        f_cmd = min(max(float(thrust_cmd), 0.0), self.params.max_thrust)
        phi_cmd = self._angle(attitude_cmd)
        u = self._u
        wy, wz = float(wind[0] * u[0] + wind[1] * u[1]), float(wind[2])
        x = self._x
        k1 = self._rhs(x, f_cmd, phi_cmd, wy, wz)
        k2 = self._rhs([a + 0.5 * dt * b for a, b in zip(x, k1, strict=True)], f_cmd, phi_cmd, wy, wz)
        k3 = self._rhs([a + 0.5 * dt * b for a, b in zip(x, k2, strict=True)], f_cmd, phi_cmd, wy, wz)
        k4 = self._rhs([a + dt * b for a, b in zip(x, k3, strict=True)], f_cmd, phi_cmd, wy, wz)
        self._x = [a + dt / 6.0 * (b + 2.0 * c + 2.0 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4, strict=True)]
        self._wind = (wy, wz)

    def state(self) -> PlantState:
        y, z, vy, vz, phi, om, f = self._x
        p = self.params
        wy, wz = self._wind
        ay = (-f * math.sin(phi) + p.drag * (wy - vy)) / p.mass
        az = (f * math.cos(phi) + p.drag * (wz - vz)) / p.mass - GRAVITY
        u, o = self._u, self._origin
        return PlantState(position=np.array([o[0] + y * u[0], o[1] + y * u[1], z]),
                          velocity=np.array([vy * u[0], vy * u[1], vz]),
                          acceleration=np.array([ay * u[0], ay * u[1], az]),
                          attitude=roll_heading_quaternion(phi, self._yaw), body_rate=np.array([om, 0.0, 0.0]),
                          thrust=f)
