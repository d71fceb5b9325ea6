"""A surface at any heading: normals, heading frames, yaw-rate predictions, and yaw invariance of lookup and plan."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
from lookup_counting import CountingLibrary

from lodwlib import GRAVITY, InvalidInputError, Library, ScanSpec, VehicleLimits, _ruckig, terminal_state
from lodwlib.dynamics import (
    CANONICAL_HEADING,
    HEADING_MIN_INCLINATION,
    heading_rotation,
    inclination_of,
    surface_frame,
    surface_heading,
    surface_normal,
)
from lodwlib.errors import LodwWarning
from lodwlib.planner import Planner, PlannerSettings, PlanStatus, SurfacePrediction
from lodwlib.trajectory import Trajectory

#: Settings without the wall-clock budget, so that plans are deterministic.
EXACT = PlannerSettings(time_budget=None, family="ruckig")  # the family these figures were set in
#: A rotated problem gives the rotated plan to this (m, and the same units for v, a).
YAW_TOL = 1e-6
#: Normal noise of the detector (rad), as in the design.
JITTER = math.radians(0.5)


def rz(yaw: float) -> np.ndarray:
    """Rotation about z, written here (the reference for the library's rotations)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotate(x: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Rotate each 3-block of (..., 9) states (reference)."""
    x = np.asarray(x, dtype=float)
    out = np.empty_like(x)
    for b in range(3):
        out[..., 3 * b:3 * b + 3] = x[..., 3 * b:3 * b + 3] @ R.T
    return out


def jittered(n: np.ndarray, rng: np.random.Generator, sigma: float = JITTER) -> np.ndarray:
    """``n`` tilted by a random small rotation (angle ~ N(0, sigma) about a random horizontal-ish axis)."""
    axis = np.cross(n, rng.normal(size=3))
    axis /= np.linalg.norm(axis)
    ang = rng.normal(0.0, sigma)
    # Rodrigues
    m = n * math.cos(ang) + np.cross(axis, n) * math.sin(ang) + axis * (axis @ n) * (1 - math.cos(ang))
    return m / np.linalg.norm(m)


@pytest.fixture(scope="module")
def library() -> Library:
    return Library.open()


# ---------------------------------------------------------------------------------------------- dynamics
def test_normal_heading_inclination_round_trip() -> None:
    rng = np.random.default_rng(1)
    for _ in range(200):
        phi = float(rng.uniform(HEADING_MIN_INCLINATION, math.pi / 2))
        psi = float(rng.uniform(-math.pi, math.pi))
        n = surface_normal(phi, psi)
        assert abs(np.linalg.norm(n) - 1.0) < 1e-15 and n[2] >= 0.0
        assert math.isclose(inclination_of(n), phi, abs_tol=1e-7)  # acos is ill-conditioned near 0
        assert abs(math.remainder(surface_heading(n) - psi, 2 * math.pi)) < 1e-12
        # the horizontal part of -n points along the direction of travel
        np.testing.assert_allclose(-n[:2] / np.linalg.norm(n[:2]), [math.cos(psi), math.sin(psi)], atol=1e-12)
        # the heading frame maps the canonical surface onto this one
        np.testing.assert_allclose(heading_rotation(psi) @ surface_normal(phi), n, atol=1e-15)
        np.testing.assert_allclose(heading_rotation(psi), rz(psi - math.pi / 2), atol=1e-15)
    # the canonical heading is exactly today's normal and the identity rotation
    phi = math.radians(70.0)
    assert surface_normal(phi).tolist() == [0.0, -math.sin(phi), math.cos(phi)]
    assert surface_heading(surface_normal(phi)) == CANONICAL_HEADING
    assert heading_rotation(CANONICAL_HEADING).tolist() == np.eye(3).tolist()


def test_tangent_is_the_spec_vector() -> None:
    """Y_s: unit, perpendicular to n, in the plane of n and e3, positive z (brute force: Gram-Schmidt)."""
    rng = np.random.default_rng(2)
    for _ in range(200):
        phi = float(rng.uniform(HEADING_MIN_INCLINATION, math.pi / 2))
        n = surface_normal(phi, float(rng.uniform(-4, 4)))
        z_s, y_s = surface_frame(normal=n, velocity=rng.normal(size=3))
        e3 = np.array([0.0, 0.0, 1.0])
        want = e3 - (e3 @ n) * n
        want /= np.linalg.norm(want)
        np.testing.assert_allclose(z_s, n, atol=0)
        np.testing.assert_allclose(y_s, want, atol=1e-12)
    # canonical: the old frame, to rounding
    for phi in np.linspace(0.0, math.pi / 2, 7):
        np.testing.assert_allclose(surface_frame(normal=surface_normal(phi))[1], surface_frame(phi)[1], atol=1e-15)


def test_low_inclination_heading_comes_from_the_velocity() -> None:
    # a flat roof is valid; its tangent is the horizontal direction of travel
    for psi in (0.3, -2.0, 3.0):
        v = 2.0 * np.array([math.cos(psi), math.sin(psi), 0.1])
        assert math.isclose(surface_heading([0.0, 0.0, 1.0], v), psi, abs_tol=1e-12)
        _, y_s = surface_frame(normal=[0.0, 0.0, 1.0], velocity=v)
        np.testing.assert_allclose(y_s, [math.cos(psi), math.sin(psi), 0.0], atol=1e-12)
    assert surface_heading([0.0, 0.0, 1.0]) == CANONICAL_HEADING
    assert surface_heading([0.0, 0.0, 1.0], [1e-5, 0.0, 3.0]) == CANONICAL_HEADING  # no horizontal speed
    # 2 deg inclination with 0.5 deg of jitter: the normal's own heading swings, the velocity's does not
    rng = np.random.default_rng(3)
    n0 = surface_normal(math.radians(2.0), 0.7)
    v = np.array([math.cos(0.7), math.sin(0.7), 0.0])
    swings = [abs(math.remainder(math.atan2(-m[1], -m[0]) - 0.7, 2 * math.pi)) for m in
              (jittered(n0, rng) for _ in range(100))]
    assert max(swings) > math.radians(5.0)
    assert all(math.isclose(surface_heading(jittered(n0, rng), v), 0.7, abs_tol=1e-12) for _ in range(100))
    # just above the threshold the normal decides, whatever the velocity
    n = surface_normal(HEADING_MIN_INCLINATION + 1e-3, -1.0)
    assert math.isclose(surface_heading(n, [5.0, 0.0, 0.0]), -1.0, abs_tol=1e-12)


@pytest.mark.parametrize("bad, match", [
    ([0.0, 0.1, -0.99498743710662], "n_z"),
    ([0.0, 0.0, 1.01], "unit"),
    ([0.0, 0.0, 0.0], "unit"),
    ([0.0, math.nan, 1.0], "finite"),
    ([0.0, 1.0], "shape"),
])
def test_bad_normals(bad, match, library: Library) -> None:
    for call in (
        lambda: terminal_state([0, 0, 1.2], [0, 3, 0], normal=bad),
        lambda: surface_frame(normal=bad),
        lambda: surface_heading(bad),
        lambda: inclination_of(bad),
        lambda: library.query([0, 0, 1.2], [0, 3, 0], normal=bad),
    ):
        with pytest.raises(InvalidInputError, match=match):
            call()
    if match in ("n_z", "unit"):  # finite: checked at construction (non-finite ones give HOLD at step time)
        with pytest.raises(InvalidInputError, match=match):
            SurfacePrediction(0.0, [0, 0, 1.2], [0, 3, 0], normal=bad)


def test_exactly_one_of_inclination_and_normal(library: Library) -> None:
    n = surface_normal(1.0)
    for call in (
        lambda: terminal_state([0, 0, 1.2], [0, 3, 0]),
        lambda: terminal_state([0, 0, 1.2], [0, 3, 0], 1.0, normal=n),
        lambda: surface_frame(),
        lambda: surface_frame(1.0, normal=n),
        lambda: library.query([0, 0, 1.2], [0, 3, 0]),
        lambda: library.query([0, 0, 1.2], [0, 3, 0], 1.0, normal=n),
        lambda: SurfacePrediction(0.0, [0, 0, 1.2], [0, 3, 0]),
        lambda: SurfacePrediction(0.0, [0, 0, 1.2], [0, 3, 0], 1.0, normal=n),
    ):
        with pytest.raises(InvalidInputError, match="exactly one"):
            call()
    # the downward check is on n_z only: a vertical wall is valid
    assert inclination_of([0.0, -1.0, 0.0]) == math.pi / 2


def test_terminal_state_any_heading() -> None:
    """Eq. (1) is rotation-equivariant; the old call is today's formula, bitwise."""
    rng = np.random.default_rng(4)
    scan = ScanSpec()
    off, vn, vt = scan.contact_offset, scan.normal_speed, scan.tangential_speed
    for _ in range(100):
        phi = float(rng.uniform(0.0, math.pi / 2))
        p, v = rng.normal(size=3), rng.normal(size=3)
        s, c = math.sin(phi), math.cos(phi)
        old = terminal_state(p, v, phi, scan)
        want = [p[0], p[1] - off * s, p[2] + off * c, v[0], v[1] + vn * s + vt * c, v[2] - vn * c + vt * s,
                0.0, -GRAVITY * s, GRAVITY * c - GRAVITY]
        assert old.tolist() == want  # bitwise
        if phi < HEADING_MIN_INCLINATION:  # the heading is the velocity's: canonical when it is along +Y
            v = np.array([0.0, abs(v[1]), v[2]])
            old = terminal_state(p, v, phi, scan)
        np.testing.assert_allclose(terminal_state(p, v, scan=scan, normal=surface_normal(phi)), old, atol=1e-14)
        R = rz(float(rng.uniform(-math.pi, math.pi)))
        got = terminal_state(R @ p, R @ v, scan=scan, normal=R @ surface_normal(phi))
        np.testing.assert_allclose(got, rotate(old, R), atol=1e-14)


# ---------------------------------------------------------------------------------------------- prediction
def test_yaw_rate_arc_against_numerical_integration() -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        w = float(rng.choice([-1, 1]) * rng.uniform(0.05, 1.5))
        n = surface_normal(float(rng.uniform(0.3, 1.4)), float(rng.uniform(-3, 3)))
        s = SurfacePrediction(1.0, rng.normal(size=3), rng.normal(0, 2, 3), normal=n, yaw_rate=w)
        T = float(rng.uniform(-1.0, 3.0))
        # midpoint rule on the rotating velocity, written here
        m = 20000
        taus = (np.arange(m) + 0.5) * (T / m)
        vs = np.array([rz(w * tau) @ s.velocity for tau in taus[::100]])  # coarse check of the velocity
        np.testing.assert_allclose(vs[3], s.state_at(1.0 + taus[300])[1], atol=1e-12)
        c, sn = np.cos(w * taus), np.sin(w * taus)
        vx, vy, vz = s.velocity
        integral = np.array([np.sum(c * vx - sn * vy), np.sum(sn * vx + c * vy), m * vz]) * (T / m)
        p, v = s.state_at(1.0 + T)
        np.testing.assert_allclose(p, s.position + integral, atol=1e-7)
        np.testing.assert_allclose(v, rz(w * T) @ s.velocity, atol=1e-12)
        np.testing.assert_allclose(s.normal_at(1.0 + T), rz(w * T) @ n, atol=1e-15)
        assert math.isclose(s.heading_at(1.0 + T), s.heading + w * T)
        assert inclination_of(s.normal_at(1.0 + T)) == pytest.approx(s.inclination, abs=1e-7)
    # a tiny rate is continuous with the straight line; zero is the straight line, bitwise
    s = SurfacePrediction(0.0, [1.0, 2.0, 1.2], [0.3, 3.0, 0.1], 1.2)
    t = SurfacePrediction(0.0, [1.0, 2.0, 1.2], [0.3, 3.0, 0.1], 1.2, yaw_rate=1e-12)
    np.testing.assert_allclose(t.state_at(2.5)[0], s.state_at(2.5)[0], atol=1e-10)
    assert s.state_at(2.5)[0].tolist() == (s.position + s.velocity * 2.5).tolist()


def test_surface_prediction_attributes() -> None:
    phi = math.radians(65.0)
    s = SurfacePrediction(0.0, [0, 0, 1.2], [0, 3, 0], phi)
    assert s.normal.tolist() == [0.0, -math.sin(phi), math.cos(phi)] and s.heading == CANONICAL_HEADING
    assert s.inclination == phi and s.canonical
    n = surface_normal(phi, 0.4)
    t = SurfacePrediction(0.0, [0, 0, 1.2], [3, 0, 0], None, [0.1] * 3, normal=n)
    assert t.position_std.tolist() == [0.1] * 3 and math.isclose(t.heading, 0.4) and not t.canonical
    assert math.isclose(t.inclination, phi, abs_tol=1e-12)
    flat = SurfacePrediction(0.0, [0, 0, 1.2], [0, -2, 0], normal=[0.0, 0.0, 1.0])
    assert flat.inclination == 0.0 and math.isclose(flat.heading, -math.pi / 2)
    nan = SurfacePrediction(0.0, [0, 0, 1.2], [0, 3, 0], normal=[math.nan, 0, 1])  # stored, HOLD at step time
    assert math.isnan(nan.inclination)


# ---------------------------------------------------------------------------------------------- trajectory
def test_trajectory_rotated() -> None:
    rng = np.random.default_rng(6)
    lim = VehicleLimits()
    for _ in range(20):
        x0 = np.concatenate([rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3), rng.uniform(-4, 4, 3)])
        xT = np.concatenate([rng.uniform(-3, 3, 3), rng.uniform(-2, 2, 3), rng.uniform(-3, 3, 3)])
        tr = _ruckig.plan(x0, xT, lim, None)
        base = Trajectory.from_phases([_ruckig.axis_phases(tr, 1.0)])
        yaw = float(rng.uniform(-math.pi, math.pi))
        R = rz(yaw)
        rot = base.rotated(yaw)
        assert rot.yaw == yaw and base.yaw == 0.0 and rot.local().yaw == 0.0
        t = np.linspace(base.start_time - 0.3, base.end_time + 0.3, 40)
        for a, b in zip(rot.sample(t), base.sample(t), strict=True):
            np.testing.assert_allclose(a, b @ R.T, atol=1e-12)
        np.testing.assert_allclose(rot.state_at(1.2), rotate(base.state_at(1.2), R), atol=1e-12)
        np.testing.assert_allclose(rot.end_state, rotate(base.end_state, R), atol=1e-12)
        np.testing.assert_allclose(rot.tabulate(50.0)[:, 1:4], base.tabulate(50.0)[:, 1:4] @ R.T, atol=1e-12)
        np.testing.assert_array_equal(rot.knots, base.knots)
        assert rot.thrust_and_body_rate() == base.thrust_and_body_rate()
        # shifted takes d in the world frame: the same as shifting the local one by R^T d
        d = rng.normal(size=9)
        t_ref = base.end_time
        np.testing.assert_allclose(rot.shifted(d, t_ref).sample(t)[0],
                                   base.shifted(rotate(d, R.T), t_ref).sample(t)[0] @ R.T, atol=1e-12)
        np.testing.assert_allclose(rot.shifted(d, t_ref).state_at(t_ref), rot.state_at(t_ref) + d, atol=1e-12)
        np.testing.assert_allclose(rot.trimmed(1.4).sample(t[t > 1.4])[1], rot.sample(t[t > 1.4])[1], atol=1e-12)
        assert rot.trimmed(1.4).yaw == yaw
        # rotating back is the identity, and yaw 0 is exactly the stored phases
        np.testing.assert_allclose(rot.rotated(-yaw).sample(t)[0], base.sample(t)[0], atol=0)
        assert base.rotated(0.0).sample(t)[0].tolist() == base.sample(t)[0].tolist()


# ---------------------------------------------------------------------------------------------- library
def test_query_any_heading_is_the_rotated_canonical_query(library: Library) -> None:
    rng = np.random.default_rng(7)
    for _ in range(60):
        phi = float(rng.uniform(math.radians(12), math.radians(88)))
        p = np.array([rng.normal(), rng.normal(), rng.uniform(0.6, 1.9)])
        v = np.array([rng.normal(0, 0.2), rng.uniform(1, 4), rng.normal(0, 0.2)])
        canon = library.lookup(p, v, phi)
        # the canonical normal path agrees with the inclination path
        via_normal = library.lookup(p, v, normal=surface_normal(phi))
        np.testing.assert_allclose(via_normal.states, canon.states, atol=1e-9)
        assert via_normal.cells == canon.cells or np.allclose([w for _, w in via_normal.cells],
                                                               [w for _, w in canon.cells], atol=1e-9)
        R = rz(float(rng.uniform(-math.pi, math.pi)))
        got = library.lookup(R @ p, R @ v, normal=R @ surface_normal(phi))
        np.testing.assert_allclose(got.states, rotate(canon.states, R), atol=1e-9)
        np.testing.assert_allclose(got.cover, canon.cover, atol=1e-9)
        np.testing.assert_allclose(got.surface_position, R @ p, atol=0)
        assert got.lookup == canon.lookup and got.extrapolated == canon.extrapolated
        assert got.states[0] == pytest.approx(terminal_state(R @ p, R @ v, normal=R @ surface_normal(phi)),
                                              abs=1e-12)


def test_query_warns_lookup_does_not(library: Library) -> None:
    top = float(library.grid["height"][-1])
    with pytest.warns(LodwWarning, match="extrapolated"):
        q = library.query([0.0, 0.0, top + 0.5], [0.0, 3.0, 0.0], 1.2)
    assert q.extrapolated
    with pytest.warns(LodwWarning, match="below the ground"):
        library.query([0.0, 0.0, -2.0], [0.0, 3.0, 0.0], 1.2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        q = library.lookup([0.0, 0.0, top + 0.5], [0.0, 3.0, 0.0], 1.2)
        assert q.extrapolated
        library.lookup([0.0, 0.0, -2.0], [0.0, 3.0, 0.0], 1.2)
        library.query([0.0, 0.0, 1.2], [0.0, 3.0, 0.0], 1.2)  # inside the grid: no warning
    assert library.lookup([0.0, 0.0, 1.2], [0.0, 3.0, 0.0], 1.2).states.tolist() == \
        library.query([0.0, 0.0, 1.2], [0.0, 3.0, 0.0], 1.2).states.tolist()


# ---------------------------------------------------------------------------------------------- planner
def approach(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A random problem near the paper's approach, canonical heading: (quad state, p_s, v_s, normal)."""
    phi = math.radians(rng.uniform(55.0, 75.0))
    speed = float(rng.uniform(1.5, 3.0))
    p_s = np.array([rng.normal(0, 0.1), rng.normal(0, 0.1), 1.2])
    v_s = np.array([rng.normal(0, 0.05), speed, rng.normal(0, 0.05)])
    x = np.zeros(9)
    x[0:3] = p_s + [rng.normal(0, 0.1), -3.0, rng.uniform(0.8, 1.0)]
    x[3:6] = v_s + rng.normal(0, 0.1, 3)
    x[6:9] = rng.normal(0, 0.3, 3)
    return x, p_s, v_s, surface_normal(phi)


def assert_same_plan(a, b, R: np.ndarray) -> None:
    """``b`` is ``a`` rotated by ``R``: status, k, T_f, the trajectory at many times, waypoints, target."""
    assert a.status == b.status and a.k == b.k, (a.status, b.status, a.reason, b.reason)
    if a.trajectory is None:
        assert b.trajectory is None
        return
    assert abs(a.T_f - b.T_f) < 1e-9
    t = np.linspace(a.time, a.end_time + 0.1, 101)
    sa, sb = a.trajectory.sample(t), b.trajectory.sample(t)
    for x, y in zip(sa[:3], sb[:3], strict=True):
        np.testing.assert_allclose(y, x @ R.T, atol=YAW_TOL)
    # the jerk jumps at phase boundaries: compare it away from them (knots of the two differ by rounding)
    knots = np.concatenate([a.trajectory.knots, b.trajectory.knots])
    away = np.min(np.abs(t[:, None] - knots[None, :]), axis=1) > 1e-9
    np.testing.assert_allclose(sb[3][away], sa[3][away] @ R.T, atol=YAW_TOL)
    np.testing.assert_allclose(b.waypoints, rotate(a.waypoints, R), atol=YAW_TOL)
    np.testing.assert_allclose(b.target, rotate(a.target, R), atol=YAW_TOL)


def test_plan_is_yaw_invariant(library: Library) -> None:
    """>= 50 random yaws and problems: the rotated problem gives the rotated plan (also with a jittered normal)."""
    rng = np.random.default_rng(8)
    planned = 0
    for trial in range(60):
        x, p_s, v_s, n = approach(rng)
        if trial % 2:
            n = jittered(n, rng)
        yaw = float(rng.uniform(-math.pi, math.pi))
        R = rz(yaw)
        a = Planner(library, settings=EXACT).step(0.0, x, SurfacePrediction(0.0, p_s, v_s, normal=n))
        b = Planner(library, settings=EXACT).step(0.0, rotate(x, R), SurfacePrediction(0.0, R @ p_s, R @ v_s,
                                                                                         normal=R @ n))
        assert_same_plan(a, b, R)
        if a.trajectory is not None:
            assert abs(math.remainder(b.frame_yaw - a.frame_yaw - yaw, 2 * math.pi)) < 1e-12
        planned += a.status == PlanStatus.PLANNED
    assert planned >= 50


def test_replanning_is_yaw_invariant_with_jitter(library: Library) -> None:
    """Whole 30 Hz approaches with a jittering normal (complementary steps included): frame by frame the same."""
    rng = np.random.default_rng(9)
    statuses = set()
    for _ in range(4):
        x, p_s, v_s, n0 = approach(rng)
        yaw = float(rng.uniform(-math.pi, math.pi))
        R = rz(yaw)
        pa, pb = Planner(library, settings=EXACT), Planner(library, settings=EXACT)
        xa = x
        t = 0.0
        for _ in range(60):
            n = jittered(n0, rng)
            p_now = p_s + v_s * t + rng.uniform(-0.05, 0.05, 3)
            a = pa.step(t, xa, SurfacePrediction(t, p_now, v_s, normal=n))
            b = pb.step(t, rotate(xa, R), SurfacePrediction(t, R @ p_now, R @ v_s, normal=R @ n))
            assert_same_plan(a, b, R)
            statuses.add(a.status)
            if a.status in (PlanStatus.ATTITUDE_STAGE, PlanStatus.HOLD):
                break
            t += 1.0 / 30.0
            xa = a.trajectory.state_at(t) + rng.normal(0, [0.02] * 3 + [0.03] * 3 + [0.1] * 3)
    assert {PlanStatus.PLANNED, PlanStatus.ATTITUDE_STAGE} <= statuses


def test_old_calls_equal_the_canonical_normal_path(library: Library) -> None:
    rng = np.random.default_rng(10)
    for method in ("ow", "te"):
        for _ in range(8):
            x, p_s, v_s, n = approach(rng)
            phi = math.acos(n[2])
            old = Planner(library, method=method, settings=EXACT).step(0.0, x, SurfacePrediction(0.0, p_s, v_s, phi))
            new = Planner(library, method=method, settings=EXACT).step(0.0, x, SurfacePrediction(
                0.0, p_s, v_s, normal=surface_normal(phi)))
            assert old.frame_yaw == 0.0 and new.frame_yaw == 0.0 and old.trajectory.yaw == 0.0
            assert_same_plan(old, new, np.eye(3))


def test_turning_car_terminal_state(library: Library) -> None:
    """With a yaw rate the plan ends in eq. (1) at the surface (and its normal) predicted for the rendezvous."""
    rng = np.random.default_rng(11)
    ok = 0
    for _ in range(6):
        x, p_s, v_s, n = approach(rng)
        psi = float(rng.uniform(-math.pi, math.pi))
        R = rz(psi - math.pi / 2)
        surf = SurfacePrediction(0.0, R @ p_s, R @ v_s, normal=R @ n, yaw_rate=float(rng.uniform(-0.3, 0.3)))
        for method in ("ow", "te"):
            res = Planner(library, method=method, settings=EXACT).step(0.0, rotate(x, R), surf)
            if res.status != PlanStatus.PLANNED:
                continue
            ok += 1
            end = res.end_time
            want = terminal_state(*surf.state_at(end), normal=surf.normal_at(end))
            np.testing.assert_allclose(res.target, want, atol=1e-9)
            np.testing.assert_allclose(res.trajectory.end_state, want, atol=1e-8)
            np.testing.assert_allclose(res.trajectory.state_at(0.0), rotate(x, R), atol=1e-8)
    assert ok >= 8


def test_flat_roof_plan(library: Library) -> None:
    """A flat roof (n = e3) at any heading: the heading comes from the velocity; yaw invariant too."""
    rng = np.random.default_rng(12)
    for _ in range(4):
        x, p_s, v_s, _ = approach(rng)
        x[2] = 1.2 + 1.0
        psi = float(rng.uniform(-math.pi, math.pi))
        R = rz(psi - math.pi / 2)
        surf = SurfacePrediction(0.0, R @ p_s, R @ v_s, normal=[0.0, 0.0, 1.0])
        assert abs(math.remainder(surf.heading - math.atan2((R @ v_s)[1], (R @ v_s)[0]), 2 * math.pi)) < 1e-12
        res = Planner(library, settings=EXACT).step(0.0, rotate(x, R), surf)
        canon = Planner(library, settings=EXACT).step(0.0, x, SurfacePrediction(0.0, p_s, v_s, normal=[0, 0, 1.0]))
        assert_same_plan(canon, res, R)
        if res.status == PlanStatus.PLANNED:
            np.testing.assert_allclose(res.target, terminal_state(*surf.state_at(res.end_time), normal=[0, 0, 1.0]),
                                       atol=1e-9)


def test_jittering_normal_hits_the_cache(library: Library) -> None:
    """30 Hz approaches with 0.5 deg of normal noise at a random heading: a handful of lookups in all.

    Every PLANNED result also ends in eq. (1) for its (noisy) normal and keeps the box limits in its
    heading frame: the quantised chain is carried to the exact target by Property 2 with d_a != 0.
    """
    rng = np.random.default_rng(13)
    counting = CountingLibrary(library.data)
    planner = Planner(counting, settings=EXACT)
    lim = planner.limits
    steps = planned = 0
    for _ in range(3):
        planner.reset()
        x, p_s, v_s, n0 = approach(rng)
        v_s[2] = 0.0  # a level road: the height key stays put, only the normal jitters
        R = rz(float(rng.uniform(-math.pi, math.pi)))
        p_s, v_s, n0, x = R @ p_s, R @ v_s, R @ n0, rotate(x, R)
        t = 0.0
        for _ in range(90):
            surf = SurfacePrediction(t, p_s + v_s * t, v_s, normal=jittered(n0, rng))
            res = planner.step(t, x, surf)
            steps += 1
            if res.status == PlanStatus.PLANNED and not res.state_outside_limits:
                planned += 1
                end = res.end_time
                np.testing.assert_allclose(res.trajectory.end_state, terminal_state(*surf.state_at(end),
                                                                                    normal=surf.normal), atol=1e-8)
                np.testing.assert_allclose(res.trajectory.state_at(t), x, atol=1e-8)
                ts = np.linspace(t, end, 400)
                back = rz(-res.frame_yaw)
                _, v, a, _ = res.trajectory.sample(ts)
                assert np.all(np.abs(v @ back.T) <= np.asarray(lim.max_velocity) + 1e-9)
                assert np.all(a @ back.T <= np.asarray(lim.max_acceleration) + 1e-9)
                assert np.all(a @ back.T >= np.asarray(lim.min_acceleration) - 1e-9)
                assert res.trajectory.sample(ts)[0][:, 2].min() >= lim.min_height - 1e-9
            if res.status in (PlanStatus.ATTITUDE_STAGE, PlanStatus.HOLD):
                break
            t += 1.0 / 30.0
            x = res.trajectory.state_at(t) + rng.normal(0, [0.02] * 3 + [0.03] * 3 + [0.1] * 3)
    assert steps >= 100 and planned >= 0.5 * steps
    assert counting.lookups == planner.cache_misses <= 8, counting.lookups


def test_cli_heading_options(library: Library) -> None:
    from click.testing import CliRunner
    from lodw_cli.main import cli

    runner = CliRunner()
    psi = math.radians(30.0)
    n = surface_normal(math.radians(70.0), psi)
    v = [3.0 * math.cos(psi), 3.0 * math.sin(psi), 0.0]
    common = ["--surface-position", "0.5", "-1", "1.2", "--surface-velocity", *map(str, v), "--json"]
    by_normal = runner.invoke(cli, ["query", "--normal", *map(repr, n.tolist()), *common])
    by_heading = runner.invoke(cli, ["query", "--inclination-deg", "70", "--heading-deg", "30", *common])
    assert by_normal.exit_code == 0 and by_heading.exit_code == 0, by_normal.output
    want = library.lookup([0.5, -1, 1.2], v, normal=n).states
    for r in (by_normal, by_heading):
        np.testing.assert_allclose(json.loads(r.output)["states"], want, atol=1e-12)
    # the default heading is the canonical call
    canon = runner.invoke(cli, ["query", "--inclination-deg", "70", "--heading-deg", "90", *common[:4],
                                "--surface-velocity", "0", "3", "0", "--json"])
    assert json.loads(canon.output)["states"] == library.query([0.5, -1, 1.2], [0, 3, 0],
                                                               math.radians(70)).states.tolist()
    res = runner.invoke(cli, ["plan", "--quad-state", "0", "-3", "2.1", "0", "3", "0", "0", "0", "0",
                              "--inclination-deg", "70", "--heading-deg", "30", "--surface-position", "0", "0", "1.2",
                              "--surface-velocity", *map(str, v), "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["frame_yaw"] == pytest.approx(math.radians(30.0 - 90.0))
    bads = (["--normal", "0", "0", "1", "--inclination-deg", "3"], ["--normal", "0", "0", "1", "--heading-deg", "3"],
            [], ["--normal", "0", "0", "-1"], ["--normal", "0", "0", "2"],
            ["--inclination-deg", "70", "--heading-deg", "nan"])
    for bad in bads:
        r = runner.invoke(cli, ["query", *bad, *common])
        assert r.exit_code == 2 and r.output.count("\n") == 1 and "lodw: error:" in r.output, (bad, r.output)
