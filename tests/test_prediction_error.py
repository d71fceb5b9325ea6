"""scripts/prediction_error.py: the recorder leaves the flight unchanged, and the oracle's estimator parts are zero.

``python scripts/prediction_error.py --trials 100 --seed 1000000`` takes minutes on 2 cores; CI runs a
few trials on the sagittal plant.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from script_module import ROOT, load_script, script_path

from lodwlib.planner import SurfacePrediction
from lodwlib.sim import Scenario, run_trials

SCRIPT = script_path("prediction_error")


@pytest.mark.parametrize("index", [0, 1])
def test_the_oracle_has_no_estimator_error(index) -> None:
    """The oracle is told the car's true position and predictable velocity: the position and velocity parts vanish,
    and the total is the car's own deviation from constant velocity."""
    row = load_script("prediction_error").one_trial("oracle", Scenario(), 0, index, "sagittal")
    pos, vel, car, total = row["normal"]
    assert abs(pos) < 1e-12 and abs(vel) < 1e-12
    assert total == pytest.approx(car, abs=1e-12)
    assert 0.0 < row["horizon"] < 1.0


def test_the_recorder_flies_the_methods_trials(tmp_path) -> None:
    out = tmp_path / "pe.json"
    r = subprocess.run([sys.executable, SCRIPT, "--plant", "sagittal", "--trials", "3", "--seed", "0", "--jobs", "1",
                        "--json", str(out)], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    rows = json.loads(out.read_text())["rows"]
    direct = run_trials("ow+tr", Scenario(), trials=3, seed=0, plant="sagittal")
    assert [row["success"] for row in rows] == [t.success for t in direct]
    assert [row["reason"] for row in rows] == [t.reason for t in direct]
    # the parts add up to the total, along both axes
    for row in rows:
        for axis in ("normal", "tangent"):
            assert sum(row[axis][:3]) == pytest.approx(row[axis][3], abs=1e-12)
    assert "| total | normal |" in r.stdout


@pytest.mark.parametrize("index", [0, 3])
def test_truth_switches_at_the_attitude_stage(index) -> None:
    """``--truth during`` flies the method's own approach (the same entry into the attitude stage: the same
    horizon to the plan's end), ``--truth before`` the oracle's, each up to that entry."""
    mod = load_script("prediction_error")
    plain = mod.one_trial("ow+tr", Scenario(), 0, index, "sagittal")
    oracle = mod.one_trial("oracle", Scenario(), 0, index, "sagittal")
    during = mod.one_trial("ow+tr", Scenario(), 0, index, "sagittal", truth="during")
    before = mod.one_trial("ow+tr", Scenario(), 0, index, "sagittal", truth="before")
    assert plain["horizon"] != oracle["horizon"]
    assert during["horizon"] == plain["horizon"]
    assert before["horizon"] == oracle["horizon"]


class _Fixed:
    """An estimator that always predicts one surface state (moved along at its velocity)."""

    def __init__(self, position, velocity, normal, yaw_rate=0.0) -> None:
        self.p, self.v, self.w = np.array(position, float), np.array(velocity, float), yaw_rate
        self.n = np.array(normal, float) / np.linalg.norm(normal)

    def update(self, detection) -> bool:
        return True

    def healthy(self, t: float) -> bool:
        return True

    def predict(self, t: float) -> SurfacePrediction:
        return SurfacePrediction(t, self.p + self.v * t, self.v, normal=self.n, yaw_rate=self.w)


def test_scaled_estimator_is_truth_plus_the_scaled_error() -> None:
    """``--scale k``: position, velocity and yaw rate are truth + k (filter - truth), the normal that blend made
    unit; k = 0 is the truth, k = 1 the filter; a filter that knows nothing yet is passed through."""
    mod = load_script("prediction_error")
    s70, c70 = np.sin(np.radians(70.0)), np.cos(np.radians(70.0))
    truth = _Fixed([0.0, 5.0, 1.2], [0.0, 3.0, 0.0], [0.0, -s70, c70], 0.0)
    filt = _Fixed([0.04, 5.1, 1.15], [0.1, 2.7, 0.05], [0.05, -s70, c70 + 0.03], 0.02)
    for k in (0.0, 0.25, 0.5, 1.0):
        got = mod.ScaledEstimator(filt, truth, k).predict(0.4)
        a, b = truth.predict(0.4), filt.predict(0.4)
        np.testing.assert_allclose(got.position, a.position + k * (b.position - a.position), atol=1e-12)
        np.testing.assert_allclose(got.velocity, a.velocity + k * (b.velocity - a.velocity), atol=1e-12)
        assert got.yaw_rate == pytest.approx(k * 0.02, abs=1e-15) and np.linalg.norm(got.normal) == pytest.approx(1.0)
        n = a.normal + k * (b.normal - a.normal)
        np.testing.assert_allclose(got.normal, n / np.linalg.norm(n), atol=1e-12)
    np.testing.assert_allclose(mod.ScaledEstimator(filt, truth, 1.0).predict(0.4).normal, filt.predict(0.4).normal,
                               atol=1e-12)
    unknown = SurfacePrediction(0.4, [np.nan] * 3, [np.nan] * 3, normal=[0.0, -s70, c70])
    blank = type("Blank", (_Fixed,), {"predict": lambda self, t: unknown})([0, 0, 0], [0, 0, 0], [0, 0, 1])
    assert mod.ScaledEstimator(blank, truth, 0.5).predict(0.4) is unknown


def test_scale_zero_has_no_estimator_error() -> None:
    """Told the truth plus 0 x the filter's error, the position and velocity parts at the entry vanish."""
    row = load_script("prediction_error").one_trial("ow+tr", Scenario(), 0, 1, "sagittal", scale=0.0)
    pos, vel, car, total = row["normal"]
    assert abs(pos) < 1e-12 and abs(vel) < 1e-12 and total == pytest.approx(car, abs=1e-12)
