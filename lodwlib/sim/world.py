"""The simulated world: the car carrying the surface, its detector, the wind, and an oracle estimator.

* :class:`CarWorld`: the car accelerates from rest at ``car_acceleration`` to its nominal
  speed along its heading ``psi`` (the horizontal unit ``u = R_z(psi - pi/2) e_y``); every
  control period a velocity offset is drawn afresh from ``U(-vel_fluct_y, vel_fluct_y)``
  (along ``u``) and ``U(-vel_fluct_z, vel_fluct_z)`` (vertical); the position integrates that
  velocity.  The contact point starts at ``(0, 0, height)``; the window's outward normal is
  the canonical ``(0, -sin phi_s, cos phi_s)`` turned to the heading.
* :meth:`CarWorld.detect`: a :class:`~lodwlib.estimator.Detection` of the true contact
  point plus ``U(-detect_noise, detect_noise)`` along ``u`` and vertically, and of the normal
  (turned by ``normal_noise_deg`` of Gaussian angular noise when that is set).
* :func:`sinusoid_wind`: the sagittal plant's wind (three sinusoidal gusts of 20 % of the mean).
* :class:`TruthEstimator`: the oracle's estimator (the true current surface state).

At the canonical heading (90 deg) every number is the one of the paper's +Y world, drawn from
the random stream in the same order.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..dynamics import heading_rotation
from ..estimator import Detection
from ..planner import SurfacePrediction
from .scenario import Scenario

__all__ = ["CarWorld", "TruthEstimator", "sinusoid_wind"]

_E3 = np.array([0.0, 0.0, 1.0])


class CarWorld:
    """Surface motion and detection of one trial (all randomness from ``rng``).

    Attributes
    ----------
    position, velocity : (3,)
        True contact point (m) and its velocity (m/s).
    normal, tangent : (3,)
        The window's outward normal ``Z_s`` and its upward tangent ``Y_s`` (world frame).
    direction : (3,)
        The car's horizontal direction of travel ``u``.
    nominal : m/s
        The current nominal speed (ramping to ``scenario.speed``).
    wind_seed : int
        Seed of the trial's gusts (drawn from ``rng`` right after the car's first offset).
    """

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        self.sc = scenario
        self.rng = rng
        H = heading_rotation(scenario.heading)
        self.direction = H[:, 1].copy()
        phi = scenario.inclination
        self.normal = H @ np.array([0.0, -math.sin(phi), math.cos(phi)])
        self.tangent = H @ np.array([0.0, math.cos(phi), math.sin(phi)])
        self.position = np.array([0.0, 0.0, scenario.height])
        self.nominal = 0.0
        self.offset = np.zeros(3)
        self.redraw()
        self.wind_seed = int(rng.integers(2**32))

    @property
    def velocity(self) -> np.ndarray:
        """True velocity (m/s): nominal along the heading plus the current offset."""
        return self.direction * self.nominal + self.offset

    def redraw(self) -> None:
        """Draw a new velocity offset (called every control period)."""
        sc = self.sc
        along = self.rng.uniform(-sc.vel_fluct_y, sc.vel_fluct_y)
        up = self.rng.uniform(-sc.vel_fluct_z, sc.vel_fluct_z)
        self.offset = self.direction * along + _E3 * up

    def advance(self, dt: float) -> None:
        """Move by ``dt`` (the nominal speed ramps at ``car_acceleration``)."""
        target = self.sc.speed
        step = self.sc.car_acceleration * dt
        v0 = self.nominal
        v1 = min(v0 + step, target) if target >= v0 else max(v0 - step, target)
        self.position = self.position + self.direction * (0.5 * (v0 + v1) * dt) + self.offset * dt
        self.nominal = v1

    def detect(self, t: float) -> Detection:
        """A detection at time ``t`` (s) of the contact point (m) and the normal."""
        sc = self.sc
        d = sc.detect_noise
        along = self.rng.uniform(-d, d)
        up = self.rng.uniform(-d, d)
        position = self.position + self.direction * along + _E3 * up
        normal = self.normal
        if sc.normal_noise_deg > 0.0:
            tilt = self.rng.normal(scale=math.radians(sc.normal_noise_deg), size=2)
            across = np.cross(normal, self.tangent)
            normal = normal + tilt[0] * self.tangent + tilt[1] * across
            normal = normal / math.sqrt(float(normal @ normal))
        return Detection(time=t, position=position, normal=normal, position_std=d / math.sqrt(3.0),
                         normal_std=math.radians(sc.normal_noise_deg) if sc.normal_noise_deg > 0.0 else None)


class TruthEstimator:
    """The oracle's surface estimator: the world's true current surface state, always healthy."""

    def __init__(self, world: CarWorld) -> None:
        self.world = world

    def update(self, detection: object) -> bool:
        return True

    def healthy(self, t: float) -> bool:
        return True

    def predict(self, t: float) -> SurfacePrediction:
        w = self.world
        return SurfacePrediction(t, w.position.copy(), w.velocity, normal=w.normal)


def sinusoid_wind(mean: float, direction: np.ndarray, seed: int) -> Callable[[float], np.ndarray]:
    """Wind of ``mean`` m/s along the unit ``direction`` with gusts: three sinusoids of 20 % of the mean.

    The gust phases are drawn from ``numpy.random.default_rng(seed)``.
    """
    phases = np.random.default_rng(seed).uniform(0.0, 2.0 * math.pi, 3)
    u = np.asarray(direction, dtype=np.float64)

    def wind(t: float) -> np.ndarray:
        if mean == 0.0:
            return np.zeros(3)
        gust = 0.2 * mean * (math.sin(0.7 * t + phases[0]) + math.sin(1.9 * t + phases[1])
                             + math.sin(4.3 * t + phases[2]))
        return u * (mean + gust)

    return wind
