"""The planner's trajectory family (PlannerSettings.family): the polynomial family for TE and OW."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lodwlib import GRAVITY, InvalidInputError, Library, load_config, save_config, terminal_state
from lodwlib.controller import ControllerSettings
from lodwlib.dynamics import surface_normal, yaw_matrix
from lodwlib.planner import Planner, PlannerSettings, PlanStatus, SurfacePrediction
from lodwlib.trajectory import PolynomialTrajectory, Trajectory

PHI = math.radians(70.0)
POLY = PlannerSettings(time_budget=None, family="polynomial")
#: Brute-force samples per segment.
SAMPLES = 4000


@pytest.fixture(scope="module")
def library() -> Library:
    return Library.open()


def follow_state() -> tuple[np.ndarray, SurfacePrediction]:
    """The controller's default FOLLOW point: follow_behind behind and follow_above above the contact point,
    at the car's velocity (the paper's 70 deg window at 1.2 m on a car at 3 m/s)."""
    st = ControllerSettings()
    x = np.zeros(9)
    x[0:3] = [0.0, -st.follow_behind, 1.2 + st.follow_above]
    x[3:6] = [0.0, 3.0, 0.0]
    return x, SurfacePrediction(0.0, [0.0, 0.0, 1.2], [0.0, 3.0, 0.0], PHI)


def reference_quintic(x0: np.ndarray, x1: np.ndarray, T: float) -> np.ndarray:
    """Brute force: per axis the degree-5 polynomial through both end states, from its 6x6 linear system;
    ascending power coefficients ``(3, 6)``."""
    rows = []
    for tau in (0.0, T):
        rows += [[tau**k for k in range(6)],
                 [k * tau ** (k - 1) if k >= 1 else 0.0 for k in range(6)],
                 [k * (k - 1) * tau ** (k - 2) if k >= 2 else 0.0 for k in range(6)]]
    A = np.array(rows)
    return np.array([np.linalg.solve(A, [x0[ax], x0[3 + ax], x0[6 + ax], x1[ax], x1[3 + ax], x1[6 + ax]])
                     for ax in range(3)])


def violations(c: np.ndarray, T: float, lim) -> dict[str, float]:
    """Brute force: how far the segment of power coefficients ``c`` ``(3, 6)`` exceeds each limit (<= 0: kept)."""
    tau = np.linspace(0.0, T, SAMPLES)
    P = np.array([np.polynomial.polynomial.polyval(tau, c[ax]) for ax in range(3)]).T
    V = np.array([np.polynomial.polynomial.polyval(tau, np.polynomial.polynomial.polyder(c[ax], 1))
                  for ax in range(3)]).T
    A = np.array([np.polynomial.polynomial.polyval(tau, np.polynomial.polynomial.polyder(c[ax], 2))
                  for ax in range(3)]).T
    J = np.array([np.polynomial.polynomial.polyval(tau, np.polynomial.polynomial.polyder(c[ax], 3))
                  for ax in range(3)]).T
    thrust = A + [0.0, 0.0, GRAVITY]
    n2 = np.einsum("ij,ij->i", thrust, thrust)
    return {
        "velocity": float((np.abs(V) - np.asarray(lim.max_velocity)).max()),
        "acceleration": float(max((A - np.asarray(lim.max_acceleration)).max(),
                                  (np.asarray(lim.min_acceleration) - A).max())),
        "ground": float(lim.min_height - P[:, 2].min()),
        "thrust": float(np.sqrt(n2).max() / GRAVITY - lim.thrust_to_weight),
        "body rate": float((np.linalg.norm(np.cross(thrust, J), axis=1) / n2).max() - lim.max_body_rate),
    }


def te_target(planner: Planner, surf: SurfacePrediction, T: float) -> np.ndarray:
    p_s, v_s = surf.state_at(T)
    return terminal_state(p_s, v_s, surf.inclination, planner.scan)


def brute_feasible(planner: Planner, x: np.ndarray, surf: SurfacePrediction, T: float) -> bool:
    target = te_target(planner, surf, T)
    if target[2] < planner.limits.min_height:
        return False
    return max(violations(reference_quintic(x, target, T), T, planner.limits).values()) <= 0.0


def test_family_setting() -> None:
    assert PlannerSettings().family == "polynomial"
    with pytest.raises(InvalidInputError, match="family"):
        PlannerSettings(family="minimum-snap")
    assert PlannerSettings.from_dict(POLY.to_dict()) == POLY


def test_family_in_a_toml_config(tmp_path) -> None:
    path = tmp_path / "planner.toml"
    settings = PlannerSettings(family="polynomial")
    save_config(path, settings)
    assert PlannerSettings.from_dict(load_config(path)["planner"]) == settings


@pytest.mark.parametrize("method", ["te", "ow"])
def test_polynomial_family_plans_a_perch_from_the_follow_state(library: Library, method: str) -> None:
    """TE+polynomial and OW+polynomial plan from the default follow state: one quintic per segment, both
    end states met, every limit kept on the whole trajectory (brute force)."""
    x, surf = follow_state()
    planner = Planner(library, method=method, settings=POLY, strict=True)
    res = planner.step(0.0, x, surf)
    assert res.status == PlanStatus.PLANNED, res.reason
    traj = res.trajectory
    assert isinstance(traj, PolynomialTrajectory)
    np.testing.assert_allclose(traj.state_at(0.0), x, atol=1e-9)
    np.testing.assert_allclose(traj.end_state, te_target(planner, surf, res.T_f), atol=1e-8)
    bounds = traj.segment_times
    assert bounds.size == res.k + 2 and (res.k == 0) == (method == "te")
    for i in range(res.k + 1):  # through the shifted LODWs, each link a quintic of duration T
        np.testing.assert_allclose(traj.state_at(bounds[-1 - i]), res.waypoints[i], atol=1e-8)
    for lo, hi, x0, x1 in zip(bounds[:-1], bounds[1:], [x, *res.waypoints[::-1][:-1]], res.waypoints[::-1],
                              strict=True):
        c = reference_quintic(x0, x1, hi - lo)
        tau = np.linspace(0.0, hi - lo, 50)[:-1]
        want = np.array([np.polynomial.polynomial.polyval(tau, c[ax]) for ax in range(3)]).T
        np.testing.assert_allclose(traj.sample(lo + tau)[0], want, atol=1e-8)
        assert max(violations(c, hi - lo, planner.limits).values()) <= 0.0
    # the ruckig family plans the same perch with a jerk trajectory
    jerk = PlannerSettings(time_budget=None, family="ruckig")
    other = Planner(library, method=method, settings=jerk).step(0.0, x, surf)
    assert other.status == PlanStatus.PLANNED and isinstance(other.trajectory, Trajectory)


def test_findtime_minimal_polynomial(library: Library) -> None:
    """Cold TE FindTime with quintics: T_f is feasible, T_f - time_tol is not, nor any time of a fine grid
    below it (brute-force feasibility: the linear-system quintic, densely sampled)."""
    rng = np.random.default_rng(11)
    planner = Planner(library, method="te", settings=POLY)
    tol = POLY.time_tol
    checked = 0
    for _ in range(8):
        x, surf = follow_state()
        x[0:3] += rng.normal(0.0, [0.0, 0.5, 0.3])
        x[3:6] += rng.normal(0.0, 0.5, 3)
        planner.reset()
        res = planner.step(0.0, x, surf)
        if res.status != PlanStatus.PLANNED:
            continue
        checked += 1
        assert brute_feasible(planner, x, surf, res.T_f)
        assert not brute_feasible(planner, x, surf, res.T_f - tol)
        grid = np.arange(POLY.min_time, res.T_f - tol, 0.02)
        assert not any(brute_feasible(planner, x, surf, g) for g in grid)
    assert checked >= 6


def test_polynomial_approaches_replan_and_keep_the_interface(library: Library) -> None:
    """Approaches flown along the plan with a jittering prediction: every status is a normal one, OW's
    complementary planner shifts polynomial trajectories, and the plan ends in the attitude stage."""
    rng = np.random.default_rng(12)
    for method in ("te", "ow"):
        planner = Planner(library, method=method, settings=POLY, strict=True)
        x, surf = follow_state()
        res = planner.step(0.0, x, surf)
        t, seen = 0.0, set()
        while res.status != PlanStatus.ATTITUDE_STAGE and t < 8.0:
            t += 1.0 / 30.0
            x = res.trajectory.state_at(t) + rng.normal(0.0, [0.01] * 3 + [0.02] * 3 + [0.1] * 3)
            p = np.array([0.0, 3.0 * t, 1.2]) + rng.uniform(-0.05, 0.05, 3) * [0, 1, 1]
            res = planner.step(t, x, SurfacePrediction(t, p, [0.0, 3.0 + rng.uniform(-0.2, 0.2), 0.0], PHI))
            seen.add(res.status)
            assert isinstance(res.trajectory, PolynomialTrajectory)
        assert res.status == PlanStatus.ATTITUDE_STAGE
        assert seen <= {PlanStatus.PLANNED, PlanStatus.COMPLEMENTARY, PlanStatus.KEPT, PlanStatus.ATTITUDE_STAGE}
        assert PlanStatus.PLANNED in seen


def test_polynomial_plans_rotate_with_the_problem(library: Library) -> None:
    """A problem rotated about z gives the rotated plan (the heading frame), in the polynomial family too."""
    x, surf = follow_state()
    base = Planner(library, method="ow", settings=POLY).step(0.0, x, surf)
    t = np.linspace(base.time, base.end_time, 40)
    for yaw in (0.7, -2.2):
        R = yaw_matrix(yaw)
        xr = np.concatenate([R @ x[0:3], R @ x[3:6], R @ x[6:9]])
        sr = SurfacePrediction(0.0, R @ surf.position, R @ surf.velocity, normal=R @ surface_normal(PHI))
        rot = Planner(library, method="ow", settings=POLY).step(0.0, xr, sr)
        assert rot.status == base.status and rot.k == base.k
        assert rot.T_f == pytest.approx(base.T_f, abs=1e-9)
        for a, b in zip(base.trajectory.sample(t), rot.trajectory.sample(t), strict=True):
            np.testing.assert_allclose(b, a @ R.T, atol=1e-6)


def test_scan_batch_gives_the_same_plans(library: Library) -> None:
    """FindTime's batch proof only skips infeasible scan points: approaches from random starts (cold first
    steps, then warm ones with a jittering prediction) plan bitwise the same with ``scan_batch`` 0 (each
    point alone), 3 and the default, OW and TE; the batch did run (its quintics count in ``ruckig_calls``)."""
    rng = np.random.default_rng(21)
    for method in ("te", "ow"):
        planners = [Planner(library, method=method, settings=PlannerSettings(family="polynomial", time_budget=None,
                                                                             scan_batch=n), strict=True)
                    for n in (0, 3, PlannerSettings().scan_batch)]
        extra_calls = 0
        for _ in range(6):
            x0, surf0 = follow_state()
            x0[0:3] += rng.normal(0.0, [0.0, 0.8, 0.4])
            x0[3:6] += rng.normal(0.0, 0.5, 3)
            for p in planners:
                p.reset()
            x, surf, t = x0, surf0, 0.0
            for _ in range(40):
                results = [p.step(t, x, surf) for p in planners]
                ref = results[0]
                for res in results[1:]:
                    assert (res.status, res.T_f, res.k, res.reason) == (ref.status, ref.T_f, ref.k, ref.reason)
                    if ref.trajectory is not None:
                        ts = np.linspace(t, ref.trajectory.end_time, 7)
                        np.testing.assert_array_equal(res.trajectory.sample(ts)[0], ref.trajectory.sample(ts)[0])
                    extra_calls += res.ruckig_calls != ref.ruckig_calls
                if ref.trajectory is None or ref.status == PlanStatus.ATTITUDE_STAGE:
                    break
                t += 1.0 / 30.0
                x = ref.trajectory.state_at(t) + rng.normal(0.0, [0.01] * 3 + [0.02] * 3 + [0.1] * 3)
                p = np.array([0.0, 3.0 * t, 1.2]) + rng.uniform(-0.05, 0.05, 3) * [0, 1, 1]
                surf = SurfacePrediction(t, p, [0.0, 3.0 + rng.uniform(-0.2, 0.2), 0.0], PHI)
        assert extra_calls > 0, method


def test_scan_batch_setting() -> None:
    assert PlannerSettings(scan_batch=np.int64(4)).scan_batch == 4
    for bad in (-1, 2.5, True, "8", 10**6):
        with pytest.raises(InvalidInputError, match="scan_batch"):
            PlannerSettings(scan_batch=bad)
