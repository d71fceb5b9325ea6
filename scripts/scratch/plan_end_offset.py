"""Scratch: at the attitude stage's first cycle, the plan's end state minus eq. (1) for the current
prediction at the plan's end, over the first 40 trials of OW+TR and TE+TR (sagittal, seed 0).

    python scripts/scratch/plan_end_offset.py

Result (docs/simulation.md): similar for both, std 6-7 cm and 10-11 cm/s, mean below 1.2 cm, cm/s.
"""

from __future__ import annotations

import numpy as np

import lodwlib.sim.trial as trial
from lodwlib import Library
from lodwlib.dynamics import terminal_state_unchecked
from lodwlib.regulator import ThrustRegulator
from lodwlib.sim import Scenario

_original = ThrustRegulator.command
rows: list[np.ndarray] = []


def _command(self, t, x, roll, roll_rate, plan, surface, disturbance=None):  # noqa: ANN001
    if not getattr(self, "_seen", False):  # the first cycle of this trial's regulator
        object.__setattr__(self, "_seen", True)
        tr = plan.trajectory
        want = terminal_state_unchecked(*surface.state_at(tr.end_time), surface.inclination, self.scan)
        rows.append((tr.end_state - want)[[1, 2, 4, 5]])
    return _original(self, t, x, roll, roll_rate, plan, surface, disturbance)


if __name__ == "__main__":
    ThrustRegulator.command = _command
    lib = Library.open()
    for method in ("ow+tr", "te+tr"):
        rows.clear()
        for i in range(40):
            trial.run_trial(method, Scenario(), 0, i, lib)
        a = np.array(rows)
        print(f"{method}: [y, z, v_y, v_z] mean {np.round(a.mean(0), 3)} std {np.round(a.std(0), 3)}")
