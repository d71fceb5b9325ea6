"""Thrust regulation in the loop (Section IV): the transformed problem and a receding-horizon regulator.

:func:`thrust_problem` turns untransformed quantities (the quadrotor's state,
the desired terminal state, the planned thrust ``f_p``) into the paper's
transformed initial state ``X(0)`` and target ``X_T``, so that
``X(T_F) - X_T`` is the untransformed terminal error
``[y - y_T, v_y - v_yT, z - z_T, v_z - v_zT]``.  :class:`ThrustRegulator`
forms ``T_F``, ``omega_bar``, ``f_p``, the target and the bounds from a plan and a
predicted surface every control cycle, solves for the bang-bang compensation
``f_o`` (:func:`~lodwlib.thrust.solve_switching_times`) and commands
``f = f_p + mean(f_o over the next control period)``.  See the "Regulator"
section of ``docs/thrust-notes.md``.

The regulator only regulates: whether the loop is in the attitude-tracking
stage (the paper's ``T_f < T_eps``) is the caller's decision.
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ._validation import as_finite_array, as_finite_float, as_positive_float, as_state
from .config import ScanSpec, VehicleLimits
from .constants import GRAVITY
from .dynamics import terminal_state_unchecked
from .errors import InvalidInputError, LodwError
from .thrust import ThrustSchedule, solve_switching_times

__all__ = [
    "BOUNDS_TOL",
    "MAX_HORIZON",
    "MIN_HORIZON",
    "MIN_REMAINING_PLAN",
    "OMEGA_TOL",
    "QUAD_NODES",
    "QUAD_PANELS",
    "RegulatorStatus",
    "ThrustCommand",
    "ThrustRegulator",
    "thrust_problem",
]

#: Below this |omega_bar| (rad/s) the roll is taken as not moving towards phi_s: no horizon, f_o = 0.
OMEGA_TOL: float = 1e-3
#: Default ``ThrustRegulator.min_horizon`` (s): horizons ``T_F`` at or below it are "the roll has
#: reached phi_s": no horizon, f_o = 0.
MIN_HORIZON: float = 1e-4
#: Horizons ``T_F`` (s) above this are implausible for an attitude-tracking stage: no horizon, f_o = 0.
MAX_HORIZON: float = 10.0
#: When less than this (s) of the plan is left, ``omega_bar`` is not defined: no horizon, f_o = 0.
MIN_REMAINING_PLAN: float = 1e-3
#: A clipped f_o interval narrower than this (N) counts as empty.
BOUNDS_TOL: float = 1e-6
#: Gauss-Legendre nodes per quadrature panel of :func:`thrust_problem`.
QUAD_NODES: int = 12
#: Panels that :func:`thrust_problem` splits every smooth piece of ``[0, horizon]`` into.
QUAD_PANELS: int = 4

_METHODS = ("tr", "at")

_log = logging.getLogger(__name__)


# --------------------------------------------------------------------------------------------------
# the transformed problem
# --------------------------------------------------------------------------------------------------

def _pieces(horizon: float, breakpoints: np.ndarray | None) -> np.ndarray:
    """Edges ``0 = e_0 < ... < e_K = horizon`` of the smooth pieces (breakpoints inside (0, T) kept)."""
    edges = np.array([0.0, horizon])
    if breakpoints is not None and breakpoints.size:
        inside = breakpoints[(breakpoints > 0.0) & (breakpoints < horizon)]
        edges = np.concatenate([edges, inside])
    e = np.unique(edges)
    # drop slivers that would only cost function evaluations
    keep = np.concatenate([[True], np.diff(e) > 1e-12 * horizon])
    e = e[keep]
    e[-1] = horizon
    return e


def _quadrature(horizon: float, breakpoints: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Composite Gauss-Legendre nodes and weights on ``[0, horizon]``, split at the breakpoints."""
    e = _pieces(horizon, breakpoints)
    sub = np.linspace(0.0, 1.0, QUAD_PANELS + 1)
    width = np.diff(e)[:, None]
    lo = (e[:-1, None] + width * sub[None, :-1]).reshape(-1)
    hi = (e[:-1, None] + width * sub[None, 1:]).reshape(-1)
    x, w = np.polynomial.legendre.leggauss(QUAD_NODES)
    half = 0.5 * (hi - lo)
    nodes = (0.5 * (hi + lo))[:, None] + half[:, None] * x[None, :]
    weights = half[:, None] * w[None, :]
    return nodes.reshape(-1), weights.reshape(-1)


def _evaluate_thrust(planned_thrust: Callable[[np.ndarray], Any], tau: np.ndarray) -> np.ndarray:
    try:
        raw = planned_thrust(tau)
    except Exception as exc:  # a user callable: name it in the error
        raise InvalidInputError(f"planned_thrust raised {type(exc).__name__}: {exc}") from exc
    out = np.asarray(raw, dtype=np.float64)
    if out.shape != tau.shape:
        raise InvalidInputError(
            f"planned_thrust must map an array of times of shape {tau.shape} to thrusts of the same shape, "
            f"got shape {out.shape}"
        )
    if not np.all(np.isfinite(out)):
        raise InvalidInputError("planned_thrust must return finite thrusts (no NaN or inf)")
    if np.any(out < 0.0):
        raise InvalidInputError(f"planned_thrust must return thrusts >= 0 N, got a minimum of {out.min():g}")
    return out


def thrust_problem(
    quad_state: object,
    target_state: object,
    phi0: float,
    omega: float,
    horizon: float,
    mass: float,
    planned_thrust: Callable[[np.ndarray], Any],
    *,
    breakpoints: object = None,
    disturbance: object = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Transformed initial state and target of the thrust problem (eq. ocp), from untransformed quantities.

    With ``h_y = (f_p/m) sin phi``, ``h_z = (f_p/m) cos phi``, ``phi(t) = phi0 + omega t``
    (the paper's definitions)::

        X1 = y + int_0^t int_0^s h_y,        X2 = v_y + int_0^t h_y,
        X3 = z - int_0^t int_0^s h_z + g t^2/2,  X4 = v_z - int_0^t h_z + g t.

    So ``x0 = [y0, v_y0, z0, v_z0]`` and ``x_target`` is the target with the same
    integrals at ``t = horizon`` added (the double integral is
    ``int_0^T (T - s) h(s) ds``).  Then, for any ``f_o``, the transformed terminal
    state minus ``x_target`` equals the untransformed terminal error
    ``[y(T) - y_T, v_y(T) - v_yT, z(T) - z_T, v_z(T) - v_zT]`` of the planar model
    ``y'' = -(f/m) sin phi + d_y``, ``z'' = (f/m) cos phi - g + d_z`` with ``f = f_p + f_o``
    and a constant external acceleration ``d`` (zero by default: the paper's model).

    Parameters
    ----------
    quad_state : (9,)
        Current state ``[p, v, a]`` (m, m/s, m/s^2); uses y, z, v_y, v_z (indices 1, 2, 4, 5).
    target_state : (9,)
        Desired state at ``horizon`` (same indices used).
    phi0 : rad
        Roll at ``t = 0``.
    omega : rad/s
        Roll rate of the linear roll model.
    horizon : s
        ``T_F`` > 0.
    mass : kg
        > 0.
    planned_thrust : callable
        ``f_p``: maps an array ``tau`` of shape ``(n,)`` (s, *relative* times in
        ``[0, horizon]``) to the planned thrust (N, ``>= 0``, finite) at those
        times, an array of shape ``(n,)``.  It is called once, with all
        quadrature nodes.
    breakpoints : (K,) s, optional
        Relative times where ``f_p`` or one of its derivatives may jump (for a
        trajectory: its phase knots).  The quadrature (composite Gauss-Legendre,
        :data:`QUAD_PANELS` panels of :data:`QUAD_NODES` nodes per smooth piece)
        is split there; values outside ``(0, horizon)`` are ignored.  Without
        them ``f_p`` is assumed smooth on the whole horizon.
    disturbance : (3,) m/s^2, optional
        A constant external acceleration ``d`` (drag, wind) over the horizon, e.g. a
        disturbance observer's estimate; its ``x`` component is ignored.  It moves the
        target by ``-d_y T^2/2, -d_y T, -d_z T^2/2, -d_z T``.

    Returns
    -------
    x0, x_target : (4,) each
        ``[X1, X2, X3, X4]`` at ``t = 0`` and the transformed target (m, m/s, m, m/s),
        ready for :func:`~lodwlib.thrust.solve_switching_times`.

    Raises
    ------
    InvalidInputError
        Naming the offending argument (shape, NaN/inf, range, or a
        ``planned_thrust`` that does not return finite, non-negative thrusts of
        the right shape).
    """
    x = as_state(quad_state, "quad_state")
    xt = as_state(target_state, "target_state")
    ph0 = as_finite_float(phi0, "phi0")
    om = as_finite_float(omega, "omega")
    T = as_positive_float(horizon, "horizon")
    m = as_positive_float(mass, "mass")
    if not callable(planned_thrust):
        raise InvalidInputError(f"planned_thrust must be callable (times -> thrusts), got {planned_thrust!r}")
    bp = None if breakpoints is None else as_finite_array(breakpoints, "breakpoints").reshape(-1)
    d = np.zeros(3) if disturbance is None else as_finite_array(disturbance, "disturbance", (3,))
    tau, w = _quadrature(T, bp)
    f = _evaluate_thrust(planned_thrust, tau)
    ph = ph0 + om * tau
    hy = f * np.sin(ph) / m
    hz = f * np.cos(ph) / m
    rem = T - tau
    iy, iz = float(w @ hy), float(w @ hz)
    jy, jz = float(w @ (rem * hy)), float(w @ (rem * hz))
    x0 = np.array([x[1], x[4], x[2], x[5]])
    x_target = np.array([
        xt[1] + jy - 0.5 * d[1] * T * T,
        xt[4] + iy - d[1] * T,
        xt[2] - jz + 0.5 * (GRAVITY - d[2]) * T * T,
        xt[5] - iz + (GRAVITY - d[2]) * T,
    ])
    return x0, x_target


# --------------------------------------------------------------------------------------------------
# the regulator
# --------------------------------------------------------------------------------------------------

class RegulatorStatus(enum.StrEnum):
    """What :meth:`ThrustRegulator.command` did this cycle (non-error outcomes; it never raises)."""

    #: ``f_o`` solved and applied: ``thrust = f_p + f_o``.
    REGULATED = "regulated"
    #: ``method="at"`` (the paper's AT baseline): ``thrust = f_p``, no solve.
    PASSTHROUGH = "passthrough"
    #: No plan or no trajectory: ``thrust = m g`` (hover), ``f_p`` and ``f_o`` reported as nan and 0.
    NO_PLAN = "no_plan"
    #: No usable horizon: ``T_F <= min_horizon`` (roll at or past phi_s), ``T_F > MAX_HORIZON``,
    #: ``|omega_bar| < OMEGA_TOL``, or less than ``MIN_REMAINING_PLAN`` of the plan left.  ``f_o = 0``.
    NO_HORIZON = "no_horizon"
    #: The f_o bounds clipped to keep ``f_p + f_o`` in ``[0, max_thrust]`` are empty or narrower
    #: than ``BOUNDS_TOL``.  ``f_o = 0``.
    BOUNDS_EMPTY = "bounds_empty"
    #: A non-finite or malformed input (time, state, roll, surface): ``f_o = 0``, ``thrust = f_p``
    #: if it could be formed, else ``m g``.
    INVALID_INPUT = "invalid_input"
    #: Setting up or solving the problem raised (a plan or surface object that misbehaves, or the
    #: solver) or gave a non-finite ``f_o``: ``f_o = 0``, ``thrust = f_p`` if it could be formed,
    #: else ``m g``; ``reason`` names the exception.
    FAILED = "failed"


@dataclass(frozen=True)
class ThrustCommand:
    """One cycle's thrust command (result of :meth:`ThrustRegulator.command`).

    Attributes
    ----------
    thrust : N
        Collective thrust to hold over the next control period, ``f_p + f_o``
        (``m g`` when there is no plan).
    f_o : N
        The compensation: the mean of the optimal ``f_o`` over the next control
        period (0 unless ``status`` is ``REGULATED``).
    f_p : N
        Planned thrust at the current time (nan when there is no plan or no valid time).
    schedule : ThrustSchedule or None
        The solved bang-bang schedule (relative time), ``None`` unless regulated.
    status : RegulatorStatus
    horizon : s
        ``T_F`` of this cycle (nan when it was not formed).
    reason : str
        Human-readable detail ("" when regulated without clipping).

    Properties ``certified`` and ``gap`` pass on the schedule's certificate
    (:class:`~lodwlib.thrust.ThrustSchedule`).
    """

    thrust: float
    f_o: float
    f_p: float
    schedule: ThrustSchedule | None
    status: RegulatorStatus
    horizon: float
    reason: str = ""

    @property
    def certified(self) -> bool:
        """Whether ``f_o`` comes from a schedule certified globally optimal (``False`` unless regulated)."""
        return self.schedule is not None and bool(self.schedule.certified)

    @property
    def gap(self) -> float:
        """Bound of the schedule's excess cost over the optimum (``cost`` units; nan unless regulated)."""
        return float(self.schedule.gap) if self.schedule is not None else math.nan


class _Surface(Protocol):
    @property
    def inclination(self) -> float: ...

    def state_at(self, t: float) -> tuple[np.ndarray, np.ndarray]: ...


def _planar_thrust_accel(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(c_y, c_z) = (a_y, a_z + g)`` of accelerations ``(..., 3)``."""
    return a[..., 1], a[..., 2] + GRAVITY


@dataclass(frozen=True)
class ThrustRegulator:
    """Receding-horizon thrust regulator of Section IV (``method="tr"``) or the AT baseline (``"at"``).

    Parameters
    ----------
    mass : kg
        Nominal mass used by the model (``f_p = m |a + g e3|``, ``B(t)``).
    f_low, f_high : N
        Bounds ``[f_ol, f_ou]`` of ``f_o`` (``f_low < f_high``); clipped each cycle (see
        :meth:`command`).
    weights : (4,)
        Diagonal of ``Gamma`` on ``[y, v_y, z, v_z]`` errors, all > 0.
    control_period : s
        The loop period (30 Hz default); the command is the mean of ``f_o`` over it.
    max_thrust : N, optional
        Upper bound of ``f_p + f_o``; default ``VehicleLimits().thrust_to_weight * mass * g``.
    scan : ScanSpec, optional
        Supplies ``l``, ``v_n``, ``v_tau`` of the terminal state (eq. 1); default ``ScanSpec()``.
    method : {"tr", "at"}
        ``"tr"``: thrust regulation; ``"at"``: the baseline, ``thrust = f_p``.
    thrust_lead : s
        ``f_p`` is the plan's thrust this much ahead of the current time, in the command
        (``f_p(t + thrust_lead) + f_o``) and in the model (``f_p(t + thrust_lead + tau)``).
        A loop that commands the planned roll ahead to make up for its attitude lag sets
        the same lead here, so that the model predicts the thrust the loop applies.
    min_horizon : s
        ``T_F`` at or below this gives no horizon (``f_o = 0``); default :data:`MIN_HORIZON`.
        A loop may set its control period: the command is held that long, so a shorter
        horizon would be held past its own end.
    strict : bool
        For tests: re-raise what :meth:`command` would otherwise report as an internal failure
        (an exception from the plan, the surface or the solver, or a non-finite ``f_o``, raised as
        :class:`~lodwlib.errors.LodwError`) instead of returning a ``FAILED`` (or, for a plan whose
        ``trajectory`` raises, ``NO_PLAN``) command.  Invalid inputs still give ``INVALID_INPUT``.
        Default ``False``: the loop never raises.

    Raises
    ------
    InvalidInputError
        For any invalid argument (named).
    """

    mass: float
    f_low: float
    f_high: float
    weights: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    control_period: float = 1.0 / 30.0
    max_thrust: float | None = None
    scan: ScanSpec | None = None
    method: str = "tr"
    thrust_lead: float = 0.0
    min_horizon: float = MIN_HORIZON
    strict: bool = False

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "mass", as_positive_float(self.mass, "mass"))
        s(self, "f_low", as_finite_float(self.f_low, "f_low"))
        s(self, "f_high", as_finite_float(self.f_high, "f_high"))
        if not self.f_low < self.f_high:
            raise InvalidInputError(f"f_low must be < f_high, got {self.f_low:g} and {self.f_high:g}")
        w = as_finite_array(self.weights, "weights", (4,))
        if np.any(w <= 0.0):
            raise InvalidInputError(f"weights must be > 0, got {w.tolist()}")
        s(self, "weights", tuple(float(v) for v in w))
        s(self, "control_period", as_positive_float(self.control_period, "control_period"))
        if self.max_thrust is None:
            s(self, "max_thrust", VehicleLimits().thrust_to_weight * self.mass * GRAVITY)
        else:
            s(self, "max_thrust", as_positive_float(self.max_thrust, "max_thrust"))
        if self.scan is None:
            s(self, "scan", ScanSpec())
        elif not isinstance(self.scan, ScanSpec):
            raise InvalidInputError(f"scan must be a ScanSpec or None, got {type(self.scan).__name__}")
        if not isinstance(self.method, str) or self.method not in _METHODS:
            raise InvalidInputError(f"method must be one of {list(_METHODS)}, got {self.method!r}")
        s(self, "thrust_lead", as_finite_float(self.thrust_lead, "thrust_lead", 0.0, 1.0))
        s(self, "min_horizon", as_positive_float(self.min_horizon, "min_horizon", MAX_HORIZON))
        if not isinstance(self.strict, bool):
            raise InvalidInputError(f"strict must be True or False, got {self.strict!r}")

    @property
    def hover_thrust(self) -> float:
        """``m g`` (N): the command when there is no plan."""
        return self.mass * GRAVITY

    def planned_thrust(self, trajectory: Any, t: float | np.ndarray) -> np.ndarray:
        """``f_p = m sqrt(a_y^2 + (a_z + g)^2)`` (N) of ``trajectory`` at absolute time(s) ``t``.

        After the trajectory's end its acceleration (and so ``f_p``) is held.
        """
        a = trajectory.sample(np.asarray(t, dtype=np.float64))[2]
        cy, cz = _planar_thrust_accel(a)
        return self.mass * np.hypot(cy, cz)

    def _thrust_range(self, traj: Any, t: float, horizon: float, knots: np.ndarray) -> tuple[float, float]:
        """Min and max of ``f_p`` over ``[t, t + horizon]`` (N), exactly.

        ``c = a + g e3`` is linear between phase knots, so ``|c|`` is convex there: its max is at a
        piece end, its min at a piece end or at the vertex ``-c.j/|j|^2``.  After the end of the
        trajectory ``c`` is constant.
        """
        edges = np.unique(np.concatenate([[t, t + horizon], knots[(knots > t) & (knots < t + horizon)]]))
        mids = 0.5 * (edges[:-1] + edges[1:])
        _, _, a_lo, _ = traj.sample(edges[:-1])
        _, _, _, j_mid = traj.sample(mids)
        cy, cz = _planar_thrust_accel(a_lo)
        jy, jz = j_mid[:, 1], j_mid[:, 2]
        jj = jy * jy + jz * jz
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(jj > 0.0, -(cy * jy + cz * jz) / jj, 0.0)
        s = np.clip(s, 0.0, np.diff(edges))
        vertex = self.mass * np.hypot(cy + jy * s, cz + jz * s)
        f = np.concatenate([self.planned_thrust(traj, edges), vertex])
        return float(f.min()), float(f.max())

    def _out(self, status: RegulatorStatus, reason: str, f_p: float = math.nan, horizon: float = math.nan,
             f_o: float = 0.0, schedule: ThrustSchedule | None = None) -> ThrustCommand:
        thrust = f_p + f_o if math.isfinite(f_p) else self.hover_thrust
        return ThrustCommand(thrust=float(thrust), f_o=float(f_o), f_p=float(f_p), schedule=schedule,
                             status=status, horizon=float(horizon), reason=reason)

    def _internal_error(self, t: float, reason: str, exc: BaseException | None) -> None:
        """Log an internal failure of :meth:`command` (warning); re-raise it when :attr:`strict`."""
        _log.warning("ThrustRegulator.command at t=%.6g s: %s", t, reason,
                     exc_info=exc if exc is not None and _log.isEnabledFor(logging.DEBUG) else None)
        if self.strict:
            if exc is not None:
                raise exc
            raise LodwError(f"ThrustRegulator.command at t={t:.6g} s: {reason}")

    def command(self, t: float, quad_state: object, roll: float, roll_rate: float | None, plan: Any,
                surface: _Surface, disturbance: object = None) -> ThrustCommand:
        """This cycle's thrust (receding horizon: re-solved from the current state every call).

        Parameters
        ----------
        t : s
            Current absolute time.
        quad_state : (9,)
            Measured state ``[p, v, a]`` (m, m/s, m/s^2); y, z, v_y, v_z are used.
        roll : rad
            Measured roll ``phi0``.
        roll_rate : rad/s or None
            Measured roll rate.  Checked for finiteness when given, but not used: the
            model's rate is the plan's average ``omega_bar`` (as in the paper).
        plan
            Anything with ``.trajectory`` (a :class:`~lodwlib.trajectory.Trajectory` in
            absolute time, or ``None``), e.g. the planner's ``PlanResult``.
        surface
            Anything with ``.inclination`` (``phi_s``, rad) and
            ``.state_at(t) -> (position (3,), velocity (3,))``, the predicted surface at
            absolute time ``t``.
        disturbance : (3,) m/s^2, optional
            Estimated external acceleration (drag, wind), held constant over the horizon in
            the model (see :func:`thrust_problem`); ``None``: the paper's model, without.

        Returns
        -------
        ThrustCommand

        Notes
        -----
        * ``phi_p(t) = atan2(-a_y, a_z + g)`` from the plan;
          ``omega_bar = (phi_p(end) - phi_p(t)) / (end - t)``;
          ``T_F = (phi_s - roll) / omega_bar``.
        * ``f_p(tau) = m |(a_y, a_z + g)|`` of the plan at ``t + thrust_lead + tau`` (held
          after its end).
        * Target: ``terminal_state_unchecked(*surface.state_at(t + T_F), phi_s, scan)``.
        * Bounds: ``[max(f_low, -min f_p), min(f_high, max_thrust - max f_p)]`` with the
          extrema of ``f_p`` over ``[0, T_F]``, so ``f_p + f_o`` stays in ``[0, max_thrust]``.
        * ``thrust = f_p(0) + mean of f_o over [0, min(control_period, T_F)]``.

        It never raises (unless :attr:`strict`): every failure is a status (see
        :class:`RegulatorStatus`).  Internal failures (an exception caught from the plan,
        the surface or the solver, a non-finite ``f_o``) are also logged as warnings on the
        ``lodwlib.regulator`` logger, with the traceback when it is enabled for DEBUG; normal
        statuses and invalid inputs are not logged.
        """
        try:
            tt = float(t)
        except (TypeError, ValueError):
            tt = math.nan
        try:
            traj = getattr(plan, "trajectory", None) if plan is not None else None
        except Exception as exc:  # a plan object whose property raises counts as no plan
            reason = f"the plan's trajectory raised {type(exc).__name__}: {exc}: hover thrust m g"
            self._internal_error(tt, reason, exc)
            return self._out(RegulatorStatus.NO_PLAN, reason)
        if traj is None:
            return self._out(RegulatorStatus.NO_PLAN, "no plan or no trajectory: hover thrust m g")
        if not math.isfinite(tt):
            return self._out(RegulatorStatus.INVALID_INPUT, f"t must be a finite time, got {t!r}")
        try:
            f_p_now = float(self.planned_thrust(traj, tt + self.thrust_lead))
        except Exception as exc:  # a plan object we do not control
            reason = f"cannot sample the plan: {type(exc).__name__}: {exc}"
            self._internal_error(tt, reason, exc)
            return self._out(RegulatorStatus.FAILED, reason)
        if not math.isfinite(f_p_now):
            return self._out(RegulatorStatus.INVALID_INPUT, "the plan's thrust at t is not finite")
        if self.method == "at":
            return self._out(RegulatorStatus.PASSTHROUGH, "AT baseline: thrust = f_p", f_p_now)
        try:
            cmd = self._regulate(tt, quad_state, roll, roll_rate, traj, surface, f_p_now, disturbance)
        except Exception as exc:  # the loop must keep flying: report, do not raise
            reason = f"{type(exc).__name__}: {exc}"
            self._internal_error(tt, reason, exc)
            return self._out(RegulatorStatus.FAILED, reason, f_p_now)
        if cmd.status is RegulatorStatus.FAILED:
            self._internal_error(tt, cmd.reason, None)
        return cmd

    def _regulate(self, t: float, quad_state: object, roll: float, roll_rate: float | None, traj: Any,
                  surface: _Surface, f_p_now: float, disturbance: object) -> ThrustCommand:
        bad = RegulatorStatus.INVALID_INPUT
        try:
            x = np.asarray(quad_state, dtype=np.float64)
        except (TypeError, ValueError):
            return self._out(bad, "quad_state is not an array of numbers", f_p_now)
        if x.shape != (9,) or not np.all(np.isfinite(x)):
            return self._out(bad, f"quad_state must be a finite (9,) state, got shape {x.shape}", f_p_now)
        phi0 = _finite_or_nan(roll)
        if not math.isfinite(phi0):
            return self._out(bad, f"roll must be finite, got {roll!r}", f_p_now)
        if roll_rate is not None and not math.isfinite(_finite_or_nan(roll_rate)):
            return self._out(bad, f"roll_rate must be finite or None, got {roll_rate!r}", f_p_now)
        if disturbance is not None:
            try:
                disturbance = as_finite_array(disturbance, "disturbance", (3,))
            except InvalidInputError as exc:
                return self._out(bad, str(exc), f_p_now)
        phi_s = _finite_or_nan(getattr(surface, "inclination", math.nan))
        if not 0.0 <= phi_s <= math.pi / 2:  # also catches NaN
            return self._out(bad, f"surface.inclination must be finite, in [0, pi/2], got {phi_s!r}", f_p_now)

        end = float(traj.end_time)
        remaining = end - t
        if not remaining >= MIN_REMAINING_PLAN:
            return self._out(RegulatorStatus.NO_HORIZON, f"{remaining:.3g} s of plan left: omega_bar undefined",
                             f_p_now)
        a_now, a_end = traj.sample(np.array([t, end]))[2]
        phi_p_now = math.atan2(-a_now[1], a_now[2] + GRAVITY)
        phi_p_end = math.atan2(-a_end[1], a_end[2] + GRAVITY)
        omega_bar = (phi_p_end - phi_p_now) / remaining
        if not abs(omega_bar) >= OMEGA_TOL:
            return self._out(RegulatorStatus.NO_HORIZON, f"|omega_bar| = {abs(omega_bar):.3g} rad/s < OMEGA_TOL",
                             f_p_now)
        T = (phi_s - phi0) / omega_bar
        if not T > self.min_horizon:
            return self._out(RegulatorStatus.NO_HORIZON, f"T_F = {T:.3g} s <= min_horizon (roll at or past phi_s)",
                             f_p_now, T)
        if T > MAX_HORIZON:
            return self._out(RegulatorStatus.NO_HORIZON, f"T_F = {T:.3g} s > MAX_HORIZON", f_p_now, T)

        p_s, v_s = surface.state_at(t + T)
        p_s = np.asarray(p_s, dtype=np.float64).reshape(-1)
        v_s = np.asarray(v_s, dtype=np.float64).reshape(-1)
        if p_s.shape != (3,) or v_s.shape != (3,) or not (np.all(np.isfinite(p_s)) and np.all(np.isfinite(v_s))):
            return self._out(bad, "surface.state_at must return finite (3,) position and velocity", f_p_now, T)
        assert self.scan is not None
        target = terminal_state_unchecked(p_s, v_s, phi_s, self.scan)

        knots = traj.knots
        t_p = t + self.thrust_lead  # the plan's time of f_p(0)
        fp_min, fp_max = self._thrust_range(traj, t_p, T, knots)
        lo = max(self.f_low, -fp_min)
        hi = min(self.f_high, float(self.max_thrust) - fp_max)  # type: ignore[arg-type]
        if not hi - lo > BOUNDS_TOL:
            return self._out(RegulatorStatus.BOUNDS_EMPTY,
                             f"f_o bounds clipped to [{lo:.4g}, {hi:.4g}] N (f_p in [{fp_min:.4g}, {fp_max:.4g}] N)",
                             f_p_now, T)
        reason = ""
        if lo > self.f_low or hi < self.f_high:
            reason = f"f_o bounds clipped to [{lo:.4g}, {hi:.4g}] N"

        def f_p(tau: np.ndarray) -> np.ndarray:
            return self.planned_thrust(traj, t_p + tau)

        x0, x_target = thrust_problem(x, target, phi0, omega_bar, T, self.mass, f_p, breakpoints=knots - t_p,
                                      disturbance=disturbance)
        schedule = solve_switching_times(x0, x_target, phi0, omega_bar, T, self.mass, lo, hi, weights=self.weights)
        f_o = schedule.average(0.0, min(self.control_period, T))
        if not math.isfinite(f_o):
            return self._out(RegulatorStatus.FAILED, "non-finite f_o from the solver", f_p_now, T)
        return self._out(RegulatorStatus.REGULATED, reason, f_p_now, T, f_o, schedule)


def _finite_or_nan(value: Any) -> float:
    if isinstance(value, bool):
        return math.nan
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan
