"""Algorithm 2: real-time planning and replanning through the LODWs, and the TE baseline.

Each call of :meth:`Planner.step` (30 Hz onboard) does:

1. **FindTime** - the minimal feasible rendezvous time ``T_f`` with the moving
   surface.  The terminal state depends on ``T_f`` through the prediction
   (constant velocity), so every candidate ``T_f`` gets its own terminal state
   ``x_T*`` (eq. 1, GetTerminalPoint) and its own shifted chain (Property 2).
   A candidate is feasible when the first segment, from the current state to
   the forward-nearest waypoint ``k`` (GetForwardNearestLODW, the dot-product
   test), is reachable in exactly ``T_f - k T`` (ruckig, ``minimum_duration``),
   stays above the ground, and passes the thrust-to-weight and body-rate
   post-check; when it fails, ``k - 1`` is tried.  The rest of the chain is
   reachable by construction; the shift preserves its jerk and acceleration,
   so its post-check is done once per library lookup, and its velocity limits
   and ground clearance are re-checked cheaply per candidate.  The search is
   warm-started from the last solved ``T_f`` (minus the elapsed time): if
   that is feasible, it walks down with doubling steps from
   :attr:`PlannerSettings.scan_step` until a candidate fails; if not, it
   scans up with that step, at most :attr:`PlannerSettings.max_delay` past
   the last rendezvous.  Cold (no last plan), it scans up from
   :attr:`PlannerSettings.min_time`; in the polynomial family a scan up
   decides :attr:`PlannerSettings.scan_batch` points at a time by one batch
   proof first and skips those it proves infeasible (the same answer, cheaper
   where a cold scan rejects its first ~20 points).  The bracket found is refined by
   bisection to :attr:`PlannerSettings.time_tol`; all of it within
   :attr:`PlannerSettings.time_budget`.  Feasibility is not monotone in
   ``T_f`` (ruckig's blocked intervals), so this finds the first feasible
   time of the scan, to the tolerance: the paper's "minimal feasible time"
   in the sense of its multimodal search.
2. **PiecewisePlan** - every segment with ruckig (the first with
   ``T_f - k T``, the waypoint links with ``T``), concatenated into a
   :class:`~lodwlib.trajectory.Trajectory` and post-checked as a whole.
3. When FindTime fails: the **approximate complementary planner** (eqs.
   virtual start point, two-end errors, virtual terminal point, sigmoid
   weights) transforms the last solved trajectory towards the updated target;
   the TE baseline (and OW with ``complementary=False``) keeps the last solved
   trajectory instead.
4. When the remaining time of the committed plan is below ``T_eps`` the
   **attitude stage** begins: the plan is frozen and handed over to thrust
   regulation (Section IV).  The plan frozen is the last one flown (the paper's
   output ``x(t)``: after complementary steps, the transformed trajectory with
   the updated target), not the last solved one.

``method="te"`` is the two-end baseline: the same FindTime and segment
planning with no waypoints (current state straight to the predicted terminal
state).  Time is absolute everywhere.

The segments are ruckig's (above) with ``PlannerSettings(family="ruckig")``; in
the default family (``"polynomial"``) every segment is instead the
minimum-jerk quintic between its end states (:func:`lodwlib.polynomial.quintic`),
feasible when the whole quintic keeps the velocity and acceleration box, the
ground clearance, the thrust-to-weight and the body rate
(:class:`lodwlib.polynomial.SegmentLimits`), concatenated into a
:class:`~lodwlib.trajectory.PolynomialTrajectory`.  FindTime, the chain
shifts, the complementary planner and the attitude stage are the same.
"""

from __future__ import annotations

import enum
import logging
import math
import time as _time
from collections import OrderedDict
from dataclasses import KW_ONLY, dataclass, field
from typing import Any, ClassVar

import numpy as np

from . import _ruckig, polynomial
from ._validation import as_finite_float, as_normal, as_positive_float
from .config import SettingsBase, VehicleLimits, resolve
from .constants import DURATION_TOL
from .dynamics import (
    CANONICAL_HEADING,
    heading_unchecked,
    local_normal_unchecked,
    rotate_states,
    shift_waypoints_unchecked,
    tangent_unchecked,
    terminal_state_frame_unchecked,
    terminal_state_unchecked,
    transition_matrix,
    yaw_matrix,
)
from .errors import InvalidInputError, LodwError
from .library import Library
from .trajectory import PiecewiseTrajectory, PolynomialTrajectory, Trajectory

__all__ = ["FAMILIES", "PlanResult", "PlanStatus", "Planner", "PlannerSettings", "SurfacePrediction",
           "complementary_shift"]

#: Trajectory families of the segments (:attr:`PlannerSettings.family`): ruckig's jerk-limited
#: time-optimal profiles, or the minimum-jerk quintics of :mod:`lodwlib.polynomial`.
FAMILIES = ("ruckig", "polynomial")

#: Shortest first segment (s): ``k`` is capped so that ``T_f - k T`` is at least this.
MIN_FIRST_SEGMENT: float = 1e-3
#: Library lookups are cached per (inclination, height rounded to this many metres[, speed]).
CACHE_HEIGHT_QUANTUM: float = 0.05
#: Inclination quantum (rad) of the lookup cache key.  The library is queried at the quantised
#: inclination and Property 2 carries the chain to the exact target (an acceleration shift of at
#: most ``g sin(quantum / 2)``, 0.09 m/s^2), so a detector's normal jitter reuses the cached chain.
CACHE_INCLINATION_QUANTUM: float = math.radians(1.0)
#: Speed-axis quantum (m/s) of the lookup cache key (libraries with a surface-speed axis).
CACHE_SPEED_QUANTUM: float = 0.01
#: An acceleration shift (m/s^2) of a cached chain below this is treated as none (rounding of the
#: quantised inclination): the fast checks on the stored extrema then apply.
ACCEL_SHIFT_TOL: float = 1e-9
#: Library lookups kept in the cache.
CACHE_SIZE: int = 64
#: Largest :attr:`PlannerSettings.scan_batch` (a scan of ``max_time / scan_step`` points at most).
MAX_SCAN_BATCH: int = 1000
#: The planner's logger: internal errors caught by :meth:`Planner.step` are logged here as warnings.
logger = logging.getLogger(__name__)


class PlanStatus(enum.StrEnum):
    """What :meth:`Planner.step` did."""

    #: FindTime succeeded; a new trajectory through the LODWs (or, for TE, straight to the target).
    PLANNED = "planned"
    #: FindTime failed; the complementary planner transformed the last solved trajectory.
    COMPLEMENTARY = "complementary"
    #: FindTime failed (or the input was unusable); the last solved trajectory is kept unchanged
    #: (the TE baseline's behaviour, and OW's with ``complementary=False``).
    KEPT = "kept"
    #: ``T_f < T_eps``: the plan is frozen and thrust regulation takes over.
    ATTITUDE_STAGE = "attitude_stage"
    #: No usable plan yet (``trajectory`` is ``None``); ``reason`` says why.
    HOLD = "hold"


@dataclass(frozen=True)
class PlannerSettings(SettingsBase):
    """Parameters of Algorithm 2.

    Parameters
    ----------
    T_eps : s
        ``T_eps``: below this remaining time the attitude stage begins (Section IV).
    k_T : 1/s
        Gain of the sigmoid weight ``lambda_1 = 1 - 1 / (1 + exp(-k_T (T_f - T_o)))``
        of the complementary planner (eq. lamdasigmoid).
    T_o : s
        Centre of that sigmoid: at ``T_f = T_o`` the virtual terminal point weighs the
        terminal and start errors equally; far from the target (``T_f >> T_o``)
        the start error dominates (the prediction is poor), near it the terminal error.
    min_time, max_time : s
        FindTime's bracket for ``T_f``.
    scan_step : s
        Step of FindTime's scan.
    time_tol : s
        FindTime refines the minimal feasible ``T_f`` by bisection to this.
    max_delay : s
        Warm-started FindTime only accepts a rendezvous at most this much later
        (in absolute time) than the last solved one; a later one would be a
        different manoeuvre, so FindTime fails instead (the complementary
        planner or the last trajectory takes over).  Ruckig trajectories end in
        a max-jerk phase whose remainder is time-optimal, so re-solving the
        tail exactly becomes infeasible near the end even with perfect tracking
        (the exact-duration reachable set collapses to a point); without this
        bound FindTime would jump to a far later family of solutions there.
    scan_batch : int
        FindTime's scan up, after its first point, takes this many points at a time and skips those
        one batch proves infeasible (a sample of each first segment they would try violates a
        linear limit: :meth:`lodwlib.polynomial.SegmentLimits.proven_violated`), so a cold scan
        from ``min_time``, which rejects some 20 points, decides most of them at once.  The
        polynomial family only; the answer is the same for any value (``0`` or ``1``: each point
        alone).
    time_budget : s or None
        Wall-clock budget of one FindTime; when it runs out, the smallest feasible
        ``T_f`` found so far is taken (or FindTime fails).  ``None``: no budget
        (deterministic; simulations use it).
    family : {"ruckig", "polynomial"}
        The trajectory family of every segment (the first one and the waypoint links):
        ``"ruckig"``, jerk-limited profiles of exactly the requested duration (the oracle the
        library was built with; a segment is feasible when ruckig reaches it in that time);
        ``"polynomial"`` (the default: on the realistic px4 plant it flies far better, see
        ``docs/simulation.md``), the minimum-jerk quintic with both end states fixed
        (:func:`lodwlib.polynomial.quintic`, the polynomial segments of the paper's references),
        feasible when the whole segment keeps the velocity and acceleration box, the ground
        clearance, the thrust-to-weight and the body rate (no jerk bound).
    """

    T_eps: float = 0.25
    k_T: float = 4.0
    T_o: float = 1.0
    min_time: float = 0.05
    max_time: float = 8.0
    scan_step: float = 0.1
    time_tol: float = 0.01
    max_delay: float = 0.5
    scan_batch: int = 8
    time_budget: float | None = 0.02
    family: str = "polynomial"

    _table: ClassVar[str] = "planner"

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "T_eps", as_finite_float(self.T_eps, "T_eps", 0.0, 10.0))
        s(self, "k_T", as_positive_float(self.k_T, "k_T", 1e3))
        s(self, "T_o", as_finite_float(self.T_o, "T_o", 0.0, 100.0))
        s(self, "min_time", as_positive_float(self.min_time, "min_time", 100.0))
        s(self, "max_time", as_positive_float(self.max_time, "max_time", 100.0))
        if self.max_time <= self.min_time:
            raise InvalidInputError(f"max_time must be > min_time, got {self.max_time:g} <= {self.min_time:g}")
        s(self, "scan_step", as_positive_float(self.scan_step, "scan_step", 10.0))
        s(self, "time_tol", as_positive_float(self.time_tol, "time_tol", 10.0))
        s(self, "max_delay", as_positive_float(self.max_delay, "max_delay", 100.0))
        n = self.scan_batch
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or not 0 <= int(n) <= MAX_SCAN_BATCH:
            raise InvalidInputError(f"scan_batch must be an integer in [0, {MAX_SCAN_BATCH}], got {n!r}")
        s(self, "scan_batch", int(n))
        if self.time_budget is not None:
            s(self, "time_budget", as_positive_float(self.time_budget, "time_budget", 10.0))
        if self.family not in FAMILIES:
            raise InvalidInputError(f"family must be one of {list(FAMILIES)}, got {self.family!r}")

    def sigmoid_weight(self, T_f: float) -> float:
        """``lambda_1`` of eq. (lamdasigmoid) for a remaining time ``T_f`` (s)."""
        x = -self.k_T * (T_f - self.T_o)
        return 1.0 - 1.0 / (1.0 + math.exp(min(x, 700.0)))


@dataclass(frozen=True)
class SurfacePrediction:
    """A detected surface and its prediction (constant velocity, or a constant yaw rate).

    Parameters
    ----------
    time : s
        Absolute time of the detection.
    position : (3,) m
        Contact point ``p_s`` at ``time``.
    velocity : (3,) m/s
        Surface velocity at ``time`` (constant, as in the paper, when ``yaw_rate == 0``).
    inclination : rad, optional
        ``phi_s`` in ``[0, pi/2]`` of a surface at the canonical heading (car along +Y,
        ``Z_s = (0, -sin phi_s, cos phi_s)``).
    position_std, velocity_std : (3,), optional
        Standard deviations of the detection (informational: the planner uses
        the mean; a simulation may use them).
    normal : (3,), optional, keyword
        Instead of ``inclination``: the unit outward normal ``Z_s`` at ``time``, any heading
        (``n_z >= 0``; a flat roof ``(0, 0, 1)`` is valid).  Exactly one of the two is given.
    yaw_rate : rad/s, keyword
        A turning car: its velocity and normal rotate about z at this rate, and the
        position follows the arc (:meth:`state_at`).  ``0``: straight line.

    Attributes
    ----------
    normal : (3,)
        Always set (from ``inclination``: the canonical normal).
    inclination : rad
        Always set (from ``normal``: ``acos(n_z)``).
    heading : rad
        ``psi`` at ``time`` (:func:`lodwlib.dynamics.surface_heading`; ``pi/2`` for ``inclination``).
    canonical : bool
        Built from ``inclination`` with no yaw rate: eq. (1) is evaluated in its canonical
        form (the arithmetic of the paper's frame, bitwise as before headings existed).

    Values are stored as given (as float arrays); :meth:`Planner.step` checks
    them and answers ``HOLD`` for NaN/inf rather than raising in the loop.  A finite
    ``normal`` is checked here: a downward or non-unit one raises
    :class:`~lodwlib.errors.InvalidInputError`.
    """

    time: float
    position: np.ndarray
    velocity: np.ndarray
    inclination: float = None  # type: ignore[assignment]  # None: given by the normal (set from it)
    position_std: np.ndarray | None = None
    velocity_std: np.ndarray | None = None
    _: KW_ONLY
    normal: np.ndarray = None  # type: ignore[assignment]  # None: given by the inclination (set from it)
    yaw_rate: float = 0.0
    heading: float = field(init=False)
    #: built from ``inclination`` with ``yaw_rate == 0``: eq. (1) in its canonical (bitwise old) form
    canonical: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        s = object.__setattr__
        if (self.inclination is None) == (self.normal is None):
            raise InvalidInputError("give exactly one of inclination and normal")
        from_inclination = self.normal is None
        for name in ("position", "velocity", "position_std", "velocity_std", "normal"):
            value = getattr(self, name)
            if value is None:
                continue
            try:
                arr = np.array(value, dtype=np.float64).reshape(3)
            except (TypeError, ValueError) as exc:
                raise InvalidInputError(f"{name} must be 3 real numbers, got {value!r}") from exc
            arr.flags.writeable = False
            s(self, name, arr)
        for name in ("time", "inclination", "yaw_rate"):
            if getattr(self, name) is None:
                continue
            try:
                s(self, name, float(getattr(self, name)))
            except (TypeError, ValueError) as exc:
                raise InvalidInputError(f"{name} must be a real number, got {getattr(self, name)!r}") from exc
        if self.normal is None:
            phi = self.inclination
            n = np.array([0.0, -math.sin(phi), math.cos(phi)]) if math.isfinite(phi) else np.full(3, math.nan)
            n.flags.writeable = False
            s(self, "normal", n)
            s(self, "heading", CANONICAL_HEADING)
        elif np.all(np.isfinite(self.normal)):
            n = as_normal(self.normal, "normal")
            s(self, "inclination", math.acos(min(max(float(n[2]), 0.0), 1.0)))
            v = self.velocity if np.all(np.isfinite(self.velocity)) else None
            s(self, "heading", heading_unchecked(n, v))
        else:
            s(self, "inclination", math.nan)
            s(self, "heading", math.nan)
        s(self, "canonical", from_inclination and self.yaw_rate == 0.0)

    def state_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Predicted contact point and velocity at absolute time ``t`` (s): ``(3,)``, ``(3,)``.

        With ``yaw_rate = w`` the velocity is ``Rz(w tau) v`` (``tau = t - time``) and the
        position its exact integral ``p + [S(tau) v_xy, tau v_z]``, ``S = [[sin, cos - 1],
        [1 - cos, sin]](w tau) / w``; with ``w = 0`` the straight line ``p + v tau``.
        """
        tau = t - self.time
        w = self.yaw_rate
        if w == 0.0:
            return self.position + self.velocity * tau, self.velocity
        th = w * tau
        c, sn = math.cos(th), math.sin(th)
        a = sn / w  # int_0^tau cos(w s) ds
        b = 2.0 * math.sin(0.5 * th) ** 2 / w  # int_0^tau sin(w s) ds, without the cancellation of 1 - cos
        vx, vy, vz = (float(x) for x in self.velocity)
        p = self.position + np.array([a * vx - b * vy, b * vx + a * vy, tau * vz])
        return p, np.array([c * vx - sn * vy, sn * vx + c * vy, vz])

    def normal_at(self, t: float) -> np.ndarray:
        """Predicted unit normal at absolute time ``t`` (s), ``(3,)``: ``Rz(yaw_rate (t - time)) normal``."""
        if self.yaw_rate == 0.0:
            return self.normal
        return yaw_matrix(self.yaw_rate * (t - self.time)) @ self.normal

    def heading_at(self, t: float) -> float:
        """Predicted heading at absolute time ``t`` (rad): ``heading + yaw_rate (t - time)``."""
        return self.heading if self.yaw_rate == 0.0 else self.heading + self.yaw_rate * (t - self.time)

    def heading_frame(self) -> tuple[float, SurfacePrediction]:
        """The yaw ``psi - pi/2`` (rad, in ``[-pi, pi]``) of the heading frame, and this prediction seen in it.

        In that frame the heading is exactly ``pi/2`` and, when the heading is the normal's
        own, the normal is exactly ``(0, -|n_xy|, n_z)`` (see
        :func:`lodwlib.dynamics.local_normal_unchecked`).  Returns ``(0.0, self)`` at the
        canonical heading.
        """
        yaw = math.remainder(self.heading - CANONICAL_HEADING, 2.0 * math.pi)
        if yaw == 0.0:
            return 0.0, self
        out = self.rotated(yaw)
        object.__setattr__(out, "heading", CANONICAL_HEADING)
        n = local_normal_unchecked(self.normal, yaw_matrix(yaw))
        n.flags.writeable = False
        object.__setattr__(out, "normal", n)
        return yaw, out

    def rotated(self, yaw: float) -> SurfacePrediction:
        """The same prediction seen in a frame rotated by ``-yaw`` about z (rad).

        Position, velocity and normal are multiplied by ``Rz(yaw)^T`` and the heading
        decreases by ``yaw`` (wrapped to ``[-pi, pi]``); the inclination and the stds are kept (the stds are per axis
        and only informational).
        """
        rot = yaw_matrix(yaw)
        out = SurfacePrediction(self.time, rot.T @ self.position, rot.T @ self.velocity,
                                position_std=self.position_std, velocity_std=self.velocity_std,
                                normal=rot.T @ self.normal, yaw_rate=self.yaw_rate)
        object.__setattr__(out, "inclination", self.inclination)
        object.__setattr__(out, "heading", math.remainder(self.heading - yaw, 2.0 * math.pi))
        return out


@dataclass(frozen=True)
class PlanResult:
    """What :meth:`Planner.step` returns.

    Attributes
    ----------
    status : PlanStatus
    reason : str
        Why (empty for a plain ``PLANNED``); also notes a start outside the limits.
    trajectory : PiecewiseTrajectory or None
        Absolute time (a :class:`~lodwlib.trajectory.Trajectory` in the ruckig family, a
        :class:`~lodwlib.trajectory.PolynomialTrajectory` in the polynomial one); ``None`` only
        for ``HOLD``.
    time : s
        The ``t`` of the step.
    T_f : s
        Remaining time to the rendezvous, ``end_time - time`` (``nan`` for ``HOLD``).
    k : int
        Index of the forward-nearest LODW the first segment goes to (0: straight to the
        target; always 0 for TE); of the last solved plan when FindTime failed; -1 for ``HOLD``.
    waypoints : (k+1, 9)
        The shifted waypoints used, ``waypoints[0]`` the terminal state ``x_T*``,
        ``waypoints[i]`` the one ``i`` segments before it (empty for ``HOLD``).
    target : (9,) or None
        The terminal state the trajectory ends in (for ``COMPLEMENTARY``: the virtual
        terminal point).
    ruckig_calls : int
        Segments computed in this step (ruckig calculations; quintic solves in the polynomial
        family).
    state_outside_limits : bool
        The current state was outside the box limits (or bound to leave them: a
        velocity that overshoots its bound while the acceleration is brought to
        zero at full jerk), or below the ground clearance; it was still planned
        from (ruckig brings it back).
    frame_yaw : rad
        Yaw of the heading frame the trajectory was planned in, to the world
        (``Trajectory.yaw``; ``0`` for the canonical heading and for ``HOLD``).  The
        trajectory, ``waypoints`` and ``target`` are world frame; ``VehicleLimits``
        axes bound them in that frame (world rotated by ``frame_yaw``).
    """

    status: PlanStatus
    reason: str
    trajectory: PiecewiseTrajectory | None
    time: float
    T_f: float
    k: int
    waypoints: np.ndarray
    target: np.ndarray | None
    ruckig_calls: int
    state_outside_limits: bool = False
    frame_yaw: float = 0.0

    @property
    def end_time(self) -> float:
        """Absolute end of the trajectory (s; ``nan`` for ``HOLD``)."""
        return self.trajectory.end_time if self.trajectory is not None else math.nan


@dataclass(frozen=True)
class _Chain:
    """A library chain with what FindTime needs per link (cached per lookup)."""

    states: np.ndarray  # (N+1, 9)
    link_ok: np.ndarray  # (N,) bool: link i (states[i+1] -> states[i]) reachable in T and post-checked
    vel_lo_upto: np.ndarray  # (N, 3): row i the velocity minima over links 0..i
    vel_hi_upto: np.ndarray  # (N, 3): the maxima
    acc_lo_upto: np.ndarray  # (N, 3): row i the acceleration minima over links 0..i (exact)
    acc_hi_upto: np.ndarray  # (N, 3): the maxima
    phases: np.ndarray  # (M, 6) constant-jerk phases of the links, by link: axis, v0, a0, jerk, duration, s0
    phase_end: np.ndarray  # (N,) row i: the number of phase rows of links 0..i
    z_lo: tuple  # (N,) lowest z of each link
    cover: np.ndarray
    velocity: np.ndarray | None = None  # polynomial family: (N, 3, D) power coefficients of the links' velocity


@dataclass(frozen=True)
class _Candidate:
    T_f: float
    k: int
    waypoints: np.ndarray  # (k+1, 9)
    first: Any  # the first segment (relative start 0): axis phases (ruckig), or (3, D+1) Taylor form (polynomial)


@dataclass
class _Solved:
    trajectory: PiecewiseTrajectory
    k: int
    waypoints: np.ndarray
    target: np.ndarray


def phase_extrema(rows: np.ndarray, dv0: Any, da: Any, per_row: bool = False) -> tuple:
    """Velocity and acceleration extrema of constant-jerk phases moved by a free-motion shift.

    ``rows`` ``(M, 6)``: axis, ``v0``, ``a0``, jerk ``j``, duration ``h``, ``s0`` (see
    :meth:`Planner._link_checks`).  The shift adds ``dv0`` to each phase's start velocity and
    ``da`` to its acceleration (scalars or ``(M,)``); in a phase ``a(tau) = a0 + da + j tau`` and
    ``v(tau) = v0 + dv0 + (a0 + da) tau + j tau^2 / 2``, so the velocity is extreme at the
    phase's ends or at ``tau* = -(a0 + da) / j`` inside it.  Returns the minima and maxima of
    ``v`` and ``a``: over all rows, or per row with ``per_row``.
    """
    v0 = rows[:, 1] + dv0
    a0 = rows[:, 2] + da
    j, h = rows[:, 3], rows[:, 4]
    v1 = v0 + h * (a0 + 0.5 * h * j)
    a1 = a0 + h * j
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(j != 0.0, -a0 / j, -1.0)
    inside = (tau > 0.0) & (tau < h)
    vv = np.where(inside, v0 + 0.5 * a0 * np.where(inside, tau, 0.0), v0)  # v(tau*) = v0 + a0 tau*/2
    v_lo = np.minimum(np.minimum(v0, v1), vv)
    v_hi = np.maximum(np.maximum(v0, v1), vv)
    a_lo, a_hi = np.minimum(a0, a1), np.maximum(a0, a1)
    if per_row:
        return v_lo, v_hi, a_lo, a_hi
    return float(v_lo.min()), float(v_hi.max()), float(a_lo.min()), float(a_hi.max())


def forward_nearest(positions: np.ndarray, p_q: np.ndarray) -> int:
    """GetForwardNearestLODW: the first ``i`` with ``(p_wi - p_q) . (p_w(i-1) - p_wi) < 0`` gives ``k = i-1``.

    ``positions`` is ``(N+1, 3)`` (row 0 the target); without a sign change ``k = N``.
    """
    w = positions[1:]
    dots = np.einsum("ij,ij->i", w - p_q, positions[:-1] - w)
    neg = np.nonzero(dots < 0.0)[0]
    return int(neg[0]) if neg.size else positions.shape[0] - 1


class Planner:
    """The real-time planner (Algorithm 2) with OW waypoints, or the TE baseline.

    Parameters
    ----------
    library : Library, optional
        LODW library (default: the shipped one, :meth:`Library.open`).  Its spec
        supplies ``T``, ``N`` and the terminal-state parameters ``l, v_n, v_tau``
        for both methods.
    limits : VehicleLimits, optional
        Default: the library's own limits.
    method : {"ow", "te"}
        ``"ow"``: through the library's LODWs; ``"te"``: two-end baseline (no waypoints).
    complementary : bool, optional
        Use the complementary planner when FindTime fails.  Default: on for
        ``"ow"``, off for ``"te"`` (which keeps the last solved trajectory).
    settings : PlannerSettings, optional
    strict : bool, keyword
        Re-raise internal errors (a bug, not bad input) from :meth:`step` instead of
        answering ``HOLD``/``KEPT`` with ``internal error: ...`` (for tests).  Default off.

    Notes
    -----
    The planner keeps the last solved trajectory between steps (:meth:`reset`
    forgets it), in the world frame.  :meth:`step` never raises (unless ``strict``);
    an internal error it catches is logged as a warning on :data:`logger`.  Each step
    plans in the heading frame of its surface (:meth:`SurfacePrediction.heading_frame`):
    the quadrotor state and the surface are rotated into it, the library's canonical
    chains and the ``VehicleLimits`` axes apply there, and the trajectory is returned
    rotated back (``Trajectory.yaw``, ``PlanResult.frame_yaw``).  The paper writes the first
    segment's time as ``T_f - (k-1) T``; with ``waypoints[0]`` the target,
    ``T_f - k T`` is the consistent form and is used here.
    """

    def __init__(
        self,
        library: Library | None = None,
        limits: VehicleLimits | None = None,
        method: str = "ow",
        complementary: bool | None = None,
        settings: PlannerSettings | None = None,
        *,
        strict: bool = False,
    ) -> None:
        if method not in ("ow", "te"):
            raise InvalidInputError(f"method must be 'ow' or 'te', got {method!r}")
        if library is None:
            library = Library.open()
        elif not isinstance(library, Library):
            raise InvalidInputError(f"library must be a Library, got {type(library).__name__}")
        if complementary is not None and not isinstance(complementary, bool):
            raise InvalidInputError(f"complementary must be True, False or None, got {complementary!r}")
        if not isinstance(strict, bool):
            raise InvalidInputError(f"strict must be True or False, got {strict!r}")
        self.strict = strict
        self.library = library
        self.method = method
        self.limits: VehicleLimits = library.spec.limits if limits is None else resolve(limits, VehicleLimits,
                                                                                             "limits")
        self.settings: PlannerSettings = resolve(settings, PlannerSettings, "settings")
        self.complementary: bool = (method == "ow") if complementary is None else complementary
        self.scan = library.spec.scan
        self.segment_time: float = self.scan.segment_time
        self._vmax = np.asarray(self.limits.max_velocity)
        self._amax = np.asarray(self.limits.max_acceleration)
        self._amin = np.asarray(self.limits.min_acceleration)
        self._jmax = np.asarray(self.limits.max_jerk)
        spec = library.spec
        self._speed_direction = spec.speed_direction if spec.surface_speed is not None else None
        #: the trajectory family of the segments (``settings.family``)
        self.family: str = self.settings.family
        lim = self.limits
        #: the polynomial family's limits as polynomials (``None`` for ruckig)
        self._segments = polynomial.SegmentLimits(
            lim.max_velocity, lim.min_acceleration, lim.max_acceleration, lim.min_height, lim.thrust_to_weight,
            lim.max_body_rate) if self.family == "polynomial" else None
        self._cache: OrderedDict[tuple, _Chain | LodwError] = OrderedDict()
        #: library lookups made (cache misses) since construction
        self.cache_misses = 0
        self._last: _Solved | None = None  # the last solved trajectory (x_ls: the complementary planner transforms it)
        self._flown: _Solved | None = None  # the last trajectory returned (solved, transformed or kept)
        self._calls = 0

    def __repr__(self) -> str:
        family = "" if self.family == "ruckig" else f", family={self.family!r}"
        return (f"Planner(method={self.method!r}, complementary={self.complementary}{family}, "
                f"library={self.library!r})")

    def reset(self) -> None:
        """Forget the last solved trajectory (a new approach starts)."""
        self._last = self._flown = None

    # ------------------------------------------------------------------ public step
    def step(self, t: float, quad_state: Any, surface: SurfacePrediction) -> PlanResult:
        """One planning cycle at absolute time ``t``.

        Parameters
        ----------
        t : s
            Absolute time (the clock of ``surface.time`` and the trajectories).
        quad_state : (9,)
            Current quadrotor state ``[p, v, a]``.
        surface : SurfacePrediction

        Returns
        -------
        PlanResult
            Never raises: unusable input gives ``HOLD`` (or ``KEPT`` when a last
            solved trajectory exists) with a ``reason``.
        """
        self._calls = 0
        try:
            return self._step(t, quad_state, surface)
        except Exception as exc:  # the 30 Hz loop must never die (input problems are answered in _step)
            if self.strict:
                raise
            reason = f"internal error: {type(exc).__name__}: {exc}"
            logger.warning("Planner.step at t=%r: %s", t, reason, exc_info=logger.isEnabledFor(logging.DEBUG))
            when = t if isinstance(t, float) and math.isfinite(t) else math.nan
            return self._fallback(when, reason)

    # ------------------------------------------------------------------ helpers
    def _result(self, status: PlanStatus, reason: str, t: float, solved: _Solved | None,
                trajectory: PiecewiseTrajectory | None = None, target: np.ndarray | None = None,
                outside: bool = False) -> PlanResult:
        if solved is None:
            return PlanResult(status=status, reason=reason, trajectory=None, time=t, T_f=math.nan, k=-1,
                              waypoints=np.zeros((0, 9)), target=None, ruckig_calls=self._calls,
                              state_outside_limits=outside)
        traj = trajectory if trajectory is not None else solved.trajectory
        return PlanResult(status=status, reason=reason, trajectory=traj, time=t, T_f=traj.end_time - t,
                          k=solved.k, waypoints=solved.waypoints,
                          target=target if target is not None else solved.target, ruckig_calls=self._calls,
                          state_outside_limits=outside, frame_yaw=traj.yaw)

    def _fallback(self, t: float, reason: str, outside: bool = False) -> PlanResult:
        """No new plan: keep the last solved trajectory if there is one, else HOLD."""
        if self._last is None:
            return self._result(PlanStatus.HOLD, reason, t, None, outside=outside)
        self._flown = self._last
        return self._result(PlanStatus.KEPT, reason + "; keeping the last solved trajectory", t, self._last,
                            outside=outside)

    def _plan(self, x0: np.ndarray, x1: np.ndarray, duration: float) -> Any:
        self._calls += 1
        return _ruckig.plan(x0, x1, self.limits, duration)

    def _quintic(self, x0: np.ndarray, x1: np.ndarray, duration: float) -> np.ndarray:
        """The polynomial family's segment: ``(3, 6)`` Taylor form (:func:`lodwlib.polynomial.quintic`)."""
        self._calls += 1
        return polynomial.quintic(x0, x1, duration)

    def _post_check(self, traj: PiecewiseTrajectory) -> str | None:
        if self._segments is not None and isinstance(traj, PolynomialTrajectory):
            _, width, taylor = traj.pieces
            if self._segments.satisfied(taylor, width, ("thrust-to-weight", "body rate")).all():
                return None
        ttw, rate = traj.thrust_and_body_rate()
        if ttw > self.limits.thrust_to_weight:
            return f"thrust-to-weight {ttw:.2f} > {self.limits.thrust_to_weight:g}"
        if rate > self.limits.max_body_rate:
            return f"body rate {rate:.1f} rad/s > {self.limits.max_body_rate:g}"
        return None

    def _outside(self, x: np.ndarray) -> bool:
        """The state is outside the box (or must leave it: its velocity overshoots while the
        acceleration is brought to zero at full jerk), or below the ground clearance."""
        v, a = x[3:6], x[6:9]
        overshoot = v + a * np.abs(a) / (2.0 * self._jmax)
        return bool(np.any(np.abs(v) > self._vmax) or np.any(np.abs(overshoot) > self._vmax)
                    or np.any(a > self._amax) or np.any(a < self._amin) or x[2] < self.limits.min_height)

    # ------------------------------------------------------------------ the chain cache
    def _chain(self, p_s: np.ndarray, v_s: np.ndarray, phi: float) -> _Chain:
        """The library chain for this surface (cached; raises the lookup's LodwError).

        The key is quantised (height, inclination[, speed]) and the library is queried at
        the quantised values, so a jittering detection reuses the chain; Property 2 carries
        it to each candidate's exact target (with an acceleration part where the inclination
        differs), see :meth:`_links_ok`.
        """
        zq = round(float(p_s[2]) / CACHE_HEIGHT_QUANTUM)
        iq = round(phi / CACHE_INCLINATION_QUANTUM)
        direction = self._speed_direction
        sq = round(float(direction @ v_s) / CACHE_SPEED_QUANTUM) if direction is not None else None
        key = (iq, zq, sq)
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            if isinstance(hit, LodwError):
                raise hit
            return hit
        self.cache_misses += 1
        phi_q = min(max(iq * CACHE_INCLINATION_QUANTUM, 0.0), math.pi / 2)
        try:
            seq = self.library.lookup((0.0, 0.0, zq * CACHE_HEIGHT_QUANTUM), v_s, phi_q)
        except LodwError as exc:
            self._store(key, exc)
            raise
        chain = self._link_checks(np.array(seq.states), np.array(seq.cover))
        self._store(key, chain)
        return chain

    def _store(self, key: tuple, value: _Chain | LodwError) -> None:
        self._cache[key] = value
        if len(self._cache) > CACHE_SIZE:
            self._cache.popitem(last=False)

    def _link_checks(self, states: np.ndarray, cover: np.ndarray) -> _Chain:
        """Plan every link once; shifts keep its jerk, so its post-check holds for all shifts with ``d_a = 0``.

        Per link it keeps the constant-jerk phases of every axis (start velocity and
        acceleration, jerk, duration and ``s0``, the time before the target at the phase's
        start), from which the velocity and acceleration extrema are exact: the acceleration is
        linear in a phase, the velocity quadratic (extreme at the phase ends or where the
        acceleration crosses zero), also after a shift with ``d_a != 0``.
        """
        if self._segments is not None:
            return self._polynomial_link_checks(states, cover)
        n = states.shape[0] - 1
        T = self.segment_time
        ok = np.zeros(n, dtype=bool)
        zlo = np.full(n, -np.inf)
        rows: list[np.ndarray] = []
        ends = np.zeros(n, dtype=np.int64)
        for i in range(n):
            traj = self._plan(states[i + 1], states[i], T)
            if traj is not None and traj.duration <= T + DURATION_TOL:
                phases = _ruckig.axis_phases(traj, 0.0)
                ok[i] = self._post_check(Trajectory.from_phases([phases])) is None
                zlo[i] = traj.position_extrema[2].min
                for ax, (knots, starts, jerks) in enumerate(phases):
                    rows.append(np.column_stack([np.full(jerks.size, float(ax)), starts[:, 1], starts[:, 2], jerks,
                                                 np.diff(knots), (i + 1) * T - knots[:-1]]))
            ends[i] = sum(r.shape[0] for r in rows)
        table = np.vstack(rows) if rows else np.zeros((0, 6))
        vlo, vhi, alo, ahi = (np.full((n, 3), fill) for fill in (np.inf, -np.inf, np.inf, -np.inf))
        start = 0
        for i in range(n):  # per link (unreachable links have no rows and are rejected by link_ok first)
            part = table[start:ends[i]]
            start = ends[i]
            for ax in range(3):
                rows_ax = part[part[:, 0] == ax]
                if rows_ax.size:
                    v_lo, v_hi, a_lo, a_hi = phase_extrema(rows_ax, 0.0, 0.0)
                    vlo[i, ax], vhi[i, ax], alo[i, ax], ahi[i, ax] = v_lo, v_hi, a_lo, a_hi
        return _Chain(states=states, link_ok=ok, vel_lo_upto=np.minimum.accumulate(vlo),
                      vel_hi_upto=np.maximum.accumulate(vhi), acc_lo_upto=np.minimum.accumulate(alo),
                      acc_hi_upto=np.maximum.accumulate(ahi), phases=table, phase_end=ends,
                      z_lo=tuple(zlo.tolist()), cover=cover)

    def _polynomial_link_checks(self, states: np.ndarray, cover: np.ndarray) -> _Chain:
        """:meth:`_link_checks` in the polynomial family: every link is the quintic of duration ``T``.

        The quintic between two shifted waypoints is the shifted quintic (the shift is a
        quadratic, and the quintic with given end states is unique), so, as for ruckig, the
        links are solved once per lookup: ``link_ok`` is their acceleration box and post-check
        (kept by a shift with ``d_a = 0``), the velocity and acceleration extrema and the lowest
        z are bounded tightly (:func:`lodwlib.polynomial.segment_extrema`), and the velocity
        polynomials are kept for shifts with ``d_a != 0``.
        """
        assert self._segments is not None
        n = states.shape[0] - 1
        T = self.segment_time
        if n == 0:
            empty = np.zeros((0, 3))
            return _Chain(states=states, link_ok=np.zeros(0, dtype=bool), vel_lo_upto=empty, vel_hi_upto=empty,
                          acc_lo_upto=empty, acc_hi_upto=empty, phases=np.zeros((0, 6)),
                          phase_end=np.zeros(0, dtype=np.int64), z_lo=(), cover=cover, velocity=np.zeros((0, 3, 5)))
        links = np.stack([self._quintic(states[i + 1], states[i], T) for i in range(n)])  # (n, 3, 6)
        width = np.full(n, T)
        v_lo, v_hi, a_lo, a_hi, z_lo = polynomial.segment_extrema(links, width)
        ok = self._segments.satisfied(links, width, ("acceleration", "thrust-to-weight", "body rate"))
        velocity = polynomial.power_form(links)[:, :, 1:] * np.arange(1.0, links.shape[2])
        return _Chain(states=states, link_ok=ok, vel_lo_upto=np.minimum.accumulate(v_lo),
                      vel_hi_upto=np.maximum.accumulate(v_hi), acc_lo_upto=np.minimum.accumulate(a_lo),
                      acc_hi_upto=np.maximum.accumulate(a_hi), phases=np.zeros((0, 6)),
                      phase_end=np.zeros(n, dtype=np.int64), z_lo=tuple(z_lo.tolist()), cover=cover,
                      velocity=velocity)

    def _shifted_velocity_ok(self, velocity: np.ndarray, dv: np.ndarray, da: np.ndarray) -> bool:
        """The velocity box on polynomial links ``0..k-1`` (``velocity`` ``(k, 3, D)``) shifted by ``(d_v, d_a)``.

        Link ``i`` starts ``s_i = (i + 1) T`` before the target, so the shift adds
        ``d_v - s_i d_a + tau d_a`` to its velocity at ``tau`` after its start: each bound is a
        polynomial ``>= 0`` (:func:`lodwlib.polynomial.nonnegative`).
        """
        k = velocity.shape[0]
        T = self.segment_time
        offset = dv[None, :] - ((np.arange(k) + 1.0) * T)[:, None] * da[None, :]  # (k, 3)
        up, lo = -velocity, velocity.copy()
        up[:, :, 0] += self._vmax[None, :] - offset
        up[:, :, 1] -= da[None, :]
        lo[:, :, 0] += self._vmax[None, :] + offset
        lo[:, :, 1] += da[None, :]
        rows = np.concatenate([up, lo], axis=1).reshape(6 * k, -1)
        return bool(polynomial.nonnegative(rows, np.full(6 * k, T)).all())

    def _links_ok(self, chain: _Chain, d: np.ndarray, k: int) -> bool:
        """Links ``1..k`` of the chain shifted by ``d``: limits and ground still hold.

        The shift ``exp(-A s) d`` (``s`` the time before the target) adds
        ``d_p - s d_v + s^2/2 d_a`` to the position, ``d_v - s d_a`` to the velocity and
        ``d_a`` to the acceleration.  With ``d_a = 0`` the velocity moves by a constant
        (checked on the stored extrema) and the position by a term linear over a link
        (extreme at its ends).  Otherwise: the acceleration box exactly on the stored
        acceleration extrema, the velocity on the stored samples with their ``s``, and the
        ground on the link's lowest point plus the smallest shift over the link (the
        quadratic's ends or vertex: conservative).
        """
        if k == 0:
            return True
        if not chain.link_ok[:k].all():
            return False
        dv, da = d[3:6], d[6:9]
        dz, dvz, T = float(d[2]), float(dv[2]), self.segment_time
        floor = self.limits.min_height
        if max(abs(float(da[0])), abs(float(da[1])), abs(float(da[2]))) > ACCEL_SHIFT_TOL:
            if (chain.acc_hi_upto[k - 1] + da > self._amax).any() or (chain.acc_lo_upto[k - 1] + da < self._amin).any():
                return False
            if chain.velocity is not None:
                if not self._shifted_velocity_ok(chain.velocity[:k], dv, da):
                    return False
            else:
                rows = chain.phases[:chain.phase_end[k - 1]]
                axis = rows[:, 0].astype(np.intp)
                v_lo, v_hi, _, _ = phase_extrema(rows, dv[axis] - rows[:, 5] * da[axis], da[axis], per_row=True)
                vmax = self._vmax[axis]
                if (v_hi > vmax).any() or (v_lo < -vmax).any():
                    return False
            daz = float(da[2])
            for i, z in enumerate(chain.z_lo[:k]):
                s0, s1 = i * T, (i + 1) * T
                lows = [-s0 * dvz + 0.5 * s0 * s0 * daz, -s1 * dvz + 0.5 * s1 * s1 * daz]
                if daz > 0.0 and s0 < dvz / daz < s1:
                    lows.append(-0.5 * dvz * dvz / daz)
                if z + dz + min(lows) < floor:
                    return False
            return True
        if (chain.vel_hi_upto[k - 1] + dv > self._vmax).any() or (chain.vel_lo_upto[k - 1] + dv < -self._vmax).any():
            return False
        return all(z + dz - max(i * T * dvz, (i + 1) * T * dvz) >= floor for i, z in enumerate(chain.z_lo[:k]))

    def _links_replanned_ok(self, d: np.ndarray, waypoints: np.ndarray, k: int) -> bool:
        """With ``d_a != 0``: links ``1..k`` between the shifted waypoints, asked of ruckig directly.

        A link of the library chain that rides an acceleration or velocity bound fails
        :meth:`_links_ok` for any outward ``d_a`` (its shifted copy crosses the bound), yet
        another trajectory of the same duration may stay inside: ruckig, the exact oracle the
        chain was built with, decides (and PiecewisePlan plans the same calls again).  In the
        polynomial family the shifted link is the replanned one, so :meth:`_links_ok` was exact
        (up to its conservative ground bound) and this answers ``False``.
        """
        if self._segments is not None or (d[6] == 0.0 and d[7] == 0.0 and d[8] == 0.0):
            return False
        T = self.segment_time
        for i in range(k):
            traj = self._plan(waypoints[i + 1], waypoints[i], T)
            if traj is None or traj.duration > T + DURATION_TOL:
                return False
            if traj.position_extrema[2].min < self.limits.min_height:
                return False
        return True

    def terminal_state(self, surface: SurfacePrediction, t: float) -> np.ndarray:
        """Eq. (1): the perching state ``[p, v, a]`` ``(9,)`` (m, m/s, m/s^2) for ``surface`` as predicted at
        absolute time ``t`` (s), in the frame ``surface`` is given in (the planner's target for a plan
        ending at ``t``)."""
        return self._target(surface, float(t), surface.inclination)

    # ------------------------------------------------------------------ FindTime
    def _target(self, surface: SurfacePrediction, t: float, phi: float) -> np.ndarray:
        """Eq. (1) for the surface predicted at absolute time ``t`` (in the surface's own frame)."""
        p_s, v_s = surface.state_at(t)
        if surface.canonical:
            return terminal_state_unchecked(p_s, v_s, phi, self.scan)
        n = surface.normal_at(t)
        return terminal_state_frame_unchecked(p_s, v_s, n, tangent_unchecked(n, surface.heading_at(t)), self.scan)

    def _candidate(self, t: float, xq: np.ndarray, surface: SurfacePrediction, phi: float,
                   chain: _Chain | None, T_f: float) -> tuple[_Candidate | None, str]:
        """Whether ``T_f`` is feasible; the candidate plan's first segment if so.

        ``chain`` is the step's library chain (``None`` for TE), moved to this
        candidate's terminal state by Property 2.  Everything is in the step's heading frame.
        """
        target = self._target(surface, t + T_f, phi)
        if target[2] < self.limits.min_height:
            return None, "terminal state below the ground clearance"
        T = self.segment_time
        waypoints, ks, d = self._waypoints(xq, chain, target, T_f)
        why = "first segment unreachable"
        for k in ks:
            if d is not None and chain is not None and not self._links_ok(chain, d, k) \
                    and not self._links_replanned_ok(d, waypoints, k):
                why = "a waypoint link violates the limits after the shift"
                continue
            duration = T_f - k * T
            if self._segments is not None:  # the polynomial family: the whole segment against every limit
                first = self._quintic(xq, waypoints[k], duration)
                bad = self._segments.violation(first[None], np.array([duration]))
                if bad is not None:
                    why = f"first segment: {bad}"
                    continue
                return _Candidate(T_f=T_f, k=k, waypoints=waypoints[:k + 1], first=first), ""
            traj = self._plan(xq, waypoints[k], duration)
            if traj is None or traj.duration > duration + DURATION_TOL:
                why = "first segment unreachable"
                continue
            if traj.position_extrema[2].min < self.limits.min_height:
                why = "first segment below the ground clearance"
                continue
            phases = _ruckig.axis_phases(traj, 0.0)
            bad = self._post_check(Trajectory.from_phases([phases]))
            if bad is not None:
                why = f"first segment: {bad}"
                continue
            return _Candidate(T_f=T_f, k=k, waypoints=waypoints[:k + 1], first=phases), ""
        return None, why

    def _waypoints(self, xq: np.ndarray, chain: _Chain | None, target: np.ndarray,
                   T_f: float) -> tuple[np.ndarray, list[int], np.ndarray | None]:
        """A candidate's waypoints ``(W, 9)`` (the chain moved to ``target`` by Property 2; TE: the target
        alone), the waypoints ``k`` its first segment may go to (forward-nearest, then ``k - 1``) and
        the shift ``d`` (``None`` for TE)."""
        if chain is None:
            return target[None, :], [0], None
        T = self.segment_time
        d = target - chain.states[0]
        waypoints = shift_waypoints_unchecked(chain.states, d, T)
        k = forward_nearest(waypoints[:, 0:3], xq[0:3])
        k = max(min(k, int(math.floor((T_f - MIN_FIRST_SEGMENT) / T))), 0)
        return waypoints, ([k, k - 1] if k > 0 else [0]), d

    def _proven_infeasible(self, t: float, xq: np.ndarray, surface: SurfacePrediction, phi: float,
                           chain: _Chain | None, times: list[float]) -> set[float]:
        """Those of the candidate ``times`` that one batch proves infeasible: every first segment
        :meth:`_candidate` would try fails a sample of a linear limit
        (:meth:`~lodwlib.polynomial.SegmentLimits.proven_violated`), or the terminal state is below
        the ground.  The polynomial family only (:attr:`PlannerSettings.scan_batch`)."""
        assert self._segments is not None
        out: set[float] = set()
        pieces: list[np.ndarray] = []
        widths: list[float] = []
        spans: list[tuple[float, int, int]] = []  # (T_f, its first piece, the piece after its last)
        for T_f in times:
            target = self._target(surface, t + T_f, phi)
            if target[2] < self.limits.min_height:
                out.add(T_f)
                continue
            waypoints, ks, _ = self._waypoints(xq, chain, target, T_f)
            spans.append((T_f, len(pieces), len(pieces) + len(ks)))
            for k in ks:
                duration = T_f - k * self.segment_time
                pieces.append(self._quintic(xq, waypoints[k], duration))
                widths.append(duration)
        if pieces:
            proven = self._segments.proven_violated(np.array(pieces), np.array(widths))
            out.update(T_f for T_f, lo, hi in spans if proven[lo:hi].all())
        return out

    def _find_time(self, t: float, xq: np.ndarray, surface: SurfacePrediction,
                   phi: float) -> tuple[_Candidate | None, str]:
        st = self.settings
        lo, hi, h = st.min_time, st.max_time, st.scan_step
        deadline = None if st.time_budget is None else _time.perf_counter() + st.time_budget
        memo: dict[float, _Candidate | None] = {}
        last_why = ["no candidate tried"]

        guess = None
        if self._last is not None:
            guess = self._last.trajectory.end_time - t
            if lo <= guess <= hi:
                hi = min(hi, guess + st.max_delay)
            else:
                guess = None
        start = lo if guess is None else guess
        # one library lookup per step, at the surface predicted for the warm start; every
        # candidate moves this chain to its own terminal state (Property 2)
        chain = None
        if self.method == "ow":
            p_s, v_s = surface.state_at(t + start)
            chain = self._chain(p_s, v_s, phi)

        def feasible(T_f: float) -> _Candidate | None:
            if T_f not in memo:
                cand, why = self._candidate(t, xq, surface, phi, chain, T_f)
                memo[T_f] = cand
                if cand is None:
                    last_why[0] = why
            return memo[T_f]

        def out_of_time() -> bool:
            return deadline is not None and _time.perf_counter() > deadline

        best: _Candidate | None = feasible(start)
        bad = None  # largest infeasible T_f below best
        if best is not None:
            # walk down with doubling steps until infeasible (or the bracket's bottom)
            x, step = start, h
            while x > lo and not out_of_time():
                x = max(x - step, lo)
                c = feasible(x)
                if c is None:
                    bad = x
                    break
                best = c
                step *= 2.0
        else:
            # the scan up: its first point alone (a warm scan usually ends there), then scan_batch points
            # at a time, skipping those one batch proves infeasible (the same answer: each is
            # infeasible; the last point, hi, is always decided, for its reason)
            x = start
            batch = st.scan_batch if self._segments is not None else 0
            block: list[float] = []
            proven: set[float] = set()
            while x < hi and not out_of_time():
                first = bad is None
                bad = x
                x = min(x + h, hi)
                if batch > 1 and not first and x not in block:
                    block = [x]
                    while len(block) < batch and block[-1] < hi:
                        block.append(min(block[-1] + h, hi))
                    proven = self._proven_infeasible(t, xq, surface, phi, chain, [y for y in block if y < hi])
                c = None if x in proven else feasible(x)
                if c is not None:
                    best = c
                    break
        if best is None:
            if out_of_time():
                return None, f"FindTime out of time budget ({last_why[0]})"
            return None, f"FindTime: no feasible T_f in [{lo:g}, {hi:g}] s ({last_why[0]})"
        if bad is not None:
            a, b = bad, best.T_f
            while b - a > st.time_tol and not out_of_time():
                m = 0.5 * (a + b)
                c = feasible(m)
                if c is None:
                    a = m
                else:
                    b, best = m, c
        return best, ""

    # ------------------------------------------------------------------ PiecewisePlan
    def _piecewise(self, t: float, xq: np.ndarray, cand: _Candidate) -> tuple[PiecewiseTrajectory | None, str]:
        if self._segments is not None:
            return self._piecewise_polynomial(t, cand)
        T = self.segment_time
        segments = [[(knots + t, starts, jerks) for knots, starts, jerks in cand.first]]
        t0 = t + cand.T_f - cand.k * T
        for i in range(cand.k, 0, -1):
            traj = self._plan(cand.waypoints[i], cand.waypoints[i - 1], T)
            if traj is None or traj.duration > T + DURATION_TOL:
                return None, f"waypoint link {i} -> {i - 1} unreachable"
            segments.append(_ruckig.axis_phases(traj, t0))
            t0 += T
        traj = Trajectory.from_phases(segments)
        bad = self._post_check(traj)
        if bad is not None:
            return None, f"post-check of the whole plan: {bad}"
        return traj, ""

    def _piecewise_polynomial(self, t: float, cand: _Candidate) -> tuple[PiecewiseTrajectory | None, str]:
        """PiecewisePlan in the polynomial family: the first quintic, then one per waypoint link."""
        T = self.segment_time
        first = cand.T_f - cand.k * T
        segments = [PolynomialTrajectory.segment(cand.first, t, first)]
        t0 = t + first
        for i in range(cand.k, 0, -1):
            segments.append(PolynomialTrajectory.segment(self._quintic(cand.waypoints[i], cand.waypoints[i - 1], T),
                                                         t0, T))
            t0 += T
        traj = PolynomialTrajectory.from_segments(segments)
        bad = self._post_check(traj)
        if bad is not None:
            return None, f"post-check of the whole plan: {bad}"
        return traj, ""

    # ------------------------------------------------------------------ complementary planner
    def _complementary(self, t: float, xq: np.ndarray, surface: SurfacePrediction, phi: float,
                       last: PiecewiseTrajectory) -> tuple[PiecewiseTrajectory, np.ndarray]:
        """Lines 12-17 of Algorithm 2: transform the rest of the last solved trajectory.

        With ``d = x_check - x_end`` (virtual terminal point minus the old end) and
        ``M = exp(-A T_f)``, the virtual start is ``x_0* = M d + x_start``; the
        weighted error ``lambda |d - r_T|^2 + (1 - lambda) |M d - r_0|^2`` (``r_T =
        x_T* - x_end``, ``r_0 = x_q0 - x_start``) is minimised in closed form.  ``last`` is the
        last solved trajectory seen in the step's heading frame (so is the result).
        """
        end = last.end_time
        T_f = end - t
        target = self._target(surface, end, phi)
        rest = last.trimmed(t)
        d = complementary_shift(rest.state_at(t), rest.end_state, xq, target, T_f,
                                self.settings.sigmoid_weight(T_f))
        return rest.shifted(d, end), rest.end_state + d

    # ------------------------------------------------------------------ the step
    def _step(self, t: Any, quad_state: Any, surface: Any) -> PlanResult:
        try:
            t = float(t)
            xq = np.array(quad_state, dtype=np.float64).reshape(9)
        except (TypeError, ValueError) as exc:
            return self._fallback(math.nan, f"invalid input: {exc}")
        if not math.isfinite(t):
            return self._fallback(t, "invalid input: time is not finite")
        if not np.all(np.isfinite(xq)):
            return self._fallback(t, "invalid input: quad_state has NaN/inf")
        if not isinstance(surface, SurfacePrediction):
            return self._fallback(t, f"invalid input: surface is not a SurfacePrediction ({type(surface).__name__})")
        phi = surface.inclination
        ok = (math.isfinite(surface.time) and np.all(np.isfinite(surface.position))
              and np.all(np.isfinite(surface.velocity)) and math.isfinite(phi) and math.isfinite(surface.yaw_rate)
              and np.all(np.isfinite(surface.normal)) and math.isfinite(surface.heading))
        if not ok:
            return self._fallback(t, "invalid input: surface prediction has NaN/inf")
        if not 0.0 <= phi <= math.pi / 2:
            return self._fallback(t, f"invalid input: inclination {phi:g} rad outside [0, pi/2]")
        # the heading frame of the surface: it is canonical there, and so are the library's chains
        yaw, surface = surface.heading_frame()
        rot = None
        if yaw != 0.0:
            rot = yaw_matrix(yaw)
            xq = rotate_states(xq, rot.T)
        outside = self._outside(xq)
        note = "; start state outside the limits" if outside else ""
        last, flown = self._last, self._flown
        if flown is not None and flown.trajectory.end_time - t < self.settings.T_eps:
            what = "plan frozen" if flown.trajectory.end_time > t else "the plan has ended"
            return self._result(PlanStatus.ATTITUDE_STAGE, f"attitude stage: {what}" + note, t, flown,
                                outside=outside)
        if not self.limits.perch_acceleration_ok(phi):
            return self._fallback(t, f"no perching state: g Z_s - g e3 outside the acceleration box at "
                                     f"{math.degrees(phi):.1f} deg" + note, outside)
        try:
            cand, why = self._find_time(t, xq, surface, phi)
        except LodwError as exc:
            cand, why = None, f"library: {exc}"
        if cand is not None:
            traj, why = self._piecewise(t, xq, cand)
            if traj is not None:
                waypoints = cand.waypoints
                if rot is not None:
                    traj, waypoints = traj.rotated(yaw), rotate_states(waypoints, rot)
                solved = _Solved(trajectory=traj, k=cand.k, waypoints=waypoints, target=waypoints[0])
                self._last = self._flown = solved
                status = PlanStatus.ATTITUDE_STAGE if cand.T_f < self.settings.T_eps else PlanStatus.PLANNED
                return self._result(status, note.lstrip("; "), t, solved, outside=outside)
        if self.complementary and last is not None:
            # the last solved trajectory is kept in the world frame; bring it into this step's frame
            seen = last.trajectory if yaw == 0.0 else last.trajectory.rotated(-yaw)
            traj, target = self._complementary(t, xq, surface, phi, seen)
            if rot is not None:
                traj, target = traj.rotated(yaw), rotate_states(target, rot)
            self._flown = _Solved(trajectory=traj, k=last.k, waypoints=last.waypoints, target=target)
            return self._result(PlanStatus.COMPLEMENTARY, why + note, t, self._flown, outside=outside)
        return self._fallback(t, why + note, outside)


def complementary_shift(x_start: np.ndarray, x_end: np.ndarray, x_q0: np.ndarray, x_target: np.ndarray,
                        T_f: float, weight: float) -> np.ndarray:
    """The shift ``d = x_check* - x_end`` of the approximate complementary planner (closed form).

    Parameters
    ----------
    x_start, x_end : (9,)
        ``x(T_elps)_ls`` and ``x(T_f_ls)_ls``: the rest of the last solved trajectory.
    x_q0 : (9,)
        Current state.
    x_target : (9,)
        Updated terminal point ``x_T*``.
    T_f : s
        Remaining time ``T_f_ls - T_elps``.
    weight : float
        ``lambda_1`` in ``[0, 1]`` (all nine ``lambda_1i`` equal, eq. lamdasigmoid);
        ``Lambda_2 = 1 - Lambda_1``.

    Returns
    -------
    (9,) ndarray
        ``d`` minimising ``e_T^T L1 e_T + e_0^T L2 e_0`` with ``e_T = x_end + d - x_T*``
        and ``e_0 = exp(-A T_f) d + x_start - x_q0``: the normal equations
        ``(L1 + M^T L2 M) d = L1 r_T + M^T L2 r_0``.  (The paper writes argmax; the
        weighted error is what is minimised.)
    """
    M = transition_matrix(-T_f)
    r_T = x_target - x_end
    r_0 = x_q0 - x_start
    lhs = weight * np.eye(9) + (1.0 - weight) * (M.T @ M)
    rhs = weight * r_T + (1.0 - weight) * (M.T @ r_0)
    return np.linalg.solve(lhs, rhs)
