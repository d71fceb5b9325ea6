"""A MAVLink test vehicle: a trial's world and plant behind MAVLink, as PX4 would present them (``lodw sitl``).

:class:`SitlVehicle` runs trial ``(seed, index)`` of a :class:`~lodwlib.sim.scenario.Scenario` exactly as
:func:`~lodwlib.sim.trial.run_trial` sets it up (the same car, sensor model, plant, wind and start pose, drawn
from ``numpy.random.default_rng([seed, index])`` in the same order), but the controller is on the other end
of a MAVLink link (``lodw fly``, or any offboard program).  pymavlink is imported here only, when a vehicle
is served (``lodwlib[mavlink]``).

**What it sends** (MAVLink 2, system 1 / component 1 by default; local NED = the world's ENU origin, converted
by :mod:`lodwlib.mavlink.frames`):

* ``HEARTBEAT``: ``MAV_TYPE_QUADROTOR``, ``MAV_AUTOPILOT_PX4``, armed (``MAV_MODE_FLAG_SAFETY_ARMED |
  MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``); PX4's custom mode AUTO.LOITER (main mode 4, sub mode 3) until it
  reports OFFBOARD (main mode 6 in bits 16-23).  At 1 Hz of the vehicle's clock, and at once when the mode
  changes.
* ``ATTITUDE_QUATERNION``, ``LOCAL_POSITION_NED_COV`` (for its ``ax, ay, az``: PX4's acceleration estimate,
  which :class:`~lodwlib.sim.sensors.StateSensors` models; the covariance "unknown") and ``LOCAL_POSITION_NED``,
  in this order: the sensor
  model's noisy, late state, stamped (``time_boot_ms``, ``time_usec``) with the time the true state was
  captured, so the ``state_latency`` shows as an old stamp.  In lockstep once per control period (the very
  measurement :func:`~lodwlib.sim.trial.run_trial`'s controller is handed, so that both see the same noise);
  in real time at :attr:`SitlSettings.state_rate`.
* ``LANDING_TARGET`` in ``MAV_FRAME_LOCAL_NED`` with ``position_valid = 1``: one per detection, captured at the
  scenario's ``detection_rate`` and sent at the first control period ``detection_latency`` after its capture
  (as :func:`~lodwlib.sim.trial.run_trial` hands it over), ``time_usec`` its capture time, ``x, y, z`` the
  detected contact point, ``q`` (:func:`~lodwlib.mavlink.frames.landing_target_quaternion`) rotating the
  target frame to local NED with the detected outward normal along its ``-z``.

The vehicle's clock starts at :data:`BOOT_TIME` (its stamps are never zero); see **Clock** below.

**What it flies**: ``SET_ATTITUDE_TARGET`` addressed to it (or to system/component 0), as PX4's offboard mode
does: with the attitude-ignore bit (128) clear, the quaternion ``q`` (FRD -> NED, w first) and, unless its
ignore bit (4) is set, the body yaw rate; with it set (rate mode) the body rates (an ignored one is zero;
only the px4 plant flies rates, whose offboard mode follows the setpoint as PX4's does).  ``thrust`` is PX4's
normalised collective: the plant is flown ``u m g / h`` newtons where ``h`` is its true hover thrust
(:func:`plant_hover_thrust`; the px4 plant is built with no hover-thrust error, so it flies exactly ``u``:
the error lives in the bridge's ``--hover-thrust``, as on a real vehicle; :func:`trial_hover_thrust` is what
``lodw sim`` draws for the same trial).  The throttle-ignore bit (64) keeps the last thrust; ``thrust_body``
(bit 32) is not read.  A setpoint with a non-finite or zero quaternion or thrust is ignored.  Before the first
setpoint the vehicle hovers level (the plant is not stepped: the world waits); later it holds the last one.
``COMMAND_LONG`` is acknowledged (``MAV_RESULT_ACCEPTED``) and otherwise ignored: the vehicle is armed from the
start and enters OFFBOARD on its own schedule (below).

**Clock.**

* *Before the first setpoint* the world waits (the plant is not stepped) and the vehicle streams, once per
  control period of wall time, the trial's first measurement (the one :func:`~lodwlib.sim.trial.run_trial`'s
  controller is handed at ``t = 0``: a bridge holds the yaw of the first attitude it is told) on a running
  clock, so a bridge sees a live vehicle; it answers TIMESYNC (``tc1`` its clock in ns) all along.  At the
  first setpoint it stops streaming, takes the answers still in flight (until none new for
  :data:`SETTLE_QUIET`, at most :data:`SETTLE_MAX`: the last is the first period's setpoint), and starts the
  trial: ``t = 0`` is the last streamed state's stamp plus the state latency (rounded up to a whole ms), so
  the trial's states continue the stream's period; :attr:`SitlResult.clock_offset` is that clock value.
* *Lockstep* (default): every control period the vehicle sends its state (ATTITUDE_QUATERNION,
  LOCAL_POSITION_NED_COV, then LOCAL_POSITION_NED, on which a bridge computes), waits on the wall clock (at
  most :attr:`SitlSettings.step_timeout`; half way it resends the state once) for a setpoint received after
  it sent the state, and steps the world by one control period (``substeps`` integration steps).  A setpoint
  whose content repeats the last answer is taken for a bridge's resend (``lodw fly`` resends its last setpoint
  when no new state came for a period of its own clock): the vehicle waits :data:`RESEND_GRACE` more for a fresh
  one, and flies the resend if none comes.  Setpoints that arrived while it was stepping are stale (the last
  is kept as the fallback); after a timed-out wait it steps with the last setpoint (counted in
  :attr:`SitlResult.missed`).  The setpoint answered to the state of period ``t`` acts from ``t +
  compute_delay`` (rounded to the integration step), as in :func:`~lodwlib.sim.trial.run_trial`, which also
  models the flight stack's compute delay: a bridge that answers every state flies the trial's loop on the
  trial's world (not bitwise: MAVLink carries float32 values and millisecond state stamps, and trials are
  sensitive to them; ``tests/test_sitl.py`` measures it with the trial's own controller over MAVLink).
* *Real time* (``realtime=True``): after the first setpoint the world steps with the wall clock (one
  integration step per ``dt`` of wall time; it runs flat out to catch up when it falls behind), polls the link
  every step, flies a setpoint from the step it arrives (the link's and the bridge's real delays are the
  compute delay) and sends its state at :attr:`SitlSettings.state_rate`.

**Start.** ``lodw sim``'s controller engages when the car first reaches ``start_speed_fraction`` of its speed
(1.6 s into the paper's scenario).  The vehicle reports OFFBOARD at the first control period at which both
that holds and it has had setpoints for :data:`OFFBOARD_AFTER` (1 s, PX4's requirement), and sends a
HEARTBEAT at once: a bridge that engages at once when it sees armed + OFFBOARD (``lodw fly --engage-after
0``) starts the perch at the same point as ``lodw sim`` (at a car slower than ``slow_speed`` ``lodw sim``
starts at once, the vehicle after 1 s).  With ``--engage-after E`` it starts ``E`` later, the car faster.
The impact's ``time`` and the timeout count from the OFFBOARD report.

**Link faults.** ``drop`` loses each packet with that probability, in both directions; ``delay`` holds each
packet that long (s, wall clock) in both directions, as a network would.  In lockstep the trial's clock stands
still while the vehicle waits, so the round trip ``2 delay`` is also put on it: the setpoint answered to the
state of period ``t`` acts from ``t + compute_delay + 2 delay``.  Both seeded by the trial
(``default_rng([seed, index, LINK_STREAM])``), so a faulty link is reproducible up to the timing of the
bridge's own packets.

**End.** At the impact, the ground or the scenario's ``timeout`` (judged by
:func:`~lodwlib.sim.trial.judge_step`, as ``lodw sim`` judges), or when no setpoint has arrived for
:attr:`SitlSettings.offboard_loss` of its clock (PX4's ``COM_OF_LOSS_T``: the last setpoint is held until then)
or :attr:`SitlSettings.link_timeout` of wall time (``"setpoint stream lost"``; a bridge that fails safe stops
streaming), or none at all within :attr:`SitlSettings.start_timeout` (``"no setpoints"``).  A failed perch is a
result (:class:`SitlResult`), not an error.
"""

from __future__ import annotations

import collections
import json
import math
import os
import select
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .._validation import as_finite_float, as_positive_float
from ..config import SettingsBase
from ..constants import GRAVITY
from ..errors import InvalidInputError
from ..library import Library
from ..mavlink.frames import (
    body_flu_to_frd,
    body_frd_to_flu,
    enu_to_ned,
    landing_target_quaternion,
    quaternion_enu_to_ned,
    quaternion_ned_to_enu,
)
from ..mavlink.link import read_messages
from .plant import Plant
from .scenario import Scenario
from .sensors import DetectionQueue, Measurement
from .simconfig import SimConfig
from .trial import judge_step, make_plant, start_pose, trial_parts
from .world import CarWorld

__all__ = ["BOOT_TIME", "LINK_STREAM", "OFFBOARD_AFTER", "RESEND_GRACE", "SETTLE_MAX", "SETTLE_QUIET", "SITL_PLANTS",
           "STOPPED_AFTER", "STOPPED_POLL", "PairResult", "SitlResult", "SitlSettings", "SitlVehicle",
           "fly_against_sitl", "fly_arguments", "make_sitl_plant", "open_link", "plant_hover_thrust", "serve",
           "trial_hover_thrust", "trial_plant"]

#: The vehicle's clock at the trial's ``t = 0`` (s): its stamps are ``BOOT_TIME + t``.
BOOT_TIME: float = 1.0
#: Setpoints needed (s of the vehicle's clock) before it reports OFFBOARD (PX4 needs a setpoint stream first).
OFFBOARD_AFTER: float = 1.0
#: The link-fault generator's third seed word (``default_rng([seed, index, LINK_STREAM])``).
LINK_STREAM: int = 0x5171
#: Plants the vehicle can fly.
SITL_PLANTS = ("px4", "rotorpy", "sagittal")
#: PX4's main modes (``custom_mode`` bits 16-23) and AUTO's LOITER sub mode (bits 24-31).
PX4_MAIN_MODE_AUTO, PX4_MAIN_MODE_OFFBOARD, PX4_SUB_MODE_AUTO_LOITER = 4, 6, 3
#: ``SET_ATTITUDE_TARGET`` ``type_mask`` bits.
ROLL_RATE_IGNORE, PITCH_RATE_IGNORE, YAW_RATE_IGNORE, THROTTLE_IGNORE, ATTITUDE_IGNORE = 1, 2, 4, 64, 128
#: A setpoint quaternion of smaller norm is ignored.
MIN_QUATERNION_NORM: float = 1e-6
#: Lockstep: after a setpoint that repeats the last answer (a bridge's resend), wait this long (s, wall) for a
#: fresh one.
RESEND_GRACE: float = 0.05
#: After the first setpoint the vehicle stops streaming and takes the answers still in flight until none new has come
#: for SETTLE_QUIET (s, wall), at most SETTLE_MAX: the last is the first period's setpoint.
SETTLE_QUIET, SETTLE_MAX = 0.05, 0.2
#: Lockstep: after this many control periods in a row without a setpoint the stream counts as stopped, and the
#: vehicle polls for STOPPED_POLL (s, wall) per period instead of waiting step_timeout.
STOPPED_AFTER, STOPPED_POLL = 3, 0.01
#: Tolerance (s) on the vehicle's clock for "had setpoints for OFFBOARD_AFTER" (t accumulates dt).
CLOCK_TOLERANCE: float = 1e-9


@dataclass(frozen=True)
class SitlSettings(SettingsBase):
    """How the vehicle runs its clock and its link.

    Parameters
    ----------
    realtime : bool
        Step the world with the wall clock instead of in lockstep with the setpoints.
    drop : -
        Probability of losing each packet, both directions, in ``[0, 1)``.
    delay : s
        Each packet is held this long (vehicle clock), both directions.
    step_timeout : s
        Lockstep: the longest wall-clock wait for a setpoint per control period (then the last one is flown).
    link_timeout : s
        No setpoint for this long (wall clock) ends the run (``"setpoint stream lost"``).
    offboard_loss : s
        No setpoint for this long of the vehicle's clock ends the run (``"setpoint stream lost"``): PX4's
        ``COM_OF_LOSS_T`` (default 1 s), after which PX4 leaves OFFBOARD for its failsafe.  Until then the last
        setpoint is held (after :data:`STOPPED_AFTER` missed periods in a row, lockstep polls instead of waiting:
        a bridge that stopped streaming, e.g. ``lodw fly`` once its perch is done, leaves the vehicle flying it).
    start_timeout : s
        No first setpoint within this long (wall clock) ends the run (``"no setpoints"``).
    state_rate : Hz
        Real time: the rate of the state messages (lockstep sends one per control period).
    system_id, component_id : int
        The vehicle's MAVLink ids (1, 1: PX4's autopilot).
    """

    realtime: bool = False
    drop: float = 0.0
    delay: float = 0.0
    step_timeout: float = 0.1
    link_timeout: float = 2.0
    offboard_loss: float = 1.0
    start_timeout: float = 60.0
    state_rate: float = 50.0
    system_id: int = 1
    component_id: int = 1

    _table: ClassVar[str] = "sitl"

    def __post_init__(self) -> None:
        s = object.__setattr__
        if not isinstance(self.realtime, bool):
            raise InvalidInputError(f"realtime must be a bool, got {self.realtime!r}")
        s(self, "drop", as_finite_float(self.drop, "drop", 0.0, 0.99))
        s(self, "delay", as_finite_float(self.delay, "delay", 0.0, 10.0))
        s(self, "step_timeout", as_positive_float(self.step_timeout, "step_timeout", 60.0))
        s(self, "link_timeout", as_positive_float(self.link_timeout, "link_timeout", 3600.0))
        s(self, "offboard_loss", as_positive_float(self.offboard_loss, "offboard_loss", 3600.0))
        s(self, "start_timeout", as_positive_float(self.start_timeout, "start_timeout", 3600.0))
        s(self, "state_rate", as_positive_float(self.state_rate, "state_rate", 1000.0))
        for name in ("system_id", "component_id"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 255:
                raise InvalidInputError(f"{name} must be an integer in [1, 255], got {v!r}")


@dataclass(frozen=True)
class SitlResult:
    """The outcome of a served trial (:meth:`to_dict` is ``lodw sitl``'s JSON line).

    Attributes
    ----------
    success : bool
    reason : str
        As :attr:`~lodwlib.sim.trial.TrialResult.reason`, or ``"timeout"``, ``"setpoint stream lost"``,
        ``"no setpoints"``.
    impact : dict or None
        As :attr:`~lodwlib.sim.trial.TrialResult.impact` (``time`` from the OFFBOARD report).
    seed, index : int
        The trial.
    plant : str
    hover_thrust : -
        The plant's true normalised hover thrust (what a bridge's ``--hover-thrust`` should be).
    offboard_time : s or None
        When the vehicle reported OFFBOARD (trial clock).
    clock_offset : s or None
        The vehicle's clock at the trial's ``t = 0`` (its stamps are ``clock_offset + t``); ``None``: no setpoint
        came.
    sim_time : s
        The trial clock at the end.
    setpoints, ignored, missed : int
        Setpoints flown, ignored (malformed or not flyable), and control periods that timed out waiting
        (lockstep).
    sent, dropped_out, dropped_in : int
        Packets sent (before drops), lost outgoing, lost incoming.
    realtime : bool
    """

    success: bool
    reason: str
    impact: dict | None
    seed: int
    index: int
    plant: str
    hover_thrust: float
    offboard_time: float | None
    clock_offset: float | None
    sim_time: float
    setpoints: int
    ignored: int
    missed: int
    sent: int
    dropped_out: int
    dropped_in: int
    realtime: bool

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict of every field."""
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


def plant_hover_thrust(plant: Plant) -> float:
    """The plant's true normalised hover thrust ``m g / T_max`` (PX4's ``MPC_THR_HOVER`` meaning).

    The px4 plant's :attr:`~lodwlib.sim.px4_plant.Px4Plant.hover_thrust`, else ``m g`` over the plant's
    ``max_thrust`` (RotorPy) or its ``params.max_thrust`` (sagittal).
    """
    h = getattr(plant, "hover_thrust", None)
    if h is not None:
        return float(h)
    top = getattr(plant, "max_thrust", None)
    if top is None:
        top = getattr(getattr(plant, "params", None), "max_thrust", None)
    if top is None:
        raise InvalidInputError(f"{type(plant).__name__} has no max_thrust: cannot read a normalised thrust")
    return plant.mass * GRAVITY / float(top)


def make_sitl_plant(name: str, scenario: Scenario, rng: np.random.Generator, config: SimConfig | None = None) -> Plant:
    """The vehicle's plant: :func:`~lodwlib.sim.trial.make_plant`'s, the px4 one with no hover-thrust error.

    ``"px4"`` is built from ``config``'s ``[vehicle]`` and ``[px4]`` tables and its scenario's
    ``offboard_mode`` (as ``lodw sim --config`` builds it) off a child of ``rng`` (as
    :class:`~lodwlib.sim.px4_plant.Px4PlantFactory`), but with ``hover_thrust_bias = 0``: it flies the
    normalised thrust it receives.
    """
    if name not in SITL_PLANTS:
        raise InvalidInputError(f"plant must be one of {list(SITL_PLANTS)}, got {name!r}")
    if name != "px4":
        return make_plant(name, rng, scenario.heading, scenario)
    from .px4_plant import Px4Params, Px4Plant, Px4Vehicle

    cfg = config if config is not None else SimConfig(scenario)
    return Px4Plant(Px4Vehicle.from_dict(cfg.vehicle), Px4Params.from_dict(cfg.px4), mode=scenario.offboard_mode,
                    rng=rng.spawn(1)[0], hover_thrust_bias=0.0)


def trial_plant(config: SimConfig, seed: int, index: int, plant: str = "px4") -> Plant:
    """The plant ``lodw sim``'s trial ``(seed, index)`` of ``config`` flies (built as
    :func:`~lodwlib.sim.trial.run_trial` builds it: the car and the sensors first, then the plant)."""
    if plant not in SITL_PLANTS:
        raise InvalidInputError(f"plant must be one of {list(SITL_PLANTS)}, got {plant!r}")
    return trial_parts(config.scenario, seed, index, config.px4_factory() if plant == "px4" else plant)[2]


def trial_hover_thrust(config: SimConfig, seed: int, index: int) -> float:
    """The hover-thrust estimate ``lodw sim``'s px4 trial ``(seed, index)`` of ``config`` converts through
    (:func:`trial_plant`'s): a bridge given it as ``--hover-thrust`` flies that trial's thrust error."""
    quad: Any = trial_plant(config, seed, index, "px4")
    return float(quad.hover_thrust_estimate)


def fly_arguments(config: SimConfig, seed: int, index: int, config_path: str, *, plant: str = "px4",
                  method: str = "ow+tr", settings: SitlSettings | None = None,
                  library: Library | str | None = None) -> list[str]:
    """``lodw fly`` options (all but ``--connect``) that make its controller ``lodw sim``'s for trial ``(seed, index)``.

    The controller, planner and estimator settings are those :func:`~lodwlib.sim.trial.make_controller` gives
    the trial's plant (:func:`trial_plant`), written to ``config_path`` as ``lodw fly --config`` tables; the
    delays it is told are flags (``--state-latency``, ``--actuation-delay``: the scenario's, plus the lockstep
    round trip ``2 delay``); ``--hover-thrust`` is the trial's (:func:`trial_hover_thrust` on the px4 plant,
    else the plant's true one); ``--engage-after 0`` (the vehicle reports OFFBOARD where ``lodw sim`` starts),
    ``--time-budget 0`` (unbounded, as ``lodw sim``), ``--rate`` the scenario's.
    """
    from ..config import write_toml
    from .trial import make_controller

    st = settings if settings is not None else SitlSettings()
    sc = config.scenario
    lib = library if isinstance(library, Library) else Library.open(library)
    quad = trial_plant(config, seed, index, plant)
    world = CarWorld(sc, np.random.default_rng([seed, index]))
    ctrl = make_controller(method, sc, lib, quad, world)
    tables = {"controller": {k: v for k, v in ctrl.settings.to_dict().items()
                             if k not in ("state_latency", "actuation_delay")},
              "estimator": ctrl.estimator.settings.to_dict()}
    from ..planner import PlannerSettings

    if ctrl.planner.settings != PlannerSettings(time_budget=None):
        # a [planner] table replaces the bridge's PlannerSettings(time_budget=None) of --time-budget 0, and TOML has
        # no None: the longest budget allowed (10 s; FindTime takes milliseconds) keeps it unbounded in effect
        tables["planner"] = {**ctrl.planner.settings.to_dict(), "time_budget": 10.0}
    write_toml(config_path, tables, header="lodw fly --config: lodw sim's controller (lodwlib.sim.sitl.fly_arguments)")
    hover = trial_hover_thrust(config, seed, index) if plant == "px4" else plant_hover_thrust(quad)
    round_trip = 0.0 if st.realtime else sc.steps(2.0 * st.delay) * sc.dt
    return ["--mass", repr(float(quad.mass)), "--hover-thrust", repr(hover), "--method", method,
            "--engage-after", "0", "--rate", repr(sc.rate), "--time-budget", "0",
            "--state-latency", repr(ctrl.settings.state_latency),
            "--actuation-delay", repr(ctrl.settings.actuation_delay + round_trip),
            *(["--library", lib.path] if lib.path is not None else []), "--config", config_path]


@dataclass(frozen=True)
class PairResult:
    """One trial flown by ``lodw fly`` against ``lodw sitl`` (:func:`fly_against_sitl`).

    Attributes
    ----------
    vehicle : dict
        The vehicle's JSON result (``success``, ``reason``, ``impact``, ...).
    vehicle_exit, fly_exit : int
        The two processes' exit codes.
    fly_stderr : str
        What the bridge printed on stderr.
    """

    vehicle: dict
    vehicle_exit: int
    fly_exit: int
    fly_stderr: str


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def fly_against_sitl(config: SimConfig, seed: int, index: int, folder: str, *, plant: str = "px4",
                     method: str = "ow+tr", settings: SitlSettings | None = None, sitl_timeout: float = 600.0,
                     fly_timeout: float = 60.0, env: dict[str, str] | None = None,
                     command: tuple[str, ...] = (sys.executable, "-m", "lodw_cli")) -> PairResult:
    """Trial ``(seed, index)`` through ``lodw sitl`` and ``lodw fly`` as two processes on the loopback (lockstep).

    The vehicle sends with ``udpout:127.0.0.1:PORT`` (a free port) to the bridge listening with
    ``udpin:127.0.0.1:PORT``; the bridge is given :func:`fly_arguments` (its ``--config`` written in
    ``folder``), the vehicle ``settings``' ``--drop`` and ``--delay``.  Both processes are bounded in time
    (``sitl_timeout``, then ``fly_timeout`` for the bridge; a bridge still running is killed).

    Raises
    ------
    subprocess.TimeoutExpired
        The vehicle did not end within ``sitl_timeout``.
    InvalidInputError
        The vehicle did not print one JSON line.
    """
    link = settings if settings is not None else SitlSettings()
    port = _free_udp_port()
    args = fly_arguments(config, seed, index, os.path.join(folder, f"fly-{seed}-{index}.toml"), plant=plant,
                         method=method, settings=link)  # (the bridge is told the lockstep round trip of --delay)
    fly = subprocess.Popen([*command, "fly", "--connect", f"udpin:127.0.0.1:{port}", *args],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        sitl = subprocess.run([*command, "sitl", "--listen", f"udpout:127.0.0.1:{port}", "--plant", plant,
                               "--seed", str(seed), "--index", str(index), "--drop", repr(link.drop),
                               "--delay", repr(link.delay)], capture_output=True, text=True, env=env,
                              timeout=sitl_timeout)
        _, err = fly.communicate(timeout=fly_timeout)
    finally:
        if fly.poll() is None:
            fly.kill()
            fly.communicate()
    lines = sitl.stdout.strip().splitlines()
    if sitl.returncode != 0 or len(lines) != 1:
        raise InvalidInputError(f"lodw sitl ended with exit {sitl.returncode} and {len(lines)} output lines: "
                                f"{sitl.stderr.strip()[-500:]}")
    return PairResult(json.loads(lines[0]), sitl.returncode, int(fly.returncode), err)


def _mavlink() -> tuple[Any, Any]:
    """pymavlink's ``mavutil`` and its MAVLink 2 ``common`` dialect (LANDING_TARGET's ``q`` is a MAVLink 2 field)."""
    os.environ["MAVLINK20"] = "1"  # pymavlink picks the wire protocol from the environment
    try:
        from pymavlink import mavutil
    except ImportError as exc:
        raise InvalidInputError("lodw sitl needs pymavlink: pip install 'lodwlib[mavlink]'") from exc
    mavutil.set_dialect("common")
    return mavutil, mavutil.mavlink


def open_link(url: str, settings: SitlSettings | None = None) -> Any:
    """A pymavlink connection for ``url`` (as ``mavutil.mavlink_connection`` takes it) with the vehicle's ids.

    Raises
    ------
    InvalidInputError
        A URL pymavlink cannot open (one line naming it).
    """
    st = settings if settings is not None else SitlSettings()
    mavutil, _ = _mavlink()
    if not isinstance(url, str) or not url:
        raise InvalidInputError(f"--listen must be a MAVLink URL (e.g. udpout:127.0.0.1:14540), got {url!r}")
    try:
        return mavutil.mavlink_connection(url, source_system=st.system_id, source_component=st.component_id,
                                          dialect="common", robust_parsing=True, autoreconnect=False)
    except Exception as exc:  # pymavlink raises anything (ValueError, OSError, OverflowError, gaierror)
        raise InvalidInputError(f"--listen: cannot open {url!r}: {exc}") from exc


@dataclass
class _Command:
    """What the plant flies: collective thrust (N), attitude ``[x, y, z, w]`` and body rates (FLU) or ``None``."""

    thrust: float
    attitude: np.ndarray
    body_rate: np.ndarray | None
    mode: str = "attitude"


class _Link:
    """The connection with the link's faults: each packet lost with ``drop``, held ``delay`` of wall time."""

    def __init__(self, conn: Any, settings: SitlSettings, rng: np.random.Generator,
                 clock: Callable[[], float]) -> None:
        self.conn = conn
        self.mav = conn.mav
        self.st = settings
        self.rng = rng
        self.clock = clock
        self.out: collections.deque[tuple[float, Any]] = collections.deque()
        self.inbox: collections.deque[tuple[float, Any]] = collections.deque()
        self.sent = self.dropped_out = self.dropped_in = 0

    def _lost(self) -> bool:
        return self.st.drop > 0.0 and bool(self.rng.random() < self.st.drop)

    def _write(self, msg: Any) -> None:
        try:
            self.mav.send(msg)
        except OSError:  # a refused or unreachable peer: the packet is lost, as UDP loses it
            pass

    def send(self, msg: Any) -> None:
        """Send ``msg`` (a pymavlink message), or hold it ``delay``; lose it with ``drop``."""
        self.sent += 1
        if self._lost():
            self.dropped_out += 1
        elif self.st.delay > 0.0:
            self.out.append((self.clock() + self.st.delay, msg))
        else:
            self._write(msg)

    def pump(self) -> None:
        """Send the held packets now due; read every packet readable now (after drops) into the inbox."""
        now = self.clock()
        while self.out and self.out[0][0] <= now:
            self._write(self.out.popleft()[1])
        while True:
            try:
                msgs = read_messages(self.conn)
            except Exception:  # noqa: BLE001 - garbage on the wire is the link's problem, not the vehicle's
                msgs = []
            if not msgs:
                break
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    continue
                if self._lost():
                    self.dropped_in += 1
                    continue
                self.inbox.append((now + self.st.delay, msg))

    def receive(self) -> list[Any]:
        """The received messages due now (held ``delay`` since they arrived)."""
        self.pump()
        now = self.clock()
        out = []
        while self.inbox and self.inbox[0][0] <= now:
            out.append(self.inbox.popleft()[1])
        return out

    def wait(self, timeout: float) -> None:
        """Block until the connection is readable, a held packet is due, or ``timeout`` (s, wall) has passed."""
        now = self.clock()
        for queue in (self.out, self.inbox):
            if queue:
                timeout = min(timeout, queue[0][0] - now)
        timeout = max(timeout, 0.0)
        fd = getattr(self.conn, "fd", None)
        if fd is None or timeout == 0.0:
            time.sleep(timeout)
            return
        try:
            select.select([fd], [], [], timeout)
        except (OSError, ValueError):
            time.sleep(timeout)


class SitlVehicle:
    """Trial ``(seed, index)`` of ``scenario`` as a MAVLink vehicle (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
    seed, index : int
        The trial (:func:`~lodwlib.sim.trial.run_trial`'s).
    library : Library or path, optional
        Only its ``contact_offset`` and ``ground_height`` are read (the judge's; default: the shipped library).
    plant : {"px4", "rotorpy", "sagittal"} or callable
        A name (:func:`make_sitl_plant`) or a factory ``(scenario, rng) -> Plant``.
    settings : SitlSettings, optional
    config : SimConfig, optional
        The px4 plant's tables (``lodw sim --config``).
    clock : callable, optional
        The wall clock (default :func:`time.monotonic`).
    """

    def __init__(self, scenario: Scenario, seed: int = 0, index: int = 0, library: Library | str | None = None,
                 plant: str | Callable[[Scenario, np.random.Generator], Plant] = "px4",
                 settings: SitlSettings | None = None, config: SimConfig | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        for name, v in (("seed", seed), ("index", index)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise InvalidInputError(f"{name} must be a non-negative integer, got {v!r}")
        if isinstance(plant, str) and plant not in SITL_PLANTS:
            raise InvalidInputError(f"plant must be one of {list(SITL_PLANTS)}, got {plant!r}")
        self.scenario = scenario
        self.seed, self.index = seed, index
        self.library = library if isinstance(library, Library) else Library.open(library)
        self.plant = plant
        self.settings = settings if settings is not None else SitlSettings()
        self.config = config if config is not None else SimConfig(scenario)
        self.clock = clock

    # -- messages ------------------------------------------------------------------------------------------------
    def _heartbeat(self, mav: Any, mavlink: Any, offboard: bool) -> Any:
        mode = (PX4_MAIN_MODE_OFFBOARD << 16) if offboard else \
            (PX4_MAIN_MODE_AUTO << 16) | (PX4_SUB_MODE_AUTO_LOITER << 24)
        base = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        return mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base, mode,
                                    mavlink.MAV_STATE_ACTIVE)

    @staticmethod
    def _state(mav: Any, meas: Measurement, stamp: float) -> list[Any]:
        """The state messages of ``meas`` captured at ``stamp`` (s, the vehicle's clock)."""
        ms = int(round(stamp * 1e3))
        us = int(round(stamp * 1e6))
        p, v = enu_to_ned(meas.position), enu_to_ned(meas.velocity)
        q = quaternion_enu_to_ned(meas.attitude)
        w = body_flu_to_frd(meas.body_rate)
        a = enu_to_ned(meas.acceleration) if meas.acceleration is not None else np.full(3, math.nan)
        cov = [math.nan] + [0.0] * 44  # "unknown" (the first element NaN)
        # LOCAL_POSITION_NED last: a bridge computes when it arrives, with the attitude already there
        return [mav.attitude_quaternion_encode(ms, *(float(x) for x in q), *(float(x) for x in w), [0.0] * 4),
                mav.local_position_ned_cov_encode(us, 0, *(float(x) for x in p), *(float(x) for x in v),
                                                  *(float(x) for x in a), cov),
                mav.local_position_ned_encode(ms, *(float(x) for x in p), *(float(x) for x in v))]

    @staticmethod
    def _target(mav: Any, mavlink: Any, det: Any, meas: Measurement, clock0: float) -> Any:
        us = int(round((clock0 + det.time) * 1e6))
        p = enu_to_ned(det.position)
        q = landing_target_quaternion(det.normal)
        dist = float(np.linalg.norm(np.asarray(det.position) - meas.position))
        return mav.landing_target_encode(us, 0, mavlink.MAV_FRAME_LOCAL_NED, 0.0, 0.0, dist, 0.0, 0.0,
                                         *(float(x) for x in p), [float(x) for x in q],
                                         mavlink.LANDING_TARGET_TYPE_VISION_OTHER, 1)

    def _command(self, msg: Any, last: _Command, weight: float, hover: float, rates_ok: bool) -> _Command | None:
        """A SET_ATTITUDE_TARGET as a plant command (``None``: ignored)."""
        st = self.settings
        if msg.target_system not in (0, st.system_id) or msg.target_component not in (0, st.component_id):
            return None
        mask = int(msg.type_mask)
        if mask & THROTTLE_IGNORE:
            thrust = last.thrust
        else:
            u = float(msg.thrust)
            if not math.isfinite(u):
                return None
            thrust = min(max(u, 0.0), 1.0) * weight / hover
        rates = [0.0 if mask & bit else float(r) for bit, r in
                 ((ROLL_RATE_IGNORE, msg.body_roll_rate), (PITCH_RATE_IGNORE, msg.body_pitch_rate),
                  (YAW_RATE_IGNORE, msg.body_yaw_rate))]
        if not all(math.isfinite(r) for r in rates):
            return None
        rate_flu = body_frd_to_flu(np.array(rates))
        if mask & ATTITUDE_IGNORE:
            if not rates_ok:
                return None
            return _Command(thrust, last.attitude, rate_flu, "rate")
        q = np.array([float(c) for c in msg.q])
        n = float(np.linalg.norm(q))
        if not math.isfinite(n) or n < MIN_QUATERNION_NORM:
            return None
        attitude = quaternion_ned_to_enu(q / n)
        body = None if mask & YAW_RATE_IGNORE else np.array([0.0, 0.0, float(rate_flu[2])])
        return _Command(thrust, attitude, body, "attitude")

    # -- the run -------------------------------------------------------------------------------------------------
    def run(self, conn: Any) -> SitlResult:
        """Serve the trial on an open pymavlink connection ``conn`` until it ends (see the module docstring)."""
        _, mavlink = _mavlink()
        sc, st, wall = self.scenario, self.settings, self.clock
        name = self.plant
        builder = name if callable(name) else (lambda s, r: make_sitl_plant(name, s, r, self.config))
        car, sensor, quad = trial_parts(sc, self.seed, self.index, builder)
        plant_name = self.plant if isinstance(self.plant, str) else type(quad).__name__
        wind = quad.make_wind(sc.wind, car.wind_direction(), car.wind_seed)
        start_attitude = start_pose(sc, car, quad)
        weight = quad.mass * GRAVITY
        hover = plant_hover_thrust(quad)
        rates_ok = hasattr(quad, "mode")  # the px4 plant flies body rates
        link = _Link(conn, st, np.random.default_rng([self.seed, self.index, LINK_STREAM]), wall)
        mav = conn.mav
        contact_offset = self.library.spec.scan.contact_offset
        ground = self.library.spec.limits.ground_height
        dt, substeps = sc.dt, sc.substeps
        camera = DetectionQueue(sc.detection_rate, dt, sc.steps(sc.detection_latency))
        compute_delay = sc.steps(sc.compute_delay)
        round_trip = 0 if st.realtime else sc.steps(2.0 * st.delay)  # lockstep: on the trial's clock
        acting_delay = 0 if st.realtime else compute_delay + round_trip
        state_every = max(1, int(round(1.0 / (st.state_rate * dt))))
        latency = sc.steps(sc.state_latency)  # the state sensors' delay (StateSensors.delay_steps)

        n, t = 0, 0.0
        setpoints: collections.deque[tuple[int, _Command]] = collections.deque()
        flown = _Command(weight, start_attitude, None)  # level hover until the first setpoint acts
        latest = flown
        answer_key: tuple | None = None  # the content of the last setpoint taken as an answer (lockstep)
        counts = {"setpoints": 0, "ignored": 0, "missed": 0}
        offboard, t_start = False, math.nan
        clock0 = math.nan  # the vehicle's clock at t = 0 (BOOT_TIME + the wait for the first setpoint)
        begin = wall()
        state = quad.state()
        sensor.observe(state)
        prev_d = float((state.position - contact_offset * state.body_axis - car.position) @ car.normal)

        def vehicle_clock() -> float:
            return BOOT_TIME + (wall() - begin) if math.isnan(clock0) else clock0 + t

        def finish(success: bool, reason: str, impact: dict | None) -> SitlResult:
            return SitlResult(success=success, reason=reason, impact=impact, seed=self.seed, index=self.index,
                              plant=plant_name, hover_thrust=hover,
                              offboard_time=None if not offboard else float(t_start), sim_time=float(t),
                              clock_offset=None if math.isnan(clock0) else float(clock0),
                              setpoints=counts["setpoints"], ignored=counts["ignored"], missed=counts["missed"],
                              sent=link.sent, dropped_out=link.dropped_out, dropped_in=link.dropped_in,
                              realtime=st.realtime)

        def take(msgs: list[Any]) -> list[tuple[_Command, tuple]]:
            """The flyable setpoints among ``msgs`` with their content (the last kept as the fallback); TIMESYNC
            answered, commands acknowledged."""
            nonlocal latest
            out = []
            for msg in msgs:
                kind = msg.get_type()
                if kind == "TIMESYNC" and msg.tc1 == 0:
                    link.send(mav.timesync_encode(int(vehicle_clock() * 1e9), msg.ts1))
                elif kind == "COMMAND_LONG":
                    link.send(mav.command_ack_encode(msg.command, mavlink.MAV_RESULT_ACCEPTED))
                if kind != "SET_ATTITUDE_TARGET":
                    continue
                cmd = self._command(msg, latest, weight, hover, rates_ok)
                if cmd is None:
                    counts["ignored"] += 1
                    continue
                counts["setpoints"] += 1
                latest = cmd
                out.append((cmd, (int(msg.type_mask), tuple(msg.q), msg.body_roll_rate, msg.body_pitch_rate,
                                  msg.body_yaw_rate, msg.thrust)))
            return out

        def state_messages(meas: Measurement) -> list[Any]:
            return self._state(mav, meas, clock0 + max(n - latency, 0) * dt)

        def send_all(msgs: list[Any]) -> None:
            for m in msgs:
                link.send(m)

        next_heartbeat = 0.0

        def heartbeat(force: bool = False) -> None:
            nonlocal next_heartbeat
            now = vehicle_clock()
            if force or now >= next_heartbeat - CLOCK_TOLERANCE:
                link.send(self._heartbeat(mav, mavlink, offboard))
                next_heartbeat = now + 1.0

        camera.capture(n, t, car.detect)
        # -- before the first setpoint: the world waits; the vehicle streams its first measurement (run_trial's
        # controller's at t = 0: a bridge holds the yaw of the first attitude it is told)
        still = sensor.measure(t)
        next_state = -math.inf
        last_stamp = 0.0
        while True:
            now = wall()
            heartbeat()
            if now >= next_state:
                last_stamp = vehicle_clock()
                send_all(self._state(mav, still, last_stamp))
                next_state = now + sc.period
            link.pump()
            got = take(link.receive())
            if got:
                setpoints.append((acting_delay, got[-1][0]))
                answer_key = got[-1][1]
                break
            if now - begin > st.start_timeout:
                return finish(False, "no setpoints", None)
            link.wait(min(0.01, max(next_state - wall(), 0.0)))
        # the answers to start states still in flight: the last one is the period's (none is taken for period 1's)
        settle = quiet = wall()
        while wall() - quiet < SETTLE_QUIET and wall() - settle < SETTLE_MAX:
            for cmd, key in take(link.receive()):
                if key != answer_key:
                    setpoints[-1] = (acting_delay, cmd)
                    answer_key, quiet = key, wall()
            link.wait(0.005)
        # the last state streamed stands for the trial's t = 0 state: t = 0 is its stamp plus the state latency, so
        # the trial's states keep the stream's period (a bridge's compute schedule runs on); on a whole millisecond
        # (the stamps' rounding to ms does not depend on the wait)
        clock0 = math.ceil((last_stamp + latency * dt) * 1e3 - CLOCK_TOLERANCE) / 1e3
        meas = still
        last_setpoint_wall, last_setpoint_t, run_missed = wall(), 0.0, 0
        wall0 = wall()
        first = True
        while True:
            # -- a control period at t
            if not first and not st.realtime:
                meas = sensor.measure(t)
            arrived = camera.arrived(n)
            if (not offboard and t >= OFFBOARD_AFTER - CLOCK_TOLERANCE
                    and (abs(sc.speed) < sc.slow_speed or abs(car.nominal) >= sc.start_speed_fraction * abs(sc.speed))):
                offboard, t_start = True, t
                heartbeat(force=True)
            if offboard and t - t_start > sc.timeout:
                return finish(False, "timeout", None)
            heartbeat()
            for det in arrived:
                link.send(self._target(mav, mavlink, det, meas, clock0))
            if not st.realtime:
                if not first:  # (at t = 0 the answer to the start state is the period's: nothing to send)
                    take(link.receive())  # arrived while stepping: stale, the last kept as the fallback
                    batch = state_messages(meas)
                    send_all(batch)
                    link.pump()
                    answer: tuple[_Command, tuple] | None = None
                    answer_fresh = resent = False
                    start = seen = wall()
                    # the stream stopped (STOPPED_AFTER periods missed in a row): poll, fly the held setpoint
                    timeout = st.step_timeout if run_missed < STOPPED_AFTER else STOPPED_POLL
                    while True:
                        for cmd, key in take(link.receive()):
                            fresh = key != answer_key
                            if answer is None or (fresh and not answer_fresh):
                                if answer is None:
                                    seen = wall()
                                answer, answer_fresh = (cmd, key), fresh
                        now = wall()
                        if answer_fresh or (answer is not None and now - seen >= RESEND_GRACE):
                            break  # a fresh answer, or only the bridge's resend of the last one: fly it
                        if now - start >= timeout:
                            break
                        if not resent and now - start >= 0.5 * timeout:
                            send_all(batch)
                            resent = True
                        link.wait(min(0.005, timeout - (now - start)))
                    if answer is not None:
                        setpoints.append((n + acting_delay, answer[0]))
                        answer_key = answer[1]
                        last_setpoint_wall, last_setpoint_t, run_missed = wall(), t, 0
                    else:
                        counts["missed"] += 1
                        run_missed += 1
                        setpoints.append((n + acting_delay, latest))
                        if (wall() - last_setpoint_wall > st.link_timeout
                                or t - last_setpoint_t > st.offboard_loss + CLOCK_TOLERANCE):
                            return finish(False, "setpoint stream lost", None)
            first = False
            car.redraw()
            for _ in range(substeps):
                while setpoints and setpoints[0][0] <= n:
                    flown = setpoints.popleft()[1]
                if rates_ok and flown.mode != getattr(quad, "mode", flown.mode):
                    quad.mode = flown.mode  # type: ignore[attr-defined]  # PX4 follows the setpoint's kind
                car.advance(dt)
                quad.step(flown.thrust, flown.attitude, dt, wind(t), body_rate=flown.body_rate)
                t += dt
                n += 1
                state = quad.state()
                sensor.observe(state)
                camera.capture(n, t, car.detect)
                verdict, prev_d = judge_step(state, car, prev_d, contact_offset=contact_offset, ground=ground,
                                             inclination=sc.inclination, surface_extent=sc.surface_extent,
                                             time=t - t_start)
                if verdict is not None:
                    return finish(verdict.success, verdict.reason, verdict.impact)
                if st.realtime:
                    ahead = wall0 + t - wall()
                    if ahead > 0.0:
                        time.sleep(ahead)
                    got = take(link.receive())
                    for cmd, _ in got:
                        setpoints.append((n, cmd))
                    if got:
                        last_setpoint_wall, last_setpoint_t = wall(), t
                    elif (wall() - last_setpoint_wall > st.link_timeout
                          or t - last_setpoint_t > st.offboard_loss + CLOCK_TOLERANCE):
                        return finish(False, "setpoint stream lost", None)
                    if n % state_every == 0:
                        meas = sensor.measure(t)
                        send_all(state_messages(meas))
                link.pump()


def serve(url: str, scenario: Scenario | None = None, seed: int = 0, index: int = 0,
          library: Library | str | None = None, plant: str = "px4", settings: SitlSettings | None = None,
          config: SimConfig | None = None) -> SitlResult:
    """Open ``url`` (:func:`open_link`) and serve trial ``(seed, index)`` on it (:meth:`SitlVehicle.run`).

    ``scenario`` defaults to ``config``'s (the paper's without either).
    """
    cfg = config if config is not None else SimConfig(scenario if scenario is not None else Scenario())
    sc = scenario if scenario is not None else cfg.scenario
    vehicle = SitlVehicle(sc, seed, index, library=library, plant=plant, settings=settings, config=cfg)
    conn = open_link(url, vehicle.settings)
    try:
        return vehicle.run(conn)
    finally:
        conn.close()
