"""ENU/FLU <-> NED/FRD conversions (lodwlib.mavlink.frames): analytic cases and round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lodwlib.attitude import attitude_from_thrust, quaternion_to_matrix
from lodwlib.errors import InvalidInputError
from lodwlib.mavlink import frames

finite = st.floats(-1e3, 1e3, allow_nan=False)
vec3 = st.tuples(finite, finite, finite)
unit = st.floats(-1.0, 1.0, allow_nan=False)


def wxyz_to_matrix(q):
    return quaternion_to_matrix(np.array([q[1], q[2], q[3], q[0]]))


def test_vectors_analytic():
    # east-north-up (1, 2, 3) is north 2, east 1, down -3
    assert frames.enu_to_ned([1.0, 2.0, 3.0]).tolist() == [2.0, 1.0, -3.0]
    assert frames.ned_to_enu([2.0, 1.0, -3.0]).tolist() == [1.0, 2.0, 3.0]
    # a roll rate about forward is the same; yaw left (FLU +z) is yaw right negative (FRD -z)
    assert frames.body_flu_to_frd([0.1, 0.2, 0.3]).tolist() == [0.1, -0.2, -0.3]
    stack = np.arange(12.0).reshape(4, 3)
    assert frames.enu_to_ned(stack).shape == (4, 3)
    np.testing.assert_array_equal(frames.ned_to_enu(frames.enu_to_ned(stack)), stack)


@given(vec3)
def test_vector_round_trips(v):
    np.testing.assert_array_equal(frames.ned_to_enu(frames.enu_to_ned(v)), np.array(v))
    np.testing.assert_array_equal(frames.body_frd_to_flu(frames.body_flu_to_frd(v)), np.array(v))


def test_level_attitudes():
    # level, body x east (yaw 0 in ENU): in NED the body x is still east, i.e. yaw +90 deg
    q = frames.quaternion_enu_to_ned([0.0, 0.0, 0.0, 1.0])
    R = wxyz_to_matrix(q)
    np.testing.assert_allclose(R[:, 0], [0.0, 1.0, 0.0], atol=1e-12)  # FRD x -> NED east
    np.testing.assert_allclose(R[:, 2], [0.0, 0.0, 1.0], atol=1e-12)  # FRD z (down) -> NED down
    yaw = math.atan2(R[1, 0], R[0, 0])
    assert yaw == pytest.approx(math.pi / 2)
    # level facing north in ENU (yaw +90) is NED yaw 0: the identity
    q_north = np.array([0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)])
    np.testing.assert_allclose(frames.quaternion_enu_to_ned(q_north), [1.0, 0.0, 0.0, 0.0], atol=1e-12)


def test_thrust_axis_maps_to_minus_frd_z():
    # a thrust tilted toward north (ENU) is body -z_FRD pointing north and up in NED
    q, R = attitude_from_thrust(np.array([0.0, math.sin(0.3), math.cos(0.3)]), 0.0)
    q_ned = frames.quaternion_enu_to_ned(q)
    R_ned = wxyz_to_matrix(q_ned)
    thrust_ned = -R_ned[:, 2]
    np.testing.assert_allclose(thrust_ned, frames.enu_to_ned(R[:, 2]), atol=1e-12)
    assert thrust_ned[0] > 0 and thrust_ned[2] < 0


@settings(max_examples=200)
@given(st.tuples(unit, unit, unit, unit).filter(lambda q: sum(c * c for c in q) > 1e-3), vec3)
def test_quaternion_round_trip_and_vectors(q, v):
    q = np.array(q) / np.linalg.norm(q)
    back = frames.quaternion_ned_to_enu(frames.quaternion_enu_to_ned(q))
    # the same rotation (sign free)
    np.testing.assert_allclose(quaternion_to_matrix(back), quaternion_to_matrix(q), atol=1e-9)
    # rotating a body vector commutes with the conversion: P (R v) = R' (B v)
    R = quaternion_to_matrix(q)
    R_ned = wxyz_to_matrix(frames.quaternion_enu_to_ned(q))
    v = np.array(v)
    np.testing.assert_allclose(frames.enu_to_ned(R @ v), R_ned @ frames.body_flu_to_frd(v), atol=1e-6)
    stack = np.stack([q, -q])
    assert frames.quaternion_enu_to_ned(stack).shape == (2, 4)


def test_landing_target_flat_pad_is_identity():
    np.testing.assert_allclose(frames.landing_target_normal([1.0, 0.0, 0.0, 0.0]), [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(frames.landing_target_quaternion([0.0, 0.0, 1.0]), [1.0, 0.0, 0.0, 0.0],
                               atol=1e-12)


@settings(max_examples=200)
@given(vec3.filter(lambda n: np.linalg.norm(n) > 1e-3), st.none() | vec3)
def test_landing_target_round_trip(n, forward):
    n = np.array(n)
    q = frames.landing_target_quaternion(n, forward)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    np.testing.assert_allclose(frames.landing_target_normal(q), n / np.linalg.norm(n), atol=1e-9)


def test_car_window_normal():
    # a 70 deg window on a car driving north (ENU +y): its outward normal points back and up
    phi = math.radians(70.0)
    n = np.array([0.0, -math.sin(phi), math.cos(phi)])
    q = frames.landing_target_quaternion(n, forward=[0.0, 1.0, 0.0])
    z_target_ned = wxyz_to_matrix(q)[:, 2]
    np.testing.assert_allclose(-z_target_ned, [-math.sin(phi), 0.0, -math.cos(phi)], atol=1e-12)


@pytest.mark.parametrize("bad", [[1.0, 2.0], "abc", [[1.0, 2.0]], None])
def test_bad_vectors(bad):
    with pytest.raises(InvalidInputError):
        frames.enu_to_ned(bad)


@pytest.mark.parametrize("bad", [[0.0, 0.0, 0.0, 0.0], [math.nan, 0, 0, 1], [1.0, 0.0, 0.0]])
def test_bad_quaternions(bad):
    with pytest.raises(InvalidInputError):
        frames.quaternion_ned_to_enu(bad)
    with pytest.raises(InvalidInputError):
        frames.landing_target_normal(bad)
    with pytest.raises(InvalidInputError):
        frames.landing_target_quaternion([0.0, 0.0, 0.0])
