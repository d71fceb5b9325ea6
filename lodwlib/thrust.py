"""Thrust regulation (Section IV): optimal bang-bang thrust compensation in closed form.

In the paper's transformed state ``X = [X1, X2, X3, X4]`` (y, v_y, z, v_z with
the planned thrust folded in) the dynamics are ``X1' = X2``,
``X2' = -(f_o/m) sin phi(t)``, ``X3' = X4``, ``X4' = (f_o/m) cos phi(t)`` with
``phi(t) = phi0 + omega t``.  The terminal state is affine in ``f_o``; for a
piecewise-constant ``f_o`` it is a closed form of the switching times.

The problem over all ``f_o(t)`` in ``[f_low, f_high]`` is convex (linear
dynamics, quadratic cost, box), so its optimum is global; the costate is
linear in time, so the optimum is bang-bang, switching at the sign changes of
``s(t) = lam^T g(t)`` with ``lam = Gamma (X(T) - X_T)``.
:func:`solve_switching_times` polishes candidate switching times by an
active-set Newton method on the closed-form terminal state and its exact
derivatives, and certifies the result by the duality gap of the convex
problem, which is zero exactly when the switches are the sign changes of
``s`` (see ``docs/thrust-notes.md``).

Package-internal (not in ``__all__``; for the tests and ``scripts/bench_thrust.py``):
:func:`kernel_integrals`, :func:`free_terminal`, :class:`SwitchingProblem`,
:func:`duality_gap` and :data:`GAP_RTOL`.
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
#: Grid of the switching function: this many intervals, plus this many per radian of roll over the horizon.
_GRID_MIN = 16
_GRID_PER_RAD = 8.0
#: Newton iterations on the switching times per start (including the KKT checks).
_MAX_NEWTON = 50
#: Converged: reduced gradient below this times its bound, a Newton step below this times the horizon, or
#: a predicted decrease (Newton decrement) below this times the cost.
_GRAD_TOL = 1e-13
_STEP_TOL = 1e-12
_DECREMENT_TOL = 1e-12
#: A constraint is released when its KKT multiplier is below minus this times the gradient's bound.
_KKT_TOL = 1e-10
#: Ridge, relative to the mean diagonal: on the Gauss-Newton matrix where the Newton matrix is not positive
#: definite, and on the Gram matrix of the minimum-norm start (singular for omega = 0).
_RIDGE = 1e-12
#: Sufficient decrease (Armijo) and the most halvings of the backtracking line search.
_ARMIJO = 1e-4
_MAX_HALVINGS = 12
#: Newton steps refining each zero of the switching function from its grid bracket (twice as many
#: regula falsi steps locate an extremum).
_ROOT_STEPS = 3
#: Accepted relative duality gap: then J - min J <= 2 gap <= GAP_RTOL J.
GAP_RTOL = 1e-8
#: A cost below this times the problem's squared scale (``|c| + max|f| int |g|``, Gamma-weighted) is zero.
_ZERO_COST = 1e-24
#: Restarts from the sign changes of the switching function at the last polished schedule, per start.
_MAX_ROUNDS = 4


def _sinc(x: np.ndarray) -> np.ndarray:
    return np.sinc(x / np.pi)


def _q(x: np.ndarray) -> np.ndarray:
    """``(sin x - x cos x) / x^2`` (stable near 0, where it is ``x/3 - x^3/30``)."""
    small = np.abs(x) < _SERIES_BELOW
    xs = np.where(small, 1.0, x)
    return np.where(small, x / 3.0 - x**3 / 30.0, (np.sin(xs) - xs * np.cos(xs)) / (xs * xs))


def kernel_integrals(a: np.ndarray, b: np.ndarray, phi0: float, omega: float, T: float, m: float) -> np.ndarray:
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


def free_terminal(x0: np.ndarray, T: float) -> np.ndarray:
    """``X_free``: the transformed terminal state (4,) at ``T`` with ``f_o = 0`` (package-internal)."""
    return np.array([x0[0] + T * x0[1], x0[1], x0[2] + T * x0[3], x0[3]])


def _breakpoints(switch_times: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    edges = np.concatenate([[0.0], np.clip(np.sort(switch_times), 0.0, T), [T]])
    high = np.arange(edges.size - 1) % 2 == 1  # starts at f_low, alternates
    return edges[:-1], edges[1:], high


def _terminal(x: np.ndarray, times: np.ndarray, phi0: float, omega: float, T: float, m: float, fl: float,
              fu: float) -> np.ndarray:
    a, b, high = _breakpoints(times, T)
    return free_terminal(x, T) + np.where(high, fu, fl) @ kernel_integrals(a, b, phi0, omega, T, m)


def terminal_transformed_state(x0: object, switch_times: object, phi0: float, omega: float, horizon: float,
                               mass: float, f_low: float, f_high: float) -> np.ndarray:
    """Transformed terminal state ``X(horizon)`` (4,) of the bang-bang ``f_o`` with these switching times.

    ``f_o`` is ``f_low`` on ``[0, t_1)``, ``f_high`` on ``[t_1, t_2)``, ... (``switch_times`` in s, sorted
    here).  Closed form: see :func:`kernel_integrals`.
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
    certified : bool
        Whether the solver certified the result as the global optimum over all admissible ``f_o``:
        a polished start passed the duality-gap test (``2 gap <= GAP_RTOL J``), or reached a cost
        below the problem's zero-cost floor (an exactly reachable target).  Then
        ``gap <= GAP_RTOL / (1 - GAP_RTOL) * cost`` or ``cost`` is below that floor.  ``False`` when no
        start passed (far outside the paper's range, see ``docs/thrust-notes.md``), and by default for
        a schedule not made by :func:`solve_switching_times`.
    gap : float
        Bound of the excess cost, ``cost - min J >= 0`` (min over all admissible ``f_o``; same unit as
        ``cost``): ``cost`` minus the best lower bound of ``min J`` the solver found (0, and
        ``J - 2 gap`` by weak duality at each polished start, :func:`duality_gap`).  Valid unless the
        switching function has a pair of zeros inside one grid interval that its derivative does not
        flag (the certificate's one blind spot).  ``nan`` when unknown.
    """

    switch_times: np.ndarray
    cost: float
    terminal: np.ndarray
    f_low: float
    f_high: float
    horizon: float
    certified: bool = False
    gap: float = math.nan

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


class SwitchingProblem:
    """One instance of the convex problem, with the scalar closed forms of the solver's inner loops.

    The vectors have 4 entries, where numpy's per-call overhead (about 1 us) exceeds the arithmetic, so
    the closed forms are pure-Python floats; only the switching function is sampled with numpy, on a grid of
    :data:`_GRID_MIN` + :data:`_GRID_PER_RAD` per radian of roll intervals.

    Parameters
    ----------
    x, xt : (4,)
        Initial and target transformed states.
    phi0 : rad
    omega : rad/s
    T : s
    m : kg
    fl, fu : N
    gam : (4,)
        Diagonal of ``Gamma``.
    """

    __slots__ = ("phi0", "omega", "T", "m", "fl", "fu", "gam", "c", "ft", "base", "zero_cost", "gnorm", "step",
                 "trig")

    def __init__(self, x: np.ndarray, xt: np.ndarray, phi0: float, omega: float, T: float, m: float, fl: float,
                 fu: float, gam: np.ndarray) -> None:
        self.phi0, self.omega, self.T, self.m, self.fl, self.fu = phi0, omega, T, m, fl, fu
        self.gam = tuple(float(v) for v in gam)
        x0, x1, x2, x3 = (float(v) for v in x)
        c = (x0 + T * x1 - float(xt[0]), x1 - float(xt[1]), x2 + T * x3 - float(xt[2]), x3 - float(xt[3]))
        self.c = c
        # residual of f_o = f_low throughout; each switch then adds (u_before - u_after) int_0^t g
        ft = self.ft = self.integral(T)
        self.base = tuple(c[k] + fl * ft[k] for k in range(4))
        fmax = max(abs(fl), abs(fu))
        reach = (T * T / m, T / m, T * T / m, T / m)  # bound of |int_0^T g_k|
        self.zero_cost = _ZERO_COST * sum(self.gam[k] * (abs(c[k]) + fmax * reach[k]) ** 2 for k in range(4))
        self.gnorm = math.sqrt(sum(self.gam[k] * (reach[k] / T) ** 2 for k in range(4)))  # bound of |g|_Gamma
        k = _GRID_MIN + math.ceil(_GRID_PER_RAD * abs(omega) * T)
        self.step = T / k
        tg = np.linspace(0.0, T, k + 1)
        ph = phi0 + omega * tg
        sn, cs, rem = np.sin(ph), np.cos(ph), T - tg
        # on the grid: m s = [-lam_0, lam_2, -lam_1, lam_3] . trig, m ds/dt likewise (see switching_on_grid)
        self.trig = np.array([rem * sn, rem * cs, sn, cs])

    def integral(self, t: float) -> tuple[float, float, float, float]:
        """``int_0^t g(tau) dtau`` (see :func:`kernel_integrals`, here with ``a = 0, b = t``)."""
        h = 0.5 * t
        x = self.omega * h
        if abs(x) < _SERIES_BELOW:
            x2 = x * x
            sc, q = 1.0 - x2 / 6.0 + x2 * x2 / 120.0, x / 3.0 - x * x2 / 30.0
        else:
            sx = math.sin(x)
            sc, q = sx / x, (sx - x * math.cos(x)) / (x * x)
        th = self.phi0 + x
        cs, sn = math.cos(th), math.sin(th)
        a = 2.0 * h * sc / self.m
        b = 2.0 * h * h * q / self.m
        rc = self.T - h
        return b * cs - rc * a * sn, -a * sn, rc * a * cs + b * sn, a * cs

    def kernel(self, t: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """``g(t)`` and ``dg/dt(t)``, each (4,)."""
        om = self.omega
        ph = self.phi0 + om * t
        sn, cs = math.sin(ph) / self.m, math.cos(ph) / self.m
        rem = self.T - t
        return (-rem * sn, -sn, rem * cs, cs), (sn - om * rem * cs, -om * cs, -cs - om * rem * sn, -om * sn)

    def residual(self, times: list[float]) -> list[float]:
        """``X(T) - X_T`` (4,) of the bang-bang ``f_o`` switching at ``times`` (sorted, in ``[0, T]``)."""
        r = list(self.base)
        du = self.fu - self.fl
        for i, t in enumerate(times):
            f = self.integral(t)
            s = -du if i % 2 == 0 else du
            r[0] += s * f[0]
            r[1] += s * f[1]
            r[2] += s * f[2]
            r[3] += s * f[3]
        if len(times) % 2 == 1:  # ends at f_high
            ft = self.ft
            r[0] += du * ft[0]
            r[1] += du * ft[1]
            r[2] += du * ft[2]
            r[3] += du * ft[3]
        return r

    def cost(self, r: list[float]) -> float:
        """``r^T Gamma r``."""
        g = self.gam
        return g[0] * r[0] * r[0] + g[1] * r[1] * r[1] + g[2] * r[2] * r[2] + g[3] * r[3] * r[3]

    def switching(self, lam: list[float], t: float) -> tuple[float, float]:
        """Switching function ``s(t) = lam^T g(t)`` and ``ds/dt``."""
        g, d = self.kernel(t)
        return (lam[0] * g[0] + lam[1] * g[1] + lam[2] * g[2] + lam[3] * g[3],
                lam[0] * d[0] + lam[1] * d[1] + lam[2] * d[2] + lam[3] * d[3])

    def switching_on_grid(self, lam: list[float]) -> np.ndarray:
        """``s`` and ``ds/dt`` on the grid, shape ``(2, K + 1)``.

        ``g = [-(T-t) sin, -sin, (T-t) cos, cos] / m`` and ``dg/dt`` are combinations of the rows
        ``[(T-t) sin, (T-t) cos, sin, cos]`` of :attr:`trig`.
        """
        l0, l1, l2, l3 = lam
        w = self.omega
        return np.dot([[-l0, l2, -l1, l3], [-w * l2, -w * l0, l0 - w * l3, -w * l1 - l2]], self.trig) / self.m


def _ldl_solve(a: list[list[float]], b: list[float]) -> list[float] | None:
    """``a^-1 b`` for a small symmetric ``a`` (overwritten) by ``L D L^T``; ``None`` unless positive definite."""
    n = len(b)
    for j in range(n):
        aj = a[j]
        for k in range(j):
            aj[j] -= aj[k] * aj[k] * a[k][k]
        if not aj[j] > 0.0:
            return None
        for i in range(j + 1, n):
            ai = a[i]
            v = ai[j]
            for k in range(j):
                v -= ai[k] * aj[k] * a[k][k]
            ai[j] = v / aj[j]
    y = b[:]
    for i in range(n):
        ai = a[i]
        for k in range(i):
            y[i] -= ai[k] * y[k]
    for i in range(n):
        y[i] /= a[i][i]
    for i in range(n - 1, -1, -1):
        for k in range(i + 1, n):
            y[i] -= a[k][i] * y[k]
    return y


def _free_groups(act: list[bool]) -> list[tuple[int, int]]:
    """Runs ``(first, last)`` of switches tied by active order constraints that can still move.

    ``act[c]`` is constraint ``c`` (``t_0 >= 0``; ``t_c >= t_(c-1)``; ``t_(n-1) <= T`` for ``c = n``).  A run
    touching an active bound is fixed, and so is a run of even size (its switches cancel: moving it changes
    nothing); a run of odd size moves as one switch.
    """
    n = len(act) - 1
    out = []
    i = 0
    while i < n:
        j = i
        while j + 1 < n and act[j + 1]:
            j += 1
        if not ((i == 0 and act[0]) or (j == n - 1 and act[n]) or (j - i) % 2 == 1):
            out.append((i, j))
        i = j + 1
    return out


def _most_negative_multiplier(grad: list[float], act: list[bool]) -> tuple[float, int]:
    """Most negative KKT multiplier of the active order constraints, and its constraint.

    With ``a_c = e_c - e_(c-1)`` (``e_-1 = e_n = 0``) the gradient of the cost is ``sum mu_c a_c``, so
    ``grad_i = mu_i - mu_(i+1)``: solved along each run of active constraints, from whichever end is not a
    bound (both ends bounds cannot be active together).
    """
    n = len(grad)
    best, where = math.inf, -1
    c = 0
    while c <= n:
        if not act[c]:
            c += 1
            continue
        e = c
        while e + 1 <= n and act[e + 1]:
            e += 1
        mu = {}
        if e < n:  # backward from grad_e = mu_e
            mu[e] = grad[e]
            for k in range(e - 1, c - 1, -1):
                mu[k] = grad[k] + mu[k + 1]
        else:  # forward from grad_(c-1) = -mu_c
            mu[c] = -grad[c - 1]
            for k in range(c, e):
                mu[k + 1] = mu[k] - grad[k]
        for k, v in mu.items():
            if v < best:
                best, where = v, k
        c = e + 1
    return best, where


def _newton_step(grad: list[float], curv: list[float], wg: list[tuple[float, ...]], gam: tuple[float, ...]
                 ) -> list[float]:
    """Newton step of ``J/2`` on free switches: gradient ``sigma_i s(t_i)``, curvature ``sigma_i s'(t_i)``.

    ``wg`` are the columns ``sigma_i g(t_i)`` of ``d X(T) / d t``.  Where the Hessian is not positive
    definite, the Gauss-Newton matrix plus a ridge of :data:`_RIDGE` (relative) is used.
    """
    g0, g1, g2, g3 = gam
    gn = [[g0 * a[0] * b[0] + g1 * a[1] * b[1] + g2 * a[2] * b[2] + g3 * a[3] * b[3] for b in wg] for a in wg]
    neg = [-v for v in grad]
    step = _ldl_solve([[v + curv[a] if a == b else v for b, v in enumerate(row)] for a, row in enumerate(gn)], neg)
    if step is None:
        m = len(grad)
        ridge = _RIDGE * sum(gn[a][a] for a in range(m)) / m + 1e-300
        for a in range(m):
            gn[a][a] += ridge
        step = _ldl_solve(gn, neg)
    return step if step is not None else [0.0] * len(grad)


def _polish(pr: SwitchingProblem, start: list[float]) -> tuple[list[float], list[float], float]:
    """Active-set Newton on sorted switching times in ``[0, T]`` (``f_o(0) = f_low``), exact derivatives.

    With ``sigma_i = u_before - u_after`` of switch ``i``, ``d X(T) / d t_i = sigma_i g(t_i)``, so the
    gradient of ``J/2`` is ``sigma_i s(t_i)`` (``s = lam^T g``, ``lam = Gamma (X(T) - X_T)``) and its Hessian
    ``sigma_i sigma_j g_i^T Gamma g_j + delta_ij sigma_i s'(t_i)``; where that is not positive definite, the
    Gauss-Newton part (plus a ridge) is used instead.  A step stops at the first order or bound constraint
    it meets, which becomes active (a switch at 0 or ``T``, or two coinciding switches that cancel); when the
    free switches have converged, the constraint with the most negative KKT multiplier is released.
    Returns the times, the residual ``X(T) - X_T`` and the cost at a KKT point (or after
    :data:`_MAX_NEWTON` iterations).
    """
    T = pr.T
    n = len(start)
    t = sorted(min(max(v, 0.0), T) for v in start)
    du = pr.fu - pr.fl
    sig = [-du if i % 2 == 0 else du for i in range(n)]
    g0, g1, g2, g3 = pr.gam
    act = [t[0] <= 0.0] + [t[c] <= t[c - 1] for c in range(1, n)] + [t[-1] >= T]
    groups = _free_groups(act)
    r = pr.residual(t)
    f = pr.cost(r)
    stalled = False
    for _ in range(_MAX_NEWTON):
        if f <= pr.zero_cost:
            break
        l0, l1, l2, l3 = g0 * r[0], g1 * r[1], g2 * r[2], g3 * r[3]
        gscale = abs(du) * pr.gnorm * math.sqrt(f)  # bound of |d(J/2)/dt_i|
        full, dfull, wfull = [], [], []
        for i in range(n):
            (a0, a1, a2, a3), (d0, d1, d2, d3) = pr.kernel(t[i])
            s = sig[i]
            full.append(s * (l0 * a0 + l1 * a1 + l2 * a2 + l3 * a3))
            dfull.append(s * (l0 * d0 + l1 * d1 + l2 * d2 + l3 * d3))
            wfull.append((s * a0, s * a1, s * a2, s * a3))
        grad = [full[i] for i, _ in groups]  # a group of odd size moves like its first switch
        if not stalled and groups and max(abs(v) for v in grad) > _GRAD_TOL * gscale:
            step = _newton_step(grad, [dfull[i] for i, _ in groups], [wfull[i] for i, _ in groups], pr.gam)
            slope = sum(g * v for g, v in zip(grad, step, strict=True))
            stalled = -slope <= _DECREMENT_TOL * f or max(abs(v) for v in step) <= _STEP_TOL * T
        if stalled or not groups or max(abs(v) for v in grad) <= _GRAD_TOL * gscale:
            stalled = False  # the free switches have converged: check the multipliers
            mu, c = _most_negative_multiplier(full, act)
            if mu < -_KKT_TOL * gscale:
                act[c] = False
                groups = _free_groups(act)
                continue
            break
        d = [0.0] * n
        for (i, j), v in zip(groups, step, strict=True):
            for k in range(i, j + 1):
                d[k] = v
        amax, block = 1.0, -1
        for c in range(n + 1):
            if act[c]:
                continue
            rate = (d[c] if c < n else 0.0) - (d[c - 1] if c > 0 else 0.0)
            if rate < 0.0:
                room = max((t[c] if c < n else T) - (t[c - 1] if c > 0 else 0.0), 0.0)
                if room + amax * rate < 0.0:
                    amax, block = room / -rate, c
        alpha = amax
        for _ in range(_MAX_HALVINGS):
            tn = []
            lo = 0.0
            for k in range(n):  # clipped to [t_(k-1), T] against rounding
                v = t[k] + alpha * d[k]
                lo = T if v >= T else (v if v > lo else lo)
                tn.append(lo)
            if alpha == amax and block >= 0:  # land exactly on the blocking constraint
                if block == n:
                    tn[n - 1] = T
                else:
                    tn[block] = tn[block - 1] if block > 0 else 0.0
            rn = pr.residual(tn)
            fn = pr.cost(rn)
            if fn <= f + _ARMIJO * 2.0 * alpha * slope:
                break
            alpha *= 0.5
        else:
            stalled = True
            continue
        if alpha == amax and block >= 0:
            act[block] = True
            groups = _free_groups(act)
        t, r, f = tn, rn, fn
    return t, r, f


def _sign_changes(pr: SwitchingProblem, lam: list[float]) -> list[float]:
    """Switching times of ``u*(lam)``: ``f_low`` where ``s = lam^T g > 0``, ``f_high`` where ``s <= 0``.

    In the ``f_o(0) = f_low`` convention (a switch at 0 if ``s(0) <= 0``).  Sign changes are bracketed on the
    grid and refined by Newton; a grid interval where ``s`` turns back towards zero (``ds/dt`` changes sign)
    is searched for a pair of zeros at its extremum.
    """
    s, ds = pr.switching_on_grid(lam)
    pos = s > 0.0
    h = pr.step
    out = [] if pos[0] else [0.0]
    sl = s.tolist()
    brackets = [(j * h, (j + 1) * h, sl[j], sl[j + 1]) for j in np.flatnonzero(pos[1:] != pos[:-1]).tolist()]
    for j in np.flatnonzero(ds[:-1] * ds[1:] < 0.0).tolist():
        da, db = float(ds[j]), float(ds[j + 1])
        if (sl[j] > 0.0) != (sl[j + 1] > 0.0) or (da < 0.0) != (sl[j] > 0.0):
            continue  # a sign change (bracketed already), or s turns away from zero
        a, b = j * h, (j + 1) * h
        te = a
        for _ in range(2 * _ROOT_STEPS):  # extremum: regula falsi on ds/dt, which changes sign on [a, b]
            te = a + (b - a) * da / (da - db)
            dt = pr.switching(lam, te)[1]
            if (dt < 0.0) == (da < 0.0):
                a, da = te, dt
            else:
                b, db = te, dt
        val = pr.switching(lam, te)[0]
        if (val > 0.0) != (sl[j] > 0.0):
            brackets += [(j * h, te, sl[j], val), (te, (j + 1) * h, val, sl[j + 1])]
    roots = []
    for a, b, sa, sb in brackets:
        t = a + (b - a) * sa / (sa - sb)
        for _ in range(_ROOT_STEPS):
            val, der = pr.switching(lam, t)
            if der == 0.0:
                break
            tn = t - val / der
            if not a <= tn <= b:
                break
            t = tn
        roots.append(t)
    return out + sorted(roots)


def duality_gap(pr: SwitchingProblem, r: list[float]) -> tuple[float, list[float]]:
    """Bound of ``J/2 - min J/2`` at a schedule with residual ``r``, and the switching times of ``u*(lam)``.

    With ``lam = Gamma r`` the dual function is ``D(lam) = -lam^T Gamma^-1 lam / 2 + lam^T r*`` where ``r*``
    is the residual of ``u*(lam)``, the minimiser of ``int s u``; so ``J/2 - D(lam) = lam^T (r - r*) =
    (f_high - f_low) int |s|`` over where the schedule disagrees with ``u*(lam)``, zero exactly at the
    optimum, and approximate zeros of ``s`` only make it larger (``u*`` minimises ``int s u``).
    """
    lam = [pr.gam[k] * r[k] for k in range(4)]
    times = _sign_changes(pr, lam)
    rs = pr.residual(times)
    return sum(lam[k] * (r[k] - rs[k]) for k in range(4)), times


def _fit(times: list[float], n: int, T: float) -> list[float]:
    """The first ``n`` of ``times``, padded with switches at ``T`` (which change nothing)."""
    return list(times[:n]) + [T] * (n - len(times))


def _l2_switches(pr: SwitchingProblem) -> list[float]:
    """Sign changes of the minimum-norm ``f_o - mid`` that reaches the target, ignoring the bounds.

    That ``f_o`` is ``mid - lam^T g`` with ``W lam = r(mid)`` (``W = int g g^T``, trapezoidal on the grid,
    with a ridge for ``omega = 0`` where ``g`` spans only two functions), the limit of the problem
    regularised by ``eps/2 int (f_o - mid)^2`` for a large ``eps``.  A cheap start: from it, nearly all
    problems are certified after one polish (``docs/thrust-notes.md``).  Empty if ``W`` is singular
    despite the ridge.
    """
    trig = pr.trig
    ends = trig[:, ::trig.shape[1] - 1]  # trapezoidal rule: weight h, h/2 at both ends
    raw = (pr.step / (pr.m * pr.m) * (trig @ trig.T - 0.5 * (ends @ ends.T))).tolist()
    perm, sign = (0, 2, 1, 3), (-1.0, -1.0, 1.0, 1.0)  # g = sign * trig[perm] / m
    gram = [[sign[a] * sign[b] * raw[perm[a]][perm[b]] for b in range(4)] for a in range(4)]
    ridge = _RIDGE * sum(gram[a][a] for a in range(4)) / 4 + 1e-300
    for a in range(4):
        gram[a][a] += ridge
    mid = 0.5 * (pr.fl + pr.fu)
    lam = _ldl_solve(gram, [pr.c[k] + mid * pr.ft[k] for k in range(4)])
    return _sign_changes(pr, lam) if lam is not None else []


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
    warm_start: object = None,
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
    warm_start : (n_switches,) s, optional
        Switching times to start from, in this problem's time frame (e.g. the previous control cycle's
        ``switch_times`` minus the elapsed time; sorted, and clipped to ``[0, horizon]``).  When its
        polished result is not certified the cold starts follow, so a poor warm start costs time, not
        optimality.

    Returns
    -------
    ThrustSchedule

    Notes
    -----
    Each start is polished by an active-set Newton method on the switching times (:func:`_polish`), and
    the result is certified by the duality gap of the convex problem over all admissible ``f_o``
    (:func:`duality_gap`): with ``lam = Gamma (X(T) - X_T)``, a schedule whose switches are the sign
    changes of ``s = lam^T g`` is the global optimum.  Accepted: a relative gap below
    :data:`GAP_RTOL` or a cost below :data:`_ZERO_COST` of the problem's scale (exactly reachable target).
    The starts, until one is accepted: ``warm_start``; the sign changes of the minimum-norm control
    (:func:`_l2_switches`); up to :data:`_MAX_ROUNDS` times the sign changes of ``s`` at the last
    polished schedule; evenly spread switches (with and without ``f_o(0) = f_high``).  Without an
    accepted start the best schedule found is returned.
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
    n = n_switches
    warm = None if warm_start is None else [float(v) for v in as_finite_array(warm_start, "warm_start", (n,))]
    pr = SwitchingProblem(x, xt, phi0, omega, T, m, fl, fu, gam)
    best: tuple[float, list[float], list[float]] | None = None
    lower = 0.0  # best lower bound of min J found: J >= 0, and J - 2 gap (weak duality) at every start
    accepted = False

    def certified(start: list[float]) -> tuple[bool, list[float]]:
        """Polish ``start``, keep the best; whether it is certified, and the next start."""
        nonlocal best, lower, accepted
        times, r, cost = _polish(pr, start)
        if best is None or cost < best[0]:
            best = (cost, times, r)
        if cost <= pr.zero_cost:
            accepted = True
            return True, times
        gap, nxt = duality_gap(pr, r)
        lower = max(lower, cost - 2.0 * gap)
        ok = 2.0 * gap <= GAP_RTOL * cost
        accepted = accepted or ok
        return ok, _fit(nxt, n, T)

    def rounds(start: list[float]) -> bool:
        for _ in range(_MAX_ROUNDS):
            done, nxt = certified(start)
            if done or nxt == start:
                return done
            start = nxt
        return False

    if not (warm is not None and rounds(warm)) and not rounds(_fit(_l2_switches(pr), n, T)):
        spread = [np.linspace(0.1, 0.9, n), np.concatenate([[0.0], np.linspace(0.1, 0.9, n - 1)]),
                  np.linspace(0.2, 0.8, n), np.concatenate([[0.0], np.linspace(0.15, 0.85, n - 1)])]
        for start in spread:
            if certified([T * float(v) for v in start])[0]:
                break
    assert best is not None
    cost, times, r = best
    return ThrustSchedule(switch_times=np.array(times), cost=cost, terminal=xt + np.array(r), f_low=fl,
                          f_high=fu, horizon=T, certified=accepted, gap=max(cost - lower, 0.0))
