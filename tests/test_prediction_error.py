"""scripts/prediction_error.py: the recorder leaves the flight unchanged, and the oracle's estimator parts are zero.

``python scripts/prediction_error.py --trials 100 --seed 1000000`` takes minutes on 2 cores; CI runs a
few trials on the sagittal plant.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys

import pytest

from lodwlib.sim import Scenario, run_trials

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "scripts", "prediction_error.py")


def _script():
    spec = importlib.util.spec_from_file_location("prediction_error", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("index", [0, 1])
def test_the_oracle_has_no_estimator_error(index) -> None:
    """The oracle is told the car's true position and predictable velocity: the position and velocity parts vanish,
    and the total is the car's own deviation from constant velocity."""
    row = _script().one_trial("oracle", Scenario(), 0, index, "sagittal")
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
    mod = _script()
    plain = mod.one_trial("ow+tr", Scenario(), 0, index, "sagittal")
    oracle = mod.one_trial("oracle", Scenario(), 0, index, "sagittal")
    during = mod.one_trial("ow+tr", Scenario(), 0, index, "sagittal", truth="during")
    before = mod.one_trial("ow+tr", Scenario(), 0, index, "sagittal", truth="before")
    assert plain["horizon"] != oracle["horizon"]
    assert during["horizon"] == plain["horizon"]
    assert before["horizon"] == oracle["horizon"]
