"""Shared pieces of the benchmark scripts (not a module of lodwlib)."""

from __future__ import annotations

import time

import numpy as np

from lodwlib import VehicleLimits, _ruckig, terminal_state


def ruckig_reference_us(n: int = 2000) -> float:
    """Median time (us) of one 3-DoF ruckig calculation: hover to the 70 degree perching state."""
    lim = VehicleLimits()
    x0 = np.zeros(9)
    xt = terminal_state([0.0, 2.0, 1.2], [0.0, 3.0, 0.0], 1.2)
    rt = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        _ruckig.plan(x0, xt, lim)
        rt[i] = time.perf_counter() - t0
    return float(np.median(rt)) * 1e6
