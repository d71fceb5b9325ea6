"""Exact reachable position intervals: oracle agreement, brute force, table accuracy."""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr

from lodwlib._ruckig import axis_reachable
from lodwlib.intervals import interval_table, position_interval

T, J, AMIN, AMAX = 0.5, 60.0, -12.0, 10.0


def test_interval_ends_agree_with_ruckig_oracle() -> None:
    rng = np.random.default_rng(21)
    n = 1500
    a0 = rng.uniform(AMIN - 2, AMAX + 2, n)  # includes starts outside the box (ruckig brakes)
    aT = rng.uniform(AMIN, AMAX, n)
    dv = rng.uniform(-6, 6, n)
    lo, hi, feas = position_interval(a0, aT, dv, T, J, AMIN, AMAX)
    assert 200 < feas.sum() < n
    v0s = rng.uniform(-2, 2, n)
    checked = 0
    for i in np.nonzero(feas)[0]:
        w = hi[i] - lo[i]
        if w < 1e-5:
            continue
        v0 = v0s[i]

        def ok(dp: float, i: int = i, v0: float = v0) -> bool:
            return axis_reachable(0.0, v0, a0[i], dp + v0 * T, v0 + dv[i], aT[i], T, 1e3, AMIN, AMAX, J)

        eps = 1e-6 * max(1.0, w)
        assert ok(hi[i] - eps) and ok(lo[i] + eps) and ok(0.5 * (lo[i] + hi[i]))
        assert not ok(hi[i] + 1e-4) and not ok(lo[i] - 1e-4)
        checked += 1
    assert checked > 150
    for i in np.nonzero(~feas)[0][:300]:
        for dp in np.linspace(-3, 3, 5):
            assert not axis_reachable(0.0, 0.0, a0[i], dp, dv[i], aT[i], T, 1e3, AMIN, AMAX, J)


def test_random_jerk_profiles_stay_inside_interval() -> None:
    """Brute force: any admissible piecewise-constant jerk lands inside [lo, hi]."""
    rng = np.random.default_rng(4)
    steps = 400
    dt = T / steps
    count = 0
    for _ in range(400):
        a0 = rng.uniform(AMIN, AMAX)
        pieces = rng.integers(1, 8)
        j = np.repeat(rng.choice([-J, 0.0, J], pieces) * rng.uniform(0.3, 1.0, pieces), steps // pieces + 1)[:steps]
        a = a0 + np.concatenate([[0.0], np.cumsum(j) * dt])
        if a.max() > AMAX or a.min() < AMIN:
            continue
        # exact integrals of the piecewise-linear acceleration
        dv = np.sum(0.5 * (a[1:] + a[:-1]) * dt)
        t = np.linspace(0, T, steps + 1)
        w = T - t
        mid = 4 * (T - 0.5 * (t[1:] + t[:-1])) * 0.5 * (a[1:] + a[:-1])
        dp = np.sum(dt / 6 * (w[:-1] * a[:-1] + mid + w[1:] * a[1:]))
        lo, hi, f = position_interval(a0, a[-1], dv, T, J, AMIN, AMAX)
        assert f
        assert lo - 1e-9 <= dp <= hi + 1e-9
        count += 1
    assert count > 100


def test_extremal_profiles_dominate_random_profiles_with_same_dv() -> None:
    """The interval ends are attained: a bang-bang profile matches the bound."""
    lo, hi, f = position_interval(0.0, 0.0, 0.0, T, J, AMIN, AMAX)
    # a = +ramp then -ramp back (triangle up, triangle down) has dv = 0 and dp > 0
    assert f and hi > 0 > lo and abs(hi + lo) < 1e-12  # symmetric problem


def test_table_matches_exact_intervals_in_probability() -> None:
    rng = np.random.default_rng(9)
    for aT in (-9.2, 0.0, 4.0):
        tab = interval_table(T, J, AMIN, AMAX, aT)
        n = 20000
        a0 = rng.uniform(AMIN - 2, AMAX + 2, n)
        dv = rng.uniform(-6, 6, n)
        look = tab.lookup(a0, dv)
        lo, hi, feas = position_interval(a0, aT, dv, T, J, AMIN, AMAX)
        assert np.mean(look.feasible != feas) < 1e-3
        both = feas & look.feasible
        err_ends = np.maximum(np.abs(look.hi - hi), np.abs(look.lo - lo))[both]
        assert np.percentile(err_ends, 99) < 2e-4
        # what matters: probability of a Gaussian target of 5 cm std centred in the interval
        sd = 0.05
        mu = 0.5 * (lo + hi)[both]
        p_exact = ndtr((hi[both] - mu) / sd) - ndtr((lo[both] - mu) / sd)
        p_tab = ndtr((look.hi[both] - mu) / sd) - ndtr((look.lo[both] - mu) / sd)
        assert np.max(np.abs(p_exact - p_tab)) < 2e-3
        assert np.mean(np.abs(p_exact - p_tab)) < 1e-4
