"""Thrust regulation (Section IV): optimal bang-bang thrust compensation in closed form.

In the paper's transformed state ``X = [X1, X2, X3, X4]`` (y, v_y, z, v_z with
the planned thrust folded in) the dynamics are ``X1' = X2``,
``X2' = -(f_o/m) sin phi(t)``, ``X3' = X4``, ``X4' = (f_o/m) cos phi(t)`` with
``phi(t) = phi0 + omega t``.  The terminal state is affine in ``f_o``; for a
piecewise-constant ``f_o`` it is a closed form of the switching times.

The problem over all ``f_o(t)`` in ``[f_low, f_high]`` is convex (linear
dynamics, quadratic cost, box), so its optimum is global; the costate is
linear in time, so the optimum is bang-bang.  :func:`solve_switching_times`
finds it in two stages: the problem discretised on a coarse grid with a small
regulariser (unique optimum also where the target is reachable exactly),
solved by Newton's method with continuation on its 4-dimensional dual, gives
the switching structure; Gauss-Newton on the closed-form terminal state and
its exact gradient then polishes the switching times (see
``docs/thrust-notes.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._validation import as_finite_array, as_finite_float, as_positive_float
from .errors import InvalidInputError

__all__ = ["ThrustSchedule", "solve_switching_times", "terminal_transformed_state"]

#: Below this |omega h| (half-interval phase) the closed forms switch to their Taylor series.
_SERIES_BELOW = 1e-3
#: Intervals of the discretised, regularised problem that finds the switching structure.
_COARSE_INTERVALS = 128
#: Relative size of the regulariser of the coarse problem (it only has to reveal the structure).
_COARSE_EPS = 1e-6
#: Newton iterations per continuation stage on the coarse dual.
_MAX_NEWTON = 20
#: Factor by which the regulariser shrinks per continuation stage.
_EPS_FACTOR = 8.0
#: Function evaluations of the Gauss-Newton polish of the switching times, and its tolerances.
_MAX_POLISH = 100
_POLISH_XTOL = 1e-15


def _sinc(x: np.ndarray) -> np.ndarray:
    return np.sinc(x / np.pi)


def _q(x: np.ndarray) -> np.ndarray:
    """``(sin x - x cos x) / x^2`` (stable near 0, where it is ``x/3 - x^3/30``)."""
    small = np.abs(x) < _SERIES_BELOW
    xs = np.where(small, 1.0, x)
    return np.where(small, x / 3.0 - x**3 / 30.0, (np.sin(xs) - xs * np.cos(xs)) / (xs * xs))


def _kernel_integrals(a: np.ndarray, b: np.ndarray, phi0: float, omega: float, T: float, m: float) -> np.ndarray:
    """``int_a^b g(tau) dtau`` per interval in closed form, shape ``(J, 4)``.

    ``g = [-(T-t) sin phi, -sin phi, (T-t) cos phi, cos phi] / m`` with
    ``phi = phi0 + omega t``.  With ``c`` the midpoint and ``h`` the half
    length: ``int e^{i phi} = 2h e^{i phi(c)} sinc(omega h)`` and
    ``int (t - c) e^{i phi} = 2i h^2 e^{i phi(c)} q(omega h)``.
    """
    h = 0.5 * (b - a)
    c = 0.5 * (b + a)
    x = omega * h
    rot = np.exp(1j * (phi0 + omega * c))
    e0 = 2.0 * h * _sinc(x) * rot
    e1 = (T - c) * e0 - 2j * h * h * _q(x) * rot  # int (T - t) e^{i phi}
    return np.stack([-e1.imag, -e0.imag, e1.real, e0.real], axis=1) / m


def _free(x0: np.ndarray, T: float) -> np.ndarray:
    return np.array([x0[0] + T * x0[1], x0[1], x0[2] + T * x0[3], x0[3]])


def _breakpoints(switch_times: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    edges = np.concatenate([[0.0], np.clip(np.sort(switch_times), 0.0, T), [T]])
    high = np.arange(edges.size - 1) % 2 == 1  # starts at f_low, alternates
    return edges[:-1], edges[1:], high


def _terminal(x: np.ndarray, times: np.ndarray, phi0: float, omega: float, T: float, m: float, fl: float,
              fu: float) -> np.ndarray:
    a, b, high = _breakpoints(times, T)
    return _free(x, T) + np.where(high, fu, fl) @ _kernel_integrals(a, b, phi0, omega, T, m)


def terminal_transformed_state(x0: object, switch_times: object, phi0: float, omega: float, horizon: float,
                               mass: float, f_low: float, f_high: float) -> np.ndarray:
    """Transformed terminal state ``X(horizon)`` (4,) of the bang-bang ``f_o`` with these switching times.

    ``f_o`` is ``f_low`` on ``[0, t_1)``, ``f_high`` on ``[t_1, t_2)``, ... (``switch_times`` in s, sorted
    here).  Closed form: see :func:`_kernel_integrals`.
    """
    x = as_finite_array(x0, "x0", (4,))
    ts = as_finite_array(switch_times, "switch_times", (-1,))
    T = as_positive_float(horizon, "horizon")
    m = as_positive_float(mass, "mass")
    return _terminal(x, ts, as_finite_float(phi0, "phi0"), as_finite_float(omega, "omega"), T, m,
                     as_finite_float(f_low, "f_low"), as_finite_float(f_high, "f_high"))


@dataclass(frozen=True)
class ThrustSchedule:
    """Bang-bang thrust compensation ``f_o`` on ``[0, horizon]`` (result of :func:`solve_switching_times`).

    Attributes
    ----------
    switch_times : (m,) s
        Sorted, in ``[0, horizon]``; ``f_o`` starts at ``f_low`` and alternates.
    cost : float
        ``J_ocp = (X(T) - X_T)^T Gamma (X(T) - X_T)``.
    terminal : (4,)
        Predicted transformed terminal state ``X(T)``.
    f_low, f_high : N
    horizon : s
    """

    switch_times: np.ndarray
    cost: float
    terminal: np.ndarray
    f_low: float
    f_high: float
    horizon: float

    def f_o(self, t: float) -> float:
        """``f_o`` at time ``t`` (s, from the start of the schedule)."""
        n = int(np.searchsorted(self.switch_times, t, side="right"))
        return self.f_high if n % 2 == 1 else self.f_low

    def average(self, t0: float, t1: float) -> float:
        """Mean of ``f_o`` over ``[t0, t1]`` (what a control period should command)."""
        if t1 <= t0:
            return self.f_o(t0)
        edges = np.concatenate([[0.0], self.switch_times, [math.inf]])
        lo, hi = np.maximum(edges[:-1], t0), np.minimum(edges[1:], t1)
        length = np.clip(hi - lo, 0.0, None)
        vals = np.where(np.arange(length.size) % 2 == 1, self.f_high, self.f_low)
        return float(length @ vals / (t1 - t0))


def _kernel(tau: np.ndarray, phi0: float, omega: float, T: float, m: float) -> np.ndarray:
    """``g(tau)``, shape ``(..., 4)``."""
    ph = phi0 + omega * tau
    rem = T - tau
    sn, cs = np.sin(ph), np.cos(ph)
    return np.stack([-rem * sn, -sn, rem * cs, cs], axis=-1) / m


def _coarse(c: np.ndarray, gam: np.ndarray, phi0: float, omega: float, T: float, m: float, fl: float,
            fu: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Discretised convex problem (regularised), by Newton on its 4-D dual with continuation.

    The regulariser ``eps/2 int (u - mid)^2`` makes ``u*(lam) = clip(mid - s/eps)``
    and the dual smooth; ``eps`` starts large (all intervals unsaturated) and
    shrinks by :data:`_EPS_FACTOR` per stage down to :data:`_COARSE_EPS` of its
    start, each stage warm-started, so that Newton always sees curvature.
    Returns the interval edges ``(K+1,)``, the control per interval ``(K,)``
    and its (unregularised) cost.
    """
    edges = np.linspace(0.0, T, _COARSE_INTERVALS + 1)
    G = _kernel_integrals(edges[:-1], edges[1:], phi0, omega, T, m).T  # (4, K)
    h = np.diff(edges)
    mid, half, inv = 0.5 * (fl + fu), 0.5 * (fu - fl), 1.0 / gam
    lam = gam * (c + G @ np.full(h.size, mid))
    eps = float(np.max(np.abs(lam @ G) / h)) / half + 1e-300
    eps_end = eps * _COARSE_EPS

    def dual(lv: np.ndarray, e: float) -> tuple[float, np.ndarray]:
        uv = np.clip(mid - (lv @ G) / (h * e), fl, fu)
        return float(-0.5 * lv @ (inv * lv) + lv @ (c + G @ uv) + 0.5 * e * h @ (uv - mid) ** 2), uv

    while True:
        val, u = dual(lam, eps)
        for _ in range(_MAX_NEWTON):
            grad = c + G @ u - inv * lam
            free = (u > fl) & (u < fu)
            hess = -np.diag(inv) - (G[:, free] / (h[free] * eps)) @ G[:, free].T
            step = -np.linalg.solve(hess, grad)
            t = 1.0
            while t > 1e-12:  # backtracking: the dual is concave, a Newton step may overshoot a kink
                cval, cu = dual(lam + t * step, eps)
                if cval >= val:
                    break
                t *= 0.5
            else:
                break
            lam, val, u = lam + t * step, cval, cu
            if t * np.abs(step).max() <= 1e-13 * (np.abs(lam).max() + 1e-300):
                break
        if eps <= eps_end:
            break
        eps = max(eps / _EPS_FACTOR, eps_end)
    r = c + G @ u  # u is the control of the final lam and eps
    return edges, u, float(r @ (gam * r))


def _initial_switches(edges: np.ndarray, u: np.ndarray, fl: float, fu: float, n: int) -> np.ndarray:
    """Switching times of the coarse control (crossings of the mid value), ``f_o(0) = f_low`` convention."""
    mid = 0.5 * (fl + fu)
    high = u > mid
    times = []
    if high[0]:
        times.append(0.0)
    for j in np.nonzero(high[1:] != high[:-1])[0]:
        # interpolate where the control crosses mid between the centres of intervals j and j+1
        c0, c1 = 0.5 * (edges[j] + edges[j + 1]), 0.5 * (edges[j + 1] + edges[j + 2])
        w = (mid - u[j]) / (u[j + 1] - u[j])
        times.append(c0 + w * (c1 - c0))
    out = np.array(times[:n], dtype=np.float64)
    return np.concatenate([out, np.full(n - out.size, edges[-1])])


def _polish(t0: np.ndarray, x: np.ndarray, xt: np.ndarray, gam: np.ndarray, phi0: float, omega: float,
            T: float, m: float, fl: float, fu: float) -> np.ndarray:
    """Gauss-Newton (scipy ``least_squares``, trust region) on the switching times, exact gradient.

    Padding switches (at ``T``) are held first; then the first of them is
    released, bounded below by the last real switch (a short final segment
    may pay: the velocity rows of the gradient do not vanish at ``T``).
    """
    from scipy.optimize import least_squares

    t0 = np.sort(np.clip(t0, 0.0, T))
    sq = np.sqrt(gam)
    sign = np.where(np.arange(t0.size) % 2 == 0, fl - fu, fu - fl)  # d X(T) / d t_i = sign_i g(t_i)

    def solve(start: np.ndarray, move: np.ndarray, lower: np.ndarray) -> np.ndarray:
        if not np.any(move):
            return start

        def full(v: np.ndarray) -> np.ndarray:
            t = start.copy()
            t[move] = v
            return t

        def res(v: np.ndarray) -> np.ndarray:
            return sq * (_terminal(x, full(v), phi0, omega, T, m, fl, fu) - xt)

        def jac(v: np.ndarray) -> np.ndarray:
            return sq[:, None] * (sign[move][:, None] * _kernel(v, phi0, omega, T, m)).T

        v0 = np.clip(start[move], lower[move], T)
        sol = least_squares(res, v0, jac=jac, bounds=(lower[move], np.full(v0.size, T)), method="trf",
                            xtol=_POLISH_XTOL, ftol=_POLISH_XTOL, gtol=_POLISH_XTOL, max_nfev=_MAX_POLISH)
        return np.sort(full(sol.x))

    def cost(t: np.ndarray) -> float:
        r = _terminal(x, t, phi0, omega, T, m, fl, fu) - xt
        return float(r @ (gam * r))

    zero = np.zeros(t0.size)
    real = t0 < T
    best = solve(t0, real, zero)
    pad = np.nonzero(~real)[0]
    if pad.size:
        start = best.copy()
        move = real.copy()
        move[pad[0]] = True
        lower = zero.copy()
        lower[pad[0]] = float(best[real].max()) if np.any(real) else 0.0
        start[pad[0]] = T - 1e-9 * T
        other = solve(start, move, lower)
        if cost(other) < cost(best):
            best = other
    return best


def solve_switching_times(
    x0: object,
    x_target: object,
    phi0: float,
    omega: float,
    horizon: float,
    mass: float,
    f_low: float,
    f_high: float,
    weights: object = (1.0, 1.0, 1.0, 1.0),
    n_switches: int = 4,
) -> ThrustSchedule:
    """Optimal bang-bang ``f_o`` in ``[f_low, f_high]`` minimising ``J_ocp`` at ``horizon`` (Section IV).

    Parameters
    ----------
    x0, x_target : (4,)
        Transformed initial and target states ``[X1, X2, X3, X4]`` (m, m/s, m, m/s).
    phi0 : rad
        Current roll angle; ``phi(t) = phi0 + omega t``.
    omega : rad/s
        Average planned roll rate.
    horizon : s
        ``T_F`` > 0.
    mass : kg
    f_low, f_high : N
        Bounds of ``f_o`` (``f_low < f_high``).
    weights : (4,)
        Diagonal of ``Gamma``, all > 0.
    n_switches : int
        ``m``, the number of switching times (the paper's 4).

    Returns
    -------
    ThrustSchedule

    Notes
    -----
    Two stages.  (1) The convex problem discretised on
    :data:`_COARSE_INTERVALS` intervals, with a small regulariser that makes
    its optimum unique also where the target is reachable exactly, solved by
    Newton's method on its 4-dimensional dual: this reveals the switching
    structure (the costate is linear in time, so the optimum is bang-bang).
    (2) The switching times are polished by Gauss-Newton on the closed-form
    terminal state and its exact gradient.
    """
    x = as_finite_array(x0, "x0", (4,))
    xt = as_finite_array(x_target, "x_target", (4,))
    phi0 = as_finite_float(phi0, "phi0")
    omega = as_finite_float(omega, "omega")
    T = as_positive_float(horizon, "horizon")
    m = as_positive_float(mass, "mass")
    fl, fu = as_finite_float(f_low, "f_low"), as_finite_float(f_high, "f_high")
    if not fl < fu:
        raise InvalidInputError(f"f_low must be < f_high, got {fl:g} and {fu:g}")
    gam = as_finite_array(weights, "weights", (4,))
    if np.any(gam <= 0.0):
        raise InvalidInputError(f"weights must be > 0, got {gam.tolist()}")
    if isinstance(n_switches, bool) or not isinstance(n_switches, int) or n_switches < 1:
        raise InvalidInputError(f"n_switches must be an integer >= 1, got {n_switches!r}")
    c = _free(x, T) - xt
    edges, u, coarse_cost = _coarse(c, gam, phi0, omega, T, m, fl, fu)

    def cost_of(t: np.ndarray) -> float:
        r = _terminal(x, t, phi0, omega, T, m, fl, fu) - xt
        return float(r @ (gam * r))

    starts = [_initial_switches(edges, u, fl, fu, n_switches)]
    # Where the coarse optimum is not bang-bang (the target is reachable exactly, zero cost), the
    # mid-value crossings are a poor start: spread starts, with and without f_o(0) = f_high.
    starts += [T * np.concatenate([[0.0] * k, np.linspace(0.1, 0.9, n_switches - k)]) for k in (0, 1)]
    starts += [T * np.linspace(0.2, 0.8, n_switches), T * np.concatenate([[0.0], np.linspace(0.15, 0.85,
                                                                                         n_switches - 1)])]
    best, best_cost = None, math.inf
    for start in starts:
        times = _polish(start, x, xt, gam, phi0, omega, T, m, fl, fu)
        cost = cost_of(times)
        if cost < best_cost:
            best, best_cost = times, cost
        if best_cost <= coarse_cost:  # at least as good as the discretised optimum: done
            break
    assert best is not None
    terminal = _terminal(x, best, phi0, omega, T, m, fl, fu)
    r = terminal - xt
    return ThrustSchedule(switch_times=best, cost=float(r @ (gam * r)), terminal=terminal, f_low=fl,
                          f_high=fu, horizon=T)
