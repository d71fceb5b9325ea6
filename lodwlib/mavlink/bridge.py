"""``lodw fly``: the MAVLink offboard bridge between a PX4 vehicle and :class:`~lodwlib.PerchingController`.

The bridge is a driver of the controller, as :func:`lodwlib.sim.trial.run_trial` is: it holds no
control logic of its own (``rate_mode`` asks the controller for body rates,
``ControllerSettings.output = "rate"``: its own attitude loop closed at the control rate).  One thread, one loop, every
wait bounded (``select`` with a timeout, never a blocking read):

* **connect**: open the link (``mavutil.mavlink_connection``), wait at most ``connect_timeout``
  for the vehicle's first HEARTBEAT (``target_system``; an autopilot other than PX4 is refused)
  and its first state (LOCAL_POSITION_NED -- or LOCAL_POSITION_NED_COV, whose acceleration the
  controller then gets instead of differencing the velocity, or ODOMETRY until either arrives --
  and ATTITUDE_QUATERNION), then up to ``sync_time`` more for TIMESYNC round trips, and build the
  controller with the delays it will see (below);
* **run**: on each new state (at most one per control period of the vehicle's clock on average,
  :data:`COMPUTE_SLACK`) one :meth:`~lodwlib.PerchingController.update` with the detections that arrived
  (LANDING_TARGET), and its setpoint sent as SET_ATTITUDE_TARGET; when no new state comes for a
  control period (local clock), the last setpoint is sent again, re-stamped.  HEARTBEAT
  (MAV_TYPE_ONBOARD_CONTROLLER) at 1 Hz, TIMESYNC requests at 2 Hz (and the vehicle's answered).
  The perch is engaged ``engage_after`` seconds (vehicle clock) after the vehicle first reports
  armed and OFFBOARD; before that the controller FOLLOWs the surface (a level hover until the
  first detection).  The bridge never arms or switches modes unless asked (``arm``, ``offboard``).
* **failsafe** (exit 3): the vehicle state or the detections stale for more than
  ``stale_timeout`` (local clock: no new message for that long while the bridge listens: the time
  a control cycle spends computing is not counted), a NaN or an invalid quaternion
  in them, the controller's ABORT, the vehicle leaving OFFBOARD or disarming during the perch,
  its clock going back (a reboot), or ``duration`` reached: a level climb setpoint
  (``climb_accel`` above hover) for ``climb_time``, then the stream stops, so that PX4's
  offboard-loss failsafe (COM_OF_LOSS_T, COM_OBL_RC_ACT) takes over.  A KeyboardInterrupt
  (Ctrl-C) does the same with exit 130.
* **done** (exit 0): once the controller is DONE (contact sensed, or its grace time past the
  predicted contact) the DONE setpoint (level, hover thrust) is streamed for ``done_hold``
  seconds (failsafe checks off: the perch is over), then the stream stops and PX4's
  offboard-loss action takes over.

Clocks (:mod:`lodwlib.mavlink.clock`): the controller runs on the **vehicle's clock**: a state
is handed over at ``t = stamp + state_latency`` (the controller then takes it as measured at its
stamp) and detections keep their capture stamps (LANDING_TARGET's ``time_usec``; a Unix-epoch
stamp, or none, is mapped through the local clock).  Only the local clock's *duration* checks
(connect, staleness, resends, heartbeats, ``duration``) read the local clock; the controller
never does, so it also works against a vehicle whose clock does not run at the wall clock's rate
(a lockstep simulation).  The delays it is told are fixed when it is built: ``state_latency``
(default: the median age of the states received while connecting, as the clock mapping measures
it, plus ``link_delay`` when there was no TIMESYNC round trip, whose one-way delay the arrival
mapping cannot see) and ``actuation_delay`` (default: ``compute_delay`` plus the uplink: half
the least TIMESYNC round trip, else ``link_delay``); both assume the vehicle clock runs at the
local clock's rate (:attr:`FlyResult.clock_rate` reports the measured rate; give the delays
explicitly against a lockstep simulation).

Everything the vehicle sends is parsed with ``robust_parsing`` (garbage becomes BAD_DATA and is
counted; on UDP each datagram is parsed on its own, :func:`lodwlib.mavlink.link.read_messages`, so
garbage cannot swallow the datagrams behind it), messages of other system ids are counted and
ignored, and a failing read is counted: none raises.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import io
import logging
import math
import re
import socket
import statistics
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from .._validation import as_finite_float, as_positive_float
from ..attitude import attitude_from_thrust, quaternion_to_matrix, yaw_of
from ..config import SettingsBase
from ..constants import GRAVITY
from ..controller import ControllerSettings, PerchingController, Setpoint, Stage
from ..errors import InvalidInputError, LodwError
from ..estimator import Detection, EstimatorSettings, SurfaceEstimator
from ..library import Library
from ..planner import PlannerSettings
from .clock import ClockSettings, VehicleClock
from .frames import (
    body_flu_to_frd,
    body_frd_to_flu,
    landing_target_normal,
    ned_to_enu,
    quaternion_enu_to_ned,
    quaternion_ned_to_enu,
)
from .link import read_messages

__all__ = [
    "ATTITUDE_MODE_MASK", "COMPUTE_SLACK", "EXIT_FAILSAFE", "EXIT_INTERRUPTED", "EXIT_OK", "Bridge", "FlyResult",
    "FlySettings", "RATE_MODE_MASK", "check_url", "fly", "is_armed", "is_offboard", "normalised_thrust",
    "write_fly_log",
]

log = logging.getLogger(__name__)

#: Exit codes: the perch done; a failsafe (or a vehicle that never answered, or was refused); Ctrl-C.
EXIT_OK, EXIT_FAILSAFE, EXIT_INTERRUPTED = 0, 3, 130
#: SET_ATTITUDE_TARGET.type_mask in attitude mode: the three body-rate ignore bits (0, 1, 2) set, so
#: PX4 reads q and the thrust; bits 5-7 (thrust-body, throttle-ignore, attitude-ignore) clear.  The
#: yaw rate is ignored too: the controller holds the yaw, which q carries.
ATTITUDE_MODE_MASK: int = 0b0000_0111
#: SET_ATTITUDE_TARGET.type_mask in rate mode: the attitude-ignore bit (7) set, body rates and thrust read.
RATE_MODE_MASK: int = 0b1000_0000
#: The compute schedule (vehicle clock) has a slot every control period; the first new state at most this
#: fraction of a period before its slot is computed on (and none sooner than half a period after the last),
#: so a 50 Hz state stream is computed on at 30 Hz on average; after a gap the schedule restarts.
COMPUTE_SLACK: float = 0.25
#: LANDING_TARGET.time_usec above this (us; ~31.7 years of uptime) is Unix epoch time, not time since boot.
EPOCH_USEC: int = 10**15
#: At most this many messages are read per loop iteration (the loop stays bounded under a flood).
MAX_MESSAGES_PER_POLL: int = 2000
#: A quaternion whose norm is further than this from 1 is invalid.
QUATERNION_TOL: float = 0.1
#: TIMESYNC requests are sent this often once flying (s; ten a second while connecting).
TIMESYNC_PERIOD: float = 0.5
#: Longest single wait of the loop (s).
MAX_WAIT: float = 0.02

# MAVLink numbers (common.xml), checked against pymavlink's definitions by the tests
MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER = 6, 18
MAV_AUTOPILOT_PX4, MAV_AUTOPILOT_INVALID = 12, 8
MAV_MODE_FLAG_SAFETY_ARMED, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 128, 1
MAV_STATE_ACTIVE = 4
MAV_FRAME_LOCAL_NED, MAV_FRAME_BODY_FRD = 1, 12
MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_SET_MODE = 400, 176
MAV_RESULT_ACCEPTED, MAV_RESULT_IN_PROGRESS = 0, 5
MAV_COMP_ID_ONBOARD_COMPUTER = 191
#: PX4's main mode OFFBOARD (``custom_mode >> 16 & 0xFF``).
PX4_CUSTOM_MAIN_MODE_OFFBOARD: int = 6

_URL = re.compile(r"^(udpin|udpout|udp|udpbcast|tcp|tcpin):([^:\s]+):(\d{1,5})$")
_SERIAL = re.compile(r"^(/dev/[^\s,:]+|COM\d+)([,:](\d+))?$")


def check_url(url: str) -> str:
    """``url`` if it is a connection lodw fly opens: ``udpin|udpout|udp|udpbcast|tcp|tcpin:HOST:PORT`` or a
    serial device (``/dev/...`` or ``COMn``, optionally ``,BAUD``); :class:`InvalidInputError` otherwise.

    pymavlink opens more (log files, executables): the bridge refuses them.
    """
    if not isinstance(url, str):
        raise InvalidInputError(f"connect must be a URL string, got {url!r}")
    m = _URL.match(url)
    if m is not None:
        port = int(m.group(3))
        if not 1 <= port <= 65535:
            raise InvalidInputError(f"connect: port must be in [1, 65535], got {port} in {url!r}")
        return url
    if _SERIAL.match(url):
        return url
    raise InvalidInputError(f"connect: unsupported URL {url!r}: give udpin:HOST:PORT, udpout:HOST:PORT, "
                            "tcp:HOST:PORT, tcpin:HOST:PORT or a serial device (/dev/ttyUSB0,921600)")


def is_armed(base_mode: int) -> bool:
    """HEARTBEAT.base_mode has MAV_MODE_FLAG_SAFETY_ARMED."""
    return bool(int(base_mode) & MAV_MODE_FLAG_SAFETY_ARMED)


def is_offboard(base_mode: int, custom_mode: int) -> bool:
    """PX4 in OFFBOARD: MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and main mode ``(custom_mode >> 16) & 0xFF == 6``."""
    return bool(int(base_mode) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) and \
        (int(custom_mode) >> 16) & 0xFF == PX4_CUSTOM_MAIN_MODE_OFFBOARD


def normalised_thrust(thrust: float, mass: float, hover_thrust: float) -> float:
    """PX4's normalised thrust ``u = clip(f / (m g) * hover_thrust, 0, 1)`` of a thrust ``f`` (N).

    ``hover_thrust`` is MPC_THR_HOVER's meaning: the normalised thrust that holds the weight (PX4
    linearises the rotors' thrust curve with THR_MDL_FAC, so ``u`` is proportional to thrust).
    """
    u = float(thrust) / (float(mass) * GRAVITY) * float(hover_thrust)
    return min(max(u, 0.0), 1.0) if math.isfinite(u) else math.nan


def _opt_float(value: Any, name: str, lo: float, hi: float) -> float | None:
    return None if value is None else as_finite_float(value, name, lo, hi)


def _int(value: Any, name: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not lo <= int(value) <= hi:
        raise InvalidInputError(f"{name} must be an integer in [{lo}, {hi}], got {value!r}")
    return int(value)


@dataclass(frozen=True)
class FlySettings(SettingsBase):
    """What :func:`fly` needs (SI units; the CLI's options).

    Parameters
    ----------
    connect : str
        The link (:func:`check_url`), e.g. ``udpin:127.0.0.1:14540``.
    mass : kg
        Vehicle mass.
    hover_thrust : -
        PX4's MPC_THR_HOVER: the normalised thrust that holds the weight, in (0, 1).
    library : str, optional
        LODW library file (default: the shipped one).
    method : str
        The controller's method (:data:`lodwlib.controller.CONTROLLER_METHODS`).
    engage_after : s
        The perch starts this long (vehicle clock) after the vehicle first reports armed and OFFBOARD.
    connect_timeout : s
        Longest wait for the vehicle's first HEARTBEAT and state (and for its first detection after them).
    duration : s
        Longest run in all (then the failsafe).
    target_system : -
        The vehicle's MAVLink system id (messages of other systems are ignored).
    rate_mode : bool
        Send body rates and thrust (attitude ignored) instead of attitude and thrust.
    rate : Hz
        Control rate (>= 30: the stream PX4 needs, and the controller's period).
    stale_timeout : s
        Failsafe when no new state or detection has arrived for this long.
    climb_time, climb_accel : s, m/s^2
        The failsafe's level climb: how long it is streamed, and its acceleration above hover.
    done_hold : s
        How long the DONE setpoint is streamed after the perch before the bridge stops (exit 0).
    arm, offboard : bool
        Arm the vehicle (MAV_CMD_COMPONENT_ARM_DISARM) / switch it to OFFBOARD (MAV_CMD_DO_SET_MODE,
        param1 = 1, param2 = 6, after ``offboard_after`` s of streaming), repeated each second until it reports so.
    source_system, source_component : -
        The bridge's own ids (default: a companion computer of vehicle 1, MAV_COMP_ID_ONBOARD_COMPUTER).
    state_latency, actuation_delay : s, optional
        The delays the controller is told (``None``: measured while connecting, see the module docstring).
    link_delay : s
        One-way link delay assumed when no TIMESYNC round trip measures it.
    compute_delay : s
        Computation allowance in the default ``actuation_delay``.
    sync_time : s
        After the first state, wait up to this long for TIMESYNC round trips (and state samples) before
        building the controller.
    time_budget : s, optional
        The planner's FindTime budget (``None``: unbounded and deterministic, as ``lodw sim``).
    offboard_after : s
        ``offboard``: setpoints are streamed this long before the mode switch is asked for.
    """

    connect: str
    mass: float
    hover_thrust: float = 0.5
    library: str | None = None
    method: str = "ow+tr"
    engage_after: float = 2.0
    connect_timeout: float = 10.0
    duration: float = 120.0
    target_system: int = 1
    rate_mode: bool = False
    rate: float = 30.0
    stale_timeout: float = 0.3
    climb_time: float = 1.0
    climb_accel: float = 2.0
    done_hold: float = 1.0
    arm: bool = False
    offboard: bool = False
    source_system: int = 1
    source_component: int = MAV_COMP_ID_ONBOARD_COMPUTER
    state_latency: float | None = None
    actuation_delay: float | None = None
    link_delay: float = 0.002
    compute_delay: float = 0.01
    sync_time: float = 0.5
    time_budget: float | None = 0.02
    offboard_after: float = 1.0

    _table: ClassVar[str] = "fly"

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "connect", check_url(self.connect))
        s(self, "mass", as_positive_float(self.mass, "mass", 1e4))
        s(self, "hover_thrust", as_positive_float(self.hover_thrust, "hover_thrust", 1.0))
        if self.hover_thrust >= 1.0:
            raise InvalidInputError(f"hover_thrust must be in (0, 1), got {self.hover_thrust:g}")
        if self.library is not None and not isinstance(self.library, str):
            raise InvalidInputError(f"library must be a path, got {self.library!r}")
        if not isinstance(self.method, str):
            raise InvalidInputError(f"method must be a string, got {self.method!r}")
        s(self, "engage_after", as_finite_float(self.engage_after, "engage_after", 0.0, 1e6))
        for name, hi in (("connect_timeout", 1e6), ("duration", 1e7), ("stale_timeout", 100.0),
                         ("climb_time", 100.0)):
            s(self, name, as_positive_float(getattr(self, name), name, hi))
        s(self, "rate", as_finite_float(self.rate, "rate", 30.0, 1000.0))
        for name, hi in (("climb_accel", 10.0), ("done_hold", 100.0), ("link_delay", 1.0), ("compute_delay", 1.0),
                         ("sync_time", 100.0), ("offboard_after", 100.0)):
            s(self, name, as_finite_float(getattr(self, name), name, 0.0, hi))
        s(self, "state_latency", _opt_float(self.state_latency, "state_latency", 0.0, 1.0))
        s(self, "actuation_delay", _opt_float(self.actuation_delay, "actuation_delay", 0.0, 1.0))
        if self.time_budget is not None:
            s(self, "time_budget", as_positive_float(self.time_budget, "time_budget", 10.0))
        s(self, "target_system", _int(self.target_system, "target_system", 1, 255))
        s(self, "source_system", _int(self.source_system, "source_system", 1, 255))
        s(self, "source_component", _int(self.source_component, "source_component", 1, 255))
        for name in ("rate_mode", "arm", "offboard"):
            if not isinstance(getattr(self, name), bool):
                raise InvalidInputError(f"{name} must be a bool, got {getattr(self, name)!r}")

    @property
    def period(self) -> float:
        """The control period (s)."""
        return 1.0 / self.rate


@dataclass
class FlyResult:
    """What :func:`fly` did.

    Attributes
    ----------
    exit_code : int
        :data:`EXIT_OK` (done), :data:`EXIT_FAILSAFE`, :data:`EXIT_INTERRUPTED`.
    reason : str
        One line: why it ended.
    stage : str
        The controller's last stage (``""`` if it never ran).
    engaged : bool
        Whether the perch was engaged.
    samples : dict
        The control-rate log (one row per computed setpoint, see :func:`write_fly_log`).
    counts : dict
        Messages sent and received by kind, ignored (other systems, bad data, read errors).
    clock : dict
        The clock mapping at the end: ``source``, ``offset`` (s), ``rate``, ``min_rtt`` (s), ``jumps``.
    delays : dict
        ``state_latency`` and ``actuation_delay`` (s) the controller was told.
    """

    exit_code: int
    reason: str
    stage: str = ""
    engaged: bool = False
    samples: dict[str, Any] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    clock: dict[str, Any] = field(default_factory=dict)
    delays: dict[str, float] = field(default_factory=dict)

    @property
    def clock_rate(self) -> float:
        """The vehicle clock's measured rate relative to the local one."""
        return float(self.clock.get("rate", math.nan))


class _Stop(Exception):
    """Internal: end of the run with an exit code and a reason."""

    def __init__(self, code: int, reason: str, climb: bool = True) -> None:
        super().__init__(reason)
        self.code, self.reason, self.climb = code, reason, climb


@dataclass
class _State:
    stamp: float
    position: np.ndarray  # ENU
    velocity: np.ndarray  # ENU
    acceleration: np.ndarray | None = None  # ENU (LOCAL_POSITION_NED_COV only)


class Bridge:
    """One ``lodw fly`` run (see the module docstring); :meth:`run` once.

    Parameters
    ----------
    settings : FlySettings
    library : Library, optional
        Default: ``Library.open(settings.library)``.
    controller_settings : ControllerSettings, optional
        The controller's parameters; its ``state_latency`` and ``actuation_delay`` are replaced by
        the bridge's (:class:`FlySettings`).
    planner_settings : PlannerSettings, optional
        Default: ``PlannerSettings(time_budget=settings.time_budget)``.
    estimator_settings : EstimatorSettings, optional
        The surface estimator's (default: :class:`~lodwlib.estimator.EstimatorSettings`'s defaults).
    clock_settings : ClockSettings, optional
    controller_factory : callable, optional
        ``(ControllerSettings) -> controller``: builds the controller once the delays are known (the settings
        carry them); anything with :class:`~lodwlib.PerchingController`'s ``update``, ``engage``,
        ``estimator``, ``limits`` and ``stage``.  Default: a :class:`~lodwlib.PerchingController` of the
        settings' mass, method and rate on ``library``.
    clock : callable
        The local monotonic clock (s).
    connection : object, optional
        An open pymavlink connection (default: opened from ``settings.connect``).
    """

    def __init__(self, settings: FlySettings, *, library: Library | None = None,
                 controller_settings: ControllerSettings | None = None,
                 planner_settings: PlannerSettings | None = None,
                 estimator_settings: EstimatorSettings | None = None, clock_settings: ClockSettings | None = None,
                 controller_factory: Callable[[ControllerSettings], Any] | None = None,
                 clock: Callable[[], float] = time.monotonic, connection: Any = None) -> None:
        if not isinstance(settings, FlySettings):
            raise InvalidInputError(f"settings must be a FlySettings, got {type(settings).__name__}")
        self.settings = settings
        self.library = library if library is not None else Library.open(settings.library)
        self.controller_settings = controller_settings if controller_settings is not None else ControllerSettings()
        self.planner_settings = planner_settings if planner_settings is not None else \
            PlannerSettings(time_budget=settings.time_budget)
        self.estimator_settings = estimator_settings
        self.controller_factory = controller_factory if controller_factory is not None else self._default_controller
        self.vclock = VehicleClock(clock_settings)
        self.detection_clock = VehicleClock(clock_settings)  # for epoch-stamped LANDING_TARGETs
        self._now = clock
        self.conn = connection
        self.controller: Any = None
        self.counts: collections.Counter[str] = collections.Counter()
        self._warned: set[str] = set()
        self._reset_state()

    # ------------------------------------------------------------------ state
    def _reset_state(self) -> None:
        self._t0 = math.nan
        self._heartbeat = False
        self._autopilot_component = 1
        self._armed = self._offboard = False
        self._refused = ""
        self._lpn_seen = False
        self._cov_seen = False
        self._position: _State | None = None
        self._attitude: np.ndarray | None = None  # xyzw FLU -> ENU
        self._attitude_stamp = math.nan
        self._body_rate: np.ndarray | None = None
        self._new_state = False
        self._last_state_stamp = -math.inf
        self._last_state_arrival = math.nan
        self._state_arrivals: list[tuple[float, float]] = []  # (stamp, arrival) while connecting
        self._detections: list[Detection] = []
        self._last_detection_arrival = math.nan
        self._bad = ""  # a failsafe reason found by a handler
        self._timesync_pending: collections.OrderedDict[int, float] = collections.OrderedDict()
        self._engage_at = math.nan  # vehicle clock
        self._engaged = False
        self._done_since = math.nan
        self._next_compute = -math.inf  # vehicle clock: the next compute slot
        self._last_compute_stamp = -math.inf
        self._last_sent: tuple[int, list[float], list[float], float, np.ndarray] | None = None
        self._last_sp: Setpoint | None = None
        self._last_send = -math.inf
        self._last_heartbeat_sent = -math.inf
        self._last_timesync_sent = -math.inf
        self._last_command = -math.inf
        self._stream_since = math.nan
        self._boot_ms = -1
        self._state_latency = 0.0
        self._actuation_delay = 0.0
        self._rows: dict[str, list[Any]] = collections.defaultdict(list)

    def now(self) -> float:
        """Local time since the start of :meth:`run` (s)."""
        return self._now() - self._t0

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            log.warning("%s", text)

    # ------------------------------------------------------------------ run
    def run(self) -> FlyResult:
        """Connect, fly, fail safe: never raises for anything the link or the vehicle does.

        Raises
        ------
        InvalidInputError, LodwError
            The connection cannot be opened (a bad URL, host or device): nothing was sent.
        """
        self._reset_state()
        self._t0 = self._now()
        try:
            if self.conn is None:
                self.conn = _open(self.settings, self._now, self._t0)
            self._connect()
            self._build_controller()
            self._loop()
        except _Stop as stop:
            return self._finish(stop)
        except KeyboardInterrupt:
            return self._finish(_Stop(EXIT_INTERRUPTED, "interrupted (Ctrl-C)",
                                      climb=self.controller is not None))
        except Exception as exc:  # noqa: BLE001 - a bug of the bridge's own still ends in the failsafe
            if isinstance(exc, LodwError) and self.controller is None:
                raise  # bad input found before anything was streamed (exit 2)
            log.debug("internal error", exc_info=True)
            return self._finish(_Stop(EXIT_FAILSAFE, f"internal error: {type(exc).__name__}: {exc}",
                                      climb=self.controller is not None))
        finally:
            if self.conn is not None:
                try:
                    self.conn.close()
                except Exception:  # noqa: BLE001 - closing a dead link must not raise
                    pass
        raise AssertionError("unreachable")  # pragma: no cover

    def _finish(self, stop: _Stop) -> FlyResult:
        interrupted = stop.code == EXIT_INTERRUPTED
        if stop.climb:
            try:
                self._climb(stop.reason)
            except KeyboardInterrupt:  # a second Ctrl-C: stop the climb at once
                interrupted = True
            except Exception as exc:  # noqa: BLE001 - the climb is best effort on a dying link
                self.counts["climb_errors"] += 1
                log.debug("climb failed: %s", exc)
        code = EXIT_INTERRUPTED if interrupted else stop.code
        c = self.controller
        now = self.now()
        clock = {"source": self.vclock.source(now), "offset": self.vclock.offset(now), "rate": self.vclock.rate(),
                 "min_rtt": self.vclock.min_rtt, "jumps": self.vclock.arrivals.jumps + self.vclock.round_trips.jumps}
        samples = {k: np.asarray(v) for k, v in self._rows.items()}
        return FlyResult(exit_code=code, reason=stop.reason, stage=str(c.stage) if c is not None else "",
                         engaged=self._engaged, samples=samples, counts=dict(self.counts), clock=clock,
                         delays={"state_latency": self._state_latency, "actuation_delay": self._actuation_delay})

    # ------------------------------------------------------------------ connect
    def _connect(self) -> None:
        st = self.settings
        first_state = math.nan
        while True:
            now = self.now()
            self._poll()
            if self._refused:
                raise _Stop(EXIT_FAILSAFE, self._refused, climb=False)
            if self._bad:
                raise _Stop(EXIT_FAILSAFE, self._bad, climb=False)
            have_state = self._position is not None and self._attitude is not None
            if self._heartbeat and have_state:
                if math.isnan(first_state):
                    first_state = now
                synced = self.vclock.round_trips.samples >= 3
                if synced or now - first_state >= st.sync_time or now >= st.connect_timeout:
                    return
            elif now >= st.connect_timeout:
                raise _Stop(EXIT_FAILSAFE, self._timeout_reason(), climb=False)
            self._housekeeping(now, streaming=False)
            self._wait(0.01)

    def _timeout_reason(self) -> str:
        st = self.settings
        within = f"within {st.connect_timeout:g} s (--connect-timeout)"
        others = sorted(int(k.split()[-1]) for k in self.counts if k.startswith("system "))
        heard = ""
        if others:
            heard = f"; heard system{'s' if len(others) > 1 else ''} {', '.join(map(str, others[:5]))} " \
                    "(--target-system?)"
        elif self.counts.get("bad_data"):
            heard = f"; {self.counts['bad_data']} unparsable packets"
        if not self._heartbeat:
            return f"no HEARTBEAT from system {st.target_system} {within}{heard}"
        missing = [name for name, ok in (("LOCAL_POSITION_NED (or ODOMETRY)", self._position is not None),
                                         ("ATTITUDE_QUATERNION", self._attitude is not None)) if not ok]
        return f"no {' and '.join(missing)} from system {st.target_system} {within}"

    def _default_controller(self, cs: ControllerSettings) -> PerchingController:
        st = self.settings
        return PerchingController(st.mass, library=self.library, method=st.method, control_period=st.period,
                                  settings=cs, planner_settings=self.planner_settings,
                                  estimator=SurfaceEstimator(settings=self.estimator_settings))

    def _build_controller(self) -> None:
        st = self.settings
        now = self.now()
        rtt = self.vclock.source(now) == "timesync"
        ages = [arrival - self.vclock.to_local(stamp, now) for stamp, arrival in self._state_arrivals]
        measured = max(0.0, statistics.median(ages)) if ages else 0.0
        self._state_latency = st.state_latency if st.state_latency is not None else \
            min(1.0, measured + (0.0 if rtt else st.link_delay))
        uplink = self.vclock.link_delay if rtt else st.link_delay
        self._actuation_delay = st.actuation_delay if st.actuation_delay is not None else \
            min(1.0, st.compute_delay + uplink)
        cs = dataclasses.replace(self.controller_settings, state_latency=self._state_latency,
                                 actuation_delay=self._actuation_delay,
                                 output="rate" if st.rate_mode else "attitude")
        self.controller = self.controller_factory(cs)
        ttw = self.controller.limits.thrust_to_weight
        if ttw > 1.0 / st.hover_thrust + 1e-9:
            log.warning("the vehicle's thrust-to-weight %g exceeds 1/hover-thrust = %g: thrust above %g m g "
                        "is clipped to a normalised 1", ttw, 1.0 / st.hover_thrust, 1.0 / st.hover_thrust)
        self._state_arrivals = []

    # ------------------------------------------------------------------ run loop
    def _loop(self) -> None:
        st = self.settings
        period = st.period
        self._stream_since = self.now()
        while True:
            now = self.now()
            self._poll()
            now = self.now()
            done = math.isfinite(self._done_since)
            if done and now - self._done_since >= st.done_hold:
                raise _Stop(EXIT_OK, self._last_sp.reason if self._last_sp is not None else "done", climb=False)
            if not done:
                self._check(now)
            if self._new_state and self._due(self._position.stamp if self._position is not None else math.nan):
                self._compute(now)
            elif now - self._last_send >= period and self._last_sent is not None:
                self._send_setpoint(now, resend=True)
            self._housekeeping(now, streaming=True)
            self._wait(max(0.0, min(self._last_send + period - self.now(), MAX_WAIT)))

    def _due(self, stamp: float) -> bool:
        """Whether a state stamped ``stamp`` is computed on (the schedule on the vehicle clock, see
        :data:`COMPUTE_SLACK`); advances the schedule if so."""
        period = self.settings.period
        slot = self._next_compute
        if not (stamp >= slot - COMPUTE_SLACK * period and stamp - self._last_compute_stamp >= 0.5 * period):
            return False
        self._next_compute = slot + period if stamp - slot < period else stamp + period
        self._last_compute_stamp = stamp
        return True

    def _check(self, now: float) -> None:
        st = self.settings
        if self._refused:
            raise _Stop(EXIT_FAILSAFE, self._refused)
        if self._bad:
            raise _Stop(EXIT_FAILSAFE, self._bad)
        if now >= st.duration:
            raise _Stop(EXIT_FAILSAFE, f"--duration {st.duration:g} s reached before the perch was done")
        age = now - self._last_state_arrival
        if age > st.stale_timeout:
            raise _Stop(EXIT_FAILSAFE, f"vehicle state stale: no new LOCAL_POSITION_NED for {age:.2f} s "
                                       f"(--stale-timeout {st.stale_timeout:g} s)")
        if self._attitude is not None and self._position is not None and \
                self._position.stamp - self._attitude_stamp > st.stale_timeout:
            raise _Stop(EXIT_FAILSAFE, f"vehicle attitude stale: ATTITUDE_QUATERNION "
                                       f"{self._position.stamp - self._attitude_stamp:.2f} s older than the position")
        if math.isnan(self._last_detection_arrival):
            if now >= st.connect_timeout:
                raise _Stop(EXIT_FAILSAFE, f"no LANDING_TARGET (MAV_FRAME_LOCAL_NED, position_valid = 1) from "
                                           f"system {st.target_system} within {st.connect_timeout:g} s "
                                           "(--connect-timeout)")
        else:
            age = now - self._last_detection_arrival
            if age > st.stale_timeout:
                raise _Stop(EXIT_FAILSAFE, f"detections stale: no new LANDING_TARGET for {age:.2f} s "
                                           f"(--stale-timeout {st.stale_timeout:g} s)")
        if self._engaged and not (self._armed and self._offboard):
            raise _Stop(EXIT_FAILSAFE, "the vehicle left OFFBOARD or disarmed during the perch")

    def _compute(self, now: float) -> None:
        c = self.controller
        assert c is not None and self._position is not None and self._attitude is not None
        s = self._position
        self._new_state = False
        t = s.stamp + self._state_latency
        if not self._engaged and math.isfinite(self._engage_at) and s.stamp >= self._engage_at:
            c.engage(t)
            self._engaged = True
        dets, self._detections = self._detections, []
        for early in dets[:-1]:
            c.estimator.update(early)
        sp = c.update(t, s.position, s.velocity, self._attitude, dets[-1] if dets else None,
                      body_rate=self._body_rate, acceleration=s.acceleration)
        busy = self.now() - now
        # the time spent computing, not listening, does not count towards staleness (a lockstep vehicle
        # sends its next state only once it has the setpoint); a cycle that long is a warning of its own
        self._last_state_arrival += busy
        self._last_detection_arrival += busy
        if busy > self.settings.stale_timeout:
            self._warn_once("slow", f"a control cycle took {busy:.2f} s, longer than --stale-timeout "
                                    f"{self.settings.stale_timeout:g} s (the planner's --time-budget bounds it)")
        self._last_sp = sp
        if sp.stage == Stage.ABORT:
            raise _Stop(EXIT_FAILSAFE, f"controller {sp.reason}")
        if not (math.isfinite(sp.thrust) and np.all(np.isfinite(sp.attitude)) and np.all(np.isfinite(sp.body_rate))):
            raise _Stop(EXIT_FAILSAFE, "NaN in the controller's setpoint")
        if sp.stage == Stage.DONE and math.isnan(self._done_since):
            self._done_since = now
        self._encode(sp)
        self._send_setpoint(now, resend=False)
        lat = self.vclock.latency(s.stamp, now)
        row = self._rows
        row["t_local"].append(now)
        row["t_vehicle"].append(s.stamp)
        row["latency"].append(lat)
        row["position"].append(s.position)
        row["velocity"].append(s.velocity)
        row["acceleration"].append(s.acceleration if s.acceleration is not None else np.full(3, math.nan))
        row["attitude"].append(self._attitude)
        row["detections"].append(len(dets))
        row["detection_time"].append(dets[-1].time if dets else math.nan)
        row["stage"].append(str(sp.stage))
        row["reason"].append(sp.reason)
        row["thrust"].append(sp.thrust)
        row["setpoint_attitude"].append(sp.attitude)
        row["setpoint_body_rate"].append(sp.body_rate)
        assert self._last_sent is not None
        row["type_mask"].append(self._last_sent[0])
        row["q_ned"].append(self._last_sent[1])
        row["rate_frd"].append(self._last_sent[2])
        row["thrust_normalised"].append(self._last_sent[3])
        row["engaged"].append(self._engaged)

    def _encode(self, sp: Setpoint) -> None:
        st = self.settings
        q_ned = [float(x) for x in quaternion_enu_to_ned(sp.attitude)]
        u = normalised_thrust(sp.thrust, st.mass, st.hover_thrust)
        if st.rate_mode:  # the controller's rate command (its output="rate")
            rate = [float(x) for x in body_flu_to_frd(sp.body_rate)]
            self._last_sent = (RATE_MODE_MASK, q_ned, rate, u, np.asarray(sp.attitude, dtype=float))
        else:
            self._last_sent = (ATTITUDE_MODE_MASK, q_ned, [0.0, 0.0, 0.0], u, np.asarray(sp.attitude, dtype=float))

    def _send_setpoint(self, now: float, resend: bool) -> None:
        assert self._last_sent is not None
        mask, q, rate, u, _ = self._last_sent
        self._send_attitude_target(now, mask, q, rate, u)
        self.counts["setpoints_resent" if resend else "setpoints"] += 1

    def _send_attitude_target(self, now: float, mask: int, q: list[float], rate: list[float], u: float) -> None:
        ms = max(self._boot_ms + 1, int(now * 1000.0)) & 0xFFFFFFFF
        self._boot_ms = ms
        self._last_send = now
        self._safe_send(lambda: self.conn.mav.set_attitude_target_send(
            ms, self.settings.target_system, self._autopilot_component, mask, q, rate[0], rate[1], rate[2], u))

    def _safe_send(self, send: Callable[[], None]) -> None:
        try:
            with self._quiet():
                send()
        except Exception as exc:  # noqa: BLE001 - a send error (unreachable port) is counted, not raised
            self.counts["send_errors"] += 1
            log.debug("send failed: %s", exc)

    def _climb(self, reason: str) -> None:
        """The failsafe: a level climb setpoint (attitude mode) for ``climb_time``, then nothing."""
        st = self.settings
        yaw = yaw_of(self._attitude) if self._attitude is not None else 0.0
        q_enu, _ = attitude_from_thrust(np.array([0.0, 0.0, 1.0]), yaw)
        q = [float(x) for x in quaternion_enu_to_ned(q_enu)]
        u = normalised_thrust(st.mass * (GRAVITY + st.climb_accel), st.mass, st.hover_thrust)
        start = self.now()
        period = st.period
        while True:
            now = self.now()
            if now - start >= st.climb_time:
                return
            self._send_attitude_target(now, ATTITUDE_MODE_MASK, q, [0.0, 0.0, 0.0], u)
            self.counts["climb_setpoints"] += 1
            self._poll()  # keep the socket drained (and answer TIMESYNC)
            self._housekeeping(now, streaming=False)
            self._wait(max(0.0, min(self._last_send + period - self.now(), MAX_WAIT)))

    # ------------------------------------------------------------------ periodic sends
    def _housekeeping(self, now: float, streaming: bool) -> None:
        st = self.settings
        mav = self.conn.mav
        if now - self._last_heartbeat_sent >= 1.0:
            self._last_heartbeat_sent = now
            self._safe_send(lambda: mav.heartbeat_send(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0,
                                                       MAV_STATE_ACTIVE))
            self.counts["heartbeats"] += 1
        ts_period = 0.1 if self.controller is None else TIMESYNC_PERIOD
        if now - self._last_timesync_sent >= ts_period:
            self._last_timesync_sent = now
            ts1 = int(now * 1e9) + 1
            self._timesync_pending[ts1] = now
            while len(self._timesync_pending) > 32:
                self._timesync_pending.popitem(last=False)
            self._safe_send(lambda: mav.timesync_send(0, ts1))
            self.counts["timesync_requests"] += 1
        if streaming and (st.arm or st.offboard) and now - self._last_command >= 1.0 and \
                math.isnan(self._done_since):
            sent = False
            if st.arm and not self._armed:
                self._command(MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)
                sent = True
            if st.offboard and not self._offboard and now - self._stream_since >= st.offboard_after:
                self._command(MAV_CMD_DO_SET_MODE, float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                              float(PX4_CUSTOM_MAIN_MODE_OFFBOARD))
                sent = True
            if sent:
                self._last_command = now

    def _command(self, command: int, p1: float, p2: float) -> None:
        st = self.settings
        self._safe_send(lambda: self.conn.mav.command_long_send(st.target_system, self._autopilot_component, command,
                                                                0, p1, p2, 0.0, 0.0, 0.0, 0.0, 0.0))
        self.counts[f"command {command}"] += 1

    def _wait(self, timeout: float) -> None:
        try:
            self.conn.select(max(0.0, min(timeout, MAX_WAIT)))
        except KeyboardInterrupt:
            raise
        except Exception:  # noqa: BLE001 - a broken descriptor: sleep instead
            time.sleep(max(0.0, min(timeout, MAX_WAIT)))

    # ------------------------------------------------------------------ receive
    @contextlib.contextmanager
    def _quiet(self) -> Iterator[None]:
        """pymavlink's transports print (``EOF on TCP socket``, once per read after the peer closed): their
        output is caught, and a closed TCP link becomes a failsafe reason."""
        sink = io.StringIO()
        with contextlib.redirect_stdout(sink):
            yield
        text = sink.getvalue()
        if text:
            self.counts["transport_messages"] += 1
            if ("EOF" in text or "reset or closed" in text) and not self._bad:
                self._bad = "the vehicle closed the connection"

    def _poll(self) -> None:
        with self._quiet():
            self._read()

    def _read(self) -> None:
        read = 0
        while read < MAX_MESSAGES_PER_POLL:
            try:
                msgs = read_messages(self.conn)
            except KeyboardInterrupt:
                raise
            except Exception as exc:  # noqa: BLE001 - whatever a broken link or garbage raises
                self.counts["read_errors"] += 1
                log.debug("read failed: %s", exc)
                return
            if not msgs:
                return
            read += len(msgs)
            for msg in msgs:
                try:
                    self._handle(msg, self.now())
                except KeyboardInterrupt:
                    raise
                except _Stop:
                    raise
                except Exception as exc:  # noqa: BLE001 - a malformed message is counted, never raised
                    self.counts["bad_messages"] += 1
                    log.debug("bad message %r: %s", msg, exc)

    def _handle(self, msg: Any, now: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.counts["bad_data"] += 1
            return
        st = self.settings
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if sysid == st.source_system and compid == st.source_component:
            return  # our own, echoed
        if sysid != st.target_system:
            self.counts[f"system {sysid}"] += 1
            return
        handler = _HANDLERS.get(kind)
        if handler is not None:
            self.counts[kind] += 1
            handler(self, msg, now)

    def _on_heartbeat(self, msg: Any, now: float) -> None:
        if msg.autopilot == MAV_AUTOPILOT_INVALID or msg.type in (MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER):
            return  # not an autopilot (a camera, a GCS, another companion)
        if msg.autopilot != MAV_AUTOPILOT_PX4:
            name = _AUTOPILOTS.get(int(msg.autopilot), f"autopilot {int(msg.autopilot)}")
            self._refused = (f"system {self.settings.target_system} is {name}, not PX4: lodw fly supports "
                             "MAV_AUTOPILOT_PX4 only")
            return
        self._heartbeat = True
        self._autopilot_component = int(msg.get_srcComponent())
        self._armed = is_armed(msg.base_mode)
        self._offboard = is_offboard(msg.base_mode, msg.custom_mode)
        if self._armed and self._offboard:
            if not self._engaged and math.isnan(self._engage_at) and self._position is not None:
                self._engage_at = self._position.stamp + self.settings.engage_after
        elif not self._engaged:
            self._engage_at = math.nan  # left before the perch started: wait for the next report

    def _new_stamp(self, stamp: float, now: float, what: str) -> bool:
        """Map ``stamp``; ``False`` for an old or repeated one; a clock going back is a failsafe."""
        jumped = self.vclock.arrival(stamp, now)
        if stamp <= self._last_state_stamp:
            if jumped or stamp < self._last_state_stamp - self.vclock.settings.jump:
                self._bad = f"the vehicle's clock went back by {self._last_state_stamp - stamp:.2f} s in {what} " \
                            "(a reboot?)"
            self.counts["old_states"] += 1
            return False
        return True

    def _accept_state(self, stamp: float, p_ned: np.ndarray, v_ned: np.ndarray, now: float,
                      a_ned: np.ndarray | None = None) -> None:
        a = ned_to_enu(a_ned) if a_ned is not None and np.all(np.isfinite(a_ned)) else None
        self._position = _State(stamp, ned_to_enu(p_ned), ned_to_enu(v_ned), a)
        self._last_state_stamp = stamp
        self._last_state_arrival = now
        self._new_state = True
        if self.controller is None:
            self._state_arrivals.append((stamp, now))
        if self._armed and self._offboard and not self._engaged and math.isnan(self._engage_at):
            self._engage_at = stamp + self.settings.engage_after

    def _on_local_position_cov(self, msg: Any, now: float) -> None:
        """LOCAL_POSITION_NED_COV: the state with the estimator's acceleration (NaN: none), the state source
        once it has been seen."""
        vals = np.array([msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz], dtype=float)
        if not np.all(np.isfinite(vals)):
            self._bad = "NaN in LOCAL_POSITION_NED_COV"
            return
        stamp = msg.time_usec * 1e-6
        self._cov_seen = True
        if self._new_stamp(stamp, now, "LOCAL_POSITION_NED_COV"):
            self._accept_state(stamp, vals[:3], vals[3:], now, np.array([msg.ax, msg.ay, msg.az], dtype=float))

    def _on_local_position(self, msg: Any, now: float) -> None:
        if self._cov_seen:
            return  # LOCAL_POSITION_NED_COV is the state source once it has been seen
        vals = np.array([msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz], dtype=float)
        if not np.all(np.isfinite(vals)):
            self._bad = "NaN in LOCAL_POSITION_NED"
            return
        stamp = msg.time_boot_ms * 1e-3
        self._lpn_seen = True
        if self._new_stamp(stamp, now, "LOCAL_POSITION_NED"):
            self._accept_state(stamp, vals[:3], vals[3:], now)

    def _on_odometry(self, msg: Any, now: float) -> None:
        if self._lpn_seen or self._cov_seen:
            return  # LOCAL_POSITION_NED(_COV) is the state source once it has been seen
        if msg.frame_id != MAV_FRAME_LOCAL_NED or msg.child_frame_id not in (MAV_FRAME_BODY_FRD, MAV_FRAME_LOCAL_NED):
            self._warn_once("odometry", f"ODOMETRY ignored: frame_id {msg.frame_id}, child_frame_id "
                                        f"{msg.child_frame_id} (lodw fly reads MAV_FRAME_LOCAL_NED with a "
                                        "MAV_FRAME_BODY_FRD or MAV_FRAME_LOCAL_NED velocity)")
            return
        q = np.array(msg.q, dtype=float)
        vals = np.array([msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz], dtype=float)
        if not (np.all(np.isfinite(vals)) and np.all(np.isfinite(q))):
            self._bad = "NaN in ODOMETRY"
            return
        if abs(float(np.linalg.norm(q)) - 1.0) > QUATERNION_TOL:
            self._bad = f"invalid ODOMETRY quaternion (norm {float(np.linalg.norm(q)):.3g})"
            return
        q_enu = quaternion_ned_to_enu(q)
        v = vals[3:]
        if msg.child_frame_id == MAV_FRAME_BODY_FRD:  # body FRD velocity -> local NED
            R_ned_frd = quaternion_to_matrix(np.array([q[1], q[2], q[3], q[0]]) / np.linalg.norm(q))
            v = R_ned_frd @ v
        stamp = msg.time_usec * 1e-6
        if self._new_stamp(stamp, now, "ODOMETRY"):
            self._set_attitude(q_enu, body_frd_to_flu([msg.rollspeed, msg.pitchspeed, msg.yawspeed]), stamp)
            self._accept_state(stamp, vals[:3], v, now)

    def _set_attitude(self, q_enu: np.ndarray, rate_flu: np.ndarray, stamp: float) -> None:
        self._attitude = q_enu
        self._body_rate = rate_flu if np.all(np.isfinite(rate_flu)) else None
        self._attitude_stamp = stamp

    def _on_attitude(self, msg: Any, now: float) -> None:
        q = np.array([msg.q1, msg.q2, msg.q3, msg.q4], dtype=float)
        if not np.all(np.isfinite(q)):
            self._bad = "NaN in ATTITUDE_QUATERNION"
            return
        n = float(np.linalg.norm(q))
        if abs(n - 1.0) > QUATERNION_TOL:
            self._bad = f"invalid ATTITUDE_QUATERNION (norm {n:.3g})"
            return
        stamp = msg.time_boot_ms * 1e-3
        if stamp < self._attitude_stamp:
            return
        self._set_attitude(quaternion_ned_to_enu(q / n), body_frd_to_flu([msg.rollspeed, msg.pitchspeed,
                                                                            msg.yawspeed]), stamp)

    def _on_landing_target(self, msg: Any, now: float) -> None:
        if msg.frame != MAV_FRAME_LOCAL_NED or getattr(msg, "position_valid", 0) != 1:
            self._warn_once("landing_target", f"LANDING_TARGET ignored: frame {msg.frame}, position_valid "
                                              f"{getattr(msg, 'position_valid', 0)} (lodw fly reads "
                                              "MAV_FRAME_LOCAL_NED with position_valid = 1)")
            return
        p = np.array([msg.x, msg.y, msg.z], dtype=float)
        q = np.array(msg.q, dtype=float)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
            self._bad = "NaN in LANDING_TARGET"
            return
        if abs(float(np.linalg.norm(q)) - 1.0) > QUATERNION_TOL:
            self._warn_once("landing_target_q", f"LANDING_TARGET ignored: its q {q.tolist()} is not a unit "
                                                "quaternion (the surface's orientation is needed)")
            return
        usec = int(msg.time_usec)
        if usec >= EPOCH_USEC or usec == 0:  # not on the vehicle's boot clock: through the local clock
            if usec == 0:
                local = now
            else:
                self.detection_clock.arrival(usec * 1e-6, now)
                local = self.detection_clock.to_local(usec * 1e-6, now)
            stamp = self.vclock.to_remote(local)
        else:
            stamp = usec * 1e-6
        if not math.isfinite(stamp):
            return
        self._detections.append(Detection(stamp, ned_to_enu(p), landing_target_normal(q)))
        if len(self._detections) > 64:
            del self._detections[:-64]
        self._last_detection_arrival = now

    def _on_timesync(self, msg: Any, now: float) -> None:
        if msg.tc1 == 0:  # the vehicle's request: answer with our clock
            ts1 = int(msg.ts1)
            self._safe_send(lambda: self.conn.mav.timesync_send(int(now * 1e9) + 1, ts1))
            return
        sent = self._timesync_pending.pop(int(msg.ts1), None)
        if sent is not None:
            self.vclock.round_trip(sent, msg.tc1 * 1e-9, now)

    def _on_command_ack(self, msg: Any, now: float) -> None:
        if msg.command in (MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_SET_MODE) and \
                msg.result not in (MAV_RESULT_ACCEPTED, MAV_RESULT_IN_PROGRESS):
            what = "arming" if msg.command == MAV_CMD_COMPONENT_ARM_DISARM else "the switch to OFFBOARD"
            self._warn_once(f"ack {msg.command} {msg.result}", f"the vehicle refused {what} (MAV_RESULT {msg.result})")


_HANDLERS: dict[str, Callable[[Bridge, Any, float], None]] = {
    "HEARTBEAT": Bridge._on_heartbeat,
    "LOCAL_POSITION_NED": Bridge._on_local_position,
    "LOCAL_POSITION_NED_COV": Bridge._on_local_position_cov,
    "ODOMETRY": Bridge._on_odometry,
    "ATTITUDE_QUATERNION": Bridge._on_attitude,
    "LANDING_TARGET": Bridge._on_landing_target,
    "TIMESYNC": Bridge._on_timesync,
    "COMMAND_ACK": Bridge._on_command_ack,
}

_AUTOPILOTS = {0: "a generic autopilot (MAV_AUTOPILOT_GENERIC)", 3: "ArduPilot (MAV_AUTOPILOT_ARDUPILOTMEGA)",
               4: "OpenPilot (MAV_AUTOPILOT_OPENPILOT)"}


def _open(settings: FlySettings, clock: Callable[[], float], t0: float) -> Any:
    """The pymavlink connection of ``settings.connect`` (MAVLink 2, common dialect, robust parsing).

    A TCP connection is retried until ``connect_timeout`` (a vehicle not yet listening); other
    failures raise :class:`~lodwlib.errors.LodwError` (exit 2: nothing could be opened).
    """
    try:
        from pymavlink import mavutil
        from pymavlink.dialects.v20 import common
    except ImportError as exc:
        raise LodwError("lodw fly needs pymavlink: pip install 'lodwlib[mavlink]'") from exc
    url = settings.connect
    tcp = url.startswith("tcp:")
    last = ""
    while True:
        previous = socket.getdefaulttimeout()
        try:  # a TCP connect to a host that never answers would block for minutes: bounded by the timeout
            socket.setdefaulttimeout(max(0.1, settings.connect_timeout - (clock() - t0)))
            conn = mavutil.mavlink_connection(url, source_system=settings.source_system,
                                              source_component=settings.source_component, retries=0,
                                              autoreconnect=False)
            break
        except (ConnectionRefusedError, ConnectionResetError, TimeoutError) as exc:
            if not tcp:
                raise LodwError(f"cannot open {url!r}: {exc.strerror or exc}") from exc
            last = exc.strerror or ("no answer" if isinstance(exc, TimeoutError) else str(exc))
        except OSError as exc:
            raise LodwError(f"cannot open {url!r}: {exc.strerror or exc}") from exc
        except ImportError as exc:  # pyserial, for a serial device
            raise LodwError(f"cannot open {url!r}: serial links need pyserial (pip install pyserial)") from exc
        except Exception as exc:  # noqa: BLE001 - pymavlink raises what its transports raise
            raise LodwError(f"cannot open {url!r}: {type(exc).__name__}: {exc}") from exc
        finally:
            socket.setdefaulttimeout(previous)
        if clock() - t0 >= settings.connect_timeout:
            raise _Stop(EXIT_FAILSAFE, f"cannot connect to {url}: {last.lower()} for {settings.connect_timeout:g} s "
                                       "(--connect-timeout)", climb=False)
        time.sleep(0.2)
    # MAVLink 2 with the common dialect, whatever the process-wide dialect of mavutil is
    conn.mav = common.MAVLink(conn, srcSystem=settings.source_system, srcComponent=settings.source_component)
    conn.mav.robust_parsing = True
    conn.WIRE_PROTOCOL_VERSION = "2.0"
    conn.first_byte = False
    return conn


def fly(settings: FlySettings, **kwargs: Any) -> FlyResult:
    """One ``lodw fly`` run: ``Bridge(settings, **kwargs).run()`` (see :class:`Bridge`)."""
    return Bridge(settings, **kwargs).run()


def write_fly_log(path: str, result: FlyResult, settings: FlySettings) -> None:
    """Write ``result``'s samples (one row per computed setpoint) to an HDF5 file, atomically.

    Columns (group ``fly``): ``t_local`` (s since the start, local clock), ``t_vehicle`` (the state's
    stamp, s, vehicle clock), ``latency`` (s, the state's age when computed, as the clock mapping
    measures it), ``position``, ``velocity``, ``acceleration`` ``(n, 3)`` (ENU; the acceleration NaN
    unless LOCAL_POSITION_NED_COV carried one), ``attitude`` ``(n, 4)`` (``[x, y, z, w]``
    FLU -> ENU), ``detections`` (how many arrived for the cycle), ``detection_time`` (the last one's capture
    time, vehicle clock; NaN without one), ``stage``, ``reason``, ``thrust`` (N),
    ``setpoint_attitude`` ``(n, 4)``, ``setpoint_body_rate`` ``(n, 3)`` (FLU), and what was sent:
    ``type_mask``, ``q_ned`` ``(n, 4)`` (``[w, x, y, z]`` FRD -> NED), ``rate_frd`` ``(n, 3)``,
    ``thrust_normalised``; ``engaged``.  Root attributes: the settings, exit code, reason, clock and
    delays (JSON text).
    """
    import json

    from ..storage import write_table

    n = len(result.samples.get("t_local", ()))
    shapes = {"position": (0, 3), "velocity": (0, 3), "acceleration": (0, 3), "attitude": (0, 4),
              "setpoint_attitude": (0, 4), "setpoint_body_rate": (0, 3), "q_ned": (0, 4), "rate_frd": (0, 3)}
    cols: dict[str, np.ndarray] = {}
    for name in ("t_local", "t_vehicle", "latency", "position", "velocity", "acceleration", "attitude", "detections",
                 "detection_time", "stage",
                 "reason", "thrust", "setpoint_attitude", "setpoint_body_rate", "type_mask", "q_ned", "rate_frd",
                 "thrust_normalised", "engaged"):
        if n:
            col = result.samples[name]
            cols[name] = np.asarray(col, dtype=object) if name in ("stage", "reason") else np.asarray(col)
        else:
            dtype = object if name in ("stage", "reason") else float
            cols[name] = np.zeros(shapes.get(name, (0,)), dtype=dtype)

    def clean(d: dict[str, Any]) -> dict[str, Any]:
        return {k: (v if not isinstance(v, float) or math.isfinite(v) else None) for k, v in d.items()}

    write_table(path, cols, {
        "settings_json": json.dumps(settings.to_dict()), "exit_code": int(result.exit_code), "reason": result.reason,
        "stage": result.stage, "engaged": bool(result.engaged), "clock_json": json.dumps(clean(result.clock)),
        "delays_json": json.dumps(result.delays), "counts_json": json.dumps(result.counts)}, group="fly")
