"""Seeded random cover-rate cases, from near-certain to near-impossible (test helper).

Used by ``tests/test_cover.py`` and ``scripts/bench_cover.py``.  Each case is a
start state, a target, a duration, limits and an uncertainty.  Start states are
taken on ruckig trajectories towards the target, at a random time before the
end, which spreads cover rates over [0, 1].  Kinds:

* ``free``: default limits, heights well above the ground;
* ``velocity``: a velocity bound just above the speeds involved, so that it binds;
* ``ground``: a low surface and a ground clearance the chain's dip can touch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import lodwlib
from lodwlib import _ruckig


@dataclass(frozen=True)
class Case:
    kind: str
    x0: np.ndarray
    target: np.ndarray
    T: float
    limits: lodwlib.VehicleLimits
    uncertainty: lodwlib.Uncertainty


def make_cases(n: int, seed: int = 2026) -> list[Case]:
    rng = np.random.default_rng(seed)
    kinds = ["free", "velocity", "ground"]
    out: list[Case] = []
    while len(out) < n:
        kind = kinds[len(out) % 3]
        T = float(rng.uniform(0.3, 0.7))
        phi = float(rng.uniform(0.0, math.radians(80)))
        height = float(rng.uniform(0.9, 2.0)) if kind != "ground" else float(rng.uniform(0.35, 0.6))
        v_s = np.array([0.0, rng.uniform(-1.0, 3.0), 0.0])
        scale = float(rng.uniform(0.3, 2.0))
        base = lodwlib.Uncertainty()
        unc = lodwlib.Uncertainty(
            tuple(np.asarray(base.target_position_std) * scale),
            tuple(np.asarray(base.target_velocity_std) * scale),
            tuple(np.asarray(base.tracking_std) * scale),
            cross_term=bool(rng.random() < 0.3),
        )
        target = lodwlib.terminal_state([0.0, 0.0, height], v_s, phi)
        limits = lodwlib.VehicleLimits()
        if kind == "ground":
            limits = limits.replace(ground_clearance=float(rng.uniform(0.0, 0.1)))
        hover = np.zeros(9)
        dz = rng.uniform(-0.2, 1.0) if kind != "ground" else rng.uniform(-0.3, 0.4)
        hover[0:3] = target[0:3] + [0.0, -rng.uniform(0.5, 3.0), dz]
        hover[3:6] = v_s
        if hover[2] < limits.min_height:
            continue
        fast = _ruckig.plan(hover, target, limits)
        if fast is None:
            continue
        traj = _ruckig.plan(hover, target, limits, fast.duration * rng.uniform(1.0, 2.0))
        if traj is None or traj.duration < T:
            continue
        p, v, a = traj.at_time(traj.duration - T)
        x0 = np.array(p + v + a)
        x0[0:6] += rng.normal(0.0, 0.05, 6) * scale
        if kind == "velocity":
            speeds = np.abs(np.concatenate([x0[3:6], target[3:6]]).reshape(2, 3)).max(axis=0)
            limits = limits.replace(max_velocity=tuple(speeds + rng.uniform(0.1, 0.4, 3)))
            if not np.all(np.abs(x0[3:6]) < np.asarray(limits.max_velocity)):
                continue
        out.append(Case(kind, x0, target, T, limits, unc))
    return out
