"""The simulated world: the car carrying the surface, its detector, the wind, and an oracle estimator.

* :class:`CarWorld`, the car.  Along its direction of travel ``u`` (the heading ``psi``:
  ``u = R_z(psi - pi/2) e_y``) its speed is

  * the nominal speed, ramping from rest at ``car_acceleration`` to ``speed``;
  * plus a slowly varying speed error ``x``: an Ornstein-Uhlenbeck process of stationary std
    ``fluct_std`` and time constant ``fluct_tau``, started from its stationary distribution and
    stepped exactly at every integration step ``dt``,
    ``x <- x e^{-dt/tau} + std sqrt(1 - e^{-2 dt/tau}) N(0, 1)``;
  * plus the paper's frame-to-frame jitter: every control period a velocity offset drawn afresh
    from ``U(-vel_fluct_y, vel_fluct_y)`` (along ``u``) and ``U(-vel_fluct_z, vel_fluct_z)``
    (vertical).

  The position integrates that velocity (the trapezoid rule over each step).  On top of it the
  car body moves vertically on its suspension over road bumps: a displacement ``b`` that is a
  critically damped second-order Gauss-Markov process, ``b'' = -2 w b' - w^2 b + noise`` with
  ``w = 1 / bump_tau``, of stationary std ``bump_std`` (so ``b'`` has std ``bump_std w``, and the
  autocorrelation of ``b`` is ``e^{-w s} (1 + w s)`` at lag ``s``: 2/e at ``bump_tau``).  It is
  stepped exactly (:func:`bump_transition`), started stationary, and ``b'`` is part of the
  surface's vertical velocity: position and velocity stay consistent (an OU process on the
  position itself has no velocity).

  On a curve (``yaw_rate``) the curvature ``kappa = yaw_rate / speed`` is fixed: over each step
  the direction of travel turns by ``kappa`` times the distance driven along it (ramp, speed
  error and jitter), and the car moves along the exact arc; so it follows a circle of radius
  ``speed / yaw_rate``, yawing at ``yaw_rate`` at its nominal speed (a car at rest does not
  turn; ``speed = 0``: no curve).  The window's normal and tangent turn with it.

  The contact point starts at ``(0, 0, height)`` plus the first bump; the window's outward
  normal is the canonical ``(0, -sin phi_s, cos phi_s)`` turned to the heading.
* :meth:`CarWorld.detect`: a :class:`~lodwlib.estimator.Detection` of the true contact
  point plus ``U(-detect_noise, detect_noise)`` along ``u`` and vertically, and of the normal
  (turned by ``normal_noise_deg`` of Gaussian angular noise when that is set).  When and how late
  detections reach the controller is the trial's (:func:`~lodwlib.sim.trial.run_trial`).
* :func:`sinusoid_wind`: the sagittal plant's wind (three sinusoidal gusts of 20 % of the mean);
  :meth:`CarWorld.wind_direction`: where the wind blows (``Scenario.wind_dir_deg``, default a
  headwind against the start direction of travel, fixed in the world).
* :class:`TruthEstimator`: the oracle's estimator (the true current surface state).

Randomness: the jitter, the detection noise and the wind seed come from the trial's ``rng``
itself, drawn in the same order as before the speed error and the bumps existed; those two have
each their own child generator, spawned at construction in this order (``rng.spawn(2)``: speed
error, bumps), whatever their settings, so that neither advances the car's stream nor shifts the
other.  With ``fluct_std = bump_std = 0`` and ``yaw_rate = 0`` every number is bitwise the one of
the car before them; at the canonical heading (90 deg) the one of the paper's +Y world.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..dynamics import heading_rotation
from ..estimator import Detection
from ..planner import SurfacePrediction
from .scenario import Scenario

__all__ = ["SMALL_TURN", "CarWorld", "TruthEstimator", "bump_transition", "ou_transition", "sinusoid_wind"]

_E3 = np.array([0.0, 0.0, 1.0])
#: Below this half turn ``|dpsi / 2|`` (rad) per step the chord uses its Taylor series.
SMALL_TURN: float = 1e-4


def ou_transition(dt: float, tau: float) -> tuple[float, float]:
    """The exact step of a unit-variance Ornstein-Uhlenbeck process: ``x <- a x + b N(0, 1)``.

    Returns ``(a, b) = (e^{-dt/tau}, sqrt(1 - e^{-2 dt/tau}))`` (multiply ``b`` by the std).
    """
    return math.exp(-dt / tau), math.sqrt(-math.expm1(-2.0 * dt / tau))


def bump_transition(dt: float, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """The exact step of the unit-variance bump process ``[b, b' tau]`` over ``dt`` (s).

    The process ``b'' = -2 w b' - w^2 b + noise``, ``w = 1 / tau``, scaled to ``var(b) = 1``
    (stationary covariance ``diag(1, w^2)`` of ``[b, b']``).  Returns ``(Phi, L)``, both
    ``(2, 2)``, for the state ``[b, b']``: ``x <- Phi x + L n``, ``n ~ N(0, I)`` (multiply ``L``
    by the std), with ``Phi = e^{A dt}`` and ``L L^T = Q = Sigma - Phi Sigma Phi^T`` (the
    stationary covariance is preserved exactly; Cholesky of the closed form of ``Q``).
    """
    w = 1.0 / tau
    h = w * dt
    e = math.exp(-h)
    phi = e * np.array([[1.0 + h, dt], [-w * w * dt, 1.0 - h]])
    e2 = e * e
    q00 = -math.expm1(-2.0 * h) - e2 * (2.0 * h + 2.0 * h * h)
    q01 = 2.0 * w * h * h * e2
    q11 = w * w * (-math.expm1(-2.0 * h) + e2 * (2.0 * h - 2.0 * h * h))
    l00 = math.sqrt(max(q00, 0.0))
    l10 = q01 / l00 if l00 > 0.0 else 0.0
    l11 = math.sqrt(max(q11 - l10 * l10, 0.0))
    return phi, np.array([[l00, 0.0], [l10, l11]])


class _Normals:
    """Standard normal draws of ``rng`` one at a time, drawn in blocks (the same sequence, faster)."""

    def __init__(self, rng: np.random.Generator, block: int = 1024) -> None:
        self.rng, self.block = rng, block
        self._buf: list[float] = []
        self._i = 0

    def next(self) -> float:
        if self._i == len(self._buf):
            self._buf, self._i = self.rng.standard_normal(self.block).tolist(), 0
        self._i += 1
        return self._buf[self._i - 1]


class CarWorld:
    """Surface motion and detection of one trial (all randomness from ``rng``; see the module docstring).

    Attributes
    ----------
    position, velocity : (3,)
        True contact point (m) and its velocity (m/s).
    normal, tangent : (3,)
        The window's outward normal ``Z_s`` and its upward tangent ``Y_s`` (world frame).
    direction : (3,)
        The car's horizontal direction of travel ``u``.
    start_direction : (3,)
        ``u`` at the start.
    yaw : rad
        The direction of travel ``psi`` (from +x; unwrapped).
    nominal : m/s
        The current nominal speed (ramping to ``scenario.speed``).
    speed_error : m/s
        The slowly varying speed error along ``u``.
    bump, bump_rate : m, m/s
        The body's vertical displacement on its suspension and its rate.
    jitter_along, jitter_up : m/s
        This control period's jitter along ``u`` and vertically (``offset`` is their vector).
    curvature : 1/m
        ``yaw_rate / speed`` (0: straight).
    wind_seed : int
        Seed of the trial's gusts (drawn from ``rng`` right after the car's first offset).
    time : s
        The world's own clock: the sum of the ``dt`` it advanced by.
    """

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        self.sc = scenario
        self.rng = rng
        speed_rng, bump_rng = rng.spawn(2)
        self._speed_noise, self._bump_noise = _Normals(speed_rng), _Normals(bump_rng)
        H = heading_rotation(scenario.heading)
        self.yaw = scenario.heading
        self.direction = H[:, 1].copy()
        self.start_direction = self.direction.copy()
        phi = scenario.inclination
        self._sin_phi, self._cos_phi = math.sin(phi), math.cos(phi)
        self.normal = H @ np.array([0.0, -self._sin_phi, self._cos_phi])
        self.tangent = H @ np.array([0.0, self._cos_phi, self._sin_phi])
        self.curvature = scenario.yaw_rate / scenario.speed if scenario.speed != 0.0 else 0.0
        self._base = np.array([0.0, 0.0, scenario.height])  # the contact point without the bump
        self.nominal = 0.0
        self.offset = np.zeros(3)
        self.jitter_along = self.jitter_up = 0.0
        # the slow processes start from their stationary distributions
        self.speed_error = scenario.fluct_std * self._speed_noise.next() if scenario.fluct_std > 0.0 else 0.0
        self.bump = self.bump_rate = 0.0
        if scenario.bump_std > 0.0:
            self.bump = scenario.bump_std * self._bump_noise.next()
            self.bump_rate = scenario.bump_std / scenario.bump_tau * self._bump_noise.next()
        self._transitions: dict[float, tuple[float, ...]] = {}
        self.position = self._base.copy()
        self.position[2] += self.bump
        self.time = 0.0
        self.redraw()
        self.wind_seed = int(rng.integers(2**32))

    @property
    def velocity(self) -> np.ndarray:
        """True velocity (m/s): nominal speed and speed error along ``u``, the jitter, the bump's rate."""
        # the terms of processes that are off are left out, not added as zeros: bitwise the car without them
        v = self.direction * (self.nominal + self.speed_error) if self.speed_error != 0.0 \
            else self.direction * self.nominal
        v = v + self.offset
        return v + _E3 * self.bump_rate if self.bump_rate != 0.0 else v

    @property
    def predictable_velocity(self) -> np.ndarray:
        """:attr:`velocity` without this period's frame-to-frame jitter (white: it predicts nothing of the
        future motion), m/s: what the car's motion will continue from."""
        v = self.direction * (self.nominal + self.speed_error)
        return v + _E3 * self.bump_rate

    @property
    def yaw_rate(self) -> float:
        """The current yaw rate (rad/s) of the direction of travel (and of the normal)."""
        if self.curvature == 0.0:
            return 0.0
        return self.curvature * (self.nominal + self.speed_error + self.jitter_along)

    def wind_direction(self) -> np.ndarray:
        """The unit direction ``(3,)`` the mean wind blows towards (``Scenario.wind_dir_deg``; default a headwind)."""
        d = self.sc.wind_direction
        return -self.start_direction if d is None else d

    def redraw(self) -> None:
        """Draw a new velocity offset (called every control period)."""
        sc = self.sc
        along = self.rng.uniform(-sc.vel_fluct_y, sc.vel_fluct_y)
        up = self.rng.uniform(-sc.vel_fluct_z, sc.vel_fluct_z)
        self.jitter_along, self.jitter_up = along, up
        self.offset = self.direction * along + _E3 * up

    def _transition(self, dt: float) -> tuple[float, ...]:
        """The exact steps over ``dt`` as floats, scaled by the stds: ``(a, b, p00, p01, p10, p11, l00, l10, l11)``."""
        tr = self._transitions.get(dt)
        if tr is None:
            sc = self.sc
            a, b = ou_transition(dt, sc.fluct_tau)
            phi, L = bump_transition(dt, sc.bump_tau)
            tr = self._transitions[dt] = (a, sc.fluct_std * b, *(float(x) for x in phi.ravel()),
                                          *(sc.bump_std * float(x) for x in (L[0, 0], L[1, 0], L[1, 1])))
        return tr

    def advance(self, dt: float) -> None:
        """Move by ``dt`` (s): the nominal speed ramps at ``car_acceleration``, the slow processes step."""
        sc = self.sc
        target = sc.speed
        step = sc.car_acceleration * dt
        v0 = self.nominal
        v1 = min(v0 + step, target) if target >= v0 else max(v0 - step, target)
        x0 = x1 = self.speed_error
        if sc.fluct_std > 0.0 or sc.bump_std > 0.0:
            a, b, p00, p01, p10, p11, l00, l10, l11 = self._transition(dt)
            if sc.fluct_std > 0.0:
                x1 = a * x0 + b * self._speed_noise.next()
            if sc.bump_std > 0.0:
                n0, n1 = self._bump_noise.next(), self._bump_noise.next()
                b0, r0 = self.bump, self.bump_rate
                self.bump = p00 * b0 + p01 * r0 + l00 * n0
                self.bump_rate = p10 * b0 + p11 * r0 + l10 * n0 + l11 * n1
        speed = 0.5 * (v0 + v1)
        if x0 != 0.0 or x1 != 0.0:
            speed += 0.5 * (x0 + x1)
        if self.curvature == 0.0:
            self._base = self._base + self.direction * (speed * dt) + self.offset * dt
        else:  # along the exact arc: the chord 2 R sin(dpsi / 2) at the mid-step direction
            ds = (speed + self.jitter_along) * dt
            dpsi = self.curvature * ds
            half = 0.5 * dpsi
            chord = ds * (math.sin(half) / half if abs(half) > SMALL_TURN else 1.0 - half * half / 6.0)
            mid = self.yaw + half
            x, y, z = self._base.tolist()
            self._base = np.array([x + chord * math.cos(mid), y + chord * math.sin(mid), z + self.jitter_up * dt])
            self._turn(self.yaw + dpsi)
        self.nominal = v1
        self.speed_error = x1
        self.time += dt
        if self.bump != 0.0:
            self.position = self._base.copy()
            self.position[2] += self.bump
        else:
            self.position = self._base

    def _turn(self, yaw: float) -> None:
        """Set the direction of travel to ``yaw`` (rad): ``u``, the normal, the tangent and the jitter turn."""
        self.yaw = yaw
        c, s = math.cos(yaw), math.sin(yaw)
        sp, cp = self._sin_phi, self._cos_phi
        self.direction = np.array([c, s, 0.0])
        self.normal = np.array([-sp * c, -sp * s, cp])
        self.tangent = np.array([cp * c, cp * s, sp])
        along, up = self.jitter_along, self.jitter_up
        self.offset = np.array([c * along, s * along, up])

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
    """The oracle's surface estimator: the world's true current surface state, always healthy.

    Its prediction starts at the world's own time (:attr:`CarWorld.time`: a controller that predicts
    to when its setpoint acts asks for a later time) from the true position and the predictable
    velocity (:attr:`CarWorld.predictable_velocity`: the frame-to-frame jitter, white, left out), the
    true normal and the yaw rate of the predictable speed: the best constant-velocity prediction the
    world allows.
    """

    def __init__(self, world: CarWorld) -> None:
        self.world = world

    def update(self, detection: object) -> bool:
        return True

    def healthy(self, t: float) -> bool:
        return True

    def predict(self, t: float) -> SurfacePrediction:
        w = self.world
        yaw_rate = w.curvature * (w.nominal + w.speed_error)
        now = SurfacePrediction(w.time, w.position.copy(), w.predictable_velocity, normal=w.normal,
                                yaw_rate=yaw_rate)
        if t == w.time:
            return now
        p, v = now.state_at(t)
        return SurfacePrediction(t, p, v, normal=now.normal_at(t), yaw_rate=yaw_rate)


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
