"""Exact reachable position intervals of the 1-D jerk-limited integrator.

For one axis with jerk bound ``J`` and acceleration box ``[amin, amax]`` (no
velocity or position limit), and a duration ``T``, the set of relative end
positions ``dp = pT - p0 - v0 T`` reachable from ``(a0)`` to ``(aT, dv = vT - v0)``
is an interval ``[lo, hi]`` (the system is linear and the limits convex).  It
depends on the two states only through ``(a0, aT, dv, dp)`` (Galilean
invariance).

The ends have a closed form.  Write ``dp = int_0^T (T - t) a(t) dt`` and
``dv = int_0^T a(t) dt``.  The accelerations admissible at time ``t`` lie
between the envelopes

* ``Ub(t) = min(max(amax, a0 - J t), a0 + J t, aT + J (T - t))``
* ``Lb(t) = max(min(amin, a0 + J t), a0 - J t, aT - J (T - t))``

(the ``max(amax, a0 - J t)`` term is the forced braking when ``a0`` starts
outside the box, as ruckig does).  Maximising ``int (T - t) a`` at fixed
``int a`` wants acceleration early: the optimum is
``a_hi(t) = max(Lb, min(Ub, c - J t))``, a line of slope ``-J`` clipped by the
envelopes, with ``c`` set so that ``int a_hi = dv``; ``a_lo`` uses slope ``+J``.
Proof sketch (single crossing): for any admissible ``a`` with the same
integral, once ``a`` exceeds ``a_hi`` it stays above (slope ``>= -J``), so
``a_hi - a`` changes sign once, from + to -, and the decreasing weight
``T - t`` makes ``int (T - t)(a_hi - a) >= 0``.  The profiles are piecewise
linear with kinks where two of seven lines cross, so the integrals are exact
(trapezoid for ``a``, Simpson for ``(T - t) a``).

:class:`IntervalTable` tabulates ``lo`` and ``hi`` over ``(a0, dv)`` for one
``(T, J, amin, amax, aT)``, which is what every cover-rate evaluation of one
chain link needs; its samples are exact and lookups interpolate linearly
(99th-percentile error 5e-5 m, see ``docs/numerical-core.md``).
The ruckig oracle agrees with these ends (``tests/test_intervals.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["IntervalLookup", "IntervalTable", "interval_table", "position_interval"]

#: Newton/bisection iterations solving ``int a = dv`` for the line offset ``c``.
_SOLVE_ITERS = 60

#: Convergence tolerance (m/s) of ``int a = dv``.
_SOLVE_TOL = 1e-12

#: Slack (m/s^2) allowed in the envelope consistency test ``Lb <= Ub``.
_ENVELOPE_TOL = 1e-12


def _lines(a0: np.ndarray, aT: np.ndarray, c: np.ndarray, T: float, J: float,
           amin: float, amax: float, upper: bool) -> tuple[list[np.ndarray], list[float]]:
    JT = J * T
    shape = np.broadcast(a0, aT, c).shape
    full = lambda x: np.broadcast_to(x, shape)  # noqa: E731
    b = [full(amax), full(amin), full(a0), full(a0), full(aT + JT), full(aT - JT), full(c)]
    s = [0.0, 0.0, J, -J, -J, J, -J if upper else J]
    return b, s


def _profile(t: np.ndarray, a0: np.ndarray, aT: np.ndarray, c: np.ndarray, T: float, J: float,
             amin: float, amax: float, upper: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Envelopes and the extremal profile at times ``t`` (broadcast on a trailing axis)."""
    a0 = a0[..., None]
    aT = aT[..., None]
    c = c[..., None]
    ub = np.minimum(np.minimum(np.maximum(amax, a0 - J * t), a0 + J * t), aT + J * (T - t))
    lb = np.maximum(np.maximum(np.minimum(amin, a0 + J * t), a0 - J * t), aT - J * (T - t))
    line = c - J * t if upper else c + J * t
    return lb, ub, np.maximum(lb, np.minimum(ub, line))


def _breakpoints(a0: np.ndarray, aT: np.ndarray, c: np.ndarray, T: float, J: float,
                 amin: float, amax: float, upper: bool) -> np.ndarray:
    b, s = _lines(a0, aT, c, T, J, amin, amax, upper)
    pts = [np.zeros(b[0].shape), np.full(b[0].shape, T)]
    for i in range(len(b)):
        for j in range(i + 1, len(b)):
            if s[i] != s[j]:
                pts.append((b[j] - b[i]) / (s[i] - s[j]))
    tt = np.clip(np.stack(pts, axis=-1), 0.0, T)
    tt.sort(axis=-1)
    return tt


def _integrals(a0: np.ndarray, aT: np.ndarray, c: np.ndarray, T: float, J: float,
               amin: float, amax: float, upper: bool, extremes: bool = False
               ) -> tuple[np.ndarray, ...]:
    """Integrals of the extremal profile with line offset ``c``.

    Returns ``(int a, int (T - t) a, d int a / dc, min(Ub - Lb))`` and, with
    ``extremes``, also ``(max_t int_0^t a, min_t int_0^t a)``: the extreme
    velocity changes along the profile (exact: ``int_0^t a`` is piecewise
    quadratic with extrema at breakpoints or at sign changes of ``a``).
    """
    tt = _breakpoints(a0, aT, c, T, J, amin, amax, upper)
    tm = 0.5 * (tt[..., 1:] + tt[..., :-1])
    h = tt[..., 1:] - tt[..., :-1]
    lb, ub, a = _profile(tt, a0, aT, c, T, J, amin, amax, upper)
    lbm, ubm, am = _profile(tm, a0, aT, c, T, J, amin, amax, upper)
    dV = h * 0.5 * (a[..., 1:] + a[..., :-1])
    F = np.sum(dV, axis=-1)
    w = T - tt
    G = np.sum(h / 6.0 * (w[..., :-1] * a[..., :-1] + 4.0 * (T - tm) * am + w[..., 1:] * a[..., 1:]), axis=-1)
    line_m = c[..., None] - J * tm if upper else c[..., None] + J * tm
    dF = np.sum(h * ((line_m > lbm) & (line_m < ubm)), axis=-1)
    gap = np.minimum(np.min(ub - lb, axis=-1), np.min(ubm - lbm, axis=-1))
    if not extremes:
        return F, G, dF, gap
    V = np.concatenate([np.zeros(dV.shape[:-1] + (1,)), np.cumsum(dV, axis=-1)], axis=-1)
    a_l, a_r = a[..., :-1], a[..., 1:]
    cross = (a_l * a_r < 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(cross, a_l / (a_l - a_r), 0.0)
    v_root = V[..., :-1] + 0.5 * a_l * frac * h  # int of a linear piece up to its root
    v_root_hi = np.where(cross, v_root, -np.inf)
    v_root_lo = np.where(cross, v_root, np.inf)
    vmax = np.maximum(V.max(axis=-1), v_root_hi.max(axis=-1))
    vmin = np.minimum(V.min(axis=-1), v_root_lo.min(axis=-1))
    return F, G, dF, gap, vmax, vmin


def _c_bracket(a0: np.ndarray, T: float, J: float, amin: float, amax: float,
               upper: bool) -> tuple[np.ndarray, np.ndarray]:
    lo_a = np.minimum(amin, a0)
    hi_a = np.maximum(amax, a0)
    if upper:  # line c - J t: below Lb for c <= min Lb, above Ub for c - J T >= max Ub
        return lo_a - 1.0, hi_a + J * T + 1.0
    return lo_a - J * T - 1.0, hi_a + 1.0


def _solve(a0: np.ndarray, aT: np.ndarray, dv: np.ndarray, T: float, J: float,
           amin: float, amax: float, upper: bool) -> np.ndarray:
    """End position ``int (T - t) a`` of the extremal profile with ``int a = dv``.

    Safeguarded Newton on the line offset ``c`` (``int a`` is continuous,
    nondecreasing and piecewise quadratic in ``c``), started from the unclipped
    line; converged entries are frozen and dropped from later passes.  Typically
    2-9 passes reach ``|int a - dv| <= 1e-12``.
    """
    a0, aT, dv = (np.array(x, dtype=np.float64) for x in np.broadcast_arrays(a0, aT, dv))
    shape = dv.shape
    a0, aT, dv = a0.ravel(), aT.ravel(), dv.ravel()
    c_lo, c_hi = _c_bracket(a0, T, J, amin, amax, upper)
    c_lo = np.broadcast_to(c_lo, dv.shape).copy()
    c_hi = np.broadcast_to(c_hi, dv.shape).copy()
    c = np.clip(dv / T + (0.5 * J * T if upper else -0.5 * J * T), c_lo, c_hi)
    out = np.empty(dv.shape)
    idx = np.arange(dv.size)
    for _ in range(_SOLVE_ITERS):
        F, G, dF, _ = _integrals(a0[idx], aT[idx], c[idx], T, J, amin, amax, upper)
        r = F - dv[idx]
        done = np.abs(r) <= _SOLVE_TOL
        out[idx[done]] = G[done]
        keep = ~done
        if not np.any(keep):
            return out.reshape(shape)
        idx, r, dF = idx[keep], r[keep], dF[keep]
        ci = c[idx]
        c_hi[idx] = np.where(r > 0, ci, c_hi[idx])
        c_lo[idx] = np.where(r < 0, ci, c_lo[idx])
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = ci - r / dF
        ok = (dF > 0) & (newton >= c_lo[idx]) & (newton <= c_hi[idx])
        c[idx] = np.where(ok, newton, 0.5 * (c_lo[idx] + c_hi[idx]))
    out[idx] = _integrals(a0[idx], aT[idx], c[idx], T, J, amin, amax, upper)[1]
    return out.reshape(shape)


def _dv_limits(a0: np.ndarray, aT: np.ndarray, T: float, J: float, amin: float,
               amax: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(dv_min, dv_max, ok)``: the ``int a`` of the envelopes ``Lb``/``Ub``, and whether they are consistent."""
    Fmin, _, _, gap = _integrals(a0, aT, np.full(a0.shape, -1e300), T, J, amin, amax, True)
    Fmax = _integrals(a0, aT, np.full(a0.shape, 1e300), T, J, amin, amax, True)[0]
    return Fmin, Fmax, (gap >= -_ENVELOPE_TOL) & (aT <= amax) & (aT >= amin)


def position_interval(a0: object, aT: object, dv: object, T: float, J: float,
                      amin: float, amax: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact reachable interval of ``dp = pT - p0 - v0 T`` (arrays broadcast).

    Parameters
    ----------
    a0, aT : m/s^2
        Start and end accelerations (``aT`` must lie in the box; ``a0`` may not:
        it then brakes at ``J`` first).
    dv : m/s
        ``vT - v0``.
    T : s
    J, amin, amax : m/s^3, m/s^2
        Jerk bound and acceleration box of this axis.

    Returns
    -------
    lo, hi : ndarray (m)
        Interval ends (NaN where infeasible).
    feasible : ndarray of bool
        Whether any admissible profile joins the accelerations with this ``dv``.
    """
    a0b, aTb, dvb = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (a0, aT, dv)))
    Fmin, Fmax, ok = _dv_limits(a0b, aTb, T, J, amin, amax)
    feasible = ok & (dvb >= Fmin) & (dvb <= Fmax)
    dvc = np.clip(dvb, Fmin, Fmax)
    hi = _solve(a0b, aTb, dvc, T, J, amin, amax, True)
    lo = _solve(a0b, aTb, dvc, T, J, amin, amax, False)
    return np.where(feasible, lo, np.nan), np.where(feasible, hi, np.nan), feasible


@dataclass(frozen=True)
class IntervalLookup:
    """Result of :meth:`IntervalTable.lookup` (arrays of the query's shape).

    ``lo``/``hi`` (m) are the ends of the reachable ``dp`` interval;
    ``dvel_lo``/``dvel_hi`` hold ``(max, min)`` over ``t`` of the velocity change
    ``int_0^t a`` along the profile reaching ``lo`` / ``hi``.
    """

    lo: np.ndarray
    hi: np.ndarray
    feasible: np.ndarray
    dvel_lo: tuple[np.ndarray, np.ndarray]
    dvel_hi: tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class IntervalTable:
    """``lo``/``hi`` of :func:`position_interval` tabulated for one ``(T, J, amin, amax, aT)``.

    Rows are start accelerations ``a0_grid`` (uniform).  Along each row the
    extremal profiles are sampled at ``K`` values of their line offset ``c``,
    which gives exact points ``(dv, hi)`` of the upper boundary curve and
    ``(dv, lo)`` of the lower one (plus the profiles' extreme velocity
    changes), with no root solving.  :meth:`lookup` interpolates linearly along
    the curves of the two neighbouring rows, then linearly between the rows.
    The interpolation error is measured in ``tests/test_intervals.py``.
    """

    T: float
    J: float
    amin: float
    amax: float
    aT: float
    a0_grid: np.ndarray  # (R,)
    dv_min: np.ndarray  # (R,)
    dv_max: np.ndarray  # (R,)
    upper: tuple[np.ndarray, ...]  # (f, g, vmax, vmin), each (R, K): f = dv nondecreasing, g = hi
    lower: tuple[np.ndarray, ...]  # same for the lower curve (g = lo)

    @property
    def a0_range(self) -> tuple[float, float]:
        """Start accelerations covered by the table (m/s^2)."""
        return float(self.a0_grid[0]), float(self.a0_grid[-1])

    def dv_range(self, a0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Feasible ``dv`` range at ``a0`` (interpolated), with the row index and weight used.

        Returns ``(dv_min, dv_max, row, weight)``: ``a0`` lies between rows
        ``row`` and ``row + 1`` at fraction ``weight`` (clamped to the table).
        """
        g = self.a0_grid
        x = (np.clip(a0, g[0], g[-1]) - g[0]) / (g[1] - g[0])
        i = np.minimum(x.astype(np.intp), g.size - 2)
        w = x - i
        dmin = (1 - w) * self.dv_min[i] + w * self.dv_min[i + 1]
        dmax = (1 - w) * self.dv_max[i] + w * self.dv_max[i + 1]
        return dmin, dmax, i, w

    def lookup(self, a0: object, dv: object) -> IntervalLookup:
        """Interpolated interval at broadcast ``a0`` (m/s^2), ``dv`` (m/s).

        ``a0`` outside :attr:`a0_range` is clamped; callers check the range.
        """
        a0, dv = np.broadcast_arrays(np.asarray(a0, dtype=np.float64), np.asarray(dv, dtype=np.float64))
        dmin, dmax, i, w = self.dv_range(a0)
        feasible = (dv >= dmin) & (dv <= dmax)
        # edge-aligned blending: both rows are read at the same relative position
        # u across their feasible dv range, so the interval closes at the edges
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.clip(np.where(dmax > dmin, (dv - dmin) / (dmax - dmin), 0.0), 0.0, 1.0)
        res = []
        for curve in (self.lower, self.upper):
            acc = [np.zeros(a0.shape) for _ in range(3)]
            for row, wr in ((i, 1.0 - w), (i + 1, w)):
                d = self.dv_min[row] + u * np.maximum(self.dv_max[row] - self.dv_min[row], 0.0)
                k0, k1, t = _curve_locate(curve[0], row, d)
                for n, arr in enumerate(curve[1:]):
                    acc[n] += wr * (arr[row, k0] + t * (arr[row, k1] - arr[row, k0]))
            res.append(acc)
        (lo, lo_vmax, lo_vmin), (hi, hi_vmax, hi_vmin) = res
        return IntervalLookup(lo, hi, feasible, (lo_vmax, lo_vmin), (hi_vmax, hi_vmin))


def _curve_locate(f: np.ndarray, row: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bracketing samples ``k0 < k1`` and weight ``t`` of ``x`` on the nondecreasing ``f[row]``."""
    K = f.shape[1]
    lo = np.zeros(x.shape, dtype=np.intp)
    hi = np.full(x.shape, K - 1, dtype=np.intp)
    for _ in range(int(np.ceil(np.log2(K)))):  # vectorised bisection: f[row, lo] <= x <= f[row, hi]
        mid = (lo + hi) // 2
        go_right = f[row, mid] <= x
        lo = np.where(go_right, mid, lo)
        hi = np.where(go_right, hi, mid)
    f0 = f[row, lo]
    span = f[row, hi] - f0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(span > 0, (x - f0) / span, 0.0)
    return lo, hi, np.clip(t, 0.0, 1.0)


#: Rows (start accelerations) of an :class:`IntervalTable`.
TABLE_ROWS = 121
#: Samples of the line offset per row and boundary curve.
TABLE_SAMPLES = 193
#: Samples of the coarse pass that locates each curve's active range of ``c``.
TABLE_COARSE = 49
#: How far (m/s^2) the table's ``a0`` rows extend beyond the acceleration box.
TABLE_A0_MARGIN = 3.0


@lru_cache(maxsize=256)
def interval_table(T: float, J: float, amin: float, amax: float, aT: float) -> IntervalTable:
    """Cached :class:`IntervalTable` for one axis, duration and end acceleration.

    Every candidate of a chain link shares one (the link's end acceleration is
    fixed), so its build (one vectorised pass) is amortised.
    """
    a0g = np.linspace(amin - TABLE_A0_MARGIN, amax + TABLE_A0_MARGIN, TABLE_ROWS)
    aTa = np.full(a0g.shape, float(aT))
    Fmin, Fmax, ok = _dv_limits(a0g, aTa, T, J, amin, amax)
    coarse = np.linspace(0.0, 1.0, TABLE_COARSE)
    fine = 0.5 * (1.0 - np.cos(np.pi * np.linspace(0.0, 1.0, TABLE_SAMPLES)))
    curves = []
    for upper in (True, False):
        c_lo, c_hi = _c_bracket(a0g, T, J, amin, amax, upper)
        # coarse pass: the c range where int a moves from dv_min to dv_max
        c = c_lo[:, None] + coarse[None, :] * (c_hi - c_lo)[:, None]
        F = _integrals(np.broadcast_to(a0g[:, None], c.shape), np.broadcast_to(aTa[:, None], c.shape),
                       c, T, J, amin, amax, upper)[0]
        span = np.maximum(Fmax - Fmin, 1e-300)[:, None]
        k_a = np.maximum(np.sum(F <= Fmin[:, None] + 1e-12 * span, axis=1) - 1, 0)
        k_b = TABLE_COARSE - np.sum(F >= Fmax[:, None] - 1e-12 * span, axis=1)
        k_b = np.minimum(np.maximum(k_b, k_a + 1), TABLE_COARSE - 1)
        rows = np.arange(a0g.size)
        c_a, c_b = c[rows, k_a], c[rows, k_b]
        # fine pass, clustered at both ends where the interval opens and closes
        c = c_a[:, None] + fine[None, :] * (c_b - c_a)[:, None]
        A0 = np.broadcast_to(a0g[:, None], c.shape)
        AT = np.broadcast_to(aTa[:, None], c.shape)
        F, G, _, _, vmax, vmin = _integrals(A0, AT, c, T, J, amin, amax, upper, extremes=True)
        F = np.maximum.accumulate(F, axis=1)  # exact maths is monotone; remove rounding wiggles
        arrs = tuple(np.where(ok[:, None], x, 0.0) for x in (F, G, vmax, vmin))
        for arr in arrs:
            arr.flags.writeable = False
        curves.append(arrs)
    dv_min = np.where(ok, Fmin, 0.0)
    dv_max = np.where(ok, Fmax, -1.0)  # an empty range marks an infeasible row
    for arr in (a0g, dv_min, dv_max):
        arr.flags.writeable = False
    return IntervalTable(float(T), float(J), float(amin), float(amax), float(aT),
                         a0g, dv_min, dv_max, curves[0], curves[1])
