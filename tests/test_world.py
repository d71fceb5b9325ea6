"""The car (lodwlib.sim.world): the slow speed error, the bumps, the curve, the wind, and the old car bitwise."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm

from lodwlib import InvalidInputError, Library
from lodwlib.estimator import Detection
from lodwlib.sim import Scenario, run_trial
from lodwlib.sim.plant import SagittalPlant
from lodwlib.sim.world import CarWorld, TruthEstimator, bump_transition, ou_transition


# ------------------------------------------------------------------------------------ the old car, verbatim
class OldCarWorld:
    """``CarWorld`` as it was before the speed error, bumps and curve (``git show d4c9035:lodwlib/sim/world.py``)."""

    def __init__(self, sc: Scenario, rng: np.random.Generator) -> None:
        self.sc, self.rng = sc, rng
        psi = sc.heading - math.pi / 2
        c, s = math.cos(psi), math.sin(psi)
        H = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.direction = H[:, 1].copy()
        phi = sc.inclination
        self.normal = H @ np.array([0.0, -math.sin(phi), math.cos(phi)])
        self.tangent = H @ np.array([0.0, math.cos(phi), math.sin(phi)])
        self.position = np.array([0.0, 0.0, sc.height])
        self.nominal = 0.0
        self.offset = np.zeros(3)
        self.redraw()
        self.wind_seed = int(rng.integers(2**32))

    @property
    def velocity(self) -> np.ndarray:
        return self.direction * self.nominal + self.offset

    def redraw(self) -> None:
        along = self.rng.uniform(-self.sc.vel_fluct_y, self.sc.vel_fluct_y)
        up = self.rng.uniform(-self.sc.vel_fluct_z, self.sc.vel_fluct_z)
        self.offset = self.direction * along + np.array([0.0, 0.0, 1.0]) * up

    def advance(self, dt: float) -> None:
        target, step, v0 = self.sc.speed, self.sc.car_acceleration * dt, self.nominal
        v1 = min(v0 + step, target) if target >= v0 else max(v0 - step, target)
        self.position = self.position + self.direction * (0.5 * (v0 + v1) * dt) + self.offset * dt
        self.nominal = v1

    def detect(self, t: float) -> Detection:
        sc, d = self.sc, self.sc.detect_noise
        along, up = self.rng.uniform(-d, d), self.rng.uniform(-d, d)
        position = self.position + self.direction * along + np.array([0.0, 0.0, 1.0]) * up
        normal = self.normal
        if sc.normal_noise_deg > 0.0:
            tilt = self.rng.normal(scale=math.radians(sc.normal_noise_deg), size=2)
            across = np.cross(normal, self.tangent)
            normal = normal + tilt[0] * self.tangent + tilt[1] * across
            normal = normal / math.sqrt(float(normal @ normal))
        return Detection(time=t, position=position, normal=normal, position_std=d / math.sqrt(3.0),
                         normal_std=math.radians(sc.normal_noise_deg) if sc.normal_noise_deg > 0.0 else None)


@pytest.mark.parametrize("changes", [{}, {"heading_deg": 30.0, "normal_noise_deg": 2.0}, {"speed": -1.0},
                                     {"heading_deg": 200.0, "vel_fluct_y": 0.0, "speed": 0.2}])
def test_without_the_slow_processes_the_car_is_bitwise_the_old_one(changes) -> None:
    """fluct_std = bump_std = 0, yaw_rate = 0: every position, velocity, detection and draw as before."""
    sc = Scenario(fluct_std=0.0, bump_std=0.0, yaw_rate=0.0, **changes)
    for seed in range(3):
        new, old = CarWorld(sc, np.random.default_rng(seed)), OldCarWorld(sc, np.random.default_rng(seed))
        assert new.wind_seed == old.wind_seed
        for k in range(200):
            dn, do = new.detect(k / 30), old.detect(k / 30)
            for f in ("position", "normal", "position_std"):
                np.testing.assert_array_equal(getattr(dn, f), getattr(do, f))
            assert dn.normal_std == do.normal_std
            new.redraw(), old.redraw()
            for _ in range(20):
                new.advance(1 / 600), old.advance(1 / 600)
            for f in ("position", "velocity", "normal", "tangent", "direction"):
                np.testing.assert_array_equal(getattr(new, f), getattr(old, f))
        assert new.rng.bit_generator.state == old.rng.bit_generator.state


def test_the_slow_processes_do_not_touch_the_car_stream() -> None:
    """The speed error and the bumps draw from their own children: the jitter and detections are the old ones."""
    base, busy = Scenario(fluct_std=0.0, bump_std=0.0), Scenario(fluct_std=0.5, bump_std=0.05, yaw_rate=0.3)
    a, b = CarWorld(base, np.random.default_rng(4)), CarWorld(busy, np.random.default_rng(4))
    assert a.wind_seed == b.wind_seed
    for k in range(60):
        da, db = a.detect(k / 30), b.detect(k / 30)
        # detection offsets from the true point: the same draws (the direction turns on the curve)
        off_a = float((da.position - a.position) @ a.direction), float(da.position[2] - a.position[2])
        off_b = float((db.position - b.position) @ b.direction), float(db.position[2] - b.position[2])
        assert off_a == pytest.approx(off_b, abs=1e-12)
        a.redraw(), b.redraw()
        assert a.jitter_along == b.jitter_along and a.jitter_up == b.jitter_up
        for _ in range(20):
            a.advance(1 / 600), b.advance(1 / 600)
    # and each slow process has its own child: the bumps do not depend on the speed error's settings
    c = CarWorld(Scenario(fluct_std=0.0, bump_std=0.05), np.random.default_rng(4))
    d = CarWorld(Scenario(fluct_std=0.9, bump_std=0.05), np.random.default_rng(4))
    for _ in range(500):
        c.advance(1 / 600), d.advance(1 / 600)
    assert c.bump == d.bump and c.bump_rate == d.bump_rate


# ------------------------------------------------------------------------------------ the speed error
def test_ou_exact_discretisation() -> None:
    for dt, tau in ((1 / 600, 1.0), (0.05, 0.3), (2.0, 0.5)):
        a, b = ou_transition(dt, tau)
        assert a == pytest.approx(math.exp(-dt / tau), rel=1e-15)
        assert a * a + b * b == pytest.approx(1.0, rel=1e-14)  # the stationary variance is kept
        # k steps of dt are one step of k dt: correlation a^k and variance 1 - a^(2k)
        a3, b3 = ou_transition(3 * dt, tau)
        assert a**3 == pytest.approx(a3, rel=1e-12)
        assert b**2 * (1 + a**2 + a**4) == pytest.approx(b3**2, rel=1e-12)


def _autocorrelation(x: np.ndarray, lag: int) -> float:
    x = x - x.mean()
    return float((x[:-lag] @ x[lag:]) / (x @ x) * len(x) / (len(x) - lag))


def test_speed_error_statistics() -> None:
    """Stationary std and the autocorrelation e^-1 at lag tau over a long seeded run (started stationary)."""
    sc = Scenario(fluct_std=0.3, fluct_tau=1.0, bump_std=0.0, speed=0.0, vel_fluct_y=0.0, vel_fluct_z=0.0)
    dt, steps = 0.05, 80_000  # 4000 tau: the std's standard error is ~1.6 %, the correlation's ~0.02
    car = CarWorld(sc, np.random.default_rng(11))
    xs = np.empty(steps)
    for k in range(steps):
        car.advance(dt)
        xs[k] = car.speed_error
    assert xs.std() == pytest.approx(0.3, rel=0.06)
    assert _autocorrelation(xs, int(round(sc.fluct_tau / dt))) == pytest.approx(math.exp(-1.0), abs=0.06)
    # started from the stationary distribution: the first value over many seeds has std fluct_std
    first = [CarWorld(sc, np.random.default_rng(s)).speed_error for s in range(3000)]
    assert np.std(first) == pytest.approx(0.3, rel=0.06) and abs(np.mean(first)) < 0.02
    # the speed error is part of the velocity, and the position integrates it (trapezoid rule)
    car = CarWorld(sc, np.random.default_rng(12))
    p0, x0 = car.position.copy(), car.speed_error
    car.advance(1 / 600)
    np.testing.assert_allclose(car.velocity, car.direction * car.speed_error, atol=1e-15)
    np.testing.assert_allclose(car.position - p0, car.direction * 0.5 * (x0 + car.speed_error) / 600, atol=1e-15)


# ------------------------------------------------------------------------------------ the bumps
def test_bump_transition_is_exact() -> None:
    """Phi = expm(A dt); Q = int_0^dt e^{As} B B^T e^{A^T s} ds (numerically); Phi Sigma Phi^T + Q = Sigma."""
    for dt, tau in ((1 / 600, 0.3), (0.05, 0.3), (0.7, 0.2)):
        w = 1.0 / tau
        A = np.array([[0.0, 1.0], [-w * w, -2.0 * w]])
        q = 4.0 * w**3  # white-noise intensity of the unit-variance process (var(b) = q / (4 w^3))
        Sigma = np.diag([1.0, w * w])
        phi, L = bump_transition(dt, tau)
        np.testing.assert_allclose(phi, expm(A * dt), rtol=1e-12, atol=1e-15)
        Q = quad_vec(lambda s, A=A, q=q: expm(A * s) @ np.diag([0.0, q]) @ expm(A * s).T, 0.0, dt,
                     epsabs=1e-16, epsrel=1e-12)[0]
        np.testing.assert_allclose(L @ L.T, Q, rtol=1e-8, atol=1e-14)
        np.testing.assert_allclose(phi @ Sigma @ phi.T + L @ L.T, Sigma, rtol=1e-12, atol=1e-14)
        assert L[0, 1] == 0.0 and L[0, 0] > 0.0 and L[1, 1] > 0.0


def test_bump_statistics_and_consistency() -> None:
    """Stationary std of b and b', the autocorrelation (1 + 1) e^-1 at lag tau, and the velocity is the rate."""
    tau, std = 0.3, 0.02
    sc = Scenario(fluct_std=0.0, bump_std=std, bump_tau=tau, speed=0.0, vel_fluct_y=0.0, vel_fluct_z=0.0)
    dt, steps = 0.015, 100_000  # 5000 tau
    car = CarWorld(sc, np.random.default_rng(5))
    b, r = np.empty(steps), np.empty(steps)
    for k in range(steps):
        car.advance(dt)
        b[k], r[k] = car.bump, car.bump_rate
    assert b.std() == pytest.approx(std, rel=0.06)
    assert r.std() == pytest.approx(std / tau, rel=0.06)
    assert _autocorrelation(b, int(round(tau / dt))) == pytest.approx(2.0 / math.e, abs=0.06)
    assert abs(np.corrcoef(b, r)[0, 1]) < 0.05  # b and b' are uncorrelated at the same time
    # the contact point's height is height + b; its vertical velocity b' integrates to the displacement
    fine = CarWorld(sc, np.random.default_rng(6))
    z0, h, v_prev, integral = fine.position[2], 1 / 600, fine.velocity[2], 0.0
    assert z0 == pytest.approx(sc.height + fine.bump, abs=1e-15)
    for _ in range(600):
        fine.advance(h)
        v = fine.velocity[2]
        integral += 0.5 * (v_prev + v) * h
        v_prev = v
        assert fine.velocity[2] == fine.bump_rate
    # b' is rough (white noise drives b''): the trapezoid rule is off by ~1e-4 m rms over 600 steps, against a
    # displacement of ~0.02 m that a velocity without b' would miss entirely
    assert abs(fine.position[2] - z0) > 5e-3
    assert fine.position[2] - z0 == pytest.approx(integral, abs=1e-3)
    assert fine.position[2] == pytest.approx(sc.height + fine.bump, abs=1e-15)


# ------------------------------------------------------------------------------------ the curve
@pytest.mark.parametrize("yaw_rate, heading_deg, fluct", [(0.4, 90.0, 0.0), (-0.25, 17.0, 0.0), (0.3, -60.0, 0.3)])
def test_curve_is_a_circle_of_radius_speed_over_yaw_rate(yaw_rate, heading_deg, fluct) -> None:
    """The path is the circle of radius v / omega through the start, left of it for omega > 0, from rest on
    (speed errors and the along-track jitter move the car along it); u, the normal and the tangent turn with it."""
    speed = 3.0
    sc = Scenario(speed=speed, yaw_rate=yaw_rate, heading_deg=heading_deg, fluct_std=fluct, bump_std=0.0,
                  vel_fluct_z=0.0)
    car = CarWorld(sc, np.random.default_rng(2))
    R = speed / yaw_rate
    psi = math.radians(heading_deg)
    u0 = np.array([math.cos(psi), math.sin(psi), 0.0])
    left = np.array([-u0[1], u0[0], 0.0])
    centre = car.position + R * left
    phi = sc.inclination
    for _ in range(300):  # 10 s: the ramp (2 s) and more than a full turn at 0.4 rad/s
        car.redraw()
        for _ in range(sc.substeps):
            car.advance(sc.dt)
        rel = car.position - centre
        assert math.hypot(rel[0], rel[1]) == pytest.approx(abs(R), abs=1e-9)
        assert car.position[2] == sc.height
        np.testing.assert_allclose(car.direction, [math.cos(car.yaw), math.sin(car.yaw), 0.0], atol=1e-15)
        assert abs(float(car.direction @ rel)) < 1e-9 * abs(R)  # moving along the circle
        assert float(np.linalg.norm(car.normal)) == pytest.approx(1.0, abs=1e-15)
        assert car.normal[2] == pytest.approx(math.cos(phi), abs=1e-15)  # the inclination is kept
        horiz = car.normal[:2] / math.hypot(*car.normal[:2])
        np.testing.assert_allclose(horiz, -car.direction[:2], atol=1e-12)  # the window faces backwards
        assert abs(float(car.tangent @ car.normal)) < 1e-15
        if car.nominal == speed and fluct == 0.0:
            assert car.yaw_rate == pytest.approx(yaw_rate * (1.0 + car.jitter_along / speed), abs=1e-12)


def test_curve_yaws_by_the_curvature_times_the_distance() -> None:
    """Without jitter and speed error: the yaw grows as kappa s, s = 3 m of ramp (2 s) + 3 m/s after it."""
    sc = Scenario(speed=3.0, yaw_rate=0.4, fluct_std=0.0, bump_std=0.0, vel_fluct_y=0.0, vel_fluct_z=0.0)
    car = CarWorld(sc, np.random.default_rng(0))
    for _ in range(6000):  # 10 s
        car.advance(1 / 600)
    assert car.yaw - sc.heading == pytest.approx(0.4 / 3.0 * (3.0 + 3.0 * 8.0), rel=1e-9)
    assert car.yaw_rate == pytest.approx(0.4, rel=1e-12)
    np.testing.assert_allclose(car.velocity, 3.0 * car.direction, atol=1e-15)
    still = CarWorld(Scenario(speed=0.0, yaw_rate=0.4), np.random.default_rng(0))
    assert still.curvature == 0.0 and still.yaw_rate == 0.0  # a car at rest does not turn


def test_truth_estimator_follows_the_car_on_a_curve() -> None:
    """The oracle reports the yaw rate: its prediction 1 s ahead (the planner's arc) is where the car gets to."""
    sc = Scenario(speed=3.0, yaw_rate=0.3, fluct_std=0.0, bump_std=0.0, vel_fluct_y=0.0, vel_fluct_z=0.0)
    car = CarWorld(sc, np.random.default_rng(0))
    for _ in range(3 * 600):  # past the ramp
        car.advance(1 / 600)
    pred = TruthEstimator(car).predict(3.0)
    assert pred.yaw_rate == pytest.approx(0.3, abs=1e-12)
    for _ in range(600):
        car.advance(1 / 600)
    x = pred.state_at(4.0)
    np.testing.assert_allclose(x[0], car.position, atol=1e-6)
    np.testing.assert_allclose(x[1], car.velocity, atol=1e-6)
    straight = TruthEstimator(CarWorld(Scenario(yaw_rate=0.0), np.random.default_rng(0))).predict(0.0)
    assert straight.yaw_rate == 0.0


def test_truth_estimator_predicts_from_the_worlds_time_without_the_jitter() -> None:
    """Asked for a later time (a controller predicting to when its setpoint acts), the oracle extrapolates from the
    world's own time; the frame-to-frame jitter (white) is not in its velocity, the slow speed error and the bump
    rate are."""
    sc = Scenario(speed=2.0, vel_fluct_y=0.5, vel_fluct_z=0.2, fluct_std=0.3, bump_std=0.02)
    car = CarWorld(sc, np.random.default_rng(3))
    for _ in range(2 * 600):
        car.advance(1 / 600)
    assert car.time == pytest.approx(2.0)
    car.redraw()
    np.testing.assert_allclose(car.velocity - car.predictable_velocity, car.offset, atol=1e-12)
    assert np.linalg.norm(car.offset) > 0.0
    np.testing.assert_allclose(car.predictable_velocity,
                               car.direction * (car.nominal + car.speed_error) + [0.0, 0.0, car.bump_rate])
    oracle = TruthEstimator(car)
    now, later = oracle.predict(car.time), oracle.predict(car.time + 0.05)
    np.testing.assert_array_equal(now.position, car.position)
    assert later.time == pytest.approx(car.time + 0.05)
    np.testing.assert_allclose(later.position, car.position + 0.05 * car.predictable_velocity, atol=1e-12)
    # with every random process off the prediction is where the car gets to
    calm = CarWorld(Scenario(speed=2.0, vel_fluct_y=0.0, vel_fluct_z=0.0, fluct_std=0.0, bump_std=0.0),
                    np.random.default_rng(0))
    for _ in range(3 * 600):
        calm.advance(1 / 600)
    pred = TruthEstimator(calm).predict(calm.time + 0.2)
    for _ in range(120):
        calm.advance(1 / 600)
    np.testing.assert_allclose(pred.position, calm.position, atol=1e-9)


# ------------------------------------------------------------------------------------ the wind
class WindRecorder:
    """A sagittal plant that records the wind it is given (a plant factory: ``(scenario, rng) -> plant``)."""

    def __init__(self, sc: Scenario, rng: np.random.Generator) -> None:
        self.plant = SagittalPlant(heading=sc.heading)
        self.winds: list[np.ndarray] = []
        self.mass = self.plant.mass
        self.thrust_time_constant = self.plant.thrust_time_constant

    def make_wind(self, mean, direction, seed):
        return self.plant.make_wind(mean, direction, seed)

    def reset(self, *args) -> None:
        self.plant.reset(*args)

    def step(self, thrust, attitude, dt, wind, body_rate=None) -> None:
        self.winds.append(np.array(wind))
        self.plant.step(thrust, attitude, dt, wind)

    def state(self):
        return self.plant.state()


@pytest.fixture(scope="module")
def library() -> Library:
    return Library.open()


@pytest.mark.parametrize("heading_deg, wind_dir_deg, want_deg", [(90.0, None, -90.0), (30.0, None, 210.0),
                                                                (30.0, 0.0, 0.0), (90.0, 135.0, 135.0)])
def test_wind_direction_convention(library, heading_deg, wind_dir_deg, want_deg) -> None:
    """None: a headwind (against the start direction of travel); otherwise the yaw the wind blows towards."""
    sc = Scenario.idealised(heading_deg=heading_deg, wind_dir_deg=wind_dir_deg, wind=2.0, timeout=0.3, speed=0.2)
    want = np.array([math.cos(math.radians(want_deg)), math.sin(math.radians(want_deg)), 0.0])
    np.testing.assert_allclose(CarWorld(sc, np.random.default_rng(0)).wind_direction(), want, atol=1e-15)
    plants: list[WindRecorder] = []

    def factory(s, rng):
        plants.append(WindRecorder(s, rng))
        return plants[-1]

    run_trial("ow+tr", sc, 0, 0, library, plant=factory)
    winds = np.array(plants[0].winds)
    assert len(winds) > 100
    np.testing.assert_allclose(winds / np.linalg.norm(winds, axis=1, keepdims=True), np.tile(want, (len(winds), 1)),
                               atol=1e-12)
    along = winds @ want  # the mean 2 m/s and three gusts of 20 % each
    assert np.all(np.abs(along - 2.0) <= 0.6 * 2.0 + 1e-12) and along.std() > 0.01


# ------------------------------------------------------------------------------------ the settings
def test_car_and_sensor_fields_are_validated() -> None:
    bad = {"fluct_std": -0.1, "fluct_tau": 0.0, "bump_std": math.inf, "bump_tau": -1.0, "yaw_rate": 11.0,
           "wind_dir_deg": 400.0, "position_noise": -1.0, "velocity_noise": math.nan, "attitude_noise_deg": 45.0,
           "acceleration_noise": -0.2, "state_latency": -0.01, "detection_latency": 2.0, "compute_delay": "x",
           "detection_rate": 0.0}
    for name, value in bad.items():
        with pytest.raises(InvalidInputError, match=name):
            Scenario(**{name: value})
    with pytest.raises(InvalidInputError, match="detection_rate"):
        Scenario(detection_rate=601.0)  # above the integration rate
    assert Scenario(wind_dir_deg=math.nan).wind_dir_deg is None and Scenario().wind_dir_deg is None
    assert Scenario(wind_dir_deg=np.float64(10)).wind_dir_deg == 10.0
    with pytest.raises(InvalidInputError, match="wind_dir_deg"):
        Scenario(wind_dir_deg=True)
    sc = Scenario(wind_dir_deg=45.0, yaw_rate=-0.2)
    assert Scenario.from_dict(sc.to_dict()) == sc


def test_idealised_and_scaled_scenarios() -> None:
    ideal = Scenario.idealised()
    for name in ("fluct_std", "bump_std", "position_noise", "velocity_noise", "attitude_noise_deg",
                 "acceleration_noise", "state_latency", "detection_latency", "compute_delay", "yaw_rate"):
        assert getattr(ideal, name) == 0.0, name
    assert ideal.detection_rate == ideal.rate and Scenario.idealised(rate=50.0).detection_rate == 50.0
    assert Scenario.idealised(bump_std=0.01).bump_std == 0.01
    d = Scenario()
    assert (d.fluct_std, d.fluct_tau, d.bump_std, d.bump_tau) == (0.3, 1.0, 0.02, 0.3)
    half = d.scale_sensors(state_noise=0.5, latency=2.0)
    assert half.position_noise == 0.01 and half.velocity_noise == 0.025 and half.attitude_noise_deg == 0.5
    assert half.acceleration_noise == 0.1
    assert half.state_latency == 0.04 and half.detection_latency == 0.1 and half.compute_delay == 2 / 30
    assert half.detect_noise == d.detect_noise and half.detection_rate == d.detection_rate
    exact = d.scale_sensors(0.0, 0.0)
    assert exact.position_noise == exact.state_latency == exact.compute_delay == 0.0
    for kw in ({"state_noise": -1.0}, {"latency": math.nan}):
        with pytest.raises(InvalidInputError, match=next(iter(kw))):
            d.scale_sensors(**kw)


def test_a_curve_needs_a_3d_plant(library) -> None:
    with pytest.raises(InvalidInputError, match="yaw_rate"):
        run_trial("ow+tr", Scenario(yaw_rate=0.2), 0, 0, library)
