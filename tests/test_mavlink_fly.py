"""``lodw fly`` (lodwlib.mavlink.bridge) against a fake PX4 vehicle on the loopback (tests/mavlink_vehicle.py).

* conformance: every message the bridge sends, decoded with pymavlink's own definitions, carries what PX4
  reads (type_mask, a unit quaternion in NED/FRD: a level hover at the follow point commands body z within
  a few degrees of NED down and the hover thrust; target ids; increasing time_boot_ms; a 1 Hz
  ONBOARD_CONTROLLER heartbeat);
* the failsafes and the bad input, each with its exit code and one line, never a traceback.

The bridge runs in-process (``Bridge.run``) for most cases and as ``lodw fly`` in a subprocess where the
exit code and the printed line are the point (and for Ctrl-C, a real SIGINT).
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from mavlink_vehicle import FakeVehicle, LockstepWorld, VehicleSetup, free_udp_port  # noqa: E402
from pymavlink.dialects.v20 import common  # noqa: E402

from lodwlib import ControllerSettings, Library, PerchingController, Setpoint, Stage  # noqa: E402
from lodwlib.attitude import quaternion_to_matrix  # noqa: E402
from lodwlib.constants import GRAVITY  # noqa: E402
from lodwlib.errors import InvalidInputError  # noqa: E402
from lodwlib.mavlink import bridge as B  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: A level hover at the follow point commands body z within this of NED down (deg).
LEVEL_TOL_DEG = 3.0
#: ... and a normalised thrust within this of the hover thrust.
HOVER_THRUST_TOL = 0.03
#: Of the states a vehicle sends among garbage datagrams, at least this share reaches the bridge.
GARBAGE_STATES_KEPT = 0.9


@pytest.fixture(scope="module")
def library() -> Library:
    return Library.open()


def _settings(port: int, **kw: object) -> B.FlySettings:
    base: dict = {"connect": f"udpin:127.0.0.1:{port}", "mass": 1.0, "connect_timeout": 3.0, "duration": 20.0,
                  "engage_after": 100.0, "climb_time": 0.4, "hover_thrust": 0.4}
    base.update(kw)
    return B.FlySettings(**base)  # type: ignore[arg-type]


def _fly(library: Library, setup: VehicleSetup | None, **kw: object) -> tuple[B.FlyResult, FakeVehicle | None]:
    """Run the bridge in-process against a fake vehicle (``None``: no vehicle at all)."""
    port = free_udp_port()
    vehicle = FakeVehicle(port, setup) if setup is not None else None
    bridge = B.Bridge(_settings(port, **kw), library=library)
    if vehicle is not None:
        vehicle.start()
    try:
        res = bridge.run()
    finally:
        if vehicle is not None:
            vehicle.stop()
    return res, vehicle


def _lodw(*args: str, **kw: object) -> subprocess.Popen:
    """``lodw`` of this tree in a subprocess (from the repository root: ``cli.main``); on POSIX it dumps every
    thread's stack to its stderr on SIGUSR1 (:func:`_finish` asks for it before killing a hung one).

    It starts with Python's own SIGINT handler, as ``lodw`` in a terminal does, whatever this process passed
    down: a clean-clone run of the suite (started from a background ``nohup sh -c``) handed it SIGINT and
    SIGQUIT ignored (``SigIgn 0x1001007``), Python keeps an inherited ignore, and Ctrl-C never reached it."""
    code = ("import sys, faulthandler, signal\n"
            "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
            "if hasattr(signal, 'SIGUSR1'): faulthandler.register(signal.SIGUSR1)\n"
            "from cli.main import cli; cli(prog_name='lodw')")
    return subprocess.Popen([sys.executable, "-c", code, *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)  # type: ignore[call-overload]


def _finish(proc: subprocess.Popen, timeout: float = 60.0) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        status = pathlib.Path(f"/proc/{proc.pid}/status")  # Linux: which signals it ignores and catches
        masks = [ln for ln in status.read_text().splitlines() if ln.startswith(("SigIgn", "SigCgt"))] \
            if status.exists() else []
        if hasattr(signal, "SIGUSR1"):  # where it hangs: faulthandler's stacks on its stderr
            proc.send_signal(signal.SIGUSR1)
            time.sleep(1.0)
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"lodw did not exit within {timeout:g} s ({'; '.join(masks)}); its stderr:\n{err}") \
            from None
    return proc.returncode, out, err


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip() and "thrust-to-weight" not in ln]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


# ---------------------------------------------------------------------- pure parts

def test_constants_are_pymavlinks() -> None:
    m = common
    assert B.ATTITUDE_MODE_MASK == (m.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                                    | m.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                                    | m.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)
    assert B.ATTITUDE_MODE_MASK & 0b1110_0000 == 0  # bits 5-7 clear: thrust read, attitude read
    assert B.RATE_MODE_MASK == m.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
    assert (B.MAV_TYPE_GCS, B.MAV_TYPE_ONBOARD_CONTROLLER) == (m.MAV_TYPE_GCS, m.MAV_TYPE_ONBOARD_CONTROLLER)
    assert (B.MAV_AUTOPILOT_PX4, B.MAV_AUTOPILOT_INVALID) == (m.MAV_AUTOPILOT_PX4, m.MAV_AUTOPILOT_INVALID)
    assert B.MAV_MODE_FLAG_SAFETY_ARMED == m.MAV_MODE_FLAG_SAFETY_ARMED
    assert B.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED == m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert B.MAV_STATE_ACTIVE == m.MAV_STATE_ACTIVE
    assert (B.MAV_FRAME_LOCAL_NED, B.MAV_FRAME_BODY_FRD) == (m.MAV_FRAME_LOCAL_NED, m.MAV_FRAME_BODY_FRD)
    assert B.MAV_CMD_COMPONENT_ARM_DISARM == m.MAV_CMD_COMPONENT_ARM_DISARM
    assert B.MAV_CMD_DO_SET_MODE == m.MAV_CMD_DO_SET_MODE
    assert (B.MAV_RESULT_ACCEPTED, B.MAV_RESULT_IN_PROGRESS) == (m.MAV_RESULT_ACCEPTED, m.MAV_RESULT_IN_PROGRESS)
    assert B.MAV_COMP_ID_ONBOARD_COMPUTER == m.MAV_COMP_ID_ONBOARD_COMPUTER


def test_thrust_normalisation_and_modes() -> None:
    assert B.normalised_thrust(GRAVITY, 1.0, 0.4) == pytest.approx(0.4)
    assert B.normalised_thrust(2.0 * GRAVITY, 1.0, 0.4) == pytest.approx(0.8)
    assert B.normalised_thrust(3.0 * GRAVITY, 1.0, 0.4) == 1.0 and B.normalised_thrust(-1.0, 1.0, 0.4) == 0.0
    assert B.is_armed(128) and not B.is_armed(1)
    assert B.is_offboard(1, 6 << 16) and not B.is_offboard(0, 6 << 16) and not B.is_offboard(1, 3 << 16)
    assert not B.is_offboard(1, (6 << 16) | (1 << 24)) or (((6 << 16) | (1 << 24)) >> 16) & 0xFF == 6


@pytest.mark.parametrize("url", ["udpin:127.0.0.1:14540", "udpout:localhost:14580", "tcp:127.0.0.1:5760",
                                 "tcpin:0.0.0.0:5760", "/dev/ttyUSB0,921600", "/dev/ttyACM0"])
def test_urls_accepted(url: str) -> None:
    assert B.check_url(url) == url


@pytest.mark.parametrize("url", ["nonsense", "udpin:127.0.0.1", "udpin:127.0.0.1:99999", "/bin/ls", "log.tlog",
                                 "http://x:1", ""])
def test_urls_refused(url: str) -> None:
    with pytest.raises(InvalidInputError, match="connect"):
        B.check_url(url)


def test_settings_validated() -> None:
    with pytest.raises(InvalidInputError, match="hover_thrust"):
        _settings(1, hover_thrust=1.0)
    with pytest.raises(InvalidInputError, match="rate"):
        _settings(1, rate=20.0)
    with pytest.raises(InvalidInputError, match="target_system"):
        _settings(1, target_system=0)
    with pytest.raises(InvalidInputError, match="state_latency"):
        _settings(1, state_latency=-0.1)


# ---------------------------------------------------------------------- conformance

def test_conformance_level_hover_at_the_follow_point(library: Library) -> None:
    """Every message the bridge sends, decoded by pymavlink (common.xml): SET_ATTITUDE_TARGET in attitude mode
    for vehicle 1/1, a level hover at hover thrust; HEARTBEAT as ONBOARD_CONTROLLER at ~1 Hz; then the
    failsafe's climb once the state stops."""
    setup = VehicleSetup(stop_state_after=3.5)
    res, vehicle = _fly(library, setup)
    assert vehicle is not None
    assert res.exit_code == B.EXIT_FAILSAFE and res.reason.startswith("vehicle state stale"), res.reason
    sent = vehicle.messages("SET_ATTITUDE_TARGET")
    assert len(sent) > 50
    kinds = {m.get_type() for _, m in vehicle.received}
    assert kinds <= {"SET_ATTITUDE_TARGET", "HEARTBEAT", "TIMESYNC"}, kinds
    ms = [m.time_boot_ms for _, m in sent]
    assert all(b > a for a, b in zip(ms, ms[1:], strict=False))
    climb = B.normalised_thrust(GRAVITY + 2.0, 1.0, 0.4)
    hover = [m for _, m in sent if abs(m.thrust - climb) > 1e-6]
    climbs = [m for _, m in sent if abs(m.thrust - climb) <= 1e-6]
    assert len(hover) > 30 and len(climbs) >= 5
    assert all(isinstance(m, common.MAVLink_set_attitude_target_message) for _, m in sent)
    for m in hover[10:] + climbs:  # after the surface estimate has settled
        assert (m.target_system, m.target_component) == (1, 1)
        assert m.type_mask == B.ATTITUDE_MODE_MASK
        q = np.array(m.q, dtype=float)
        assert abs(float(np.linalg.norm(q)) - 1.0) < 1e-6
        R = quaternion_to_matrix(np.array([q[1], q[2], q[3], q[0]]))  # FRD -> NED
        tilt = math.degrees(math.acos(min(1.0, float(R[:, 2] @ np.array([0.0, 0.0, 1.0])))))
        assert tilt < LEVEL_TOL_DEG
        # the yaw held: body x along the vehicle's (north in NED: ENU +Y)
        assert float(R[:, 0] @ np.array([1.0, 0.0, 0.0])) > 0.99
    assert all(abs(m.thrust - 0.4) < HOVER_THRUST_TOL for m in hover[10:])
    # the stream: never a gap of more than a few periods (the loop is not starved; loose, CI has 2 cores)
    t = np.array([a for a, m in sent])
    assert np.median(np.diff(t)) <= 1.0 / 30.0 + 0.01
    # heartbeats: ONBOARD_CONTROLLER, not an autopilot, about one a second
    hb = vehicle.messages("HEARTBEAT")
    assert all(m.type == common.MAV_TYPE_ONBOARD_CONTROLLER and m.autopilot == common.MAV_AUTOPILOT_INVALID
               for _, m in hb)
    assert all(m.get_srcSystem() == 1 and m.get_srcComponent() == 191 for _, m in hb + sent)
    span = hb[-1][0] - hb[0][0]
    assert len(hb) >= 3 and 0.6 < span / (len(hb) - 1) < 1.6
    # the bridge's log: what it sent, per computed setpoint
    s = res.samples
    assert set(s["stage"]) == {"follow"} and not res.engaged
    assert np.all(s["type_mask"] == B.ATTITUDE_MODE_MASK)
    assert np.all(np.diff(s["t_vehicle"]) > 0.0)
    assert res.clock["source"] == "timesync" and res.clock["jumps"] == 0
    # the vehicle clock's offset: its boot clock is 1234.5 s ahead of its start
    assert abs(res.delays["state_latency"]) < 0.05


def test_rate_mode_sends_body_rates(library: Library) -> None:
    res, vehicle = _fly(library, VehicleSetup(stop_state_after=2.5), rate_mode=True)
    assert vehicle is not None and res.exit_code == B.EXIT_FAILSAFE
    climb = B.normalised_thrust(GRAVITY + 2.0, 1.0, 0.4)
    sent = [m for _, m in vehicle.messages("SET_ATTITUDE_TARGET") if abs(m.thrust - climb) > 1e-6]
    assert len(sent) > 20
    for m in sent[10:]:
        assert m.type_mask == B.RATE_MODE_MASK
        rates = np.array([m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate])
        assert np.all(np.isfinite(rates)) and np.all(np.abs(rates) < 0.1)  # level at level: no rate
    # the failsafe's climb is always in attitude mode (it must level the vehicle by itself)
    tail = [m for _, m in vehicle.messages("SET_ATTITUDE_TARGET") if abs(m.thrust - climb) <= 1e-6]
    assert tail and all(m.type_mask == B.ATTITUDE_MODE_MASK for m in tail)


def test_engages_after_armed_and_offboard_and_commands_only_when_asked(library: Library) -> None:
    res, vehicle = _fly(library, VehicleSetup(stop_state_after=3.0), engage_after=1.0)
    assert vehicle is not None and res.engaged
    stages = list(res.samples["stage"])
    assert stages[0] == "follow" and stages[-1] != "follow"
    engaged = res.samples["t_vehicle"][np.array(res.samples["engaged"], dtype=bool)][0]
    assert engaged - res.samples["t_vehicle"][0] >= 0.4  # 1 s after the first report, the sync time before it
    assert not vehicle.messages("COMMAND_LONG")  # never arms or switches modes unasked
    # not armed: never engaged, and --arm / --offboard ask for it
    res, vehicle = _fly(library, VehicleSetup(stop_state_after=2.5, armed=False, offboard=False), engage_after=0.3,
                        arm=True, offboard=True, offboard_after=0.5)
    assert vehicle is not None and not res.engaged
    cmds = [m for _, m in vehicle.messages("COMMAND_LONG")]
    arm = [m for m in cmds if m.command == common.MAV_CMD_COMPONENT_ARM_DISARM]
    mode = [m for m in cmds if m.command == common.MAV_CMD_DO_SET_MODE]
    assert arm and all(m.param1 == 1.0 and (m.target_system, m.target_component) == (1, 1) for m in arm)
    assert mode and all((m.param1, m.param2) == (1.0, 6.0) for m in mode)


def test_odometry_body_frd_velocity_is_converted(library: Library) -> None:
    """ODOMETRY's velocity is in its child frame, BODY_FRD on PX4: the bridge hands the controller the
    local (ENU) velocity, here a yawed vehicle moving diagonally."""
    v = (0.6, 0.8, 0.3)
    res, _ = _fly(library, VehicleSetup(odometry=True, velocity=v, yaw=math.radians(30.0), stop_state_after=2.0))
    assert res.exit_code == B.EXIT_FAILSAFE and res.reason.startswith("vehicle state stale"), res.reason
    vel = res.samples["velocity"]
    assert vel.shape[0] > 20 and np.allclose(vel, v, atol=1e-5)
    p = res.samples["position"]
    t = res.samples["t_vehicle"]
    assert np.allclose(np.diff(p, axis=0), np.outer(np.diff(t), v), atol=1e-4)  # the same motion


def test_local_position_ned_cov_carries_the_acceleration(library: Library) -> None:
    """LOCAL_POSITION_NED_COV (time_usec, the estimator's acceleration): the state source once seen, and
    its acceleration (NED -> ENU) goes to the controller instead of a differenced velocity."""
    a = (0.3, -0.2, 0.5)
    res, _ = _fly(library, VehicleSetup(covariance=True, acceleration=a, stop_state_after=2.0))
    assert res.reason.startswith("vehicle state stale"), res.reason
    acc = res.samples["acceleration"]
    assert acc.shape[0] > 20 and np.allclose(acc, a, atol=1e-6)
    res, _ = _fly(library, VehicleSetup(stop_state_after=2.0))  # LOCAL_POSITION_NED: none
    assert np.all(np.isnan(res.samples["acceleration"]))


@pytest.mark.parametrize("rate", [0.5, 2.0])
def test_a_vehicle_clock_at_another_rate(library: Library, rate: float) -> None:
    """A vehicle whose clock runs at half or twice the wall clock (a simulation, lockstep or slow): the
    controller runs on the vehicle's clock, so nothing stales or jumps, and the rate is measured."""
    res, _ = _fly(library, VehicleSetup(clock_rate=rate, stop_state_after=3.0, velocity=(0.0, 1.0, 0.0)))
    assert res.exit_code == B.EXIT_FAILSAFE and res.reason.startswith("vehicle state stale"), res.reason
    assert res.clock["jumps"] == 0 and res.clock["rate"] == pytest.approx(rate, rel=0.05)
    s = res.samples
    assert set(s["stage"]) == {"follow"}
    # detections are stamped on the same clock as the states they arrived with
    has = np.isfinite(s["detection_time"])
    assert has.sum() > 10
    assert np.all(np.abs(s["detection_time"][has] - s["t_vehicle"][has]) < 0.1 * rate)
    # the schedule is on the vehicle's clock: about one compute per control period of it
    steps = np.diff(s["t_vehicle"])
    assert np.median(steps) == pytest.approx(1.0 / 30.0, abs=0.5 / 50.0 * rate + 0.002)


def test_epoch_stamped_detections_are_mapped(library: Library) -> None:
    res, _ = _fly(library, VehicleSetup(epoch_detections=True, stop_state_after=2.5))
    assert res.reason.startswith("vehicle state stale"), res.reason
    s = res.samples
    has = np.isfinite(s["detection_time"])
    assert has.sum() > 10
    # Unix time mapped through the local clock onto the vehicle's: within the loop's jitter of the state
    assert np.all(np.abs(s["detection_time"][has] - s["t_vehicle"][has]) < 0.05)
    assert "waiting" not in s["reason"][-1]


def test_a_reboot_fails_safe(library: Library) -> None:
    res, _ = _fly(library, VehicleSetup(reboot_after=2.0))
    assert res.exit_code == B.EXIT_FAILSAFE
    assert res.reason.startswith("the vehicle's clock went back by 123") and res.reason.endswith("(a reboot?)")


def test_closed_loop_perch_through_the_bridge(library: Library) -> None:
    """The idealised world (car, sagittal plant) behind MAVLink in lockstep: flown through the bridge, every
    frame and the thrust normalisation in the loop, it perches inside the paper's box.  The world stops at
    the impact, so the bridge, still in the attitude stage, ends on a stale state (exit 3)."""
    port = free_udp_port()
    world = LockstepWorld(port, seed=1, hover_thrust=0.4, wait=5.0)
    # a generous stale timeout: two threads of one process on a loaded CI machine (the point here is the loop)
    bridge = B.Bridge(_settings(port, engage_after=3.0, time_budget=None, hover_thrust=0.4, duration=40.0,
                                stale_timeout=1.0), library=library)
    world.start()
    try:
        res = bridge.run()
    finally:
        world.stop()
    assert world.outcome == "success", (world.outcome, world.error, world.setpoints, world.impact, res.reason)
    assert res.engaged and "attitude" in set(res.samples["stage"])
    assert res.exit_code == B.EXIT_FAILSAFE and res.reason.startswith("vehicle state stale")


# ---------------------------------------------------------------------- failsafes (in-process)

def test_connect_timeout_without_a_vehicle(library: Library) -> None:
    t = time.monotonic()
    res, _ = _fly(library, None, connect_timeout=0.5)
    assert time.monotonic() - t < 5.0
    assert res.exit_code == B.EXIT_FAILSAFE
    assert res.reason == "no HEARTBEAT from system 1 within 0.5 s (--connect-timeout)"


def test_other_system_ids_are_ignored(library: Library) -> None:
    res, _ = _fly(library, VehicleSetup(system=7), connect_timeout=1.0)
    assert res.exit_code == B.EXIT_FAILSAFE
    assert res.reason.startswith("no HEARTBEAT from system 1 within 1 s") and "heard system 7" in res.reason


def test_ardupilot_is_refused(library: Library) -> None:
    res, vehicle = _fly(library, VehicleSetup(autopilot=common.MAV_AUTOPILOT_ARDUPILOTMEGA))
    assert res.exit_code == B.EXIT_FAILSAFE
    assert res.reason == "system 1 is ArduPilot (MAV_AUTOPILOT_ARDUPILOTMEGA), not PX4: lodw fly supports " \
                         "MAV_AUTOPILOT_PX4 only"
    assert vehicle is not None and not vehicle.messages("SET_ATTITUDE_TARGET")  # nothing was streamed


def test_nan_in_the_state_fails_safe(library: Library) -> None:
    res, vehicle = _fly(library, VehicleSetup(nan_after=2.0))
    assert res.exit_code == B.EXIT_FAILSAFE and res.reason == "NaN in LOCAL_POSITION_NED"
    assert res.counts.get("climb_setpoints", 0) > 0


def test_stale_detections_fail_safe(library: Library) -> None:
    setup = VehicleSetup(detection_rate=2.0)  # one LANDING_TARGET every 0.5 s: stale after 0.3 s
    res, _ = _fly(library, setup)
    assert res.exit_code == B.EXIT_FAILSAFE and res.reason.startswith("detections stale: no new LANDING_TARGET")


def test_garbage_bytes_are_survived(library: Library) -> None:
    # The fake interleaves a datagram of 40 random bytes every 2 ms. Such a datagram often starts a long frame;
    # pymavlink's stream parser then took the next datagrams into it, and half the states and heartbeats were
    # lost (measured before lodwlib.mavlink.link: 178-195 of 400 states, 11-13 heartbeats; after: 400 and
    # 18-19). Each datagram is now parsed on its own, so only the garbage is lost: nearly every state of the
    # 8 s (50 Hz) reaches the bridge (the first few may go before it listens). A 1 s stale timeout: a loaded
    # machine (load 4 on 2 cores) once starved the default 0.3 s between two states.
    setup = VehicleSetup(garbage=True, stop_state_after=8.0)
    res, vehicle = _fly(library, setup, stale_timeout=1.0, connect_timeout=10.0)
    assert res.exit_code == B.EXIT_FAILSAFE and res.reason.startswith("vehicle state stale"), res.reason
    assert res.counts.get("bad_data", 0) > 0 and len(res.samples["stage"]) > 30
    sent = setup.state_rate * setup.stop_state_after
    assert res.counts.get("LOCAL_POSITION_NED", 0) >= GARBAGE_STATES_KEPT * sent, res.counts


class _ContactOnEngage:
    """A PerchingController whose perch ends at once (contact reported as it engages): DONE without the
    attitude stage, which a still fake vehicle never reaches."""

    def __init__(self, inner: PerchingController) -> None:
        self.inner = inner
        self.estimator, self.limits = inner.estimator, inner.limits

    @property
    def stage(self) -> Stage:
        return self.inner.stage

    def engage(self, t: float) -> None:
        self.inner.engage(t)
        self.engaged = t

    def update(self, t: float, *args: object, **kw: object) -> Setpoint:
        sp = self.inner.update(t, *args, **kw)
        if getattr(self, "engaged", None) is not None:
            return dataclasses.replace(sp, stage=Stage.DONE, reason="done: contact reported")
        return sp


def test_done_exits_zero_after_the_hold(library: Library) -> None:
    port = free_udp_port()
    vehicle = FakeVehicle(port, VehicleSetup())
    st = _settings(port, engage_after=0.3, done_hold=0.5)

    def factory(cs: ControllerSettings) -> _ContactOnEngage:
        return _ContactOnEngage(PerchingController(st.mass, library=library, settings=cs))

    bridge = B.Bridge(st, library=library, controller_factory=factory)
    vehicle.start()
    try:
        res = bridge.run()
    finally:
        vehicle.stop()
    assert res.exit_code == B.EXIT_OK and res.engaged and res.reason == "done: contact reported", res.reason
    assert res.counts.get("climb_setpoints", 0) == 0
    assert res.samples["stage"][-1] == "done"


class _Broken(_ContactOnEngage):
    """A controller that raises after a few cycles (PerchingController never does: a stand-in for a bug)."""

    def update(self, t: float, *args: object, **kw: object) -> Setpoint:
        self.calls = getattr(self, "calls", 0) + 1
        if self.calls > 10:
            raise RuntimeError("boom")
        return self.inner.update(t, *args, **kw)


def test_an_internal_error_ends_in_the_failsafe(library: Library) -> None:
    port = free_udp_port()
    vehicle = FakeVehicle(port, VehicleSetup())
    st = _settings(port)
    bridge = B.Bridge(st, library=library,
                      controller_factory=lambda cs: _Broken(PerchingController(st.mass, library=library, settings=cs)))
    vehicle.start()
    try:
        res = bridge.run()
    finally:
        vehicle.stop()
    assert res.exit_code == B.EXIT_FAILSAFE and res.reason == "internal error: RuntimeError: boom"
    assert res.counts.get("climb_setpoints", 0) > 0


# ---------------------------------------------------------------------- the CLI (subprocesses)

def test_cli_bad_input_is_one_line_exit_2() -> None:
    for args, needle in ((["--connect", "nonsense", "--mass", "1"], "unsupported URL 'nonsense'"),
                         (["--connect", "udpin:127.0.0.1:14540", "--mass", "-1"], "mass"),
                         (["--connect", "udpin:10.255.255.1:14540", "--mass", "1"], "cannot open")):
        code, out, err = _finish(_lodw("fly", *args))
        assert code == 2, (args, err)
        line = _one_line(err)
        assert line.startswith("lodw: error: ") and needle in line, line


def test_cli_config_tables(tmp_path: pathlib.Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[nope]\nx = 1\n")
    delays = tmp_path / "delays.toml"
    delays.write_text("[controller]\nstate_latency = 0.02\n")
    for path, needle in ((bad, "unknown table(s) ['nope']"), (delays, "--state-latency")):
        code, out, err = _finish(_lodw("fly", "--connect", "udpin:127.0.0.1:14540", "--mass", "1", "--config",
                                       str(path)))
        assert code == 2
        line = _one_line(err)
        assert line.startswith("lodw: error: ") and needle in line, line


def test_cli_without_pymavlink_says_how_to_install() -> None:
    code = "import sys; sys.modules['pymavlink'] = None; from cli.main import cli; cli(prog_name='lodw')"
    r = subprocess.run([sys.executable, "-c", code, "fly", "--connect", "udpin:127.0.0.1:14540", "--mass", "1"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert _one_line(r.stderr) == "lodw: error: lodw fly needs pymavlink: pip install 'lodwlib[mavlink]'"


def test_cli_refused_tcp_port_exit_3() -> None:
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code, out, err = _finish(_lodw("fly", "--connect", f"tcp:127.0.0.1:{port}", "--mass", "1",
                                   "--connect-timeout", "0.5"))
    assert code == 3
    assert _one_line(err) == f"lodw: error: cannot connect to tcp:127.0.0.1:{port}: connection refused for 0.5 s " \
                             "(--connect-timeout)"


def test_cli_stale_state_and_log(tmp_path: pathlib.Path) -> None:
    import h5py

    port = free_udp_port()
    vehicle = FakeVehicle(port, VehicleSetup(), lifetime=60.0)
    log = tmp_path / "fly.h5"
    proc = _lodw("fly", "--connect", f"udpin:127.0.0.1:{port}", "--mass", "1", "--hover-thrust", "0.4",
                 "--connect-timeout", "20", "--log", str(log))
    vehicle.start()
    try:
        deadline = time.monotonic() + 30.0
        while len(vehicle.messages("SET_ATTITUDE_TARGET")) < 30 and time.monotonic() < deadline:
            time.sleep(0.05)
        vehicle.setup.stop_state_after = 0.0  # the vehicle goes silent
        code, out, err = _finish(proc)
    finally:
        vehicle.stop()
    assert code == 3
    line = _one_line(err)
    assert line.startswith("lodw: failsafe: vehicle state stale: no new LOCAL_POSITION_NED for 0.3")
    assert line.endswith("s (--stale-timeout 0.3 s); level climb for 1 s, stream stopped")
    with h5py.File(log, "r") as f:
        assert int(f.attrs["exit_code"]) == 3 and f.attrs["reason"].startswith("vehicle state stale")
        g = f["fly"]
        n = g["t_local"].shape[0]
        assert n > 10 and g["q_ned"].shape == (n, 4) and g["position"].shape == (n, 3)
        assert {s.decode() if isinstance(s, bytes) else s for s in g["stage"][:]} == {"follow"}


@pytest.mark.skipif(os.name != "posix", reason="SIGINT to a subprocess")
def test_cli_ctrl_c_climbs_then_exits_130() -> None:
    port = free_udp_port()
    vehicle = FakeVehicle(port, VehicleSetup(), lifetime=60.0)
    # a 1 s stale timeout: in clean-clone runs of the whole suite (never alone) the fake's thread paused, and
    # the default 0.3 s ended this test with "detections stale: no new LANDING_TARGET for 0.31 s" (exit 3).
    # Runs that hung 60 s after the SIGINT had inherited SIGINT ignored (_lodw now restores Python's handler)
    proc = _lodw("fly", "--connect", f"udpin:127.0.0.1:{port}", "--mass", "1", "--hover-thrust", "0.4",
                 "--connect-timeout", "20", "--stale-timeout", "1")
    vehicle.start()
    try:
        deadline = time.monotonic() + 30.0
        while len(vehicle.messages("SET_ATTITUDE_TARGET")) < 30 and time.monotonic() < deadline:
            time.sleep(0.05)
        t_sig = time.monotonic()
        proc.send_signal(signal.SIGINT)
        code, out, err = _finish(proc)
        time.sleep(0.2)
    finally:
        vehicle.stop()
    assert code == 130, err
    assert _one_line(err) == "lodw: interrupted (Ctrl-C): level climb for 1 s, stream stopped"
    climb = B.normalised_thrust(GRAVITY + 2.0, 1.0, 0.4)
    after = [(t, m) for t, m in vehicle.messages("SET_ATTITUDE_TARGET") if t > t_sig]
    climbs = [(t, m) for t, m in after if abs(m.thrust - climb) < 1e-6]
    assert len(climbs) >= 15  # about 1 s of it at 30 Hz (loosely: CI shares 2 cores)
    assert all(m.type_mask == B.ATTITUDE_MODE_MASK for _, m in climbs)
    assert climbs[-1][0] - climbs[0][0] == pytest.approx(1.0, abs=0.4)
    assert after[-1][1] is climbs[-1][1]  # nothing after the climb
