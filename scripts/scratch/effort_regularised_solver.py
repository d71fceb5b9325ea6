"""Scratch: the paper's switching-time solver replaced by a bounded least-squares ``f_o`` on
``NPIECES`` (24) constant pieces with a small effort penalty (``RHO``, 1e-3, times ``1/m^2``), same
linear roll model and ``T_F`` as the paper.

    JOBS=1 python scripts/scratch/effort_regularised_solver.py sagittal 300 0 ow+tr

Replaces ``lodwlib.regulator.solve_switching_times`` in this process (hence ``JOBS=1``).  Result
(docs/thrust-notes.md): sagittal OW+TR 286/300 (bang-bang 285/300), RotorPy 45/50 (46/50).
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from paired import main  # noqa: E402

import lodwlib.regulator as R  # noqa: E402

RHO = float(os.environ.get("RHO", "1e-3"))
N = int(os.environ.get("NPIECES", "24"))


@dataclass
class PiecewiseSchedule:
    """The part of :class:`~lodwlib.thrust.ThrustSchedule` the regulator uses."""

    edges: np.ndarray
    u: np.ndarray
    cost: float
    terminal: np.ndarray
    horizon: float

    def average(self, t0: float, t1: float) -> float:
        if t1 <= t0:
            return float(self.u[0])
        lo, hi = np.clip(self.edges[:-1], t0, t1), np.clip(self.edges[1:], t0, t1)
        return float((self.u * (hi - lo)).sum() / (t1 - t0))


def solve(x0, xt, phi0, omega, T, m, lo, hi, weights=(1, 1, 1, 1)):  # noqa: ANN001
    e = np.linspace(0, T, N + 1)
    xg, wg = np.polynomial.legendre.leggauss(6)
    G = np.zeros((4, N))
    for j in range(N):
        a, b = e[j], e[j + 1]
        s = 0.5 * (a + b) + 0.5 * (b - a) * xg
        w = 0.5 * (b - a) * wg
        by, bz = -np.sin(phi0 + omega * s) / m, np.cos(phi0 + omega * s) / m
        G[:, j] = [w @ ((T - s) * by), w @ by, w @ ((T - s) * bz), w @ bz]
    free = np.array([x0[0] + x0[1] * T, x0[1], x0[2] + x0[3] * T, x0[3]])
    sw = np.sqrt(np.asarray(weights, float))
    A = np.vstack([sw[:, None] * G, math.sqrt(RHO / m**2 * T / N) * np.eye(N)])
    u = lsq_linear(A, np.concatenate([-sw * (free - xt), np.zeros(N)]), bounds=(lo, hi), method="bvls").x
    terminal = free + G @ u
    return PiecewiseSchedule(e, u, float(np.asarray(weights) @ (terminal - xt) ** 2), terminal, T)


if __name__ == "__main__":
    R.solve_switching_times = solve
    main(sys.argv[1:])
