"""Cover rates: fast estimator vs brute-force Monte Carlo, analytic cases, Remark 1."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from cover_cases import make_cases

import lodwlib
from lodwlib import Uncertainty, VehicleLimits, cover_rate, expected_cover_rate
from lodwlib.cover import batch_probability

A = np.zeros((9, 9))
A[0:3, 3:6] = np.eye(3)
A[3:6, 6:9] = np.eye(3)


def test_fast_vs_montecarlo_expected_cover_rate(full: bool) -> None:
    """The issue's accuracy study: >= 100 cases at 1e5 samples (LODW_FULL=1); a smoke size otherwise."""
    n_cases, samples = (120, 100_000) if full else (15, 20_000)
    cases = make_cases(n_cases)
    errs, vals, fallback = [], [], 0
    for c in cases:
        f = expected_cover_rate(c.x0, c.target, c.T, c.limits, c.uncertainty)
        m = expected_cover_rate(c.x0, c.target, c.T, c.limits, c.uncertainty, method="montecarlo",
                                samples=samples, seed=7)
        assert 0.0 <= f <= 1.0
        errs.append(abs(f - m))
        vals.append(m)
        fallback += not batch_probability(c.x0[None], c.target, c.T, c.limits, c.uncertainty, True, lazy=True)[1][0]
        # per case: within 0.01 plus the Monte Carlo's own 4-sigma noise
        assert abs(f - m) <= 0.01 + 4 * np.sqrt(max(m * (1 - m), 1e-4) / samples), (c.kind, f, m)
    errs = np.asarray(errs)
    vals = np.asarray(vals)
    assert vals.min() < 0.05 and vals.max() > 0.8  # near-impossible to near-certain
    assert fallback >= n_cases // 5  # velocity-limited and near-ground cases really took the oracle path
    if full:
        assert errs.max() <= 0.01 and errs.mean() <= 0.003
    else:
        assert errs.mean() <= 0.006


def test_fast_vs_montecarlo_cover_rate() -> None:
    for c in make_cases(6, seed=99):
        f = cover_rate(c.x0, c.target, c.T, c.limits, c.uncertainty)
        m = cover_rate(c.x0, c.target, c.T, c.limits, c.uncertainty, method="montecarlo", samples=20_000, seed=3)
        assert abs(f - m) <= 0.01 + 4 * np.sqrt(max(m * (1 - m), 1e-4) / 20_000), (c.kind, f, m)


def test_zero_uncertainty_is_the_reachability_indicator() -> None:
    """Analytic case: with no uncertainty the cover rate is 1 if reachable, else 0."""
    unc = Uncertainty.none()
    lim = VehicleLimits()
    ones = zeros = 0
    for c in make_cases(60, seed=5):
        if c.kind != "free":
            continue
        for xt in (c.target, c.target + np.r_[np.random.default_rng(len(c.x0)).normal(0, 0.3, 6), np.zeros(3)]):
            r = lodwlib.reachable(c.x0, xt, c.T, lim)
            f = expected_cover_rate(c.x0, xt, c.T, lim, unc)
            assert f in (0.0, 1.0)
            assert f == float(r)
            ones += r
            zeros += not r
    assert ones > 3 and zeros > 3


def test_remark1_cover_rate_invariant_under_transformation() -> None:
    """C(x0, T, xT) == C(x0 + exp(-A T) dx, T, xT + dx) for dx without acceleration change."""
    rng = np.random.default_rng(12)
    lim = VehicleLimits(max_velocity=(50.0,) * 3, ground_height=-100.0)
    for c in make_cases(20, seed=13):
        dx = np.r_[rng.normal(0, 1.0, 6), np.zeros(3)]
        x0s = c.x0 + scipy.linalg.expm(-A * c.T) @ dx
        a = expected_cover_rate(c.x0, c.target, c.T, lim, c.uncertainty)
        b = expected_cover_rate(x0s, c.target + dx, c.T, lim, c.uncertainty)
        assert abs(a - b) <= 1e-9


@pytest.mark.parametrize("method", ["fast", "montecarlo"])
def test_target_acceleration_outside_box_has_zero_cover(method: str) -> None:
    x0 = np.zeros(9)
    x0[2] = 2.0
    tgt = x0.copy()
    tgt[8] = 30.0
    assert expected_cover_rate(x0, tgt, 0.5, method=method, samples=200) == 0.0
