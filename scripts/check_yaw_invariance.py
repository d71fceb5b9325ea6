"""Yaw invariance of the runtime: a whole problem rotated about z gives the rotated query and plan.

Usage::

    python scripts/check_yaw_invariance.py [--problems 100] [--seed 0]

Each problem is near the paper's approach (quadrotor about 3 m behind and 0.8-1 m above a 55-75 deg
surface at 1.2 m moving at 1.5-3 m/s, with tracking errors), every second one with the normal tilted
by 0.5 deg of noise; it is solved at the canonical heading and again with the quadrotor state,
surface position, velocity and normal turned by a random yaw (deterministic planner, no time
budget).  Prints the largest difference between the rotated canonical result and the rotated
problem's result: ``Library.query`` states, and the plan (status, k, T_f, and p, v, a at 101 times
over the trajectory), against the issue's bound of 1e-6 m.  ``tests/test_heading.py`` asserts the
same on 60 problems.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from lodwlib import Library, Planner, PlannerSettings, SurfacePrediction, surface_normal
from lodwlib.dynamics import rotate_states, yaw_matrix

NORMAL_JITTER = math.radians(0.5)


def problem(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    phi = math.radians(rng.uniform(55.0, 75.0))
    p_s = np.array([rng.normal(0, 0.1), rng.normal(0, 0.1), 1.2])
    v_s = np.array([rng.normal(0, 0.05), rng.uniform(1.5, 3.0), rng.normal(0, 0.05)])
    x = np.zeros(9)
    x[0:3] = p_s + [rng.normal(0, 0.1), -3.0, rng.uniform(0.8, 1.0)]
    x[3:6] = v_s + rng.normal(0, 0.1, 3)
    x[6:9] = rng.normal(0, 0.3, 3)
    return x, p_s, v_s, surface_normal(phi)


def tilted(n: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    m = n + rng.normal(0.0, NORMAL_JITTER, 3)
    m /= np.linalg.norm(m)
    return m if m[2] >= 0.0 else n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    lib = Library.open()
    exact = PlannerSettings(time_budget=None)
    worst_query = worst_plan = 0.0
    mismatched = 0
    for i in range(args.problems):
        x, p_s, v_s, n = problem(rng)
        if i % 2:
            n = tilted(n, rng)
        R = yaw_matrix(float(rng.uniform(-math.pi, math.pi)))
        qa = lib.lookup(p_s, v_s, normal=n).states
        qb = lib.lookup(R @ p_s, R @ v_s, normal=R @ n).states
        worst_query = max(worst_query, float(np.abs(rotate_states(qa, R) - qb).max()))
        a = Planner(lib, settings=exact).step(0.0, x, SurfacePrediction(0.0, p_s, v_s, normal=n))
        b = Planner(lib, settings=exact).step(0.0, rotate_states(x, R),
                                             SurfacePrediction(0.0, R @ p_s, R @ v_s, normal=R @ n))
        if a.status != b.status or a.k != b.k or (a.trajectory is None) != (b.trajectory is None):
            mismatched += 1
            continue
        if a.trajectory is None:
            continue
        t = np.linspace(a.time, a.end_time, 101)
        sa, sb = a.trajectory.sample(t), b.trajectory.sample(t)
        dev = max(float(np.abs(y - xa @ R.T).max()) for xa, y in zip(sa[:3], sb[:3], strict=True))
        worst_plan = max(worst_plan, dev, abs(a.T_f - b.T_f))
    print(f"{args.problems} problems at random yaws (half with 0.5 deg normal noise), seed {args.seed}:")
    print(f"  Library.query states: largest difference {worst_query:.2e}")
    print(f"  Planner.step: {mismatched} with another status or k; largest difference of T_f and of p, v, a "
          f"{worst_plan:.2e}  (bound 1e-6)")


if __name__ == "__main__":
    main()
