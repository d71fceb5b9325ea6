"""The MAVLink test vehicle (lodwlib.sim.sitl, ``lodw sitl``) against minimal pymavlink clients written here.

* a hover client (level setpoints at the hover thrust): the vehicle hovers, its stamps increase on the
  control grid, its frames are right (a level NED quaternion makes the plant level; a roll about body x
  (FRD) while facing east tilts it and drives it south), LANDING_TARGET carries the surface's normal and
  its capture time;
* a controller client: the trial's own controller (``make_controller``) over MAVLink, engaging at the
  OFFBOARD report: the lockstep vehicle is ``run_trial``'s loop (same outcome, impact within what MAVLink's
  millisecond stamps move; its float32 values alone leave a trial unchanged);
* faults: drops and delays never hang; a stream that stops, or never starts, ends the run;
* the judge is ``run_trial``'s (``judge_step``), checked on an analytic crossing;
* pymavlink is never imported by ``import lodwlib.sim``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import socket
import subprocess
import sys
import threading
import time
from typing import Any

import numpy as np
import pytest

pytest.importorskip("pymavlink")
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from lodwlib.estimator import Detection  # noqa: E402
from lodwlib.library import Library  # noqa: E402
from lodwlib.mavlink.frames import (  # noqa: E402
    body_frd_to_flu,
    enu_to_ned,
    landing_target_normal,
    ned_to_enu,
    quaternion_enu_to_ned,
    quaternion_ned_to_enu,
)
from lodwlib.sim import Scenario, run_trial  # noqa: E402
from lodwlib.sim.plant import PlantState, SagittalPlant  # noqa: E402
from lodwlib.sim.simconfig import SimConfig  # noqa: E402
from lodwlib.sim.sitl import (  # noqa: E402
    BOOT_TIME,
    SitlResult,
    SitlSettings,
    SitlVehicle,
    open_link,
    plant_hover_thrust,
    trial_hover_thrust,
)
from lodwlib.sim.trial import judge_step, make_controller  # noqa: E402
from lodwlib.sim.world import CarWorld  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: Wall-clock bound on any one served trial here (s).
RUN_BOUND = 120.0
#: Level, body x east (ENU yaw 0: the start attitude at the canonical heading), FRD -> NED, w first.
LEVEL_EAST_NED = quaternion_enu_to_ned([0.0, 0.0, 0.0, 1.0])


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def library() -> Library:
    return Library.open()


class Served:
    """A vehicle serving on ``udpout`` to a client listening with ``udpin`` on a free port (in a thread)."""

    def __init__(self, vehicle: SitlVehicle) -> None:
        port = free_port()
        self.client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                                 source_component=190, dialect="common")
        self.result: SitlResult | None = None
        self.error: BaseException | None = None
        conn = open_link(f"udpout:127.0.0.1:{port}", vehicle.settings)

        def serve() -> None:
            try:
                self.result = vehicle.run(conn)
            except BaseException as exc:  # noqa: BLE001 - reported by the test
                self.error = exc
            finally:
                conn.close()

        self.thread = threading.Thread(target=serve, daemon=True)
        self.thread.start()

    def alive(self) -> bool:
        return self.thread.is_alive()

    def finish(self) -> SitlResult:
        self.thread.join(RUN_BOUND)
        self.client.close()
        assert not self.thread.is_alive(), "the vehicle did not end"
        if self.error is not None:
            raise self.error
        assert self.result is not None
        return self.result


def setpoint(client: Any, q_ned: Any, thrust: float, mask: int = 3, rates: Any = (0.0, 0.0, 0.0)) -> None:
    client.mav.set_attitude_target_send(0, 1, 1, mask, [float(c) for c in q_ned], *(float(r) for r in rates),
                                        float(thrust))


def hover_client(served: Served, thrust: float, q_ned: Any = LEVEL_EAST_NED, stop_after: int | None = None,
                 ) -> dict[str, list]:
    """Answer every LOCAL_POSITION_NED with one setpoint; record what arrives."""
    log: dict[str, list] = {"state": [], "attitude": [], "target": [], "heartbeat": [], "cov": []}
    start = time.monotonic()
    answered = 0
    while served.alive() and time.monotonic() - start < RUN_BOUND:
        m = served.client.recv_match(blocking=True, timeout=0.2)
        if m is None:
            continue
        kind = m.get_type()
        if kind == "LOCAL_POSITION_NED":
            log["state"].append(m)
            if stop_after is None or answered < stop_after:
                setpoint(served.client, q_ned, thrust)
                answered += 1
        elif kind == "ATTITUDE_QUATERNION":
            log["attitude"].append(m)
        elif kind == "LANDING_TARGET":
            log["target"].append((m, len(log["state"])))
        elif kind == "HEARTBEAT":
            log["heartbeat"].append((m, len(log["state"])))
        elif kind == "LOCAL_POSITION_NED_COV":
            log["cov"].append(m)
    return log


def body_down_angle(q_ned: Any) -> float:
    """Angle (rad) between the body z (FRD: down) of a NED quaternion and NED down."""
    w, x, y, z = (float(c) for c in q_ned)
    zz = 1.0 - 2.0 * (x * x + y * y)  # R[2, 2]
    return math.acos(min(max(zz / (w * w + x * x + y * y + z * z), -1.0), 1.0))


# ------------------------------------------------------------------------------------------------ hover client
@pytest.mark.parametrize("plant", ["sagittal", "px4"])
def test_level_hover_setpoints_hover_level_on_the_control_grid(plant: str, library: Library) -> None:
    pytest.importorskip("rotorpy") if plant == "px4" else None
    sc = Scenario(timeout=1.0, fluct_std=0.0, bump_std=0.0, vel_fluct_y=0.0, vel_fluct_z=0.0)  # starts at rest
    vehicle = SitlVehicle(sc, 0, 0, library=library, plant=plant)
    served = Served(vehicle)
    probe = SagittalPlant() if plant == "sagittal" else None
    hover = plant_hover_thrust(probe) if probe is not None else 1.0 / 3.0
    log = hover_client(served, hover)
    res = served.finish()
    assert res.reason == "timeout" and not res.success and res.missed == 0
    # OFFBOARD is reported when the car reaches start_speed_fraction of its speed (and after 1 s of setpoints)
    assert res.offboard_time is not None
    ramp = sc.start_speed_fraction * sc.speed / sc.car_acceleration
    assert ramp - 1e-9 <= res.offboard_time <= ramp + sc.period + 1e-9
    assert res.sim_time == pytest.approx(res.offboard_time + sc.timeout + sc.period, abs=sc.period + 1e-9)
    modes = [((m.custom_mode >> 16) & 0xFF, m.base_mode) for m, _ in log["heartbeat"]]
    assert all(b & 128 and b & 1 for _, b in modes)  # armed, custom mode, from the start
    assert all(m.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4 and m.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
               for m, _ in log["heartbeat"])
    main = [mm for mm, _ in modes]
    k = main.index(6)
    assert set(main[:k]) == {4} and set(main[k:]) == {6}  # AUTO (loiter) until OFFBOARD, then OFFBOARD
    # stamps: strictly increasing (the wait for the first setpoint, then the trial); in the trial the state's
    # capture time on the control grid, state_latency old
    stamps = np.array([m.time_boot_ms for m in log["state"]]) / 1e3
    assert np.all(np.diff(stamps) >= 0)  # (a state is resent half way through a wait for its answer)
    stamps = np.unique(stamps)
    assert res.clock_offset is not None and res.clock_offset >= BOOT_TIME
    trial = stamps[stamps >= res.clock_offset - 5e-4]  # (the t = 0 one is the last streamed before it)
    t_period = (trial - res.clock_offset + sc.state_latency) / sc.period
    assert np.allclose(t_period, np.round(t_period), atol=0.02)
    assert np.all(np.diff(np.round(t_period)) == 1) and round(t_period[0]) == 1  # one per period, none missing
    # hovering level where it started (behind and above the car's start), body z within a few degrees of down
    p = np.array([[m.x, m.y, m.z] for m in log["state"]])
    start = enu_to_ned([0.0, -sc.start_behind, sc.height + sc.start_above])
    assert np.max(np.linalg.norm(p - start, axis=1)) < 0.3
    tilt = [body_down_angle([a.q1, a.q2, a.q3, a.q4]) for a in log["attitude"]]
    assert max(tilt) < math.radians(5.0)
    # LANDING_TARGET: local NED, position valid, the car's contact point, the window's normal through q
    assert log["target"], "no LANDING_TARGET"
    normal = np.array([0.0, -math.sin(sc.inclination), math.cos(sc.inclination)])
    for m, _ in log["target"]:
        assert m.frame == mavutil.mavlink.MAV_FRAME_LOCAL_NED and m.position_valid == 1
        assert np.allclose(landing_target_normal(list(m.q)), normal, atol=1e-6)
        assert -m.z == pytest.approx(sc.height, abs=sc.detect_noise + 1e-6)
    # detections at detection_rate, each sent at the first period >= detection_latency after its capture
    t_cap = np.array([m.time_usec / 1e6 - res.clock_offset for m, _ in log["target"]])
    assert np.allclose(np.diff(t_cap), 1.0 / sc.detection_rate, atol=2e-6)
    for (_, i), tc in zip(log["target"], t_cap, strict=True):
        t_next = log["state"][i].time_boot_ms / 1e3 - res.clock_offset + sc.state_latency  # the period sent in
        assert sc.detection_latency - 2e-3 <= t_next - tc <= sc.detection_latency + sc.period + 2e-3


@pytest.mark.parametrize("plant", ["sagittal", "px4"])
def test_a_roll_about_body_x_facing_east_tilts_the_vehicle_south(plant: str, library: Library) -> None:
    """FRD roll +10 deg (right side down) while facing east: body z tilts south, the vehicle accelerates south
    (NED -x), and the reported attitude is the commanded one."""
    pytest.importorskip("rotorpy") if plant == "px4" else None
    sc = Scenario(timeout=0.5, attitude_noise_deg=0.0, position_noise=0.0, velocity_noise=0.0)
    roll = math.radians(10.0)
    q_cmd = np.array([math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0])
    yaw = np.array([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])  # facing east
    w1, x1, y1, z1 = yaw
    w2, x2, y2, z2 = q_cmd
    q_ned = np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                      w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])
    vehicle = SitlVehicle(sc, 0, 0, library=library, plant=plant)
    served = Served(vehicle)
    hover = plant_hover_thrust(SagittalPlant()) if plant == "sagittal" else 1.0 / 3.0
    log = hover_client(served, hover / math.cos(roll), q_ned=q_ned)
    served.finish()
    last = log["attitude"][-1]
    q_got = np.array([last.q1, last.q2, last.q3, last.q4])
    assert abs(float(q_got @ q_ned)) > math.cos(math.radians(2.0) / 2)  # within 2 degrees
    v = [(m.vx, m.vy) for m in log["state"]]
    assert v[-1][0] < -0.5 and abs(v[-1][1]) < 0.3  # south
    # and back in lodwlib's frames: the plant's thrust axis (ENU) leans to -y (south)
    b3 = quaternion_ned_to_enu(q_got)
    x, y, z, w = b3
    axis = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    assert axis[1] == pytest.approx(-math.sin(roll), abs=0.04)


def test_the_vehicle_hovers_still_before_the_first_setpoint_and_gives_up(library: Library) -> None:
    """No setpoint at all: the world waits, the vehicle streams its start state on a running clock (a bridge sees a
    live vehicle), and the run ends "no setpoints"."""
    vehicle = SitlVehicle(Scenario(), 0, 0, library=library, plant="sagittal",
                          settings=SitlSettings(start_timeout=0.6))
    served = Served(vehicle)
    states = []
    while served.alive():
        m = served.client.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.2)
        if m is not None:
            states.append(m)
    res = served.finish()
    assert res.reason == "no setpoints" and res.setpoints == 0 and res.sim_time == 0.0 and res.clock_offset is None
    assert len(states) >= 10
    assert np.all(np.diff([m.time_boot_ms for m in states]) > 0)
    assert len({(m.x, m.y, m.z, m.vx, m.vy, m.vz) for m in states}) == 1


def test_a_stream_that_stops_ends_the_run(library: Library) -> None:
    vehicle = SitlVehicle(Scenario(), 0, 0, library=library, plant="sagittal",
                          settings=SitlSettings(step_timeout=0.05, link_timeout=0.5))
    served = Served(vehicle)
    t0 = time.monotonic()
    hover_client(served, 0.4, stop_after=10)
    res = served.finish()
    assert time.monotonic() - t0 < 10.0
    assert res.reason == "setpoint stream lost" and res.setpoints == 10 and res.missed >= 1


def test_real_time_streams_the_state_at_its_rate(library: Library) -> None:
    sc = Scenario(timeout=0.3, fluct_std=0.0, bump_std=0.0, vel_fluct_y=0.0, vel_fluct_z=0.0)
    vehicle = SitlVehicle(sc, 0, 0, library=library, plant="sagittal", settings=SitlSettings(realtime=True))
    served = Served(vehicle)
    log = hover_client(served, plant_hover_thrust(SagittalPlant()))
    res = served.finish()
    assert res.reason == "timeout" and res.realtime and res.clock_offset is not None
    stamps = np.array([m.time_boot_ms for m in log["state"]]) / 1e3
    trial = stamps[stamps > res.clock_offset + 0.05]
    assert np.all(np.diff(stamps) > 0)
    assert np.allclose(np.diff(trial), 1.0 / vehicle.settings.state_rate, atol=1.5e-3)  # 50 Hz on the step grid
    p = np.array([[m.x, m.y, m.z] for m in log["state"]])
    assert np.max(np.linalg.norm(p - p[0], axis=1)) < 0.3  # hovering


def test_malformed_and_foreign_setpoints_are_ignored(library: Library) -> None:
    vehicle = SitlVehicle(Scenario(timeout=0.2), 0, 0, library=library, plant="sagittal")
    served = Served(vehicle)
    start = time.monotonic()
    while served.alive() and time.monotonic() - start < RUN_BOUND:
        m = served.client.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.2)
        if m is None:
            continue
        setpoint(served.client, [0.0, 0.0, 0.0, 0.0], 0.4)  # zero quaternion
        setpoint(served.client, LEVEL_EAST_NED, math.nan)  # NaN thrust
        served.client.mav.set_attitude_target_send(0, 7, 1, 3, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.4)  # system 7
        served.client.mav.set_attitude_target_send(0, 1, 1, 128 | 3, [1, 0, 0, 0], 0, 0, 0.1, 0.4)  # rates
        setpoint(served.client, LEVEL_EAST_NED, 0.4)
    res = served.finish()
    assert res.reason == "timeout"
    assert res.ignored >= 4 * (res.setpoints - 1)  # the sagittal plant flies no body rates


def test_drops_and_delays_never_hang(library: Library) -> None:
    vehicle = SitlVehicle(Scenario(timeout=1.0), 0, 0, library=library, plant="sagittal",
                          settings=SitlSettings(drop=0.2, delay=0.03, step_timeout=0.05, link_timeout=1.0))
    served = Served(vehicle)
    t0 = time.monotonic()
    log = hover_client(served, 0.4)
    res = served.finish()
    assert time.monotonic() - t0 < 60.0
    assert res.reason == "timeout" and res.dropped_out > 0 and res.dropped_in > 0 and res.missed > 0
    assert res.dropped_out == pytest.approx(0.2 * res.sent, rel=0.3)
    stamps = [m.time_boot_ms for m in log["state"]]
    assert stamps == sorted(stamps)


# ------------------------------------------------------------------------------------------------ controller client
def controller_client(served: Served, scenario: Scenario, library: Library, hover: float,
                      world: CarWorld) -> None:
    """The trial's own controller (make_controller for the sagittal plant) over MAVLink: a minimal bridge.

    The controller's clock is the vehicle's; the state, stamped with its capture time, is presented at the
    period it was sent in (``+ state_latency``: what run_trial's controller is told);
    every detection that arrived since the last state goes to the estimator, the last through ``update``; the
    perch engages at the first state after the OFFBOARD report.
    """
    plant = SagittalPlant()
    ctrl = make_controller("ow+tr", scenario, library, plant, world)
    weight = plant.mass * 9.81
    pending: list[Detection] = []
    state: dict[str, Any] = {}
    offboard = engaged = False
    start = time.monotonic()
    while served.alive() and time.monotonic() - start < RUN_BOUND:
        m = served.client.recv_match(blocking=True, timeout=0.2)
        if m is None:
            continue
        kind = m.get_type()
        if kind == "HEARTBEAT":
            offboard = offboard or (m.custom_mode >> 16) & 0xFF == 6
        elif kind == "LANDING_TARGET":
            pending.append(Detection(m.time_usec / 1e6, ned_to_enu([m.x, m.y, m.z]),
                                     landing_target_normal(list(m.q))))
        elif kind == "ATTITUDE_QUATERNION":
            state = {"q": quaternion_ned_to_enu([m.q1, m.q2, m.q3, m.q4]),
                     "w": body_frd_to_flu([m.rollspeed, m.pitchspeed, m.yawspeed])}
        elif kind == "LOCAL_POSITION_NED_COV" and "q" in state:
            state["a"] = ned_to_enu([m.ax, m.ay, m.az])
        elif kind == "LOCAL_POSITION_NED" and "a" in state:
            # handed over at the period it was sent in, stamp + state_latency (on the vehicle's clock), as lodw fly
            t = m.time_boot_ms / 1e3 + scenario.state_latency
            p, v = ned_to_enu([m.x, m.y, m.z]), ned_to_enu([m.vx, m.vy, m.vz])
            if offboard and not engaged:
                ctrl.engage(t)
                engaged = True
            for early in pending[:-1]:
                ctrl.estimator.update(early)
            sp = ctrl.update(t, p, v, state["q"], pending[-1] if pending else None, body_rate=state["w"],
                             acceleration=state["a"])
            pending = []
            if str(sp.stage) == "abort":
                break
            q = quaternion_enu_to_ned(sp.attitude)
            setpoint(served.client, q, sp.thrust / weight * hover, mask=3,
                     rates=(0.0, 0.0, -float(sp.body_rate[2])))
            state = {}


@pytest.mark.parametrize("index", [0, 2])
def test_the_trials_controller_over_mavlink_is_run_trial(index: int, library: Library) -> None:
    """Lockstep, a bridge that answers every state: the same world as lodw sim's trial, the same outcome.

    Not bitwise: MAVLink carries float32 and millisecond state stamps, and a trial is sensitive to them (of seed
    0's trials 0-7 on the sagittal plant, 2 ends 0.03 m/s beyond the box's v_rn and 7 takes another path); these
    two perch with a margin, and their impact agrees within the tolerances below (measured: 0.004 m, 0.09 m/s,
    0.04 m/s, 0.013 rad, 8 ms; in the ruckig family, where they were chosen). With the attitude stage's position
    feedback (``stage_kp``, ``stage_kd``) trials 1, 3, 4 and 5 keep their verdicts but their ``v_rn`` differs by
    more than 0.1 m/s between the two paths (trial 3: -0.94 against -1.38 m/s); trials 0 and 2 still agree.
    What moves them is the millisecond stamps, not the float32 values
    (:func:`test_float32_inputs_leave_the_trial_unchanged`): in-process, the controller's clock floored to the
    millisecond moves trial 3's ``v_rn`` from -1.38 to -1.00 m/s (scratch, ruckig family), and
    with ``stage_kp = stage_kd = 0`` trials 5 and 7 by 0.2-0.3 m/s: a stamp a fraction of a millisecond early
    shifts FindTime's ``T_f`` by a few ms and, with it, where the regulator's bang-bang thrust switches."""
    sc = Scenario(trajectory_family="ruckig")
    ref = run_trial("ow+tr", sc, 0, index, library, plant="sagittal")
    vehicle = SitlVehicle(sc, 0, index, library=library, plant="sagittal")
    served = Served(vehicle)
    controller_client(served, sc, library, plant_hover_thrust(SagittalPlant()), CarWorld(sc, np.random.default_rng()))
    res = served.finish()
    assert res.missed == 0 and res.ignored == 0
    assert (res.success, res.reason) == (ref.success, ref.reason)
    assert ref.impact is not None and res.impact is not None
    for key, tol in (("p_ry", 0.02), ("v_r_tau", 0.15), ("v_rn", 0.1), ("phi_error", 0.03), ("time", 0.02)):
        assert res.impact[key] == pytest.approx(ref.impact[key], abs=tol), key


class _Float32Inputs:
    """``run_trial``'s controller told everything in float32, as a MAVLink bridge tells it (the clock exact)."""

    def __init__(self, controller: Any) -> None:
        self.controller = controller

    def __getattr__(self, name: str) -> Any:
        return getattr(self.controller, name)

    def update(self, t: float, *arrays: Any, **named: Any) -> Any:
        def f32(x: Any) -> Any:
            if isinstance(x, Detection):
                return dataclasses.replace(x, time=float(np.float32(x.time)), position=f32(x.position),
                                           normal=f32(x.normal))
            return None if x is None else np.asarray(x, np.float32).astype(float)
        return self.controller.update(t, *map(f32, arrays), **{k: f32(v) for k, v in named.items()})


@pytest.mark.parametrize("family", ["ruckig", "polynomial"])
def test_float32_inputs_leave_the_trial_unchanged(family: str, library: Library) -> None:
    """The controller is insensitive to MAVLink's float32 rounding of the state and the detections: told them
    rounded, it flies seed 0's trials 0-3 (sagittal plant, with the stage feedback) to the same verdict and the
    same impact within 0.01 (m, m/s, rad, s) of the unrounded run.  (The millisecond state stamps do move a trial;
    see the lockstep test above.)"""
    sc = Scenario(trajectory_family=family)

    def rounded(scenario: Scenario, lib: Library, plant: Any, world: CarWorld) -> Any:
        return _Float32Inputs(make_controller("ow+tr", scenario, lib, plant, world))

    for index in range(4):
        ref = run_trial("ow+tr", sc, 0, index, library, plant="sagittal")
        res = run_trial("ow+tr", sc, 0, index, library, plant="sagittal", controller=rounded)
        assert (res.success, res.reason) == (ref.success, ref.reason)
        assert ref.impact is not None and res.impact is not None
        assert res.impact == pytest.approx(ref.impact, abs=0.01)
        assert res.impact != ref.impact  # the rounding reached the controller


# ------------------------------------------------------------------------------------------------ pieces
def test_judge_step_on_an_analytic_crossing(library: Library) -> None:
    """A level vehicle moving straight down onto a flat roof: the impact is interpolated back onto the plane."""
    sc = Scenario(inclination_deg=0.0, vel_fluct_y=0.0, vel_fluct_z=0.0, fluct_std=0.0, bump_std=0.0)
    car = CarWorld(sc, np.random.default_rng(0))
    l_off = 0.1
    q = np.array([0.0, 0.0, 0.0, 1.0])

    def at(z: float) -> PlantState:
        return PlantState(np.array([0.0, 0.02, z]), np.array([0.0, 0.0, -1.0]), np.zeros(3), q, np.zeros(3), 9.81)

    kw = {"contact_offset": l_off, "ground": 0.0, "inclination": 0.0, "surface_extent": 0.15, "time": 2.0}
    above = sc.height + l_off + 0.004
    verdict, d = judge_step(at(above), car, 1.0, **kw)
    assert verdict is None and d == pytest.approx(0.004)
    verdict, d = judge_step(at(above - 0.01), car, d, **kw)
    assert verdict is not None and d == pytest.approx(-0.006)
    assert verdict.impact == pytest.approx({"p_ry": 0.02, "v_r_tau": 0.0, "v_rn": -1.0, "phi_error": 0.0,
                                            "time": 2.0})
    assert verdict.success and verdict.reason == "success"
    far = PlantState(np.array([0.0, 0.5, above - 0.01]), np.array([0.0, 0.0, -1.0]), np.zeros(3), q, np.zeros(3),
                     9.81)
    assert judge_step(far, car, 0.004, **kw)[0].reason == "missed the surface"  # type: ignore[union-attr]
    ground = judge_step(at(-0.01), car, 1.0, **kw)[0]
    assert ground is not None and ground.reason == "hit the ground" and ground.impact is None


def test_trial_hover_thrust_is_what_run_trial_flies(library: Library) -> None:
    pytest.importorskip("rotorpy")
    cfg = SimConfig()
    seen: list[float] = []

    class Stop(Exception):
        pass

    def factory(sc: Scenario, rng: np.random.Generator) -> Any:
        seen.append(cfg.px4_factory()(sc, rng).hover_thrust_estimate)
        raise Stop

    for index in (0, 1, 2):
        with pytest.raises(Stop):
            run_trial("ow+tr", cfg.scenario, 3, index, library, plant=factory)
    want = [trial_hover_thrust(cfg, 3, i) for i in (0, 1, 2)]
    assert want == seen
    assert len(set(want)) == 3 and all(abs(h * 3.0 - 1.0) <= 0.1 for h in want)


def test_settings_are_validated() -> None:
    from lodwlib.errors import InvalidInputError

    for bad in ({"drop": 1.0}, {"delay": -1.0}, {"step_timeout": 0.0}, {"system_id": 0}, {"realtime": 1}):
        with pytest.raises(InvalidInputError):
            SitlSettings(**bad)
    with pytest.raises(InvalidInputError, match="plant"):
        SitlVehicle(Scenario(), plant="quad")
    with pytest.raises(InvalidInputError, match="--listen"):
        open_link("udpin:127.0.0.1:99999")


def test_importing_the_simulation_does_not_import_pymavlink() -> None:
    code = "import sys, lodwlib, lodwlib.sim, lodwlib.sim.sitl, lodwlib.mavlink; print('pymavlink' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, cwd=ROOT,
                         env={**os.environ, "PYTHONPATH": ROOT})
    assert out.stdout.strip() == "False"


def test_cli_bad_input_is_one_line_exit_2() -> None:
    for args in (["--listen", "udpin:127.0.0.1:99999", "--plant", "sagittal"], ["--listen", "x", "--drop", "1.5"],
                 ["--listen", "udpout:127.0.0.1:14540", "--speed", "-1"], ["--plant", "sagittal"]):
        out = subprocess.run([sys.executable, "-m", "cli", "sitl", *args], capture_output=True, text=True, cwd=ROOT,
                             env={**os.environ, "PYTHONPATH": ROOT}, timeout=60)
        assert out.returncode == 2, args
        assert len(out.stderr.strip().splitlines()) == 1 and out.stderr.startswith("lodw: error:"), out.stderr
