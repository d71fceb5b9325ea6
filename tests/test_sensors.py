"""What the controller is told (lodwlib.sim.sensors and the trial's queues): noise, latency, late detections,
the compute delay, and the idealised trial bitwise as before."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lodwlib import Detection, Library, SurfaceEstimator
from lodwlib.attitude import matrix_to_quaternion, quaternion_to_matrix, rotation_quaternion
from lodwlib.constants import GRAVITY
from lodwlib.controller import Setpoint, Stage
from lodwlib.sim import PerfectSensors, PlantState, Scenario, StateSensors, TrialLog, make_controller, run_trial
from lodwlib.sim.plant import SagittalPlant
from lodwlib.sim.sensors import DetectionQueue
from lodwlib.sim.world import CarWorld

ALLOWED = ("success", "missed the surface", "hit the ground", "timeout")


@pytest.fixture(scope="module")
def library() -> Library:
    return Library.open()


def state(k: float) -> PlantState:
    """A synthetic true state labelled by ``k`` (its position is ``(k, 0, 0)``)."""
    yaw = 0.01 * k
    return PlantState(position=np.array([k, 0.0, 0.0]), velocity=np.array([0.0, k, 0.0]),
                      acceleration=np.array([0.0, 0.0, k]), attitude=np.array([0.0, 0.0, math.sin(yaw / 2),
                                                                                math.cos(yaw / 2)]),
                      body_rate=np.array([k, k, k]), thrust=9.81)


# ------------------------------------------------------------------------------------ the state sensor
def test_exact_sensors_are_the_truth_and_draw_nothing() -> None:
    sc = Scenario.idealised()
    rng = np.random.default_rng(0)
    before = rng.bit_generator.state
    s = StateSensors(sc, rng)
    assert s.exact and rng.bit_generator.state == before  # spawning does not advance the trial's stream
    child = s.rng.bit_generator.state
    for k in range(5):
        st = state(k)
        s.observe(st)
        m = s.measure(k / 30)
        assert m.position is st.position and m.velocity is st.velocity and m.attitude is st.attitude
        assert m.acceleration is st.acceleration and m.body_rate is st.body_rate
        p = PerfectSensors(sc, rng)
        p.observe(st)
        assert p.measure(0.0) == m
    assert s.rng.bit_generator.state == child


def test_state_latency_is_the_state_that_many_steps_before() -> None:
    sc = Scenario.idealised(state_latency=0.02)  # 12 steps of 1/600 s
    s = StateSensors(sc, np.random.default_rng(0))
    assert s.delay_steps == 12
    for k in range(40):
        s.observe(state(k))
        m = s.measure(k / 600)
        assert m.position[0] == max(k - 12, 0)  # before 12 steps: the first state
        assert m.velocity[1] == m.acceleration[2] == m.body_rate[0] == max(k - 12, 0)


def _rotation_vector(q: np.ndarray) -> np.ndarray:
    """``log`` of a unit quaternion ``[x, y, z, w]`` (rad)."""
    v, w = q[:3], q[3]
    s = float(np.linalg.norm(v))
    return v * (2.0 * math.atan2(s, w) / s) if s > 0 else 2.0 * v


def test_noise_statistics() -> None:
    """White Gaussian, per axis: std as set; the attitude noise is a body-frame rotation of per-axis std."""
    sc = Scenario.idealised(position_noise=0.02, velocity_noise=0.05, attitude_noise_deg=1.0, acceleration_noise=0.2)
    s = StateSensors(sc, np.random.default_rng(1))
    truth = state(3)
    R_true = quaternion_to_matrix(truth.attitude)
    dp, dv, da, dr = [], [], [], []
    for _ in range(20000):
        s.observe(truth)
        m = s.measure(0.0)
        dp.append(m.position - truth.position)
        dv.append(m.velocity - truth.velocity)
        da.append(m.acceleration - truth.acceleration)
        assert abs(float(np.linalg.norm(m.attitude)) - 1.0) < 1e-12
        # body-frame error: R_true^T R_meas = exp([r]x)
        err = R_true.T @ quaternion_to_matrix(m.attitude)
        dr.append(_rotation_vector(matrix_to_quaternion(err)))
        np.testing.assert_array_equal(m.body_rate, truth.body_rate)
    for arr, std in ((dp, 0.02), (dv, 0.05), (da, 0.2), (dr, math.radians(1.0))):
        a = np.array(arr)
        np.testing.assert_allclose(a.std(axis=0), std, rtol=0.03)
        np.testing.assert_allclose(a.mean(axis=0), 0.0, atol=4 * std / math.sqrt(len(a)))
        c = np.corrcoef(a[:-1, 0], a[1:, 0])[0, 1]
        assert abs(c) < 0.03  # white: no correlation between samples
    # one std changed leaves the other channels' noise alone (a fixed number of draws per sample)
    a = StateSensors(sc, np.random.default_rng(2))
    b = StateSensors(sc.replace(position_noise=0.0), np.random.default_rng(2))
    for _ in range(10):
        a.observe(truth), b.observe(truth)
        ma, mb = a.measure(0.0), b.measure(0.0)
        np.testing.assert_array_equal(ma.velocity, mb.velocity)
        np.testing.assert_array_equal(mb.position, truth.position)


def test_rotation_quaternion() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        r = rng.normal(size=3) * rng.choice([1e-14, 1e-3, 1.0])
        q = rotation_quaternion(r)
        assert float(np.linalg.norm(q)) == pytest.approx(1.0, abs=1e-15)
        angle = float(np.linalg.norm(r))
        K = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]]) / max(angle, 1e-300)
        rodrigues = np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K
        np.testing.assert_allclose(quaternion_to_matrix(q), rodrigues, atol=1e-14)


# ------------------------------------------------------------------------------------ late detections
def test_estimator_predicts_the_present_from_late_stamped_detections() -> None:
    """The estimator fuses a detection at its capture time: handing it over late changes nothing but what is
    known when; predicting to the present from late detections is exact for a constant-velocity target."""
    p0, v = np.array([0.5, -1.0, 1.2]), np.array([0.3, 2.8, -0.1])
    n = np.array([0.0, -math.sin(1.2), math.cos(1.2)])
    det = [Detection(k / 30, p0 + v * (k / 30), n, position_std=1e-3) for k in range(60)]
    timely, late = SurfaceEstimator(), SurfaceEstimator()
    latency = 2  # periods: the detection captured at k arrives at k + 2
    for k in range(60):
        timely.update(det[k])
        if k >= latency:
            late.update(det[k - latency])
        t_now = k / 30
        if k >= 30:  # converged: the present from 2-period-old detections
            pr = late.predict(t_now)
            np.testing.assert_allclose(pr.position, p0 + v * t_now, atol=2e-3)
            np.testing.assert_allclose(pr.velocity, v, atol=2e-2)
            assert late.last_update_time == pytest.approx(t_now - latency / 30)
    for k in range(58, 60):  # the last two, then both have fused the same detections at the same stamps
        late.update(det[k])
    for t in (2.0, 2.5):
        a, b = timely.predict(t), late.predict(t)
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.velocity, b.velocity)


class RecordingWorld(CarWorld):
    """The car, recording each capture (time, true contact point)."""

    captures: list[tuple[float, np.ndarray]]

    def __init__(self, sc, rng) -> None:
        self.captures = []
        super().__init__(sc, rng)

    def detect(self, t: float) -> Detection:
        self.captures.append((t, self.position.copy()))
        return super().detect(t)


class RecordingEstimator:
    """A SurfaceEstimator recording what it is told, and when it is asked (the control periods)."""

    def __init__(self, inner: SurfaceEstimator) -> None:
        self.inner, self.events = inner, []

    def update(self, detection) -> bool:
        self.events.append(("update", detection))
        return self.inner.update(detection)

    def predict(self, t):
        self.events.append(("predict", t))
        return self.inner.predict(t)

    def healthy(self, t) -> bool:
        return self.inner.healthy(t)

    def reset(self) -> None:
        self.inner.reset()


class HoverController:
    """A scripted controller: a level hover, fusing each detection it is handed, predicting at each period."""

    def __init__(self, mass: float, estimator: RecordingEstimator) -> None:
        self.mass, self.estimator = mass, estimator

    def engage(self, t: float) -> None:
        pass

    def update(self, t, position, velocity, attitude, detection=None, **kw) -> Setpoint:
        if detection is not None:
            self.estimator.update(detection)
        self.estimator.predict(t)
        return Setpoint(t, self.mass * GRAVITY, np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3), Stage.FOLLOW)


def _late_detections(library, **changes):
    sc = Scenario.idealised(detect_noise=0.0, timeout=1.0, speed=0.3, **changes)  # slow: started at once
    worlds, estimators = [], []

    def world(s, rng):
        worlds.append(RecordingWorld(s, rng))
        return worlds[-1]

    def controller(s, lib, plant, w):
        estimators.append(RecordingEstimator(SurfaceEstimator()))
        return HoverController(plant.mass, estimators[-1])

    r = run_trial("hover", sc, 0, 0, library, controller=controller, world=world)
    assert r.reason == "timeout"
    # each update's arrival: the control period of the next predict
    arrivals, pending = [], []
    for kind, x in estimators[0].events:
        if kind == "update":
            pending.append(x)
        else:
            arrivals.extend((d, x) for d in pending)
            pending = []
    return sc, worlds[0].captures, arrivals


@pytest.mark.parametrize("latency_periods, rate_factor", [(0, 1), (1.5, 1), (2, 1), (1, 2), (0.3, 0.5)])
def test_detections_arrive_latency_later_stamped_with_their_capture(library, latency_periods, rate_factor) -> None:
    period = 1 / 30
    sc, captures, arrivals = _late_detections(library, detection_latency=latency_periods * period,
                                              detection_rate=30.0 * rate_factor)
    assert len(arrivals) > 8
    n_lat = sc.steps(sc.detection_latency)
    for i, (det, t_arrive) in enumerate(arrivals):
        t_c, p_c = captures[i]  # in capture order, none lost
        assert det.time == t_c  # stamped with the capture time
        np.testing.assert_array_equal(det.position, p_c)  # the true point at capture (no detector noise)
        # the first control period at or after capture + latency (on the integration grid)
        k_c = round(t_c / sc.dt)
        want = math.ceil((k_c + n_lat) / sc.substeps - 1e-9) * sc.substeps
        assert round(t_arrive / sc.dt) == want
        assert t_c == pytest.approx(round(i * sc.rate * sc.substeps / sc.detection_rate) * sc.dt, abs=1e-12)


# ------------------------------------------------------------------------------------ the compute delay
class ThrustRecorder(SagittalPlant):
    """The sagittal plant, recording the thrust command of every step."""

    def __init__(self, heading: float) -> None:
        super().__init__(heading=heading)
        self.commands: list[float] = []

    def step(self, thrust_cmd, attitude_cmd, dt, wind, body_rate=None) -> None:
        self.commands.append(thrust_cmd)
        super().step(thrust_cmd, attitude_cmd, dt, wind)


class StepController:
    """A scripted controller: level, 1.0 m g until the control period ``k``, then 1.2 m g."""

    def __init__(self, mass: float, k: int, period: float) -> None:
        self.mass, self.k, self.period, self.estimator, self.n = mass, k, period, None, 0

    def engage(self, t: float) -> None:
        pass

    def update(self, t, position, velocity, attitude, detection=None, **kw) -> Setpoint:
        f = (1.2 if self.n >= self.k else 1.0) * self.mass * GRAVITY
        self.n += 1
        return Setpoint(t, f, np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3), Stage.FOLLOW)


@pytest.mark.parametrize("delay_periods", [0.0, 0.5, 1.0, 2.0])
def test_a_setpoint_step_acts_compute_delay_later(library, delay_periods) -> None:
    sc = Scenario.idealised(compute_delay=delay_periods / 30, timeout=0.5, speed=0.3)
    plants = []

    def plant(s, rng):
        plants.append(ThrustRecorder(s.heading))
        return plants[-1]

    run_trial("step", sc, 0, 0, library, plant=plant, controller=lambda s, lib, p, w: StepController(p.mass, 5,
                                                                                                    s.period))
    cmd = np.array(plants[0].commands)
    m = plants[0].mass
    switch = int(np.argmax(cmd > 1.1 * m * GRAVITY))
    assert switch == 5 * sc.substeps + round(delay_periods * sc.substeps)  # the step computed at period 5
    assert np.all(cmd[:switch] == m * GRAVITY)  # before: the previous (and before the first, the hover) setpoint
    assert np.all(cmd[switch:] == 1.2 * m * GRAVITY)


def test_the_controller_is_told_the_state_latency_ago(library) -> None:
    """With no noise, the position told at each control period is the true one state_latency earlier."""
    sc = Scenario.idealised(state_latency=2 / 30)
    told: list[np.ndarray] = []

    class Spy:
        def __init__(self, inner) -> None:
            self.inner, self.estimator = inner, inner.estimator

        def engage(self, t) -> None:
            self.inner.engage(t)

        def update(self, t, p, v, q, detection=None, **kw):
            told.append(np.array(p))
            return self.inner.update(t, p, v, q, detection, **kw)

    log = TrialLog()
    run_trial("ow+tr", sc, 0, 0, library, log=log, controller=lambda *a: Spy(make_controller("ow+tr", *a)))
    truth = np.array(log.quad)[:, 0:3]
    told_arr = np.array(told[: len(truth)])
    np.testing.assert_array_equal(told_arr[2:], truth[:-2])
    np.testing.assert_array_equal(told_arr[:2], np.tile(truth[0], (2, 1)))  # before: the first state


# ------------------------------------------------------------------ the trial, bitwise and at defaults
#: Trials of ``main`` at d4c9035 (before the car's slow processes and the sensors), produced there with
#: ``run_trial(method, SCENARIOS[key], 0, index, Library.open())`` (``"rotorpy"``: plant="rotorpy"):
#: (method, scenario, index, reason, impact, min_tf, min_dis, len(solved_tf), sum(solved_tf), statuses).
#: (The oracle left this list when its prediction changed deliberately: from the world's own time, without the
#: white frame jitter; tests/test_world.py tests it.)
REFERENCE = [
    ("ow+tr", "A", 0, "success", {"p_ry": 0.07387474028022789, "v_r_tau": 0.8236502913892252,
                                  "v_rn": -1.252785301049244, "phi_error": 0.05143087868593854,
                                  "time": 2.5383333333331475},
     0.35000000000019016, 1.20634830067411, 65, 146.73541666667126,
     {"planned": 65, "complementary": 5, "attitude_stage": 1}),
    ("te+at", "A", 1, "success", {"p_ry": -0.0508753423202704, "v_r_tau": 0.5618753210229435,
                                  "v_rn": -1.8667276320429058, "phi_error": -0.06333875008066037,
                                  "time": 2.4866666666664727},
     0.39375000000018234, 1.4976977265881677, 64, 88.36250000000453, {"planned": 64, "kept": 4, "attitude_stage": 1}),
    ("ow+at", "B", 3, "success", {"p_ry": -0.0008501453463465661, "v_r_tau": 0.3108663036664643,
                                  "v_rn": -0.8960124851265416, "phi_error": 0.008637368354666997,
                                  "time": 2.5366666666664806},
     0.4812500000001694, 1.973503448509781, 61, 142.43750000000387,
     {"planned": 61, "complementary": 6, "attitude_stage": 1}),
    ("ow+tr", "B", 4, "success", {"p_ry": -0.05612086715487666, "v_r_tau": 0.6011445675668813,
                                  "v_rn": -1.4899965187820754, "phi_error": 0.03655941699828169,
                                  "time": 2.526666666666479},
     0.43750000000018163, 1.7176121592263351, 64, 146.29375000000445,
     {"planned": 64, "complementary": 5, "attitude_stage": 1}),
    ("te+tr", "B", 5, "success", {"p_ry": 0.03940822043562954, "v_r_tau": -0.05906586808479003,
                                  "v_rn": -0.6652801258304042, "phi_error": -0.00025724645269398216,
                                  "time": 2.5649999999998183},
     0.46041666666684256, 1.8314204268144152, 62, 87.99791666667079, {"planned": 62, "kept": 6, "attitude_stage": 1}),
]
REFERENCE_ROTORPY = (
    "ow+tr", "C", 0, "success", {"p_ry": 0.10508925125477497, "v_r_tau": 1.6115388970110207,
                                 "v_rn": -1.309072309508644, "phi_error": -0.08175604830893524,
                                 "time": 2.528333333333146},
    0.5020833333335122, 1.9827962126125247, 63, 147.7125000000043,
    {"planned": 63, "complementary": 7, "attitude_stage": 1})
#: main's Scenario() is today's Scenario.idealised() with main's (tuned) attitude lead, its planner's
#: trajectory family (ruckig) and its attitude stage past the planned contact ("hold"), the defaults until
#: issue 12
OLD = {"attitude_lead": 0.07, "trajectory_family": "ruckig", "past_contact": "hold", "stage_kp": 0.0, "stage_kd": 0.0}
SCENARIOS = {"A": Scenario.idealised(**OLD),
             "B": Scenario.idealised(heading_deg=30.0, wind=2.0, normal_noise_deg=1.0, **OLD),
             "C": Scenario.idealised(wind=2.0, **OLD)}


def _check_reference(library, ref, plant="sagittal") -> None:
    """Bitwise main's trial; for TR, whose thrust since falls back to AT+D's where the regulator does not
    regulate, and for OW, whose attitude stage since freezes the trajectory last flown (after complementary steps
    the transformed one, not the last solved one): deliberate changes of the attitude stage, bitwise up to it,
    every plan."""
    method, key, index, reason, impact, min_tf, min_dis, n_solved, sum_solved, statuses = ref
    r = run_trial(method, SCENARIOS[key], 0, index, library, plant=plant)
    if method.startswith("te") and not method.endswith("+tr"):
        assert (r.reason, r.impact) == (reason, impact)
    assert (r.min_tf, r.min_dis) == (min_tf, min_dis)
    assert (len(r.solved_tf), sum(r.solved_tf), r.statuses) == (n_solved, sum_solved, statuses)


@pytest.mark.parametrize("ref", REFERENCE, ids=[f"{r[0]}-{r[1]}{r[2]}" for r in REFERENCE])
def test_idealised_trial_is_bitwise_the_old_trial(library, ref) -> None:
    _check_reference(library, ref)


def test_idealised_rotorpy_trial_is_bitwise_the_old_trial(library) -> None:
    pytest.importorskip("rotorpy")
    _check_reference(library, REFERENCE_ROTORPY, plant="rotorpy")


def test_perfect_sensor_factory_is_the_exact_state_sensor(library) -> None:
    sc = Scenario(position_noise=0.0, velocity_noise=0.0, attitude_noise_deg=0.0, acceleration_noise=0.0,
                  state_latency=0.0)
    assert run_trial("ow+tr", sc, 0, 1, library, sensors=PerfectSensors) == run_trial("ow+tr", sc, 0, 1, library)


def test_defaults_smoke(library) -> None:
    """The realistic defaults for the three methods: valid verdicts (counts printed, not asserted as rates)."""
    counts = {}
    for method in ("ow+tr", "ow+at", "te+at"):
        res = [run_trial(method, Scenario(), 0, i, library) for i in range(3)]
        for r in res:
            assert r.success == (r.reason == "success")
            assert r.reason in ALLOWED or r.reason.startswith(("impact outside the box", "abort"))
            if r.impact is not None:
                assert all(math.isfinite(v) for v in r.impact.values())
        counts[method] = sum(r.success for r in res)
    print("successes at the defaults, 3 trials each:", counts)
    # the defaults differ from the idealised world (the noise reaches the flight)
    assert run_trial("ow+tr", Scenario(), 0, 0, library).solved_tf != run_trial("ow+tr", Scenario.idealised(), 0, 0,
                                                                                library).solved_tf


def test_detection_queue_schedule() -> None:
    """Captures at step round(k / (rate dt)), each handed over delay steps later, in capture order: against
    the schedule written out, with a rate that does not divide the integration rate (30 Hz on 1/400 s)."""
    dt, rate, delay = 1.0 / 400.0, 30.0, 20
    queue = DetectionQueue(rate, dt, delay)
    handed = []
    for n in range(1201):
        queue.capture(n, n * dt, lambda t: t)
        if n % 13 == 0:  # a control period every 13 steps
            handed += [(n, c) for c in queue.arrived(n)]
    expected = [round(k * 400.0 / 30.0) for k in range(200) if round(k * 400.0 / 30.0) <= 1200]
    captured_at = [round(c / dt) for _, c in handed]
    assert captured_at == [s for s in expected if s + delay <= 1196]  # the last control period: step 1196
    for n, c in handed:
        step = round(c / dt)
        assert step + delay <= n < step + delay + 13  # at the first control period at or after its arrival
