"""End to end: ``lodw sitl`` and ``lodw fly`` as two processes on the loopback (free ports), every wait bounded.

* a perch at the paper's conditions on the sagittal plant (CI) and on the px4 plant (slow): a trial that
  perches in-process (``lodw sim``'s ``run_trial``) perches over MAVLink, the bridge told lodw sim's
  controller settings (:func:`lodwlib.sim.sitl.fly_arguments`);
* a faulty link (10 % of the packets lost, 30 ms of delay both ways): it perches or fails safe, and both
  processes end within their timeouts.

The vehicle sends with ``udpout:127.0.0.1:PORT`` to the bridge listening with ``udpin:127.0.0.1:PORT`` (as
PX4 SITL sends to an offboard program on 14540).
"""

from __future__ import annotations

import os
import sys
from typing import Any

import pytest

pytest.importorskip("pymavlink")

from lodwlib.library import Library  # noqa: E402
from lodwlib.sim import run_trial  # noqa: E402
from lodwlib.sim.simconfig import SimConfig  # noqa: E402
from lodwlib.sim.sitl import SitlSettings, fly_against_sitl  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: Wall-clock bounds (s) on the vehicle and on the bridge after the vehicle ended.
SITL_TIMEOUT, FLY_TIMEOUT = 240.0, 30.0
#: Outcomes a served trial may end with.
REASONS = ("success", "missed the surface", "hit the ground", "timeout", "setpoint stream lost", "no setpoints")


def fly_pair(tmp_path: Any, seed: int, index: int, plant: str, drop: float = 0.0,
             delay: float = 0.0) -> tuple[dict, int, int, str]:
    """Run one trial through ``lodw sitl`` + ``lodw fly`` (this checkout's CLI): (the vehicle's JSON, its exit
    code, the bridge's, its stderr)."""
    env = {**os.environ, "PYTHONPATH": ROOT}
    pair = fly_against_sitl(SimConfig(), seed, index, str(tmp_path), plant=plant,
                            settings=SitlSettings(drop=drop, delay=delay), sitl_timeout=SITL_TIMEOUT,
                            fly_timeout=FLY_TIMEOUT, env=env, command=(sys.executable, "-m", "cli"))
    return pair.vehicle, pair.vehicle_exit, pair.fly_exit, pair.fly_stderr


def check_bridge_ended(code: int, err: str) -> None:
    """The bridge exits 0 (done) or 3 (failsafe: here, the vehicle's stream ending after the impact), one line."""
    assert code in (0, 3), err
    assert "Traceback" not in err


def test_lodw_fly_perches_against_lodw_sitl(tmp_path: Any) -> None:
    """Seed 0, trial 1, the paper's conditions, sagittal plant: it perches in lodw sim and over MAVLink."""
    ref = run_trial("ow+tr", SimConfig().scenario, 0, 1, Library.open(), plant="sagittal")
    assert ref.success
    out, _, code, err = fly_pair(tmp_path, 0, 1, "sagittal")
    check_bridge_ended(code, err)
    assert out["success"] == ref.success and out["reason"] == "success", out
    assert out["missed"] == 0 and out["ignored"] == 0 and out["offboard_time"] is not None
    # the same perch, within the MAVLink quantisation (float32 values, millisecond stamps)
    assert ref.impact is not None
    for key, tol in (("p_ry", 0.02), ("v_r_tau", 0.15), ("v_rn", 0.1), ("phi_error", 0.03), ("time", 0.02)):
        assert out["impact"][key] == pytest.approx(ref.impact[key], abs=tol), key


@pytest.mark.slow
def test_lodw_fly_perches_against_lodw_sitl_on_the_px4_plant(tmp_path: Any) -> None:
    """Seed 0, trial 0 on the px4 plant (the bridge given that trial's hover-thrust error)."""
    pytest.importorskip("rotorpy")
    cfg = SimConfig()
    ref = run_trial("ow+tr", cfg.scenario, 0, 0, Library.open(), plant=cfg.px4_factory())
    assert ref.success
    out, _, code, err = fly_pair(tmp_path, 0, 0, "px4")
    check_bridge_ended(code, err)
    assert out["success"] == ref.success, out


def test_a_lossy_late_link_perches_or_fails_safe_and_never_hangs(tmp_path: Any) -> None:
    out, _, code, err = fly_pair(tmp_path, 0, 1, "sagittal", drop=0.1, delay=0.03)
    check_bridge_ended(code, err)
    assert out["reason"] in REASONS or out["reason"].startswith("impact outside the box"), out
    assert out["dropped_out"] > 0 and out["dropped_in"] > 0
    if out["reason"] == "setpoint stream lost":  # the bridge failed safe: it said why, in one line
        assert code == 3 and "failsafe" in err
