"""Scratch: the regulator's model delays the planned thrust by ``DELAY`` (s, default the sagittal
plant's 20 ms motor lag plus half a 30 Hz period): the model predicts with ``f_p(t + lead - DELAY +
tau)`` while the command stays ``f_p(t + lead) + f_o``.

    JOBS=1 DELAY=0.0367 python scripts/scratch/thrust_delay_model.py sagittal 300 0 ow+tr te+tr

Replaces ``ThrustRegulator._regulate`` in this process (hence ``JOBS=1``) by a copy that differs
only in the model's time of ``f_p``.
"""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from paired import main  # noqa: E402

import lodwlib.regulator as R  # noqa: E402

DELAY = float(os.environ.get("DELAY", str(0.02 + 0.5 / 30.0)))
_original = R.ThrustRegulator._regulate


def _regulate(self, t, quad_state, roll, roll_rate, traj, surface, f_p_now, disturbance):  # noqa: ANN001
    # the model's f_p(0) is at t + thrust_lead - DELAY: run the original with the lead reduced, then
    # report the command with the undelayed f_p_now (the command's time is unchanged)
    shifted = R.ThrustRegulator.__new__(R.ThrustRegulator)
    for k, v in vars(self).items():
        object.__setattr__(shifted, k, v)
    object.__setattr__(shifted, "thrust_lead", self.thrust_lead - DELAY)
    cmd = _original(shifted, t, quad_state, roll, roll_rate, traj, surface, f_p_now, disturbance)
    return self._out(cmd.status, cmd.reason, f_p_now, cmd.horizon, cmd.f_o, cmd.schedule)


if __name__ == "__main__":
    R.ThrustRegulator._regulate = _regulate
    main(sys.argv[1:])
