"""Triple integrator, surface frame, eq. (1) and Property 2 against references."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

import lodwlib
from lodwlib import ScanSpec, transform_waypoints, transition_matrix

A = np.zeros((9, 9))
A[0:3, 3:6] = np.eye(3)
A[3:6, 6:9] = np.eye(3)


@pytest.mark.parametrize("t", [-1.3, -0.5, 0.0, 0.25, 2.0])
def test_transition_matrix_is_expm(t: float) -> None:
    np.testing.assert_allclose(transition_matrix(t), scipy.linalg.expm(A * t), atol=1e-12)


def test_surface_frame_orthonormal_and_limits() -> None:
    for phi in np.linspace(0, math.pi / 2, 7):
        z, y = lodwlib.surface_frame(phi)
        assert abs(z @ y) < 1e-15 and abs(np.linalg.norm(z) - 1) < 1e-15 and abs(np.linalg.norm(y) - 1) < 1e-15
    z, _ = lodwlib.surface_frame(0.0)
    np.testing.assert_allclose(z, [0, 0, 1])  # roof: normal up
    z, _ = lodwlib.surface_frame(math.pi / 2)
    np.testing.assert_allclose(z, [0, -1, 0], atol=1e-16)  # wall facing the approaching quadrotor


def test_terminal_state_eq1_with_sign_fix() -> None:
    spec = ScanSpec(normal_speed=1.1, tangential_speed=0.4, contact_offset=0.12)
    phi = math.radians(70)
    p_s, v_s = np.array([0.3, 2.0, 1.2]), np.array([0.0, 3.0, 0.1])
    x = lodwlib.terminal_state(p_s, v_s, phi, spec)
    z, y = lodwlib.surface_frame(phi)
    np.testing.assert_allclose(x[0:3], p_s + 0.12 * z)  # outside the surface
    assert (x[0:3] - p_s) @ z > 0
    np.testing.assert_allclose(x[3:6], v_s - 1.1 * z + 0.4 * y)
    np.testing.assert_allclose(x[6:9], lodwlib.GRAVITY * z - [0, 0, lodwlib.GRAVITY])
    # thrust direction a + g e3 is along the normal: roll equals the inclination
    thrust = x[6:9] + [0, 0, lodwlib.GRAVITY]
    assert math.atan2(-thrust[1], thrust[2]) == pytest.approx(phi)
    # relative normal velocity at impact is -v_n (inside the success range [-2, -0.5])
    assert (x[3:6] - v_s) @ z == pytest.approx(-1.1)


def test_transform_waypoints_matches_expm_rule() -> None:
    rng = np.random.default_rng(3)
    states = rng.normal(size=(5, 9))
    old = states[0].copy()
    new = old + rng.normal(size=9)
    T = 0.4
    out = transform_waypoints(states, old, new, T)
    for k in range(5):
        np.testing.assert_allclose(out[k], states[k] + scipy.linalg.expm(-A * k * T) @ (new - old), atol=1e-12)
    np.testing.assert_allclose(out[0], new, atol=1e-15)
    back = transform_waypoints(out, new, old, T)
    np.testing.assert_allclose(back, states, atol=1e-12)


def test_transform_waypoints_paper_example_da_zero() -> None:
    """Eq. (odwtranslationexample): with da = 0, waypoint 1 moves by (dp - T dv, dv, 0)."""
    states = np.zeros((3, 9))
    d = np.zeros(9)
    d[0:3] = [0.1, 0.5, -0.2]
    d[3:6] = [0.0, 1.0, 0.3]
    out = transform_waypoints(states, np.zeros(9), d, 0.5)
    np.testing.assert_allclose(out[1, 0:3], d[0:3] - 0.5 * d[3:6])
    np.testing.assert_allclose(out[1, 3:6], d[3:6])
    np.testing.assert_allclose(out[:, 6:9], 0.0)
