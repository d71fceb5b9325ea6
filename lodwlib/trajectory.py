"""Piecewise polynomial trajectories in absolute time (what the planner returns).

Two kinds share one interface (:class:`PiecewiseTrajectory`), one per trajectory family of the
planner (``PlannerSettings.family``):

* :class:`Trajectory` holds, per axis, the phases of one or more ruckig segments: phase
  boundaries, the ``[p, v, a]`` at each phase start and the constant jerk of the phase.
* :class:`PolynomialTrajectory` holds, per axis, polynomial pieces in Taylor form (every
  derivative at the piece's start; the minimum-jerk quintics of :mod:`lodwlib.polynomial`).

Both sample position, velocity, acceleration and jerk at any absolute time (vectorised), can be
shifted by a free-motion correction ``exp(-A (t_ref - t)) d`` (Property 2 applied to every
point, as the complementary planner does), trimmed, and report their largest thrust and body
rate exactly.  Outside ``[start_time, end_time]`` they continue with zero jerk (constant
acceleration): before the start backwards from the start state, after the end forwards from the
end state (the planned thrust is held after the end, as in Section IV).

A trajectory may carry a frame yaw (:meth:`PiecewiseTrajectory.rotated`): its pieces are stored
in a local frame (the planner's heading frame) and every output is rotated about z by
:attr:`PiecewiseTrajectory.yaw` into the world frame.  With ``yaw = 0`` no rotation arithmetic
is done at all.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from typing import Any, Self

import numpy as np

from . import polynomial
from .constants import GRAVITY
from .dynamics import yaw_matrix
from .polynomial import FREE_FALL_ACCEL

__all__ = ["FREE_FALL_ACCEL", "PiecewiseTrajectory", "PolynomialTrajectory", "Trajectory"]

_Axis = tuple[np.ndarray, np.ndarray, np.ndarray]
#: A polynomial axis: knots ``(P+1,)`` and the Taylor form ``(P, D+1)`` of each piece at its start.
_PolyAxis = tuple[np.ndarray, np.ndarray]


def _eval(knots: np.ndarray, starts: np.ndarray, jerks: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``[p, v, a, j]`` of one axis at times ``t`` (any shape) -> shape ``t.shape + (4,)``."""
    n = jerks.size
    i = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, n - 1)
    after = t >= knots[-1]
    before = t < knots[0]
    # after the end: continue from the end state with zero jerk
    tau = t - knots[i]
    s = starts[i]
    j = np.where(before | after, 0.0, jerks[i])
    if np.any(after):
        end = _end_state(knots, starts, jerks)
        s = np.where(after[..., None], end, s)
        tau = np.where(after, t - knots[-1], tau)
    p = s[..., 0] + tau * (s[..., 1] + tau * (0.5 * s[..., 2] + tau * j / 6.0))
    v = s[..., 1] + tau * (s[..., 2] + 0.5 * tau * j)
    a = s[..., 2] + tau * j
    return np.stack([p, v, a, j], axis=-1)


def _end_state(knots: np.ndarray, starts: np.ndarray, jerks: np.ndarray) -> np.ndarray:
    tau = knots[-1] - knots[-2]
    p0, v0, a0 = starts[-1]
    j = jerks[-1]
    return np.array([
        p0 + tau * (v0 + tau * (0.5 * a0 + tau * j / 6.0)),
        v0 + tau * (a0 + 0.5 * tau * j),
        a0 + tau * j,
    ])


def _free_motion(knots: np.ndarray, dp: float, dv: float, da: float, t_ref: float) -> np.ndarray:
    """``exp(-A s) [dp, dv, da]`` at the piece starts (``s = t_ref - knots[:-1]``): ``(P, 3)``."""
    s = t_ref - knots[:-1]
    return np.column_stack([dp - s * dv + 0.5 * s * s * da, dv - s * da, np.full(s.size, da)])


class PiecewiseTrajectory:
    """What the planner returns and the controller and regulator fly: a trajectory in absolute time.

    The interface of :class:`Trajectory` (ruckig's constant-jerk phases) and
    :class:`PolynomialTrajectory` (polynomial pieces); not created directly.

    Attributes
    ----------
    start_time, end_time : s
        Absolute start and end.
    segment_times : (S+1,) s
        Absolute boundaries of the planned segments (first segment, then the
        waypoint links).
    yaw : rad
        Rotation about z from the frame the pieces are stored in to the frame
        of every output (``0``: none).  See :meth:`rotated`.
    """

    __slots__ = ("_axes", "_end", "_lists", "_rot", "segment_times", "start_time", "end_time", "yaw")

    def __init__(self, axes: Sequence, segment_times: Sequence[float] | np.ndarray, yaw: float = 0.0) -> None:
        self._axes: tuple[Any, ...] = tuple(axes)
        self.segment_times = np.asarray(segment_times, dtype=np.float64)
        self.segment_times.flags.writeable = False
        self.start_time = float(self.segment_times[0])
        self.end_time = float(self.segment_times[-1])
        self.yaw = float(yaw)
        self._rot = None if self.yaw == 0.0 else yaw_matrix(self.yaw)
        self._lists: list | None = None  # the pieces as Python floats, for scalar samples (made on first use)
        self._end: np.ndarray | None = None  # end_state (made on first use: the attitude stage asks every cycle)

    # ---------------------------------------------------------------- what a kind provides
    def _local_sample(self, tt: np.ndarray) -> np.ndarray:
        """``[p, v, a, j]`` per axis at times ``tt`` in the stored frame: ``tt.shape + (3, 4)``."""
        raise NotImplementedError

    def _scalar_rows(self, t: float) -> list:
        """``[[p, v, a, j]] * 3`` (per axis, Python floats) at one time, in the stored frame."""
        raise NotImplementedError

    def _local_end(self) -> np.ndarray:
        """``(3, 3)``: per axis ``[p, v, a]`` at the end, in the stored frame."""
        raise NotImplementedError

    def _shift_axis(self, axis: Any, dp: float, dv: float, da: float, t_ref: float) -> Any:
        raise NotImplementedError

    def _trim_axis(self, axis: Any, t0: float) -> Any:
        raise NotImplementedError

    def thrust_and_body_rate(self) -> tuple[float, float]:
        """Largest thrust-to-weight ratio and body rate (rad/s) along the trajectory, exactly."""
        raise NotImplementedError

    # ---------------------------------------------------------------- shared
    @property
    def knots(self) -> np.ndarray:
        """Absolute times where some axis's piece changes (all piece boundaries, sorted), ``(K,)`` s."""
        return np.unique(np.concatenate([axis[0] for axis in self._axes]))

    @property
    def duration(self) -> float:
        """``end_time - start_time`` (s)."""
        return self.end_time - self.start_time

    def __repr__(self) -> str:
        yaw = f", yaw={self.yaw:.4f}" if self._rot is not None else ""
        return (f"{type(self).__name__}(start_time={self.start_time:.4f}, end_time={self.end_time:.4f}, "
                f"segments={self.segment_times.size - 1}{yaw})")

    def rotated(self, yaw: float) -> Self:
        """The same pieces with a further rotation by ``yaw`` (rad) about z applied on output.

        ``p_out = Rz(self.yaw + yaw) p_stored`` (likewise ``v, a, j``); the pieces, knots and
        times are shared, not copied.  Same kind as ``self``.
        """
        return type(self)(self._axes, self.segment_times, self.yaw + float(yaw))

    def local(self) -> Self:
        """The un-rotated trajectory (``yaw = 0``): the frame its pieces are stored in."""
        return self if self._rot is None else type(self)(self._axes, self.segment_times)

    def sample(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity, acceleration and jerk at absolute time(s) ``t``.

        Parameters
        ----------
        t : float or (n,) array, s

        Returns
        -------
        p, v, a, j : (3,) each for a scalar ``t``, ``(n, 3)`` for an array
            m, m/s, m/s^2, m/s^3.  Outside ``[start_time, end_time]``: zero-jerk
            continuation (see the module docstring).
        """
        if isinstance(t, float | int | np.floating | np.integer):
            return self._sample_scalar(float(t))
        tt = np.asarray(t, dtype=np.float64)
        out = self._local_sample(tt)  # (..., 3, 4)
        if self._rot is not None:
            out = np.einsum("ij,...jk->...ik", self._rot, out)
        return out[..., 0], out[..., 1], out[..., 2], out[..., 3]

    def _sample_scalar(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`sample` at one time, in float arithmetic (the same operations as the array path, bitwise;
        a control loop samples a few times per cycle, where numpy's per-call overhead dominates)."""
        out = np.array(self._scalar_rows(t))  # (3, 4): axis x [p, v, a, j]
        if self._rot is not None:
            out = self._rot @ out
        return out[:, 0], out[:, 1], out[:, 2], out[:, 3]

    def tabulate(self, rate: float = 100.0) -> np.ndarray:
        """Samples at ``rate`` Hz from ``start_time`` to ``end_time`` (both included).

        Returns
        -------
        (n, 13) ndarray
            Columns ``t, px, py, pz, vx, vy, vz, ax, ay, az, jx, jy, jz`` (s, m, m/s, m/s^2, m/s^3).
        """
        n = max(int(math.floor(self.duration * rate + 1e-9)), 0)
        t = self.start_time + np.arange(n + 1) / rate
        if t[-1] < self.end_time:
            t = np.append(t, self.end_time)
        p, v, a, j = self.sample(t)
        return np.column_stack([t, p, v, a, j])

    def state_at(self, t: float) -> np.ndarray:
        """The state ``[p, v, a]`` at absolute time ``t``, shape ``(9,)``."""
        p, v, a, _ = self.sample(float(t))
        return np.concatenate([p, v, a])

    @property
    def end_state(self) -> np.ndarray:
        """The state at ``end_time``, shape ``(9,)`` (a new array each call)."""
        if self._end is None:
            ends = self._local_end()  # (3, 3): axis x [p, v, a]
            if self._rot is not None:
                ends = self._rot @ ends
            self._end = ends.T.reshape(9)
        return self._end.copy()

    def shifted(self, d: np.ndarray, t_ref: float) -> Self:
        """This trajectory plus the free motion ``exp(-A (t_ref - t)) d`` (same jerk; same kind).

        ``d`` is ``(9,)`` in the output frame; at ``t = t_ref`` the state moves by exactly
        ``d``.  This is Property 2 applied to every point (the complementary planner's
        line 16).  ``exp(-A s)`` acts on each axis alike, so the shift commutes with the
        frame rotation: ``d`` is rotated into the stored frame and the yaw is kept.
        """
        if self._rot is not None:
            d = (np.asarray(d, dtype=np.float64).reshape(3, 3) @ self._rot).reshape(9)  # R^T per block
        axes = [self._shift_axis(axis, d[ax], d[3 + ax], d[6 + ax], t_ref) for ax, axis in enumerate(self._axes)]
        return type(self)(axes, self.segment_times, self.yaw)

    def trimmed(self, t0: float) -> Self:
        """The part after absolute time ``t0`` (``t0 < end_time``; itself for ``t0 <= start_time``)."""
        if t0 <= self.start_time:
            return self
        axes = [self._trim_axis(axis, t0) for axis in self._axes]
        bounds = self.segment_times[self.segment_times > t0]
        return type(self)(axes, np.concatenate([[t0], bounds]), self.yaw)


class Trajectory(PiecewiseTrajectory):
    """A jerk-limited trajectory of one or more ruckig segments, in absolute time.

    Create it with :meth:`from_phases` (the planner does); you normally only
    sample it.  Per axis the pieces are ``(knots (P+1,), starts (P, 3), jerks (P,))``:
    phase boundaries (s, absolute), the ``[p, v, a]`` at each phase start and its
    constant jerk.  See :class:`PiecewiseTrajectory` for the attributes.
    """

    __slots__ = ()

    @classmethod
    def from_phases(cls, segments: Sequence[list[_Axis]]) -> Trajectory:
        """Concatenate segments given as per-axis phases (see ``_ruckig.axis_phases``)."""
        axes = []
        for ax in range(3):
            knots = [segments[0][ax][0][:1]] + [seg[ax][0][1:] for seg in segments]
            axes.append((np.concatenate(knots), np.concatenate([seg[ax][1] for seg in segments]),
                         np.concatenate([seg[ax][2] for seg in segments])))
        bounds = [segments[0][0][0][0]] + [seg[0][0][-1] for seg in segments]
        return cls(axes, bounds)

    def _local_sample(self, tt: np.ndarray) -> np.ndarray:
        return np.stack([_eval(kn, st, jk, tt) for kn, st, jk in self._axes], axis=-2)

    def _scalar_rows(self, t: float) -> list:
        if self._lists is None:
            self._lists = [(kn.tolist(), st.tolist(), jk.tolist(), _end_state(kn, st, jk).tolist())
                           for kn, st, jk in self._axes]
        rows = []
        for knots, starts, jerks, end in self._lists:
            if t >= knots[-1]:
                s0, s1, s2 = end
                tau, j = t - knots[-1], 0.0
            else:
                i = min(max(bisect.bisect_right(knots, t) - 1, 0), len(jerks) - 1)
                s0, s1, s2 = starts[i]
                tau = t - knots[i]
                j = 0.0 if t < knots[0] else jerks[i]
            rows.append([s0 + tau * (s1 + tau * (0.5 * s2 + tau * j / 6.0)), s1 + tau * (s2 + 0.5 * tau * j),
                         s2 + tau * j, j])
        return rows

    def _local_end(self) -> np.ndarray:
        return np.array([_end_state(*axis) for axis in self._axes])

    def _shift_axis(self, axis: _Axis, dp: float, dv: float, da: float, t_ref: float) -> _Axis:
        knots, starts, jerks = axis
        return knots, starts + _free_motion(knots, dp, dv, da, t_ref), jerks

    def _trim_axis(self, axis: _Axis, t0: float) -> _Axis:
        knots, starts, jerks = axis
        i = min(max(int(np.searchsorted(knots, t0, side="right")) - 1, 0), jerks.size - 1)
        first = _eval(knots, starts, jerks, np.array([t0]))[0, :3]
        return np.concatenate([[t0], knots[i + 1:]]), np.vstack([first, starts[i + 1:]]), jerks[i:]

    def thrust_and_body_rate(self) -> tuple[float, float]:
        """Largest thrust-to-weight ratio and body rate (rad/s) along the trajectory, exactly.

        On each constant-jerk piece the thrust acceleration ``c = a + g e3 =
        c0 + j tau`` is linear, so ``|c|`` peaks at a piece end, and the body
        rate of the thrust direction, ``|c x j| / |c|^2 = |c0 x j| / |c0 + j tau|^2``
        (the numerator is constant), peaks where ``|c|`` is smallest:
        ``tau* = -(c0 . j) / |j|^2`` clipped to the piece.  It is infinite
        where ``|c|`` falls below :data:`FREE_FALL_ACCEL` with nonzero jerk (the
        thrust direction is undefined there).  Both are invariant under the frame
        yaw (a rotation about z keeps ``g e3``), so the stored phases are used.
        """
        knots = self.knots
        lo = knots[:-1]
        width = np.diff(knots)
        mid = lo + 0.5 * width
        c0, jerk = np.empty((3, lo.size)), np.empty((3, lo.size))
        for ax, (kn, starts, jerks) in enumerate(self._axes):
            # each union piece lies inside one phase of every axis: find it from the piece's midpoint
            i = np.minimum(np.searchsorted(kn, mid, side="right") - 1, jerks.size - 1)
            jerk[ax] = jerks[i]
            c0[ax] = starts[i, 2] + (lo - kn[i]) * jerk[ax]
        c0[2] += GRAVITY
        c1 = c0 + jerk * width
        j2 = np.einsum("ij,ij->j", jerk, jerk)
        with np.errstate(divide="ignore", invalid="ignore"):
            tau = np.minimum(np.maximum(np.where(j2 > 0.0, -np.einsum("ij,ij->j", c0, jerk) / j2, 0.0), 0.0), width)
        cmin = c0 + jerk * tau
        n2min = np.einsum("ij,ij->j", cmin, cmin)
        # |c0 x j|^2 written out (numpy's cross costs more than the rest of this method)
        cx = c0[1] * jerk[2] - c0[2] * jerk[1]
        cy = c0[2] * jerk[0] - c0[0] * jerk[2]
        cz = c0[0] * jerk[1] - c0[1] * jerk[0]
        r2 = cx * cx + cy * cy + cz * cz
        with np.errstate(divide="ignore", invalid="ignore"):
            rate2 = np.where(n2min > FREE_FALL_ACCEL**2, r2 / (n2min * n2min), np.where(j2 > 0.0, math.inf, 0.0))
        n2max = max(float(np.einsum("ij,ij->j", c0, c0).max()), float(np.einsum("ij,ij->j", c1, c1).max()))
        return math.sqrt(n2max) / GRAVITY, math.sqrt(float(rate2.max()))


def _boundary(row: np.ndarray) -> np.ndarray:
    """The zero-jerk continuation of a Taylor row: ``[p, v, a, 0, ...]``."""
    out = np.zeros_like(row)
    out[..., :3] = row[..., :3]
    return out


def _poly_end(knots: np.ndarray, coefs: np.ndarray) -> np.ndarray:
    """The Taylor form ``(D+1,)`` at the end of the last piece."""
    return polynomial.taylor_shift(coefs[-1], knots[-1] - knots[-2])


def _poly_eval(knots: np.ndarray, coefs: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``[p, v, a, j]`` of one polynomial axis at times ``t`` (any shape) -> ``t.shape + (4,)``."""
    n = coefs.shape[0]
    i = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, n - 1)
    after = t >= knots[-1]
    before = t < knots[0]
    d = coefs[i]
    tau = t - knots[i]
    if np.any(before):
        d = np.where(before[..., None], _boundary(coefs[0]), d)
    if np.any(after):
        d = np.where(after[..., None], _boundary(_poly_end(knots, coefs)), d)
        tau = np.where(after, t - knots[-1], tau)
    return np.stack([polynomial.taylor_eval(d, tau, r) for r in range(4)], axis=-1)


def _taylor_floats(d: list, tau: float, r: int) -> float:
    """:func:`lodwlib.polynomial.taylor_eval` of one Taylor row (floats), the same operations."""
    D = len(d) - 1
    if r > D:
        return 0.0
    acc = d[D]
    for m in range(D - r - 1, -1, -1):
        acc = d[r + m] + tau * acc / (m + 1)
    return acc


class PolynomialTrajectory(PiecewiseTrajectory):
    """A trajectory of polynomial pieces (the ``"polynomial"`` family: minimum-jerk quintics), in absolute time.

    Per axis the pieces are ``(knots (P+1,), coefs (P, D+1))``: piece boundaries (s, absolute)
    and each piece's Taylor form at its start, ``coefs[i, k]`` the ``k``-th derivative
    (``[p, v, a, j, snap, crackle]`` for a quintic; ``D >= 3``).  Create it with
    :meth:`from_segments`.  See :class:`PiecewiseTrajectory` for the attributes and the interface.
    """

    __slots__ = ()

    @classmethod
    def from_segments(cls, segments: Sequence[Sequence[_PolyAxis]]) -> PolynomialTrajectory:
        """Concatenate segments given per axis as ``(knots, coefs)`` (absolute time, end to end)."""
        axes = []
        for ax in range(3):
            knots = [segments[0][ax][0][:1]] + [seg[ax][0][1:] for seg in segments]
            axes.append((np.concatenate(knots), np.concatenate([seg[ax][1] for seg in segments])))
        bounds = [segments[0][0][0][0]] + [seg[0][0][-1] for seg in segments]
        return cls(axes, bounds)

    @staticmethod
    def segment(coefs: np.ndarray, t0: float, duration: float) -> list[_PolyAxis]:
        """One segment per axis from a ``(3, D+1)`` Taylor form (e.g. :func:`lodwlib.polynomial.quintic`)
        starting at absolute ``t0`` (s) and lasting ``duration`` (s)."""
        knots = np.array([t0, t0 + duration])
        return [(knots, coefs[ax][None, :]) for ax in range(3)]

    @property
    def pieces(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(lo (P,), width (P,), taylor (P, 3, D+1))``: the pieces of the union of the axes' knots,
        each axis's Taylor form at the piece's start (stored frame)."""
        knots = self.knots
        lo = knots[:-1]
        width = np.diff(knots)
        mid = lo + 0.5 * width
        rows = []
        for kn, coefs in self._axes:
            if np.array_equal(kn, knots):
                rows.append(coefs)  # the axis's own pieces (a planner's plan): the shift below would be by 0
                continue
            i = np.minimum(np.searchsorted(kn, mid, side="right") - 1, coefs.shape[0] - 1)
            rows.append(polynomial.taylor_shift(coefs[i], lo - kn[i]))
        D1 = max(r.shape[1] for r in rows)
        taylor = np.zeros((lo.size, 3, D1))
        for ax, r in enumerate(rows):
            taylor[:, ax, :r.shape[1]] = r
        return lo, width, taylor

    def _local_sample(self, tt: np.ndarray) -> np.ndarray:
        return np.stack([_poly_eval(kn, co, tt) for kn, co in self._axes], axis=-2)

    def _scalar_rows(self, t: float) -> list:
        if self._lists is None:
            self._lists = [(kn.tolist(), co.tolist(), _boundary(co[0]).tolist(),
                            _boundary(_poly_end(kn, co)).tolist()) for kn, co in self._axes]
        rows = []
        for knots, coefs, first, end in self._lists:
            if t >= knots[-1]:
                d, tau = end, t - knots[-1]
            elif t < knots[0]:
                d, tau = first, t - knots[0]
            else:
                i = min(max(bisect.bisect_right(knots, t) - 1, 0), len(coefs) - 1)
                d, tau = coefs[i], t - knots[i]
            rows.append([_taylor_floats(d, tau, r) for r in range(4)])
        return rows

    def _local_end(self) -> np.ndarray:
        return np.array([_poly_end(kn, co)[:3] for kn, co in self._axes])

    def _shift_axis(self, axis: _PolyAxis, dp: float, dv: float, da: float, t_ref: float) -> _PolyAxis:
        knots, coefs = axis
        out = coefs.copy()
        out[:, :3] += _free_motion(knots, dp, dv, da, t_ref)
        return knots, out

    def _trim_axis(self, axis: _PolyAxis, t0: float) -> _PolyAxis:
        knots, coefs = axis
        i = min(max(int(np.searchsorted(knots, t0, side="right")) - 1, 0), coefs.shape[0] - 1)
        first = polynomial.taylor_shift(coefs[i], t0 - knots[i])
        return np.concatenate([[t0], knots[i + 1:]]), np.vstack([first, coefs[i + 1:]])

    def thrust_and_body_rate(self) -> tuple[float, float]:
        """Largest thrust-to-weight ratio and body rate (rad/s) along the trajectory.

        :func:`lodwlib.polynomial.thrust_and_body_rate` on its pieces: upper bounds from the
        Bernstein form, split until they are within :data:`lodwlib.polynomial.MAX_RTOL` of a
        value the trajectory takes.  Invariant under the frame yaw, so the stored pieces are used.
        """
        _, width, taylor = self.pieces
        return polynomial.thrust_and_body_rate(taylor, width)
