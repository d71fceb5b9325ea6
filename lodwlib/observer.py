"""External-acceleration (drag, wind) observer from what a flight controller has.

``d = a - (f/m) b3 + g e3``: the measured (or estimated) acceleration minus the thrust's,
low-passed with a first-order lag.  ``f`` is not the plant's true thrust but the *commanded*
collective thrust, passed through a first-order model of the rotor lag
(``thrust_time_constant``, a vehicle parameter the user knows; 0 takes the command as applied);
``b3`` is the measured thrust axis.  The model starts, at the first measurement, from the thrust
that measurement implies without a disturbance along ``b3`` (``m (a + g e3) . b3``): a vehicle
handed to the controller in flight already flies some thrust the controller did not command.
The tracking law subtracts ``d`` from its command; thrust regulation may hold it constant over
its horizon.
"""

from __future__ import annotations

import math

import numpy as np

from .constants import GRAVITY

__all__ = ["DisturbanceObserver"]

#: ``g e3`` (m/s^2), added back to the measured acceleration.
GRAVITY_UP = np.array([0.0, 0.0, GRAVITY])


class DisturbanceObserver:
    """First-order low-pass estimate of the external acceleration (m/s^2).

    Parameters
    ----------
    time_constant : s
        Low-pass time constant of the estimate.
    thrust_time_constant : s
        First-order lag from commanded to applied thrust (0: the command is applied at once).
    """

    def __init__(self, time_constant: float, thrust_time_constant: float = 0.0) -> None:
        self.time_constant = float(time_constant)
        self.thrust_time_constant = float(thrust_time_constant)
        self.estimate = np.zeros(3)
        self._applied = math.nan  # modelled applied thrust (N)
        self._held = math.nan  # the command held since the last update (N)

    def reset(self) -> None:
        """Forget the estimate and the thrust model."""
        self.estimate = np.zeros(3)
        self._applied = self._held = math.nan

    def command(self, thrust: float) -> None:
        """The collective thrust (N) commanded from now until the next :meth:`update`."""
        if math.isfinite(thrust):
            self._held = float(thrust)

    def update(self, dt: float, acceleration: np.ndarray, body_axis: np.ndarray, mass: float,
               period: float | None = None) -> np.ndarray:
        """Fuse one measurement taken ``dt`` s after the previous one; returns the estimate ``(3,)``.

        The first call (or the first after :meth:`reset`) starts the thrust model from the
        measurement (see the module docstring) and fuses it with the low-pass gain of
        ``period`` (s; ``dt`` when not given); later calls need ``dt > 0`` and a :meth:`command`.
        """
        if not math.isfinite(self._applied):
            self._applied = mass * max(float((acceleration + GRAVITY_UP) @ body_axis), 0.0)
            h = dt if period is None else period
        elif not math.isfinite(self._held) or not dt > 0.0:
            return self.estimate
        else:
            tau = self.thrust_time_constant
            if tau <= 0.0:
                self._applied = self._held
            else:
                self._applied = self._held + (self._applied - self._held) * math.exp(-dt / tau)
            h = dt
        if not h > 0.0:
            return self.estimate
        measured = acceleration - self._applied / mass * body_axis + GRAVITY_UP
        alpha = h / (self.time_constant + h)
        self.estimate = (1.0 - alpha) * self.estimate + alpha * measured
        return self.estimate
