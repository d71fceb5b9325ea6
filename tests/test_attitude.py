"""Quaternion conventions, the thrust-axis attitude, the body-rate feed-forward, the disturbance observer."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lodwlib.attitude import (
    attitude_error,
    attitude_from_thrust,
    body_axis,
    body_rate_feedforward,
    integrate_attitude,
    matrix_to_quaternion,
    quaternion_to_matrix,
    yaw_of,
)
from lodwlib.constants import GRAVITY
from lodwlib.observer import DisturbanceObserver


def test_quaternions_agree_with_scipy():
    rng = np.random.default_rng(0)
    for q in rng.normal(size=(500, 4)):
        q /= np.linalg.norm(q)
        R = Rotation.from_quat(q).as_matrix()  # scipy: scalar last, like ours
        np.testing.assert_allclose(quaternion_to_matrix(q), R, atol=1e-12)
        np.testing.assert_allclose(body_axis(q), R[:, 2], atol=1e-12)
        back = matrix_to_quaternion(R)
        assert back[3] >= 0.0
        np.testing.assert_allclose(Rotation.from_quat(back).as_matrix(), R, atol=1e-12)


def test_integrate_attitude_and_attitude_error_against_scipy():
    """A constant body rate w for h turns q into q Exp(w h) (scipy's rotation vector, body frame); the error from
    q to that attitude is 2 sin(|w h| / 2) along the axis, in q's body axes, and the shortest way round."""
    rng = np.random.default_rng(1)
    for _ in range(300):
        q = Rotation.random(random_state=rng).as_quat()
        w, h = rng.normal(0.0, 5.0, 3), rng.uniform(0.0, 0.3)
        expected = Rotation.from_quat(q) * Rotation.from_rotvec(w * h)
        got = integrate_attitude(q, w, h)
        np.testing.assert_allclose(quaternion_to_matrix(got), expected.as_matrix(), atol=1e-9)
        rv = Rotation.from_quat(q).inv() * Rotation.from_quat(got)
        vec = rv.as_rotvec()
        angle = np.linalg.norm(vec)
        e = attitude_error(q, got)
        np.testing.assert_allclose(e, 2.0 * math.sin(0.5 * angle) * vec / max(angle, 1e-300), atol=1e-9)
        np.testing.assert_allclose(attitude_error(q, -got), e, atol=1e-12)  # the sign of q_d is no matter
    # a roll step of 0.2 rad from level: error 2 sin(0.1) about body x
    level = np.array([0.0, 0.0, 0.0, 1.0])
    roll = Rotation.from_euler("x", 0.2).as_quat()
    np.testing.assert_allclose(attitude_error(level, roll), [2.0 * math.sin(0.1), 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(integrate_attitude(level, np.zeros(3), 0.1), level)


def test_attitude_from_thrust_axis_and_yaw():
    rng = np.random.default_rng(1)
    for _ in range(300):
        c = rng.normal(size=3)
        c[2] = abs(c[2]) + 0.2
        yaw = rng.uniform(-math.pi, math.pi)
        q, R = attitude_from_thrust(c, yaw)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R[:, 2], c / np.linalg.norm(c), atol=1e-12)
        np.testing.assert_allclose(quaternion_to_matrix(q), R, atol=1e-12)
        # the body y axis is horizontal-perpendicular to the yaw direction: body x keeps the yaw's heading
        assert abs(R[:, 1] @ np.array([math.cos(yaw), math.sin(yaw), 0.0])) < 1e-12
        # a level attitude keeps exactly the yaw asked for
        q_level, _ = attitude_from_thrust(np.array([0.0, 0.0, 2.0]), yaw)
        assert yaw_of(q_level) == pytest.approx(yaw, abs=1e-12)
    # the paper's roll: yaw 0 and b3 = (0, -sin phi, cos phi) is R_x(phi)
    phi = 0.7
    q, _ = attitude_from_thrust(np.array([0.0, -math.sin(phi), math.cos(phi)]), 0.0)
    np.testing.assert_allclose(Rotation.from_quat(q).as_euler("xyz"), [phi, 0.0, 0.0], atol=1e-12)


def test_thrust_along_yaw_direction_is_not_singular():
    q, R = attitude_from_thrust(np.array([1.0, 0.0, 0.0]), 0.0)
    np.testing.assert_allclose(R[:, 2], [1.0, 0.0, 0.0], atol=1e-12)
    assert np.all(np.isfinite(q))


def test_body_rate_feedforward_matches_a_finite_difference():
    rng = np.random.default_rng(2)
    h = 1e-6
    for _ in range(50):
        a0 = rng.normal(size=3) * 3.0
        j = rng.normal(size=3) * 20.0
        yaw = rng.uniform(-3, 3)
        c0 = a0 + np.array([0.0, 0.0, GRAVITY])
        _, R0 = attitude_from_thrust(c0, yaw)
        _, R1 = attitude_from_thrust(c0 + h * j, yaw)
        # the rate that turns b3: the component of the numerical rate orthogonal to b3 (yaw rate aside)
        W = (R0.T @ R1 - R1.T @ R0) / (2.0 * h)
        omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
        ff = body_rate_feedforward(R0, c0, j)
        np.testing.assert_allclose(ff[:2], omega[:2], rtol=1e-4, atol=1e-5)
        assert ff[2] == pytest.approx(0.0, abs=1e-9)  # the feed-forward carries no rate about the thrust axis
        assert np.linalg.norm(ff) <= np.linalg.norm(j) / np.linalg.norm(c0) + 1e-9


def test_observer_converges_to_a_constant_disturbance_from_commanded_thrust():
    m, d0 = 0.8, np.array([0.4, -1.2, 0.3])
    obs = DisturbanceObserver(0.1)
    b3 = np.array([0.0, -math.sin(0.3), math.cos(0.3)])
    dt = 1 / 30
    for k in range(200):
        f = m * GRAVITY * (1.0 + 0.1 * math.sin(k))
        obs.command(f)
        a = f / m * b3 - np.array([0.0, 0.0, GRAVITY]) + d0  # the commanded thrust is applied at once
        est = obs.update(dt, a, b3, m)
    np.testing.assert_allclose(est, d0, atol=1e-9)


def test_observer_models_the_rotor_lag():
    """With a first-order lag on the thrust, the lag model recovers d exactly; ignoring it does not."""
    m, tau, dt = 1.0, 0.02, 1 / 30
    d0 = np.array([0.0, 0.5, -0.2])
    b3 = np.array([0.0, 0.0, 1.0])
    lagged, plain = DisturbanceObserver(0.1, tau), DisturbanceObserver(0.1, 0.0)
    applied = m * GRAVITY
    errs_lag, errs_plain = [], []
    for k in range(300):
        f = m * GRAVITY * (1.3 if k % 2 else 0.7)  # a bang-bang command, as thrust regulation gives
        for obs in (lagged, plain):
            obs.command(f)
        applied = f + (applied - f) * math.exp(-dt / tau)
        a = applied / m * b3 - np.array([0.0, 0.0, GRAVITY]) + d0
        errs_lag.append(np.linalg.norm(lagged.update(dt, a, b3, m) - d0))
        errs_plain.append(np.linalg.norm(plain.update(dt, a, b3, m) - d0))
    assert max(errs_lag[200:]) < 0.05
    assert max(errs_plain[200:]) > 0.1
