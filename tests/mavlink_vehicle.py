"""A fake MAVLink vehicle for the bridge's tests: a pymavlink connection on the loopback, in a thread.

It is not a simulator: it holds a still vehicle (hovering level at a given point) and a still surface, and
sends what PX4 would send of them -- HEARTBEAT (PX4, armed and OFFBOARD unless told otherwise),
LOCAL_POSITION_NED and ATTITUDE_QUATERNION at ``state_rate``, LANDING_TARGET at ``detection_rate``, and
answers TIMESYNC -- with hooks to misbehave (stop the state, send NaN, garbage, another autopilot).  Every
message the bridge sends it is decoded with pymavlink's own definitions (``pymavlink.dialects.v20.common``)
and kept, with its arrival time, in :attr:`FakeVehicle.received`.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lodwlib.dynamics import surface_normal
from lodwlib.mavlink.frames import enu_to_ned, landing_target_quaternion, quaternion_enu_to_ned

#: PX4 armed + OFFBOARD: base_mode SAFETY_ARMED | CUSTOM_MODE_ENABLED, main mode 6 in custom_mode bits 16-23.
ARMED, CUSTOM = 128, 1
OFFBOARD_CUSTOM_MODE = 6 << 16


def free_udp_port() -> int:
    """A UDP port nobody listens on now (bound and released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class VehicleSetup:
    """What the fake vehicle says (ENU / FLU inputs; it sends NED / FRD)."""

    position: tuple[float, float, float] = (0.0, -3.0, 2.2)  # the follow point of the default surface
    yaw: float = math.pi / 2  # body x along +Y (ENU): the car's direction of travel
    surface: tuple[float, float, float] = (0.0, 0.0, 1.2)  # contact point
    inclination: float = math.radians(70.0)
    heading: float = math.pi / 2
    system: int = 1
    component: int = 1
    autopilot: int = 12  # MAV_AUTOPILOT_PX4
    armed: bool = True
    offboard: bool = True
    state_rate: float = 50.0
    detection_rate: float = 30.0
    heartbeat_rate: float = 2.0
    clock_offset: float = 1234.5  # the vehicle's boot clock = local monotonic time - ... + this
    answer_timesync: bool = True
    stop_state_after: float = math.inf  # s after the start: no more LOCAL_POSITION_NED / ATTITUDE_QUATERNION
    nan_after: float = math.inf  # s after the start: LOCAL_POSITION_NED carries a NaN
    garbage: bool = False  # interleave random bytes
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)  # ENU; the vehicle moves at it from `position`
    clock_rate: float = 1.0  # the vehicle's clock runs this fast relative to the wall clock
    reboot_after: float = math.inf  # s after the start: the boot clock restarts at 0
    odometry: bool = False  # ODOMETRY (local NED pose, body FRD velocity) instead of LOCAL_POSITION_NED + attitude
    covariance: bool = False  # LOCAL_POSITION_NED_COV (with `acceleration`) instead of LOCAL_POSITION_NED
    acceleration: tuple[float, float, float] = (0.0, 0.0, 0.0)  # ENU, sent only in LOCAL_POSITION_NED_COV
    epoch_detections: bool = False  # LANDING_TARGET stamped with Unix epoch time
    extra: dict[str, Any] = field(default_factory=dict)


class FakeVehicle(threading.Thread):
    """The fake vehicle on ``udpout:127.0.0.1:port`` (the bridge listens with ``udpin``), run as a thread.

    Stop it with :meth:`stop` (it also stops itself after ``lifetime`` s).
    """

    def __init__(self, port: int, setup: VehicleSetup | None = None, lifetime: float = 30.0) -> None:
        super().__init__(daemon=True)
        from pymavlink import mavutil
        from pymavlink.dialects.v20 import common

        self.setup = setup or VehicleSetup()
        self.port = port
        self.lifetime = lifetime
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=self.setup.system,
                                               source_component=self.setup.component)
        self.conn.mav = common.MAVLink(self.conn, srcSystem=self.setup.system, srcComponent=self.setup.component)
        self.conn.mav.robust_parsing = True
        self.conn.first_byte = False
        self.received: list[tuple[float, Any]] = []
        self._halt = threading.Event()
        self._rng = np.random.default_rng(0)
        self.t0 = time.monotonic()

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=5.0)
        self.conn.close()

    def boot(self, now: float) -> float:
        """The vehicle's clock (s) at local time ``now``."""
        el = now - self.t0
        if el >= self.setup.reboot_after:
            return (el - self.setup.reboot_after) * self.setup.clock_rate
        return el * self.setup.clock_rate + self.setup.clock_offset

    def messages(self, kind: str) -> list[tuple[float, Any]]:
        return [(t, m) for t, m in self.received if m.get_type() == kind]

    def run(self) -> None:
        s = self.setup
        mav = self.conn.mav
        p_ned = enu_to_ned(s.position)
        from lodwlib.attitude import attitude_from_thrust

        q_enu, _ = attitude_from_thrust(np.array([0.0, 0.0, 1.0]), s.yaw)
        q_ned = quaternion_enu_to_ned(q_enu)
        normal = surface_normal(s.inclination, s.heading)
        lt_q = landing_target_quaternion(normal)
        lt_p = enu_to_ned(s.surface)
        next_state = next_det = next_hb = 0.0
        while not self._halt.is_set():
            now = time.monotonic()
            el = now - self.t0
            if el > self.lifetime:
                return
            if el >= next_hb:
                next_hb += 1.0 / s.heartbeat_rate
                base = (ARMED if s.armed else 0) | CUSTOM
                custom = OFFBOARD_CUSTOM_MODE if s.offboard else (3 << 16)  # POSCTL otherwise
                mav.heartbeat_send(2, s.autopilot, base, custom, 4)  # MAV_TYPE_QUADROTOR, MAV_STATE_ACTIVE
            boot = self.boot(now)
            if el >= next_state:
                next_state += 1.0 / s.state_rate
                if el < s.stop_state_after:
                    self._send_state(boot, el, p_ned, q_ned)
            if el >= next_det:
                next_det += 1.0 / s.detection_rate
                usec = int(time.time() * 1e6) if s.epoch_detections else int(boot * 1e6)
                mav.landing_target_send(usec, 0, 1, 0.0, 0.0, 0.0, 0.0, 0.0, float(lt_p[0]),
                                        float(lt_p[1]), float(lt_p[2]), [float(v) for v in lt_q], 0, 1)
            if s.garbage:
                self.conn.write(self._rng.integers(0, 256, 40, dtype=np.uint8).tobytes())
            while True:
                try:
                    m = self.conn.recv_msg()
                except Exception:  # noqa: BLE001 - the bridge gone
                    m = None
                if m is None:
                    break
                if m.get_type() == "BAD_DATA":
                    continue
                self.received.append((time.monotonic(), m))
                if m.get_type() == "TIMESYNC" and m.tc1 == 0 and s.answer_timesync:
                    mav.timesync_send(int(self.boot(time.monotonic()) * 1e9), m.ts1)
            self.conn.select(0.002)

    def _send_state(self, boot: float, el: float, p_ned: np.ndarray, q_ned: np.ndarray) -> None:
        s = self.setup
        mav = self.conn.mav
        v_ned = enu_to_ned(s.velocity)
        p = p_ned + v_ned * (el * s.clock_rate)
        x = float("nan") if el >= s.nan_after else float(p[0])
        if s.odometry:
            from lodwlib.attitude import quaternion_to_matrix

            R = quaternion_to_matrix(np.array([q_ned[1], q_ned[2], q_ned[3], q_ned[0]]))  # FRD -> NED
            v_frd = R.T @ v_ned
            nan21 = [float("nan")] * 21
            mav.odometry_send(int(boot * 1e6), 1, 12, x, float(p[1]), float(p[2]), [float(v) for v in q_ned],
                              *[float(v) for v in v_frd], 0.0, 0.0, 0.0, nan21, nan21)
            return
        ms = int(boot * 1000.0)
        if s.covariance:
            mav.local_position_ned_cov_send(int(boot * 1e6), 0, x, float(p[1]), float(p[2]), *[float(v) for v in v_ned],
                                            *[float(v) for v in enu_to_ned(s.acceleration)], [math.nan] * 45)
        else:
            mav.local_position_ned_send(ms, x, float(p[1]), float(p[2]), *[float(v) for v in v_ned])
        mav.attitude_quaternion_send(ms, *[float(v) for v in q_ned], 0.0, 0.0, 0.0)


class LockstepWorld(threading.Thread):
    """lodwlib's idealised world (``Scenario.idealised()``: the car, the sagittal plant) behind MAVLink, in lockstep.

    Each step it sends the state (LOCAL_POSITION_NED, ATTITUDE_QUATERNION: PX4 armed and OFFBOARD) and a
    detection (LANDING_TARGET) stamped with the simulation's clock, waits (at most ``wait`` s) for a
    SET_ATTITUDE_TARGET sent after the bridge can have had that state (the bridge's clock from its TIMESYNC
    requests: a re-send that crossed the state on the wire would add a period of delay each time), flies it
    for one control period and judges the impact as ``run_trial`` does
    (:data:`lodwlib.sim.scenario.SUCCESS_BOX`).  A test vehicle for the bridge's frames, not ``lodw sitl``.
    :attr:`outcome` is ``"success"``, ``"impact outside the box: ..."``, ``"hit the ground"`` or ``""``.
    """

    def __init__(self, port: int, seed: int, hover_thrust: float = 0.4, timeout: float = 12.0,
                 wait: float = 0.5, index: int = 0, scenario: Any = None, offboard_at_start: bool = False,
                 covariance: bool = False) -> None:
        super().__init__(daemon=True)
        from pymavlink import mavutil
        from pymavlink.dialects.v20 import common

        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        self.conn.mav = common.MAVLink(self.conn, srcSystem=1, srcComponent=1)
        self.conn.mav.robust_parsing = True
        self.conn.first_byte = False
        self.seed, self.hover_thrust, self.timeout, self.wait = seed, hover_thrust, timeout, wait
        self.index, self.scenario, self.offboard_at_start = index, scenario, offboard_at_start
        self.covariance = covariance  # LOCAL_POSITION_NED_COV (with the acceleration) instead of LOCAL_POSITION_NED
        self.outcome = ""
        self.impact: dict[str, float] | None = None
        self.setpoints = 0
        self.error = ""
        self._bridge_offset = math.inf  # our monotonic clock - the bridge's (from its TIMESYNC requests)

    def run(self) -> None:
        try:
            self._run()
        except Exception as exc:  # noqa: BLE001 - reported by the test
            self.error = f"{type(exc).__name__}: {exc}"

    def _run(self) -> None:
        from lodwlib import Library
        from lodwlib.constants import GRAVITY
        from lodwlib.mavlink.frames import quaternion_ned_to_enu
        from lodwlib.sim.plant import SagittalPlant, roll_heading_quaternion
        from lodwlib.sim.scenario import SUCCESS_BOX, Scenario
        from lodwlib.sim.world import CarWorld

        sc = self.scenario if self.scenario is not None else Scenario.idealised()
        car = CarWorld(sc, np.random.default_rng([self.seed, self.index]))
        started = not self.offboard_at_start or abs(sc.speed) < sc.slow_speed
        quad = SagittalPlant(heading=sc.heading)
        m, u = quad.mass, car.direction
        yaw = math.atan2(-float(u[0]), float(u[1]))
        quad.reset(car.position + sc.start_behind * -u + np.array([0.0, 0.0, sc.start_above]), car.velocity,
                   roll_heading_quaternion(0.0, yaw), m * GRAVITY)
        l = Library.open().spec.scan.contact_offset  # noqa: E741
        mav = self.conn.mav
        t = 0.0
        st = quad.state()
        prev_d = float((st.position - l * st.body_axis - car.position) @ car.normal)
        boot = 1.0  # the vehicle's clock at t = 0
        while t < self.timeout:
            ms = int(round((t + boot) * 1000.0))
            # offboard_at_start: OFFBOARD (so the bridge engages, with --engage-after 0) when run_trial starts the perch
            started = started or abs(car.nominal) >= sc.start_speed_fraction * abs(sc.speed)
            mav.heartbeat_send(2, 12, ARMED | CUSTOM, OFFBOARD_CUSTOM_MODE if started else 3 << 16, 4)
            if self.covariance:
                mav.local_position_ned_cov_send(int(round((t + boot) * 1e6)), 0, *map(float, enu_to_ned(st.position)),
                                                *map(float, enu_to_ned(st.velocity)),
                                                *map(float, enu_to_ned(st.acceleration)), [math.nan] * 45)
            else:
                mav.local_position_ned_send(ms, *map(float, enu_to_ned(st.position)),
                                            *map(float, enu_to_ned(st.velocity)))
            mav.attitude_quaternion_send(ms, *map(float, quaternion_enu_to_ned(st.attitude)), 0.0, 0.0, 0.0)
            det = car.detect(t)
            mav.landing_target_send(int(round((t + boot) * 1e6)), 0, 1, 0.0, 0.0, 0.0, 0.0, 0.0,
                                    *map(float, enu_to_ned(det.position)),
                                    [float(v) for v in landing_target_quaternion(det.normal)], 0, 1)
            sent = time.monotonic()
            sp = None
            deadline = sent + self.wait
            while sp is None and time.monotonic() < deadline:
                msg = self.conn.recv_match(blocking=True, timeout=0.02)
                if msg is None:
                    continue
                if msg.get_type() == "TIMESYNC" and msg.tc1 == 0:
                    # the bridge's clock (its ts1 and time_boot_ms): offset = least (our time - its time)
                    self._bridge_offset = min(self._bridge_offset, time.monotonic() - msg.ts1 * 1e-9)
                    mav.timesync_send(int((t + boot) * 1e9), msg.ts1)
                elif msg.get_type() == "SET_ATTITUDE_TARGET":
                    # lockstep: the answer to this state, not a re-send the bridge made before it had it
                    if msg.time_boot_ms * 1e-3 + 0.002 >= sent - self._bridge_offset:
                        sp = msg
            if sp is None:
                if self.setpoints:
                    return  # the bridge stopped
                continue
            self.setpoints += 1
            attitude = quaternion_ned_to_enu(np.array(sp.q, dtype=float))
            thrust = sp.thrust / self.hover_thrust * m * GRAVITY
            car.redraw()
            for _ in range(sc.substeps):
                car.advance(sc.dt)
                quad.step(thrust, attitude, sc.dt, np.zeros(3))
                t += sc.dt
                st = quad.state()
                rel = st.position - l * st.body_axis - car.position
                d = float(rel @ car.normal)
                if st.position[2] <= 0.0:
                    self.outcome = "hit the ground"
                    return
                if d <= 0.0 < prev_d:
                    v_rel = st.velocity - car.velocity
                    self.impact = {"p_ry": float(rel @ car.tangent), "v_r_tau": float(v_rel @ car.tangent),
                                   "v_rn": float(v_rel @ car.normal),
                                   "phi_error": float(st.plane_angle(u) - sc.inclination)}
                    bad = [k for k, (lo, hi) in SUCCESS_BOX.items() if not lo <= self.impact[k] <= hi]
                    self.outcome = "success" if not bad else "impact outside the box: " + ", ".join(bad)
                    return
                prev_d = d

    def stop(self) -> None:
        self.join(timeout=10.0)
        self.conn.close()
