"""Direct ruckig calls used as references by the tests (test helper)."""

from __future__ import annotations

import numpy as np
import ruckig

from lodwlib import VehicleLimits


def input_3dof(x0: np.ndarray, xT: np.ndarray, lim: VehicleLimits,
               minimum_duration: float | None = None) -> tuple[ruckig.Ruckig, ruckig.InputParameter, ruckig.Trajectory]:
    """A 3-DoF ruckig problem from ``x0`` to ``xT`` under ``lim``'s box limits."""
    otg, inp, traj = ruckig.Ruckig(3), ruckig.InputParameter(3), ruckig.Trajectory(3)
    inp.current_position, inp.current_velocity, inp.current_acceleration = x0[0:3], x0[3:6], x0[6:9]
    inp.target_position, inp.target_velocity, inp.target_acceleration = xT[0:3], xT[3:6], xT[6:9]
    inp.max_velocity = list(lim.max_velocity)
    inp.max_acceleration = list(lim.max_acceleration)
    inp.min_acceleration = list(lim.min_acceleration)
    inp.max_jerk = list(lim.max_jerk)
    inp.minimum_duration = minimum_duration
    return otg, inp, traj
