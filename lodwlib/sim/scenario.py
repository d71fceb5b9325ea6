"""The simulated scenario (paper Section V.A), frozen so that no method is tuned against it.

Every number is a documented field of :class:`Scenario`, identical for all
methods.  The success box is the paper's (:data:`SUCCESS_BOX`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .._validation import as_finite_float, as_positive_float
from ..config import SettingsBase
from ..controller import CONTROLLER_ALIASES, CONTROLLER_METHODS, OUTPUTS, PAST_CONTACT
from ..errors import InvalidInputError
from ..planner import FAMILIES

__all__ = ["MAX_LATENCY", "MAX_SENSOR_SCALE", "MAX_YAW_RATE", "METHODS", "METHOD_ALIASES", "PLANTS", "SUCCESS_BOX",
           "Scenario", "resolve_method"]

#: Methods: the controller's (planner + thrust stage, :data:`lodwlib.controller.CONTROLLER_METHODS`),
#: and ``oracle``: OW+TR told the true current surface state.
METHODS = (*CONTROLLER_METHODS, "oracle")
#: The paper's labels (the controller's).
METHOD_ALIASES = CONTROLLER_ALIASES
#: Plants the simulation can drive.
PLANTS = ("sagittal", "rotorpy", "px4")
#: Success at impact, as the paper (Section V): contact point along ``Y_s`` (m), tangential and
#: normal relative velocity (m/s, along ``Y_s`` and ``Z_s``), roll error (rad).
SUCCESS_BOX = {
    "p_ry": (-0.15, 0.15),
    "v_r_tau": (-1.0, 2.2),
    "v_rn": (-2.0, -0.5),
    "phi_error": (-0.31, 0.31),
}

#: Bound (rad/s) on the car's yaw rate (a 5 m radius curve at 3 m/s is 0.6 rad/s).
MAX_YAW_RATE: float = 10.0
#: Bound (s) on each latency and the compute delay.
MAX_LATENCY: float = 1.0
#: Bound on the ``scale_sensors`` factors.
MAX_SENSOR_SCALE: float = 100.0


def resolve_method(name: str) -> str:
    """A method name or alias -> the canonical name; :class:`InvalidInputError` otherwise."""
    m = METHOD_ALIASES.get(name, name)
    if m not in METHODS:
        raise InvalidInputError(f"method must be one of {list(METHODS) + list(METHOD_ALIASES)}, got {name!r}")
    return m


@dataclass(frozen=True)
class Scenario(SettingsBase):
    """The simulated perching scenario; defaults are the paper's Section V.A.

    Parameters
    ----------
    inclination_deg : deg
        Surface inclination ``phi_s``.
    surface_extent : m
        Half length of the surface along ``Y_s`` (the window): contact beyond it misses.
    height : m
        Contact point above the ground.
    speed : m/s
        Nominal car speed along its heading (zero or negative allowed: a car reversing).
    heading_deg : deg
        The car's direction of travel as a yaw from +x (90: along +Y, the canonical heading);
        the window faces backwards, against it.
    car_acceleration : m/s^2
        The car accelerates from rest to its nominal speed at this rate.
    vel_fluct_y, vel_fluct_z : m/s
        Half-widths of the uniform velocity offsets drawn afresh every control period, along the
        track (Y at the canonical heading) and vertically: the paper's frame-to-frame jitter.
    fluct_std, fluct_tau : m/s, s
        A slowly varying speed error along the track on top of it: an Ornstein-Uhlenbeck process
        of stationary std ``fluct_std`` and time constant ``fluct_tau`` (0 std: none).
    bump_std, bump_tau : m, s
        Road bumps: the car body's vertical displacement, a critically damped second-order
        Gauss-Markov process (a suspension of natural frequency ``1 / bump_tau`` driven by white
        noise) of stationary std ``bump_std``; its rate is part of the surface's velocity.
    yaw_rate : rad/s
        A curve: the car's yaw rate at its nominal speed (0: straight).  The curvature
        ``yaw_rate / speed`` is fixed, so the car follows a circle of radius ``speed / yaw_rate``
        (and yaws in proportion to its speed while it ramps up); the direction of travel, the
        normal and the tangent turn with it.
    detect_noise : m
        Half-width of the uniform detection noise along the track and vertically.
    normal_noise_deg : deg
        Gaussian angular noise (std) of the detected normal (0: the detector reports the true normal).
    kf_accel_std : m/s^2
        White-acceleration process noise of the constant-velocity Kalman filter.
    start_behind, start_above : m
        Following mode: the quadrotor flies this far behind (against the direction of travel) and
        above the contact point.
    start_speed_fraction : -
        The manoeuvre starts when the car's speed first reaches this fraction of the nominal
        speed (at once when ``|speed| < slow_speed``).
    slow_speed : m/s
    rate : Hz
        Control and estimation rate.
    substeps : -
        Plant integration steps per control period (``rate * substeps >= 500`` Hz).
    timeout : s
        After the start of the manoeuvre.
    wind : m/s
        Mean wind speed with gusts; 0 for none.
    wind_dir_deg : deg or None
        The direction the wind blows *towards*, as a yaw from +x (a meteorological "from"
        direction is this plus 180 deg).  ``None`` (or NaN, stored as ``None``): a headwind,
        against the car's direction of travel at the start (``heading_deg + 180``).  Fixed in the
        world: on a curve the car turns out of it.
    position_noise, velocity_noise : m, m/s
        Std of the white Gaussian noise (per axis, per control sample) on the position and
        velocity the controller is told (:mod:`lodwlib.sim.sensors`).
    attitude_noise_deg : deg
        Std of each component of a small random rotation (body frame, per sample) applied to the
        attitude the controller is told.
    acceleration_noise : m/s^2
        Std (per axis, per sample) of the noise on the acceleration estimate the controller is
        told (a flight controller's filtered acceleration, e.g. PX4's ``vehicle_local_position``
        ``ax, ay, az``).
    state_latency : s
        The state the controller is told at time ``t`` is the true state at ``t - state_latency``
        (presented as current).
    detection_rate : Hz
        Detections are captured at this rate (30 Hz: one per control period).
    detection_latency : s
        A detection reaches the controller this long after its capture (at the first control
        period after that), stamped with its capture time.
    compute_delay : s
        The setpoint computed from the measurement at ``t`` acts on the plant from
        ``t + compute_delay`` (the previous one held until then); default one control period at
        the default rate.  The three latencies are rounded to the integration step ``dt``.
    tracking_kp, tracking_kd : 1/s^2, 1/s
        Position-velocity tracking gains (feedback plus the planned acceleration).
    disturbance_time_constant : s
        Low-pass time constant of the disturbance observer (external acceleration: drag, wind)
        that the tracking controller compensates, for every method.
    trajectory_family : {"ruckig", "polynomial"}
        The planner's trajectory family for every method (``PlannerSettings.family``): the
        minimum-jerk quintics of the paper's references (the default, as the planner's), or ruckig's
        jerk-limited segments (an ablation; the default until issue 12).  The attitude-stage thrust
        (TR with or without the disturbance estimate, AT with or without it fed forward) is part of
        the method.
    attitude_lead : s or None
        The planned acceleration (tracking) and roll (attitude stage) are commanded this much
        ahead, plus half a control period (the command is held over the period).  ``None``
        (default): derived, the plant's measured attitude delay (50 % of a roll step,
        :func:`~lodwlib.sim.trial.plant_attitude_lag`: 0.059 s on the sagittal plant, 0.114 s on
        the px4 plant at PX4's default gains, ``scripts/bench_px4_plant.py``); a number
        overrides it (0: off, an ablation; 0.07 was the value tuned before).
    hover_thrust_error : -
        Half-width of the uniform relative error of the hover-thrust estimate through which a
        PX4-like plant converts the collective thrust to PX4's normalised thrust (the px4 plant
        draws it per trial; 0.10: +-10 %).
    compensate_delays : bool
        The controller is told ``state_latency`` and ``compute_delay`` and predicts the state to
        the time its setpoint acts (:class:`~lodwlib.controller.ControllerSettings`); ``False``:
        it is not (an ablation).
    past_contact : {"coast", "hold"}
        The controller's attitude stage past the plan's end without a contact
        (``ControllerSettings.past_contact``): ``"coast"`` keeps the speed towards the surface,
        ``"hold"`` (the ablation, before issue 12) the plan's braking end thrust.
    stage_kp, stage_kd : 1/s^2, 1/s
        The attitude stage's position feedback through the thrust towards the frozen plan moved to
        the contact predicted now (``ControllerSettings.stage_kp``, ``stage_kd``); both 0: the
        paper's open-loop stage (the ablation).
    regulation_bound : -
        ``f_o`` of thrust regulation in ``[-b, b] m g``.
    offboard_mode : {"attitude", "rate"}
        The px4 plant's offboard mode, and so what the controller sends
        (:attr:`~lodwlib.controller.ControllerSettings.output`): an attitude and a collective, or
        body rates (its own attitude feedback plus the plan's feed-forward) and a collective.  The
        sagittal and RotorPy plants fly attitudes only.
    """

    inclination_deg: float = 70.0
    surface_extent: float = 0.15
    height: float = 1.2
    speed: float = 3.0
    heading_deg: float = 90.0
    car_acceleration: float = 1.5
    vel_fluct_y: float = 0.3
    vel_fluct_z: float = 0.1
    fluct_std: float = 0.3
    fluct_tau: float = 1.0
    bump_std: float = 0.02
    bump_tau: float = 0.3
    yaw_rate: float = 0.0
    detect_noise: float = 0.1
    normal_noise_deg: float = 0.0
    kf_accel_std: float = 1.5
    start_behind: float = 10.0
    start_above: float = 1.0
    start_speed_fraction: float = 0.8
    slow_speed: float = 0.5
    rate: float = 30.0
    substeps: int = 20
    timeout: float = 10.0
    wind: float = 0.0
    wind_dir_deg: float | None = None
    position_noise: float = 0.02
    velocity_noise: float = 0.05
    attitude_noise_deg: float = 1.0
    acceleration_noise: float = 0.2
    state_latency: float = 0.02
    detection_rate: float = 30.0
    detection_latency: float = 0.05
    compute_delay: float = 1.0 / 30.0
    tracking_kp: float = 16.0
    tracking_kd: float = 8.0
    attitude_lead: float | None = None
    compensate_delays: bool = True
    hover_thrust_error: float = 0.10
    disturbance_time_constant: float = 0.1
    regulation_bound: float = 0.3
    past_contact: str = "coast"
    stage_kp: float = 8.0
    stage_kd: float = 4.0
    trajectory_family: str = "polynomial"
    offboard_mode: str = "attitude"

    _table: ClassVar[str] = "scenario"

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "inclination_deg", as_finite_float(self.inclination_deg, "inclination_deg", 0.0, 90.0))
        s(self, "surface_extent", as_positive_float(self.surface_extent, "surface_extent", 10.0))
        s(self, "height", as_finite_float(self.height, "height", 0.0, 100.0))
        s(self, "speed", as_finite_float(self.speed, "speed", -30.0, 30.0))
        s(self, "heading_deg", as_finite_float(self.heading_deg, "heading_deg", -360.0, 360.0))
        s(self, "car_acceleration", as_positive_float(self.car_acceleration, "car_acceleration", 20.0))
        for name in ("vel_fluct_y", "vel_fluct_z", "detect_noise", "wind", "normal_noise_deg"):
            s(self, name, as_finite_float(getattr(self, name), name, 0.0, 50.0))
        s(self, "kf_accel_std", as_positive_float(self.kf_accel_std, "kf_accel_std", 100.0))
        s(self, "start_behind", as_positive_float(self.start_behind, "start_behind", 100.0))
        s(self, "start_above", as_finite_float(self.start_above, "start_above", -10.0, 10.0))
        s(self, "start_speed_fraction", as_finite_float(self.start_speed_fraction, "start_speed_fraction", 0.0, 1.0))
        s(self, "slow_speed", as_finite_float(self.slow_speed, "slow_speed", 0.0, 30.0))
        s(self, "rate", as_positive_float(self.rate, "rate", 1000.0))
        n = self.substeps
        if isinstance(n, bool) or not isinstance(n, int) or n < 1 or self.rate * n < 500.0:
            raise InvalidInputError(f"substeps must be an integer with rate * substeps >= 500 Hz, got {n!r}")
        s(self, "timeout", as_positive_float(self.timeout, "timeout", 1000.0))
        s(self, "tracking_kp", as_positive_float(self.tracking_kp, "tracking_kp", 1e4))
        s(self, "tracking_kd", as_positive_float(self.tracking_kd, "tracking_kd", 1e3))
        s(self, "disturbance_time_constant", as_positive_float(self.disturbance_time_constant,
                                                              "disturbance_time_constant", 10.0))
        if self.attitude_lead is not None:
            s(self, "attitude_lead", as_finite_float(self.attitude_lead, "attitude_lead", 0.0, 1.0))
        s(self, "regulation_bound", as_positive_float(self.regulation_bound, "regulation_bound", 1.0))
        s(self, "stage_kp", as_finite_float(self.stage_kp, "stage_kp", 0.0, 1e4))
        s(self, "stage_kd", as_finite_float(self.stage_kd, "stage_kd", 0.0, 1e3))
        if self.past_contact not in PAST_CONTACT:
            raise InvalidInputError(f"past_contact must be one of {list(PAST_CONTACT)}, got {self.past_contact!r}")
        s(self, "hover_thrust_error", as_finite_float(self.hover_thrust_error, "hover_thrust_error", 0.0, 0.99))
        if not isinstance(self.compensate_delays, bool):
            raise InvalidInputError(f"compensate_delays must be a bool, got {self.compensate_delays!r}")
        if self.offboard_mode not in OUTPUTS:
            raise InvalidInputError(f"offboard_mode must be one of {list(OUTPUTS)}, got {self.offboard_mode!r}")
        if self.trajectory_family not in FAMILIES:
            raise InvalidInputError(f"trajectory_family must be one of {list(FAMILIES)}, "
                                    f"got {self.trajectory_family!r}")
        # the car (lodwlib.sim.world)
        s(self, "fluct_std", as_finite_float(self.fluct_std, "fluct_std", 0.0, 10.0))
        s(self, "fluct_tau", as_positive_float(self.fluct_tau, "fluct_tau", 1e3))
        s(self, "bump_std", as_finite_float(self.bump_std, "bump_std", 0.0, 1.0))
        s(self, "bump_tau", as_positive_float(self.bump_tau, "bump_tau", 1e3))
        s(self, "yaw_rate", as_finite_float(self.yaw_rate, "yaw_rate", -MAX_YAW_RATE, MAX_YAW_RATE))
        w = self.wind_dir_deg
        if w is not None and not (isinstance(w, float | int) and not isinstance(w, bool) and math.isnan(w)):
            s(self, "wind_dir_deg", as_finite_float(w, "wind_dir_deg", -360.0, 360.0))
        else:
            s(self, "wind_dir_deg", None)
        # the sensors (lodwlib.sim.sensors)
        s(self, "position_noise", as_finite_float(self.position_noise, "position_noise", 0.0, 10.0))
        s(self, "velocity_noise", as_finite_float(self.velocity_noise, "velocity_noise", 0.0, 10.0))
        s(self, "attitude_noise_deg", as_finite_float(self.attitude_noise_deg, "attitude_noise_deg", 0.0, 30.0))
        s(self, "acceleration_noise", as_finite_float(self.acceleration_noise, "acceleration_noise", 0.0, 100.0))
        for name in ("state_latency", "detection_latency", "compute_delay"):
            s(self, name, as_finite_float(getattr(self, name), name, 0.0, MAX_LATENCY))
        s(self, "detection_rate", as_positive_float(self.detection_rate, "detection_rate", self.rate * n))

    @classmethod
    def idealised(cls, **changes: Any) -> Scenario:
        """The idealised reference world: the paper's car and an exact, immediate flight controller.

        No slowly varying speed error, no bumps, no state noise, no latency or compute delay,
        detections every control period (``detection_rate = rate``); every other field its
        default.  At commit ``5675808``, with ``attitude_lead=0.07`` (the value tuned before the lead
        was derived from the plant), its trials were bitwise those of lodwlib before these models
        existed; defaults changed since (the polynomial family, ``past_contact``, ``stage_kp``).
        ``changes`` override any field (the idealised ones too).
        """
        ideal: dict[str, Any] = {"fluct_std": 0.0, "bump_std": 0.0, "position_noise": 0.0, "velocity_noise": 0.0,
                                 "attitude_noise_deg": 0.0, "acceleration_noise": 0.0, "state_latency": 0.0,
                                 "detection_latency": 0.0, "compute_delay": 0.0,
                                 "detection_rate": changes.get("rate", cls.rate)}
        return cls(**{**ideal, **changes})

    def scale_sensors(self, state_noise: float = 1.0, latency: float = 1.0) -> Scenario:
        """A copy with the state noise and the latencies scaled (the CLI's ``--state-noise K``, ``--latency K``).

        Parameters
        ----------
        state_noise : -
            Multiplies ``position_noise``, ``velocity_noise``, ``attitude_noise_deg`` and
            ``acceleration_noise`` (1: unchanged, 0: exact state).  Not the detector's noise.
        latency : -
            Multiplies ``state_latency``, ``detection_latency`` and ``compute_delay`` (1:
            unchanged, 0: none).  Not ``detection_rate``.
        """
        k = as_finite_float(state_noise, "state_noise", 0.0, MAX_SENSOR_SCALE)
        h = as_finite_float(latency, "latency", 0.0, MAX_SENSOR_SCALE)
        return self.replace(
            position_noise=k * self.position_noise, velocity_noise=k * self.velocity_noise,
            attitude_noise_deg=k * self.attitude_noise_deg, acceleration_noise=k * self.acceleration_noise,
            state_latency=h * self.state_latency, detection_latency=h * self.detection_latency,
            compute_delay=h * self.compute_delay)

    @property
    def inclination(self) -> float:
        """``phi_s`` (rad)."""
        return math.radians(self.inclination_deg)

    @property
    def heading(self) -> float:
        """The direction of travel ``psi`` (rad, yaw from +x)."""
        return math.radians(self.heading_deg)

    @property
    def period(self) -> float:
        """Control period (s)."""
        return 1.0 / self.rate

    @property
    def dt(self) -> float:
        """Integration step (s)."""
        return 1.0 / (self.rate * self.substeps)

    @property
    def wind_direction(self) -> np.ndarray | None:
        """The unit direction ``(3,)`` the wind blows towards, or ``None``: against the car's start direction."""
        if self.wind_dir_deg is None:
            return None
        a = math.radians(self.wind_dir_deg)
        return np.array([math.cos(a), math.sin(a), 0.0])

    def steps(self, duration: float) -> int:
        """``duration`` (s) in integration steps, rounded (the latencies' resolution)."""
        return int(round(duration / self.dt))
