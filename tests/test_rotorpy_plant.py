"""RotorPyPlant: RotorPy's multirotor behind the Plant interface (optional extra ``rotorpy``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("rotorpy")

from scipy.spatial.transform import Rotation  # noqa: E402

from lodwlib.constants import GRAVITY  # noqa: E402
from lodwlib.errors import InvalidInputError  # noqa: E402
from lodwlib.sim.plant import SagittalPlant  # noqa: E402
from lodwlib.sim.rotorpy_plant import (  # noqa: E402
    RotorPyPlant,
    RotorPyWind,
    load_vehicle,
    roll_quaternion,
    rotorpy_wind,
)

DT = 1.0 / 600.0
ZERO = np.zeros(3)


def fly(plant, thrust, roll, seconds, wind=ZERO, every_step=None):
    """Step ``plant`` under constant commands; return the state after every step."""
    out = []
    for i in range(round(seconds / DT)):
        w = wind(i * DT) if callable(wind) else wind
        plant.step(thrust, roll_quaternion(roll), DT, w)
        out.append(plant.state())
    return out


def hover_plant(**kw):
    p = RotorPyPlant(**kw)
    p.reset(np.array([0.0, 0.0, 1.0]), ZERO, roll_quaternion(0.0), p.mass * GRAVITY)
    return p


def test_default_vehicle_is_the_hummingbird():
    p = RotorPyPlant()
    assert p.mass == pytest.approx(0.5)
    assert p.max_thrust == pytest.approx(4 * 5.57e-6 * 1500.0**2)
    assert p.vehicle.control_abstraction == "cmd_ctatt"
    assert p.vehicle.kp_att == pytest.approx(544.0)
    cf = RotorPyPlant(load_vehicle("crazyflie"))
    assert cf.mass == pytest.approx(0.03)


def test_hover_holds_position():
    p = hover_plant()
    states = fly(p, p.mass * GRAVITY, 0.0, 1.0)
    pos = np.array([s.position for s in states])
    assert np.max(np.linalg.norm(pos - [0.0, 0.0, 1.0], axis=1)) < 0.01
    assert np.max(np.abs(states[-1].acceleration)) < 0.05
    assert states[-1].thrust == pytest.approx(p.mass * GRAVITY, rel=1e-3)
    assert abs(states[-1].roll) < 1e-6


def test_quaternion_convention_matches_the_sagittal_roll():
    for phi in (0.3, -0.7, 1.2):
        q = roll_quaternion(phi)
        R = Rotation.from_quat(q).as_matrix()  # scipy's (and RotorPy's) scalar-last convention
        assert np.allclose(R, Rotation.from_euler("x", phi).as_matrix(), atol=1e-12)
        assert np.allclose(R[:, 2], [0.0, -math.sin(phi), math.cos(phi)], atol=1e-12)
        p = RotorPyPlant()
        p.reset(ZERO, ZERO, roll_quaternion(phi), 4.0)
        s = p.state()
        assert s.roll == pytest.approx(phi, abs=1e-12)
        assert np.allclose(s.body_axis, Rotation.from_quat(p.quaternion).as_matrix()[:, 2], atol=1e-12)
        assert s.thrust == pytest.approx(4.0)


@pytest.mark.parametrize("aero, seconds, rel", [(False, 0.6, 0.05), (True, 0.35, 0.2)])
def test_positive_roll_accelerates_towards_minus_y_like_the_sagittal_plant(aero, seconds, rel):
    phi = 0.2
    rp = RotorPyPlant(aero=aero)
    sp = SagittalPlant()
    for p in (rp, sp):
        p.reset(np.array([0.0, 0.0, 1.0]), ZERO, roll_quaternion(0.0), p.mass * GRAVITY)
    a_r = fly(rp, rp.mass * GRAVITY / math.cos(phi), phi, seconds)[-1]
    a_s = fly(sp, sp.mass * GRAVITY / math.cos(phi), phi, seconds)[-1]
    assert a_r.roll == pytest.approx(phi, abs=0.01)
    assert a_r.acceleration[1] < 0.0 and a_r.velocity[1] < 0.0
    assert a_r.acceleration[1] == pytest.approx(a_s.acceleration[1], rel=rel)
    if not aero:
        assert a_r.acceleration[1] == pytest.approx(-GRAVITY * math.tan(phi), rel=0.02)
    assert abs(a_r.acceleration[2]) < 0.1
    assert abs(a_r.position[2] - 1.0) < 0.03


@pytest.mark.parametrize("target", [0.5, -0.5])
def test_roll_step_settles_with_the_right_sign(target):
    p = hover_plant()
    states = fly(p, p.mass * GRAVITY / math.cos(target), target, 0.8)
    roll = np.array([s.roll for s in states])
    rate = np.array([s.roll_rate for s in states])
    t = DT * np.arange(1, len(states) + 1)
    assert np.all(np.sign(roll[5:]) == np.sign(target))
    assert np.max(np.sign(target) * rate) > 1.0  # rotates towards the target
    assert t[np.argmax(np.abs(roll) >= 0.9 * abs(target))] < 0.25  # 90% rise (measured 0.18 s)
    assert np.all(np.abs(roll[t >= 0.35] - target) < 0.01)  # within 2% from 0.35 s on (measured 0.27 s)
    assert np.max(np.sign(target) * roll) < abs(target) * 1.02  # no significant overshoot


def test_state9_shape_and_finite():
    p = hover_plant()
    fly(p, 6.0, 0.3, 0.2, wind=np.array([1.0, -2.0, 0.5]))
    x = p.state().state9
    assert x.shape == (9,)
    assert np.all(np.isfinite(x))


def test_constant_wind_pushes_the_hover_along_the_wind():
    calm = hover_plant()
    windy = hover_plant()
    hover = calm.mass * GRAVITY
    s_calm = fly(calm, hover, 0.0, 0.5)
    s_wind = fly(windy, hover, 0.0, 0.5, wind=np.array([0.0, 3.0, 0.0]))
    assert s_wind[0].acceleration[1] > 0.5  # drag of the 3 m/s airspeed (rotor + frame drag: ~1.3 m/s^2)
    assert s_wind[-1].velocity[1] > 0.2 and s_wind[-1].position[1] > 0.05
    assert abs(s_calm[-1].velocity[1]) < 1e-6 and abs(s_calm[-1].position[1]) < 1e-6
    no_aero = hover_plant(aero=False)
    s_no = fly(no_aero, hover, 0.0, 0.5, wind=np.array([0.0, 3.0, 0.0]))
    assert abs(s_no[-1].velocity[1]) < 1e-6  # wind acts only through RotorPy's aerodynamics


def test_acceleration_is_the_actual_one():
    p = hover_plant()
    wind = np.array([0.5, 2.0, -0.3])
    fly(p, 6.5, 0.4, 0.3, wind=wind)  # past the rotor and attitude transients
    for _ in range(100):
        s0 = p.state()
        p.step(6.5, roll_quaternion(0.4), DT, wind)
        s1 = p.state()
        fd = (s1.velocity - s0.velocity) / DT
        assert np.allclose(0.5 * (s0.acceleration + s1.acceleration), fd, atol=2e-3)
    assert s1.acceleration[2] != pytest.approx(s1.thrust * math.cos(s1.roll) / p.mass - GRAVITY, abs=1e-3)  # drag


def test_rk4_agrees_with_rotorpy_solve_ivp():
    a = hover_plant()
    b = hover_plant(integrator="solve_ivp")
    wind = rotorpy_wind(2.0, seed=3)
    for i in range(300):
        cmd = (5.5 + math.sin(i / 40.0), roll_quaternion(0.6 * math.sin(i / 60.0)))
        a.step(*cmd, DT, wind(i * DT))
        b.step(*cmd, DT, wind(i * DT))
    sa, sb = a.state(), b.state()
    assert np.allclose(sa.position, sb.position, atol=1e-4)
    assert np.allclose(sa.velocity, sb.velocity, atol=1e-3)
    assert sa.roll == pytest.approx(sb.roll, abs=1e-4)


@pytest.mark.parametrize("gusty", [False, True])
def test_calling_state_does_not_change_the_trajectory(gusty):
    wind = rotorpy_wind(2.0, seed=1) if gusty else (lambda t: np.array([0.0, -2.0, 0.0]))
    a, b = hover_plant(), hover_plant()
    for i in range(200):
        cmd = (5.0 + 2.0 * math.sin(i / 30.0), roll_quaternion(0.5 * math.sin(i / 50.0)))
        a.step(*cmd, DT, wind(i * DT))
        a.state()
        b.step(*cmd, DT, wind(i * DT))
    assert np.allclose(a.state().state9, b.state().state9, rtol=0, atol=1e-12)
    assert np.allclose(a.rotor_speeds, b.rotor_speeds, rtol=0, atol=1e-9)


def test_thrust_saturates_at_the_rotor_limit():
    p = hover_plant()
    s = fly(p, 3.0 * p.max_thrust, 0.0, 0.2)[-1]
    assert s.thrust == pytest.approx(p.max_thrust, rel=1e-6)
    assert np.all(p.rotor_speeds <= p.vehicle.rotor_speed_max)
    p.reset(ZERO, ZERO, roll_quaternion(0.0), 2.0 * p.max_thrust)
    assert p.state().thrust == pytest.approx(p.max_thrust)
    q = hover_plant()
    s = fly(q, -5.0, 0.0, 0.2)[-1]  # a negative command stops the rotors: free fall
    assert s.thrust == pytest.approx(0.0, abs=1e-6)
    assert -GRAVITY < s.acceleration[2] < -GRAVITY + 0.2  # frame drag of the ~2 m/s descent


def test_wind_field():
    w = rotorpy_wind(2.0, seed=7)
    assert isinstance(w, RotorPyWind)
    ts = np.arange(0.0, 200.0, 0.05)
    samples = np.array([w(t) for t in ts])
    assert np.allclose(samples.mean(axis=0), [0.0, -2.0, 0.0], atol=0.1)
    assert np.allclose(samples.std(axis=0), 0.4, rtol=0.3)
    assert np.array_equal(w(1.234), rotorpy_wind(2.0, seed=7)(1.234))  # a pure function of t and the seed
    assert not np.array_equal(w(1.234), rotorpy_wind(2.0, seed=8)(1.234))
    assert np.array_equal(rotorpy_wind(0.0, seed=1)(3.0), ZERO)
    along_x = rotorpy_wind(1.5, seed=1, direction=(2.0, 0.0, 0.0), gust_std=0.0)
    assert np.allclose(along_x(10.0), [1.5, 0.0, 0.0])


def test_bad_input():
    with pytest.raises(InvalidInputError):
        RotorPyPlant("no-such-quad")
    with pytest.raises(InvalidInputError):
        RotorPyPlant(integrator="euler")
    with pytest.raises(InvalidInputError):
        RotorPyPlant().reset(ZERO, ZERO, np.full(4, np.nan), 1.0)
    with pytest.raises(InvalidInputError):
        RotorPyPlant().reset(ZERO, ZERO, 0.3, 1.0)  # a roll angle is not an attitude
    with pytest.raises(InvalidInputError):
        rotorpy_wind(1.0, direction=ZERO)
    with pytest.raises(InvalidInputError):
        rotorpy_wind(1.0, gust_std=-1.0)
