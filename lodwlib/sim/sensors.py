"""What the controller is told about the vehicle: the truth, or a flight controller's noisy, late estimate.

A sensor model sees the plant's true state after every integration step (:meth:`observe`) and
answers, at each control period, what the controller is told (:meth:`measure`, a
:class:`Measurement`).  Two models, each built by ``(scenario, rng)`` (the factory
:func:`~lodwlib.sim.trial.run_trial` takes as ``sensors=``):

* :class:`PerfectSensors`: the current true state, acceleration included
  (:func:`perfect_sensors`).
* :class:`StateSensors` (the default): what a flight controller's state estimator (PX4's EKF2)
  hands an offboard controller, from the :class:`~lodwlib.sim.scenario.Scenario`'s fields:

  * **latency**: the true state ``state_latency`` earlier (rounded to the integration step;
    before the first step, the first state), *presented as current*: the controller is told
    its own clock ``t`` with a state that is ``state_latency`` old, as a naive integration
    does (no stamp, no compensation: the controller's problem, as on a real vehicle);
  * **noise**, white Gaussian, independent per control sample and per axis: ``position_noise``
    (m), ``velocity_noise`` (m/s), ``acceleration_noise`` (m/s^2) added to the delayed values;
    the attitude turned by a small random rotation ``exp([r]x)`` with ``r ~ N(0,
    attitude_noise_deg^2 I)`` in the body frame (``q_meas = q exp(r)``; the angle's rms is
    ``sqrt(3)`` times the per-axis std);
  * **acceleration**: the flight controller's acceleration estimate (PX4 publishes one in
    ``vehicle_local_position``: ``ax, ay, az``), i.e. the true acceleration (thrust, gravity,
    drag and wind) ``state_latency`` old plus noise, never ``None``: the disturbance observer
    and the contact detection use it, and differencing a 5 cm/s-noisy velocity at 30 Hz would
    give 2 m/s^2 of noise;
  * **body rate**: the delayed true rate, without noise (the gyro is the cleanest sensor; the
    controller treats it as informational).

With every noise and the latency zero, :class:`StateSensors` returns the true current state
itself (the same arrays as :class:`PerfectSensors`), and draws nothing.  Its noise comes from
one child generator spawned off the trial's ``rng`` at construction (``rng.spawn(1)``): it
never advances the trial's own stream (the car's).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

import numpy as np

from ..attitude import quaternion_product, rotation_quaternion
from .plant import PlantState
from .scenario import Scenario

__all__ = ["DetectionQueue", "Measurement", "PerfectSensors", "SensorModel", "StateSensors", "perfect_sensors"]


class Measurement(NamedTuple):
    """What the controller is told about the vehicle (a sensor model's output), world frame ENU."""

    position: np.ndarray
    velocity: np.ndarray
    attitude: np.ndarray
    body_rate: np.ndarray
    acceleration: np.ndarray | None


def perfect_sensors(state: PlantState, t: float) -> Measurement:
    """The truth as a measurement: the plant's true state (acceleration included) at ``t``."""
    return Measurement(state.position, state.velocity, state.attitude, state.body_rate, state.acceleration)


class SensorModel(Protocol):
    """The interface a trial drives (built by a factory ``(scenario, rng) -> SensorModel``)."""

    def observe(self, state: PlantState) -> None:
        """The plant's true state after reset and after every integration step (in order)."""

    def measure(self, t: float) -> Measurement:
        """What the controller is told at control time ``t`` (s)."""


class PerfectSensors:
    """The truth: the last observed state, exactly (``rng`` unused)."""

    def __init__(self, scenario: Scenario | None = None, rng: np.random.Generator | None = None) -> None:
        self._state: PlantState | None = None

    def observe(self, state: PlantState) -> None:
        self._state = state

    def measure(self, t: float) -> Measurement:
        if self._state is None:
            raise RuntimeError("PerfectSensors.measure before any observe")
        return perfect_sensors(self._state, t)


class StateSensors:
    """A flight controller's state estimate: the true state ``state_latency`` old, plus white noise.

    Parameters
    ----------
    scenario : Scenario
        ``position_noise``, ``velocity_noise``, ``attitude_noise_deg``, ``acceleration_noise``,
        ``state_latency`` (rounded to ``scenario.dt``).
    rng : numpy.random.Generator
        The trial's generator: one child is spawned from it (it is not advanced).

    Attributes
    ----------
    delay_steps : int
        The latency in integration steps.
    """

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        sc = scenario
        self.position_std = sc.position_noise
        self.velocity_std = sc.velocity_noise
        self.attitude_std = math.radians(sc.attitude_noise_deg)
        self.acceleration_std = sc.acceleration_noise
        self.delay_steps = sc.steps(sc.state_latency)
        self.rng = rng.spawn(1)[0]
        self._history: deque[PlantState] = deque(maxlen=self.delay_steps + 1)

    @property
    def exact(self) -> bool:
        """No noise and no latency: :meth:`measure` is the truth."""
        return (self.delay_steps == 0 and self.position_std == 0.0 and self.velocity_std == 0.0
                and self.attitude_std == 0.0 and self.acceleration_std == 0.0)

    def observe(self, state: PlantState) -> None:
        self._history.append(state)

    def delayed(self) -> PlantState:
        """The true state ``delay_steps`` before the last observed one (the first one before that)."""
        if not self._history:
            raise RuntimeError("StateSensors.measure before any observe")
        return self._history[0]

    def measure(self, t: float) -> Measurement:
        st = self.delayed()
        if self.exact:
            return perfect_sensors(st, t)
        g = self.rng
        p, v, a, q = st.position, st.velocity, st.acceleration, st.attitude
        # a fixed number of draws per sample whatever is zero: one std changed leaves the others' noise alone
        e = g.standard_normal(12)
        if self.position_std > 0.0:
            p = p + self.position_std * e[0:3]
        if self.velocity_std > 0.0:
            v = v + self.velocity_std * e[3:6]
        if self.acceleration_std > 0.0:
            a = a + self.acceleration_std * e[6:9]
        if self.attitude_std > 0.0:
            q = quaternion_product(q, rotation_quaternion(self.attitude_std * e[9:12]))
            q = q / math.sqrt(float(q @ q))
        return Measurement(p, v, q, st.body_rate, a)


class DetectionQueue:
    """The camera's schedule on the integration grid: captures at ``rate`` Hz (capture ``k`` at step
    ``round(k / (rate dt))``), each handed over ``delay_steps`` steps after its capture.

    :func:`~lodwlib.sim.trial.run_trial` and the sitl vehicle (:mod:`lodwlib.sim.sitl`) both call
    :meth:`capture` after every integration step (and once at step 0) and :meth:`arrived` at each
    control period.
    """

    def __init__(self, rate: float, dt: float, delay_steps: int) -> None:
        self._steps_per_capture = 1.0 / (rate * dt)
        self._delay = int(delay_steps)
        self._next, self._captured = 0, 0
        self._queue: deque[tuple[int, Any]] = deque()  # (arrival step, detection)

    def capture(self, n: int, t: float, detect: Callable[[float], Any]) -> None:
        """The captures due by step ``n`` (time ``t``, s), each made by ``detect(t)``."""
        while n >= self._next:
            self._queue.append((n + self._delay, detect(t)))
            self._captured += 1
            self._next = int(round(self._captured * self._steps_per_capture))

    def arrived(self, n: int) -> list[Any]:
        """The detections handed over by step ``n`` that were not yet, in capture order."""
        out = []
        while self._queue and self._queue[0][0] <= n:
            out.append(self._queue.popleft()[1])
        return out
