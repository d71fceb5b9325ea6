"""Thrust solver benchmark: lodwlib's solve_switching_times against a reference in the paper's style.

Usage::

    python scripts/bench_thrust.py            # 40 problems for the comparison, 2000 for the timing
    python scripts/bench_thrust.py --quick

The reference optimises the 4 switching times with SLSQP, the cost evaluated by numerical integration
of the transformed dynamics (scipy solve_ivp), from the paper's initial guess (evenly spaced switches),
as Section IV describes.  Prints, from one run: median and p99 time of each, their ratio (goal >= 20x),
and how often lodwlib's cost is worse (goal: never), how many timed solutions are not certified
(``ThrustSchedule.certified``), beside one 3-DoF ruckig calculation.

The timing also re-solves each timed problem one control period (1/30 s) later, as the receding-horizon
regulator does: the state propagated under the schedule plus noise, ``phi0`` advanced, the same terminal
time and target, warm-started from the shifted switches; its cost is checked against a cold solve.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _bench import ruckig_reference_us
from scipy.integrate import solve_ivp
from scipy.optimize import minimize

from lodwlib.thrust import ThrustSchedule, free_terminal, solve_switching_times, terminal_transformed_state

#: Control period of the regulator (s), and the noise on the re-measured transformed state.
PERIOD = 1.0 / 30.0
STATE_NOISE = 2e-3


def problem(rng: np.random.Generator) -> dict:
    m = rng.uniform(0.5, 2.0)
    T = rng.uniform(0.05, 0.4)
    x0 = rng.normal(0, 1, 4)
    return dict(x0=x0, x_target=free_terminal(x0, T) + rng.normal(0, 0.05, 4), phi0=rng.uniform(-0.3, 1.0),
                omega=rng.uniform(-1.0, 8.0), horizon=T, mass=m, f_low=-rng.uniform(1, 8), f_high=rng.uniform(1, 8),
                weights=rng.uniform(0.5, 2.0, 4))


def next_cycle(p: dict, s: ThrustSchedule, rng: np.random.Generator) -> tuple[dict, np.ndarray]:
    """The problem one control period later, and the switches of ``s`` in its time frame."""
    dt = min(PERIOD, p["horizon"] / 4)
    x1 = terminal_transformed_state(p["x0"], np.minimum(s.switch_times, dt), p["phi0"], p["omega"], dt, p["mass"],
                                    p["f_low"], p["f_high"])
    q = dict(p, x0=x1 + rng.normal(0, STATE_NOISE, 4), phi0=p["phi0"] + p["omega"] * dt, horizon=p["horizon"] - dt)
    return q, s.switch_times - dt


def reference(p: dict) -> tuple[np.ndarray, float]:
    """Paper-style: SLSQP over switching times, the terminal state by numerical integration."""
    T, m = p["horizon"], p["mass"]

    def terminal(times: np.ndarray) -> np.ndarray:
        edges = np.concatenate([[0.0], np.clip(np.sort(times), 0.0, T), [T]])
        x = np.array(p["x0"], dtype=float)
        for j in range(edges.size - 1):
            if edges[j + 1] <= edges[j]:
                continue
            f = p["f_high"] if j % 2 == 1 else p["f_low"]

            def rhs(t, X, f=f):
                ph = p["phi0"] + p["omega"] * t
                return [X[1], -f * np.sin(ph) / m, X[3], f * np.cos(ph) / m]

            x = solve_ivp(rhs, (edges[j], edges[j + 1]), x, rtol=1e-8, atol=1e-11).y[:, -1]
        return x

    def cost(times: np.ndarray) -> float:
        r = terminal(times) - p["x_target"]
        return float(r @ (p["weights"] * r))

    cons = [{"type": "ineq", "fun": lambda t, i=i: t[i + 1] - t[i]} for i in range(3)]
    sol = minimize(cost, T * np.array([0.2, 0.4, 0.6, 0.8]), method="SLSQP", bounds=[(0.0, T)] * 4,
                   constraints=cons, options={"ftol": 1e-12, "maxiter": 200})
    return np.sort(sol.x), cost(sol.x)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--compare", type=int, default=40)
    ap.add_argument("--timing", type=int, default=2000)
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    if a.quick:
        a.compare, a.timing = 10, 200
    rng = np.random.default_rng(42)
    ours_t, ref_t, worse, better = [], [], 0, 0
    for _ in range(a.compare):
        p = problem(rng)
        t0 = time.perf_counter()
        s = solve_switching_times(**p)
        ours_t.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        _, rc = reference(p)
        ref_t.append(time.perf_counter() - t0)
        if s.cost > rc * (1 + 1e-6) + 1e-20:
            worse += 1
        elif s.cost < rc * (1 - 1e-6) - 1e-20:
            better += 1
    times, warm_times, warm_worse, uncertified = [], [], 0, 0
    for _ in range(a.timing):
        p = problem(rng)
        t0 = time.perf_counter()
        s = solve_switching_times(**p)
        times.append(time.perf_counter() - t0)
        uncertified += not s.certified
        q, shifted = next_cycle(p, s, rng)
        t0 = time.perf_counter()
        w = solve_switching_times(**q, warm_start=shifted)
        warm_times.append(time.perf_counter() - t0)
        warm_worse += w.cost > solve_switching_times(**q).cost * (1 + 1e-6) + 1e-20
    ruck = ruckig_reference_us()
    ms = 1e3
    print(f"# bench_thrust: {a.compare} problems compared, {a.timing} timed")
    print(f"reference (SLSQP + solve_ivp): median {np.median(ref_t) * ms:.1f} ms, "
          f"p99 {np.percentile(ref_t, 99) * ms:.1f} ms")
    print(f"lodwlib (same problems):       median {np.median(ours_t) * ms:.2f} ms; time ratio (median) "
          f"{np.median(ref_t) / np.median(ours_t):.1f}x (goal >= 20x)")
    print(f"cost: lodwlib worse in {worse}, better in {better}, equal (1e-6) in {a.compare - worse - better} "
          f"of {a.compare} (goal: never worse)")
    print(f"lodwlib over {a.timing} problems, cold: p50 {np.median(times) * ms:.2f} ms, p99 "
          f"{np.percentile(times, 99) * ms:.2f} ms (goal p99 <= 1 ms); not certified: {uncertified}")
    print(f"lodwlib warm-started, next control cycle: p50 {np.median(warm_times) * ms:.2f} ms, p99 "
          f"{np.percentile(warm_times, 99) * ms:.2f} ms; cost worse than a cold solve in {warm_worse} of {a.timing}")
    print(f"one 3-DoF ruckig calculation (same run): median {ruck:.1f} us")


if __name__ == "__main__":
    main()
