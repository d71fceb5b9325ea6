"""PerchingController: stages, failsafes, yaw invariance, and a fuzz test of update()."""

import collections
import math

import numpy as np
import pytest

from lodwlib import Detection, InvalidInputError, Library, PerchingController, Stage
from lodwlib.attitude import (
    attitude_error,
    attitude_from_thrust,
    body_axis,
    integrate_attitude,
    quaternion_to_matrix,
)
from lodwlib.constants import GRAVITY
from lodwlib.controller import ControllerSettings
from lodwlib.planner import PlannerSettings

PHI = math.radians(70.0)
LEVEL = np.array([0.0, 0.0, 0.0, 1.0])


@pytest.fixture(scope="module")
def library():
    return Library.open()


def rz(yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def canonical_normal(phi=PHI):
    return np.array([0.0, -math.sin(phi), math.cos(phi)])


class PointMass:
    """An ideal vehicle: the commanded acceleration f/m b3 - g e3 is applied exactly."""

    def __init__(self, p, v):
        self.p, self.v = np.array(p, float), np.array(v, float)
        self.q = LEVEL.copy()
        self.a = np.zeros(3)

    def apply(self, sp, mass, dt):
        self.a = sp.thrust / mass * body_axis(sp.attitude) - np.array([0.0, 0.0, GRAVITY])
        self.p = self.p + self.v * dt + 0.5 * self.a * dt * dt
        self.v = self.v + self.a * dt
        self.q = sp.attitude


def fly(ctrl, yaw=0.0, speed=3.0, engage_at=0.5, t_end=6.0, detections_until=math.inf, mass=1.0):
    """A closed loop with a car along the rotated +Y; returns the setpoints."""
    R = rz(yaw)
    vel = R @ np.array([0.0, speed, 0.0])
    p0 = np.array([0.0, 0.0, 1.2])
    normal = R @ canonical_normal()
    quad = PointMass(p0 + R @ np.array([0.0, -3.0, 1.0]), vel)
    quad.q, _ = attitude_from_thrust(np.array([0.0, 0.0, 1.0]), yaw)
    out, t, dt = [], 0.0, 1.0 / 30.0
    engaged = False
    while t < t_end:
        det = Detection(t, p0 + vel * t, normal) if t < detections_until else None
        if not engaged and t >= engage_at:
            ctrl.engage(t)
            engaged = True
        sp = ctrl.update(t, quad.p, quad.v, quad.q, det, acceleration=quad.a)
        out.append(sp)
        if sp.stage in (Stage.DONE, Stage.ABORT):
            break
        quad.apply(sp, mass, dt)
        t += dt
    return out


def test_stages_follow_approach_attitude_done(library):
    ctrl = PerchingController(1.0, library=library, planner_settings=PlannerSettings(time_budget=None))
    sps = fly(ctrl)
    stages = [sp.stage for sp in sps]
    assert stages[0] == Stage.FOLLOW
    i_app = stages.index(Stage.APPROACH)
    i_att = stages.index(Stage.ATTITUDE)
    assert 0 < i_app < i_att
    assert stages[-1] == Stage.DONE and ("grace" in sps[-1].reason or "contact" in sps[-1].reason)
    assert set(stages[:i_app]) == {Stage.FOLLOW}
    # the attitude stage turns the thrust axis towards the surface normal (within the roll of the plan's end)
    att = [sp for sp in sps if sp.stage == Stage.ATTITUDE]
    tilt_end = math.degrees(math.acos(float(body_axis(att[-1].attitude) @ canonical_normal())))
    assert tilt_end < 10.0
    for sp in sps:
        assert 0.0 <= sp.thrust <= library.spec.limits.thrust_to_weight * GRAVITY + 1e-9
        assert abs(np.linalg.norm(sp.attitude) - 1.0) < 1e-12


def test_follow_holds_the_offset_with_bounded_acceleration(library):
    st = ControllerSettings(follow_max_accel=3.0)
    ctrl = PerchingController(1.0, library=library, settings=st)
    # start 40 m away from the follow point: no saturated dash
    q = LEVEL
    for k in range(10):
        t = k / 30
        sp = ctrl.update(t, [40.0, -30.0, 5.0], [0.0, 0.0, 0.0], q,
                         Detection(t, [0.0, 3.0 * t, 1.2], canonical_normal()))
        assert sp.stage == Stage.FOLLOW
        # the feedback part (the command plus the disturbance estimate it cancels) is bounded
        assert np.linalg.norm(sp.acceleration + ctrl.observer.estimate) <= 3.0 + 1e-6
    # at the follow point and the car's speed, it commands (nearly) nothing
    ctrl = PerchingController(1.0, library=library)
    sps = fly(ctrl, engage_at=math.inf, t_end=4.0)
    assert all(sp.stage == Stage.FOLLOW for sp in sps)
    assert np.linalg.norm(sps[-1].acceleration) < 0.5


def test_stale_detections_abort_with_a_level_climb(library):
    ctrl = PerchingController(1.0, library=library, planner_settings=PlannerSettings(time_budget=None))
    sps = fly(ctrl, engage_at=0.3, detections_until=0.9, t_end=3.0)
    assert sps[-1].stage == Stage.ABORT
    assert "stale" in sps[-1].reason
    t_abort = sps[-1].time
    assert 0.9 + ctrl.settings.stale_after - 0.1 < t_abort < 0.9 + ctrl.settings.stale_after + 0.2
    np.testing.assert_allclose(body_axis(sps[-1].attitude), [0.0, 0.0, 1.0], atol=1e-12)
    assert sps[-1].thrust > GRAVITY  # climbs
    # ABORT is final
    sp = ctrl.update(t_abort + 0.1, [0, 0, 3], [0, 0, 0], LEVEL, Detection(t_abort + 0.1, [0, 9, 1.2],
                                                                          canonical_normal()))
    assert sp.stage == Stage.ABORT


def test_contact_and_sudden_deceleration_end_the_perch(library):
    for how in ("contact", "decel"):
        ctrl = PerchingController(1.0, library=library, planner_settings=PlannerSettings(time_budget=None))
        sps = fly(ctrl, t_end=6.0)
        att = [sp for sp in sps if sp.stage == Stage.ATTITUDE]
        assert att
        ctrl2 = PerchingController(1.0, library=library, planner_settings=PlannerSettings(time_budget=None))
        # replay until the first attitude-stage setpoint, then signal contact
        sps2 = fly(ctrl2, t_end=att[0].time + 1e-9)
        t = sps2[-1].time + 1 / 30
        assert ctrl2.stage == Stage.ATTITUDE
        p = np.zeros(3) + [0.0, 3.0 * t, 1.4]
        if how == "contact":
            ctrl2.contact(t)
            sp = ctrl2.update(t, p, [0.0, 3.0, 0.0], sps2[-1].attitude)
            assert sp.stage == Stage.DONE and "reported" in sp.reason
        else:
            sp = ctrl2.update(t, p, [0.0, 3.0, 0.0], sps2[-1].attitude, acceleration=[0.0, 60.0, 0.0])
            assert sp.stage == Stage.DONE and "sudden" in sp.reason


def open_loop(ctrl, yaw, steps=40):
    """Scripted (not closed-loop) vehicle states and detections of a rotated canonical scene."""
    R = rz(yaw)
    out = []
    for k in range(steps):
        t = k / 30
        p_car = np.array([0.0, 3.0 * t, 1.2])
        quad_p = p_car + [0.0, -3.0 + 0.04 * k, 1.0 - 0.01 * k]
        if k == 5:
            ctrl.engage(t)
        q, _ = attitude_from_thrust(R @ [0.0, -0.1, 1.0], yaw)
        det = Detection(t, R @ p_car, R @ canonical_normal())
        out.append(ctrl.update(t, R @ quad_p, R @ [0.0, 3.2, -0.1], q, det, acceleration=R @ [0.0, 0.5, 0.1]))
    return out


@pytest.mark.parametrize("method", ["ow+tr", "te+at"])
def test_yaw_invariance_of_the_controller(library, method):
    """Rotating the whole problem about z rotates every setpoint: thrust equal, attitude rotated.

    Open loop (scripted states), up to the first (cold) plan: the estimator, the observer, the
    follow law and the planner's cold step are exactly yaw-invariant (the planner's invariance
    is tested on its own in test_heading.py).  Later, warm steps are invariant only up to
    rounding: the rotated problem differs from the canonical one by ~1e-15, which at times flips
    one of FindTime's feasibility tests or ruckig's choice between profiles of the same duration
    (about 1.5 % of the warm steps here), and the flights part; the simulation at several
    headings checks the closed loop statistically instead.
    """
    ps = PlannerSettings(time_budget=None)
    base = open_loop(PerchingController(1.0, library=library, method=method, planner_settings=ps), 0.0, steps=6)
    assert [s.stage for s in base] == [Stage.FOLLOW] * 5 + [Stage.APPROACH]
    assert base[-1].plan is not None and base[-1].plan.trajectory is not None
    rng = np.random.default_rng(3)
    for yaw in rng.uniform(-math.pi, math.pi, 50):
        rot = open_loop(PerchingController(1.0, library=library, method=method, planner_settings=ps), yaw, steps=6)
        R = rz(yaw)
        for a, b in zip(base, rot, strict=True):
            assert b.stage == a.stage
            assert b.thrust == pytest.approx(a.thrust, abs=1e-6)
            np.testing.assert_allclose(quaternion_to_matrix(b.attitude), R @ quaternion_to_matrix(a.attitude),
                                       atol=1e-6)
            np.testing.assert_allclose(b.body_rate, a.body_rate, atol=1e-6)  # body axes: invariant


def test_closed_loop_at_any_heading_reaches_the_surface_attitude(library):
    ps = PlannerSettings(time_budget=None)
    for yaw in (0.0, 1.0, -2.5):
        sps = fly(PerchingController(1.0, library=library, planner_settings=ps), yaw=yaw)
        att = [sp for sp in sps if sp.stage == Stage.ATTITUDE]
        assert att and sps[-1].stage == Stage.DONE
        tilt = math.degrees(math.acos(float(body_axis(att[-1].attitude) @ (rz(yaw) @ canonical_normal()))))
        assert tilt < 10.0


def test_bad_construction_raises(library):
    with pytest.raises(InvalidInputError):
        PerchingController(-1.0, library=library)
    with pytest.raises(InvalidInputError):
        PerchingController(1.0, library=library, method="ow+xx")
    with pytest.raises(InvalidInputError):
        ControllerSettings(yaw_mode="spin")
    with pytest.raises(InvalidInputError):
        PerchingController(1.0, library=library, settings="fast")


def test_invalid_state_holds_then_aborts(library):
    ctrl = PerchingController(1.0, library=library)
    n = canonical_normal()
    sp0 = ctrl.update(0.0, [0, -3, 2.2], [0, 0, 0], LEVEL, Detection(0.0, [0, 0, 1.2], n))
    sp1 = ctrl.update(1 / 30, [math.nan, 0, 0], [0, 0, 0], LEVEL, Detection(1 / 30, [0, 0, 1.2], n))
    assert sp1.stage == sp0.stage and "invalid" in sp1.reason and sp1.thrust == sp0.thrust
    t = 1 / 30
    while t < 1.0:
        t += 1 / 30
        sp = ctrl.update(t, [0, 0, 0], [0, 0, 0], [0, 0, 0, 0], Detection(t, [0, 0, 1.2], n))
    assert sp.stage == Stage.ABORT and "invalid" in sp.reason


def test_update_never_raises_fuzz(library):
    """>= 10^4 calls with random finite, non-finite and malformed inputs: no exception, no internal error.

    Each episode is a coherent scene (a car driving away, the vehicle near the follow point and
    flown ideally by the setpoints) with garbage mixed in (malformed or non-finite states, bad or
    stale detections, time going backwards, random engage/contact calls), so that every stage is
    reached, not only ABORT.
    """
    rng = np.random.default_rng(11)
    ps = PlannerSettings(time_budget=0.002)
    n_calls = 0
    stages = collections.Counter()

    def junk(shape):
        r = rng.uniform()
        if r < 0.2:
            return None
        if r < 0.3:
            return "x"
        if r < 0.5:
            return np.full(shape, rng.choice([math.nan, math.inf, -math.inf]))
        if r < 0.6:
            return rng.normal(size=(shape + 1,))
        return rng.normal(size=shape) * rng.choice([10.0, 1e8])

    while n_calls < 10_000:
        mass = rng.uniform(0.3, 3.0)
        ctrl = PerchingController(mass, library=library, method=str(rng.choice(["ow+tr", "ow+at", "te+at", "te+tr"])),
                                  planner_settings=ps)
        yaw = rng.uniform(-math.pi, math.pi)
        R = rz(yaw)
        speed = rng.uniform(0.0, 3.0)
        vel = R @ np.array([0.0, speed, 0.0])
        p0 = np.array([0.0, 0.0, rng.uniform(0.6, 1.8)])
        normal = R @ canonical_normal(math.radians(rng.uniform(0.0, 90.0)))
        quad = PointMass(p0 + R @ np.array([0.0, -3.0, 1.0]) + rng.normal(0, 0.3, 3), vel)
        t, bad = rng.uniform(-10, 10), rng.uniform(0.0, 0.2)
        engage_at = t + rng.uniform(0.0, 2.0)
        for _ in range(200):
            dt = 1 / 30 if rng.uniform() > 0.05 else float(rng.choice([0.0, -0.01, 0.5]))
            t += dt
            tt = t if rng.uniform() > bad / 4 else rng.choice([math.nan, math.inf, "t"])
            pos, vel_q, att = quad.p, quad.v, quad.q
            if rng.uniform() < bad:
                pos = junk(3)
            if rng.uniform() < bad:
                att = junk(4)
            det = Detection(t - rng.uniform(0, 0.05), p0 + vel * t + rng.normal(0, 0.02, 3), normal)
            if rng.uniform() < bad:
                det = rng.choice([None, Detection(t, [math.nan, 0, 0], [0, 0, -1.0]),
                                  Detection(t - 5.0, p0, normal), Detection(t, p0 + 50.0, normal)])
            if t >= engage_at or rng.uniform() < 0.01:
                ctrl.engage(t)
            if rng.uniform() < 0.003:
                ctrl.contact(t)
            acc = quad.a if rng.uniform() > bad else junk(3)
            sp = ctrl.update(tt, pos, vel_q, att, det, acceleration=acc)
            n_calls += 1
            stages[sp.stage] += 1
            assert not sp.reason.startswith("internal error"), sp.reason
            assert isinstance(sp.stage, Stage)
            assert math.isfinite(sp.thrust) and sp.thrust >= 0.0
            assert np.all(np.isfinite(sp.attitude))
            if sp.stage in (Stage.DONE, Stage.ABORT):
                break
            if math.isfinite(sp.time) and dt > 0.0:
                quad.apply(sp, mass, dt)
    assert n_calls >= 10_000
    # every stage was exercised
    # seed 11: 3197 FOLLOW, 5305 APPROACH, 1349 ATTITUDE, 110 DONE, 47 ABORT
    assert min(stages[s] for s in Stage) >= 20, stages


class FixedObserver:
    """A disturbance estimate held at ``d`` (the controller's ``observer=``): what the thrust stage is given."""

    def __init__(self, d):
        self.estimate = np.array(d, float)

    def update(self, dt, acceleration, body_axis, mass, period=None):
        return self.estimate

    def command(self, thrust):
        pass

    def reset(self):
        pass


def paired_flight(library, method_a, method_b, d, mass=1.2, family="ruckig", settings_a=None, settings_b=None):
    """Controller ``a`` flies a point mass (pushed by ``m d``); ``b`` gets exactly the same inputs every cycle.

    Returns the pairs of setpoints and the attitude each was given.  The ruckig family by default: its
    plans' roll turns monotonically to phi_s, so TR regulates over many cycles (a polynomial plan's
    roll passes phi_s and comes back, where the paper's TR has no horizon)."""
    ps = PlannerSettings(time_budget=None, family=family)
    ca = PerchingController(mass, library=library, method=method_a, planner_settings=ps, observer=FixedObserver(d),
                            settings=settings_a)
    cb = PerchingController(mass, library=library, method=method_b, planner_settings=ps, observer=FixedObserver(d),
                            settings=settings_b)
    p0, vel = np.array([0.0, 0.0, 1.2]), np.array([0.0, 3.0, 0.0])
    quad = PointMass(p0 + [0.0, -3.0, 1.0], vel)
    out, t, dt = [], 0.0, 1.0 / 30.0
    while t < 6.0:
        det = Detection(t, p0 + vel * t, canonical_normal())
        if abs(t - 0.5) < 0.5 * dt:
            ca.engage(t)
            cb.engage(t)
        q = quad.q.copy()
        sa = ca.update(t, quad.p, quad.v, q, det, acceleration=quad.a)
        sb = cb.update(t, quad.p, quad.v, q, det, acceleration=quad.a)
        out.append((sa, sb, q))
        if sa.stage in (Stage.DONE, Stage.ABORT):
            break
        quad.apply(sa, mass, dt)
        quad.v = quad.v + np.asarray(d) * dt  # the disturbance the estimate describes
        t += dt
    assert any(sa.stage == Stage.ATTITUDE for sa, _, _ in out)
    return out


def same_setpoint(a, b):
    return (a.stage == b.stage and a.thrust == b.thrust and np.array_equal(a.attitude, b.attitude)
            and np.array_equal(a.body_rate, b.body_rate))


def test_tr_paper_is_tr_without_the_disturbance_term(library):
    """With a zero estimate ow+tr and ow+tr-paper give identical setpoints; with a nonzero one they
    differ, and only in the attitude stage (the tracking subtracts the estimate for both).  The attitude
    stage's position feedback is off: here it drives both regulators to their bound."""
    open_loop = ControllerSettings(stage_kp=0.0, stage_kd=0.0)
    for sa, sb, _ in paired_flight(library, "ow+tr", "ow+tr-paper", [0.0, 0.0, 0.0]):
        assert same_setpoint(sa, sb)
    d = [0.0, -0.8, 0.4]
    pairs = paired_flight(library, "ow+tr", "ow+tr-paper", d, settings_a=open_loop, settings_b=open_loop)
    for sa, sb, _ in pairs:
        if sa.stage != Stage.ATTITUDE:
            assert same_setpoint(sa, sb)
        else:  # the same attitude (the plan's), another regulated thrust
            assert np.array_equal(sa.attitude, sb.attitude)
    regulated = [(sa, sb) for sa, sb, _ in pairs
                 if sa.stage == Stage.ATTITUDE and sa.thrust_command.status == "regulated"]
    assert regulated and any(sa.thrust != sb.thrust for sa, sb in regulated)
    assert all(sa.thrust_command.f_p == sb.thrust_command.f_p for sa, sb in regulated)


def test_at_d_feeds_the_estimate_forward(library):
    """at+d's thrust is AT's minus m d.b3 in the attitude stage (b3 the measured thrust axis), AT's elsewhere
    (the plan's end thrust held past the planned contact: ``past_contact="hold"``)."""
    mass, d = 1.2, np.array([0.0, -0.8, 0.4])
    hold = ControllerSettings(past_contact="hold")
    pairs = paired_flight(library, "ow+at", "ow+at+d", d, mass=mass, settings_a=hold, settings_b=hold)
    seen = 0
    for sa, sb, q in pairs:
        if sa.stage == Stage.ATTITUDE:
            assert sb.thrust == pytest.approx(max(0.0, sa.thrust - mass * float(d @ body_axis(q))), rel=1e-12)
            assert np.array_equal(sa.attitude, sb.attitude)
            seen += 1
        else:
            assert same_setpoint(sa, sb)
    assert seen > 0
    # and with a zero estimate nothing changes at all
    for sa, sb, _ in paired_flight(library, "te+at", "te+at+d", [0.0, 0.0, 0.0]):
        assert same_setpoint(sa, sb)


def test_methods_name_a_planner_and_a_thrust_stage(library):
    from lodwlib.controller import CONTROLLER_METHODS, PLANNER_METHODS, THRUST_STAGES, split_method

    assert set(CONTROLLER_METHODS) == {f"{p}+{s}" for p in PLANNER_METHODS for s in THRUST_STAGES}
    assert split_method("te+at+d") == ("te", "at+d") and split_method("ow") == ("ow", "at")
    for m in CONTROLLER_METHODS:
        ctrl = PerchingController(1.0, library=library, method=m)
        assert ctrl.planner.method == m[:2] and ctrl.thrust_stage == m[3:]
        assert ctrl.regulator.method == ("tr" if m[3:].startswith("tr") else "at")
    with pytest.raises(InvalidInputError):
        PerchingController(1.0, library=library, method="ow+at+tr")


class RecordingObserver(FixedObserver):
    """A fixed estimate that records the thrust commands it is paired with."""

    def __init__(self, d):
        super().__init__(d)
        self.commands = []

    def command(self, thrust):
        self.commands.append(thrust)


def test_delays_predict_the_state_to_the_acting_time(library):
    """Told ``state_latency`` L and ``actuation_delay`` D, the controller given the state (p, v, a) at t acts as
    a delay-free controller given the state predicted to t + D at t + D (constant acceleration over L + D),
    stamps its setpoints t + D, and pairs each measurement (taken at t - L) with the command acting then."""
    L, D = 0.02, 1.0 / 30.0
    obs1, obs2 = RecordingObserver([0.1, -0.2, 0.05]), RecordingObserver([0.1, -0.2, 0.05])
    delayed = PerchingController(1.0, library=library, observer=obs1,
                                 settings=ControllerSettings(state_latency=L, actuation_delay=D))
    plain = PerchingController(1.0, library=library, observer=obs2)
    rng = np.random.default_rng(3)
    p, v, a = np.array([0.5, -3.0, 2.2]), np.array([0.1, 2.5, -0.2]), np.array([0.3, 0.4, -0.1])
    thrusts = []
    for k in range(12):
        t = k / 30
        h = L + D
        det = Detection(t, [0.0, 3.0 * t, 1.2], canonical_normal())
        det2 = Detection(t, [0.0, 3.0 * t, 1.2], canonical_normal())
        s1 = delayed.update(t, p, v, LEVEL, det, acceleration=a)
        s2 = plain.update(t + D, p + h * v + 0.5 * h * h * a, v + h * a, LEVEL, det2, acceleration=a)
        assert s1.time == pytest.approx(t + D) and s1.stage == s2.stage == Stage.FOLLOW
        np.testing.assert_allclose(s1.acceleration, s2.acceleration, atol=1e-9)
        np.testing.assert_allclose(s1.attitude, s2.attitude, atol=1e-12)
        # setpoint j acts from t_j + D = t_(j+1): at the measurement t_k - L the one of step k - 2 acts
        assert obs1.commands == thrusts[:max(0, k - 1)]
        thrusts.append(s1.thrust)
        p, v = p + v / 30 + rng.normal(0.0, 0.01, 3), v + rng.normal(0.0, 0.05, 3)
    assert obs2.commands == thrusts[:-1]  # without delays: the previous setpoint's


def test_rate_output_is_the_feed_forward_plus_attitude_feedback(library):
    """With ``output="rate"`` the setpoint's body rate is the attitude output's feed-forward, turned into the acting
    body axes, plus ``attitude_gain`` times the error from the measured attitude predicted over L + D with the
    measured body rate to the setpoint's attitude; thrust and attitude are the attitude output's, every stage."""
    L, D, K = 0.02, 1.0 / 30.0, 9.0
    common = dict(state_latency=L, actuation_delay=D, attitude_gain=K)
    exact = PlannerSettings(time_budget=None)  # deterministic FindTime: both controllers plan alike under load
    att = PerchingController(1.0, library=library, settings=ControllerSettings(**common), planner_settings=exact)
    rate = PerchingController(1.0, library=library, settings=ControllerSettings(output="rate", **common),
                              planner_settings=exact)
    rng = np.random.default_rng(4)
    quad = PointMass([0.0, -3.0, 2.2], [0.0, 3.0, 0.0])
    stages = set()
    for k in range(120):
        t = k / 30
        if k == 15:
            att.engage(t), rate.engage(t)
        q = integrate_attitude(LEVEL, rng.normal(0.0, 1.0, 3), 0.2)  # a tilted measured attitude
        w = rng.normal(0.0, 2.0, 3)
        dets = [Detection(t, [0.0, 3.0 * t, 1.2], canonical_normal()) for _ in range(2)]
        sa = att.update(t, quad.p, quad.v, q, dets[0], body_rate=w, acceleration=quad.a)
        sr = rate.update(t, quad.p, quad.v, q, dets[1], body_rate=w, acceleration=quad.a)
        assert sa.stage == sr.stage and sa.thrust == sr.thrust
        np.testing.assert_array_equal(sa.attitude, sr.attitude)
        q_act = integrate_attitude(q, w, L + D)
        R_act, R_d = quaternion_to_matrix(q_act), quaternion_to_matrix(sa.attitude)
        expected = R_act.T @ R_d @ sa.body_rate + K * attitude_error(q_act, sa.attitude)
        np.testing.assert_allclose(sr.body_rate, expected, atol=1e-9)
        stages.add(sa.stage)
        if sa.stage in (Stage.DONE, Stage.ABORT):
            break
        quad.apply(sa, 1.0, 1.0 / 30.0)
    assert {Stage.FOLLOW, Stage.APPROACH, Stage.ATTITUDE} <= stages
    with pytest.raises(InvalidInputError, match="output"):
        ControllerSettings(output="thrust")


@pytest.mark.parametrize("method", ["ow+tr", "ow+at"])
def test_past_the_planned_contact_the_approach_coasts(library, method):
    """``past_contact``: the same flight up to the plan's end; after it (no contact: the point mass never
    touches) "coast" holds the end attitude and its thrust cancels gravity's and the estimate's normal
    components (the speed towards the surface is kept), while "hold" flies the plan's end thrust."""
    mass, d = 1.2, np.array([0.0, -0.3, 0.2])
    pairs = paired_flight(library, method, method, d, mass=mass, family="polynomial",
                          settings_a=ControllerSettings(past_contact="coast"),
                          settings_b=ControllerSettings(past_contact="hold"))
    n = canonical_normal()
    after = 0
    end = math.inf  # the frozen plan's end, from the cycle that entered the attitude stage
    for sa, sb, q in pairs:
        if sa.stage == Stage.ATTITUDE and sa.plan is not None:
            end = sa.plan.trajectory.end_time
        if sa.stage != Stage.ATTITUDE or sa.time < end:
            assert same_setpoint(sa, sb)
            continue
        after += 1
        assert np.array_equal(sa.attitude, sb.attitude)
        along = float(body_axis(q) @ n)
        assert sa.thrust * along == pytest.approx(mass * float((GRAVITY * np.array([0.0, 0.0, 1.0]) - d) @ n), rel=1e-9)
        assert sa.thrust != sb.thrust
    assert after > 0
    with pytest.raises(InvalidInputError, match="past_contact"):
        ControllerSettings(past_contact="brake")


def _stage_flight(library, jump: float) -> list[float]:
    """Controller ``a`` (the defaults) and ``b`` (``stage_kp = stage_kd = 0``: the paper's open loop) get the same
    inputs; the detections move ``jump`` m along the surface's outward normal once ``a`` is in the attitude
    stage.  Checks every cycle: before the stage the setpoints are equal; in it, until the plan's end, the
    attitude is equal and the thrust differs by ``m (kp e_p + kd e_v) . b3``, the error to the frozen plan
    moved by Property 2 (``d_p - s d_v + s^2/2 d_a``, written out here) to eq. (1)'s state for the surface
    predicted now.  Returns those cycles' thrust differences ``a - b`` (N)."""
    mass = 1.2
    ps = PlannerSettings(time_budget=None, family="polynomial")
    st = ControllerSettings()
    ca = PerchingController(mass, library=library, planner_settings=ps, observer=FixedObserver([0.0, 0.0, 0.0]))
    cb = PerchingController(mass, library=library, planner_settings=ps, observer=FixedObserver([0.0, 0.0, 0.0]),
                            settings=ControllerSettings(stage_kp=0.0, stage_kd=0.0))
    p0, vel, n = np.array([0.0, 0.0, 1.2]), np.array([0.0, 3.0, 0.0]), canonical_normal()
    quad = PointMass(p0 + [0.0, -3.0, 1.0], vel)
    t, dt, plan, diffs = 0.0, 1.0 / 30.0, None, []
    while t < 6.0:
        moved = jump if ca.stage == Stage.ATTITUDE else 0.0
        det = Detection(t, p0 + vel * t + moved * n, n)
        if abs(t - 0.5) < 0.5 * dt:
            ca.engage(t)
            cb.engage(t)
        q, p, v = quad.q.copy(), quad.p.copy(), quad.v.copy()
        sa = ca.update(t, p, v, q, det, acceleration=quad.a)
        sb = cb.update(t, p, v, q, det, acceleration=quad.a)
        if sa.stage == Stage.ATTITUDE and sa.plan is not None:
            plan = sa.plan.trajectory  # the plan the stage freezes
        if plan is None or sa.stage != Stage.ATTITUDE:
            assert same_setpoint(sa, sb)
        elif t < plan.end_time:
            assert np.array_equal(sa.attitude, sb.attitude)
            end, s = plan.end_time, plan.end_time - t
            dx = ca.planner.terminal_state(ca.estimator.predict(t), end) - plan.end_state
            dp, dv, da = dx[0:3], dx[3:6], dx[6:9]
            p_ref, v_ref, _, _ = plan.sample(t)
            e_p, e_v = p_ref + dp - s * dv + 0.5 * s * s * da - p, v_ref + dv - s * da - v
            expected = sb.thrust + mass * float((st.stage_kp * e_p + st.stage_kd * e_v) @ body_axis(q))
            assert sa.thrust == pytest.approx(min(max(expected, 0.0), ca.max_thrust), rel=1e-9, abs=1e-9)
            diffs.append(sa.thrust - sb.thrust)
        if sa.stage in (Stage.DONE, Stage.ABORT):
            break
        quad.apply(sa, mass, dt)
        t += dt
    return diffs


def test_the_attitude_stage_tracks_the_plan_moved_to_the_predicted_contact(library):
    """``stage_kp``, ``stage_kd`` (:func:`_stage_flight` checks the thrust each cycle).  A surface detected 8 cm
    nearer (along its outward normal) once the stage has begun asks for more thrust than the same flight
    without the jump: the thrust, which points away from the surface, brakes the vehicle for it."""
    still, jumped = _stage_flight(library, 0.0), _stage_flight(library, 0.08)
    assert len(still) >= 3 and len(jumped) >= 3
    assert still[0] == jumped[0]  # the entry cycle plans before any moved detection arrives
    m = min(len(still), len(jumped))
    assert sum(jumped[1:m]) > sum(still[1:m])
    with pytest.raises(InvalidInputError, match="stage_kp"):
        ControllerSettings(stage_kp=-1.0)
