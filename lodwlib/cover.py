"""Cover rate (Definition 2) and expected cover rate (Definition 3).

The cover rate of ``x0`` is the probability that the Gaussian target
``x_T ~ N(target, Sigma_T)`` lies in the ``T``-reachable set of ``x0``; the
expected cover rate also averages over the tracking error
``x ~ N(x0, Sigma_0)``.  Both covariances are diagonal per axis (the optional
p-v cross term of :class:`~lodwlib.config.Uncertainty` stays within an axis)
and the limits are per-axis boxes, so the probability is a product over the
three axes.

``method="montecarlo"`` is the brute-force reference: it samples the 9-D
start and target states and asks the ruckig oracle (:func:`~lodwlib.reachable`).

``method="fast"`` integrates each axis semi-analytically.  Per axis the
reachable relative end positions ``dp = pT - p0 - v0 T`` for given
``(a0, aT, dv = vT - v0)`` form an interval whose ends are exact
(:mod:`lodwlib.intervals`, tabulated once per link); ``(dp, dv)`` is jointly
Gaussian, so conditioning ``dp`` on ``dv`` turns the position integral into
normal-CDF differences, and what remains is a 2-D quadrature over
``(a0, dv)``: Gauss-Hermite in ``a0``, Gauss-Legendre over the feasible part
of ``dv``.  This ignores velocity limits and the ground, so each candidate and
axis is first *certified* for states within ``CERTIFY_SIGMA`` standard
deviations: for velocity, the profiles reaching the relevant part of each
quadrature node's interval (their extreme velocity changes are tabulated with
the interval) must stay inside the limits; for the ground, every trajectory
between such start and end states must stay above it (acceleration-envelope
bounds).  A candidate that fails is integrated by the oracle instead (:func:`_oracle_axis`: quasi-random
start/end samples, the position integral done by bisection of the oracle's
interval and the normal CDF).  The measured error of the fast estimator
against Monte Carlo is reported in ``docs/numerical-core.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr, ndtri

from . import _ruckig
from ._validation import as_positive_float, as_state
from .config import Uncertainty, VehicleLimits, resolve
from .constants import INTERVAL_TOL
from .errors import InvalidInputError
from .intervals import interval_table, position_interval

__all__ = ["cover_rate", "expected_cover_rate"]

#: Gauss-Hermite nodes over the start acceleration.
A0_NODES = 10
#: Gauss-Legendre nodes over the feasible part of ``dv``.
DV_NODES = 24
#: Quadrature window half-width (standard deviations) for ``dv`` and ``dp``.
WINDOW_SIGMA = 7.0
#: Half-width (standard deviations) of the state box that certification covers.
CERTIFY_SIGMA = 5.0
#: Quadrature weight below which a node is ignored by the velocity certification.
NEGLIGIBLE_WEIGHT = 1e-12
#: Safety margin (m/s) of the velocity certification (covers table interpolation).
VELOCITY_MARGIN = 0.05
#: Time samples used by the ground certification bound.
CERTIFY_SAMPLES = 65
#: Quasi-random samples of the oracle fallback, per candidate and axis.
FALLBACK_SAMPLES = 1024
#: Default sample count of ``method="montecarlo"``.
MC_SAMPLES = 100_000

_GH_X, _GH_W = np.polynomial.hermite_e.hermegauss(A0_NODES)
_GH_W = _GH_W / math.sqrt(2.0 * math.pi)
_GL_X, _GL_W = np.polynomial.legendre.leggauss(DV_NODES)


@dataclass(frozen=True)
class _Axis:
    """One axis of the problem: limits and the target's Gaussian moments."""

    T: float
    jerk: float
    amin: float
    amax: float
    vmax: float
    pmin: float | None  # ground for the z axis
    p_T: float
    v_T: float
    a_T: float
    var_p: float
    var_v: float
    cov_pv: float

    @classmethod
    def build(cls, i: int, target: np.ndarray, T: float, limits: VehicleLimits, unc: Uncertainty) -> _Axis:
        var_p, var_v, cov = unc.target_moments(T)
        return cls(
            T=T, jerk=limits.max_jerk[i], amin=limits.min_acceleration[i], amax=limits.max_acceleration[i],
            vmax=limits.max_velocity[i], pmin=limits.min_height if i == 2 else None,
            p_T=float(target[i]), v_T=float(target[3 + i]), a_T=float(target[6 + i]),
            var_p=float(var_p[i]), var_v=float(var_v[i]), cov_pv=float(cov[i]),
        )


def _gauss_interval(lo: np.ndarray, hi: np.ndarray, mu: np.ndarray, sd: np.ndarray) -> np.ndarray:
    """``P(lo <= X <= hi)`` for ``X ~ N(mu, sd^2)`` (``sd = 0``: indicator)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        zh = (hi - mu) / sd
        zl = (lo - mu) / sd
    pos = sd > 0
    smooth = ndtr(np.where(pos, zh, 0.0)) - ndtr(np.where(pos, zl, 0.0))
    point = ((lo <= mu) & (mu <= hi)).astype(np.float64)
    return np.clip(np.where(pos, smooth, point), 0.0, 1.0)


def _moments(ax: _Axis, mu0: np.ndarray, sd0: np.ndarray) -> tuple[np.ndarray, ...]:
    """Gaussian moments of ``(dv, dp)`` per candidate: means, variances, covariance."""
    T = ax.T
    m_dv = ax.v_T - mu0[:, 1]
    m_dp = ax.p_T - mu0[:, 0] - mu0[:, 1] * T
    var_dv = ax.var_v + sd0[1] ** 2
    var_dp = ax.var_p + sd0[0] ** 2 + T * T * sd0[1] ** 2
    cov = ax.cov_pv + T * sd0[1] ** 2
    return m_dv, m_dp, var_dv, var_dp, cov


def _fast_axis(ax: _Axis, mu0: np.ndarray, sd0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Semi-analytic probability per candidate for one axis, ``mu0`` of shape ``(M, 3)``.

    Returns ``(prob, velocity_ok)``: ``velocity_ok[m]`` is false when, at some
    quadrature node of non-negligible weight, a trajectory reaching the
    relevant part of the interval could touch a velocity limit (or a node lies
    outside the table); the caller then uses the oracle.
    """
    M = mu0.shape[0]
    if not ax.amin <= ax.a_T <= ax.amax:
        return np.zeros(M), np.ones(M, dtype=bool)
    table = interval_table(ax.T, ax.jerk, ax.amin, ax.amax, ax.a_T)
    m_dv, m_dp, var_dv, var_dp, cov = _moments(ax, mu0, sd0)
    # start-acceleration nodes (M, A)
    if sd0[2] > 0:
        a0 = mu0[:, 2:3] + sd0[2] * _GH_X[None, :]
        wa = np.broadcast_to(_GH_W, a0.shape)
    else:
        a0 = mu0[:, 2:3]
        wa = np.ones((M, 1))
    A = a0.shape[1]
    sd_dv = math.sqrt(var_dv)
    if sd_dv > 0:
        rho = cov / var_dv
        sd_p = math.sqrt(max(float(var_dp - cov * cov / var_dv), 0.0))
        dmin, dmax, _, _ = table.dv_range(a0)
        d_lo = np.maximum(dmin, m_dv[:, None] - WINDOW_SIGMA * sd_dv)
        d_hi = np.minimum(dmax, m_dv[:, None] + WINDOW_SIGMA * sd_dv)
        half = np.maximum(d_hi - d_lo, 0.0) * 0.5
        dv = (d_lo + half)[..., None] + half[..., None] * _GL_X  # (M, A, V)
        z = (dv - m_dv[:, None, None]) / sd_dv
        wv = half[..., None] * _GL_W * np.exp(-0.5 * z * z) / (sd_dv * math.sqrt(2.0 * math.pi))
        mu_p = m_dp[:, None, None] + rho * (dv - m_dv[:, None, None])
    else:
        sd_p = math.sqrt(max(float(var_dp), 0.0))
        dv = np.broadcast_to(m_dv[:, None, None], (M, A, 1))
        wv = np.ones((M, A, 1))
        mu_p = np.broadcast_to(m_dp[:, None, None], dv.shape)
    a0n = np.broadcast_to(a0[..., None], dv.shape)
    look = table.lookup(a0n, dv)
    prob = np.where(look.feasible, _gauss_interval(look.lo, look.hi, mu_p, np.full(dv.shape, sd_p)), 0.0)
    weight = wa[..., None] * wv
    out = np.clip(np.sum(weight * prob, axis=(-1, -2)), 0.0, 1.0)
    # velocity certification at the nodes that matter
    e_lo = np.maximum(look.lo, mu_p - WINDOW_SIGMA * sd_p)
    e_hi = np.minimum(look.hi, mu_p + WINDOW_SIGMA * sd_p)
    width = look.hi - look.lo
    vmax_rel = np.full(dv.shape, -np.inf)
    vmin_rel = np.full(dv.shape, np.inf)
    for e in (e_lo, e_hi):
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = np.where(width > 0, np.clip((look.hi - e) / width, 0.0, 1.0), 1.0)
        vmax_rel = np.maximum(vmax_rel, lam * look.dvel_lo[0] + (1 - lam) * look.dvel_hi[0])
        vmin_rel = np.minimum(vmin_rel, lam * look.dvel_lo[1] + (1 - lam) * look.dvel_hi[1])
    k = CERTIFY_SIGMA
    v0_hi = (mu0[:, 1] + k * sd0[1])[:, None, None]
    v0_lo = (mu0[:, 1] - k * sd0[1])[:, None, None]
    relevant = look.feasible & (e_lo <= e_hi) & (weight > NEGLIGIBLE_WEIGHT)
    bad = relevant & ((v0_hi + vmax_rel > ax.vmax - VELOCITY_MARGIN) | (v0_lo + vmin_rel < -ax.vmax + VELOCITY_MARGIN))
    lo_a, hi_a = table.a0_range
    outside = (a0 < lo_a) | (a0 > hi_a)
    ok = ~np.any(bad, axis=(-1, -2)) & ~np.any(outside & (wa > NEGLIGIBLE_WEIGHT), axis=-1)
    return out, ok


def _ramp_integrals(t: np.ndarray, a_start: np.ndarray, slope: float, level: float,
                    toward_lower: bool) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and position gained under a ramp of acceleration clamped at ``level``.

    ``toward_lower``: ``a(s) = max(level, a_start - |slope| s)``; otherwise
    ``a(s) = min(level, a_start + |slope| s)``.  Returns
    ``(int_0^t a, int_0^t (t - s) a(s) ds)`` for each row of ``a_start``.
    """
    k = abs(slope)
    if toward_lower:
        tc = np.maximum(a_start - level, 0.0) / k
        sgn = -1.0
    else:
        tc = np.maximum(level - a_start, 0.0) / k
        sgn = 1.0
    a_start = a_start[:, None]
    tr = np.minimum(t, tc[:, None])  # time on the ramp
    tf = t - tr  # time clamped at the level
    dv_ramp = a_start * tr + 0.5 * sgn * k * tr * tr
    dp_ramp = 0.5 * a_start * tr * tr + sgn * k * tr**3 / 6.0
    return dv_ramp + level * tf, dp_ramp + dv_ramp * tf + 0.5 * level * tf * tf


def _ground_certified(ax: _Axis, mu0: np.ndarray, sd0: np.ndarray) -> np.ndarray:
    """Whether the ground cannot bind, per candidate (conservative; z axis only).

    Every trajectory between a start within ``CERTIFY_SIGMA`` standard
    deviations of ``mu0`` and an end within as many of the target satisfies
    ``p(t) >= p0 + v0 t + int int a_low`` (forwards) and
    ``p(t) >= pT - vT (T - t) + int int a_low`` (backwards), with ``a_low`` the
    lower acceleration envelope; the larger bound must clear the ground.
    """
    if ax.pmin is None:
        return np.ones(mu0.shape[0], dtype=bool)
    k = CERTIFY_SIGMA
    T = ax.T
    J = ax.jerk
    t = np.linspace(0.0, T, CERTIFY_SAMPLES)[None, :]
    s = T - t
    p0_lo = mu0[:, 0] - k * sd0[0]
    v0_lo = mu0[:, 1] - k * sd0[1]
    a0_lo = mu0[:, 2] - k * sd0[2]
    pT_lo = ax.p_T - k * math.sqrt(ax.var_p)
    vT_hi = ax.v_T + k * math.sqrt(ax.var_v)
    _, fwd_dp = _ramp_integrals(t, np.maximum(a0_lo, ax.amin), J, ax.amin, True)
    # a start below the box brakes back up at rate J: a(t) >= a0 there
    fwd_dp = np.where((a0_lo < ax.amin)[:, None], 0.5 * a0_lo[:, None] * t * t, fwd_dp)
    _, bwd_dp = _ramp_integrals(s, np.full(mu0.shape[0], ax.a_T), J, ax.amin, True)
    p_low = np.maximum(p0_lo[:, None] + v0_lo[:, None] * t + fwd_dp, pT_lo - vT_hi * s + bwd_dp)
    # between samples p can dip by at most |v| h + |a| h^2 / 2
    h = T / (CERTIFY_SAMPLES - 1)
    a_abs = max(abs(ax.amin), abs(ax.amax), float(np.max(np.abs(mu0[:, 2]))) + k * sd0[2])
    v_abs = np.maximum(np.abs(mu0[:, 1]) + k * sd0[1], abs(ax.v_T) + k * math.sqrt(ax.var_v)) + a_abs * T
    margin = v_abs * h + 0.5 * a_abs * h * h
    return np.min(p_low, axis=1) - margin >= ax.pmin


def _oracle_interval(ax: _Axis, p0: float, v0: float, a0: float, vT: float,
                     bounds: tuple[float, float]) -> tuple[float, float] | None:
    """Oracle interval of reachable ``pT`` within ``bounds``, by bisection.

    ``bounds`` is the unconstrained analytic interval clipped to the window
    of relevant ``pT``: constraints only remove trajectories, so the oracle's
    set lies inside, and it is an interval (convexity), found from a feasible
    probe point by bisecting both ends to ``INTERVAL_TOL``.
    """
    T = ax.T

    def ok(pT: float) -> bool:
        return _ruckig.axis_reachable(p0, v0, a0, pT, vT, ax.a_T, T, ax.vmax, ax.amin, ax.amax, ax.jerk, ax.pmin)

    lo_b, hi_b = bounds
    inside = [p for p in np.linspace(lo_b, hi_b, 9).tolist() if ok(p)]
    if not inside:
        return None
    ends = []
    for good, bad in ((inside[0], lo_b), (inside[-1], hi_b)):
        if ok(bad):
            ends.append(bad)
            continue
        while abs(good - bad) > INTERVAL_TOL:
            mid = 0.5 * (good + bad)
            if ok(mid):
                good = mid
            else:
                bad = mid
        ends.append(good)
    return ends[0], ends[1]


def _oracle_axis(ax: _Axis, mu0: np.ndarray, sd0: np.ndarray, seed: int = 0) -> float:
    """Probability for one candidate and axis with the ruckig oracle (fallback).

    Scrambled Sobol samples of ``(p0, v0, a0, vT)``; for each, the reachable
    ``pT`` interval by bisection and the conditional normal CDF of ``pT``.
    """
    from scipy.stats import qmc  # scipy.stats is slow to import; only this fallback needs it

    n = FALLBACK_SAMPLES
    z = ndtri(np.clip(qmc.Sobol(d=4, scramble=True, seed=seed).random(n), 1e-12, 1 - 1e-12))
    p0 = mu0[0] + sd0[0] * z[:, 0]
    v0 = mu0[1] + sd0[1] * z[:, 1]
    a0 = mu0[2] + sd0[2] * z[:, 2]
    vT = ax.v_T + math.sqrt(ax.var_v) * z[:, 3]
    if ax.var_v > 0:
        mu_p = ax.p_T + ax.cov_pv / ax.var_v * (vT - ax.v_T)
        sd_p = math.sqrt(max(ax.var_p - ax.cov_pv**2 / ax.var_v, 0.0))
    else:
        mu_p = np.full(n, ax.p_T)
        sd_p = math.sqrt(ax.var_p)
    lo_u, hi_u, feas = position_interval(a0, ax.a_T, vT - v0, ax.T, ax.jerk, ax.amin, ax.amax)
    base = p0 + v0 * ax.T
    lo_b = np.maximum(lo_u + base, mu_p - WINDOW_SIGMA * sd_p)
    hi_b = np.minimum(hi_u + base, mu_p + WINDOW_SIGMA * sd_p)
    total = 0.0
    for j in np.nonzero(feas & (lo_b <= hi_b))[0]:
        iv = _oracle_interval(ax, float(p0[j]), float(v0[j]), float(a0[j]), float(vT[j]),
                              (float(lo_b[j]), float(hi_b[j])))
        if iv is not None:
            total += float(_gauss_interval(np.array(iv[0]), np.array(iv[1]), np.array(mu_p[j]), np.array(sd_p)))
    return total / n


def batch_probability(
    X0: np.ndarray, target: np.ndarray, T: float, limits: VehicleLimits, unc: Uncertainty,
    tracking: bool, lazy: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """(Expected) cover rate of each start state in ``X0`` ``(M, 9)`` towards ``target``.

    Returns ``(prob, exact)`` of shape ``(M,)``.  Without ``lazy`` every
    candidate is exact (``exact`` all true; the oracle fallback runs where
    certification fails).  With ``lazy`` the fallback is skipped: where
    ``exact`` is false, ``prob`` is the fast value ignoring velocity limits and
    the ground, an *upper bound* of the true one (constraints only shrink the
    reachable set); :func:`exact_probability` completes such an entry.

    Package-internal (not in ``__all__``): used by Algorithm 1 (``waypoints``) and the cover tests.
    """
    M = X0.shape[0]
    sd_all = np.asarray(unc.tracking_std) if tracking else np.zeros(9)
    prob = np.ones(M)
    exact = np.ones(M, dtype=bool)
    for i in range(3):
        ax = _Axis.build(i, target, T, limits, unc)
        mu0 = X0[:, [i, 3 + i, 6 + i]]
        sd0 = sd_all[[i, 3 + i, 6 + i]]
        p, cert = _fast_axis(ax, mu0, sd0)
        cert &= _ground_certified(ax, mu0, sd0)
        if not lazy:
            for j in np.nonzero(~cert & (prob > 0.0))[0]:
                p[j] = _oracle_axis(ax, mu0[j], sd0, seed=i)
            cert[:] = True
        exact &= cert
        prob *= p
    return prob, exact


def exact_probability(x0: np.ndarray, target: np.ndarray, T: float, limits: VehicleLimits,
                      unc: Uncertainty, tracking: bool) -> float:
    """The exact (fallback where needed) value for one start state ``(9,)``."""
    return float(batch_probability(x0[None, :], target, T, limits, unc, tracking)[0][0])


def _check_common(x0: object, target: object, T: object, limits: VehicleLimits | None,
                  uncertainty: Uncertainty | None) -> tuple[np.ndarray, np.ndarray, float, VehicleLimits, Uncertainty]:
    x = as_state(x0, "x0")
    tgt = as_state(target, "target")
    t = as_positive_float(T, "T", 10.0)
    return x, tgt, t, resolve(limits, VehicleLimits, "limits"), resolve(uncertainty, Uncertainty, "uncertainty")


def _montecarlo(x0: np.ndarray, target: np.ndarray, T: float, lim: VehicleLimits, unc: Uncertainty,
                tracking: bool, samples: int, seed: int) -> float:
    """Brute force: joint samples of start and target, each tested by the 9-D oracle."""
    rng = np.random.default_rng(seed)
    n = int(samples)
    var_p, var_v, cov = unc.target_moments(T)
    xs = np.broadcast_to(x0, (n, 9)).copy()
    if tracking:
        xs += rng.standard_normal((n, 9)) * np.asarray(unc.tracking_std)
    xt = np.broadcast_to(target, (n, 9)).copy()
    zp = rng.standard_normal((n, 3))
    zv = rng.standard_normal((n, 3))
    sv = np.sqrt(var_v)
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.where(var_v > 0, cov / np.where(var_v > 0, var_v, 1.0), 0.0)
    sp_cond = np.sqrt(np.maximum(var_p - rho * cov, 0.0))
    xt[:, 3:6] += sv * zv
    xt[:, 0:3] += rho * sv * zv + sp_cond * zp
    hits = 0
    for j in range(n):
        hits += _ruckig.state_reachable(xs[j], xt[j], T, lim)
    return hits / n


def _rate(x0: object, target: object, T: object, limits: VehicleLimits | None, uncertainty: Uncertainty | None,
          method: str, samples: int, seed: int, tracking: bool) -> float:
    """Shared body of :func:`cover_rate` and :func:`expected_cover_rate`."""
    x, tgt, t, lim, unc = _check_common(x0, target, T, limits, uncertainty)
    if method not in ("fast", "montecarlo"):
        raise InvalidInputError(f"method must be 'fast' or 'montecarlo', got {method!r}")
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise InvalidInputError(f"samples must be a positive integer, got {samples!r}")
    if method == "montecarlo":
        return _montecarlo(x, tgt, t, lim, unc, tracking, samples, seed)
    return exact_probability(x, tgt, t, lim, unc, tracking)


def cover_rate(
    x0: object,
    target: object,
    T: float,
    limits: VehicleLimits | None = None,
    uncertainty: Uncertainty | None = None,
    *,
    method: str = "fast",
    samples: int = MC_SAMPLES,
    seed: int = 0,
) -> float:
    """Cover rate ``C(x0, T, x_T)`` (Definition 2): ``P(x_T in P(x0, T))``.

    Parameters
    ----------
    x0 : (9,)
        Start state ``[p, v, a]`` (m, m/s, m/s^2), exact (no tracking error).
    target : (9,)
        Mean of the predicted target state; its covariance is ``Sigma_T`` of
        ``uncertainty`` at horizon ``T`` (zero acceleration variance).
    T : s
        Duration, in ``(0, 10]``.
    limits, uncertainty
        Defaults: :class:`VehicleLimits()`, :class:`Uncertainty()`.
    method : {"fast", "montecarlo"}
        Estimator (see the module docstring); ``samples`` and ``seed`` apply to
        Monte Carlo.

    Returns
    -------
    float
        Probability in ``[0, 1]``.
    """
    return _rate(x0, target, T, limits, uncertainty, method, samples, seed, tracking=False)


def expected_cover_rate(
    x0: object,
    target: object,
    T: float,
    limits: VehicleLimits | None = None,
    uncertainty: Uncertainty | None = None,
    method: str = "fast",
    *,
    samples: int = MC_SAMPLES,
    seed: int = 0,
) -> float:
    """Expected cover rate (Definition 3): ``E_x[C(x, T, x_T)]``, ``x ~ N(x0, Sigma_0)``.

    Same parameters as :func:`cover_rate`; ``Sigma_0 = diag(tracking_std^2)``.
    This is what Algorithm 1 maximises.
    """
    return _rate(x0, target, T, limits, uncertainty, method, samples, seed, tracking=True)
