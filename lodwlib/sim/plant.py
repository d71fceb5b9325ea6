"""Quadrotor plants for the closed-loop simulation, behind one small interface.

A plant takes a collective-thrust and roll command (the ``cmd_ctatt``
interface of a flight controller: the plant closes its own attitude loop) and
advances by one integration step.  The simulation loop calls :meth:`Plant.step`
at the integration rate (>= 500 Hz) and checks contact after every step.

:class:`SagittalPlant` is the embedded default: a rigid body in the Y-Z plane
(``y, z, phi``) with thrust and moment limits, a first-order motor lag, a PD
attitude loop, linear drag towards the wind, integrated with fixed-step RK4.
The RotorPy plant (``lodwlib.sim.rotorpy_plant``) implements the same interface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np

from .._validation import as_finite_float, as_positive_float
from ..config import SettingsBase
from ..constants import GRAVITY

__all__ = ["Plant", "PlantState", "SagittalParams", "SagittalPlant"]


@dataclass(frozen=True)
class PlantState:
    """What a plant reports (world frame, SI units).

    Attributes
    ----------
    position, velocity, acceleration : (3,)
        Centroid; ``acceleration`` is the current ``f/m b3 - g e3`` plus disturbances.
    roll, roll_rate : rad, rad/s
        ``phi`` about +X with ``a_y = -(f/m) sin phi`` (the paper's sign).
    thrust : N
        Actual collective thrust (after the motor lag).
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    roll: float
    roll_rate: float
    thrust: float

    @property
    def state9(self) -> np.ndarray:
        """``[p, v, a]``, shape ``(9,)``, as the planner takes it."""
        return np.concatenate([self.position, self.velocity, self.acceleration])

    @property
    def body_axis(self) -> np.ndarray:
        """Thrust direction ``b3 = (0, -sin phi, cos phi)``."""
        return np.array([0.0, -math.sin(self.roll), math.cos(self.roll)])


class Plant(Protocol):
    """The interface the simulation drives (the sagittal and the RotorPy plant)."""

    mass: float

    def reset(self, position: np.ndarray, velocity: np.ndarray, roll: float, thrust: float) -> None:
        """Start at this centroid position/velocity, roll (rad) and thrust (N), at rest otherwise."""

    def step(self, thrust_cmd: float, roll_cmd: float, dt: float, wind: np.ndarray) -> None:
        """Advance by ``dt`` (s) under a collective-thrust (N) and roll (rad) command and a wind (3,) m/s."""

    def state(self) -> PlantState:
        """The current state."""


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
    """Rigid body in the Y-Z plane with a PD attitude loop, thrust/moment limits and a motor lag.

    State ``(y, z, v_y, v_z, phi, omega, f)``; dynamics
    ``y'' = (-f sin phi + D_y) / m``, ``z'' = (f cos phi + D_z) / m - g``,
    ``phi'' = M / J`` with ``M = clip(J (kp (phi_cmd - phi) - kd omega), +-M_max)``,
    ``f' = (clip(f_cmd, 0, f_max) - f) / tau``, drag ``D = drag (wind - v)``.
    One :meth:`step` is one RK4 step.
    """

    def __init__(self, params: SagittalParams | None = None) -> None:
        self.params = params if params is not None else SagittalParams()
        self.mass = self.params.mass
        self._x = [0.0] * 7
        self._wind = (0.0, 0.0)

    def reset(self, position: np.ndarray, velocity: np.ndarray, roll: float, thrust: float) -> None:
        self._x = [float(position[1]), float(position[2]), float(velocity[1]), float(velocity[2]), float(roll), 0.0,
                   float(thrust)]
        self._wind = (0.0, 0.0)

    def _rhs(self, x: list[float], f_cmd: float, phi_cmd: float, wy: float, wz: float) -> list[float]:
        p = self.params
        _, _, vy, vz, phi, om, f = x
        moment = p.inertia * (p.attitude_kp * (phi_cmd - phi) - p.attitude_kd * om)
        moment = min(max(moment, -p.max_moment), p.max_moment)
        s, c = math.sin(phi), math.cos(phi)
        return [vy, vz, (-f * s + p.drag * (wy - vy)) / p.mass, (f * c + p.drag * (wz - vz)) / p.mass - GRAVITY,
                om, moment / p.inertia, (f_cmd - f) / p.motor_time_constant]

    def step(self, thrust_cmd: float, roll_cmd: float, dt: float, wind: np.ndarray) -> None:
        f_cmd = min(max(float(thrust_cmd), 0.0), self.params.max_thrust)
        phi_cmd = float(roll_cmd)
        wy, wz = float(wind[1]), float(wind[2])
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
        return PlantState(position=np.array([0.0, y, z]), velocity=np.array([0.0, vy, vz]),
                          acceleration=np.array([0.0, ay, az]), roll=phi, roll_rate=om, thrust=f)
