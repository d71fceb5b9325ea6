"""scripts/matched_filter.py: the exact discretisation, and the filters on a car without noise."""

from __future__ import annotations

import numpy as np
import pytest
from script_module import load_script

from lodwlib.sim import Scenario


@pytest.mark.parametrize("h", [0.01, 1 / 30, 0.4])
def test_van_loan_is_the_closed_form(h) -> None:
    """A double integrator driven by white acceleration (intensity q): Phi = [[1, h], [0, 1]],
    Q = q [[h^3/3, h^2/2], [h^2/2, h]]; an OU process a e^{-h/tau}, Q = std^2 (1 - e^{-2h/tau})."""
    mod = load_script("matched_filter")
    Phi, Q = mod.van_loan(np.array([[0.0, 1.0], [0.0, 0.0]]), np.diag([0.0, 2.5]), h)
    np.testing.assert_allclose(Phi, [[1.0, h], [0.0, 1.0]], atol=1e-12)
    np.testing.assert_allclose(Q, 2.5 * np.array([[h ** 3 / 3, h ** 2 / 2], [h ** 2 / 2, h]]), rtol=1e-9, atol=1e-15)
    tau, std = 0.7, 0.3
    Phi, Q = mod.van_loan(np.array([[-1.0 / tau]]), np.array([[2.0 * std ** 2 / tau]]), h)
    assert Phi[0, 0] == pytest.approx(np.exp(-h / tau), rel=1e-12)
    assert Q[0, 0] == pytest.approx(std ** 2 * (1.0 - np.exp(-2.0 * h / tau)), rel=1e-9)


def test_on_a_car_without_noise_every_filter_predicts_the_contact_point() -> None:
    """No speed error, no bumps, no jitter, detections of 1 mm noise: after the ramp each filter's prediction
    0.265 s ahead is the true contact point within 3 cm (the constant-velocity filter, tuned for the real car,
    passes its detection noise on through its velocity), and the matched filter told the nominal speed profile
    within 0.1 mm (its model is then the car's motion exactly)."""
    mod = load_script("matched_filter")
    sc = Scenario(fluct_std=0.0, bump_std=0.0, vel_fluct_y=0.0, vel_fluct_z=0.0, detect_noise=1e-3)
    errors = mod.run_car(sc, 0, mod.HORIZON, 4.0, 5.0, 0.25)
    assert [len(e) for e in errors] == [len(errors[0])] * 3 and len(errors[0]) >= 25
    assert max(map(abs, errors[0])) < 0.03 and max(map(abs, errors[1])) < 0.03
    assert max(map(abs, errors[2])) < 1e-4
