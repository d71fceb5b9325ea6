"""Algorithm 2: FindTime, GetForwardNearestLODW, PiecewisePlan, the complementary planner, TE, robustness.

In the ruckig family (jerk-limited segments, the oracle the library was built with); the default
polynomial family is tested in ``test_planner_family.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from lookup_counting import CountingLibrary
from scipy.optimize import minimize

from lodwlib import GRAVITY, InvalidInputError, Library, _ruckig, reachable, terminal_state, transition_matrix
from lodwlib.dynamics import surface_normal
from lodwlib.planner import (
    Planner,
    PlannerSettings,
    PlanResult,
    PlanStatus,
    SurfacePrediction,
    complementary_shift,
    forward_nearest,
)

PHI = math.radians(70.0)
DT = 1.0 / 30.0
#: States along a plan vs the waypoints / the current state.
STATE_TOL = 1e-8
#: Settings without the wall-clock budget, so that the tests are deterministic; the ruckig family.
EXACT = PlannerSettings(time_budget=None, family="ruckig")


@pytest.fixture(scope="module")
def library() -> Library:
    return Library.open()


def following_start(rng: np.random.Generator) -> tuple[np.ndarray, SurfacePrediction]:
    x = np.zeros(9)
    x[0:3] = [0.0, -rng.uniform(2.5, 4.0), 1.2 + rng.uniform(0.3, 1.2)]
    x[3:6] = [0.0, 3.0, 0.0]
    return x, SurfacePrediction(0.0, [0.0, 0.0, 1.2], [0.0, 3.0, 0.0], PHI)


def noisy_surface(rng: np.random.Generator, t: float) -> SurfacePrediction:
    v = np.array([0.0, 3.0 + rng.uniform(-0.3, 0.3), rng.uniform(-0.1, 0.1)])
    p = np.array([0.0, 3.0 * t + rng.uniform(-0.1, 0.1), 1.2 + rng.uniform(-0.1, 0.1)])
    return SurfacePrediction(t, p, v, PHI)


def check_plan(res: PlanResult, planner: Planner, x: np.ndarray, surf: SurfacePrediction) -> None:
    """Invariants of a freshly PLANNED result."""
    traj, T = res.trajectory, planner.segment_time
    lim = planner.limits
    # starts at the current state, ends at x_T* = eq. (1) for the surface predicted at the end
    np.testing.assert_allclose(traj.state_at(res.time), x, atol=STATE_TOL)
    p_s, v_s = surf.state_at(traj.end_time)
    target = terminal_state(p_s, v_s, surf.inclination, planner.scan)
    np.testing.assert_allclose(res.target, target, atol=1e-9)
    np.testing.assert_allclose(traj.end_state, target, atol=STATE_TOL)
    # segments: the first takes T_f - k T, every link T, and passes through the waypoints
    assert res.waypoints.shape == (res.k + 1, 9)
    assert 0 <= res.k <= math.floor(res.T_f / T)
    bounds = traj.segment_times
    assert bounds.size == res.k + 2
    np.testing.assert_allclose(np.diff(bounds)[1:], T, atol=1e-9)
    assert abs(bounds[1] - bounds[0] - (res.T_f - res.k * T)) < 1e-9
    for i in range(res.k + 1):
        np.testing.assert_allclose(traj.state_at(bounds[-1 - i]), res.waypoints[i], atol=STATE_TOL)
    # post-check and box limits hold
    ttw, rate = traj.thrust_and_body_rate()
    assert ttw <= lim.thrust_to_weight and rate <= lim.max_body_rate
    t = np.linspace(traj.start_time, traj.end_time, 300)
    p, v, a, j = traj.sample(t)
    if not res.state_outside_limits:
        assert np.all(np.abs(v) <= np.asarray(lim.max_velocity) + 1e-9)
        assert np.all(a <= np.asarray(lim.max_acceleration) + 1e-9)
        assert np.all(a >= np.asarray(lim.min_acceleration) - 1e-9)
    assert np.all(np.abs(j) <= np.asarray(lim.max_jerk) + 1e-9)
    assert np.all(p[:, 2] >= lim.min_height - 1e-9)


# ---------------------------------------------------------------------------------------------- pieces
def test_surface_prediction() -> None:
    s = SurfacePrediction(2.0, [0, 1, 1.2], [0, 3, 0.1], PHI, position_std=[0.05] * 3)
    p, v = s.state_at(3.5)
    np.testing.assert_allclose(p, [0.0, 5.5, 1.35])
    np.testing.assert_allclose(v, [0.0, 3.0, 0.1])
    with pytest.raises(InvalidInputError, match="position"):
        SurfacePrediction(0.0, [0, 1], [0, 3, 0], PHI)
    with pytest.raises(InvalidInputError, match="time"):
        SurfacePrediction("now", [0, 1, 1], [0, 3, 0], PHI)


def test_settings_and_sigmoid() -> None:
    st = PlannerSettings(k_T=4.0, T_o=1.0)
    assert st.sigmoid_weight(1.0) == 0.5
    assert st.sigmoid_weight(10.0) < 1e-10 and st.sigmoid_weight(-10.0) > 1 - 1e-10
    w = [st.sigmoid_weight(x) for x in np.linspace(0, 4, 50)]
    assert all(a > b for a, b in zip(w, w[1:], strict=False))  # decreasing in T_f
    assert PlannerSettings.from_dict(st.to_dict()) == st
    for bad in ({"k_T": 0.0}, {"T_eps": -1.0}, {"max_time": 0.01}, {"time_budget": 0.0}, {"max_delay": math.nan}):
        with pytest.raises(InvalidInputError):
            PlannerSettings(**bad)


def testforward_nearest_against_brute_force() -> None:
    rng = np.random.default_rng(1)
    for _ in range(500):
        n = int(rng.integers(1, 7))
        pos = np.cumsum(rng.normal(0, 1, (n + 1, 3)), axis=0)
        q = rng.normal(0, 2, 3)
        want = n
        for i in range(1, n + 1):
            if np.dot(pos[i] - q, pos[i - 1] - pos[i]) < 0:
                want = i - 1
                break
        assert forward_nearest(pos, q) == want
    line = np.array([[0.0, 0, 0], [0, -1, 0], [0, -2, 0], [0, -3, 0]])
    assert forward_nearest(line, np.array([0.0, -5, 0])) == 3  # behind every waypoint
    assert forward_nearest(line, np.array([0.0, -1.5, 0])) == 1  # between w2 and w1
    assert forward_nearest(line, np.array([0.0, -0.5, 0])) == 0  # past w1


def test_complementary_shift_is_the_weighted_least_squares_optimum() -> None:
    """Closed form == numerical minimum of the weighted error; differs from replay and from retargeting."""
    rng = np.random.default_rng(2)
    for _ in range(40):
        xs, xe, xq, xt = (rng.normal(0, 1, 9) for _ in range(4))
        T_f, lam = float(rng.uniform(0.2, 3.0)), float(rng.uniform(0.05, 0.95))
        d = complementary_shift(xs, xe, xq, xt, T_f, lam)
        M = transition_matrix(-T_f)

        def err(dd: np.ndarray, xs=xs, xe=xe, xq=xq, xt=xt, M=M, lam=lam) -> float:
            e_T = xe + dd - xt
            e_0 = M @ dd + xs - xq
            return lam * e_T @ e_T + (1 - lam) * e_0 @ e_0

        ref = minimize(err, np.zeros(9), method="BFGS", options={"gtol": 1e-12}).x
        np.testing.assert_allclose(d, ref, atol=1e-6)
        assert err(d) <= err(ref) + 1e-12
        assert err(d) < err(np.zeros(9)) - 1e-6  # better than replaying the last trajectory
        assert err(d) < err(xt - xe) - 1e-6  # and than moving its end onto the new target
    xs, xe, xq, xt = (rng.normal(0, 1, 9) for _ in range(4))
    np.testing.assert_allclose(xe + complementary_shift(xs, xe, xq, xt, 1.0, 1.0), xt, atol=1e-12)  # lambda 1
    d0 = complementary_shift(xs, xe, xq, xt, 1.0, 0.0)  # lambda 0: the start matches the current state
    np.testing.assert_allclose(transition_matrix(-1.0) @ d0 + xs, xq, atol=1e-12)


# ---------------------------------------------------------------------------------------------- planning
def test_planned_invariants_over_approaches(library: Library) -> None:
    """Noisy 30 Hz approaches (OW and TE): every PLANNED result satisfies the plan invariants."""
    rng = np.random.default_rng(3)
    counts = {"ow": 0, "te": 0}
    for method in ("ow", "te"):
        planner = Planner(library, method=method, settings=EXACT)
        for _ in range(4):
            planner.reset()
            x, surf = following_start(rng)
            t = 0.0
            for _ in range(90):
                res = planner.step(t, x, surf)
                assert res.status in set(PlanStatus) and res.ruckig_calls >= 0
                if res.status == PlanStatus.PLANNED:
                    check_plan(res, planner, x, surf)
                    counts[method] += 1
                if res.status in (PlanStatus.ATTITUDE_STAGE, PlanStatus.HOLD):
                    break
                t += DT
                x = res.trajectory.state_at(t) + rng.normal(0, [0.02] * 3 + [0.03] * 3 + [0.1] * 3)
                surf = noisy_surface(rng, t)
    assert counts["ow"] > 60 and counts["te"] > 40
    # OW goes through waypoints at the start of an approach
    x, surf = following_start(np.random.default_rng(4))
    res = Planner(library, settings=EXACT).step(0.0, x, surf)
    assert res.status == PlanStatus.PLANNED and res.k >= 2


def te_feasible(planner: Planner, x: np.ndarray, surf: SurfacePrediction, T_f: float) -> bool:
    """Brute-force TE feasibility: exact-duration reachability, ground, post-check (written here)."""
    p_s, v_s = surf.state_at(T_f)
    target = terminal_state(p_s, v_s, surf.inclination, planner.scan)
    lim = planner.limits
    if target[2] < lim.min_height or not reachable(x, target, T_f, lim):
        return False
    tr = _ruckig.plan(x, target, lim, T_f)
    if tr is None or tr.duration > T_f + 1e-9:
        return False
    ts = np.linspace(0.0, T_f, 4001)
    pva = np.array([np.concatenate(tr.at_time(float(s))) for s in ts])
    if pva[:, 2].min() < lim.min_height - 1e-9:
        return False
    c = pva[:, 6:9] + [0.0, 0.0, GRAVITY]
    return bool(np.linalg.norm(c, axis=1).max() <= lim.thrust_to_weight * GRAVITY)


def test_findtime_cold_is_the_first_feasible_time(library: Library) -> None:
    """Cold TE FindTime: T_f is feasible, every scan point below it is not, and T_f - time_tol is not."""
    rng = np.random.default_rng(5)
    st = EXACT
    lim = library.spec.limits.replace(max_body_rate=1e6)  # compare on reachability, ground and thrust
    planner = Planner(library, limits=lim, method="te", settings=st)
    checked = 0
    for _ in range(12):
        x, surf = following_start(rng)
        x[3:6] += rng.normal(0, 0.5, 3)
        planner.reset()
        res = planner.step(0.0, x, surf)
        if res.status != PlanStatus.PLANNED:
            continue
        checked += 1
        assert te_feasible(planner, x, surf, res.T_f)
        grid = np.arange(st.min_time, res.T_f - st.scan_step, st.scan_step)
        assert not any(te_feasible(planner, x, surf, g) for g in grid)
        # the bisection leaves an infeasible point within time_tol below T_f
        below = np.linspace(res.T_f - st.time_tol, res.T_f, 12)[:-1]
        assert not all(te_feasible(planner, x, surf, b) for b in below)
    assert checked >= 8


def test_warm_start_tracks_a_followed_plan(library: Library) -> None:
    """Following a plan exactly with an exact prediction keeps the rendezvous time (to time_tol)."""
    for method in ("ow", "te"):
        planner = Planner(library, method=method, settings=EXACT)
        x, surf = following_start(np.random.default_rng(6))
        res = planner.step(0.0, x, surf)
        end0 = res.end_time
        t = 0.0
        while res.status in (PlanStatus.PLANNED, PlanStatus.COMPLEMENTARY, PlanStatus.KEPT):
            t += DT
            x = res.trajectory.state_at(t)
            res = planner.step(t, x, surf)
            assert res.end_time <= end0 + 1e-9  # never later; FindTime may find an earlier rendezvous
            assert res.status != PlanStatus.HOLD
        assert res.status == PlanStatus.ATTITUDE_STAGE


def test_complementary_and_kept_when_findtime_fails(library: Library) -> None:
    """A target jump no plan can meet: OW transforms the last trajectory, TE keeps it unchanged."""
    x, surf = following_start(np.random.default_rng(7))
    for method in ("ow", "te"):
        planner = Planner(library, method=method, settings=EXACT)
        first = planner.step(0.0, x, surf)
        assert first.status == PlanStatus.PLANNED
        t = first.end_time - 0.7
        xq = first.trajectory.state_at(t)
        # 0.7 s before the rendezvous the car is suddenly 4 m further and 1.5 m higher: out of reach
        jumped = SurfacePrediction(t, surf.state_at(t)[0] + [0.0, 4.0, 1.5], surf.velocity, PHI)
        res = planner.step(t, xq, jumped)
        if method == "te":
            assert res.status == PlanStatus.KEPT and res.trajectory is first.trajectory
            assert "FindTime" in res.reason
            continue
        assert res.status == PlanStatus.COMPLEMENTARY and "FindTime" in res.reason
        traj = res.trajectory
        assert traj.start_time == t and traj.end_time == first.end_time
        # Algorithm 2 lines 16-17: the rest of the last trajectory plus exp(-A (T_f - t)) d
        lam = planner.settings.sigmoid_weight(first.end_time - t)
        target = terminal_state(*jumped.state_at(first.end_time), PHI, planner.scan)
        d = complementary_shift(first.trajectory.state_at(t), first.trajectory.end_state, xq, target,
                                first.end_time - t, lam)
        for s in np.linspace(t, first.end_time, 7):
            want = first.trajectory.state_at(s) + transition_matrix(-(first.end_time - s)) @ d
            np.testing.assert_allclose(traj.state_at(s), want, atol=1e-9)
            np.testing.assert_array_equal(traj.sample(s)[3], first.trajectory.sample(s)[3])
        np.testing.assert_allclose(res.target, first.trajectory.end_state + d, atol=1e-12)
        # it moved towards the new target, and is neither a replay nor a full retarget
        old_err = np.linalg.norm(first.trajectory.end_state - target)
        assert np.linalg.norm(traj.end_state - target) < old_err
        assert np.linalg.norm(traj.end_state - target) > 1e-3
        # the ablation without the complementary planner keeps the trajectory
        abl = Planner(library, settings=EXACT, complementary=False)
        abl.step(0.0, x, surf)
        assert abl.step(t, xq, jumped).status == PlanStatus.KEPT
        # the attitude stage freezes the trajectory flown (the transformed one, the paper's output x(t)), not the
        # last solved one; a further failed step transforms the last solved one again
        t2 = first.end_time - 0.5 * planner.settings.T_eps
        frozen = planner.step(t2, traj.state_at(t2), jumped)
        assert frozen.status == PlanStatus.ATTITUDE_STAGE and frozen.trajectory is traj
        np.testing.assert_array_equal(frozen.target, res.target)


def test_attitude_stage_freezes_the_plan(library: Library) -> None:
    planner = Planner(library, method="te", settings=EXACT)
    x, surf = following_start(np.random.default_rng(8))
    res = planner.step(0.0, x, surf)
    t_in = res.end_time - 0.5 * planner.settings.T_eps
    frozen = planner.step(t_in, res.trajectory.state_at(t_in) + 0.05, noisy_surface(np.random.default_rng(0), t_in))
    assert frozen.status == PlanStatus.ATTITUDE_STAGE and frozen.trajectory is res.trajectory
    assert frozen.ruckig_calls == 0 and math.isclose(frozen.T_f, 0.5 * planner.settings.T_eps)
    after = planner.step(res.end_time + 1.0, x, surf)
    assert after.status == PlanStatus.ATTITUDE_STAGE and "ended" in after.reason
    planner.reset()
    assert planner.step(0.0, x, surf).status == PlanStatus.PLANNED


def test_lookup_is_cached(library: Library) -> None:
    counting = CountingLibrary(library.data)
    planner = Planner(counting, settings=EXACT)
    x, surf = following_start(np.random.default_rng(9))
    res = planner.step(0.0, x, surf)
    for i in range(1, 6):
        planner.step(i * DT, res.trajectory.state_at(i * DT), surf)
    assert counting.lookups == 1  # the same (inclination, height) every step


# ---------------------------------------------------------------------------------------------- robustness
def test_bad_inputs_give_hold_or_kept(library: Library) -> None:
    planner = Planner(library, settings=EXACT)
    x, surf = following_start(np.random.default_rng(10))
    nan_state = x.copy()
    nan_state[4] = math.nan
    cases = [
        (0.0, nan_state, surf, "quad_state"),
        (math.inf, x, surf, "time"),
        (0.0, x[:5], surf, "invalid input"),
        (0.0, x, SurfacePrediction(0.0, [0, 0, math.nan], [0, 3, 0], PHI), "surface"),
        (0.0, x, SurfacePrediction(0.0, [0, 0, 1.2], [0, 3, 0], 2.0), "inclination"),
        (0.0, x, "not a surface", "surface"),
        (0.0, x, SurfacePrediction(0.0, [0, 0, -1.0], [0, 3, 0], PHI), "ground"),
    ]
    for t, q, s, word in cases:
        res = planner.step(t, q, s)
        assert res.status == PlanStatus.HOLD and res.trajectory is None and word in res.reason, res.reason
        assert math.isnan(res.T_f) and res.k == -1
    good = planner.step(0.0, x, surf)
    res = planner.step(DT, nan_state, surf)
    assert res.status == PlanStatus.KEPT and res.trajectory is good.trajectory and "quad_state" in res.reason
    # a start outside the box limits is planned from, and flagged
    fast = x.copy()
    fast[4] = 9.5  # beyond max_velocity 8 in y
    planner.reset()
    res = planner.step(0.0, fast, surf)
    assert res.state_outside_limits and "outside the limits" in res.reason
    assert res.status in (PlanStatus.PLANNED, PlanStatus.HOLD)
    if res.status == PlanStatus.PLANNED:
        np.testing.assert_allclose(res.trajectory.state_at(0.0), fast, atol=STATE_TOL)


class BrokenLibrary(Library):
    """A library whose lookup has a bug (an internal error, not bad input)."""

    def lookup(self, *args, **kwargs):
        raise RuntimeError("bug in lookup")


def test_internal_errors_are_logged_or_raised_when_strict(library: Library, caplog) -> None:
    x, surf = following_start(np.random.default_rng(12))
    broken = BrokenLibrary(library.data)
    with caplog.at_level("WARNING", logger="lodwlib.planner"):
        res = Planner(broken, settings=EXACT).step(0.0, x, surf)
    assert res.status == PlanStatus.HOLD and res.reason.startswith("internal error: RuntimeError: bug in lookup")
    assert any("bug in lookup" in r.getMessage() and r.levelname == "WARNING" for r in caplog.records)
    with pytest.raises(RuntimeError, match="bug in lookup"):
        Planner(broken, settings=EXACT, strict=True).step(0.0, x, surf)
    # bad input is answered, not raised, even when strict
    res = Planner(library, settings=EXACT, strict=True).step(0.0, x[:4], surf)
    assert res.status == PlanStatus.HOLD and "invalid input" in res.reason
    with pytest.raises(InvalidInputError, match="strict"):
        Planner(library, strict="yes")


def test_constructor_errors(library: Library) -> None:
    with pytest.raises(InvalidInputError, match="method"):
        Planner(library, method="fast")
    with pytest.raises(InvalidInputError, match="library"):
        Planner(library="default.h5")
    with pytest.raises(InvalidInputError, match="complementary"):
        Planner(library, complementary="yes")
    with pytest.raises(InvalidInputError, match="settings"):
        Planner(library, settings={"T_eps": 0.2})
    assert Planner(library, method="te").complementary is False
    assert Planner(library).complementary is True


def test_fuzz_never_raises(library: Library, full: bool) -> None:
    """>= 10^4 random steps (random states, surfaces, times; infeasible and invalid ones): no exception."""
    rng = np.random.default_rng(11)
    planners = [Planner(library, method=m, settings=PlannerSettings(time_budget=0.005, family="ruckig"))
                for m in ("ow", "te")]
    seen = set()
    n = 20000 if full else 10000
    for i in range(n):
        planner = planners[i % 2]
        if rng.random() < 0.1:
            planner.reset()
        t = float(rng.uniform(-1, 20))
        x = np.concatenate([rng.uniform([-5, -10, -1], [5, 10, 5]), rng.normal(0, 4, 3), rng.normal(0, 6, 3)])
        if rng.random() < 0.05:
            x[rng.integers(9)] = rng.choice([math.nan, math.inf, -math.inf])
        ps = np.array([rng.normal(0, 0.5), x[1] + rng.uniform(-1, 8), rng.uniform(-0.5, 3)])
        vs = np.array([rng.normal(0, 0.2), rng.uniform(-1, 4), rng.normal(0, 0.3)])
        surf = SurfacePrediction(t + rng.uniform(-0.5, 0.1), ps, vs, float(rng.uniform(-0.2, 1.8)))
        if rng.random() < 0.3:  # any heading, perhaps turning
            psi = float(rng.uniform(-math.pi, math.pi))
            rot = np.array([[math.cos(psi), -math.sin(psi), 0.0], [math.sin(psi), math.cos(psi), 0.0], [0, 0, 1.0]])
            n = rot @ surface_normal(float(rng.uniform(0.0, math.pi / 2)))
            surf = SurfacePrediction(surf.time, rot @ ps, rot @ vs, normal=n, yaw_rate=float(rng.normal(0, 0.3)))
        if rng.random() < 0.03:
            surf = SurfacePrediction(t, ps, [math.nan, 0, 0], PHI)
        res = planner.step(t, x, surf)
        assert isinstance(res, PlanResult)
        assert not res.reason.startswith("internal error"), res.reason
        assert (res.trajectory is None) == (res.status == PlanStatus.HOLD)
        if res.trajectory is not None:
            assert math.isfinite(res.T_f)
            assert np.all(np.isfinite(res.trajectory.state_at(res.time)))
        seen.add(res.status)
    assert seen == set(PlanStatus)


def test_phase_extrema_against_dense_sampling() -> None:
    """The chain's exact per-phase velocity/acceleration extrema, shifted by (dv, da), against a dense grid."""
    from lodwlib.planner import phase_extrema

    rng = np.random.default_rng(0)
    for _ in range(300):
        m = 5
        rows = np.column_stack([np.zeros(m), rng.normal(size=m), 3 * rng.normal(size=m), 20 * rng.normal(size=m),
                                rng.uniform(0, 0.3, m), rng.uniform(0, 2, m)])
        dv, da = rng.normal(), rng.normal()
        lo, hi, alo, ahi = phase_extrema(rows, dv - rows[:, 5] * da, da, per_row=True)
        for r, vl, vh, al, ah in zip(rows, lo, hi, alo, ahi, strict=True):
            tau = np.linspace(0.0, r[4], 4001)
            v = r[1] + r[2] * tau + r[3] * tau**2 / 2 + dv - (r[5] - tau) * da
            a = r[2] + da + r[3] * tau
            assert vl == pytest.approx(v.min(), abs=1e-6) and vh == pytest.approx(v.max(), abs=1e-6)
            assert al == pytest.approx(a.min(), abs=1e-9) and ah == pytest.approx(a.max(), abs=1e-9)
