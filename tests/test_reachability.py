"""The reachability oracle against a direct 3-DoF ruckig computation, and Property 1."""

from __future__ import annotations

import numpy as np
import pytest
import ruckig
from ruckig_ref import input_3dof

import lodwlib
from lodwlib import VehicleLimits, reachable
from lodwlib.intervals import position_interval

A = np.zeros((9, 9))
A[0:3, 3:6] = np.eye(3)
A[3:6, 6:9] = np.eye(3)


def _direct(x0: np.ndarray, xT: np.ndarray, T: float, lim: VehicleLimits) -> bool:
    """Reference: one synchronised 3-DoF ruckig problem with minimum_duration = T."""
    otg, inp, traj = input_3dof(x0, xT, lim, T)
    try:
        res = otg.calculate(inp, traj)
    except ruckig.RuckigError:
        return False
    return res == ruckig.Result.Working and traj.duration <= T + 1e-9


def _random_pair(rng: np.random.Generator, lim: VehicleLimits) -> tuple[np.ndarray, np.ndarray, float]:
    """A start, and a target on (or perturbed from) a slowed-down ruckig trajectory.

    The trajectory is stretched beyond its minimum time, so its state at ``T``
    lies inside the reachable set rather than on its boundary (a time-optimal
    trajectory's intermediate states are reached in exactly minimum time).
    """
    T = float(rng.uniform(0.1, 1.5))
    x0 = np.concatenate([rng.uniform(-2, 2, 3) + [0, 0, 50], rng.uniform(-3, 3, 3), rng.uniform(-6, 6, 3)])
    far = np.concatenate([x0[0:3] + rng.uniform(-4, 4, 3), rng.uniform(-3, 3, 3), rng.uniform(-6, 6, 3)])
    otg, inp, traj = input_3dof(x0, far, lim)
    otg.calculate(inp, traj)
    inp.minimum_duration = traj.duration * rng.uniform(1.05, 2.0)
    otg.calculate(inp, traj)
    p, v, a = traj.at_time(min(T, traj.duration))
    xT = np.array(p + v + a)
    xT[0:6] += rng.normal(0, 0.3, 6) * rng.choice([0.0, 0.1, 1.0])
    return x0, xT, T


def _on_boundary(x0: np.ndarray, xT: np.ndarray, T: float, lim: VehicleLimits, tol: float = 1e-8) -> bool:
    """Whether some axis' minimum time equals ``T`` (rounding then decides reachability)."""
    otg, inp, traj = ruckig.Ruckig(1), ruckig.InputParameter(1), ruckig.Trajectory(1)
    for i in range(3):
        inp.current_position, inp.current_velocity, inp.current_acceleration = [x0[i]], [x0[3 + i]], [x0[6 + i]]
        inp.target_position, inp.target_velocity, inp.target_acceleration = [xT[i]], [xT[3 + i]], [xT[6 + i]]
        inp.max_velocity, inp.max_jerk = [lim.max_velocity[i]], [lim.max_jerk[i]]
        inp.max_acceleration, inp.min_acceleration = [lim.max_acceleration[i]], [lim.min_acceleration[i]]
        try:
            otg.calculate(inp, traj)
        except ruckig.RuckigError:
            continue
        if abs(traj.duration - T) < tol:
            return True
    return False


def test_reachable_agrees_with_direct_ruckig_on_10k_cases() -> None:
    """Per-axis oracle == one synchronised 3-DoF ruckig call, off the reachable set's boundary.

    On the boundary (an axis' minimum time equal to ``T`` to ~1e-15) the
    3-DoF synchronisation may round the wrong way and return a much longer
    duration while every axis alone reaches the state in ``T``; those cases
    are counted and excluded (the oracle's answer there is the mathematical one).
    """
    rng = np.random.default_rng(11)
    lim = VehicleLimits(ground_height=-1e3)  # away from the ground
    agree = yes = checked = boundary = 0
    while checked < 10_000:
        x0, xT, T = _random_pair(rng, lim)
        r = reachable(x0, xT, T, lim)
        assert isinstance(r, bool)
        if _on_boundary(x0, xT, T, lim):
            boundary += 1
            continue
        checked += 1
        yes += r
        agree += r == _direct(x0, xT, T, lim)
    assert agree == checked
    assert 0.2 * checked < yes < 0.8 * checked  # both outcomes well represented
    assert boundary < 0.5 * checked


def test_ruckig_errors_mean_unreachable() -> None:
    lim = VehicleLimits()
    x0 = np.zeros(9)
    x0[2] = 2.0
    xT = x0.copy()
    xT[6] = 50.0  # target acceleration outside the box: ruckig raises
    assert reachable(x0, xT, 1.0, lim) is False


def test_ground_is_checked_on_the_trajectory() -> None:
    lim = VehicleLimits(ground_height=0.0, ground_clearance=0.2)
    x0 = np.zeros(9)
    x0[2], x0[5] = 0.5, -2.0  # diving towards the ground
    xT = np.zeros(9)
    xT[2] = 0.5
    assert reachable(x0, xT, 1.0, lim.replace(ground_height=-10.0))
    assert not reachable(x0, xT, 1.0, lim)  # it must dip below 0.2 m to turn around


def _margin(x0: np.ndarray, xT: np.ndarray, T: float, lim: VehicleLimits) -> float:
    """Distance of each axis' dp from its exact interval ends (negative: outside)."""
    m = np.inf
    for i in range(3):
        lo, hi, f = position_interval(x0[6 + i], xT[6 + i], xT[3 + i] - x0[3 + i], T,
                                      lim.max_jerk[i], lim.min_acceleration[i], lim.max_acceleration[i])
        if not f:
            return -np.inf
        dp = xT[i] - x0[i] - x0[3 + i] * T
        m = min(m, dp - float(lo), float(hi) - dp)
    return m


@pytest.mark.parametrize("da", [False, True])
def test_property1_translation_of_reachable_sets(da: bool) -> None:
    """x_T in P(x0, T)  <=>  x_T + dx in P(x0 + exp(-A T) dx, T), with no limit active."""
    import scipy.linalg

    rng = np.random.default_rng(5 + da)
    lim = VehicleLimits(max_velocity=(1e3,) * 3, ground_height=-1e4)
    if da:  # an acceleration shift moves states along the acceleration box: widen it
        lim = lim.replace(max_acceleration=(1e3,) * 3, min_acceleration=(-1e3,) * 3)
    checked = flips = 0
    for _ in range(1500):
        x0, xT, T = _random_pair(rng, lim)
        dx = rng.normal(0, 1.0, 9)
        if not da:
            dx[6:9] = 0.0
        x0s = x0 + scipy.linalg.expm(-A * T) @ dx
        if abs(_margin(x0, xT, T, lim)) < 1e-6 or _on_boundary(x0, xT, T, lim, 1e-6):
            continue  # on the boundary: rounding decides
        checked += 1
        flips += reachable(x0, xT, T, lim) != reachable(x0s, xT + dx, T, lim)
    assert checked > 1000 and flips == 0


def test_no_nan_no_exception_on_wild_states() -> None:
    rng = np.random.default_rng(8)
    lim = VehicleLimits()
    for _ in range(2000):
        x0 = rng.normal(0, 20, 9)
        xT = rng.normal(0, 20, 9)
        assert isinstance(lodwlib.reachable(x0, xT, float(rng.uniform(0.01, 10)), lim), bool)
