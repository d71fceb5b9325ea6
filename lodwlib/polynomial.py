"""The polynomial trajectory family: minimum-jerk quintic segments and certified bounds on polynomials.

A segment of this family joins two full states ``x0 = [p, v, a]`` and ``x1`` in a fixed
duration ``T`` with, per axis, the quintic that minimises the integral of the squared jerk
(:func:`quintic`).  That is Mueller, Hehn and D'Andrea's motion primitive with every end
component fixed ("A computationally efficient motion primitive for quadrocopter trajectory
generation", IEEE T-RO 2015): the Euler-Lagrange equation of ``int |j|^2`` makes the sixth
derivative zero, and the six end conditions fix the six coefficients.  Piecewise, with every
waypoint a full state (the LODWs are), it is also what the minimum-jerk form of Richter, Bry and
Roy's piecewise polynomials gives: no derivative is left free at a waypoint.

Polynomials are stored in *Taylor form* at a piece's start: ``d[k]`` is the ``k``-th derivative,
``x(tau) = sum_k d[k] tau^k / k!`` (so a constant-jerk piece is ``[p, v, a, j]``).

Limits are decided and extrema bounded with the **Bernstein form**: on an interval, a
polynomial lies between the smallest and the largest of its Bernstein coefficients, and the
first and last coefficients are its values at the ends.  So a constraint ``g(tau) >= 0`` holds on
an interval whose coefficients are all ``>= 0`` and fails where an end value is ``< 0``; an
interval that is neither is split (:data:`FIRST_SPLIT`, then :data:`SPLIT` ways, at most
:data:`MAX_ROUNDS` times; still undecided counts as failed, so the decision is conservative).
Every limit of a segment is such a polynomial: the velocity and acceleration box per axis, the
ground clearance, the thrust ``(n g)^2 - |c|^2`` and the body rate ``w^2 |c|^4 - |c x j|^2``
(``c = a + g e3``), so one batched call decides them all (:class:`SegmentLimits`).  The same
splitting bounds a maximum to a tolerance (:func:`poly_max`, :func:`thrust_and_body_rate`).
Products, degree elevation and splitting are done on the Bernstein coefficients themselves
(convex combinations with precomputed weights: no cancellation), so the body-rate polynomial,
of degree 12 for a quintic, keeps its digits.  Numerical core: numpy only (a handful of small
matrix products per call, no root finding), no I/O.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import ArrayLike

from .constants import GRAVITY

__all__ = [
    "EXTREMA_RTOL",
    "FIRST_SPLIT",
    "FREE_FALL_ACCEL",
    "MAX_INTERVALS",
    "MAX_ROUNDS",
    "MAX_RTOL",
    "PROOF_TOL",
    "RATE_GRID",
    "RATE_RTOL",
    "SPLIT",
    "SegmentLimits",
    "VIOLATION_SAMPLES",
    "bernstein_max",
    "bernstein_nonnegative",
    "nonnegative",
    "poly_max",
    "power_form",
    "quintic",
    "segment_extrema",
    "taylor_eval",
    "taylor_shift",
    "thrust_and_body_rate",
    "to_bernstein",
]

#: Children of an undecided interval per refinement round.
SPLIT: int = 4
#: Children of each piece in the first round of :func:`nonnegative`.
FIRST_SPLIT: int = 8
#: Refinement rounds: an interval shrinks to ``SPLIT^-MAX_ROUNDS`` of its piece at most.
MAX_ROUNDS: int = 14
#: Intervals kept open at most (all rows of a call together): past it the undecided ones are taken
#: as violated (:func:`nonnegative`) or bounded as they are (:func:`poly_max`), both conservative.
MAX_INTERVALS: int = 4096
#: Thrust accelerations below this (m/s^2) count as free fall: the body rate is not defined there.
FREE_FALL_ACCEL: float = 1e-6
#: Relative tolerance of the maxima reported by :func:`poly_max` and :func:`thrust_and_body_rate`.
MAX_RTOL: float = 1e-10
#: Default tightness of :func:`segment_extrema` (the planner's chain checks compare them with limits).
EXTREMA_RTOL: float = 1e-8
#: Relative tolerance of the body rate reported by :func:`thrust_and_body_rate`.
RATE_RTOL: float = 1e-7
#: Grid points per piece of the body rate's first bracket in :func:`thrust_and_body_rate`.
RATE_GRID: int = 64
#: Points per piece (ends included) at which :meth:`SegmentLimits.violation` evaluates each limit first.
VIOLATION_SAMPLES: int = 33
#: A value below ``-PROOF_TOL`` times its row's largest coefficient proves the row negative (rounding
#: in the evaluation is ~1e-15 of that scale), so :func:`bernstein_nonnegative` could never certify it.
PROOF_TOL: float = 1e-9


# --------------------------------------------------------------------------------------------------
# segments and polynomial arithmetic
# --------------------------------------------------------------------------------------------------

def quintic(x0: np.ndarray, x1: np.ndarray, T: float) -> np.ndarray:
    """The minimum-jerk quintic from ``x0`` to ``x1`` in exactly ``T`` (s), per axis, in Taylor form.

    Parameters
    ----------
    x0, x1 : (9,)
        ``[p, v, a]`` (m, m/s, m/s^2) at the start and at the end.
    T : s
        Duration, > 0.

    Returns
    -------
    (3, 6) ndarray
        Per axis ``[p, v, a, j, snap, crackle]`` at the start (m ... m/s^5): with
        ``Dp = p1 - p0 - v0 T - a0 T^2/2``, ``Dv = v1 - v0 - a0 T``, ``Da = a1 - a0``, the jerk is
        ``(60 Dp - 24 Dv T + 3 Da T^2) / T^3``, the snap ``(-360 Dp + 168 Dv T - 24 Da T^2) / T^4``
        and the crackle ``(720 Dp - 360 Dv T + 60 Da T^2) / T^5``.
    """
    T = float(T)
    T2 = T * T
    T3 = T2 * T
    phi = np.array([[1.0, 0.0, 0.0], [T, 1.0, 0.0], [0.5 * T2, T, 1.0]])  # [p, v, a] @ phi: the free motion
    gain = np.array([[60.0 / T3, -360.0 / (T2 * T2), 720.0 / (T2 * T3)],
                     [-24.0 / T2, 168.0 / T3, -360.0 / (T2 * T2)],
                     [3.0 / T, -24.0 / T2, 60.0 / T3]])  # [Dp, Dv, Da] @ gain: [jerk, snap, crackle]
    start = np.asarray(x0, dtype=np.float64).reshape(3, 3).T  # (axis, [p, v, a])
    end = np.asarray(x1, dtype=np.float64).reshape(3, 3).T
    return np.concatenate([start, (end - start @ phi) @ gain], axis=1)


def taylor_eval(d: np.ndarray, tau: np.ndarray | float, r: int) -> np.ndarray:
    """The ``r``-th derivative at ``tau`` of polynomials in Taylor form ``d`` ``(..., D+1)`` (Horner).

    ``sum_m d[r + m] tau^m / m!``; ``tau`` broadcasts against ``d[..., 0]``.  ``r > D`` gives 0.
    """
    D = d.shape[-1] - 1
    if r > D:
        return np.zeros(np.broadcast_shapes(d.shape[:-1], np.shape(tau)))
    acc = d[..., D]
    for m in range(D - r - 1, -1, -1):
        acc = d[..., r + m] + tau * acc / (m + 1)
    return acc


def taylor_shift(d: np.ndarray, tau: np.ndarray | float) -> np.ndarray:
    """All derivatives at ``tau`` of polynomials in Taylor form ``d`` ``(..., D+1)``: the Taylor form there."""
    return np.stack([taylor_eval(d, tau, r) for r in range(d.shape[-1])], axis=-1)


def power_form(d: np.ndarray) -> np.ndarray:
    """Ascending power coefficients ``c[k] = d[k] / k!`` of polynomials in Taylor form ``(..., D+1)``."""
    return d / _factorials(d.shape[-1])


@functools.cache
def _factorials(n: int) -> np.ndarray:
    out = np.array([math.factorial(k) for k in range(n)], dtype=np.float64)
    out.flags.writeable = False
    return out


# --------------------------------------------------------------------------------------------------
# the Bernstein form (matrices are cached per size; rows are coefficient vectors: b_new = b @ M)
# --------------------------------------------------------------------------------------------------

def _frozen(m: np.ndarray) -> np.ndarray:
    m.flags.writeable = False
    return m


@functools.cache
def _from_power(m1: int) -> np.ndarray:
    """``(m+1, m+1)``: power coefficients on ``[0, 1]`` -> Bernstein ones, ``b_i = sum_j C(i,j)/C(m,j) c_j``."""
    m = m1 - 1
    out = np.zeros((m1, m1))
    for j in range(m1):
        for i in range(j, m1):
            out[j, i] = math.comb(i, j) / math.comb(m, j)
    return _frozen(out)


@functools.cache
def _product(m1: int, n1: int) -> np.ndarray:
    """``(m1*n1, m1+n1-1)``: the outer product of two Bernstein coefficient vectors -> their product's."""
    m, n = m1 - 1, n1 - 1
    out = np.zeros((m1 * n1, m1 + n1 - 1))
    for i in range(m1):
        for j in range(n1):
            out[i * n1 + j, i + j] = math.comb(m, i) * math.comb(n, j) / math.comb(m + n, i + j)
    return _frozen(out)


@functools.cache
def _elevate(m1: int, k1: int) -> np.ndarray:
    """``(m+1, k+1)``: Bernstein coefficients of degree ``m`` -> the same polynomial written at degree ``k >= m``."""
    m, k = m1 - 1, k1 - 1
    out = np.zeros((m1, k1))
    for i in range(m1):
        for j in range(i, i + k - m + 1):
            out[i, j] = math.comb(m, i) * math.comb(k - m, j - i) / math.comb(k, j)
    return _frozen(out)


@functools.cache
def _split(m1: int, n: int) -> np.ndarray:
    """``(m+1, n*(m+1))``: Bernstein coefficients on ``[0, 1]`` -> those of its ``n`` equal children.

    Child ``k`` on ``[a, b] = [k/n, (k+1)/n]`` has the coefficients ``P(a^(m-l), b^l)`` of the
    blossom ``P``, evaluated by de Casteljau's steps (convex combinations) on the unit vectors.
    """
    m = m1 - 1
    out = np.zeros((m1, n * m1))
    for k in range(n):
        a, b = k / n, (k + 1) / n
        for lev in range(m1):
            arr = np.eye(m1)
            for step in range(m):
                t = b if step < lev else a
                arr = (1.0 - t) * arr[:, :-1] + t * arr[:, 1:]
            out[:, k * m1 + lev] = arr[:, 0]
    return _frozen(out)


@functools.cache
def _values(m1: int, n: int) -> np.ndarray:
    """``(m+1, n)``: Bernstein coefficients on ``[0, 1]`` -> the polynomial's values at ``u = k / (n - 1)``."""
    m = m1 - 1
    u = np.linspace(0.0, 1.0, n)
    return _frozen(np.array([[math.comb(m, i) * u[k] ** i * (1.0 - u[k]) ** (m - i) for k in range(n)]
                             for i in range(m1)]))


def to_bernstein(c: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Bernstein coefficients on ``[0, width]`` of polynomials given by ascending power coefficients in ``tau``.

    ``c`` ``(..., m+1)``, ``width`` broadcasting against ``c[..., 0]``.
    """
    w = np.asarray(width, dtype=np.float64)[..., None]
    return (c * w ** np.arange(c.shape[-1])) @ _from_power(c.shape[-1])


def _bern_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Products of Bernstein polynomials (same interval): ``(..., m1), (..., n1) -> (..., m1+n1-1)``."""
    outer = a[..., :, None] * b[..., None, :]
    return outer.reshape(outer.shape[:-2] + (-1,)) @ _product(a.shape[-1], b.shape[-1])


def _bern_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``sum_axis a_axis b_axis`` of Bernstein polynomials ``(P, 3, m1)``, ``(P, 3, n1)`` -> ``(P, m1+n1-1)``."""
    outer = np.einsum("pai,paj->pij", a, b)
    return outer.reshape(outer.shape[0], -1) @ _product(a.shape[-1], b.shape[-1])


def _bern_cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` of Bernstein polynomial vectors ``(P, 3, m1)``, ``(P, 3, n1)`` -> ``(P, 3, m1+n1-1)``."""
    outer = np.einsum("pai,pbj->pabij", a, b)
    prod = outer.reshape(outer.shape[:3] + (-1,)) @ _product(a.shape[-1], b.shape[-1])  # (P, 3, 3, k)
    return np.stack([prod[:, 1, 2] - prod[:, 2, 1], prod[:, 2, 0] - prod[:, 0, 2], prod[:, 0, 1] - prod[:, 1, 0]],
                    axis=1)


def _thrust_bernstein(d: np.ndarray, width: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``q = |a + g e3|^2`` and ``N = |(a + g e3) x j|^2`` of Taylor forms ``(P, 3, D+1)`` (``D >= 3``), in
    Bernstein form on each piece's ``[0, width]``: ``(P, 2D-3)`` and ``(P, 4D-9)``; and whether each piece
    has a nonzero jerk, ``(P,)``."""
    c = power_form(d)
    D1 = c.shape[2]
    acc = c[:, :, 2:] * (np.arange(1.0, D1 - 1) * np.arange(2.0, D1))  # (P, 3, D-1), powers of tau
    jerk = acc[:, :, 1:] * np.arange(1.0, acc.shape[2])  # (P, 3, D-2)
    acc[:, 2, 0] += GRAVITY
    w = width[:, None]
    ca, cj = to_bernstein(acc, w), to_bernstein(jerk, w)
    cross = _bern_cross(ca, cj)
    return _bern_dot(ca, ca), _bern_dot(cross, cross), np.any(jerk != 0.0, axis=(1, 2))


def bernstein_nonnegative(b: np.ndarray) -> np.ndarray:
    """Whether each polynomial, given by its Bernstein coefficients ``(n, m+1)`` on its interval, is ``>= 0``
    there: ``(n,)`` bool, decided conservatively.

    ``True`` only where certified (all coefficients ``>= 0``, on the interval or on every child
    interval); ``False`` where a coefficient is NaN, where a value (a child's end coefficient) is negative, or where
    :data:`MAX_ROUNDS` splits (or :data:`MAX_INTERVALS`) left an interval undecided (a polynomial
    that touches zero).  The first split looks at :data:`FIRST_SPLIT` children at once.
    """
    n, m1 = b.shape
    low = b.min(axis=1)
    if not n or float(low.min()) >= 0.0:  # every coefficient >= 0 (a NaN takes the long way)
        return np.ones(n, dtype=bool)
    ok = ~((b[:, 0] < 0.0) | (b[:, -1] < 0.0) | np.isnan(low))  # a NaN coefficient certifies nothing
    todo = ok & (low < 0.0)
    if not todo.any():
        return ok
    ch = (b[todo] @ _split(m1, FIRST_SPLIT)).reshape(-1, m1)
    row = np.repeat(np.nonzero(todo)[0], FIRST_SPLIT)
    split = _split(m1, SPLIT)
    for rnd in range(MAX_ROUNDS + 1):
        if rnd:
            if SPLIT * row.size > MAX_INTERVALS:
                break
            ch = (ch @ split).reshape(-1, m1)
            row = np.repeat(row, SPLIT)
        bad = (ch[:, 0] < 0.0) | (ch[:, -1] < 0.0)
        if bad.any():
            ok[row[bad]] = False
        keep = ~bad & (ch.min(axis=1) < 0.0) & ok[row]
        if not keep.any():
            return ok
        ch, row = ch[keep], row[keep]
    ok[row] = False
    return ok


def nonnegative(c: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Whether each polynomial of a batch is ``>= 0`` on its whole ``[0, width]``, decided conservatively.

    ``c`` ``(n, m+1)`` ascending power coefficients in ``tau``, ``width`` ``(n,)`` > 0; see
    :func:`bernstein_nonnegative`.  Returns ``(n,)`` bool.
    """
    return bernstein_nonnegative(to_bernstein(c, width))


def bernstein_max(b: np.ndarray, rtol: float = MAX_RTOL) -> tuple[np.ndarray, np.ndarray]:
    """Maximum of each polynomial given by its Bernstein coefficients ``(n, m+1)``, bracketed.

    Returns ``(attained, bound)``, each ``(n,)``: a value the polynomial takes (an end value of
    an interval) and an upper bound of its maximum (the largest coefficient of the intervals
    left), within ``rtol`` of each other relative to the polynomial's scale (its largest
    coefficient) unless :data:`MAX_ROUNDS` or :data:`MAX_INTERVALS` ran out.
    """
    n, m1 = b.shape
    tol = rtol * np.maximum(np.abs(b).max(axis=1), 1e-300)
    best = np.maximum(b[:, 0], b[:, -1])
    bound = best.copy()
    row = np.arange(n)
    ch = b
    split = _split(m1, SPLIT)
    for rnd in range(MAX_ROUNDS + 1):
        ub = ch.max(axis=1)
        open_ = ub > best[row] + tol[row]
        np.maximum.at(bound, row[~open_], ub[~open_])
        if not open_.any():
            return best, bound
        if rnd == MAX_ROUNDS or SPLIT * int(open_.sum()) > MAX_INTERVALS:
            np.maximum.at(bound, row[open_], ub[open_])
            return best, bound
        ch = (ch[open_] @ split).reshape(-1, m1)
        row = np.repeat(row[open_], SPLIT)
        np.maximum.at(best, row, np.maximum(ch[:, 0], ch[:, -1]))
    return best, bound


def poly_max(c: np.ndarray, width: np.ndarray, rtol: float = MAX_RTOL) -> tuple[np.ndarray, np.ndarray]:
    """Maximum over ``[0, width]`` of each polynomial of a batch, bracketed (:func:`bernstein_max`).

    ``c`` ``(n, m+1)`` ascending power coefficients in ``tau``, ``width`` ``(n,)``.  The minimum
    is ``-poly_max(-c)``.
    """
    return bernstein_max(to_bernstein(c, width), rtol)


# --------------------------------------------------------------------------------------------------
# segment limits
# --------------------------------------------------------------------------------------------------

class SegmentLimits:
    """The limits of a segment as polynomials ``>= 0``, decided for polynomial pieces in one batch.

    Parameters
    ----------
    max_velocity, min_acceleration, max_acceleration : (3,)
        Per-axis box (m/s, m/s^2): ``|v_i| <= max_velocity[i]``, ``min_acceleration[i] <= a_i <=
        max_acceleration[i]``.
    min_height : m or None
        Lowest z (``None``: not checked).
    thrust_to_weight : -
        ``|a + g e3| <= thrust_to_weight g``.
    max_body_rate : rad/s
        ``|c x j| / |c|^2 <= max_body_rate`` with ``c = a + g e3``.
    degree : int
        Degree ``D`` of the pieces (5: quintics; ``D >= 3``).

    Notes
    -----
    Every limit is one polynomial in the piece's time that must stay ``>= 0``: ``vmax -+ v``,
    ``amax - a``, ``a - amin``, ``z - min_height`` (linear in the Taylor form: one precomputed
    matrix), ``(n g)^2 - q`` and ``w^2 q^2 - N`` (``q = |c|^2``, ``N = |c x j|^2``, formed as
    Bernstein products; free fall with jerk, ``q = 0 < N``, fails the last).  All are written at
    the largest degree (``4 D - 8``; degree elevation keeps a polynomial and its bound) and decided
    by :func:`bernstein_nonnegative` (:meth:`violation` in stages, cheapest first).  Conservative: a
    limit touched exactly may be reported violated.
    """

    def __init__(self, max_velocity: ArrayLike, min_acceleration: ArrayLike, max_acceleration: ArrayLike,
                 min_height: float | None, thrust_to_weight: float, max_body_rate: float, degree: int = 5) -> None:
        D = int(degree)
        if D < 3:
            raise ValueError(f"degree must be >= 3, got {degree!r}")
        self.degree = D
        n = 3 * (D + 1) + 1  # x = [d (3 axes x D+1), 1]
        self._n = n
        self.size = 4 * D - 7  # coefficients of w^2 q^2 - N, the longest limit
        vm, amin, amax = (np.asarray(v, dtype=np.float64).reshape(3) for v in
                          (max_velocity, min_acceleration, max_acceleration))
        fact = _factorials(D + 1)

        def deriv(order: int, ax: int) -> np.ndarray:  # (n, D+1): x -> power coefficients of a derivative
            m = np.zeros((n, D + 1))
            for k in range(D + 1 - order):
                m[ax * (D + 1) + k + order, k] = 1.0 / fact[k]
            return m

        linear = []  # (sign, x -> power coefficients, constant)
        for ax in range(3):
            linear += [(-1.0, deriv(1, ax), vm[ax]), (1.0, deriv(1, ax), vm[ax])]
        for ax in range(3):
            linear += [(-1.0, deriv(2, ax), amax[ax]), (1.0, deriv(2, ax), -amin[ax])]
        names = ["velocity"] * 6 + ["acceleration"] * 6
        if min_height is not None:
            linear.append((1.0, deriv(0, 2), -float(min_height)))
            names.append("ground clearance")
        self.names: tuple[str, ...] = (*names, "thrust-to-weight", "body rate")
        lin = np.zeros((n, len(linear), D + 1))
        for r, (sign, m, const) in enumerate(linear):
            lin[:, r] = sign * m
            lin[n - 1, r, 0] += const
        self._rows = len(linear)
        self._linear = _frozen(lin.reshape(n, -1))
        self._lift = _frozen(_from_power(D + 1) @ _elevate(D + 1, self.size))  # power on [0, 1] -> Bernstein, lifted
        self._powers = np.arange(D + 1)
        # c = a + g e3 (3 x (D-1)) and j (3 x (D-2)): x -> power coefficients, then -> Bernstein per block
        st, sj = D - 1, D - 2
        cj = np.zeros((n, 3 * (st + sj)))
        blocks, powers = [], []
        for ax in range(3):
            cj[:, ax * st:(ax + 1) * st] = deriv(2, ax)[:, :st]
            blocks.append(_from_power(st))
            powers.append(np.arange(st))
        cj[n - 1, 2 * st] += GRAVITY
        for ax in range(3):
            o = 3 * st + ax * sj
            cj[:, o:o + sj] = deriv(3, ax)[:, :sj]
            blocks.append(_from_power(sj))
            powers.append(np.arange(sj))
        self._cj = _frozen(cj)
        self._cj_powers = np.concatenate(powers)
        k = cj.shape[1]
        conv = np.zeros((k, k))
        o = 0
        for blk in blocks:
            conv[o:o + blk.shape[0], o:o + blk.shape[0]] = blk
            o += blk.shape[0]
        self._cj_bernstein = _frozen(conv)
        # q = sum c_i c_i and c x j: quadratic forms in z = [c, j] (Bernstein products)
        sq, sc = 2 * st - 1, st + sj - 1
        quad = np.zeros((k, k, sq + 3 * sc))
        w_cc, w_cj = _product(st, st).reshape(st, st, -1), _product(st, sj).reshape(st, sj, -1)

        def cpos(ax: int) -> slice:
            return slice(ax * st, (ax + 1) * st)

        def jpos(ax: int) -> slice:
            return slice(3 * st + ax * sj, 3 * st + (ax + 1) * sj)

        for ax in range(3):
            quad[cpos(ax), cpos(ax), :sq] += w_cc
            nxt, prv = (ax + 1) % 3, (ax + 2) % 3
            out = slice(sq + ax * sc, sq + (ax + 1) * sc)
            quad[cpos(nxt), jpos(prv), out] += w_cj
            quad[cpos(prv), jpos(nxt), out] -= w_cj
        self._quad = _frozen(quad.reshape(k * k, -1))
        self._sq = sq
        # the limits on [q, c x j]: (n g)^2 - q (linear) and w^2 q^2 - |c x j|^2 (quadratic)
        self._thrust_limit = (float(thrust_to_weight) * GRAVITY) ** 2
        self._lift_q = _frozen(_elevate(sq, self.size))
        nqc = sq + 3 * sc
        rate = np.zeros((nqc, nqc, self.size))
        rate[:sq, :sq] = float(max_body_rate) ** 2 * _product(sq, sq).reshape(sq, sq, -1)
        w_nn = (_product(sc, sc) @ _elevate(2 * sc - 1, self.size)).reshape(sc, sc, -1)
        for ax in range(3):
            o = sq + ax * sc
            rate[o:o + sc, o:o + sc] -= w_nn
        self._rate = _frozen(rate.reshape(nqc * nqc, -1))
        _split(self.size, FIRST_SPLIT), _split(self.size, SPLIT)  # build the cached splits now, not in a step

    def _inputs(self, d: np.ndarray, width: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``x = [d, 1]`` ``(P, n)`` and the widths ``(P, 1)`` of pieces ``d`` ``(P, 3, D+1)``."""
        P = d.shape[0]
        x = np.empty((P, self._n))
        x[:, :-1] = d.reshape(P, -1)
        x[:, -1] = 1.0
        return x, np.asarray(width, dtype=np.float64)[:, None]

    def _linear_rows(self, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        """The velocity, acceleration (and ground) limits, Bernstein ``(P, rows, size)``."""
        P = x.shape[0]
        return ((x @ self._linear).reshape(P, self._rows, -1) * (w ** self._powers)[:, None, :]) @ self._lift

    def _products(self, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``[q, c x j]`` in Bernstein form (products of ``z = [c, j]``), ``(P, sq + 3 sc)``."""
        z = ((x @ self._cj) * w ** self._cj_powers) @ self._cj_bernstein
        return (z[:, :, None] * z[:, None, :]).reshape(x.shape[0], -1) @ self._quad

    def _thrust_row(self, qc: np.ndarray) -> np.ndarray:
        """``(n g)^2 - q``, ``(P, size)``."""
        return self._thrust_limit - qc[:, :self._sq] @ self._lift_q

    def _rate_row(self, qc: np.ndarray) -> np.ndarray:
        """``w^2 q^2 - |c x j|^2``, ``(P, size)``."""
        return (qc[:, :, None] * qc[:, None, :]).reshape(qc.shape[0], -1) @ self._rate

    def bernstein(self, d: np.ndarray, width: np.ndarray) -> np.ndarray:
        """The limit polynomials of pieces ``d`` ``(P, 3, D+1)`` over ``width`` ``(P,)`` s, as Bernstein
        coefficients ``(P, R, size)``, in the order of :attr:`names`."""
        x, w = self._inputs(d, width)
        out = np.empty((d.shape[0], self._rows + 2, self.size))
        out[:, :self._rows] = self._linear_rows(x, w)
        qc = self._products(x, w)
        out[:, self._rows] = self._thrust_row(qc)
        out[:, self._rows + 1] = self._rate_row(qc)
        return out

    def satisfied(self, d: np.ndarray, width: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
        """Per piece, whether the limits named (a subset of :attr:`names`) hold: ``(P,)`` bool.

        The limits named are decided in one :func:`bernstein_nonnegative` batch, as the rows of
        :meth:`bernstein`; only those named are formed."""
        x, w = self._inputs(d, width)
        parts = []
        linear = [i for i, name in enumerate(self.names[:self._rows]) if name in names]
        if linear:
            parts.append(self._linear_rows(x, w)[:, linear])
        thrust, rate = "thrust-to-weight" in names, "body rate" in names
        if thrust or rate:
            qc = self._products(x, w)
            if thrust:
                parts.append(self._thrust_row(qc)[:, None])
            if rate:
                parts.append(self._rate_row(qc)[:, None])
        if not parts:
            return np.ones(d.shape[0], dtype=bool)
        sel = np.concatenate(parts, axis=1) if len(parts) > 1 else parts[0]
        P, R, S = sel.shape
        return np.all(bernstein_nonnegative(sel.reshape(P * R, S)).reshape(P, R), axis=1)

    def violation(self, d: np.ndarray, width: np.ndarray) -> str | None:
        """The first violated limit of :attr:`names` (``"velocity"``, ``"acceleration"``, ``"ground
        clearance"``, ``"thrust-to-weight"`` or ``"body rate"``) of pieces ``d`` ``(P, 3, D+1)`` over
        ``width`` ``(P,)`` s, or ``None``.

        Decided in stages, cheapest first: the linear limits (velocity, acceleration, ground), then
        the thrust, then the body rate, each formed only when those before it hold (most of
        FindTime's rejected candidates fail the first stage); within a stage only the
        limits before the first one a sample proves violated are decided (:meth:`_first_violated`).
        The answer is :meth:`bernstein`'s rows decided in one batch, except where that batch would
        have run out of :data:`MAX_INTERVALS` (each stage has the whole budget)."""
        x, w = self._inputs(d, width)
        P = d.shape[0]
        r = self._first_violated(self._linear_rows(x, w))
        if r is not None:
            return self.names[r]
        qc = self._products(x, w)
        if self._first_violated(self._thrust_row(qc).reshape(P, 1, -1)) is not None:
            return "thrust-to-weight"
        if self._first_violated(self._rate_row(qc).reshape(P, 1, -1)) is not None:
            return "body rate"
        return None

    def proven_violated(self, d: np.ndarray, width: np.ndarray) -> np.ndarray:
        """Per piece of ``d`` ``(P, 3, D+1)`` over ``width`` ``(P,)`` s, whether a sample proves one of its
        linear limits (velocity, acceleration, ground) violated: ``(P,)`` bool.

        Where ``True``, :meth:`violation` of that piece alone is not ``None`` (a value below
        ``-PROOF_TOL`` of the row's scale is negative whatever the rounding, so no Bernstein
        subdivision certifies the row); ``False`` decides nothing.  One batch for many pieces: a
        FindTime scan skips the candidates it proves infeasible."""
        x, w = self._inputs(d, width)
        return np.any(self._proven(self._linear_rows(x, w)), axis=1)

    @staticmethod
    def _proven(rows: np.ndarray) -> np.ndarray:
        """``(P, R)`` bool: rows ``(P, R, S)`` (Bernstein) with a value at one of :data:`VIOLATION_SAMPLES`
        points below ``-PROOF_TOL`` of the row's scale (proven negative)."""
        P, R, S = rows.shape
        flat = rows.reshape(P * R, S)
        low = (flat @ _values(S, VIOLATION_SAMPLES)).min(axis=1) + PROOF_TOL * np.abs(flat).max(axis=1)
        return (low < 0.0).reshape(P, R)

    @staticmethod
    def _first_violated(rows: np.ndarray) -> int | None:
        """The first row of ``rows`` ``(P, R, S)`` (Bernstein, pieces x limits) that
        :func:`bernstein_nonnegative` does not certify on every piece, or ``None``.

        The rows are evaluated at :data:`VIOLATION_SAMPLES` points per piece first (:meth:`_proven`);
        only the rows before the first one proven violated on some piece are decided."""
        P, R, S = rows.shape
        if not rows.size or float(rows.min()) >= 0.0:  # every coefficient >= 0: certified, no sample negative
            return None
        proven = np.flatnonzero(SegmentLimits._proven(rows).any(axis=0))
        first = int(proven[0]) if proven.size else R
        if first:
            ok = bernstein_nonnegative(rows[:, :first].reshape(P * first, S)).reshape(P, first).all(axis=0)
            if not ok.all():
                return int(np.argmin(ok))
        return first if first < R else None


def segment_extrema(d: np.ndarray, width: np.ndarray, rtol: float = EXTREMA_RTOL) -> tuple[
        np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Bounds of the velocity and acceleration per axis and of the lowest z of polynomial pieces.

    Parameters
    ----------
    d : (P, 3, D+1)
        Taylor form of each piece per axis (``D >= 2``).
    width : (P,) s
    rtol : float
        Tightness of the bounds relative to each polynomial's scale (:func:`poly_max`).

    Returns
    -------
    v_lo, v_hi, a_lo, a_hi : (P, 3)
        m/s, m/s^2: a lower bound of each minimum and an upper bound of each maximum.
    z_lo : (P,) m
        A lower bound of the lowest z, likewise.
    """
    P = d.shape[0]
    c = power_form(d)
    D1 = c.shape[2]
    vel = (c[:, :, 1:] * np.arange(1.0, D1)).reshape(3 * P, D1 - 1)
    acc = (c[:, :, 2:] * (np.arange(1.0, D1 - 1) * np.arange(2.0, D1))).reshape(3 * P, D1 - 2)
    w3 = np.repeat(width, 3)
    v_hi = poly_max(vel, w3, rtol)[1]
    v_lo = -poly_max(-vel, w3, rtol)[1]
    a_hi = poly_max(acc, w3, rtol)[1]
    a_lo = -poly_max(-acc, w3, rtol)[1]
    z_lo = -poly_max(-c[:, 2], width, rtol)[1]
    return v_lo.reshape(P, 3), v_hi.reshape(P, 3), a_lo.reshape(P, 3), a_hi.reshape(P, 3), z_lo


def thrust_and_body_rate(d: np.ndarray, width: np.ndarray) -> tuple[float, float]:
    """Largest thrust-to-weight ratio and body rate (rad/s) over polynomial pieces (upper bounds, tight).

    Parameters
    ----------
    d : (P, 3, D+1)
        Taylor form of each piece per axis (the axes share the pieces; ``D >= 3``).
    width : (P,) s

    Notes
    -----
    The thrust is ``sqrt(max q) / g`` with ``q = |a + g e3|^2`` (:func:`bernstein_max`, to
    :data:`MAX_RTOL`).  The body rate ``r = sqrt(N) / q`` (``N = |c x j|^2``) is not a
    polynomial, but ``r <= L`` is ``L^2 q^2 - N >= 0``: the rate is bracketed between its largest
    value at the ends of :data:`RATE_GRID` intervals per piece and the largest bound
    ``sqrt(max N) / min q`` (Bernstein coefficients) of those intervals, and the bracket is
    bisected with :func:`bernstein_nonnegative` to :data:`RATE_RTOL`; the upper end is returned.
    Infinite where ``|c|`` falls to :data:`FREE_FALL_ACCEL` with a nonzero ``c x j`` (the thrust
    direction is undefined there), as :meth:`lodwlib.trajectory.Trajectory.thrust_and_body_rate`.
    """
    width = np.asarray(width, dtype=np.float64)
    q, N, moving = _thrust_bernstein(d, width)
    ttw = math.sqrt(max(float(bernstein_max(q)[1].max()), 0.0)) / GRAVITY
    ff = FREE_FALL_ACCEL**2
    gq = (q @ _split(q.shape[1], RATE_GRID)).reshape(-1, q.shape[1])
    gN = (N @ _split(N.shape[1], RATE_GRID)).reshape(-1, N.shape[1])
    q_ends = np.concatenate([gq[:, 0], gq[:, -1]])
    n_ends = np.concatenate([gN[:, 0], gN[:, -1]])
    if np.any((q_ends <= ff) & np.tile(np.repeat(moving, RATE_GRID), 2)):
        return ttw, math.inf
    n_max = gN.max(axis=1)
    if float(n_max.max()) <= 0.0:
        return ttw, 0.0
    lo = float(np.max(np.where(q_ends > ff, np.sqrt(np.maximum(n_ends, 0.0)) / np.maximum(q_ends, ff), 0.0)))
    q_min = gq.min(axis=1)
    hi = math.inf
    if float(q_min.min()) > ff:
        hi = float(np.max(np.sqrt(np.maximum(n_max, 0.0)) / q_min))
    q2 = _bern_mul(q, q)
    Np = N @ _elevate(N.shape[1], q2.shape[1])

    def within(rate: float) -> bool:
        return bool(bernstein_nonnegative(rate * rate * q2 - Np).all())

    if not math.isfinite(hi):  # a grid interval may reach free fall: grow the bracket until certified
        hi = max(2.0 * lo, 1e-3)
        while not within(hi):
            hi *= 2.0
            if hi > 1e12:
                return ttw, math.inf
    while hi - lo > RATE_RTOL * hi:
        mid = 0.5 * (lo + hi)
        if within(mid):
            hi = mid
        else:
            lo = mid
    return ttw, hi
