"""One closed-loop perching trial: the world, the plant and the controller, impact and its verdict.

A trial is given a plant, a world, a sensor model and a controller (objects built by factories,
so that an ablation is configuration).  Every control period (30 Hz) it hands the
:class:`~lodwlib.controller.PerchingController` what a flight controller knows, and the plant
flies the returned setpoint (collective thrust and attitude) for ``substeps`` integration steps:

* **the vehicle state**: the sensor model's :class:`~lodwlib.sim.sensors.Measurement` (default
  :class:`~lodwlib.sim.sensors.StateSensors`: noisy, ``state_latency`` old, presented as
  current), which sees the true state after every integration step;
* **detections**: captured by the world (:meth:`~lodwlib.sim.world.CarWorld.detect`) at
  ``detection_rate`` on the integration grid (capture ``k`` at step ``round(k / (detection_rate
  dt))``), stamped with their capture time, queued (:class:`~lodwlib.sim.sensors.DetectionQueue`),
  and handed over at the first control period at least ``detection_latency`` after the capture
  (all that arrived, in capture order: the last through ``update(detection=...)``, any earlier
  ones straight into the controller's estimator, as a flight stack's detection callback would);
* **the compute delay**: the setpoint computed at a control period ``t`` acts on the plant from
  ``t + compute_delay`` (rounded to the integration step); until then the plant flies the
  previous one (before the first, a level hover at ``m g``).

With every latency and noise zero (``Scenario.idealised()``) this is the loop of lodwlib before
these models: the true state, one detection per period taken at that period, and the setpoint
flown at once.  The controller is the one a flight stack embeds: the simulation holds no control
logic of its own.  It only decides when the perch starts
(:meth:`~lodwlib.controller.PerchingController.engage`: when the car's speed first reaches
``start_speed_fraction`` of its nominal speed, as the paper's start) and judges the impact.

Impact is the first crossing of the surface plane by the contact point (``l`` below the
centroid along the body axis), found at the integration rate and interpolated between steps,
in the surface's frame at that step (on a curve the normal and tangent turn with the car).
Success exactly as the paper (:data:`SUCCESS_BOX`); ``phi_error`` is the angle of the body axis
in the car's current vertical plane minus ``phi_s`` (the paper's roll error at the canonical
heading).

Random streams: the trial's ``numpy.random.default_rng([seed, index])`` draws the car's jitter,
its detections' noise and the wind seed; children spawned off it in this order feed the car's
speed error and bumps (two, by :class:`~lodwlib.sim.world.CarWorld`), the sensor model (one),
then the plant (``make_plant``): spawning never advances the parent stream.
"""

from __future__ import annotations

import collections
import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..constants import GRAVITY
from ..controller import ControllerSettings, PerchingController, Setpoint, Stage
from ..dynamics import CANONICAL_HEADING, heading_rotation, rotate_states
from ..errors import InvalidInputError
from ..estimator import SurfaceEstimator
from ..library import Library
from ..planner import PlannerSettings, PlanStatus
from .plant import Plant, PlantState, SagittalPlant, roll_heading_quaternion
from .scenario import SUCCESS_BOX, Scenario, resolve_method
from .sensors import DetectionQueue, Measurement, SensorModel, StateSensors, perfect_sensors
from .world import CarWorld, TruthEstimator

__all__ = ["ControllerFactory", "Measurement", "SensorFactory", "TrialLog", "TrialResult", "Verdict", "judge_step",
           "make_controller", "make_estimator", "make_plant", "perfect_sensors", "run_trial", "start_pose",
           "trial_parts"]


@dataclass(frozen=True)
class TrialResult:
    """Outcome of one trial.

    Attributes
    ----------
    method : str
    seed : int
        Trial index ``i`` (the rng is seeded with ``(seed, i)``: identical for every method).
    success : bool
    reason : str
        ``"success"``, or why it failed (``"missed the surface"``, ``"impact outside the box: ..."``,
        ``"hit the ground"``, ``"timeout"``).
    impact : dict or None
        At the contact with the surface plane: ``p_ry`` (m, along ``Y_s``), ``v_r_tau``, ``v_rn``
        (m/s, relative velocity along ``Y_s`` and ``Z_s``), ``phi_error`` (rad), ``time`` (s after
        the start of the manoeuvre).
    min_tf, min_dis : s, m
        Time-to-go and distance to the contact point when the last feasible trajectory was solved
        (``nan`` if none was).
    solved_tf : tuple of float
        Every ``T_f`` a successful FindTime returned.
    statuses : dict
        Planner steps per status.
    """

    method: str
    seed: int
    success: bool
    reason: str
    impact: dict | None
    min_tf: float
    min_dis: float
    solved_tf: tuple
    statuses: dict


@dataclass
class TrialLog:
    """Samples of one trial for plots (control rate): filled by :func:`run_trial` when asked.

    Vectors are in the car's heading frame (the world turned by ``heading - 90 deg`` about z, so
    that the car drives along +Y: the world itself at the canonical heading), so that a plot of
    the Y-Z plane shows the manoeuvre at any heading.
    """

    t: list = field(default_factory=list)
    quad: list = field(default_factory=list)  # (9,) states
    roll: list = field(default_factory=list)
    thrust: list = field(default_factory=list)
    surface: list = field(default_factory=list)  # true contact point
    status: list = field(default_factory=list)
    plans: list = field(default_factory=list)  # (t, trajectory, waypoints) of every PLANNED step


def make_plant(name: str, rng: np.random.Generator, heading: float = math.pi / 2,
               scenario: Scenario | None = None) -> Plant:
    """The plant by name (``"sagittal"``, ``"rotorpy"`` or ``"px4"``; the last two need ``lodwlib[rotorpy]``).

    The sagittal plant moves in the vertical plane of the car's ``heading`` (rad).  RotorPy's
    rotor-speed noise (if the vehicle has any) and the PX4 plant's hover-thrust error are drawn
    from a child of ``rng`` (``rng.spawn``: it does not advance ``rng``'s own stream, the car's); the
    latter's half-width is the ``scenario``'s ``hover_thrust_error`` (default 0.10), its offboard mode
    the scenario's ``offboard_mode`` (the other plants fly attitudes only).
    """
    mode = scenario.offboard_mode if scenario is not None else "attitude"
    if name in ("sagittal", "rotorpy") and mode != "attitude":
        raise InvalidInputError(f"offboard_mode {mode!r}: the {name} plant flies attitudes only; use the px4 plant")
    if name == "sagittal":
        return SagittalPlant(heading=heading)
    if name == "rotorpy":
        from .rotorpy_plant import RotorPyPlant

        return RotorPyPlant(seed=rng.spawn(1)[0])
    if name == "px4":
        from .px4_plant import Px4PlantFactory

        return Px4PlantFactory(mode=mode)(scenario if scenario is not None else Scenario(), rng)
    raise InvalidInputError(f"plant must be 'sagittal', 'rotorpy' or 'px4', got {name!r}")


def make_estimator(method: str, scenario: Scenario, world: CarWorld) -> Any:
    """The method's surface estimator: for ``oracle`` the true current surface state
    (:class:`~lodwlib.sim.world.TruthEstimator` of ``world``), for the others the scenario's Kalman filter
    of the detections (:class:`~lodwlib.estimator.SurfaceEstimator`)."""
    if resolve_method(method) == "oracle":
        return TruthEstimator(world)
    return SurfaceEstimator(accel_std=scenario.kf_accel_std, position_std=scenario.detect_noise / math.sqrt(3.0))


def make_controller(method: str, scenario: Scenario, library: Library, plant: Plant,
                    world: CarWorld, *, estimator: Any = None) -> PerchingController:
    """The trial's controller for ``method`` with the scenario's settings (the default controller factory).

    ``oracle`` is OW+TR told the true current surface state (:class:`~lodwlib.sim.world.TruthEstimator`);
    the others estimate it from the detections with a :class:`~lodwlib.estimator.SurfaceEstimator`
    (:func:`make_estimator`); ``estimator`` replaces the method's (a diagnostic's).
    The observer models the plant's rotor lag (``plant.thrust_time_constant``), a vehicle parameter.
    The timing is what the flight stack knows of itself: the attitude lead is the plant's measured
    attitude delay (:func:`plant_attitude_lag`) unless the scenario sets one, and with
    ``compensate_delays`` the controller is told the state latency and the compute delay.
    """
    sc = scenario
    method = resolve_method(method)
    lead = sc.attitude_lead if sc.attitude_lead is not None else plant_attitude_lag(plant)
    known = sc.compensate_delays
    output = getattr(plant, "mode", "attitude")  # what the plant flies
    settings = ControllerSettings(
        output=output, follow_behind=sc.start_behind, follow_above=sc.start_above, tracking_kp=sc.tracking_kp,
        tracking_kd=sc.tracking_kd, attitude_lead=lead,
        state_latency=sc.steps(sc.state_latency) * sc.dt if known else 0.0,
        actuation_delay=sc.steps(sc.compute_delay) * sc.dt if known else 0.0,
        disturbance_time_constant=sc.disturbance_time_constant,
        thrust_time_constant=float(getattr(plant, "thrust_time_constant", 0.0)),
        regulation_bound=sc.regulation_bound, past_contact=sc.past_contact,
        stage_kp=sc.stage_kp, stage_kd=sc.stage_kd)
    if estimator is None:
        estimator = make_estimator(method, sc, world)
    if method == "oracle":
        method = "ow+tr"
    return PerchingController(plant.mass, library=library, method=method, control_period=sc.period,
                              settings=settings,
                              planner_settings=PlannerSettings(time_budget=None, family=sc.trajectory_family),
                              estimator=estimator)


_LAGS: dict[str, float] = {}


def plant_attitude_lag(plant: Plant) -> float:
    """The plant's attitude delay (s): the time to 50 % of a 0.5 rad roll step
    (:func:`~lodwlib.sim.response.step_delay`), or in rate mode of a 5 rad/s roll-rate step
    (:func:`~lodwlib.sim.response.rate_response`), measured on a copy.

    The step delay, not the lag behind a slow ramp (``ramp_lag``, ``1 / MC_ROLL_P`` for PX4's P
    loop): on the px4 plant the ramp lag as the lead flew far worse on development trials (issue 12's
    notes); ``scripts/bench_px4_plant.py`` prints both for each plant.

    Measured on the plant's ``nominal()`` copy if it has one (the vehicle without the trial's drawn
    errors: a PX4 plant's hover-thrust estimate exact, a sagittal plant at the canonical heading, where
    its roll is about body x only), else on a deep copy; so it does not depend on which trial a process
    ran first.  Cached per process by the plant's type and parameters (``repr`` of its ``params``, and
    of a PX4 plant's airframe, PX4 parameters and mode), so a study measures each vehicle once.
    """
    key = "|".join(repr(getattr(plant, name, None)) for name in ("params", "airframe", "px4", "mode", "aero"))
    key = type(plant).__name__ + key
    if key not in _LAGS:
        from .response import rate_response, step_delay

        nominal = getattr(plant, "nominal", None)
        probe = nominal() if callable(nominal) else copy.deepcopy(plant)
        lag = rate_response(probe).delay if getattr(plant, "mode", "attitude") == "rate" else step_delay(probe)
        if not math.isfinite(lag) or lag < 0.0:
            raise InvalidInputError(f"cannot measure the attitude delay of {type(plant).__name__} (got {lag}); "
                                    "set Scenario.attitude_lead")
        _LAGS[key] = lag
    return _LAGS[key]


#: A controller factory: ``(scenario, library, plant, world) -> PerchingController``.
ControllerFactory = Callable[[Scenario, Library, Plant, CarWorld], PerchingController]
#: A sensor-model factory: ``(scenario, rng) -> SensorModel`` (e.g. :class:`~lodwlib.sim.sensors.StateSensors`,
#: :class:`~lodwlib.sim.sensors.PerfectSensors`).
SensorFactory = Callable[[Scenario, np.random.Generator], SensorModel]


def run_trial(method: str, scenario: Scenario, seed: int, index: int, library: Library,
              plant: str | Callable[[Scenario, np.random.Generator], Plant] = "sagittal",
              log: TrialLog | None = None, *, controller: ControllerFactory | None = None,
              world: Callable[[Scenario, np.random.Generator], CarWorld] | None = None,
              sensors: SensorFactory | None = None) -> TrialResult:
    """Run trial ``index`` of the study seeded ``seed`` (see the module docstring).

    Parameters
    ----------
    method : str
        The method's name (the result's label; with ``controller=None`` it also selects the
        controller: :func:`make_controller`).
    scenario : Scenario
    seed, index : int
        The trial draws all its randomness from ``numpy.random.default_rng([seed, index])``:
        the car, its detections and the wind (in this order) from the stream itself, then
        children spawned off it (the car's speed error and bumps, the sensors, the plant):
        identical for every method.
    library : Library
    plant : str or callable
        ``"sagittal"``, ``"rotorpy"``, ``"px4"`` or a factory ``(scenario, rng) -> Plant``.  A curve
        (``yaw_rate != 0``) needs a 3-D plant: the sagittal one raises
        :class:`~lodwlib.errors.InvalidInputError`.
    log : TrialLog, optional
        Filled with the control-rate samples.
    controller : callable, optional
        A factory ``(scenario, library, plant, world) -> PerchingController`` (default:
        :func:`make_controller` for ``method``).
    world : callable, optional
        A factory ``(scenario, rng) -> CarWorld`` (default :class:`CarWorld`).
    sensors : callable, optional
        A factory ``(scenario, rng) -> SensorModel`` (default
        :class:`~lodwlib.sim.sensors.StateSensors`, from the scenario's noise and latency;
        :class:`~lodwlib.sim.sensors.PerfectSensors` is the truth).
    """
    label = method if controller is not None else resolve_method(method)
    sc = scenario
    car, sensor, quad = trial_parts(sc, seed, index, plant, world=world, sensors=sensors)
    wind = quad.make_wind(sc.wind, car.wind_direction(), car.wind_seed)
    ctrl = (controller or _MethodController(label))(sc, library, quad, car)
    m = quad.mass
    phi_s = sc.inclination
    contact_offset = library.spec.scan.contact_offset
    ground = library.spec.limits.ground_height
    dt = sc.dt
    start_attitude = start_pose(sc, car, quad)
    t = 0.0
    started = abs(sc.speed) < sc.slow_speed
    t_start = 0.0 if started else math.nan
    if started:
        ctrl.engage(t)
    solved: list[float] = []
    min_tf = min_dis = math.nan
    statuses: dict[str, int] = {}
    st = quad.state()
    sensor.observe(st)
    prev_d = float((st.position - contact_offset * st.body_axis - car.position) @ car.normal)
    # the log's heading frame (None: the world itself, at the canonical heading)
    local = heading_rotation(sc.heading).T if sc.heading != CANONICAL_HEADING else None
    # the integration grid: step n is time n dt (t accumulates dt)
    n = 0
    camera = DetectionQueue(sc.detection_rate, dt, sc.steps(sc.detection_latency))
    compute_delay = sc.steps(sc.compute_delay)
    setpoints: collections.deque[tuple[int, Setpoint]] = collections.deque()  # (acting from step, setpoint)
    flown = Setpoint(0.0, m * GRAVITY, start_attitude, np.zeros(3), Stage.FOLLOW)  # until the first one acts

    camera.capture(n, t, car.detect)
    while True:
        meas = sensor.measure(t)
        arrived = camera.arrived(n)
        for early in arrived[:-1]:
            ctrl.estimator.update(early)
        detection = arrived[-1] if arrived else None
        if not started and abs(car.nominal) >= sc.start_speed_fraction * abs(sc.speed):
            started, t_start = True, t
            ctrl.engage(t)
        if started and t - t_start > sc.timeout:
            return _result(label, index, False, "timeout", None, min_tf, min_dis, solved, statuses)
        sp = ctrl.update(t, meas.position, meas.velocity, meas.attitude, detection, body_rate=meas.body_rate,
                         acceleration=meas.acceleration)
        res = sp.plan
        if res is not None:
            statuses[str(res.status)] = statuses.get(str(res.status), 0) + 1
            if res.status == PlanStatus.PLANNED:
                solved.append(res.T_f)
                min_tf, min_dis = res.T_f, float(np.linalg.norm(st.position - car.position))
                if log is not None:
                    traj, wps = res.trajectory, res.waypoints
                    if local is not None and traj is not None:
                        traj, wps = traj.rotated(-sc.heading + CANONICAL_HEADING), rotate_states(wps, local)
                    log.plans.append((t, traj, wps))
        if sp.stage == Stage.ABORT:
            return _result(label, index, False, sp.reason, None, min_tf, min_dis, solved, statuses)
        if log is not None:
            log.t.append(t)
            log.quad.append(st.state9 if local is None else rotate_states(st.state9, local))
            log.roll.append(st.plane_angle(car.direction))
            log.thrust.append(st.thrust)
            log.surface.append(car.position.copy() if local is None else local @ car.position)
            log.status.append(str(sp.stage) if started else "following")
        setpoints.append((n + compute_delay, sp))
        car.redraw()
        for _ in range(sc.substeps):
            while setpoints and setpoints[0][0] <= n:
                flown = setpoints.popleft()[1]
            car.advance(dt)
            quad.step(flown.thrust, flown.attitude, dt, wind(t), body_rate=flown.body_rate)
            t += dt
            n += 1
            st = quad.state()
            sensor.observe(st)
            camera.capture(n, t, car.detect)
            verdict, prev_d = judge_step(st, car, prev_d, contact_offset=contact_offset, ground=ground,
                                         inclination=phi_s, surface_extent=sc.surface_extent, time=t - t_start)
            if verdict is not None:
                return _result(label, index, verdict.success, verdict.reason, verdict.impact, min_tf, min_dis,
                               solved, statuses)


@dataclass(frozen=True)
class _MethodController:
    """The default controller factory of a method (picklable)."""

    method: str

    def __call__(self, scenario: Scenario, library: Library, plant: Plant, world: CarWorld) -> PerchingController:
        return make_controller(self.method, scenario, library, plant, world)


def trial_parts(scenario: Scenario, seed: int, index: int,
                plant: str | Callable[[Scenario, np.random.Generator], Plant] = "sagittal", *,
                world: Callable[[Scenario, np.random.Generator], CarWorld] | None = None,
                sensors: SensorFactory | None = None) -> tuple[CarWorld, SensorModel, Plant]:
    """The car, the sensor model and the plant of trial ``(seed, index)``, drawn from
    ``numpy.random.default_rng([seed, index])`` in :func:`run_trial`'s order (its parameters of the same
    names); a curve on the sagittal plant is an :class:`~lodwlib.errors.InvalidInputError`."""
    rng = np.random.default_rng([seed, index])
    car = (world or CarWorld)(scenario, rng)
    sensor = (sensors or StateSensors)(scenario, rng)
    quad = make_plant(plant, rng, scenario.heading, scenario) if isinstance(plant, str) else plant(scenario, rng)
    if scenario.yaw_rate != 0.0 and isinstance(quad, SagittalPlant):
        raise InvalidInputError("yaw_rate: the sagittal plant flies in the vertical plane of the start heading and "
                                "cannot follow a curve; use a 3-D plant (rotorpy, px4)")
    return car, sensor, quad


def start_pose(scenario: Scenario, car: CarWorld, plant: Plant) -> np.ndarray:
    """Reset ``plant`` to a trial's start (level, ``start_behind`` behind and ``start_above`` above the contact point,
    at the car's velocity, thrust ``m g``) and return its attitude ``[x, y, z, w]`` (body x across the track)."""
    u = car.direction
    start_yaw = math.atan2(-float(u[0]), float(u[1]))  # body x across the track (0 at the canonical heading)
    offset = scenario.start_behind * -u + np.array([0.0, 0.0, scenario.start_above])
    start_attitude = roll_heading_quaternion(0.0, start_yaw)
    plant.reset(car.position + offset, car.velocity, start_attitude, plant.mass * GRAVITY)
    return start_attitude


@dataclass(frozen=True)
class Verdict:
    """How a trial ended at an integration step (:func:`judge_step`).

    Attributes
    ----------
    success : bool
    reason : str
        ``"success"``, ``"hit the ground"``, ``"missed the surface"`` or ``"impact outside the box: ..."``.
    impact : dict or None
        :attr:`TrialResult.impact` (``None`` when it hit the ground).
    """

    success: bool
    reason: str
    impact: dict | None


def judge_step(state: PlantState, car: CarWorld, prev_distance: float, *, contact_offset: float, ground: float,
               inclination: float, surface_extent: float, time: float) -> tuple[Verdict | None, float]:
    """The impact test after one integration step (the module docstring): the verdict if the trial ends here.

    Parameters
    ----------
    state : PlantState
        The plant's true state after the step.
    car : CarWorld
        The world after the step.
    prev_distance : m
        The contact point's signed distance to the surface plane after the previous step (along the normal).
    contact_offset, ground : m
        The library's ``l`` and ground height.
    inclination : rad
        ``phi_s``.
    surface_extent : m
        Half length of the surface along ``Y_s`` (beyond it: missed).
    time : s
        The impact's time (after the start of the manoeuvre).

    Returns
    -------
    verdict : Verdict or None
        ``None``: the trial goes on.
    distance : m
        The signed distance after this step (the next call's ``prev_distance``).
    """
    if state.position[2] <= ground:
        return Verdict(False, "hit the ground", None), prev_distance
    rel = state.position - contact_offset * state.body_axis - car.position
    d = float(rel @ car.normal)
    if d <= 0.0 < prev_distance:
        impact = _impact(rel, d, state, car, inclination, time)
        if abs(impact["p_ry"]) > surface_extent:
            return Verdict(False, "missed the surface", impact), d
        bad = [k for k, (lo, hi) in SUCCESS_BOX.items() if not lo <= impact[k] <= hi]
        reason = "success" if not bad else "impact outside the box: " + ", ".join(bad)
        return Verdict(not bad, reason, impact), d
    return None, d


def _impact(rel: np.ndarray, d: float, st: PlantState, car: CarWorld, phi_s: float, t: float) -> dict[str, Any]:
    """The impact state in the surface's current frame, the contact point moved back onto the plane (linear in the
    last step)."""
    y_s, z_s, u = car.tangent, car.normal, car.direction
    v_rel = st.velocity - car.velocity
    # the last step moved the contact point by about v_rel * dt along the normal: undo the overshoot
    v_rn = float(v_rel @ z_s)
    back = d / v_rn if v_rn < 0.0 else 0.0
    on_plane = rel - back * v_rel
    return {"p_ry": float(on_plane @ y_s), "v_r_tau": float(v_rel @ y_s), "v_rn": v_rn,
            "phi_error": float(st.plane_angle(u) - phi_s), "time": float(t)}


def _result(method: str, index: int, success: bool, reason: str, impact: dict | None, min_tf: float,
            min_dis: float, solved: list, statuses: dict) -> TrialResult:
    return TrialResult(method=method, seed=index, success=success, reason=reason, impact=impact, min_tf=min_tf,
                       min_dis=min_dis, solved_tf=tuple(solved), statuses=dict(statuses))
