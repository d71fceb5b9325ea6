"""Scratch: TR predicting with the plan's own roll over the plan's remaining time (not the paper's
linear roll and ``T_F``), solved by bounded least squares with a small effort penalty.

    JOBS=1 python scripts/scratch/plan_roll_regulator.py sagittal 300 0 ow+tr te+tr

Replaces ``ThrustRegulator._regulate`` in this process (hence ``JOBS=1``).  ``RHO`` (default 1e-3,
times ``1/m^2``) weighs the effort ``int f_o^2``; ``NPIECES`` (16) pieces of constant ``f_o``.
Result (docs/simulation.md): sagittal OW+TR 286/300, TE+TR 234/300; RotorPy OW+TR 48/50.
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np
from scipy.optimize import lsq_linear

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from paired import main  # noqa: E402

import lodwlib.regulator as R  # noqa: E402
from lodwlib.constants import GRAVITY  # noqa: E402
from lodwlib.dynamics import terminal_state_unchecked  # noqa: E402

RHO = float(os.environ.get("RHO", "1e-3"))
N = int(os.environ.get("NPIECES", "16"))
XG, WG = np.polynomial.legendre.leggauss(6)


def _regulate(self, t, quad_state, roll, roll_rate, traj, surface, f_p_now, disturbance):  # noqa: ANN001
    x = np.asarray(quad_state, float)
    d = np.zeros(3) if disturbance is None else np.asarray(disturbance, float)
    phi_s = float(surface.inclination)
    T = float(traj.end_time) - t
    if T <= self.min_horizon:
        return self._out(R.RegulatorStatus.NO_HORIZON, "short", f_p_now, T)
    p_s, v_s = surface.state_at(t + T)
    xt = terminal_state_unchecked(np.asarray(p_s), np.asarray(v_s), phi_s, self.scan)
    m = self.mass
    e = np.linspace(0, T, N + 1)
    s = 0.5 * (e[:-1] + e[1:])[:, None] + 0.5 * np.diff(e)[:, None] * XG[None, :]
    w = 0.5 * np.diff(e)[:, None] * WG[None, :]
    a = traj.sample(t + s.reshape(-1))[2].reshape(N, XG.size, 3)
    phi = np.arctan2(-a[..., 1], a[..., 2] + GRAVITY)
    fp = self.planned_thrust(traj, t + self.thrust_lead + s.reshape(-1)).reshape(N, XG.size)
    by, bz = -np.sin(phi) / m, np.cos(phi) / m
    rem = T - s
    G = np.stack([(w * rem * by).sum(1), (w * by).sum(1), (w * rem * bz).sum(1), (w * bz).sum(1)])
    ay, az = fp * by + d[1], fp * bz - GRAVITY + d[2]
    free = np.array([x[1] + x[4] * T + (w * rem * ay).sum(), x[4] + (w * ay).sum(),
                     x[2] + x[5] * T + (w * rem * az).sum(), x[5] + (w * az).sum()])
    c = free - np.array([xt[1], xt[4], xt[2], xt[5]])
    lo, hi = max(self.f_low, -fp.min()), min(self.f_high, self.max_thrust - fp.max())
    if hi - lo <= R.BOUNDS_TOL:
        return self._out(R.RegulatorStatus.BOUNDS_EMPTY, "", f_p_now, T)
    sw = np.sqrt(np.asarray(self.weights))
    A = np.vstack([sw[:, None] * G, math.sqrt(RHO / m**2 * T / N) * np.eye(N)])
    u = lsq_linear(A, np.concatenate([-sw * c, np.zeros(N)]), bounds=(lo, hi), method="bvls").x
    p = min(self.control_period, T)
    f_o = float((u * (np.clip(e[1:], 0, p) - np.clip(e[:-1], 0, p))).sum() / p)
    return self._out(R.RegulatorStatus.REGULATED, "", f_p_now, T, f_o, None)


if __name__ == "__main__":
    R.ThrustRegulator._regulate = _regulate
    main(sys.argv[1:])
