"""Px4Plant: RotorPy's rigid body at the rotor level behind PX4's control cascade (extra ``rotorpy``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("rotorpy")

from lodwlib import Library  # noqa: E402
from lodwlib.constants import GRAVITY  # noqa: E402
from lodwlib.errors import InvalidInputError  # noqa: E402
from lodwlib.sim import Scenario, TrialLog, TrialResult, make_plant, run_trial  # noqa: E402
from lodwlib.sim.plant import roll_heading_quaternion  # noqa: E402
from lodwlib.sim.px4_plant import (  # noqa: E402
    MIN_RATE,
    Px4Allocator,
    Px4Params,
    Px4Plant,
    Px4Vehicle,
    px4_attitude_rate,
    px4_parameters,
)
from lodwlib.sim.response import attitude_response, fly_trajectory  # noqa: E402

DT = 1.0 / 600.0
ZERO = np.zeros(3)
START = np.array([0.0, 0.0, 5.0])
#: PX4's normalised quad-X mix (FRD; columns roll, pitch, yaw, thrust-z; rows: motors 1-4, front right,
#: rear left, front left, rear right), as PX4's geometry tool prints it for a symmetric quad X.
QUAD_X_MIX = np.array([[-1.0, 1.0, 1.0, -1.0], [1.0, -1.0, 1.0, -1.0], [1.0, 1.0, -1.0, -1.0],
                       [-1.0, -1.0, -1.0, -1.0]]) * np.array([math.sqrt(0.5), math.sqrt(0.5), 1.0, 1.0])


def plant(**kw):
    kw.setdefault("hover_thrust_error", 0.0)
    p = Px4Plant(**kw)
    p.reset(START, ZERO, roll_heading_quaternion(0.0), p.mass * GRAVITY)
    return p


def fly(p, seconds, thrust=None, attitude=None, body_rate=None, wind=ZERO):
    """Constant commands; the state after every step."""
    f = p.mass * GRAVITY if thrust is None else thrust
    q = roll_heading_quaternion(0.0) if attitude is None else attitude
    out = []
    for _ in range(round(seconds / DT)):
        p.step(f, q, DT, wind, body_rate=body_rate)
        out.append(p.state())
    return out


def quat(roll=0.0, pitch=0.0, yaw=0.0):
    """``[x, y, z, w]`` of ``R_z(yaw) R_y(pitch) R_x(roll)``."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()


# -- the vehicle and its PX4 parameters ------------------------------------------------------------------------
def test_vehicle_fits_the_shipped_library_limits():
    v, p = Px4Vehicle(), Px4Params()
    lim = Library.open().spec.limits
    assert v.thrust_to_weight >= 3.0
    assert v.max_thrust == pytest.approx(4 * v.k_eta * v.rotor_speed_max**2)
    # the planner's largest thrust stays below full collective even with the estimate 10 % high
    assert lim.thrust_to_weight * 1.1 * v.hover_thrust < 1.0
    assert math.radians(p.mc_rollrate_max) >= lim.max_body_rate
    assert math.radians(p.mc_pitchrate_max) >= lim.max_body_rate
    assert p.mc_rollrate_max <= 1800.0  # PX4's maximum
    params = px4_parameters(v, p)
    assert params["MPC_THR_HOVER"] == pytest.approx(1.0 / 3.0)
    assert params["THR_MDL_FAC"] == 1.0 and params["MC_ROLL_P"] == 6.5 and params["MC_ROLLRATE_P"] == 0.15
    # PX4's quad X: motor 1 front right (FRD +x, +y), counter-clockwise (KM > 0)
    assert params["CA_ROTOR0_PX"] > 0 and params["CA_ROTOR0_PY"] > 0 and params["CA_ROTOR0_KM"] > 0
    assert params["CA_ROTOR2_PX"] > 0 and params["CA_ROTOR2_PY"] < 0 and params["CA_ROTOR2_KM"] < 0
    q = v.quad_params()
    assert q["tau_m"] == 0.03 and q["mass"] == 1.0 and q["k_m"] == pytest.approx(0.012 * q["k_eta"])


def test_settings_are_validated_and_round_trip():
    assert Px4Params.from_dict(Px4Params().to_dict()) == Px4Params()
    assert Px4Vehicle.from_dict(Px4Vehicle().to_dict()) == Px4Vehicle()
    for bad in ({"mc_rollrate_max": 2000.0}, {"mc_airmode": 3}, {"mc_yaw_weight": 1.5}, {"thr_mdl_fac": -0.1},
                {"mc_rollrate_p": 0.0}):
        with pytest.raises(InvalidInputError, match=next(iter(bad))):
            Px4Params(**bad)
    for bad in ({"thrust_to_weight": 0.9}, {"inertia": (1e-3, -1e-3, 1e-3)}, {"rotor_speed_min": 3000.0}):
        with pytest.raises(InvalidInputError, match=next(iter(bad))):
            Px4Vehicle(**bad)


def test_bad_input():
    with pytest.raises(InvalidInputError, match="mode"):
        Px4Plant(mode="position")
    p = plant()
    with pytest.raises(InvalidInputError, match="dt"):
        p.step(9.81, roll_heading_quaternion(0.0), 1.0 / 200.0, ZERO)  # below MIN_RATE
    p.step(9.81, roll_heading_quaternion(0.0), 1.0 / MIN_RATE, ZERO)  # exactly MIN_RATE is fine
    with pytest.raises(InvalidInputError, match="attitude_cmd"):
        p.step(9.81, np.zeros(4), DT, ZERO)
    with pytest.raises(InvalidInputError, match="thrust_cmd"):
        p.step(math.nan, roll_heading_quaternion(0.0), DT, ZERO)
    with pytest.raises(InvalidInputError, match="body_rate"):
        plant(mode="rate").step(9.81, roll_heading_quaternion(0.0), DT, ZERO)
    with pytest.raises(InvalidInputError):
        p.reset(ZERO, ZERO, 0.3, 1.0)


# -- the allocator ---------------------------------------------------------------------------------------------
def test_allocator_is_pxs_quad_x_mix_and_its_scale_is_rotorpys_wrench():
    v = Px4Vehicle()
    alloc = Px4Allocator(v)
    assert np.allclose(alloc.mix, QUAD_X_MIX, atol=1e-12)
    t_r = v.max_thrust / 4
    assert alloc.torque_scale == pytest.approx([2 * v.arm_length * t_r, 2 * v.arm_length * t_r,
                                                4 * v.torque_ratio * t_r])
    assert alloc.thrust_scale == pytest.approx(v.max_thrust)
    # a normalised torque is torque_scale N m of RotorPy's own wrench at the commanded rotor speeds
    p = plant()
    rng = np.random.default_rng(4)
    for _ in range(50):
        tau, c = rng.uniform(-0.15, 0.15, 3), rng.uniform(0.3, 0.7)
        u, unalloc = alloc.allocate(tau, c)
        assert np.allclose(unalloc, 0.0, atol=1e-12)
        w = np.sqrt(np.array(u) * t_r / v.k_eta)
        force, moment = p.vehicle.compute_body_wrench(ZERO, w, ZERO)
        assert moment == pytest.approx(tau * alloc.torque_scale, abs=1e-9)
        assert force[2] == pytest.approx(c * v.max_thrust, rel=1e-12)
        assert np.allclose(alloc.allocated(u)[0], tau) and alloc.allocated(u)[1] == pytest.approx(c)


def _max_thrust_keeping_roll_pitch(rp: np.ndarray, c: float, yaw: float = 0.0) -> float:
    """Brute force: the largest collective <= c (on a grid of c / 4000) at which ``rp`` (+ ``yaw``) fits in
    [0, 1] (-1 if none)."""
    for t in np.linspace(c, 0.0, 4001):
        u = QUAD_X_MIX[:, :3] @ np.array([rp[0], -rp[1], -yaw]) + t
        if np.all(u >= -1e-12) and np.all(u <= 1.0 + 1e-12):
            return float(t)
    return -1.0


def _px4_mix_airmode_disabled(c: np.ndarray) -> np.ndarray:
    """A line-by-line numpy transcription of PX4's ``mixAirmodeDisabled`` + ``mixYaw`` + clip (FRD control
    ``c = [roll, pitch, yaw, thrust_z]``) on :data:`QUAD_X_MIX`: the reference for commands with yaw."""
    mix = QUAD_X_MIX

    def gain(vec, u, hi):
        k_min = k_max = 0.0
        for i in range(4):
            if abs(vec[i]) < 0.2:
                continue
            for bound, out in ((0.0, u[i] < 0.0), (hi, u[i] > hi)):
                if out:
                    k = (bound - u[i]) / vec[i]
                    k_min, k_max = min(k_min, k), max(k_max, k)
        return k_min + k_max

    def desat(u, vec, hi=1.0, increase_only=False):
        g = gain(vec, u, hi)
        if increase_only and g < 0.0:
            return u
        u = u + g * vec
        return u + 0.5 * gain(vec, u, hi) * vec

    u = mix[:, 0] * c[0] + mix[:, 1] * c[1] + mix[:, 3] * c[3]
    u = desat(u, mix[:, 3], increase_only=True)
    u = desat(desat(u, mix[:, 0]), mix[:, 1])
    u = desat(u + mix[:, 2] * c[2], mix[:, 2], hi=1.15)
    return np.clip(desat(u, mix[:, 3], increase_only=True), 0.0, 1.0)


def test_mixer_respects_rotor_limits_and_keeps_roll_pitch_by_reducing_thrust():
    """Brute force (no yaw): wherever roll/pitch fit by lowering the collective, PX4's allocator keeps them
    and lowers it no more than needed; elsewhere it cuts them, never raising the collective (airmode off)."""
    alloc = Px4Allocator(Px4Vehicle())  # airmode off: PX4's default
    rng = np.random.default_rng(11)
    kept = 0
    for _ in range(400):
        rp = rng.uniform(-0.8, 0.8, 2) * rng.uniform(0, 1)
        c = rng.uniform(0.0, 1.0)
        u, _ = alloc.allocate([rp[0], rp[1], 0.0], c)
        assert all(0.0 <= x <= 1.0 for x in u)
        got, thrust = alloc.allocated(u)
        assert thrust <= c + 1e-9
        best = _max_thrust_keeping_roll_pitch(rp, c)
        if best >= 0.0:
            kept += 1
            assert got[:2] == pytest.approx(rp, abs=1e-9) and abs(got[2]) < 1e-9
            assert best - 1e-9 <= thrust <= best + c / 4000 + 1e-9  # the grid's step above its best
        else:  # a rotor would have to go below zero: roll/pitch are cut, never amplified
            assert np.all(np.abs(got[:2]) <= np.abs(rp) + 1e-9) and np.any(np.abs(got[:2]) < np.abs(rp) - 1e-6)
    assert 100 < kept < 400


def test_mixer_with_yaw_is_pxs_sequence():
    """With yaw: the rotor limits, never a raised collective, yaw given up first, and PX4's own sequence."""
    alloc = Px4Allocator(Px4Vehicle())
    rng = np.random.default_rng(12)
    yaw_cut = 0
    for _ in range(400):
        rp = rng.uniform(-0.8, 0.8, 2) * rng.uniform(0, 1)
        tz, c = rng.uniform(-0.5, 0.5), rng.uniform(0.0, 1.0)
        u, _ = alloc.allocate([rp[0], rp[1], tz], c)
        assert all(0.0 <= x <= 1.0 for x in u)
        got, thrust = alloc.allocated(u)
        assert thrust <= c + 1e-9 and abs(got[2]) <= abs(tz) + 1e-9
        assert np.allclose(u, _px4_mix_airmode_disabled(np.array([rp[0], -rp[1], -tz, -c])), atol=1e-12)
        rp_only = QUAD_X_MIX[:, :2] @ np.array([rp[0], -rp[1]]) + c
        full = rp_only + QUAD_X_MIX[:, 2] * -tz
        # (PX4 desaturates roll/pitch before it adds yaw: a command that fits only with its yaw is still cut)
        if np.all((full >= 0.0) & (full <= 1.0) & (rp_only >= 0.0) & (rp_only <= 1.0)):
            assert got == pytest.approx([rp[0], rp[1], tz], abs=1e-9) and thrust == pytest.approx(c)
        yaw_cut += abs(got[2]) < abs(tz) - 1e-6 and np.allclose(got[:2], rp, atol=1e-9)
    assert yaw_cut > 20  # cases where yaw alone was given up


def test_airmode_raises_thrust_to_keep_roll_pitch_at_low_collective():
    v = Px4Vehicle()
    tau = [0.3, 0.0, 0.0]  # +-0.21 per rotor: does not fit around a 0.1 collective
    off, _ = Px4Allocator(v, 0).allocate(tau, 0.1)
    on, _ = Px4Allocator(v, 1).allocate(tau, 0.1)
    got_off, c_off = Px4Allocator(v).allocated(off)
    got_on, c_on = Px4Allocator(v).allocated(on)
    assert got_off[0] < 0.2 and c_off == pytest.approx(0.1)  # airmode off: roll cut, thrust kept
    assert got_on[0] == pytest.approx(0.3) and c_on > 0.2  # airmode: roll kept, thrust raised


# -- thrust: the hover estimate and the thrust model ------------------------------------------------------------
def test_hover_is_an_equilibrium_with_the_exact_estimate():
    p = plant()
    states = fly(p, 2.0)
    assert np.max(np.abs(states[-1].position - START)) < 1e-9
    assert np.max(np.abs(states[-1].velocity)) < 1e-9
    assert p.rotor_command == pytest.approx(math.sqrt(p.mass * GRAVITY / (4 * p.airframe.k_eta)), rel=1e-12)
    assert p.collective == pytest.approx(1.0 / 3.0)


def test_a_10_percent_high_estimate_climbs_at_a_tenth_of_g():
    p = plant(hover_thrust_bias=0.1, aero=False)
    states = fly(p, 1.0)
    # reference: the rotors' first-order lag towards the speed of 1.1 m g, and the vertical motion
    v = p.airframe
    w_cmd = math.sqrt(1.1 * v.mass * GRAVITY / (4 * v.k_eta))
    w = math.sqrt(v.mass * GRAVITY / (4 * v.k_eta))
    vz = z = 0.0
    h = DT / 50
    for _ in range(round(1.0 / h)):
        az = 4 * v.k_eta * w * w / v.mass - GRAVITY
        w += h * (w_cmd - w) / v.rotor_time_constant
        z += h * vz
        vz += h * az
    assert states[-1].velocity[2] == pytest.approx(vz, abs=1e-4)
    assert states[-1].position[2] - START[2] == pytest.approx(z, abs=1e-4)
    assert states[-1].acceleration[2] == pytest.approx(0.1 * GRAVITY, rel=1e-3)
    assert np.max(np.abs(states[-1].position[:2])) < 1e-9
    # with RotorPy's aerodynamics the climb is slower (induced inflow and frame drag oppose it)
    aero = fly(plant(hover_thrust_bias=0.1), 1.0)[-1]
    assert 0.0 < aero.velocity[2] < 0.9 * vz


def test_estimate_is_drawn_within_its_error_from_the_plants_generator():
    draws = [Px4Plant(rng=np.random.default_rng(s)).hover_thrust_estimate for s in range(200)]
    rel = np.array(draws) * 3.0 - 1.0
    assert np.all(np.abs(rel) <= 0.1) and rel.min() < -0.08 and rel.max() > 0.08
    assert Px4Plant(rng=np.random.default_rng(5)).hover_thrust_estimate == \
        Px4Plant(rng=np.random.default_rng(5)).hover_thrust_estimate
    rng = np.random.default_rng(9)
    before = rng.bit_generator.state
    make_plant("px4", rng)
    assert rng.bit_generator.state == before  # spawned: the trial's own stream is not advanced



def test_measured_lag_does_not_depend_on_the_trials_draw():
    """The attitude lead is measured on the nominal vehicle, not on the first trial's hover-thrust draw."""
    from lodwlib.sim.response import step_delay
    from lodwlib.sim.trial import plant_attitude_lag

    low, high = Px4Plant(hover_thrust_bias=-0.09), Px4Plant(hover_thrust_bias=0.09, mode="attitude")
    assert low.nominal().hover_thrust_estimate == low.hover_thrust
    lag_low, lag_high = step_delay(low.nominal()), step_delay(high.nominal())
    assert lag_low == lag_high
    assert step_delay(low) != step_delay(high)  # the draw itself does change the response a little
    assert plant_attitude_lag(high) == lag_low

@pytest.mark.parametrize("fac, exponent", [(1.0, 1.0), (0.0, 2.0)])
def test_thrust_model_factor(fac, exponent):
    """THR_MDL_FAC = 1 linearises an ESC that sets the rotor speed; 0 leaves thrust quadratic in the signal."""
    p = plant(params=Px4Params(thr_mdl_fac=fac), aero=False)
    p.step(0.25 / p.hover_thrust * p.mass * GRAVITY, roll_heading_quaternion(0.0), DT, ZERO)  # collective 0.25
    assert p.collective == pytest.approx(0.25)
    thrust = 4 * p.airframe.k_eta * float(np.sum(p.rotor_command**2)) / 4
    assert thrust == pytest.approx(p.max_thrust * 0.25**exponent, rel=1e-9)


# -- attitude and rate modes ------------------------------------------------------------------------------------
@pytest.mark.parametrize("target", [dict(roll=0.4), dict(pitch=-0.3), dict(yaw=0.5), dict(roll=0.3, yaw=-0.4)])
def test_attitude_step_settles_to_the_command(target):
    p = plant()
    q = quat(**target)
    tilt = math.acos(math.cos(target.get("roll", 0.0)) * math.cos(target.get("pitch", 0.0)))
    states = fly(p, 3.0, thrust=p.mass * GRAVITY / math.cos(tilt), attitude=q)
    s = states[-1]
    err = abs(float(np.dot(s.attitude, q)))
    assert 2 * math.acos(min(1.0, err)) < 0.01
    assert np.max(np.abs(s.body_rate)) < 0.02
    assert np.max(np.abs(p.rate_setpoint)) <= math.radians(Px4Params().mc_rollrate_max)


def test_attitude_mode_drops_roll_pitch_rates_and_flies_the_yaw_rate():
    a, b, c = plant(), plant(), plant()
    q = quat(roll=0.5)
    sa = fly(a, 0.5, attitude=q)
    sb = fly(b, 0.5, attitude=q, body_rate=np.array([6.0, -4.0, 0.0]))
    assert all(np.array_equal(x.state9, y.state9) and np.array_equal(x.attitude, y.attitude)
               for x, y in zip(sa, sb, strict=True))
    sc = fly(c, 0.5, attitude=quat(), body_rate=np.array([0.0, 0.0, 0.5]))  # PX4's yaw_sp_move_rate
    assert max(s.body_rate[2] for s in sc) > 0.1 and c.rate_setpoint[2] > 0.0  # against the fixed yaw's P term
    assert sc[-1].attitude[2] > 0.01
    # what the attitude loop asks for is PX4's law, clipped to the rate limits
    wide = px4_attitude_rate(quat(), quat(roll=1.5))
    assert wide[0] == pytest.approx(6.5 * 2 * math.sin(0.75)) and abs(wide[1]) < 1e-12
    tight = px4_attitude_rate(quat(), quat(roll=1.5), Px4Params(mc_rollrate_max=220.0))
    assert tight[0] == pytest.approx(math.radians(220.0))


def test_rate_mode_tracks_a_rate_step_and_ignores_the_attitude():
    a, b = plant(mode="rate"), plant(mode="rate")
    rate = np.array([3.0, -1.0, 0.5])
    sa = fly(a, 0.3, body_rate=rate)
    sb = fly(b, 0.3, body_rate=rate, attitude=quat(roll=1.0, pitch=0.4))
    assert all(np.array_equal(x.state9, y.state9) for x, y in zip(sa, sb, strict=True))
    w = np.array([s.body_rate for s in sa])
    t = DT * np.arange(1, len(sa) + 1)
    assert np.all(np.abs(w[t >= 0.15, :2] - rate[:2]) < 0.1)
    assert t[np.argmax(w[:, 0] >= 0.9 * rate[0])] < 0.06  # roll rate 90 % rise (measured ~0.03 s)
    assert np.max(w[:, 0]) < 1.1 * rate[0]
    fast = plant(mode="rate")
    fly(fast, 0.05, body_rate=np.array([25.0, 0.0, 0.0]))  # rate mode does not clip to MC_ROLLRATE_MAX
    assert fast.rate_setpoint[0] == 25.0


def test_yaw_invariance():
    """The same manoeuvre at two headings (and the wind turned with it): the trajectories are rotated."""
    def run(yaw):
        c, s = math.cos(yaw), math.sin(yaw)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        yq = np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])
        p = Px4Plant(hover_thrust_error=0.0)
        p.reset(Rz @ START, Rz @ np.array([0.3, 1.0, 0.0]), yq, p.mass * GRAVITY)
        out = []
        for k in range(400):
            q = quat(roll=0.6 * math.sin(k / 60.0), pitch=0.2, yaw=yaw + 0.1)
            p.step(11.0 + math.sin(k / 30.0), q, DT, Rz @ np.array([0.5, -2.0, 0.3]))
            out.append(p.state())
        return Rz, out

    R0, a = run(0.0)
    R1, b = run(1.1)
    for x, y in zip(a, b, strict=True):
        assert np.allclose(R1 @ x.position, y.position, atol=1e-9)
        assert np.allclose(R1 @ x.velocity, y.velocity, atol=1e-9)
        assert np.allclose(x.body_rate, y.body_rate, atol=1e-9)


# -- the planned perch ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def perch_plan():
    """A planned perch of the default scenario: the plan the sagittal trial 0 had on entering its last 0.7 s."""
    log = TrialLog()
    run_trial("ow+tr", Scenario(), 0, 0, Library.open(), plant="sagittal", log=log)
    t0, traj = next((t, tr) for t, tr, _ in log.plans if tr.end_time - t <= 0.7)
    return traj


def test_the_vehicle_flies_the_planned_perch_within_its_limits(perch_plan):
    traj = perch_plan
    start, end = traj.end_time - 0.6, traj.end_time
    ts = np.linspace(start, end, 61)
    c = traj.sample(ts)[2] + [0.0, 0.0, GRAVITY]
    roll = np.arctan2(-c[:, 1], c[:, 2])
    assert roll[-1] == pytest.approx(math.radians(70.0), abs=1e-6) and roll.max() - roll.min() > math.radians(60.0)
    lag = attitude_response(Px4Plant(hover_thrust_error=0.0)).ramp_lag
    plain = fly_trajectory(Px4Plant(hover_thrust_error=0.1), traj, start, end)
    led = fly_trajectory(Px4Plant(hover_thrust_error=0.1), traj, start, end, lead=lag)
    for tr in (plain, led):
        assert tr.max_collective < 1.0 and 0.0 <= tr.actuator_range[0] <= tr.actuator_range[1] <= 1.0
        assert tr.peak_rate < math.radians(Px4Params().mc_rollrate_max)
    assert plain.saturated == 0.0  # PX4's default attitude loop never asks for more than the rotors give here
    # the default attitude loop trails the flip by its ramp lag: leading the command by it removes most of the error
    assert plain.end_error > math.radians(8.0)
    assert abs(led.end_error) < 0.5 * plain.end_error
    rate = fly_trajectory(Px4Plant(mode="rate", hover_thrust_error=0.1), traj, start, end,
                          rate_command=lambda q, qd, ff: px4_attitude_rate(q, qd) + ff)
    assert rate.max_tilt_error < plain.max_tilt_error  # the rate feed-forward that attitude mode drops


# -- closed loop ------------------------------------------------------------------------------------------------
def test_closed_loop_trials_complete():
    lib = Library.open()
    results = [run_trial("ow+tr", Scenario(), 0, i, lib, plant="px4") for i in range(3)]
    known = ("success", "missed the surface", "impact outside the box", "hit the ground", "timeout", "abort")
    for r in results:
        assert isinstance(r, TrialResult) and r.reason.startswith(known)
        assert r.impact is None or all(math.isfinite(v) for v in r.impact.values())
    print(f"px4 closed loop, ow+tr, seed 0, trials 0-2: {sum(r.success for r in results)}/3 successes "
          f"({[r.reason for r in results]})")


def test_rate_mode_closed_loop_flies_the_controllers_own_attitude_loop():
    """In offboard rate mode the plant ignores the attitude: the controller's rate command (its attitude feedback)
    alone keeps the vehicle upright and near the follow point until the perch starts."""
    lib = Library.open()
    sc = Scenario(offboard_mode="rate")
    log = TrialLog()
    r = run_trial("ow+tr", sc, 0, 0, lib, plant="px4", log=log)
    assert isinstance(r, TrialResult)
    follow = [k for k, s in enumerate(log.status) if s == "following"]
    assert len(follow) > 30
    roll = np.abs(np.array(log.roll)[follow])
    assert roll.max() < math.radians(30.0)
    rel = np.array([q[:3] - s for q, s in zip(log.quad, log.surface, strict=True)])[follow]
    assert np.all(np.abs(rel[-1] - [0.0, -sc.start_behind, sc.start_above]) < 0.5)
    with pytest.raises(InvalidInputError, match="attitudes only"):
        run_trial("ow+tr", sc, 0, 0, lib, plant="sagittal")
