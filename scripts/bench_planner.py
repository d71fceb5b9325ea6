"""Planner benchmark: Planner.step (OW and TE) in the paper's 30 Hz approach, and the thrust solve.

Usage::

    python scripts/bench_planner.py            # >= 10^4 steps per method, 2000 thrust solves
    python scripts/bench_planner.py --quick

The scenario is the paper's simulation (Section V): a 70 degree window at 1.2 m on a car at 3 m/s
along +Y, detections with uniform noise of +-0.1 m (y, z) and velocity fluctuations of +-0.3 / +-0.1
m/s (y, z); the quadrotor starts in following mode 2.5-4 m behind and 0.3-1.2 m above the window and
tracks its plan with Gaussian errors (0.03 m, 0.05 m/s, 0.3 m/s^2).  Every episode is replanned at
30 Hz until the attitude stage or 6 s.  Prints, from one run: p50/p99/max of ``Planner.step`` (warm
steps; the first, cold step of each episode separately), ruckig calls per step, the share of each
status, p50/p99 of ``ThrustRegulator.command`` in the attitude stages of those episodes, and
p50/p99 of ``solve_switching_times`` on random problems, beside one 3-DoF ruckig calculation timed in
the same run.  Goals: step p50 <= 2 ms, p99 <= 5 ms; thrust solve p99 <= 1 ms.

The first figures are of the ruckig family (``PlannerSettings(family="ruckig")``, the default until
issue 12).  The polynomial family, the default: the same approaches (their own seed), OW and TE
(minimum-jerk quintic segments; ``ruckig calls`` counts quintic solves there), with the same
figures.

The jitter case (ruckig family): the same OW approaches with the surface given by its normal, once exact and once
tilted every step by 0.5 deg of Gaussian noise (the detector's), at a random heading; it prints the
warm-step p50/p99 of both, their ratio (goal p99 ratio <= 1.5) and the library lookups (cache misses)
per episode.
"""

from __future__ import annotations

import argparse
import collections
import math
import time

import numpy as np
from _bench import ruckig_reference_us
from bench_thrust import problem

from lodwlib import GRAVITY, Library, ThrustRegulator, solve_switching_times
from lodwlib.dynamics import rotate_states, surface_normal, yaw_matrix
from lodwlib.planner import Planner, PlannerSettings, SurfacePrediction

RATE = 30.0
INCLINATION = math.radians(70.0)
#: Standard deviation of the detector's normal noise (rad) in the jitter case.
NORMAL_JITTER = math.radians(0.5)


def tilted(n: np.ndarray, rng: np.random.Generator, sigma: float) -> np.ndarray:
    """``n`` tilted by an angle ~ N(0, sigma) about a random axis perpendicular to it."""
    axis = np.cross(n, rng.normal(size=3))
    axis /= np.linalg.norm(axis)
    ang = rng.normal(0.0, sigma)
    m = n * math.cos(ang) + np.cross(axis, n) * math.sin(ang)
    return m / np.linalg.norm(m)


def episode(planner: Planner, rng: np.random.Generator, regulator: ThrustRegulator | None,
            max_time: float = 6.0, jitter: float | None = None) -> tuple[list, list, list, list, list]:
    """One approach; returns (warm step times, cold step time, ruckig calls, statuses, regulator times).

    In the attitude stage the regulator is called every cycle until the rendezvous (``None``: not).
    ``jitter`` (rad): give the surface by its normal, at a random heading, tilted by this much noise
    every step (``0``: the exact normal); ``None``: by its inclination, canonical heading.
    """
    planner.reset()
    p_car = np.array([0.0, 0.0, 1.2])
    v_car = np.array([0.0, 3.0, 0.0])
    x = np.zeros(9)
    x[0:3] = p_car + [0.0, -rng.uniform(2.5, 4.0), rng.uniform(0.3, 1.2)]
    x[3:6] = v_car
    rot = yaw_matrix(rng.uniform(-math.pi, math.pi)) if jitter is not None else np.eye(3)
    if jitter is not None:
        p_car, v_car, x = rot @ p_car, rot @ v_car, rotate_states(x, rot)
    normal = rot @ surface_normal(INCLINATION)
    warm, cold, calls, statuses, reg = [], [], [], [], []
    t = 0.0
    noise = [0.03] * 3 + [0.05] * 3 + [0.3] * 3
    while t < max_time:
        v_meas = v_car + rot @ [0.0, rng.uniform(-0.3, 0.3), rng.uniform(-0.1, 0.1)]
        p_meas = p_car + v_car * t + rot @ [0.0, rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1)]
        if jitter is None:
            surf = SurfacePrediction(t, p_meas, v_meas, INCLINATION)
        else:
            surf = SurfacePrediction(t, p_meas, v_meas, normal=tilted(normal, rng, jitter) if jitter else normal)
        t0 = time.perf_counter()
        res = planner.step(t, x, surf)
        dt = time.perf_counter() - t0
        (cold if not warm and not cold else warm).append(dt)
        calls.append(res.ruckig_calls)
        statuses.append(str(res.status))
        if res.trajectory is None:
            break
        if res.status == "attitude_stage":
            while regulator is not None and t < res.end_time:
                a = res.trajectory.sample(t)[2]
                roll = math.atan2(-a[1], a[2] + GRAVITY) + rng.normal(0.0, 0.02)
                t0 = time.perf_counter()
                regulator.command(t, x, roll, None, res, surf)
                reg.append(time.perf_counter() - t0)
                t += 1.0 / RATE
                x = res.trajectory.state_at(t) + rng.normal(0.0, noise)
            break
        t += 1.0 / RATE
        x = res.trajectory.state_at(t) + rng.normal(0.0, noise)
    return warm, cold, calls, statuses, reg


def pct(a: list, q: float) -> float:
    return float(np.percentile(a, q)) * 1e3


def report(label: str, planner: Planner, rng: np.random.Generator, regulator: ThrustRegulator | None,
           reg_times: list, steps: int, ruck: float) -> None:
    """Episodes until ``steps`` warm steps; prints the step times, the calls and the status share."""
    warm, cold, calls, statuses = [], [], [], []
    episodes = 0
    while len(warm) < steps:
        w, c, n, s, r = episode(planner, rng, regulator)
        warm += w
        cold += c
        calls += n
        statuses += s
        reg_times += r
        episodes += 1
    share = collections.Counter(statuses)
    print(f"{label}: {len(warm)} warm steps in {episodes} episodes: p50 {pct(warm, 50):.2f} ms "
          f"({pct(warm, 50) / ruck:.0f}x ruckig), p99 {pct(warm, 99):.2f} ms, max {pct(warm, 100):.2f} ms "
          f"(goals p50 <= 2, p99 <= 5)")
    print(f"    cold first steps: p50 {pct(cold, 50):.2f} ms, p99 {pct(cold, 99):.2f} ms; ruckig calls per step "
          f"mean {np.mean(calls):.1f}, p99 {np.percentile(calls, 99):.0f}")
    print("    status share: " + ", ".join(f"{k} {v / len(statuses):.1%}" for k, v in share.most_common()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10000, help="warm steps per method (at least)")
    ap.add_argument("--thrust", type=int, default=2000)
    ap.add_argument("--jitter-steps", type=int, default=5000, help="warm steps per jitter case (at least)")
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    if a.quick:
        a.steps, a.thrust, a.jitter_steps = 1000, 200, 1000
    lib = Library.open()
    rng = np.random.default_rng(7)
    # time_budget=None: the timing is of the full FindTime, not cut short by the wall-clock budget
    settings = PlannerSettings(time_budget=None, family="ruckig")
    ruck = ruckig_reference_us() * 1e-3  # ms
    print(f"# bench_planner ({a.steps} warm steps per method, {a.thrust} thrust solves)")
    print(f"one 3-DoF ruckig calculation (same run): median {ruck * 1e3:.1f} us")
    regulator = ThrustRegulator(1.0, -0.3 * GRAVITY, 0.3 * GRAVITY, scan=lib.spec.scan)
    reg_times: list = []
    for method in ("ow", "te"):
        report(f"{method.upper()}, ruckig family", Planner(lib, method=method, settings=settings), rng, regulator,
               reg_times, a.steps, ruck)
    print(f"ThrustRegulator.command in the attitude stages above ({len(reg_times)} cycles): p50 "
          f"{pct(reg_times, 50):.2f} ms, p99 {pct(reg_times, 99):.2f} ms")
    poly = PlannerSettings(time_budget=None, family="polynomial")
    poly_rng = np.random.default_rng(8)
    for method in ("ow", "te"):
        report(f"{method.upper()}, polynomial family (the default)", Planner(lib, method=method, settings=poly),
               poly_rng, None, [],
               a.steps, ruck)
    # the jitter case: the same approaches (one seed per episode), the surface given by its normal, exact
    # and noisy; the two planners alternate episode by episode so that the machine's load hits both alike
    cases = {"exact normal": 0.0, "0.5 deg jitter": NORMAL_JITTER}
    planners = {label: Planner(lib, settings=settings) for label in cases}
    jit: dict[str, list] = {label: [] for label in cases}
    episodes = 0
    while min(len(w) for w in jit.values()) < a.jitter_steps:
        for label, sigma in cases.items():
            jit[label] += episode(planners[label], np.random.default_rng(1000 + episodes), None, jitter=sigma)[0]
        episodes += 1
    for label, warm in jit.items():
        print(f"OW (ruckig family), {label}, random heading: {len(warm)} warm steps in {episodes} episodes: p50 "
              f"{pct(warm, 50):.2f} ms, p99 {pct(warm, 99):.2f} ms; library lookups {planners[label].cache_misses} "
              f"({planners[label].cache_misses / episodes:.1f} per episode)")
    a50 = pct(jit["0.5 deg jitter"], 50) / pct(jit["exact normal"], 50)
    a99 = pct(jit["0.5 deg jitter"], 99) / pct(jit["exact normal"], 99)
    print(f"    jitter / exact: p50 ratio {a50:.2f}, p99 ratio {a99:.2f} (goal p99 ratio <= 1.5)")
    times = []
    for _ in range(a.thrust):
        p = problem(rng)
        t0 = time.perf_counter()
        solve_switching_times(**p)
        times.append(time.perf_counter() - t0)
    print(f"solve_switching_times over {a.thrust} problems: p50 {pct(times, 50):.2f} ms, p99 {pct(times, 99):.2f} ms "
          f"(goal p99 <= 1 ms)")


if __name__ == "__main__":
    main()
