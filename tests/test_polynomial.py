"""The polynomial family: quintic segments, certified bounds against brute force, PolynomialTrajectory."""

from __future__ import annotations

import collections
import math

import numpy as np
import pytest

from lodwlib import GRAVITY, VehicleLimits, _ruckig, polynomial, transition_matrix
from lodwlib.trajectory import PolynomialTrajectory, Trajectory

LIM = VehicleLimits()
#: Brute-force sampling: points per second of a segment, and the refinement around its best sample.
DENSE_RATE = 20000
#: A sampled extremum may fall short of the true one by this much relative to the polynomial's scale.
DENSE_RTOL = 1e-6


def random_segment(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    x0 = rng.normal(size=9) * [1, 1, 1, 2, 2, 2, 3, 3, 3]
    x1 = rng.normal(size=9) * [1, 1, 1, 2, 2, 2, 3, 3, 3]
    return x0, x1, float(rng.uniform(0.4, 3.0))


def segment_trajectory(x0: np.ndarray, x1: np.ndarray, T: float, t0: float = 0.0) -> PolynomialTrajectory:
    return PolynomialTrajectory.from_segments([PolynomialTrajectory.segment(polynomial.quintic(x0, x1, T), t0, T)])


def dense_max(f, t0: float, t1: float) -> float:
    """Brute force: the largest of ``f`` on a 20 kHz grid, then on a 100x finer grid around the best sample."""
    t = np.linspace(t0, t1, int((t1 - t0) * DENSE_RATE) + 2)
    y = f(t)
    k = int(np.argmax(y))
    fine = np.linspace(t[max(k - 1, 0)], t[min(k + 1, t.size - 1)], 201)
    return float(max(y.max(), f(fine).max()))


def test_quintic_matches_both_end_states_and_is_minimum_jerk() -> None:
    """Both end states exactly (to rounding), and the quintic's sixth derivative is zero: the Euler-Lagrange
    equation of ``int |j|^2``, so any other path with the same ends has more squared jerk."""
    rng = np.random.default_rng(1)
    for _ in range(100):
        x0, x1, T = random_segment(rng)
        d = polynomial.quintic(x0, x1, T)
        traj = segment_trajectory(x0, x1, T, 2.0)
        scale = 1.0 + np.abs(x0).max() + np.abs(x1).max()
        np.testing.assert_allclose(traj.state_at(2.0), x0, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(traj.end_state, x1, rtol=0, atol=1e-10 * scale)
        # analytic: the end state from the Taylor form, term by term
        end = [sum(d[ax, k + r] * T**k / math.factorial(k) for k in range(6 - r)) for r in range(3) for ax in range(3)]
        np.testing.assert_allclose(end, x1, rtol=0, atol=1e-10 * scale)
        # a perturbation that keeps the end states (tau^3 (T - tau)^3) adds squared jerk
        tau = np.linspace(0.0, T, 2001)
        j = d[:, 3, None] + tau * d[:, 4, None] + 0.5 * tau * tau * d[:, 5, None]  # (3, n): the jerk
        np.testing.assert_allclose(j[:, :-1].T, traj.sample(2.0 + tau[:-1])[3], atol=1e-9 * scale)
        # tau^3 (T - tau)^3 vanishes with its first two derivatives at both ends; its jerk:
        bump = (np.polynomial.Polynomial([0, 0, 0, 1]) * np.polynomial.Polynomial([T, -1]) ** 3).deriv(3)(tau)
        for eps in (1e-2, -1e-2):
            assert np.trapezoid((j[0] + eps * bump) ** 2, tau) > np.trapezoid(j[0] ** 2, tau)


def test_poly_max_brackets_the_dense_maximum() -> None:
    rng = np.random.default_rng(2)
    for _ in range(60):
        deg = int(rng.integers(1, 9))
        c = rng.normal(size=(1, deg + 1)) * 10.0 ** rng.uniform(-2, 2, deg + 1)
        w = float(rng.uniform(0.1, 5.0))
        best, bound = polynomial.poly_max(c, np.array([w]))
        brute = dense_max(lambda t, c=c: np.polyval(c[0, ::-1], t), 0.0, w)
        scale = np.abs(c[0] * w ** np.arange(deg + 1)).max()
        assert best[0] <= brute + 1e-12 * scale  # a value it takes
        assert bound[0] >= brute - 1e-12 * scale  # an upper bound
        assert bound[0] - best[0] <= 1e-9 * scale  # and tight


def test_segment_extrema_agree_with_dense_sampling() -> None:
    rng = np.random.default_rng(3)
    for _ in range(40):
        x0, x1, T = random_segment(rng)
        traj = segment_trajectory(x0, x1, T)
        v_lo, v_hi, a_lo, a_hi, z_lo = polynomial.segment_extrema(polynomial.quintic(x0, x1, T)[None], np.array([T]))
        for ax in range(3):
            for which, (lo, hi) in ((1, (v_lo, v_hi)), (2, (a_lo, a_hi))):
                def f(t, ax=ax, which=which, traj=traj):
                    return traj.sample(t)[which][:, ax]
                top = dense_max(f, 0.0, T)
                bot = -dense_max(lambda t, f=f: -f(t), 0.0, T)
                scale = 1.0 + abs(top) + abs(bot)
                assert hi[0, ax] >= top - 1e-9 * scale and hi[0, ax] - top <= DENSE_RTOL * scale
                assert lo[0, ax] <= bot + 1e-9 * scale and bot - lo[0, ax] <= DENSE_RTOL * scale
        zmin = -dense_max(lambda t, traj=traj: -traj.sample(t)[0][:, 2], 0.0, T)
        assert z_lo[0] <= zmin + 1e-9 and zmin - z_lo[0] <= DENSE_RTOL * (1 + abs(zmin))


def test_thrust_and_body_rate_against_dense_sampling() -> None:
    """Tight upper bounds of the sampled maxima (a brute force that can only be lower)."""
    rng = np.random.default_rng(4)
    for _ in range(30):
        x0, x1, T = random_segment(rng)
        traj = segment_trajectory(x0, x1, T)
        ttw, rate = traj.thrust_and_body_rate()

        def thrust(t, traj=traj):
            return np.linalg.norm(traj.sample(t)[2] + [0.0, 0.0, GRAVITY], axis=1) / GRAVITY

        def body_rate(t, traj=traj):
            _, _, a, j = traj.sample(t)
            c = a + [0.0, 0.0, GRAVITY]
            return np.linalg.norm(np.cross(c, j), axis=1) / np.einsum("ij,ij->i", c, c)

        brute_ttw, brute_rate = dense_max(thrust, 0.0, T), dense_max(body_rate, 0.0, T)
        assert brute_ttw * (1 - 1e-9) <= ttw <= brute_ttw * (1 + DENSE_RTOL)
        # the polynomial arithmetic of |c x j|^2 loses a few digits against the sampled Taylor form
        assert brute_rate * (1 - 1e-6) <= rate <= brute_rate * (1 + 1e-5)


def test_cubic_pieces_give_the_jerk_trajectory_exactly() -> None:
    """Ruckig's constant-jerk phases written as polynomial pieces: the same samples, thrust and body rate."""
    rng = np.random.default_rng(5)
    done = 0
    for _ in range(40):
        x0, x1 = rng.normal(size=9), rng.normal(size=9)
        x0[6:9] *= 0.5
        x1[6:9] *= 0.5
        tr = _ruckig.plan(x0, x1, LIM)
        if tr is None:
            continue
        phases = _ruckig.axis_phases(tr, 1.0)
        jerk = Trajectory.from_phases([phases])
        poly = PolynomialTrajectory([(kn, np.column_stack([st, jk])) for kn, st, jk in phases], jerk.segment_times)
        t = np.linspace(jerk.start_time - 0.5, jerk.end_time + 0.5, 301)
        for a, b in zip(jerk.sample(t), poly.sample(t), strict=True):
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-10)
        (n1, r1), (n2, r2) = jerk.thrust_and_body_rate(), poly.thrust_and_body_rate()
        assert n2 == pytest.approx(n1, rel=1e-9)
        assert r2 == r1 or r2 == pytest.approx(r1, rel=1e-6)
        done += 1
    assert done > 20


def test_segment_limits_decide_as_brute_force() -> None:
    """``SegmentLimits.violation`` against dense sampling of every limit (only near-touching cases may be
    reported violated while the samples hold: the decision is conservative)."""
    rng = np.random.default_rng(6)
    lim = VehicleLimits(max_velocity=(3.0, 3.0, 3.0), max_acceleration=(8.0, 8.0, 8.0),
                        min_acceleration=(-8.0, -8.0, -GRAVITY), thrust_to_weight=1.8, max_body_rate=6.0)
    limits = polynomial.SegmentLimits(lim.max_velocity, lim.min_acceleration, lim.max_acceleration, lim.min_height,
                                      lim.thrust_to_weight, lim.max_body_rate)
    verdicts = {True: 0, False: 0}
    for _ in range(120):
        x0 = np.concatenate([[0, 0, 1.0], rng.uniform(-1.5, 1.5, 3), rng.uniform(-3, 3, 3)])
        x1 = np.concatenate([rng.uniform(-2, 2, 2), [rng.uniform(0.3, 2.0)], rng.uniform(-1.5, 1.5, 3),
                             rng.uniform(-3, 3, 3)])
        T = float(rng.uniform(0.6, 3.0))
        traj = segment_trajectory(x0, x1, T)
        t = np.linspace(0.0, T, 4001)
        p, v, a, j = traj.sample(t)
        c = a + [0.0, 0.0, GRAVITY]
        n2 = np.einsum("ij,ij->i", c, c)
        margins = {
            "velocity": (np.asarray(lim.max_velocity) - np.abs(v)).min(),
            "acceleration": min((np.asarray(lim.max_acceleration) - a).min(),
                                (a - np.asarray(lim.min_acceleration)).min()),
            "ground clearance": (p[:, 2] - lim.min_height).min(),
            "thrust-to-weight": lim.thrust_to_weight - (np.sqrt(n2) / GRAVITY).max(),
            "body rate": lim.max_body_rate - (np.linalg.norm(np.cross(c, j), axis=1) / n2).max(),
        }
        got = limits.violation(polynomial.quintic(x0, x1, T)[None], np.array([T]))
        first_bad = next((k for k in limits.names if margins[k] < 0.0), None)
        if first_bad is not None:
            assert got == first_bad, (got, margins)  # a sampled violation is always found, and named
        elif min(margins.values()) > 1e-3:
            assert got is None, (got, margins)
        verdicts[got is None] += 1
    assert verdicts[True] > 10 and verdicts[False] > 10


def test_bernstein_nonnegative_against_dense_sampling() -> None:
    """Certified rows are nonnegative on a dense grid, rows negative there are never certified, and one batch
    answers as each row alone (rows all of whose coefficients are >= 0 take a shortcut: it must not leak to
    the others); a NaN row is not certified, an empty batch is empty."""
    rng = np.random.default_rng(12)
    m = 7
    k = np.arange(m + 1)
    tau = np.linspace(0.0, 1.0, 4001)[:, None]
    basis = np.array([math.comb(m, i) for i in k]) * tau**k * (1.0 - tau) ** (m - k)  # (samples, m+1)
    rows = rng.normal(size=(300, m + 1)) + rng.uniform(0.0, 3.0, size=(300, 1))
    rows[::5] = np.abs(rows[::5])  # every coefficient >= 0
    got = polynomial.bernstein_nonnegative(rows)
    dense = (basis @ rows.T).min(axis=0)
    assert np.all(dense[got] >= -1e-12) and not np.any(got[dense < -1e-9])
    assert got[::5].all() and 20 < got.sum() < 290
    alone = np.array([polynomial.bernstein_nonnegative(r[None])[0] for r in rows])
    assert np.array_equal(alone, got)
    nan = rows[:3].copy()
    nan[1, 3] = np.nan
    assert polynomial.bernstein_nonnegative(np.abs(nan)).tolist() == [True, False, True]
    assert polynomial.bernstein_nonnegative(np.empty((0, m + 1))).shape == (0,)


def _test_limits() -> tuple[VehicleLimits, polynomial.SegmentLimits]:
    """A vehicle's limits (3 m/s, 8 m/s^2, thrust-to-weight 1.8, 6 rad/s) and their segment limits."""
    lim = VehicleLimits(max_velocity=(3.0, 3.0, 3.0), max_acceleration=(8.0, 8.0, 8.0),
                        min_acceleration=(-8.0, -8.0, -GRAVITY), thrust_to_weight=1.8, max_body_rate=6.0)
    return lim, polynomial.SegmentLimits(lim.max_velocity, lim.min_acceleration, lim.max_acceleration,
                                         lim.min_height, lim.thrust_to_weight, lim.max_body_rate)


def _random_quintic(rng: np.random.Generator, width: float) -> np.ndarray:
    """A quintic ``(3, 6)`` from a state at 1 m height to a random one in ``width`` s."""
    x0 = np.concatenate([[0, 0, 1.0], rng.uniform(-2, 2, 3), rng.uniform(-4, 4, 3)])
    x1 = np.concatenate([rng.uniform(-2, 2, 2), [rng.uniform(0.3, 2.0)], rng.uniform(-2, 2, 3), rng.uniform(-4, 4, 3)])
    return polynomial.quintic(x0, x1, width)


def test_staged_violation_equals_one_batch() -> None:
    """``violation`` decides its limits in stages, skipping rows after one a sample proves negative; the
    answer must be the one-batch decision of all of :meth:`bernstein`'s rows (the first row not certified,
    by name order), on random single and multi-piece segments, many of them near a limit (scaled to touch
    it, where the decision needs deep refinement)."""
    rng = np.random.default_rng(11)
    _, limits = _test_limits()
    seen = collections.Counter()
    for trial in range(400):
        P = 1 if trial % 4 else int(rng.integers(2, 4))
        width = rng.uniform(0.2, 2.0, P)
        d = np.array([_random_quintic(rng, w) for w in width])
        if trial % 3 == 0:  # scale the motion about its start so that the velocity just touches its bound
            v_peak = max(np.abs(polynomial.taylor_eval(d[i], np.linspace(0, width[i], 2001)[:, None], 1)).max()
                         for i in range(P))
            d[:, :, 1:] *= 3.0 / v_peak * (1.0 + rng.choice([-1e-7, 0.0, 1e-7]))
        b = limits.bernstein(d, width)
        R, S = b.shape[1:]
        ok = polynomial.bernstein_nonnegative(b.reshape(P * R, S)).reshape(P, R).all(axis=0)
        expected = None if ok.all() else limits.names[int(np.argmin(ok))]
        got = limits.violation(d, width)
        assert got == expected, (trial, got, expected)
        seen[got] += 1
    assert seen[None] > 10 and seen["velocity"] > 10 and seen["acceleration"] > 10 \
        and seen["thrust-to-weight"] + seen["body rate"] > 10, seen



def test_proven_violated_is_sound_and_decides_most() -> None:
    """``proven_violated`` in one batch: where it says proven, ``violation`` of that piece alone is not
    ``None`` (checked against a dense brute-force sample too: the limit is really crossed); and it proves
    most of the pieces whose velocity, acceleration or ground clearance a dense sample shows crossed by more than
    1 % (1 cm).
    A third of the pieces are scaled to just touch the velocity bound (within 1e-10 either side), where an
    unsound proof would show."""
    rng = np.random.default_rng(12)
    lim, limits = _test_limits()
    vmax, amax = float(lim.max_velocity[0]), float(lim.max_acceleration[0])
    P = 600
    width = rng.uniform(0.2, 2.0, P)
    d = np.array([_random_quintic(rng, w) for w in width])
    for i in range(P):
        if i % 3 == 0:
            tau = np.linspace(0, width[i], 2001)[:, None]
            peak = np.abs(polynomial.taylor_eval(d[i], tau, 1)).max()
            d[i, :, 1:] *= vmax / peak * (1.0 + rng.choice([-1e-10, 1e-10]))
    proven = limits.proven_violated(d, width)
    crossed = 0
    for i in range(P):
        tau = np.linspace(0, width[i], 4001)[:, None]
        v, a = polynomial.taylor_eval(d[i], tau, 1), polynomial.taylor_eval(d[i], tau, 2)
        z = polynomial.taylor_eval(d[i], tau, 0)[:, 2]
        excess = max(np.abs(v).max() / vmax - 1.0, (a / amax).max() - 1.0, -(a / [amax, amax, GRAVITY]).min() - 1.0,
                     lim.min_height - z.min())
        if proven[i]:
            assert limits.violation(d[i:i + 1], width[i:i + 1]) is not None, i
            assert excess > 0.0, (i, excess)
        if excess > 0.01:
            crossed += 1
    assert crossed > 100 and proven.sum() > 0.9 * crossed, (int(proven.sum()), crossed)


def test_pieces_are_the_trajectory_between_the_union_of_the_knots() -> None:
    """``pieces``' Taylor forms, evaluated across each piece, are the trajectory's samples there, whether the
    axes share their knots (a planner's segments) or not (ruckig's per-axis phases, each axis its own)."""
    rng = np.random.default_rng(12)
    shapes = {"shared": 0, "per-axis": 0}
    for _ in range(30):
        x0, x1 = rng.normal(size=9), rng.normal(size=9)
        x0[6:9] *= 0.5
        x1[6:9] *= 0.5
        if rng.random() < 0.5:
            T = float(rng.uniform(0.3, 1.5))
            traj = PolynomialTrajectory.from_segments([
                PolynomialTrajectory.segment(polynomial.quintic(x0, x1, T), 1.0, T),
                PolynomialTrajectory.segment(polynomial.quintic(x1, x0, 0.7), 1.0 + T, 0.7)])
        else:
            tr = _ruckig.plan(x0, x1, LIM)
            if tr is None:
                continue
            phases = _ruckig.axis_phases(tr, 1.0)
            traj = PolynomialTrajectory([(kn, np.column_stack([st, jk])) for kn, st, jk in phases],
                                        Trajectory.from_phases([phases]).segment_times)
        shared = all(np.array_equal(kn, traj.knots) for kn, _ in traj._axes)
        shapes["shared" if shared else "per-axis"] += 1
        lo, width, taylor = traj.pieces
        np.testing.assert_array_equal(lo, traj.knots[:-1])
        np.testing.assert_allclose(width, np.diff(traj.knots), rtol=0, atol=0)
        for i in np.flatnonzero(width > 1e-9):  # not the sliver where the axes' end times differ by an ulp
            tau = width[i] * np.array([0.0, 0.3, 0.8])
            p, v, a, j = traj.sample(lo[i] + tau)
            for r, want in enumerate((p, v, a, j)):
                got = polynomial.taylor_eval(np.repeat(taylor[i][None], tau.size, axis=0), tau[:, None], r)
                np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    assert min(shapes.values()) >= 5, shapes


def test_polynomial_trajectory_interface() -> None:
    """Scalar samples are the array path bitwise; shifted is the free motion added; trimmed keeps the rest;
    rotated rotates every output; outside its span it continues with zero jerk."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        states = [rng.normal(size=9) for _ in range(3)]
        segs, t0 = [], 1.0
        for a, b in zip(states[:-1], states[1:], strict=True):
            T = float(rng.uniform(0.5, 1.5))
            segs.append(PolynomialTrajectory.segment(polynomial.quintic(a, b, T), t0, T))
            t0 += T
        traj = PolynomialTrajectory.from_segments(segs)
        for s, b in zip(states, traj.segment_times, strict=True):
            np.testing.assert_allclose(traj.state_at(float(b)), s, atol=1e-9)
        ts = np.concatenate([rng.uniform(traj.start_time - 0.5, traj.end_time + 0.5, 30), traj.knots])
        arr = traj.sample(ts)
        for k, t in enumerate(ts):
            for x, y in zip(arr, traj.sample(float(t)), strict=True):
                np.testing.assert_array_equal(x[k], y)
        out = traj.sample(np.array([traj.start_time - 0.4, traj.end_time + 0.7]))
        np.testing.assert_array_equal(out[3], 0.0)
        end = traj.end_state
        np.testing.assert_allclose(out[0][1], end[0:3] + 0.7 * end[3:6] + 0.245 * end[6:9], atol=1e-12)
        d, t_ref = rng.normal(size=9), traj.end_time
        sh = traj.shifted(d, t_ref)
        assert isinstance(sh, PolynomialTrajectory)
        for t in rng.uniform(traj.start_time, traj.end_time, 10):
            np.testing.assert_allclose(sh.state_at(t), traj.state_at(t) + transition_matrix(-(t_ref - t)) @ d,
                                       atol=1e-9)
            np.testing.assert_array_equal(sh.sample(t)[3], traj.sample(t)[3])
        cut = float(rng.uniform(traj.start_time, traj.end_time))
        rest = traj.trimmed(cut)
        assert rest.start_time == cut and rest.end_time == traj.end_time
        tt = rng.uniform(cut, traj.end_time, 20)
        for x, y in zip(rest.sample(tt), traj.sample(tt), strict=True):
            np.testing.assert_allclose(x, y, atol=1e-9)
        yaw = float(rng.uniform(-3, 3))
        rot = traj.rotated(yaw)
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        for x, y in zip(rot.sample(tt), traj.sample(tt), strict=True):
            np.testing.assert_allclose(x, y @ R.T, atol=1e-12)
        assert rot.local().yaw == 0.0 and rot.thrust_and_body_rate() == traj.thrust_and_body_rate()
