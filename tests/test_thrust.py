"""Thrust regulation solver: closed-form terminal state, global optimality, schedule helpers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import lsq_linear

from lodwlib import InvalidInputError
from lodwlib.thrust import (
    GAP_RTOL,
    SwitchingProblem,
    ThrustSchedule,
    duality_gap,
    free_terminal,
    kernel_integrals,
    solve_switching_times,
    terminal_transformed_state,
)

#: Relative optimality tolerance of the issue, and the floor below which two costs are both zero (rounding).
REL_TOL = 1e-6
ZERO_COST = 1e-20
#: Intervals of the discretised reference problem.
REF_INTERVALS = 400
#: Control period of the receding-horizon regulator (s), and the noise on the re-measured state.
PERIOD = 1.0 / 30.0
STATE_NOISE = 2e-3


def _problem(rng: np.random.Generator) -> dict:
    m = rng.uniform(0.5, 2.0)
    T = rng.uniform(0.05, 0.4)
    x0 = rng.normal(0, 1, 4)
    return dict(x0=x0, x_target=free_terminal(x0, T) + rng.normal(0, 0.05, 4), phi0=rng.uniform(-0.3, 1.0),
                omega=rng.uniform(-1.0, 8.0), horizon=T, mass=m, f_low=-rng.uniform(1, 8), f_high=rng.uniform(1, 8),
                weights=rng.uniform(0.5, 2.0, 4))


def _reference_cost(p: dict) -> float:
    """The convex problem discretised on REF_INTERVALS intervals, by scipy's bounded least squares."""
    e = np.linspace(0.0, p["horizon"], REF_INTERVALS + 1)
    G = kernel_integrals(e[:-1], e[1:], p["phi0"], p["omega"], p["horizon"], p["mass"]).T
    sw = np.sqrt(p["weights"])
    rhs = p["x_target"] - free_terminal(p["x0"], p["horizon"])
    res = lsq_linear(sw[:, None] * G, sw * rhs, bounds=(p["f_low"], p["f_high"]), tol=1e-14, lsmr_tol="auto",
                     max_iter=5000)
    r = G @ res.x - rhs
    return float(r @ (p["weights"] * r))


def _integrate(p: dict, times: np.ndarray) -> np.ndarray:
    """Piecewise solve_ivp of the transformed dynamics under the bang-bang schedule."""
    T, m = p["horizon"], p["mass"]
    edges = np.concatenate([[0.0], times, [T]])
    x = np.array(p["x0"], dtype=float)
    for j in range(edges.size - 1):
        f = p["f_high"] if j % 2 == 1 else p["f_low"]
        if edges[j + 1] <= edges[j]:
            continue

        def rhs(t, X, f=f):
            ph = p["phi0"] + p["omega"] * t
            return [X[1], -f * np.sin(ph) / m, X[3], f * np.cos(ph) / m]

        x = solve_ivp(rhs, (edges[j], edges[j + 1]), x, rtol=1e-10, atol=1e-13).y[:, -1]
    return x


def test_kernel_closed_form_against_quadrature() -> None:
    rng = np.random.default_rng(1)
    for omega in (0.0, 1e-9, 1e-4, 0.3, 7.0, -5.0):
        a = rng.uniform(0, 0.3, 20)
        b = a + rng.uniform(0, 0.2, 20)
        T, m, phi0 = 0.6, 1.3, 0.4
        got = kernel_integrals(a, b, phi0, omega, T, m)
        nodes, wts = np.polynomial.legendre.leggauss(30)
        tau = 0.5 * (a + b)[:, None] + 0.5 * (b - a)[:, None] * nodes
        w = 0.5 * (b - a)[:, None] * wts
        ph = phi0 + omega * tau
        want = np.stack([-(w * (T - tau) * np.sin(ph)).sum(1), -(w * np.sin(ph)).sum(1),
                         (w * (T - tau) * np.cos(ph)).sum(1), (w * np.cos(ph)).sum(1)], 1) / m
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)


def test_global_optimality_and_terminal(full) -> None:
    """Cost <= the discretised convex optimum (+1e-6 relative); .terminal equals solve_ivp of the schedule."""
    rng = np.random.default_rng(0)
    n = 200 if full else 30
    zero_cost = 0
    for _ in range(n):
        p = _problem(rng)
        sch = solve_switching_times(**p)
        ref = _reference_cost(p)
        zero_cost += ref < ZERO_COST
        assert sch.cost <= ref * (1 + REL_TOL) + ZERO_COST, (sch.cost, ref, sch.switch_times)
        # certified, with a bound of the excess cost that the reference (>= min J) respects
        assert sch.certified and 0.0 <= sch.gap <= sch.cost
        assert sch.gap <= GAP_RTOL / (1 - GAP_RTOL) * sch.cost or sch.cost < ZERO_COST
        assert sch.cost - sch.gap <= ref * (1 + 1e-9) + ZERO_COST
        assert np.all(np.diff(sch.switch_times) >= 0) and sch.switch_times[0] >= 0
        assert sch.switch_times[-1] <= p["horizon"] and sch.switch_times.size == 4
        np.testing.assert_allclose(sch.terminal, _integrate(p, sch.switch_times), rtol=0, atol=1e-6)
    assert zero_cost > 0  # the generator does produce exactly reachable targets (the non-unique case)


def _next_cycle(p: dict, sch: ThrustSchedule, rng: np.random.Generator) -> tuple[dict, np.ndarray]:
    """The problem one control period later (same terminal time and target), and the shifted schedule.

    The state is propagated under ``sch`` and perturbed; ``phi0`` advances by ``omega`` times the period.
    """
    dt = min(PERIOD, p["horizon"] / 4)
    x1 = terminal_transformed_state(p["x0"], np.minimum(sch.switch_times, dt), p["phi0"], p["omega"], dt, p["mass"],
                                    p["f_low"], p["f_high"])
    q = dict(p, x0=x1 + rng.normal(0, STATE_NOISE, 4), phi0=p["phi0"] + p["omega"] * dt, horizon=p["horizon"] - dt)
    return q, sch.switch_times - dt


def test_warm_start_globally_optimal(full) -> None:
    """Warm-started from the previous cycle's (shifted) switches, or from a poor guess: still the global optimum."""
    rng = np.random.default_rng(2)
    n = 100 if full else 15
    for _ in range(n):
        p = _problem(rng)
        q, shifted = _next_cycle(p, solve_switching_times(**p), rng)
        ref = _reference_cost(q)
        for warm in (shifted, rng.uniform(-0.1, 0.5, 4)):
            sch = solve_switching_times(**q, warm_start=warm)
            assert sch.cost <= ref * (1 + REL_TOL) + ZERO_COST, (sch.cost, ref, warm)
            assert np.all(np.diff(sch.switch_times) >= 0) and 0 <= sch.switch_times[0]
            assert sch.switch_times[-1] <= q["horizon"]
            np.testing.assert_allclose(sch.terminal, _integrate(q, sch.switch_times), rtol=0, atol=1e-6)


def test_duality_gap_certifies_the_optimum_only() -> None:
    """The gap is ~0 at the solution; at a perturbed schedule it is positive and bounds the excess cost."""
    rng = np.random.default_rng(4)
    checked = 0
    while checked < 20:
        p = _problem(rng)
        sch = solve_switching_times(**p)
        if sch.cost < 1e-12:  # exactly reachable: certified by its zero cost instead
            continue
        pr = SwitchingProblem(p["x0"], p["x_target"], p["phi0"], p["omega"], p["horizon"], p["mass"], p["f_low"],
                      p["f_high"], p["weights"])
        gap, _ = duality_gap(pr, list(sch.terminal - p["x_target"]))
        assert 2 * gap <= GAP_RTOL * sch.cost
        moved = np.sort(np.clip(sch.switch_times + rng.normal(0, 0.05 * p["horizon"], 4), 0, p["horizon"]))
        r = pr.residual(list(moved))
        cost = pr.cost(r)
        if cost <= sch.cost * (1 + 1e-6):  # the perturbation missed (e.g. only switches at the horizon)
            continue
        checked += 1
        gap, _ = duality_gap(pr, r)
        assert cost - sch.cost <= 2 * gap * (1 + 1e-9)  # weak duality
        assert 2 * gap > GAP_RTOL * cost  # rejected


def test_uncertified_schedule_reports_a_valid_gap() -> None:
    """Far outside the paper's range (|omega| T = 30 rad, docs/thrust-notes.md "Limits") no start is certified.

    The schedule says so, and its ``gap`` is still a valid bound: ``cost - gap`` never exceeds the
    discretised optimum (itself >= min J), which the schedule's cost does exceed.
    """
    rng = np.random.default_rng(7)
    nontrivial = 0
    for _ in range(6):
        p = _problem(rng)
        T = p["horizon"] = rng.uniform(1.0, 3.0)
        p["omega"] = rng.choice([-1.0, 1.0]) * 30.0 / T
        p["x_target"] = free_terminal(p["x0"], T) + rng.normal(0, 3.0, 4)  # far: min J > 0
        sch = solve_switching_times(**p)
        ref = _reference_cost(p)
        assert not sch.certified and sch.gap > GAP_RTOL * sch.cost
        assert sch.cost > ref  # indeed not optimal
        assert sch.cost - sch.gap <= ref * (1 + 1e-9)  # the lower bound of min J holds
        nontrivial += sch.gap < 0.9 * sch.cost  # a lower bound above 0, not just J >= 0
    assert nontrivial >= 3


def test_unconstrained_reachable_target_reaches_it() -> None:
    """A target made by a known admissible bang-bang schedule is reached (zero cost)."""
    p = dict(x0=np.array([0.1, -0.2, 0.3, 0.05]), phi0=0.5, omega=4.0, horizon=0.3, mass=1.0, f_low=-3.0,
             f_high=5.0)
    known = np.array([0.03, 0.11, 0.2, 0.26])
    target = terminal_transformed_state(p["x0"], known, p["phi0"], p["omega"], p["horizon"], p["mass"], p["f_low"],
                                        p["f_high"])
    sch = solve_switching_times(x_target=target, **p)
    assert sch.cost < 1e-20 and sch.certified and sch.gap <= sch.cost
    np.testing.assert_allclose(sch.terminal, target, atol=1e-10)


def test_schedule_value_and_average() -> None:
    s = ThrustSchedule(switch_times=np.array([0.1, 0.3]), cost=0.0, terminal=np.zeros(4), f_low=-1.0, f_high=3.0,
                       horizon=0.5)
    assert s.f_o(0.05) == -1.0 and s.f_o(0.2) == 3.0 and s.f_o(0.4) == -1.0
    assert s.average(0.0, 0.2) == pytest.approx((0.1 * -1 + 0.1 * 3) / 0.2)
    assert s.average(0.25, 0.25) == 3.0
    assert not s.certified and np.isnan(s.gap)  # not made by the solver: no certificate


@pytest.mark.parametrize(
    "change, match",
    [({"horizon": 0.0}, "horizon"), ({"f_low": 5.0}, "f_low"), ({"weights": (1, 0, 1, 1)}, "weights"),
     ({"x0": [0, 0, np.nan, 0]}, "x0"), ({"n_switches": 0}, "n_switches"), ({"mass": -1.0}, "mass"),
     ({"warm_start": [0.1, 0.2]}, "warm_start"), ({"warm_start": [0.1, np.inf, 0.2, 0.3]}, "warm_start")],
)
def test_bad_inputs(change, match) -> None:
    p = dict(x0=np.zeros(4), x_target=np.zeros(4), phi0=0.2, omega=2.0, horizon=0.3, mass=1.0, f_low=-1.0,
             f_high=1.0)
    p.update(change)
    with pytest.raises(InvalidInputError, match=match):
        solve_switching_times(**p)
