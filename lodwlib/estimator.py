"""Surface estimation: detections of the contact point and its normal in, a surface prediction out.

A flight stack embeds one :class:`SurfaceEstimator`, feeds it every :class:`Detection`
(contact point and outward unit normal, stamped with the capture time) with
:meth:`SurfaceEstimator.update`, and asks it for the surface at the current time with
:meth:`SurfaceEstimator.predict` (a :class:`~lodwlib.planner.SurfacePrediction` for the
planner) or :meth:`SurfaceEstimator.estimate` (a :class:`SurfaceEstimate` with every
standard deviation and a ``valid`` flag).  Both are loop APIs: they never raise; a
detection that cannot be used is rejected (``update`` returns ``False`` and
:attr:`SurfaceEstimator.last_rejection` says why), and a surface that is not known
comes back with NaN fields (the planner answers ``HOLD``).

Models (``EstimatorSettings.model``):

* ``"cv"`` (default): a constant-velocity Kalman filter per axis, state ``[p, v]``, measuring
  the position.  The process noise is the discrete white-noise acceleration model: over
  each propagation interval ``h`` the acceleration is an unknown constant of standard
  deviation ``accel_std``, ``Q = accel_std^2 [[h^4/4, h^3/2], [h^3/2, h^2]]``.  The first
  detection initialises ``p`` to the detection (variance ``r``) and ``v = 0`` with
  ``initial_velocity_std``.  This is the maths of the simulator's former filter
  (``lodwlib.sim.world.ConstantVelocityKF``), unchanged.
* ``"ct"``: a coordinated-turn extended Kalman filter for a car on a curve.  Horizontal state
  ``[x, y, v_x, v_y, omega]`` (the velocity turns about ``z`` at the yaw rate ``omega``, the
  exact constant-turn transition), plus the vertical axis as in ``"cv"``.  Cartesian velocity
  rather than (speed, yaw): the yaw of a car at rest is undefined and makes the
  (speed, yaw) EKF singular exactly where the simulated car starts; with Cartesian velocity
  the model reduces to ``"cv"`` at ``omega = 0`` and ``omega`` is simply unobserved at rest.
  Process noise: the same Cartesian acceleration noise, and a yaw acceleration of standard
  deviation ``yaw_accel_std`` held over the interval (its effect on the position and
  velocity through the linearised transition).

The normal is filtered separately, on the unit sphere: a scalar Kalman filter of the angular
error (isotropic in the tangent plane) with a random walk of ``normal_rate_std`` rad/sqrt(s)
and measurement std ``normal_std``; the update moves the normal along the great circle
towards the detection by the Kalman gain.  With detections every ``dt`` its steady-state time
constant is about ``normal_std * sqrt(dt) / normal_rate_std`` (0.08 s at 30 Hz by default: the
default tolerates a CV model's unmodelled turning of the normal on a curve).  In ``"ct"`` the
normal's horizontal part turns with the estimated yaw rate between detections.

Robustness rules (every one a defined outcome, never an exception) are listed with
:class:`Rejection` and in ``docs/estimator.md``.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ._validation import as_finite_float, as_positive_float
from .config import SettingsBase
from .errors import InvalidInputError
from .planner import SurfacePrediction

__all__ = [
    "DEFAULT_POSITION_STD",
    "Detection",
    "EstimatorSettings",
    "MIN_STD",
    "MODELS",
    "NORMAL_NORM_TOLERANCE",
    "Rejection",
    "SMALL_TURN",
    "SurfaceEstimate",
    "SurfaceEstimator",
]

#: The estimator models: ``"cv"`` constant velocity, ``"ct"`` constant turn rate.
MODELS: tuple[str, ...] = ("cv", "ct")
#: Floor (m, rad) on a measurement standard deviation (a zero std would make the filter singular).
MIN_STD: float = 1e-6
#: A detected normal whose norm is outside ``[1 - tol, 1 + tol]`` is rejected as invalid;
#: within it, the normal is normalised.
NORMAL_NORM_TOLERANCE: float = 0.5
#: Below this turn angle ``|omega h|`` (rad) the constant-turn transition uses its Taylor series.
SMALL_TURN: float = 1e-2
#: Default detection position noise (m): the simulator's U(-0.1, 0.1) m detection noise, ``0.1 / sqrt(3)``.
DEFAULT_POSITION_STD: float = 0.0577


class Rejection(enum.StrEnum):
    """Why :meth:`SurfaceEstimator.update` rejected a detection (it then returns ``False``).

    Time order is checked against the last *accepted* detection's time ``t_a``.
    """

    #: Not a :class:`Detection`, or a NaN/inf anywhere (time, position, normal, stds), a negative
    #: std, or a normal whose norm is outside ``1 +- NORMAL_NORM_TOLERANCE``.
    INVALID = "invalid"
    #: Same time as ``t_a`` (a repeated delivery; fusing it again would double-count it).
    DUPLICATE = "duplicate"
    #: Earlier than ``t_a`` by at most ``stale_after`` (the filter cannot go back in time).
    OUT_OF_ORDER = "out_of_order"
    #: Earlier than ``t_a`` by more than ``stale_after``.
    STALE = "stale"
    #: Position or normal innovation beyond ``max_innovation`` (Mahalanobis distance, in sigma).
    OUTLIER = "outlier"


def _real(value: Any, name: str) -> float:
    """A real scalar (NaN/inf kept: the estimator rejects them); wrong types raise."""
    if value is None or isinstance(value, bool | str | bytes):
        raise InvalidInputError(f"{name} must be a real number, got {value!r}")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be a real number, got {value!r}") from exc
    if arr.ndim != 0:
        raise InvalidInputError(f"{name} must be a scalar, got shape {arr.shape}")
    return float(arr)


def _vector3(value: Any, name: str, scalar_ok: bool) -> np.ndarray:
    """A read-only float (3,) array (a scalar broadcast when ``scalar_ok``); NaN/inf kept."""
    if value is None or isinstance(value, str | bytes):
        raise InvalidInputError(f"{name} must be 3 real numbers, got {value!r}")
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be 3 real numbers, got {value!r}") from exc
    if scalar_ok and arr.ndim == 0:
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        want = "a scalar or shape (3,)" if scalar_ok else "shape (3,)"
        raise InvalidInputError(f"{name} must have {want}, got shape {arr.shape}")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True)
class Detection:
    """One detection of the surface.

    Parameters
    ----------
    time : s
        Capture time (absolute, the planner's clock).
    position : (3,) m
        Detected contact point.
    normal : (3,)
        Detected outward unit normal ``Z_s`` (normalised on use).
    position_std : (3,) or scalar, m, optional
        Standard deviation of the position (per axis); ``None``: the estimator's
        ``position_std``.
    normal_std : rad, optional
        Angular standard deviation of the normal (of each tangent-plane component of its error);
        ``None``: the estimator's ``normal_std``.

    No velocity: a detector does not measure it.  Values are stored as read-only float
    arrays; NaN/inf are kept (the estimator rejects them), only a wrong shape or type
    raises :class:`~lodwlib.errors.InvalidInputError`.
    """

    time: float
    position: np.ndarray
    normal: np.ndarray
    position_std: np.ndarray | float | None = None
    normal_std: float | None = None

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "time", _real(self.time, "time"))
        s(self, "position", _vector3(self.position, "position", scalar_ok=False))
        s(self, "normal", _vector3(self.normal, "normal", scalar_ok=False))
        if self.position_std is not None:
            s(self, "position_std", _vector3(self.position_std, "position_std", scalar_ok=True))
        if self.normal_std is not None:
            s(self, "normal_std", _real(self.normal_std, "normal_std"))


@dataclass(frozen=True)
class EstimatorSettings(SettingsBase):
    """Parameters of :class:`SurfaceEstimator` (SI units; uncertainty as standard deviations).

    Parameters
    ----------
    model : {"cv", "ct"}
        Constant velocity, or constant turn rate (see the module docstring).
    accel_std : m/s^2
        Acceleration of the surface, an unknown constant over each propagation interval
        (per axis; horizontal Cartesian axes in ``"ct"``).
    position_std : m
        Detection position noise, used when a detection has no ``position_std`` (a std is
        floored at ``MIN_STD``, so 0 is allowed).
    normal_std : rad
        Detection normal noise, used when a detection has no ``normal_std``: the std of each of
        the two tangent-plane components of the normal's error (the angle error's rms is
        ``sqrt(2)`` times it).
    normal_rate_std : rad/sqrt(s)
        Random walk of the true normal (0: a constant normal).
    initial_velocity_std : m/s
        Standard deviation of the initial velocity (zero), per axis.
    yaw_rate_std : rad/s
        ``"ct"``: standard deviation of the initial yaw rate (zero).
    yaw_accel_std : rad/s^2
        ``"ct"``: yaw acceleration, an unknown constant over each propagation interval.
    stale_after : s
        :meth:`SurfaceEstimator.healthy` is ``False`` (and the estimate invalid) this long after
        the last accepted detection; a detection this much older than it is ``STALE``.
    max_innovation : sigma
        Gate: a detection whose position or normal innovation has a Mahalanobis distance above
        this is an ``OUTLIER``.
    reinit_after : -
        After this many consecutive outliers consistent with one another (a straight-line fit
        of their positions within ``max_innovation`` sigma), the filter restarts from them (the
        target really jumped); after this many consecutive ``OUT_OF_ORDER``/``STALE`` ones, it
        restarts from the latest (the clock jumped back).
    max_position_std : m
        Diverged when a posterior position std exceeds this (or anything is NaN/inf).
    max_velocity_std : m/s
        Diverged when a posterior velocity std exceeds this.
    """

    model: str = "cv"
    accel_std: float = 1.5
    position_std: float = DEFAULT_POSITION_STD
    normal_std: float = math.radians(0.5)
    normal_rate_std: float = 0.02
    initial_velocity_std: float = 0.5
    yaw_rate_std: float = 0.3
    yaw_accel_std: float = 0.1
    stale_after: float = 0.5
    max_innovation: float = 6.0
    reinit_after: int = 5
    max_position_std: float = 2.0
    max_velocity_std: float = 10.0

    _table: ClassVar[str] = "estimator"

    def __post_init__(self) -> None:
        s = object.__setattr__
        if not isinstance(self.model, str) or self.model.lower() not in MODELS:
            raise InvalidInputError(f"model must be one of {list(MODELS)}, got {self.model!r}")
        s(self, "model", self.model.lower())
        s(self, "accel_std", as_positive_float(self.accel_std, "accel_std", 100.0))
        s(self, "position_std", as_finite_float(self.position_std, "position_std", 0.0, 10.0))
        s(self, "normal_std", as_finite_float(self.normal_std, "normal_std", 0.0, math.pi))
        s(self, "normal_rate_std", as_finite_float(self.normal_rate_std, "normal_rate_std", 0.0, 10.0))
        s(self, "initial_velocity_std", as_positive_float(self.initial_velocity_std, "initial_velocity_std", 100.0))
        s(self, "yaw_rate_std", as_positive_float(self.yaw_rate_std, "yaw_rate_std", 10.0))
        s(self, "yaw_accel_std", as_finite_float(self.yaw_accel_std, "yaw_accel_std", 0.0, 100.0))
        s(self, "stale_after", as_positive_float(self.stale_after, "stale_after", 1e3))
        s(self, "max_innovation", as_finite_float(self.max_innovation, "max_innovation", 1.0, 1e3))
        n = self.reinit_after
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or not 2 <= n <= 1000:
            raise InvalidInputError(f"reinit_after must be an integer in [2, 1000], got {n!r}")
        s(self, "reinit_after", int(n))
        s(self, "max_position_std", as_positive_float(self.max_position_std, "max_position_std", 1e6))
        s(self, "max_velocity_std", as_positive_float(self.max_velocity_std, "max_velocity_std", 1e6))


def _readonly3(value: Any) -> np.ndarray:
    arr = np.array(value, dtype=np.float64)
    if arr.shape != (3,):
        arr = arr.reshape(3)
    arr.flags.writeable = False
    return arr


_NAN3 = (math.nan, math.nan, math.nan)


@dataclass(frozen=True)
class SurfaceEstimate:
    """The estimated surface at one time (what :meth:`SurfaceEstimator.estimate` returns).

    Attributes
    ----------
    time : s
        The time the estimate is for.
    position : (3,) m
        Contact point.
    velocity : (3,) m/s
    normal : (3,)
        Outward unit normal, ``n_z >= 0``.
    position_std : (3,) m
        Standard deviation of each position component, from the filter covariance propagated
        to ``time`` (the process noise over the propagation included).
    velocity_std : (3,) m/s
    normal_std : rad
        Angular standard deviation of the normal (per tangent-plane component; the angle
        error's rms is ``sqrt(2)`` times it).
    yaw_rate : rad/s
        Turn rate of the velocity about ``z`` (``"ct"``; exactly 0 for ``"cv"``).
    yaw_rate_std : rad/s
        Its standard deviation (0 for ``"cv"``, which assumes a straight path).
    valid : bool
        ``False`` before the first detection, when diverged, for a non-finite ``time`` (all
        fields NaN then), or when stale (``time`` more than ``stale_after`` after the last
        accepted detection; the fields keep the extrapolated values).
    reason : str
        Why not valid (empty when valid).
    """

    time: float
    position: np.ndarray
    velocity: np.ndarray
    normal: np.ndarray
    position_std: np.ndarray
    velocity_std: np.ndarray
    normal_std: float
    yaw_rate: float
    yaw_rate_std: float
    valid: bool
    reason: str = ""

    def __post_init__(self) -> None:
        s = object.__setattr__
        for name in ("position", "velocity", "normal", "position_std", "velocity_std"):
            s(self, name, _readonly3(getattr(self, name)))
        for name in ("time", "normal_std", "yaw_rate", "yaw_rate_std"):
            s(self, name, float(getattr(self, name)))
        s(self, "valid", bool(self.valid))

    @property
    def inclination(self) -> float:
        """``phi_s = arccos(n_z)`` (rad) in ``[0, pi/2]`` (NaN when the normal is)."""
        nz = float(self.normal[2])
        return math.acos(min(max(nz, 0.0), 1.0)) if math.isfinite(nz) else math.nan

    def to_prediction(self) -> SurfacePrediction:
        """The planner's :class:`~lodwlib.planner.SurfacePrediction` at ``time``.

        Built with ``normal=`` and ``yaw_rate=`` (so ``state_at`` follows the arc); an
        invalid estimate gives NaN position, velocity and normal (and ``yaw_rate = 0``), on
        which the planner answers ``HOLD``.
        """
        if self.valid:
            return SurfacePrediction(self.time, self.position, self.velocity, position_std=self.position_std,
                                     velocity_std=self.velocity_std, normal=self.normal, yaw_rate=self.yaw_rate)
        nan = np.full(3, math.nan)
        return SurfacePrediction(self.time, nan, nan, position_std=nan, velocity_std=nan, normal=nan, yaw_rate=0.0)


def _new_estimate(t: float, vectors: list[list[float]], normal_std: float, yaw_rate: float, yaw_rate_std: float,
                  valid: bool, reason: str) -> SurfaceEstimate:
    """A :class:`SurfaceEstimate` from already-checked floats, without ``__post_init__`` (the hot path).

    ``vectors`` are position, velocity, normal, position_std, velocity_std (3 floats each).
    """
    rows = np.array(vectors, dtype=np.float64)  # (5, 3): one array, read-only rows
    rows.flags.writeable = False
    est = object.__new__(SurfaceEstimate)
    est.__dict__.update(time=t, position=rows[0], velocity=rows[1], normal=rows[2], position_std=rows[3],
                        velocity_std=rows[4], normal_std=normal_std, yaw_rate=yaw_rate, yaw_rate_std=yaw_rate_std,
                        valid=valid, reason=reason)
    return est


def _invalid_estimate(t: float, reason: str) -> SurfaceEstimate:
    return SurfaceEstimate(t, _NAN3, _NAN3, _NAN3, _NAN3, _NAN3,  # type: ignore[arg-type]  # converted in __post_init__
                           math.nan, math.nan, math.nan, False, reason)


def _sqrt(x: float) -> float:
    """``sqrt`` that never raises (NaN for a negative or NaN argument)."""
    return math.sqrt(x) if x >= 0.0 else math.nan


def _finite(*values: float) -> bool:
    """All finite (a NaN/inf makes the sum non-finite; so do values beyond ~1e307, garbage anyway)."""
    return math.isfinite(sum(values))


# --------------------------------------------------------------------------- models
# Plain float arithmetic where it matters (numpy on (3,) arrays is overhead-dominated): a model's
# state lives in Python floats (CV, and the vertical axis of CT) or small fixed numpy arrays (CT's
# horizontal 5-state).  The per-axis covariance of a CV axis is (P_pp, P_pv, P_vv).

AxisCov = tuple[float, float, float]


def _cv_axis_predict(p: float, v: float, a: float, b: float, c: float, h: float, q: float
                     ) -> tuple[float, float, float, float, float]:
    """One CV axis propagated by ``h``: ``F P F^T + Q`` with the white-acceleration ``Q``."""
    h2 = h * h
    return p + v * h, v, a + h * (2.0 * b + h * c) + q * h2 * h2 * 0.25, b + h * c + q * h2 * h * 0.5, c + q * h2


def _cv_axis_correct(p: float, v: float, a: float, b: float, c: float, z: float, r: float
                     ) -> tuple[float, float, float, float, float]:
    """One CV axis corrected by a position measurement ``z`` of variance ``r``."""
    s = a + r
    k0, k1 = a / s, b / s
    y = z - p
    return p + k0 * y, v + k1 * y, a - k0 * a, b - k0 * b, c - k1 * b


class _CVModel:
    """Three independent constant-velocity axes."""

    def __init__(self, settings: EstimatorSettings) -> None:
        self.q = settings.accel_std**2
        self.axes: list[tuple[float, float, float, float, float]] = []

    def initialise(self, p: Sequence[float], v: Sequence[float], cov: Sequence[AxisCov]) -> None:
        self.axes = [(p[i], v[i], cov[i][0], cov[i][1], cov[i][2]) for i in range(3)]

    def predict(self, h: float) -> list[tuple[float, float, float, float, float]]:
        q = self.q
        return [_cv_axis_predict(*ax, h, q) for ax in self.axes]

    @staticmethod
    def distance2(prior: list[tuple[float, float, float, float, float]], z: Sequence[float],
                  r: Sequence[float]) -> float:
        d2 = 0.0
        for i in range(3):
            s = prior[i][2] + r[i]
            y = z[i] - prior[i][0]
            d2 += y * y / s if s > 0.0 else math.inf
        return d2

    def correct(self, prior: list[tuple[float, float, float, float, float]], z: Sequence[float],
                r: Sequence[float]) -> None:
        self.axes = [_cv_axis_correct(*prior[i], z[i], r[i]) for i in range(3)]

    @staticmethod
    def moments(prior: list[tuple[float, float, float, float, float]]
                ) -> tuple[list[float], list[float], list[float], list[float], float, float]:
        """Position, velocity, their variances, yaw rate and its variance."""
        return ([ax[0] for ax in prior], [ax[1] for ax in prior], [ax[2] for ax in prior],
                [ax[4] for ax in prior], 0.0, 0.0)

    def current(self) -> list[tuple[float, float, float, float, float]]:
        return self.axes


def ct_transition(X: np.ndarray, h: float) -> tuple[np.ndarray, list[float]]:
    """Constant-turn transition of ``[x, y, vx, vy, omega]`` over ``h`` (package-internal).

    Returns the new state (5,) and the non-trivial Jacobian entries
    ``[A, B, c, s, d0, d1, d2, d3]``: ``F = [[1, 0, A, -B, d0], [0, 1, B, A, d1],
    [0, 0, c, -s, d2], [0, 0, s, c, d3], [0, 0, 0, 0, 1]]``.
    """
    x, y, vx, vy, w = X.tolist()
    u = w * h
    if not _finite(u):
        return np.full(5, math.nan), [math.nan] * 8
    s, c = math.sin(u), math.cos(u)
    if abs(u) < SMALL_TURN:
        u2 = u * u
        A = h * (1.0 - u2 / 6.0)  # sin(u) / w
        B = h * u * (0.5 - u2 / 24.0)  # (1 - cos u) / w
        dA = -(w * h * h * h / 3.0) * (1.0 - u2 / 10.0)  # d/dw
        dB = h * h * (0.5 - u2 / 8.0)
    else:
        A, B = s / w, (1.0 - c) / w
        dA, dB = (h * c - A) / w, (h * s - B) / w
    vxn, vyn = c * vx - s * vy, s * vx + c * vy
    Xn = np.array([x + A * vx - B * vy, y + B * vx + A * vy, vxn, vyn, w])
    return Xn, [A, B, c, s, dA * vx - dB * vy, dB * vx + dA * vy, -h * vyn, h * vxn]


class _CTModel:
    """Coordinated-turn EKF on ``[x, y, vx, vy, omega]`` plus a CV vertical axis."""

    def __init__(self, settings: EstimatorSettings) -> None:
        self.q = settings.accel_std**2
        self.yaw_var0 = settings.yaw_rate_std**2
        self.X = np.zeros(5)
        # The covariance lives in the top-left block of an (8, 8) matrix whose bottom-right block is
        # the process noise intensity diag(accel^2, accel^2, yaw_accel^2): one M Pbig M^T with
        # M = [F | G] (5, 8) propagates it and adds G Qc G^T.
        self.Pbig = np.zeros((8, 8))
        self.Pbig[5:, 5:] = np.diag([self.q, self.q, settings.yaw_accel_std**2])
        self.zaxis: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def P(self) -> np.ndarray:
        """Covariance (5, 5) of ``[x, y, vx, vy, omega]`` (a view)."""
        return self.Pbig[:5, :5]

    def initialise(self, p: Sequence[float], v: Sequence[float], cov: Sequence[AxisCov]) -> None:
        self.X = np.array([p[0], p[1], v[0], v[1], 0.0])
        P = np.zeros((5, 5))
        for i in range(2):
            P[i, i], P[i, i + 2], P[i + 2, i], P[i + 2, i + 2] = cov[i][0], cov[i][1], cov[i][1], cov[i][2]
        P[4, 4] = self.yaw_var0
        self.Pbig[:5, :5] = P
        self.zaxis = (p[2], v[2], cov[2][0], cov[2][1], cov[2][2])

    def predict(self, h: float) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float, float, float]]:
        Xn, (A, B, c, s, d0, d1, d2, d3) = ct_transition(self.X, h)
        g, h3, h2 = 0.5 * h * h, h / 3.0, 0.5 * h
        M = np.array([1.0, 0.0, A, -B, d0, g, 0.0, d0 * h3,
                      0.0, 1.0, B, A, d1, 0.0, g, d1 * h3,
                      0.0, 0.0, c, -s, d2, h, 0.0, d2 * h2,
                      0.0, 0.0, s, c, d3, 0.0, h, d3 * h2,
                      0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, h]).reshape(5, 8)
        with np.errstate(all="ignore"):
            P = np.dot(np.dot(M, self.Pbig), M.T)
        return Xn, P, _cv_axis_predict(*self.zaxis, h, self.q)

    @staticmethod
    def distance2(prior: tuple[np.ndarray, np.ndarray, tuple[float, float, float, float, float]],
                  z: Sequence[float], r: Sequence[float]) -> float:
        X, P, zx = prior
        s00, s01, s11 = float(P[0, 0]) + r[0], float(P[0, 1]), float(P[1, 1]) + r[1]
        det = s00 * s11 - s01 * s01
        sz = zx[2] + r[2]
        if not (det > 0.0 and s00 > 0.0 and sz > 0.0):
            return math.inf
        y0, y1, y2 = z[0] - float(X[0]), z[1] - float(X[1]), z[2] - zx[0]
        return (s11 * y0 * y0 - 2.0 * s01 * y0 * y1 + s00 * y1 * y1) / det + y2 * y2 / sz

    def correct(self, prior: tuple[np.ndarray, np.ndarray, tuple[float, float, float, float, float]],
                z: Sequence[float], r: Sequence[float]) -> None:
        X, P, zx = prior
        s00, s01, s11 = float(P[0, 0]) + r[0], float(P[0, 1]), float(P[1, 1]) + r[1]
        det = s00 * s11 - s01 * s01
        inv = 1.0 / det if det > 0.0 else math.nan
        x = X.tolist()
        with np.errstate(all="ignore"):
            PH = P[:, :2]
            K = np.dot(PH, np.array([s11 * inv, -s01 * inv, -s01 * inv, s00 * inv]).reshape(2, 2))  # (5, 2)
            self.X = X + np.dot(K, (z[0] - x[0], z[1] - x[1]))
            Pn = P - np.dot(K, PH.T)
            self.Pbig[:5, :5] = 0.5 * (Pn + Pn.T)
        self.zaxis = _cv_axis_correct(*zx, z[2], r[2])

    @staticmethod
    def moments(prior: tuple[np.ndarray, np.ndarray, tuple[float, float, float, float, float]]
                ) -> tuple[list[float], list[float], list[float], list[float], float, float]:
        X, P, zx = prior
        x = X.tolist()
        d = P.diagonal().tolist()
        return [x[0], x[1], zx[0]], [x[2], x[3], zx[1]], [d[0], d[1], zx[2]], [d[2], d[3], zx[4]], x[4], d[4]

    def current(self) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float, float, float]]:
        return self.X, self.P, self.zaxis


# ------------------------------------------------------------------------- estimator

class _Measurement:
    """A checked detection: time, position, per-axis variance, unit normal, normal variance."""

    __slots__ = ("t", "z", "r", "n", "rn")

    def __init__(self, t: float, z: list[float], r: list[float], n: list[float], rn: float) -> None:
        self.t, self.z, self.r, self.n, self.rn = t, z, r, n, rn


def _rotate_z(n: Sequence[float], angle: float) -> list[float]:
    c, s = math.cos(angle), math.sin(angle)
    return [c * n[0] - s * n[1], s * n[0] + c * n[1], n[2]]


def _angle(a: Sequence[float], b: Sequence[float]) -> float:
    """Angle (rad) between two unit vectors (robust near 0 and pi)."""
    cx, cy, cz = a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]
    return math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), a[0] * b[0] + a[1] * b[1] + a[2] * b[2])


def _slerp(a: Sequence[float], b: Sequence[float], theta: float, k: float) -> list[float]:
    """The unit vector a fraction ``k`` of the way from ``a`` to ``b`` along their great circle."""
    if theta < 1e-9:
        return [a[0] + k * (b[0] - a[0]), a[1] + k * (b[1] - a[1]), a[2] + k * (b[2] - a[2])]
    st = math.sin(theta)
    wa, wb = math.sin((1.0 - k) * theta) / st, math.sin(k * theta) / st
    out = [wa * a[i] + wb * b[i] for i in range(3)]
    norm = math.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2])
    return [e / norm for e in out] if norm > 0.0 else list(a)


class SurfaceEstimator:
    """Estimate a moving surface (contact point, velocity, normal) from detections.

    Parameters
    ----------
    settings : EstimatorSettings, optional
        Defaults when omitted.
    **changes
        Fields of :class:`EstimatorSettings` overriding ``settings`` (``model="ct"``,
        ``accel_std=...``, ...); an unknown name raises
        :class:`~lodwlib.errors.InvalidInputError`.

    Notes
    -----
    :meth:`update`, :meth:`estimate`, :meth:`predict` and :meth:`healthy` never raise.  Times
    are absolute seconds on the planner's clock; a detection is fused at its capture time, and
    :meth:`estimate` / :meth:`predict` extrapolate to the time asked (also backwards, with the
    same process noise).  See :class:`Rejection` for what ``update`` refuses, and
    ``docs/estimator.md``.
    """

    def __init__(self, *, settings: EstimatorSettings | None = None, **changes: Any) -> None:
        if settings is None:
            settings = EstimatorSettings.from_dict(changes)
        elif not isinstance(settings, EstimatorSettings):
            raise InvalidInputError(f"settings must be an EstimatorSettings, got {settings!r}")
        elif changes:
            settings = EstimatorSettings.from_dict({**settings.to_dict(), **changes})
        self.settings = settings
        self._gate2 = settings.max_innovation**2
        self._qn = settings.normal_rate_std**2
        self.reset()

    # ---------------------------------------------------------------- state
    def reset(self) -> None:
        """Forget everything (the next detection initialises the filter)."""
        st = self.settings
        self._model: _CVModel | _CTModel = _CVModel(st) if st.model == "cv" else _CTModel(st)
        self._time = math.nan
        self._initialised = False
        self._diverged = False
        self._normal: list[float] = list(_NAN3)
        self._normal_var = math.nan
        self._outliers: list[_Measurement] = []
        self._order_rejections = 0
        self._last_rejection: Rejection | None = None

    @property
    def initialized(self) -> bool:
        """Whether a detection has been accepted since construction or :meth:`reset`."""
        return self._initialised

    @property
    def last_update_time(self) -> float:
        """Time (s) of the last accepted detection (NaN before the first)."""
        return self._time

    @property
    def last_rejection(self) -> Rejection | None:
        """Why the last :meth:`update` was rejected (``None`` if it was accepted, or none yet)."""
        return self._last_rejection

    def healthy(self, t: float) -> bool:
        """``False`` before the first detection, when diverged, or stale at time ``t`` (s).

        Stale: no accepted detection for more than ``stale_after`` before ``t``.  Diverged: a
        NaN/inf in the state, or a posterior position (velocity) std above ``max_position_std``
        (``max_velocity_std``); the next valid detection then restarts the filter.
        """
        try:
            t = float(t)
        except (TypeError, ValueError):
            return False
        return (self._initialised and not self._diverged and math.isfinite(t)
                and t - self._time <= self.settings.stale_after)

    # --------------------------------------------------------------- update
    def _check(self, det: Any) -> _Measurement | None:
        if not isinstance(det, Detection):
            return None
        st = self.settings
        t = det.time
        z = det.position.tolist()
        n = det.normal.tolist()
        ps = [st.position_std] * 3 if det.position_std is None else det.position_std.tolist()  # type: ignore[union-attr]
        ns = st.normal_std if det.normal_std is None else det.normal_std
        if not (_finite(t, *z, *n, *ps, ns) and min(ps) >= 0.0 and ns >= 0.0):
            return None
        norm = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
        if abs(norm - 1.0) > NORMAL_NORM_TOLERANCE:
            return None
        ps = [max(s, MIN_STD) for s in ps]
        ns = max(ns, MIN_STD)
        return _Measurement(t, z, [s * s for s in ps], [e / norm for e in n], ns * ns)  # x * x: no OverflowError

    def _reject(self, why: Rejection) -> bool:
        self._last_rejection = why
        return False

    def _accept(self) -> bool:
        self._last_rejection = None
        self._outliers.clear()
        self._order_rejections = 0
        self._initialised = True
        self._diverged = not self._bounded()
        return True

    def _bounded(self) -> bool:
        p, v, pv, vv, w, wv = self._model.moments(self._model.current())  # type: ignore[arg-type]
        st = self.settings
        return (_finite(*p, *v, w, wv, *self._normal, self._normal_var)
                and max(pv) <= st.max_position_std**2 and max(vv) <= st.max_velocity_std**2)

    def _initialise(self, m: _Measurement, velocity: Sequence[float] | None = None,
                    velocity_var: Sequence[float] | None = None) -> bool:
        v0 = self.settings.initial_velocity_std**2
        v = [0.0, 0.0, 0.0] if velocity is None else list(velocity)
        vv = [v0, v0, v0] if velocity_var is None else [e + v0 for e in velocity_var]
        self._model.initialise(m.z, v, [(m.r[i], 0.0, vv[i]) for i in range(3)])
        self._normal, self._normal_var = list(m.n), m.rn
        self._time = m.t
        return self._accept()

    def update(self, detection: Detection) -> bool:
        """Fuse one detection; ``True`` if accepted (see :class:`Rejection` for the rest).

        The first detection (or the first valid one after a divergence or :meth:`reset`)
        initialises the filter: position from it, velocity zero with ``initial_velocity_std``,
        normal from it.  Never raises.
        """
        try:
            m = self._check(detection)
        except (TypeError, ValueError, AttributeError):
            m = None
        if m is None:
            return self._reject(Rejection.INVALID)
        if not self._initialised or self._diverged:
            return self._initialise(m)
        dt = m.t - self._time
        if dt <= 0.0:
            if dt == 0.0:
                return self._reject(Rejection.DUPLICATE)
            self._order_rejections += 1
            if self._order_rejections >= self.settings.reinit_after:  # the clock jumped back
                _, v, _, vv, _, _ = self._model.moments(self._model.current())  # type: ignore[arg-type]
                return self._initialise(m, v, vv)
            return self._reject(Rejection.STALE if dt < -self.settings.stale_after else Rejection.OUT_OF_ORDER)
        self._order_rejections = 0
        model = self._model
        prior = model.predict(dt)
        n_prior, n_var = self._normal_prior(prior, dt)
        d2 = model.distance2(prior, m.z, m.r)  # type: ignore[arg-type]
        theta = _angle(n_prior, m.n)
        s_n = n_var + m.rn
        if not (_finite(d2, *n_prior, n_var)):
            self._diverged = True
            return self._initialise(m)
        if d2 <= self._gate2 and theta * theta <= self._gate2 * s_n:
            model.correct(prior, m.z, m.r)  # type: ignore[arg-type]
            k = n_var / s_n
            self._normal = _slerp(n_prior, m.n, theta, k)
            self._normal_var = n_var * (1.0 - k)
            self._time = m.t
            return self._accept()
        return self._outlier(m)

    def _normal_prior(self, prior: Any, h: float) -> tuple[list[float], float]:
        """The normal and its angular variance propagated by ``h`` (turned by the yaw rate in ``"ct"``)."""
        var = self._normal_var + self._qn * abs(h)
        if isinstance(self._model, _CVModel):
            return self._normal, var
        w, w_var = float(self._model.X[4]), float(self._model.P[4, 4])
        n = _rotate_z(self._normal, w * h) if _finite(w * h) else list(_NAN3)
        return n, var + (n[0] * n[0] + n[1] * n[1]) * h * h * w_var

    def _outlier(self, m: _Measurement) -> bool:
        buf = self._outliers
        if buf and m.t <= buf[-1].t:
            buf.clear()
        buf.append(m)
        if len(buf) >= self.settings.reinit_after and self._restart_from(buf):
            return True
        if len(buf) >= self.settings.reinit_after:
            buf.pop(0)
        return self._reject(Rejection.OUTLIER)

    def _restart_from(self, buf: list[_Measurement]) -> bool:
        """Restart from consecutive outliers if a straight line fits them (the target jumped)."""
        gate = self.settings.max_innovation
        t_ref = buf[-1].t
        p, v, cov = [], [], []
        for i in range(3):
            sw = swt = swtt = swz = swtz = 0.0
            for e in buf:
                wgt, tau = 1.0 / e.r[i], e.t - t_ref
                sw, swt, swtt = sw + wgt, swt + wgt * tau, swtt + wgt * tau * tau
                swz, swtz = swz + wgt * e.z[i], swtz + wgt * tau * e.z[i]
            det = sw * swtt - swt * swt
            if not det > 0.0:
                return False
            pi, vi = (swtt * swz - swt * swtz) / det, (sw * swtz - swt * swz) / det
            for e in buf:
                res = e.z[i] - pi - vi * (e.t - t_ref)
                if res * res > gate * gate * e.r[i]:
                    return False
            p.append(pi)
            v.append(vi)
            cov.append((swtt / det, -swt / det, sw / det))
        mean = [sum(e.n[i] for e in buf) for i in range(3)]
        norm = math.sqrt(sum(x * x for x in mean))
        if not norm > 0.0:
            return False
        mean = [x / norm for x in mean]
        if any(_angle(mean, e.n) > gate * math.sqrt(e.rn) for e in buf):
            return False
        self._model.initialise(p, v, cov)
        self._normal = mean
        self._normal_var = 1.0 / sum(1.0 / e.rn for e in buf)
        self._time = t_ref
        return self._accept()

    # ------------------------------------------------------------ estimates
    def estimate(self, t: float) -> SurfaceEstimate:
        """The surface at time ``t`` (s), with its standard deviations; never raises.

        All NaN and ``valid=False`` before the first detection, when diverged, or for a
        non-finite ``t``; ``valid=False`` (values kept) when stale at ``t``.
        """
        try:
            t = float(t)
        except (TypeError, ValueError):
            return _invalid_estimate(math.nan, "time is not a real number")
        if not math.isfinite(t):
            return _invalid_estimate(t, "non-finite time")
        if not self._initialised:
            return _invalid_estimate(t, "no detection yet")
        if self._diverged:
            return _invalid_estimate(t, "diverged")
        h = t - self._time
        prior = self._model.predict(h)
        p, v, pv, vv, w, wv = self._model.moments(prior)  # type: ignore[arg-type]
        n, n_var = self._normal_prior(prior, h)
        if n[2] < 0.0:  # a surface facing down is not perchable: clip to the horizon
            hn = math.sqrt(n[0] * n[0] + n[1] * n[1])
            n = [n[0] / hn, n[1] / hn, 0.0] if hn > 0.0 else [0.0, 0.0, 1.0]
        ps, vs = [_sqrt(e) for e in pv], [_sqrt(e) for e in vv]
        n_std, w_std = _sqrt(n_var), _sqrt(wv)
        if not _finite(*p, *v, *n, *ps, *vs, n_std, w, w_std):
            return _invalid_estimate(t, "non-finite extrapolation")
        stale = h > self.settings.stale_after
        reason = f"stale: no accepted detection for {h:.3g} s" if stale else ""
        return _new_estimate(t, [p, v, n, ps, vs], n_std, w, w_std, not stale, reason)

    def predict(self, t: float) -> SurfacePrediction:
        """The planner's :class:`~lodwlib.planner.SurfacePrediction` at time ``t`` (s); never raises.

        ``estimate(t).to_prediction()``: NaN fields (the planner answers ``HOLD``) unless the
        estimate is valid; ``position_std`` / ``velocity_std`` are the filter's standard
        deviations propagated to ``t``.
        """
        return self.estimate(t).to_prediction()
