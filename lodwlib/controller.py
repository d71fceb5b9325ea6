"""The onboard perching controller: state and detections in, thrust and attitude out.

:class:`PerchingController` is what a flight stack embeds (and what the simulator flies
through: one implementation of the loop).  Each :meth:`PerchingController.update`, at the
control rate (30 Hz by default):

1. fuses the detection, if any, into the :class:`~lodwlib.estimator.SurfaceEstimator` and
   predicts the surface at the current time;
2. updates the :class:`~lodwlib.observer.DisturbanceObserver` from the measured (or, without
   one, differenced) acceleration and the thrust it commanded itself;
3. runs its stage:

   * ``FOLLOW`` (until :meth:`engage`): hold ``follow_behind`` behind and ``follow_above`` above
     the predicted contact point, along the surface's own heading, at its velocity:
     ``a = kd (v_s + sat(kp/kd e_p, follow_max_speed) - v) - d``, the feedback part bounded in
     norm by ``follow_max_accel``, so that a distant start closes in at a bounded relative speed
     and acceleration instead of a saturated dash (near the follow point it is the plain
     ``kp e_p + kd e_v``).
   * ``APPROACH``: Algorithm 2 (:class:`~lodwlib.planner.Planner`) every cycle, from the
     measured position and velocity and the plan's acceleration, and the tracking law
     ``a_cmd = a_ref + kp (p_ref - p) + kd (v_ref - v) - d`` (``a_ref`` taken ``lead`` ahead:
     half a period, the command is held, plus ``attitude_lead``, the attitude loop's lag).
   * ``ATTITUDE`` (the planner's ``ATTITUDE_STAGE``, ``T_f < T_eps``): the thrust axis follows
     the plan's ``a + g e3`` at ``t + lead`` without position feedback; the thrust is the method's
     (:data:`THRUST_STAGES`): the plan's ``f_p`` (AT); ``f_p - m d.b3`` (AT+D: the disturbance
     estimate fed forward along the body axis); ``f_p`` plus the
     :class:`~lodwlib.regulator.ThrustRegulator`'s ``f_o``, solved in the surface's heading frame
     (where the paper's roll model holds) with the estimate held over its horizon (TR; in cycles
     where the regulator does not regulate, AT+D's thrust) or without it, the paper's model
     (TR-PAPER).
   * ``DONE`` once contact is sensed (a sudden deceleration: the measured acceleration departs
     from the commanded one by ``contact_accel``, or the caller's :meth:`contact`) or
     ``contact_grace`` past the predicted contact; until then the attitude-stage setpoint is
     kept, so a late contact still meets the surface at its attitude.  Then a level attitude at
     hover thrust: the flight stack takes over.
   * ``ABORT`` (with a reason, final) when the detections go stale, the estimate diverges, the
     vehicle state stays invalid, or no plan exists for ``no_plan_timeout`` while one is
     needed: a level attitude with ``abort_climb_accel`` of climb.

Full 3-D: the thrust axis comes from the commanded acceleration, the yaw is free (held at its
first measured value, or facing the car's direction of travel: ``yaw_mode``).  :meth:`update`
never raises (internal errors are logged and abort; ``strict=True`` re-raises them, for tests).
"""

from __future__ import annotations

import collections
import dataclasses
import enum
import logging
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ._validation import as_finite_float, as_positive_float
from .attitude import (
    attitude_error,
    attitude_from_thrust,
    body_axis,
    body_rate_feedforward,
    integrate_attitude,
    quaternion_to_matrix,
    tilt_in_plane,
    yaw_of,
)
from .config import SettingsBase, VehicleLimits
from .constants import GRAVITY
from .dynamics import heading_rotation, transition_matrix, yaw_matrix
from .errors import InvalidInputError
from .estimator import SurfaceEstimator
from .library import Library
from .observer import GRAVITY_UP, DisturbanceObserver
from .planner import Planner, PlannerSettings, PlanResult, PlanStatus, SurfacePrediction
from .regulator import RegulatorStatus, ThrustCommand, ThrustRegulator

__all__ = ["COAST_MIN_ALIGNMENT", "CONTROLLER_METHODS", "ControllerSettings", "OUTPUTS", "PAST_CONTACT",
           "PLANNER_METHODS", "PerchingController", "Setpoint",
           "Stage", "THRUST_STAGES", "split_method"]

log = logging.getLogger(__name__)

#: The planners: OW (through the LODWs) or TE (the two-end baseline).
PLANNER_METHODS = ("ow", "te")
#: The attitude-stage thrust: ``tr`` (thrust regulation, the disturbance estimate held over its
#: horizon), ``tr-paper`` (thrust regulation with the paper's model: no disturbance term), ``at``
#: (the paper's attitude tracking, ``f = f_p``), ``at+d`` (AT with the estimate as a feed-forward,
#: ``f = f_p - m d.b3``).
THRUST_STAGES = ("tr", "tr-paper", "at", "at+d")
#: Methods: a planner and a thrust stage, ``"<planner>+<stage>"`` (the paper's four first).
CONTROLLER_METHODS = ("ow+tr", "ow+at", "te+at", "te+tr", "ow+tr-paper", "ow+at+d", "te+tr-paper", "te+at+d")
#: The paper's short labels.
CONTROLLER_ALIASES = {"ow": "ow+at", "te": "te+at"}
#: What the flight stack flies (:attr:`ControllerSettings.output`).
OUTPUTS = ("attitude", "rate")
#: What the attitude stage flies after the plan's end without a contact (:attr:`ControllerSettings.past_contact`).
PAST_CONTACT = ("hold", "coast")
#: ``past_contact="coast"``: the body axis's component along the surface normal is floored at this (-) when
#: the thrust is divided by it (a vehicle turned far from the surface gets at most 1/this times the thrust).
COAST_MIN_ALIGNMENT: float = 0.5
#: A quaternion whose norm is further than this from 1 is an invalid attitude.
QUATERNION_NORM_TOL: float = 0.1
#: A setpoint counts as acting at a measurement up to this much after it (s): clock rounding.
TIME_TOL: float = 1e-9
#: Setpoints kept until they act (a bound: 8 s of setpoints at 30 Hz, far beyond any delay).
PENDING_MAX: int = 256
#: Bound on each position (m) / velocity (m/s) component a state may have.
MAX_STATE_POSITION: float = 1e6
MAX_STATE_SPEED: float = 1e3
_EY = np.array([0.0, 1.0, 0.0])


class Stage(enum.StrEnum):
    """The controller's stage (see the module docstring)."""

    FOLLOW = "follow"
    APPROACH = "approach"
    ATTITUDE = "attitude"
    DONE = "done"
    ABORT = "abort"


@dataclass(frozen=True)
class ControllerSettings(SettingsBase):
    """Parameters of :class:`PerchingController` (SI units).

    Parameters
    ----------
    follow_behind, follow_above : m
        FOLLOW holds this far behind (against the surface's direction of travel) and above the
        predicted contact point.
    follow_max_speed : m/s
        FOLLOW closes a position error at most this fast (relative to the surface).
    follow_max_accel : m/s^2
        Bound on the norm of FOLLOW's feedback acceleration.
    tracking_kp, tracking_kd : 1/s^2, 1/s
        Position-velocity tracking gains (APPROACH and FOLLOW).
    attitude_lead : s
        The plan's acceleration (APPROACH) and thrust axis (ATTITUDE) are commanded this much
        ahead, plus half a control period (the command is held over the period): the lag of the
        attitude loop behind a ramp.
    disturbance_time_constant : s
        Low-pass time constant of the disturbance observer.
    thrust_time_constant : s
        The vehicle's rotor lag, modelled by the observer between the commanded and the
        applied thrust (0: none).
    regulation_bound : -
        TR's ``f_o`` lies in ``[-b, b] m g``.
    contact_accel : m/s^2
        Contact is sensed when the measured acceleration departs this much from the commanded
        one in the attitude stage.
    contact_grace : s
        DONE this long past the predicted contact without a sensed one.
    stale_after : s
        ABORT when the estimator reports no fresh detection (or the vehicle state stays invalid)
        this long.
    no_plan_timeout : s
        ABORT when the planner has no plan this long in APPROACH (it follows meanwhile).
    abort_climb_accel : m/s^2
        Vertical acceleration of the ABORT setpoint (level attitude).
    yaw_mode : {"hold", "face"}
        ``"hold"``: the yaw of the first measured attitude; ``"face"``: body x along the
        surface's direction of travel (facing the car from behind).
    state_latency : s
        The vehicle state handed to :meth:`PerchingController.update` is this old (the flight
        controller's estimation and link delay); 0: current.
    actuation_delay : s
        A setpoint acts this long after :meth:`PerchingController.update` returns it (the
        computation and the link to the flight controller); 0: at once.  With either delay the
        controller predicts the state to the time its setpoint acts (``t + actuation_delay``)
        with the measured acceleration and plans, tracks and regulates for that time
        (:meth:`PerchingController.update`); the observer pairs each measurement with the
        thrust command that was acting when it was taken.
    output : {"attitude", "rate"}
        What the flight stack flies.  ``"attitude"`` (PX4's offboard attitude mode): the setpoint's
        ``attitude`` and ``thrust``; its ``body_rate`` is the plan's feed-forward (informational: PX4
        drops roll and pitch rates there).  ``"rate"`` (offboard rate mode, the attitude ignored):
        ``body_rate`` is the plan's feed-forward plus ``attitude_gain`` times the attitude error
        (:func:`~lodwlib.attitude.attitude_error`) from the measured attitude, predicted to the time
        the setpoint acts with the measured body rate, to the setpoint's ``attitude``: the attitude
        loop the flight stack no longer runs, closed here at the control rate.
    attitude_gain : 1/s
        The rate mode's attitude gain (default PX4's ``MC_ROLL_P``).
    past_contact : {"hold", "coast"}
        The attitude stage after the plan's end (its predicted contact) while no contact is sensed:
        ``"coast"`` (default), the end attitude with the thrust whose normal component cancels
        gravity's and the disturbance estimate's, so the speed towards the surface is kept until
        contact (or ``contact_grace``); ``"hold"`` (before issue 12), the plan's end thrust and
        attitude, which along the surface normal brake the approach, so a surface later than
        predicted is never reached.
    stage_kp, stage_kd : 1/s^2, 1/s
        The attitude stage's position feedback through the thrust: the frozen plan is moved
        (Property 2) to the perching state of the surface as the estimator predicts it now, and
        ``stage_kp`` times the position error plus ``stage_kd`` times the velocity error to it,
        projected on the body axis, is added to the stage's thrust (``m`` times it) until the plan's
        end.  The attitude stays the frozen plan's.  Both 0: the paper's open loop.
    """

    follow_behind: float = 3.0
    follow_above: float = 1.0
    follow_max_speed: float = 3.0
    follow_max_accel: float = 8.0
    tracking_kp: float = 16.0
    tracking_kd: float = 8.0
    attitude_lead: float = 0.07
    disturbance_time_constant: float = 0.1
    thrust_time_constant: float = 0.0
    regulation_bound: float = 0.3
    contact_accel: float = 25.0
    contact_grace: float = 0.3
    stale_after: float = 0.5
    no_plan_timeout: float = 1.0
    abort_climb_accel: float = 2.0
    yaw_mode: str = "hold"
    state_latency: float = 0.0
    actuation_delay: float = 0.0
    output: str = "attitude"
    attitude_gain: float = 6.5
    past_contact: str = "coast"
    stage_kp: float = 8.0
    stage_kd: float = 4.0

    _table: ClassVar[str] = "controller"

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "follow_behind", as_finite_float(self.follow_behind, "follow_behind", -100.0, 100.0))
        s(self, "follow_above", as_finite_float(self.follow_above, "follow_above", -10.0, 100.0))
        for name, hi in (("follow_max_speed", 100.0), ("follow_max_accel", 100.0), ("tracking_kp", 1e4),
                         ("tracking_kd", 1e3), ("disturbance_time_constant", 10.0), ("regulation_bound", 1.0),
                         ("contact_accel", 1e3), ("stale_after", 100.0), ("no_plan_timeout", 100.0),
                         ("attitude_gain", 1e3)):
            s(self, name, as_positive_float(getattr(self, name), name, hi))
        for name, hi in (("attitude_lead", 1.0), ("thrust_time_constant", 1.0), ("contact_grace", 10.0),
                         ("abort_climb_accel", 10.0), ("state_latency", 1.0), ("actuation_delay", 1.0),
                         ("stage_kp", 1e4), ("stage_kd", 1e3)):
            s(self, name, as_finite_float(getattr(self, name), name, 0.0, hi))
        if self.yaw_mode not in ("hold", "face"):
            raise InvalidInputError(f"yaw_mode must be 'hold' or 'face', got {self.yaw_mode!r}")
        if self.past_contact not in PAST_CONTACT:
            raise InvalidInputError(f"past_contact must be one of {PAST_CONTACT}, got {self.past_contact!r}")
        if self.output not in OUTPUTS:
            raise InvalidInputError(f"output must be one of {OUTPUTS}, got {self.output!r}")


@dataclass(frozen=True)
class Setpoint:
    """One cycle's command (result of :meth:`PerchingController.update`).

    Attributes
    ----------
    time : s
        The time the setpoint is for: the update's ``t`` plus ``actuation_delay``.
    thrust : N
        Collective thrust along body z, in ``[0, thrust_to_weight m g]``.
    attitude : (4,)
        Quaternion ``[x, y, z, w]``, body (FLU) to world (ENU).
    body_rate : (3,) rad/s
        Body rates (body FLU axes): with ``output="attitude"`` the feed-forward of the plan's
        turning thrust axis (0 outside the approach and attitude stages); with ``output="rate"``
        the rate command (the feed-forward plus the attitude feedback).
    stage : Stage
    plan : PlanResult or None
        This cycle's planner result (``None`` when the planner did not run).
    reason : str
        Why this stage / setpoint (empty in a plain cycle).
    acceleration : (3,) m/s^2
        The commanded acceleration ``f/m b3 - g e3`` (world frame).
    thrust_command : ThrustCommand or None
        The regulator's result in the attitude stage (its ``status``, ``f_p``, ``f_o``).
    """

    time: float
    thrust: float
    attitude: np.ndarray
    body_rate: np.ndarray
    stage: Stage
    plan: PlanResult | None = None
    reason: str = ""
    acceleration: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    thrust_command: ThrustCommand | None = None


def resolve_controller_method(name: str) -> str:
    """A method name or alias -> the canonical name; :class:`InvalidInputError` otherwise."""
    m = CONTROLLER_ALIASES.get(name, name) if isinstance(name, str) else name
    if m not in CONTROLLER_METHODS:
        raise InvalidInputError(f"method must be one of {list(CONTROLLER_METHODS) + list(CONTROLLER_ALIASES)}, "
                                f"got {name!r}")
    return m


def split_method(name: str) -> tuple[str, str]:
    """A method (or alias) -> ``(planner, thrust stage)``, e.g. ``"te+at+d"`` -> ``("te", "at+d")``."""
    m = resolve_controller_method(name)
    return m[:2], m[3:]


def _saturated(x: np.ndarray, bound: float) -> np.ndarray:
    """``x`` scaled down to norm ``bound`` if it is longer."""
    n = math.sqrt(float(x @ x))
    return x * (bound / n) if n > bound else x


def _vector(value: Any, bound: float) -> np.ndarray | None:
    """A finite ``(3,)`` float array within ``+-bound``, or ``None``."""
    try:
        arr = np.array(value, dtype=np.float64).reshape(3)
    except (TypeError, ValueError):
        return None
    if not np.all(np.isfinite(arr)) or np.any(np.abs(arr) > bound):
        return None
    return arr


class PerchingController:
    """The perching loop of the paper as a runtime component (see the module docstring).

    Parameters
    ----------
    mass : kg
        Vehicle mass (the thrust model ``f = m |a + g e3|``).
    library : Library, optional
        LODW library (default: the shipped one).
    method : str
        ``"<planner>+<stage>"`` of :data:`CONTROLLER_METHODS`: the planner ``ow`` or ``te``, the
        attitude-stage thrust ``tr``, ``tr-paper``, ``at`` or ``at+d`` (:data:`THRUST_STAGES`);
        ``"ow"`` / ``"te"`` are ``"ow+at"`` / ``"te+at"``.
    limits : VehicleLimits, optional
        Default: the library's.  Its ``thrust_to_weight`` bounds the commanded thrust.
    control_period : s
        The period :meth:`update` is called at.
    settings : ControllerSettings, optional
    planner_settings : PlannerSettings, optional
        Algorithm 2's parameters (its ``time_budget`` bounds one FindTime; ``None`` there makes
        the planner deterministic, as simulations want).
    estimator : SurfaceEstimator-like, optional
        Anything with ``update(detection) -> bool``, ``predict(t) -> SurfacePrediction`` and
        ``healthy(t) -> bool`` (default: a :class:`~lodwlib.estimator.SurfaceEstimator`).
    observer : DisturbanceObserver-like, optional
        The external-acceleration estimate: anything with ``update(dt, acceleration, body_axis,
        mass, period=) -> (3,)``, ``estimate`` ``(3,)`` m/s^2, ``command(thrust)`` and ``reset()``
        (default: a :class:`~lodwlib.observer.DisturbanceObserver` with the settings' time
        constants; a flight stack may pass its own estimate).
    strict : bool
        Re-raise internal errors instead of logging them and aborting (for tests).
    """

    def __init__(
        self,
        mass: float,
        *,
        library: Library | None = None,
        method: str = "ow+tr",
        limits: VehicleLimits | None = None,
        control_period: float = 1.0 / 30.0,
        settings: ControllerSettings | None = None,
        planner_settings: PlannerSettings | None = None,
        estimator: Any = None,
        observer: Any = None,
        strict: bool = False,
    ) -> None:
        self.mass = as_positive_float(mass, "mass", 1e4)
        self.method = resolve_controller_method(method)
        planner_method, stage = split_method(self.method)
        #: the attitude-stage thrust (:data:`THRUST_STAGES`)
        self.thrust_stage = stage
        self.control_period = as_positive_float(control_period, "control_period", 10.0)
        if settings is not None and not isinstance(settings, ControllerSettings):
            raise InvalidInputError(f"settings must be a ControllerSettings, got {type(settings).__name__}")
        self.settings = settings if settings is not None else ControllerSettings()
        self.planner = Planner(library, limits=limits, method=planner_method, settings=planner_settings)
        self.library = self.planner.library
        self.limits = self.planner.limits
        self.estimator = estimator if estimator is not None else SurfaceEstimator()
        self.strict = bool(strict)
        st = self.settings
        g = self.mass * GRAVITY
        self.max_thrust = self.limits.thrust_to_weight * g
        #: commands are held over a period and the attitude loop lags: plan samples are taken this far ahead
        self.lead = 0.5 * self.control_period + st.attitude_lead
        self.regulator = ThrustRegulator(
            self.mass, -st.regulation_bound * g, st.regulation_bound * g, control_period=self.control_period,
            max_thrust=self.max_thrust, scan=self.library.spec.scan, method="tr" if stage.startswith("tr") else "at",
            thrust_lead=self.lead, min_horizon=self.control_period)
        self.observer = observer if observer is not None else DisturbanceObserver(st.disturbance_time_constant,
                                                                                 st.thrust_time_constant)
        self.reset()

    # ------------------------------------------------------------------ public
    def reset(self) -> None:
        """Back to FOLLOW: no plan, no disturbance or surface estimate (``estimator.reset()`` if it has one)."""
        self.planner.reset()
        self.observer.reset()
        reset = getattr(self.estimator, "reset", None)
        if callable(reset):
            reset()
        self.stage = Stage.FOLLOW
        self.reason = ""
        self._engage_time = math.nan
        self._contact_time = math.nan
        self._plan: PlanResult | None = None  # the last result with a trajectory
        self._no_plan_since = math.nan
        self._last_valid_state = math.nan
        self._prev_t = math.nan
        self._prev_v: np.ndarray | None = None
        self._yaw = math.nan
        self._last: Setpoint | None = None
        self._ever_healthy = False
        #: setpoints not yet acting at the last measurement: (acting from, thrust, acceleration)
        self._pending: collections.deque[tuple[float, float, np.ndarray]] = collections.deque(maxlen=PENDING_MAX)
        self._acting_accel: np.ndarray | None = None  # the commanded acceleration acting at the last measurement
        self._q_acting: np.ndarray | None = None  # rate output: the attitude predicted to when the setpoint acts

    @property
    def plan(self) -> PlanResult | None:
        """The plan being flown (the last planner result with a trajectory), or ``None``."""
        return self._plan

    def engage(self, t: float) -> None:
        """Start the perch at absolute time ``t`` (s): APPROACH from the first update at or after it."""
        try:
            t = float(t)
        except (TypeError, ValueError):
            return
        if math.isfinite(t) and self.stage == Stage.FOLLOW:
            self._engage_time = t

    def contact(self, t: float) -> None:
        """The caller sensed contact with the surface at ``t`` (s): DONE at the next update."""
        try:
            t = float(t)
        except (TypeError, ValueError):
            return
        if math.isfinite(t):
            self._contact_time = t

    def update(self, t: float, position: Any, velocity: Any, attitude: Any, detection: Any = None, *,
               body_rate: Any = None, acceleration: Any = None) -> Setpoint:
        """One control cycle.

        Parameters
        ----------
        t : s
            Absolute time of the state (the estimator's clock).
        position, velocity : (3,) m, m/s
            Estimated vehicle state, world frame (ENU).
        attitude : (4,)
            Unit quaternion ``[x, y, z, w]``, body to world.
        detection : Detection, optional
            A new detection of the surface (stamped with its capture time), if one arrived.
        body_rate : (3,) rad/s, optional
            Measured body rates (informational).
        acceleration : (3,) m/s^2, optional
            Measured or estimated acceleration, world frame (without it the velocity is
            differenced between updates).

        Returns
        -------
        Setpoint
            Never raises.
        """
        try:
            sp = self._update(t, position, velocity, attitude, detection, acceleration, body_rate)
        except Exception as exc:
            if self.strict:
                raise
            log.warning("PerchingController.update: internal error %s: %s", type(exc).__name__, exc, exc_info=True)
            sp = self._abort(self._time_or_last(t), f"internal error: {type(exc).__name__}: {exc}", None)
        self._last = sp
        self._pending.append((sp.time, sp.thrust, sp.acceleration))
        return sp

    # ------------------------------------------------------------------ the cycle
    def _time_or_last(self, t: Any) -> float:
        try:
            tt = float(t)
        except (TypeError, ValueError):
            tt = math.nan
        if math.isfinite(tt):
            return tt
        return self._last.time if self._last is not None else math.nan

    def _update(self, t: Any, position: Any, velocity: Any, attitude: Any, detection: Any,
                acceleration: Any, body_rate: Any = None) -> Setpoint:
        try:
            t = float(t)
        except (TypeError, ValueError):
            t = math.nan
        if detection is not None:
            self.estimator.update(detection)
        p = _vector(position, MAX_STATE_POSITION)
        v = _vector(velocity, MAX_STATE_SPEED)
        q = None
        try:
            qa = np.array(attitude, dtype=np.float64).reshape(4)
            n = math.sqrt(float(qa @ qa))
            if math.isfinite(n) and abs(n - 1.0) <= QUATERNION_NORM_TOL:
                q = qa / n
        except (TypeError, ValueError):
            pass
        if not math.isfinite(t) or p is None or v is None or q is None:
            return self._invalid_state(t)
        st = self.settings
        self._last_valid_state = t  # on the caller's clock, as _invalid_state compares
        t_meas = t - st.state_latency  # when the state was measured
        t = t + st.actuation_delay  # when this cycle's setpoint acts: the controller's time from here on
        self._q_acting = q  # rate output's attitude (predicted below)
        if self.stage == Stage.ABORT:
            return self._abort(t, self.reason, q)
        if math.isnan(self._yaw):
            self._yaw = yaw_of(q)
        b3 = body_axis(q)
        dt = t_meas - self._prev_t if math.isfinite(self._prev_t) else math.nan
        a_meas = _vector(acceleration, 1e4) if acceleration is not None else None
        if a_meas is None and self._prev_v is not None and dt > 0.0:
            a_meas = (v - self._prev_v) / dt
        self._prev_t, self._prev_v = t_meas, v
        # the observer pairs the measurement with the thrust commanded for its time
        while self._pending and self._pending[0][0] <= t_meas + TIME_TOL:
            _, thrust, self._acting_accel = self._pending.popleft()
            self.observer.command(thrust)
        before = self.observer.estimate  # contact is judged against the estimate before this measurement
        if a_meas is not None:  # the first measurement starts the observer's thrust model
            disturbance = self.observer.update(dt, a_meas, b3, self.mass, period=self.control_period)
        else:
            disturbance = self.observer.estimate
        horizon = t - t_meas
        if horizon > 0.0:  # predict the state to the time the setpoint acts (constant acceleration)
            acc = a_meas if a_meas is not None else (
                self._acting_accel + disturbance if self._acting_accel is not None else np.zeros(3))
            p = p + horizon * v + (0.5 * horizon * horizon) * acc
            v = v + horizon * acc
        if st.output == "rate" and horizon > 0.0 and body_rate is not None:  # the attitude the rate command acts from
            w = _vector(body_rate, 1e3)
            if w is not None:
                self._q_acting = integrate_attitude(q, w, horizon)
        if self.stage == Stage.DONE:
            return self._done(t, q, self.reason)

        # contact: the caller's, a sudden deceleration in the attitude stage, or the grace time
        if self.stage == Stage.ATTITUDE:
            if math.isfinite(self._contact_time) and self._contact_time <= t:
                return self._done(t, q, "done: contact reported")
            if a_meas is not None and self._acting_accel is not None:
                expected = self._acting_accel + before
                if float(np.linalg.norm(a_meas - expected)) > self.settings.contact_accel:
                    return self._done(t, q, "done: contact sensed (sudden deceleration)")
            if self._plan is not None and t > self._plan.end_time + self.settings.contact_grace:
                return self._done(t, q, "done: grace time past the predicted contact")

        surface = self.estimator.predict(t)
        if not self.estimator.healthy(t):
            if self.stage == Stage.FOLLOW and self._plan is None and not self._ever_healthy:
                return self._level(t, q, Stage.FOLLOW, "follow: waiting for detections", 0.0)
            return self._abort(t, "abort: the surface estimate is stale or diverged", q)
        self._ever_healthy = True

        if self.stage == Stage.FOLLOW and math.isfinite(self._engage_time) and t >= self._engage_time:
            self.stage = Stage.APPROACH
        if self.stage == Stage.FOLLOW:
            return self._follow(t, p, v, q, surface, disturbance, "follow")
        if self.stage == Stage.APPROACH:
            return self._approach(t, p, v, q, surface, disturbance, a_meas)
        return self._attitude(t, p, v, q, surface, disturbance)

    def _invalid_state(self, t: float) -> Setpoint:
        tt = t if math.isfinite(t) else self._time_or_last(t)
        since = self._last_valid_state
        if self.stage != Stage.ABORT and math.isfinite(since) and math.isfinite(tt) \
                and tt - since > self.settings.stale_after:
            return self._abort(tt, "abort: the vehicle state has been invalid too long", None)
        if self._last is not None:
            return dataclasses.replace(self._last, time=tt, plan=None,
                                       reason="invalid vehicle state: holding the last setpoint")
        return self._level(tt, None, self.stage, "invalid vehicle state: level hover", 0.0)

    # ------------------------------------------------------------------ stages
    def _frame(self, surface: SurfacePrediction) -> np.ndarray:
        return heading_rotation(surface.heading)

    def _command(self, t: float, a_cmd: np.ndarray, stage: Stage, reason: str, plan: PlanResult | None,
                 jerk: np.ndarray | None = None, thrust: float | None = None,
                 thrust_command: ThrustCommand | None = None, yaw: float | None = None) -> Setpoint:
        """Thrust and attitude of a commanded acceleration (thrust axis along ``a + g e3``)."""
        c = a_cmd + GRAVITY_UP
        if float(c @ c) < 1e-12:
            c = GRAVITY_UP.copy()
        f = self.mass * math.sqrt(float(c @ c)) if thrust is None else thrust
        f = min(max(f, 0.0), self.max_thrust)
        q, R = attitude_from_thrust(c, self._yaw if yaw is None else yaw)
        rate = body_rate_feedforward(R, c, jerk) if jerk is not None else np.zeros(3)
        if self.settings.output == "rate" and self._q_acting is not None:
            # the feed-forward (desired body axes) in the acting body axes, plus the attitude feedback
            R_act = quaternion_to_matrix(self._q_acting)
            rate = R_act.T @ (R @ rate) + self.settings.attitude_gain * attitude_error(self._q_acting, q)
        accel = f / self.mass * R[:, 2] - GRAVITY_UP
        self.reason = reason
        return Setpoint(time=t, thrust=float(f), attitude=q, body_rate=rate, stage=stage, plan=plan,
                        reason=reason, acceleration=accel, thrust_command=thrust_command)

    def _yaw_for(self, surface: SurfacePrediction) -> float:
        return surface.heading if self.settings.yaw_mode == "face" else self._yaw

    def _level(self, t: float, q: np.ndarray | None, stage: Stage, reason: str, climb: float) -> Setpoint:
        if q is not None and math.isnan(self._yaw):
            self._yaw = yaw_of(q)
        yaw = 0.0 if math.isnan(self._yaw) else self._yaw
        self.stage = stage
        return self._command(t, np.array([0.0, 0.0, climb]), stage, reason, None, yaw=yaw)

    def _abort(self, t: float, reason: str, q: np.ndarray | None) -> Setpoint:
        if self.stage != Stage.ABORT:
            log.info("PerchingController: %s", reason)
        return self._level(t, q, Stage.ABORT, reason, self.settings.abort_climb_accel)

    def _done(self, t: float, q: np.ndarray, reason: str) -> Setpoint:
        return self._level(t, q, Stage.DONE, reason, 0.0)

    def _follow(self, t: float, p: np.ndarray, v: np.ndarray, q: np.ndarray, surface: SurfacePrediction,
                disturbance: np.ndarray, reason: str) -> Setpoint:
        st = self.settings
        p_s, v_s = surface.state_at(t)
        R = self._frame(surface)
        offset = R @ np.array([0.0, -st.follow_behind, st.follow_above])
        closing = st.tracking_kp / st.tracking_kd * (p_s + offset - p)
        fb = st.tracking_kd * (v_s + _saturated(closing, st.follow_max_speed) - v)
        fb = _saturated(fb, st.follow_max_accel)
        return self._command(t, fb - disturbance, self.stage, reason, None, yaw=self._yaw_for(surface))

    def _approach(self, t: float, p: np.ndarray, v: np.ndarray, q: np.ndarray, surface: SurfacePrediction,
                  disturbance: np.ndarray, a_meas: np.ndarray | None) -> Setpoint:
        # replan from the measured position and velocity and the planned acceleration (the first
        # plan from the measured one): the command holds the acceleration over a period, so a
        # measured one lags the plan's jerk and replanning from it would never ramp up
        if self._plan is not None and self._plan.trajectory is not None:
            a0 = self._plan.trajectory.sample(t)[2]
        elif a_meas is not None:
            a0 = a_meas
        else:
            a0 = self._last.acceleration if self._last is not None else np.zeros(3)
        res = self.planner.step(t, np.concatenate([p, v, a0]), surface)
        if res.trajectory is None:  # HOLD: keep following, abort when it lasts
            if math.isnan(self._no_plan_since):
                self._no_plan_since = t
            if t - self._no_plan_since > self.settings.no_plan_timeout:
                return self._abort(t, f"abort: no plan for {t - self._no_plan_since:.2f} s ({res.reason})", q)
            sp = self._follow(t, p, v, q, surface, disturbance, f"approach: no plan yet ({res.reason})")
            return dataclasses.replace(sp, plan=res)
        self._no_plan_since = math.nan
        self._plan = res
        if res.status == PlanStatus.ATTITUDE_STAGE:
            self.stage = Stage.ATTITUDE
            return self._attitude(t, p, v, q, surface, disturbance, res)
        st = self.settings
        traj = res.trajectory
        p_ref, v_ref, _, _ = traj.sample(t)
        _, _, a_ref, j_ref = traj.sample(t + self.lead)
        a_cmd = a_ref + st.tracking_kp * (p_ref - p) + st.tracking_kd * (v_ref - v) - disturbance
        return self._command(t, a_cmd, Stage.APPROACH, res.reason, res, jerk=j_ref, yaw=self._yaw_for(surface))

    def _attitude(self, t: float, p: np.ndarray, v: np.ndarray, q: np.ndarray, surface: SurfacePrediction,
                  disturbance: np.ndarray, res: PlanResult | None = None) -> Setpoint:
        """The attitude stage; ``res`` is the planner's result on the cycle that entered it (the plan is
        frozen afterwards: the planner is not run again)."""
        plan = self._plan
        assert plan is not None and plan.trajectory is not None
        traj = plan.trajectory
        _, _, a, j = traj.sample(t + self.lead)
        cmd = self._regulate(t, p, v, q, plan, surface, disturbance)
        thrust = cmd.thrust
        # the estimate fed forward along the body axis: AT+D always, TR with the estimate where it does
        # not regulate (no horizon, empty bounds, ...: its f_o = 0 would drop the estimate)
        if self.thrust_stage == "at+d" or (self.thrust_stage == "tr" and cmd.status != RegulatorStatus.REGULATED):
            thrust = max(0.0, thrust - self.mass * float(disturbance @ body_axis(q)))
        if t < traj.end_time:
            thrust += self.mass * float(self._stage_feedback(t, p, v, surface, traj) @ body_axis(q))
        elif self.settings.past_contact == "coast":
            thrust = self._coast_thrust(t, q, surface, disturbance)
        return self._command(t, a, Stage.ATTITUDE, "attitude stage" if res is None else res.reason, res, jerk=j,
                             thrust=thrust, thrust_command=cmd, yaw=self._yaw_for(surface))

    def _stage_feedback(self, t: float, p: np.ndarray, v: np.ndarray, surface: SurfacePrediction,
                        traj: Any) -> np.ndarray:
        """The attitude stage's feedback acceleration (m/s^2, world; ``stage_kp``, ``stage_kd``): the error to
        the frozen plan ``traj`` moved by Property 2 (``exp(-A s) d``, ``s`` the time left) by ``d``, the
        perching state of the surface predicted now minus the plan's end state."""
        st = self.settings
        if st.stage_kp == 0.0 and st.stage_kd == 0.0:
            return np.zeros(3)
        end = traj.end_time
        d = self.planner.terminal_state(surface, end) - traj.end_state
        ref = traj.state_at(t) + transition_matrix(t - end) @ d
        return st.stage_kp * (ref[0:3] - p) + st.stage_kd * (ref[3:6] - v)

    def _coast_thrust(self, t: float, q: np.ndarray, surface: SurfacePrediction, disturbance: np.ndarray) -> float:
        """Past the planned contact: the thrust (N) whose component along the surface's normal cancels gravity's
        and the estimate's, so the speed towards the surface is kept (``past_contact="coast"``)."""
        n = surface.normal_at(t)
        along = float(body_axis(q) @ n)
        return self.mass * float((GRAVITY_UP - disturbance) @ n) / max(along, COAST_MIN_ALIGNMENT)

    def _regulate(self, t: float, p: np.ndarray, v: np.ndarray, q: np.ndarray, plan: PlanResult,
                  surface: SurfacePrediction, disturbance: np.ndarray) -> ThrustCommand:
        """The regulator's command, in the plan's heading frame (the paper's planar roll model holds there)."""
        traj = plan.trajectory
        assert traj is not None
        yaw = traj.yaw  # the plan's heading frame (PlanResult.frame_yaw)
        if yaw != 0.0:
            Rt = yaw_matrix(yaw).T  # world -> heading frame
            p, v = Rt @ p, Rt @ v
            disturbance = Rt @ disturbance
            b3 = Rt @ body_axis(q)
            traj = traj.local()  # the plan's own (heading-frame) phases
            surface = surface.rotated(yaw)  # seen in the plan's heading frame
            plan = dataclasses.replace(plan, trajectory=traj)
        else:
            b3 = body_axis(q)
        roll = tilt_in_plane(b3, _EY)  # the paper's roll: the plan's heading frame has the track along +y
        a0 = traj.sample(t)[2]
        return self.regulator.command(t, np.concatenate([p, v, a0]), roll, None, plan, surface,
                                      disturbance=disturbance if self.thrust_stage == "tr" else None)
