"""One closed-loop perching trial: following mode, the manoeuvre at 30 Hz, impact and its verdict.

Stages (the same gains, limits and ``T_eps`` for every method):

* **Following**: the quadrotor holds ``start_behind`` behind and ``start_above``
  above the estimated contact point, at its estimated velocity, until the car's
  speed first reaches ``start_speed_fraction`` of the nominal speed.
* **Position-velocity tracking** of the planned trajectory while the planner is
  not in the attitude stage: ``a_cmd = a_ref + kp (p_ref - p) + kd (v_ref - v) - d``
  with ``d`` the :class:`DisturbanceObserver`'s external acceleration (drag, wind),
  thrust ``m |a_cmd + g e3|`` and roll ``atan2(-a_y, a_z + g)`` of it.  The command
  is held over the control period, so ``a_ref`` is the plan's at mid-period, and
  the planner starts each replan from the measured position and velocity and the
  *planned* acceleration (from a measured one, lagging the held command, the
  plan's jerk ramp would restart every cycle and never build up).
* **Attitude tracking** (planner status ``ATTITUDE_STAGE``, ``T_f < T_eps``): roll
  follows the planned ``phi(t) = atan2(-a_y, a_z + g)`` without position
  feedback; the thrust is the planned ``f_p`` (AT) plus, for TR, the
  :class:`~lodwlib.ThrustRegulator`'s compensation ``f_o``.  Roll and ``f_p`` are
  sampled at the same led time (like thrust and roll of the tracking stage, which
  both come from one ``a_cmd``); the regulator is told that lead (``thrust_lead``),
  the observer's ``d`` (unless ``Scenario.regulator_disturbance`` is off) and the
  control period as its shortest horizon (``min_horizon``).

Impact is the first crossing of the surface plane by the contact point (``l``
below the centroid along the body axis), found at the integration rate and
interpolated between steps.  Success exactly as the paper (:data:`SUCCESS_BOX`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..constants import GRAVITY
from ..dynamics import surface_frame
from ..errors import InvalidInputError
from ..library import Library
from ..planner import Planner, PlannerSettings, PlanStatus, SurfacePrediction
from ..regulator import ThrustRegulator
from .plant import Plant, PlantState, SagittalPlant
from .scenario import SUCCESS_BOX, Scenario, resolve_method
from .world import Car, ConstantVelocityKF, wind_at

__all__ = ["DisturbanceObserver", "TrialLog", "TrialResult", "make_plant", "make_wind", "run_trial"]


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
    """Samples of one trial for plots (control rate): filled by :func:`run_trial` when asked."""

    t: list = field(default_factory=list)
    quad: list = field(default_factory=list)  # (9,) states
    roll: list = field(default_factory=list)
    thrust: list = field(default_factory=list)
    surface: list = field(default_factory=list)  # true contact point
    status: list = field(default_factory=list)
    plans: list = field(default_factory=list)  # (t, trajectory, waypoints) of every PLANNED step


def make_plant(name: str, rng: np.random.Generator) -> Plant:
    """The plant by name (``"sagittal"`` or ``"rotorpy"``, the latter needs ``lodwlib[rotorpy]``).

    RotorPy's rotor-speed noise (if the vehicle has any) is seeded by a child of ``rng``
    (``rng.spawn``: it does not advance ``rng``'s own stream, the car's).
    """
    if name == "sagittal":
        return SagittalPlant()
    if name == "rotorpy":
        from .rotorpy_plant import RotorPyPlant

        return RotorPyPlant(seed=rng.spawn(1)[0])
    raise InvalidInputError(f"plant must be 'sagittal' or 'rotorpy', got {name!r}")


def make_wind(plant: str, mean: float, seed: int) -> Callable[[float], np.ndarray]:
    """The trial's wind of time: RotorPy's wind models on that plant, :func:`wind_at` gusts on the sagittal one."""
    if plant == "rotorpy":
        from .rotorpy_plant import rotorpy_wind

        return rotorpy_wind(mean, seed)
    phases = np.random.default_rng(seed).uniform(0.0, 2.0 * math.pi, 3)
    return lambda t: wind_at(mean, t, phases)


#: ``g e3`` (m/s^2), added back to the measured acceleration by :class:`DisturbanceObserver`.
_GRAVITY_UP = np.array([0.0, 0.0, GRAVITY])


class DisturbanceObserver:
    """The external acceleration (drag, wind): measured acceleration minus the thrust's, low-passed.

    ``d = a - (f/m) b3 + g e3``, filtered with a first-order lag of ``time_constant`` (s) at the
    control ``period`` (s).  The tracking controller of every method subtracts it from its
    command, so the unmodelled drag of the plant does not build a lag behind the plan; TR's model
    holds it constant over its horizon (unless ``Scenario.regulator_disturbance`` is off).
    """

    def __init__(self, time_constant: float, period: float) -> None:
        self.alpha = period / (time_constant + period)
        self.estimate = np.zeros(3)

    def update(self, st: PlantState, mass: float) -> np.ndarray:
        """Fuse one measurement; returns the current estimate (3,) m/s^2."""
        measured = st.acceleration - st.thrust / mass * st.body_axis + _GRAVITY_UP
        self.estimate = (1.0 - self.alpha) * self.estimate + self.alpha * measured
        return self.estimate


def _thrust_roll(a_cmd: np.ndarray, mass: float) -> tuple[float, float]:
    cy, cz = float(a_cmd[1]), float(a_cmd[2]) + GRAVITY
    return mass * math.hypot(cy, cz), math.atan2(-cy, cz)


def _track(sc: Scenario, mass: float, st: PlantState, p_ref: np.ndarray, v_ref: np.ndarray,
           a_ref: np.ndarray, disturbance: np.ndarray) -> tuple[float, float]:
    a_cmd = a_ref + sc.tracking_kp * (p_ref - st.position) + sc.tracking_kd * (v_ref - st.velocity) - disturbance
    return _thrust_roll(a_cmd, mass)


def run_trial(method: str, scenario: Scenario, seed: int, index: int, library: Library,
              plant: str = "sagittal", log: TrialLog | None = None) -> TrialResult:
    """Run trial ``index`` of the study seeded ``seed`` with ``method`` (see the module docstring)."""
    method = resolve_method(method)
    sc = scenario
    rng = np.random.default_rng([seed, index])
    car = Car(sc, rng)
    wind = make_wind(plant, sc.wind, int(rng.integers(2**32)))
    quad = make_plant(plant, rng)
    m = quad.mass
    phi_s = sc.inclination
    z_s, y_s = surface_frame(phi_s)
    scan = library.spec.scan
    kf = ConstantVelocityKF(sc.kf_accel_std, sc.detect_noise / math.sqrt(3.0))
    planner = Planner(library, method="te" if method.startswith("te") else "ow",
                      settings=PlannerSettings(time_budget=None))
    regulated = method in ("ow+tr", "te+tr", "oracle")
    dt, period = sc.dt, sc.period
    lead = 0.5 * period + sc.attitude_lead  # the command is held over the period and the attitude loop lags
    reg = ThrustRegulator(m, -sc.regulation_bound * m * GRAVITY, sc.regulation_bound * m * GRAVITY,
                          control_period=sc.period, max_thrust=library.spec.limits.thrust_to_weight * m * GRAVITY,
                          scan=scan, method="tr" if regulated else "at", thrust_lead=lead,
                          min_horizon=period)
    offset = np.array([0.0, -sc.start_behind, sc.start_above])
    quad.reset(car.position + offset, car.velocity, 0.0, m * GRAVITY)
    t = 0.0
    started = abs(sc.speed) < sc.slow_speed
    t_start = 0.0 if started else math.nan
    solved: list[float] = []
    min_tf = min_dis = math.nan
    statuses: dict[str, int] = {}
    attitude = False
    res = None
    prev_d = float((quad.state().position - scan.contact_offset * quad.state().body_axis - car.position) @ z_s)
    observer = DisturbanceObserver(sc.disturbance_time_constant, period)
    while True:
        st = quad.state()
        dist = observer.update(st, m)
        kf.update(t, car.detect())
        if not started and abs(car.nominal) >= sc.start_speed_fraction * abs(sc.speed):
            started, t_start = True, t
        if started and t - t_start > sc.timeout:
            return _result(method, index, False, "timeout", None, min_tf, min_dis, solved, statuses)
        if method == "oracle":
            surf = SurfacePrediction(t, car.position, car.velocity, phi_s)
        else:
            surf = SurfacePrediction(t, kf.position, kf.velocity, phi_s, kf.position_std, kf.velocity_std)
        if not started:
            thrust, roll = _track(sc, m, st, surf.position + offset, surf.velocity, np.zeros(3), dist)
        else:
            if not attitude:
                # replan from the measured position and velocity and the planned acceleration: the
                # 30 Hz command holds the acceleration over a period, so a measured one lags the plan's
                # jerk and replanning from it would never ramp up (acceleration continuity)
                x0 = st.state9
                if res is not None and res.trajectory is not None:
                    x0[6:9] = res.trajectory.sample(t)[2]
                res = planner.step(t, x0, surf)
                statuses[str(res.status)] = statuses.get(str(res.status), 0) + 1
                if res.status == PlanStatus.PLANNED:
                    solved.append(res.T_f)
                    min_tf, min_dis = res.T_f, float(np.linalg.norm(st.position - car.position))
                    if log is not None:
                        log.plans.append((t, res.trajectory, res.waypoints))
                attitude = res.status == PlanStatus.ATTITUDE_STAGE
            assert res is not None
            if res.trajectory is None:  # HOLD: keep following
                thrust, roll = _track(sc, m, st, surf.position + offset, surf.velocity, np.zeros(3), dist)
            elif attitude:
                # roll and planned thrust f_p of the plan at the same (led) time; TR adds its f_o,
                # predicted with that f_p and the observed disturbance
                a = res.trajectory.sample(t + lead)[2]
                roll = math.atan2(-a[1], a[2] + GRAVITY)
                thrust = reg.command(t, st.state9, st.roll, st.roll_rate, res, surf,
                                     disturbance=dist if sc.regulator_disturbance else None).thrust
                if sc.at_feedforward and not regulated:  # ablation: cancel d along the body axis
                    thrust = max(0.0, thrust - m * float(dist @ st.body_axis))
            else:
                # feedforward: the planned acceleration `lead` ahead (held command, attitude-loop lag)
                p_ref, v_ref, _, _ = res.trajectory.sample(t)
                a_ref = res.trajectory.sample(t + lead)[2]
                thrust, roll = _track(sc, m, st, p_ref, v_ref, a_ref, dist)
        if log is not None:
            log.t.append(t)
            log.quad.append(st.state9)
            log.roll.append(st.roll)
            log.thrust.append(st.thrust)
            log.surface.append(car.position.copy())
            log.status.append(str(res.status) if (started and res is not None) else "following")
        car.redraw()
        for _ in range(sc.substeps):
            car.advance(dt)
            quad.step(thrust, roll, dt, wind(t))
            t += dt
            st = quad.state()
            if st.position[2] <= library.spec.limits.ground_height:
                return _result(method, index, False, "hit the ground", None, min_tf, min_dis, solved, statuses)
            rel = st.position - scan.contact_offset * st.body_axis - car.position
            d = float(rel @ z_s)
            if d <= 0.0 < prev_d:
                impact = _impact(rel, d, st, car, y_s, z_s, phi_s, t - t_start)
                if abs(impact["p_ry"]) > sc.surface_extent:
                    return _result(method, index, False, "missed the surface", impact, min_tf, min_dis, solved,
                                   statuses)
                bad = [k for k, (lo, hi) in SUCCESS_BOX.items() if not lo <= impact[k] <= hi]
                reason = "success" if not bad else "impact outside the box: " + ", ".join(bad)
                return _result(method, index, not bad, reason, impact, min_tf, min_dis, solved, statuses)
            prev_d = d


def _impact(rel: np.ndarray, d: float, st: PlantState, car: Car, y_s: np.ndarray, z_s: np.ndarray, phi_s: float,
            t: float) -> dict[str, Any]:
    """The impact state, with the contact point moved back onto the plane (linear in the last step)."""
    v_rel = st.velocity - car.velocity
    # the last step moved the contact point by about v_rel * dt along the normal: undo the overshoot
    v_rn = float(v_rel @ z_s)
    back = d / v_rn if v_rn < 0.0 else 0.0
    on_plane = rel - back * v_rel
    return {"p_ry": float(on_plane @ y_s), "v_r_tau": float(v_rel @ y_s), "v_rn": v_rn,
            "phi_error": float(st.roll - phi_s), "time": float(t)}


def _result(method: str, index: int, success: bool, reason: str, impact: dict | None, min_tf: float,
            min_dis: float, solved: list, statuses: dict) -> TrialResult:
    return TrialResult(method=method, seed=index, success=success, reason=reason, impact=impact, min_tf=min_tf,
                       min_dis=min_dis, solved_tf=tuple(solved), statuses=dict(statuses))
