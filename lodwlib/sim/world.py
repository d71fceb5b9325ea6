"""The simulated world: the car carrying the surface, its detection, and the Kalman filter.

* :class:`Car`: accelerates from rest at ``car_acceleration`` to its nominal
  speed along +Y; every control period a velocity offset is drawn afresh from
  ``U(-vel_fluct_y, vel_fluct_y)`` (Y) and ``U(-vel_fluct_z, vel_fluct_z)`` (Z);
  the position integrates that velocity.  The contact point starts at
  ``(0, 0, height)``.
* :meth:`Car.detect`: the true contact point plus ``U(-detect_noise, detect_noise)``
  in Y and Z.
* :class:`ConstantVelocityKF`: per axis, state ``[p, v]`` with white-acceleration
  process noise; what every planner is told (position, velocity and their std).
"""

from __future__ import annotations

import math

import numpy as np

from .scenario import Scenario

__all__ = ["Car", "ConstantVelocityKF", "INITIAL_VELOCITY_STD", "wind_at"]

#: Standard deviation (m/s) of the filter's initial velocity (zero: the car starts at rest).
INITIAL_VELOCITY_STD: float = 0.5


class Car:
    """Surface motion of one trial (all randomness from ``rng``)."""

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        self.sc = scenario
        self.rng = rng
        self.position = np.array([0.0, 0.0, scenario.height])
        self.nominal = 0.0  # current nominal speed (accelerating towards scenario.speed)
        self.offset = np.zeros(3)
        self.redraw()

    @property
    def velocity(self) -> np.ndarray:
        """True velocity (m/s): nominal along +Y plus the current offset."""
        return np.array([0.0, self.nominal, 0.0]) + self.offset

    def redraw(self) -> None:
        """Draw a new velocity offset (called every control period)."""
        sc = self.sc
        self.offset = np.array([0.0, self.rng.uniform(-sc.vel_fluct_y, sc.vel_fluct_y),
                                self.rng.uniform(-sc.vel_fluct_z, sc.vel_fluct_z)])

    def advance(self, dt: float) -> None:
        """Move by ``dt`` (the nominal speed ramps at ``car_acceleration``)."""
        target = self.sc.speed
        step = self.sc.car_acceleration * dt
        v0 = self.nominal
        v1 = min(v0 + step, target) if target >= v0 else max(v0 - step, target)
        self.position = self.position + np.array([0.0, 0.5 * (v0 + v1), 0.0]) * dt + self.offset * dt
        self.nominal = v1

    def detect(self) -> np.ndarray:
        """A detection of the contact point (m)."""
        d = self.sc.detect_noise
        return self.position + np.array([0.0, self.rng.uniform(-d, d), self.rng.uniform(-d, d)])


class ConstantVelocityKF:
    """Constant-velocity Kalman filter on the three axes (independent, identical models).

    Parameters
    ----------
    accel_std : m/s^2
        White-acceleration process noise.
    meas_std : m
        Detection noise standard deviation (``half_width / sqrt(3)`` for uniform noise).
    """

    def __init__(self, accel_std: float, meas_std: float) -> None:
        self.q = accel_std**2
        self.r = max(meas_std, 1e-6) ** 2
        self.x: np.ndarray | None = None  # (2, 3): p, v per axis
        self.P: np.ndarray | None = None  # (3, 2, 2)
        self.time = math.nan

    def update(self, t: float, z: np.ndarray) -> None:
        """Predict to time ``t`` and fuse the detection ``z`` (3,)."""
        if self.x is None:
            self.x = np.stack([np.asarray(z, dtype=float), np.zeros(3)])
            self.P = np.tile(np.diag([self.r, INITIAL_VELOCITY_STD**2]), (3, 1, 1))
            self.time = t
            return
        assert self.P is not None
        dt = t - self.time
        F = np.array([[1.0, dt], [0.0, 1.0]])
        Q = self.q * np.array([[dt**4 / 4.0, dt**3 / 2.0], [dt**3 / 2.0, dt * dt]])
        x = F @ self.x
        P = F @ self.P @ F.T + Q
        S = P[:, 0, 0] + self.r  # (3,)
        K = P[:, :, 0] / S[:, None]  # (3, 2)
        innov = np.asarray(z, dtype=float) - x[0]
        x = x + (K * innov[:, None]).T
        P = P - K[:, :, None] * P[:, 0:1, :]
        self.x, self.P, self.time = x, P, t

    @property
    def position(self) -> np.ndarray:
        assert self.x is not None
        return self.x[0].copy()

    @property
    def velocity(self) -> np.ndarray:
        assert self.x is not None
        return self.x[1].copy()

    @property
    def position_std(self) -> np.ndarray:
        assert self.P is not None
        return np.sqrt(self.P[:, 0, 0])

    @property
    def velocity_std(self) -> np.ndarray:
        assert self.P is not None
        return np.sqrt(self.P[:, 1, 1])


def wind_at(mean: float, t: float, phases: np.ndarray) -> np.ndarray:
    """Headwind (along -Y) of ``mean`` m/s with gusts: three sinusoids of 20 % of the mean each.

    ``phases`` (3,) are the trial's random gust phases (rad).
    """
    if mean == 0.0:
        return np.zeros(3)
    gust = 0.2 * mean * (math.sin(0.7 * t + phases[0]) + math.sin(1.9 * t + phases[1]) + math.sin(4.3 * t + phases[2]))
    return np.array([0.0, -(mean + gust), 0.0])
