"""Settings dataclasses: validation, defaults, TOML round trip."""

from __future__ import annotations

import math

import numpy as np
import pytest

import lodwlib
from lodwlib import InvalidInputError, ScanSpec, Uncertainty, VehicleLimits


def test_defaults_allow_perching_at_70_degrees() -> None:
    lim = VehicleLimits()
    assert lim.perch_acceleration_ok(math.radians(70))
    a = lodwlib.terminal_state([0, 0, 1.2], [0, 3, 0], math.radians(70))[6:9]
    assert np.all(a <= np.asarray(lim.max_acceleration)) and np.all(a >= np.asarray(lim.min_acceleration))
    assert lim.min_acceleration[2] == pytest.approx(-lodwlib.GRAVITY)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_velocity": (1.0, float("nan"), 1.0)},
        {"max_velocity": (1.0, 1.0)},
        {"max_jerk": (0.0, 1.0, 1.0)},
        {"min_acceleration": (1.0, -1.0, -1.0)},
        {"max_acceleration": (-1.0, 1.0, 1.0)},
        {"ground_clearance": -0.1},
        {"thrust_to_weight": 0.9},
        {"max_body_rate": float("inf")},
    ],
)
def test_limits_reject_bad_values(kwargs: dict) -> None:
    with pytest.raises(InvalidInputError):
        VehicleLimits(**kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"target_position_std": (-0.1, 0.1, 0.1)},
        {"tracking_std": (0.1,) * 8},
        {"target_velocity_std": (0.1, float("inf"), 0.1)},
        {"cross_term": 1},
    ],
)
def test_uncertainty_rejects_bad_values(kwargs: dict) -> None:
    with pytest.raises(InvalidInputError):
        Uncertainty(**kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"segment_time": 0.0},
        {"segment_time": -1.0},
        {"n_waypoints": 0},
        {"n_waypoints": 2.5},
        {"duration_factors": (0.5, 1.0)},
        {"hover_dy": ()},
        {"hover_dz": (1.0, 1.0)},
    ],
)
def test_scan_rejects_bad_values(kwargs: dict) -> None:
    with pytest.raises(InvalidInputError):
        ScanSpec(**kwargs)


def test_error_is_value_error_and_names_argument() -> None:
    with pytest.raises(ValueError, match="segment_time"):
        ScanSpec(segment_time=-1)


def test_sigma_T_is_the_papers_form_and_cross_term_optional() -> None:
    unc = Uncertainty((0.1, 0.2, 0.3), (0.4, 0.5, 0.6), (0.0,) * 9)
    T = 0.7
    var_p, var_v, cov = unc.target_moments(T)
    sp, sv = np.array([0.1, 0.2, 0.3]), np.array([0.4, 0.5, 0.6])
    np.testing.assert_allclose(var_p, T**2 * sv**2 + sp**2)
    np.testing.assert_allclose(var_v, sv**2)
    np.testing.assert_array_equal(cov, 0.0)
    np.testing.assert_allclose(unc.replace(cross_term=True).target_moments(T)[2], T * sv**2)


def test_toml_round_trip(tmp_path) -> None:
    lim = VehicleLimits(max_jerk=(55.0, 61.5, 70.0), ground_height=0.25)
    unc = Uncertainty(cross_term=True)
    scan = ScanSpec(segment_time=0.42, n_waypoints=3, hover_dz=(0.0, 1.0))
    path = tmp_path / "cfg.toml"
    lodwlib.save_config(path, lim, unc, scan, header="test config")
    back = lodwlib.load_config(path)
    assert back["limits"] == lim and back["uncertainty"] == unc and back["scan"] == scan


def test_toml_unknown_key_and_bad_file(tmp_path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text("[limits]\nmax_speed = 3\n")
    with pytest.raises(InvalidInputError, match="max_speed"):
        lodwlib.load_config(p)
    p.write_text("[limits\n")
    with pytest.raises(InvalidInputError, match="TOML"):
        lodwlib.load_config(p)
    with pytest.raises(InvalidInputError, match="cannot read"):
        lodwlib.load_config(tmp_path / "missing.toml")
