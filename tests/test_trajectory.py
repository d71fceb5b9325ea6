"""Trajectory: ruckig phases -> piecewise constant-jerk trajectory; sampling, shifts, post-check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lodwlib import GRAVITY, VehicleLimits, _ruckig, transition_matrix
from lodwlib.trajectory import Trajectory

LIM = VehicleLimits()
#: Sampled values against ruckig's own evaluation.
SAMPLE_TOL = 1e-8


def random_problem(rng: np.random.Generator, outside: bool = False) -> tuple[np.ndarray, np.ndarray, float | None]:
    x0 = np.concatenate([rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3), rng.uniform(-5, 5, 3)])
    if outside:  # a start outside the box: ruckig brakes first
        x0[3 + rng.integers(3)] = rng.choice([-1, 1]) * rng.uniform(8.5, 11.0)
        x0[6 + rng.integers(3)] = rng.uniform(10.5, 14.0)
    xT = np.concatenate([rng.uniform(-3, 3, 3), rng.uniform(-2, 2, 3), rng.uniform(-4, 4, 3)])
    return x0, xT, (float(rng.uniform(1.0, 4.0)) if rng.random() < 0.5 else None)


def from_ruckig(x0, xT, md, t0):
    tr = _ruckig.plan(x0, xT, LIM, md)
    assert tr is not None
    return tr, Trajectory.from_phases([_ruckig.axis_phases(tr, t0)])


@pytest.mark.parametrize("outside", [False, True])
def test_matches_ruckig_at_time(outside: bool) -> None:
    """p, v, a equal ruckig's at_time at random times (also with a braking pre-trajectory)."""
    rng = np.random.default_rng(3 if outside else 2)
    braked = 0
    for _ in range(150):
        x0, xT, md = random_problem(rng, outside)
        t0 = float(rng.uniform(-5, 5))
        tr, traj = from_ruckig(x0, xT, md, t0)
        braked += any(p.brake.duration > 0 for p in tr.profiles[0])
        assert traj.start_time == t0 and abs(traj.end_time - (t0 + tr.duration)) < 1e-9
        for tau in np.concatenate([rng.uniform(0, tr.duration, 12), [0.0, tr.duration]]):
            p, v, a = (np.array(z) for z in tr.at_time(float(tau)))
            P, V, A, _ = traj.sample(t0 + tau)
            np.testing.assert_allclose(P, p, atol=SAMPLE_TOL)
            np.testing.assert_allclose(V, v, atol=SAMPLE_TOL)
            np.testing.assert_allclose(A, a, atol=SAMPLE_TOL)
        np.testing.assert_allclose(traj.end_state, xT, atol=SAMPLE_TOL)
        np.testing.assert_allclose(traj.state_at(t0), x0, atol=SAMPLE_TOL)
    if outside:
        assert braked > 50  # the brake profile was really exercised


def test_jerk_is_the_derivative_and_within_limits() -> None:
    rng = np.random.default_rng(4)
    for _ in range(50):
        x0, xT, md = random_problem(rng)
        _, traj = from_ruckig(x0, xT, md, 0.0)
        t = np.sort(rng.uniform(traj.start_time, traj.end_time, 40))
        h = 1e-6
        _, _, a1, j = traj.sample(t)
        _, _, a2, _ = traj.sample(t + h)
        fd = (a2 - a1) / h
        # away from the phase switches, the finite difference of a is j
        ok = np.abs(fd - j) < 1e-3
        assert ok.mean() > 0.9
        assert np.all(np.abs(j) <= np.asarray(LIM.max_jerk) + 1e-9)


def test_vectorised_sample_equals_scalar_and_continues_outside() -> None:
    rng = np.random.default_rng(5)
    x0, xT, md = random_problem(rng)
    _, traj = from_ruckig(x0, xT, md, 1.0)
    t = np.array([traj.start_time - 0.3, traj.start_time, 0.5 * (traj.start_time + traj.end_time), traj.end_time,
                  traj.end_time + 0.7])
    P, V, A, J = traj.sample(t)
    assert P.shape == (5, 3) and J.shape == (5, 3)
    for i, ti in enumerate(t):
        p, v, a, j = traj.sample(float(ti))
        np.testing.assert_array_equal(np.concatenate([p, v, a, j]), np.concatenate([P[i], V[i], A[i], J[i]]))
    # outside: zero jerk, constant acceleration from the end (and back from the start)
    end = traj.end_state
    np.testing.assert_array_equal(J[[0, 4]], 0.0)
    np.testing.assert_allclose(A[4], end[6:9], atol=1e-12)
    np.testing.assert_allclose(P[4], end[0:3] + 0.7 * end[3:6] + 0.5 * 0.49 * end[6:9], atol=1e-12)
    np.testing.assert_allclose(P[0], x0[0:3] - 0.3 * x0[3:6] + 0.5 * 0.09 * x0[6:9], atol=1e-12)


def test_concatenation_and_segment_times() -> None:
    rng = np.random.default_rng(6)
    states = [rng.uniform(-1, 1, 9) * [2, 2, 2, 1, 1, 1, 2, 2, 2] for _ in range(4)]
    segs, t0, bounds = [], 2.0, [2.0]
    for a, b in zip(states[:-1], states[1:], strict=True):
        tr = _ruckig.plan(a, b, LIM, 1.5)
        segs.append(_ruckig.axis_phases(tr, t0))
        t0 += tr.duration
        bounds.append(t0)
    traj = Trajectory.from_phases(segs)
    np.testing.assert_allclose(traj.segment_times, bounds)
    for s, b in zip(states, bounds, strict=True):
        np.testing.assert_allclose(traj.state_at(b), s, atol=SAMPLE_TOL)


def test_shifted_is_free_motion_added() -> None:
    """shifted(d, t_ref) = trajectory + exp(-A (t_ref - t)) d, jerk unchanged (brute force)."""
    rng = np.random.default_rng(7)
    for _ in range(30):
        x0, xT, md = random_problem(rng)
        _, traj = from_ruckig(x0, xT, md, 0.5)
        d = rng.normal(0, 1, 9)
        t_ref = traj.end_time
        sh = traj.shifted(d, t_ref)
        for t in rng.uniform(traj.start_time, traj.end_time, 10):
            want = traj.state_at(t) + transition_matrix(-(t_ref - t)) @ d
            np.testing.assert_allclose(sh.state_at(t), want, atol=1e-9)
            np.testing.assert_array_equal(sh.sample(t)[3], traj.sample(t)[3])
        np.testing.assert_allclose(sh.end_state, traj.end_state + d, atol=1e-9)


def test_trimmed_keeps_the_rest() -> None:
    rng = np.random.default_rng(8)
    for _ in range(30):
        x0, xT, md = random_problem(rng)
        _, traj = from_ruckig(x0, xT, md, 0.0)
        cut = float(rng.uniform(traj.start_time, traj.end_time))
        rest = traj.trimmed(cut)
        assert rest.start_time == cut and rest.end_time == traj.end_time
        t = rng.uniform(cut, traj.end_time, 20)
        for x, y in zip(rest.sample(t), traj.sample(t), strict=True):
            np.testing.assert_allclose(x, y, atol=1e-9)


def test_thrust_and_body_rate_against_dense_sampling() -> None:
    """The closed-form maxima agree with a 20 kHz brute force (which can only be lower)."""
    rng = np.random.default_rng(9)
    free_fall = 0
    for _ in range(40):
        x0, xT, md = random_problem(rng)
        _, traj = from_ruckig(x0, xT, md, 0.0)
        ttw, rate = traj.thrust_and_body_rate()
        t = np.linspace(traj.start_time, traj.end_time, int(traj.duration * 20000) + 2)
        _, _, a, j = traj.sample(t)
        c = a + [0.0, 0.0, GRAVITY]
        n = np.linalg.norm(c, axis=1)
        brute_ttw = n.max() / GRAVITY
        with np.errstate(divide="ignore", invalid="ignore"):
            brute = np.linalg.norm(np.cross(c, j), axis=1) / n**2
        assert ttw >= brute_ttw - 1e-9 and ttw <= brute_ttw + 1e-3
        if np.any(np.isnan(brute)):  # a sample hit free fall exactly (a = -g e3) with jerk
            free_fall += 1
            assert rate == math.inf
            continue
        brute_rate = brute.max()
        assert rate >= brute_rate * (1 - 1e-9) and rate <= brute_rate * 1.02 + 1e-6
    assert free_fall < 10


def test_body_rate_analytic_case() -> None:
    """Hover with a constant sideways jerk: rate |c x j| / |c|^2 is j / g at the start (its maximum)."""
    knots = np.array([0.0, 0.01])
    axes = [(knots, np.zeros((1, 3)), np.array([jerk])) for jerk in (0.0, 60.0, 0.0)]
    traj = Trajectory(axes, knots)
    ttw, rate = traj.thrust_and_body_rate()
    assert math.isclose(rate, 60.0 / GRAVITY, rel_tol=1e-12)
    assert math.isclose(ttw, math.hypot(0.6, GRAVITY) / GRAVITY, rel_tol=1e-12)
    # free fall with jerk: the body rate is not bounded
    axes[2] = (knots, np.array([[0.0, 0.0, -GRAVITY]]), np.array([0.0]))
    assert Trajectory(axes, knots).thrust_and_body_rate()[1] == math.inf


def test_scalar_sample_is_bitwise_the_vectorised_one() -> None:
    """The float fast path of ``sample(t)`` for one time equals the array path (bitwise at yaw 0)."""
    rng = np.random.default_rng(5)
    lim = VehicleLimits()
    for _ in range(20):
        x0, x1 = rng.normal(size=9), rng.normal(size=9)
        x0[6:9] *= 0.5
        x1[6:9] *= 0.5
        traj = _ruckig.plan(x0, x1, lim)
        if traj is None:
            continue
        tr = Trajectory.from_phases([_ruckig.axis_phases(traj, 1.0)])
        for yaw in (0.0, 0.9):
            T = tr.rotated(yaw)
            ts = np.concatenate([rng.uniform(T.start_time - 0.5, T.end_time + 0.5, 60), T.knots])
            arr = T.sample(ts)
            for k, t in enumerate(ts):
                one = T.sample(float(t))
                for a, b in zip(arr, one, strict=True):
                    if yaw == 0.0:
                        np.testing.assert_array_equal(a[k], b)
                    else:
                        np.testing.assert_allclose(a[k], b, atol=1e-12)
