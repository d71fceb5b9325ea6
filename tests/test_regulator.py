"""Thrust regulator (Section IV in the loop): the transformed problem against brute force, and closed loop.

The planner's ``PlanResult`` and the surface predictor are written in parallel;
the tests use the minimal stand-ins :class:`Plan` and :class:`Surface` (what
:meth:`ThrustRegulator.command` reads from them).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from lodwlib import (
    GRAVITY,
    InvalidInputError,
    RegulatorStatus,
    ScanSpec,
    ThrustCommand,
    ThrustRegulator,
    VehicleLimits,
    _ruckig,
    solve_switching_times,
    terminal_state,
    thrust_problem,
)
from lodwlib.regulator import MIN_REMAINING_PLAN, OMEGA_TOL
from lodwlib.trajectory import Trajectory

#: Agreement of the transformed terminal error with the simulated untransformed one (m, m/s);
#: measured 2.5e-11 (without the trajectory's breakpoints the quadrature errs by 6e-4).
BRUTE_TOL = 1e-8
#: Control period of the closed loop (30 Hz, as the paper's loop).
PERIOD = 1.0 / 30.0


@dataclass
class Plan:
    """Stand-in for the planner's ``PlanResult`` (only ``.trajectory`` is read)."""

    trajectory: Trajectory | None


@dataclass
class Surface:
    """Stand-in for the surface prediction: constant velocity from ``(t0, p0)``."""

    inclination: float
    p0: np.ndarray
    v: np.ndarray
    t0: float = 0.0

    def state_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self.p0 + self.v * (t - self.t0), self.v.copy()


def _roll_of(a: np.ndarray) -> float:
    return math.atan2(-a[1], a[2] + GRAVITY)


def _ruckig_trajectory(x0: np.ndarray, xT: np.ndarray, T: float, t0: float) -> Trajectory:
    tr = _ruckig.plan(x0, xT, VehicleLimits(), minimum_duration=T)
    assert tr is not None
    return Trajectory.from_phases([_ruckig.axis_phases(tr, t0)])


# --------------------------------------------------------------------------------------------------
# thrust_problem
# --------------------------------------------------------------------------------------------------

def _simulate_untransformed(x, phi0, omega, T, m, f_p, schedule, cuts, d=(0.0, 0.0, 0.0)):
    """``y'' = -(f/m) sin phi + d_y, z'' = (f/m) cos phi - g + d_z`` with ``f = f_p + f_o``, piecewise solve_ivp.

    Returns ``[y, v_y, z, v_z]`` at ``T``; the pieces are split at the switches and at ``cuts``
    (where ``f_p`` has kinks), so that every piece is smooth.
    """
    edges = np.unique(np.concatenate([[0.0, T], schedule.switch_times, cuts[(cuts > 0) & (cuts < T)]]))
    s = np.array([x[1], x[2], x[4], x[5]])  # y z vy vz
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if b - a <= 0.0:
            continue
        fo = schedule.f_o(0.5 * (a + b))

        def rhs(t, X, fo=fo):
            f = float(f_p(np.array([t]))[0]) + fo
            ph = phi0 + omega * t
            return [X[2], X[3], -f * math.sin(ph) / m + d[1], f * math.cos(ph) / m - GRAVITY + d[2]]

        s = solve_ivp(rhs, (a, b), s, rtol=1e-10, atol=1e-12).y[:, -1]
    return np.array([s[0], s[2], s[1], s[3]])


def _random_f_p(rng: np.random.Generator, m: float, T: float):
    """A non-constant planned thrust and its kinks: smooth analytic, or a ruckig trajectory's ``m |a + g e3|``."""
    if rng.random() < 0.5:
        c0, c1, amp, w, ph = rng.uniform(0.8, 1.3), rng.uniform(-2, 2), rng.uniform(0.5, 3), rng.uniform(3, 20), \
            rng.uniform(0, 6)

        def f_p(tau):
            return m * (GRAVITY * c0 + c1 * tau + amp * np.sin(w * tau + ph))

        return f_p, np.array([])
    phi = rng.uniform(0.9, 1.3)
    xT = np.array([0, 2.0, 1.5, 0, 2.5, -0.5, 0, -GRAVITY * math.sin(phi), GRAVITY * math.cos(phi) - GRAVITY])
    x0 = xT.copy()
    x0[1:3] -= [rng.uniform(0.8, 1.5), rng.uniform(-0.3, 0.3)]
    x0[4:6] = [rng.uniform(2.0, 4.0), rng.uniform(-0.5, 0.5)]
    x0[6:9] = [0.0, rng.uniform(-1, 1), rng.uniform(-1, 1)]
    t0 = rng.uniform(0, 3)
    traj = _ruckig_trajectory(x0, xT, rng.uniform(0.6, 1.0), t0)
    start = rng.uniform(t0, traj.end_time - 0.2)  # horizons may run past the end: f_p held there

    def f_p(tau):
        a = traj.sample(start + np.asarray(tau))[2]
        return m * np.hypot(a[..., 1], a[..., 2] + GRAVITY)

    return f_p, traj.knots - start


def test_thrust_problem_against_brute_force() -> None:
    """``schedule.terminal - x_target`` is the simulated untransformed terminal error (>= 20 problems).

    Half of the problems have a constant external acceleration ``d`` (the disturbance option).
    """
    rng = np.random.default_rng(11)
    n_traj = 0
    for i in range(24):
        m = rng.uniform(0.5, 2.0)
        T = rng.uniform(0.1, 0.6)
        phi0, omega = rng.uniform(-0.3, 0.6), rng.uniform(-1.0, 5.0)
        f_p, cuts = _random_f_p(rng, m, T)
        n_traj += cuts.size > 0
        x = rng.normal(0, 1, 9)
        target = rng.normal(0, 1, 9)
        d = rng.normal(0, 2, 3) if i % 2 else None
        x0, xt = thrust_problem(x, target, phi0, omega, T, m, f_p, breakpoints=cuts if cuts.size else None,
                                disturbance=d)
        np.testing.assert_array_equal(x0, [x[1], x[4], x[2], x[5]])
        sched = solve_switching_times(x0, xt, phi0, omega, T, m, -rng.uniform(0.5, 5), rng.uniform(0.5, 5))
        assert len(sched.switch_times) == 4
        sim = _simulate_untransformed(x, phi0, omega, T, m, f_p, sched, cuts, np.zeros(3) if d is None else d)
        want = sim - np.array([target[1], target[4], target[2], target[5]])
        np.testing.assert_allclose(sched.terminal - xt, want, rtol=0, atol=BRUTE_TOL)
    assert 5 <= n_traj <= 19  # both kinds of f_p were drawn


def test_thrust_problem_constant_thrust_closed_form() -> None:
    """For constant ``f_p`` the integrals are elementary: exact reference values."""
    m, T, phi0, omega, f = 1.3, 0.45, 0.2, 2.5, 11.0
    x = np.arange(9.0)
    target = -np.arange(9.0)
    _, xt = thrust_problem(x, target, phi0, omega, T, m, lambda tau: np.full(tau.shape, f))
    p1 = phi0 + omega * T
    int_sin = (math.cos(phi0) - math.cos(p1)) / omega
    int_cos = (math.sin(p1) - math.sin(phi0)) / omega
    # int_0^T (T - s) sin(phi0 + omega s) ds = (T cos phi0 - int_sin) / omega ... by parts
    dbl_sin = (T * math.cos(phi0) - int_cos) / omega
    dbl_cos = (int_sin - T * math.sin(phi0)) / omega
    want = [target[1] + f / m * dbl_sin, target[4] + f / m * int_sin,
            target[2] - f / m * dbl_cos + 0.5 * GRAVITY * T * T, target[5] - f / m * int_cos + GRAVITY * T]
    np.testing.assert_allclose(xt, want, rtol=1e-13, atol=1e-13)


def test_thrust_problem_validates_inputs() -> None:
    ok = dict(quad_state=np.zeros(9), target_state=np.zeros(9), phi0=0.1, omega=1.0, horizon=0.3, mass=1.0,
              planned_thrust=lambda tau: np.full(tau.shape, 9.81))
    thrust_problem(**ok)
    bad = [
        ("quad_state", np.zeros(8)), ("quad_state", [np.nan] * 9), ("target_state", np.zeros((9, 1))),
        ("phi0", math.inf), ("omega", "fast"), ("horizon", 0.0), ("horizon", -1.0), ("mass", 0.0),
        ("planned_thrust", 9.81), ("planned_thrust", lambda tau: 9.81),  # scalar, not one per time
        ("planned_thrust", lambda tau: np.full(tau.shape, np.nan)), ("planned_thrust", lambda tau: -np.ones(tau.shape)),
        ("planned_thrust", lambda tau: 1 / 0),
    ]
    for name, value in bad:
        with pytest.raises(InvalidInputError, match=name):
            thrust_problem(**{**ok, name: value})
    with pytest.raises(InvalidInputError, match="breakpoints"):
        thrust_problem(**ok, breakpoints=[0.1, np.nan])
    with pytest.raises(InvalidInputError, match="disturbance"):
        thrust_problem(**ok, disturbance=[0.0, 1.0])


# --------------------------------------------------------------------------------------------------
# closed loop
# --------------------------------------------------------------------------------------------------

def _attitude_stage(rng: np.random.Generator) -> tuple[Surface, Trajectory]:
    """A ruckig plan of an attitude-tracking stage that ends in the perching state of a moving surface.

    The start state is what the linear-roll, constant-thrust model reaches backwards from the
    terminal state in ``T``; ruckig then plans from it to the terminal state in ``T``.
    """
    phi_s = math.radians(rng.uniform(60, 75))
    phi_a = math.radians(rng.uniform(-10, 20))
    t0 = rng.uniform(0, 5)
    T = rng.uniform(0.3, 0.5)
    surf = Surface(phi_s, np.array([0, rng.uniform(0, 1), rng.uniform(1.0, 1.5)]),
                   np.array([0, rng.uniform(1, 3), rng.uniform(-0.1, 0.1)]), t0)
    xT = terminal_state(*surf.state_at(t0 + T), phi_s)
    k = rng.uniform(0.9, 1.2)
    om = (phi_s - phi_a) / T

    def rhs(t, X):
        ph = phi_a + om * t
        return [X[2], X[3], -k * GRAVITY * math.sin(ph), k * GRAVITY * math.cos(ph) - GRAVITY]

    y, z, vy, vz = solve_ivp(rhs, (T, 0.0), [xT[1], xT[2], xT[4], xT[5]], rtol=1e-10, atol=1e-12).y[:, -1]
    x0 = np.array([0, y, z, 0, vy, vz, 0, -k * GRAVITY * math.sin(phi_a), k * GRAVITY * math.cos(phi_a) - GRAVITY])
    return surf, _ruckig_trajectory(x0, xT, T, t0)


def _fly(seed: int, method: str, roll_model: str) -> np.ndarray:
    """One closed-loop attitude stage; the terminal error ``[y, v_y, z, v_z]`` when the roll reaches phi_s.

    Plant: true mass 5-10 % off the regulator's, a constant force (0.3 N at most per axis), an
    initial state error (2 cm, 5 cm/s); the roll is ``phi0 + omega t`` reaching phi_s at the plan's
    end (``"linear"``) or the plan's own roll ``phi_p(t)`` (``"plan"``); thrust held over each
    30 Hz period.  The same seed gives the same plant for both methods.
    """
    rng = np.random.default_rng(seed)
    surf, traj = _attitude_stage(rng)
    m = 1.0
    m_true = m * (1.0 + rng.choice([-1.0, 1.0]) * rng.uniform(0.05, 0.1))
    f_dist = rng.uniform(-0.3, 0.3, 2)
    t0, t_end = traj.start_time, traj.end_time
    x0 = traj.state_at(t0)
    s = np.array([x0[1], x0[2], x0[4], x0[5]]) + np.concatenate([rng.normal(0, 0.02, 2), rng.normal(0, 0.05, 2)])
    phi0 = _roll_of(traj.sample(t0)[2])
    omega = (surf.inclination - phi0) / (t_end - t0)
    if roll_model == "linear":
        def roll(t: float) -> float:
            return phi0 + omega * (t - t0)
    else:
        def roll(t: float) -> float:
            return _roll_of(traj.sample(t)[2])
    reg = ThrustRegulator(m, -0.3 * m * GRAVITY, 0.3 * m * GRAVITY, method=method)
    plan = Plan(traj)
    t = t0
    while t < t_end - 1e-12:
        state = np.zeros(9)
        state[[1, 2, 4, 5]] = s
        cmd = reg.command(t, state, roll(t), omega, plan, surf)
        assert cmd.status in (RegulatorStatus.REGULATED, RegulatorStatus.PASSTHROUGH, RegulatorStatus.NO_HORIZON)
        t1 = min(t + PERIOD, t_end)

        def rhs(tt, X, f=cmd.thrust):
            ph = roll(tt)
            return [X[2], X[3], (-f * math.sin(ph) + f_dist[0]) / m_true,
                    (f * math.cos(ph) + f_dist[1]) / m_true - GRAVITY]

        s = solve_ivp(rhs, (t, t1), s, rtol=1e-9, atol=1e-12).y[:, -1]
        t = t1
    xT = terminal_state(*surf.state_at(t_end), surf.inclination)
    return np.array([s[0] - xT[1], s[2] - xT[4], s[1] - xT[2], s[3] - xT[5]])


#: Closed-loop trials and the measured figures the assertions are set from (seeds 0..19):
#: "linear" roll: TR below AT on 19/20, mean |error| 0.155 against 0.278 (median 0.152 / 0.258);
#: "plan" roll: 18/20, 0.113 against 0.248 (median 0.087 / 0.241).  The gain is mostly in velocity.
CLOSED_LOOP_TRIALS = 20


@pytest.mark.parametrize("roll_model", ["linear", "plan"])
def test_closed_loop_regulation_beats_at(roll_model: str) -> None:
    """The regulated terminal error (|[dy, dv_y, dz, dv_z]|, m and m/s) is below AT's on >= 80 % of trials."""
    at, tr = [], []
    for seed in range(CLOSED_LOOP_TRIALS):
        at.append(np.linalg.norm(_fly(seed, "at", roll_model)))
        tr.append(np.linalg.norm(_fly(seed, "tr", roll_model)))
    at_, tr_ = np.array(at), np.array(tr)
    wins = float(np.mean(tr_ < at_))
    assert wins >= 0.8, (wins, at_, tr_)
    assert tr_.mean() < 0.75 * at_.mean(), (tr_.mean(), at_.mean())


# --------------------------------------------------------------------------------------------------
# statuses, bounds, inputs
# --------------------------------------------------------------------------------------------------

def _setup(seed: int = 0) -> tuple[Surface, Trajectory, np.ndarray, float]:
    surf, traj = _attitude_stage(np.random.default_rng(seed))
    t = traj.start_time
    return surf, traj, traj.state_at(t), _roll_of(traj.sample(t)[2])


def test_regulated_command_is_consistent() -> None:
    """thrust = f_p + f_o, f_o is the schedule's mean over the period, T_F = (phi_s - roll) / omega_bar."""
    rng = np.random.default_rng(5)
    for seed in range(5):
        surf, traj, x, _ = _setup(seed)
        t = traj.start_time + rng.uniform(0.0, 0.5) * traj.duration
        roll = _roll_of(traj.sample(t)[2]) + rng.normal(0, 0.05)
        reg = ThrustRegulator(1.0, -3.0, 3.0)
        cmd = reg.command(t, traj.state_at(t) + rng.normal(0, 0.02, 9), roll, None, Plan(traj), surf)
        assert isinstance(cmd, ThrustCommand) and cmd.status is RegulatorStatus.REGULATED
        a = traj.sample(t)[2]
        assert cmd.f_p == pytest.approx(math.hypot(a[1], a[2] + GRAVITY), rel=1e-12)
        omega_bar = (surf.inclination - _roll_of(a)) / (traj.end_time - t)  # phi_p(end) = phi_s
        assert cmd.horizon == pytest.approx((surf.inclination - roll) / omega_bar, rel=1e-9)
        assert cmd.schedule is not None and cmd.schedule.horizon == pytest.approx(cmd.horizon)
        assert cmd.f_o == pytest.approx(cmd.schedule.average(0.0, min(PERIOD, cmd.horizon)), abs=1e-12)
        assert cmd.thrust == pytest.approx(cmd.f_p + cmd.f_o, abs=1e-12)
        assert -3.0 <= cmd.f_o <= 3.0
        # the certificate is passed on: re-solving the same problem certifies the same gap
        assert cmd.certified is cmd.schedule.certified is True
        assert cmd.gap == cmd.schedule.gap and 0.0 <= cmd.gap <= cmd.schedule.cost


def test_lead_and_disturbance_enter_the_model() -> None:
    """With ``thrust_lead`` L and a disturbance d, the schedule's cost is the Gamma-weighted squared
    terminal error of a brute-force simulation of ``f = f_p(t + L + tau) + f_o(tau)`` plus d."""
    rng = np.random.default_rng(8)
    w = np.array([1.0, 2.0, 3.0, 0.5])
    for seed in range(4):
        surf, traj, x, roll = _setup(seed)
        t = traj.start_time + 0.1 * traj.duration
        lead = rng.uniform(0.03, 0.1)
        d = rng.normal(0, 1.5, 3)
        reg = ThrustRegulator(1.0, -3.0, 3.0, weights=tuple(w), thrust_lead=lead)
        cmd = reg.command(t, traj.state_at(t), roll, None, Plan(traj), surf, disturbance=d)
        assert cmd.status is RegulatorStatus.REGULATED, cmd.reason
        a = traj.sample(t + lead)[2]
        assert cmd.f_p == pytest.approx(math.hypot(a[1], a[2] + GRAVITY), rel=1e-12)
        omega_bar = (surf.inclination - _roll_of(traj.sample(t)[2])) / (traj.end_time - t)
        T = cmd.horizon

        def f_p(tau, t=t, lead=lead, traj=traj, reg=reg):
            return reg.planned_thrust(traj, t + lead + tau)

        sim = _simulate_untransformed(traj.state_at(t), roll, omega_bar, T, 1.0, f_p, cmd.schedule,
                                      traj.knots - t - lead, d)
        xT = terminal_state(*surf.state_at(t + T), surf.inclination)
        err = sim - np.array([xT[1], xT[4], xT[2], xT[5]])
        assert cmd.schedule.cost == pytest.approx(float(w @ err**2), rel=1e-6, abs=1e-10)
        # the disturbance changes the answer (it is not ignored)
        plain = reg.command(t, traj.state_at(t), roll, None, Plan(traj), surf).schedule
        assert not np.allclose(plain.terminal, cmd.schedule.terminal)
    bad = reg.command(t, traj.state_at(t), roll, None, Plan(traj), surf, disturbance=[np.nan, 0, 0])
    assert bad.status is RegulatorStatus.INVALID_INPUT and "disturbance" in bad.reason


def test_clipping_keeps_total_thrust_in_range() -> None:
    """With wide f_o bounds and a low max_thrust, f_p + f_o stays in [0, max_thrust] over the whole horizon."""
    rng = np.random.default_rng(7)
    clipped = 0
    for seed in range(12):
        surf, traj, _, _ = _setup(seed)
        t = traj.start_time + rng.uniform(0.0, 0.6) * traj.duration
        tau = np.linspace(traj.start_time, traj.end_time, 400)
        a = traj.sample(tau)[2]
        fp = np.hypot(a[:, 1], a[:, 2] + GRAVITY)
        max_thrust = float(fp.max()) + rng.uniform(0.2, 2.0)
        reg = ThrustRegulator(1.0, -40.0, 40.0, max_thrust=max_thrust)
        x = traj.state_at(t) + rng.normal(0, 0.3, 9)  # far off: the unclipped solution would saturate
        cmd = reg.command(t, x, _roll_of(traj.sample(t)[2]), None, Plan(traj), surf)
        assert cmd.status is RegulatorStatus.REGULATED, cmd.reason
        sched = cmd.schedule
        assert sched is not None
        clipped += sched.f_high < 40.0 and sched.f_low > -40.0
        taus = np.linspace(0.0, sched.horizon, 2001)
        fo = np.array([sched.f_o(v) for v in taus])
        total = reg.planned_thrust(traj, t + taus) + fo
        assert total.min() >= -1e-9 and total.max() <= max_thrust + 1e-9
        assert 0.0 <= cmd.thrust <= max_thrust + 1e-9
    assert clipped == 12  # both bounds were active every time


def test_empty_bounds_give_zero_compensation() -> None:
    surf, traj, x, roll = _setup()
    reg = ThrustRegulator(1.0, -3.0, 3.0, max_thrust=0.5 * GRAVITY)  # below the planned thrust
    cmd = reg.command(traj.start_time, x, roll, 0.0, Plan(traj), surf)
    assert cmd.status is RegulatorStatus.BOUNDS_EMPTY and cmd.f_o == 0.0 and cmd.thrust == cmd.f_p
    assert cmd.schedule is None and cmd.horizon > 0
    reg = ThrustRegulator(1.0, 50.0, 60.0)  # f_o >= 50 N cannot fit under 2.5 m g
    cmd = reg.command(traj.start_time, x, roll, 0.0, Plan(traj), surf)
    assert cmd.status is RegulatorStatus.BOUNDS_EMPTY and cmd.f_o == 0.0


def test_no_horizon_statuses() -> None:
    surf, traj, x, roll = _setup()
    reg = ThrustRegulator(1.0, -3.0, 3.0)
    # roll at or past the inclination: T_F <= 0
    for r in (surf.inclination, surf.inclination + 0.2):
        cmd = reg.command(traj.start_time, x, r, 0.0, Plan(traj), surf)
        assert cmd.status is RegulatorStatus.NO_HORIZON and cmd.f_o == 0.0 and cmd.thrust == cmd.f_p
        assert cmd.horizon <= 0.0
    # a horizon at or below min_horizon (a loop's control period): no horizon either
    t_late = traj.start_time + 0.9 * traj.duration
    late = reg.command(t_late, traj.state_at(t_late), _roll_of(traj.sample(t_late)[2]), 0.0, Plan(traj), surf)
    assert late.status is RegulatorStatus.REGULATED and 0.0 < late.horizon
    held = ThrustRegulator(1.0, -3.0, 3.0, min_horizon=late.horizon * 1.01).command(
        t_late, traj.state_at(t_late), _roll_of(traj.sample(t_late)[2]), 0.0, Plan(traj), surf)
    assert held.status is RegulatorStatus.NO_HORIZON and held.f_o == 0.0 and held.horizon == late.horizon
    # past the end of the plan (and closer to it than MIN_REMAINING_PLAN): omega_bar undefined
    for t in (traj.end_time + 0.1, traj.end_time - 0.5 * MIN_REMAINING_PLAN):
        cmd = reg.command(t, x, roll, 0.0, Plan(traj), surf)
        assert cmd.status is RegulatorStatus.NO_HORIZON and cmd.f_o == 0.0 and math.isfinite(cmd.f_p)
    # a plan whose roll does not change: |omega_bar| < OMEGA_TOL
    phi = 0.3
    a = [0.0, -GRAVITY * math.tan(phi), 0.0]
    start = np.array([[0.0, 0.0, a[0]], [1.0, 2.0, a[1]], [1.5, 0.0, a[2]]])  # per axis [p, v, a]
    axes = [(np.array([2.0, 2.5]), start[i:i + 1], np.zeros(1)) for i in range(3)]
    flat = Trajectory(axes, [2.0, 2.5])
    cmd = reg.command(2.1, flat.state_at(2.1), phi - 0.1, 0.0, Plan(flat), surf)
    assert cmd.status is RegulatorStatus.NO_HORIZON and "OMEGA_TOL" in cmd.reason and cmd.f_o == 0.0
    assert cmd.f_p == pytest.approx(GRAVITY / math.cos(phi))
    assert OMEGA_TOL > 0


def test_bad_inputs_never_raise() -> None:
    surf, traj, x, roll = _setup()
    reg = ThrustRegulator(1.3, -3.0, 3.0)
    t = traj.start_time
    f_p = 1.3 * math.hypot(*(traj.sample(t)[2][1:] + [0, GRAVITY]))
    bad_x = x.copy()
    bad_x[4] = np.nan

    class BadSurface(Surface):
        def state_at(self, t):
            return np.full(3, np.nan), self.v

    class RaisingSurface(Surface):
        def state_at(self, t):
            raise RuntimeError("predictor down")

    cases = [
        (dict(quad_state=bad_x), RegulatorStatus.INVALID_INPUT, f_p),
        (dict(quad_state=np.zeros(5)), RegulatorStatus.INVALID_INPUT, f_p),
        (dict(quad_state="state"), RegulatorStatus.INVALID_INPUT, f_p),
        (dict(roll=np.nan), RegulatorStatus.INVALID_INPUT, f_p),
        (dict(roll_rate=math.inf), RegulatorStatus.INVALID_INPUT, f_p),
        (dict(t=np.nan), RegulatorStatus.INVALID_INPUT, 1.3 * GRAVITY),
        (dict(t=None), RegulatorStatus.INVALID_INPUT, 1.3 * GRAVITY),
        (dict(surface=Surface(np.nan, surf.p0, surf.v, surf.t0)), RegulatorStatus.INVALID_INPUT, f_p),
        (dict(surface=BadSurface(surf.inclination, surf.p0, surf.v, surf.t0)), RegulatorStatus.INVALID_INPUT, f_p),
        (dict(surface=RaisingSurface(surf.inclination, surf.p0, surf.v, surf.t0)), RegulatorStatus.FAILED, f_p),
        (dict(surface=None), RegulatorStatus.INVALID_INPUT, f_p),
        (dict(plan=None), RegulatorStatus.NO_PLAN, 1.3 * GRAVITY),
        (dict(plan=Plan(None)), RegulatorStatus.NO_PLAN, 1.3 * GRAVITY),
        (dict(plan=object()), RegulatorStatus.NO_PLAN, 1.3 * GRAVITY),
    ]
    base = dict(t=t, quad_state=x, roll=roll, roll_rate=0.0, plan=Plan(traj), surface=surf)
    for change, status, thrust in cases:
        cmd = reg.command(**{**base, **change})
        assert cmd.status is status, (change, cmd)
        assert cmd.f_o == 0.0 and cmd.schedule is None and cmd.reason
        assert cmd.certified is False and math.isnan(cmd.gap)
        assert cmd.thrust == pytest.approx(thrust, rel=1e-12)
    assert reg.command(**base).status is RegulatorStatus.REGULATED


class SampleRaises:
    """A plan whose trajectory's ``sample`` raises from its ``calls``-th call on (a misbehaving plan)."""

    def __init__(self, traj: Trajectory, calls: int = 1) -> None:
        outer = self

        class Traj:
            def __getattr__(self, name):
                return getattr(traj, name)

            def sample(self, t):
                outer.calls -= 1
                if outer.calls <= 0:
                    raise RuntimeError("sample exploded")
                return traj.sample(t)

        self.calls = calls
        self.trajectory = Traj()


class TrajectoryRaises:
    """A plan whose ``trajectory`` property raises."""

    @property
    def trajectory(self):
        raise KeyError("no such plan")


def test_internal_errors_are_logged_and_raised_when_strict(caplog: pytest.LogCaptureFixture) -> None:
    """Caught internal errors: a FAILED (or NO_PLAN) command and one warning with the reason; strict re-raises.

    Normal statuses and invalid inputs log nothing, strict or not.
    """
    surf, traj, x, roll = _setup()
    t = traj.start_time
    base = dict(t=t, quad_state=x, roll=roll, roll_rate=0.0, surface=surf)

    class RaisingSurface(Surface):
        def state_at(self, t):
            raise RuntimeError("predictor down")

    raising = RaisingSurface(surf.inclination, surf.p0, surf.v, surf.t0)
    failing = [  # (make the plan, surface, status, exception type, text in the reason)
        (lambda: SampleRaises(traj, 1), surf, RegulatorStatus.FAILED, RuntimeError, "sample exploded"),  # f_p(t)
        (lambda: SampleRaises(traj, 2), surf, RegulatorStatus.FAILED, RuntimeError, "sample exploded"),  # in the solve
        (TrajectoryRaises, surf, RegulatorStatus.NO_PLAN, KeyError, "no such plan"),
        (lambda: Plan(traj), raising, RegulatorStatus.FAILED, RuntimeError, "predictor down"),
    ]
    reg, strict = ThrustRegulator(1.0, -3.0, 3.0), ThrustRegulator(1.0, -3.0, 3.0, strict=True)
    logger = "lodwlib.regulator"
    for make_plan, surface, status, exc_type, text in failing:
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger=logger):
            cmd = reg.command(**{**base, "surface": surface}, plan=make_plan())
        assert cmd.status is status and text in cmd.reason, cmd
        records = [r for r in caplog.records if r.name == logger]
        assert len(records) == 1 and records[0].levelno == logging.WARNING
        assert text in records[0].getMessage() and exc_type.__name__ in records[0].getMessage()
        with pytest.raises(exc_type, match=text):
            strict.command(**{**base, "surface": surface}, plan=make_plan())
    # normal statuses and invalid inputs: no log, and strict does not raise
    caplog.clear()
    with caplog.at_level(logging.DEBUG, logger=logger):
        for r in (reg, strict):
            assert r.command(**base, plan=Plan(traj)).status is RegulatorStatus.REGULATED
            assert r.command(**base, plan=None).status is RegulatorStatus.NO_PLAN
            assert r.command(**{**base, "roll": math.nan}, plan=Plan(traj)).status is RegulatorStatus.INVALID_INPUT
            assert r.command(**{**base, "t": None}, plan=Plan(traj)).status is RegulatorStatus.INVALID_INPUT
    assert not [r for r in caplog.records if r.name == logger]


def test_at_baseline_passes_planned_thrust() -> None:
    surf, traj, x, roll = _setup(3)
    reg = ThrustRegulator(0.8, -3.0, 3.0, method="at")
    for t in np.linspace(traj.start_time, traj.end_time + 0.1, 7):
        a = traj.sample(t)[2]
        cmd = reg.command(t, x, roll, 0.0, Plan(traj), surf)
        assert cmd.status is RegulatorStatus.PASSTHROUGH and cmd.schedule is None and cmd.f_o == 0.0
        assert cmd.thrust == cmd.f_p == pytest.approx(0.8 * math.hypot(a[1], a[2] + GRAVITY), rel=1e-12)


def test_constructor_validates() -> None:
    reg = ThrustRegulator(1.2, -2.0, 2.0)
    assert reg.max_thrust == pytest.approx(VehicleLimits().thrust_to_weight * 1.2 * GRAVITY)
    assert reg.scan == ScanSpec() and reg.weights == (1.0, 1.0, 1.0, 1.0) and reg.method == "tr"
    bad = [("mass", dict(mass=0.0)), ("mass", dict(mass=np.nan)), ("f_low", dict(f_low=2.0)),
           ("f_high", dict(f_high=math.inf)), ("weights", dict(weights=(1, 1, 1))),
           ("weights", dict(weights=(1, 0, 1, 1))), ("control_period", dict(control_period=0.0)),
           ("max_thrust", dict(max_thrust=-1.0)), ("max_thrust", dict(max_thrust=np.nan)),
           ("scan", dict(scan={"contact_offset": 0.1})), ("method", dict(method="ow")), ("method", dict(method=None)),
           ("strict", dict(strict=1))]
    for name, change in bad:
        with pytest.raises(InvalidInputError, match=name):
            ThrustRegulator(**{"mass": 1.2, "f_low": -2.0, "f_high": 2.0, **change})
