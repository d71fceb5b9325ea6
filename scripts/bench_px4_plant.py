"""The PX4 plant's figures: its vehicle, the PX4 parameters to set, its measured delays, the planned perch, its cost.

Usage::

    python scripts/bench_px4_plant.py                # 5 planned perches, 10 closed-loop trials
    python scripts/bench_px4_plant.py --plans 2 --trials 0

Prints (every number of ``docs/px4-plant.md`` comes from here):

1. the vehicle (``Px4Vehicle``): thrust, hover thrust, rotor speeds, what a unit of PX4's normalised
   torque is, the roll acceleration the allocator can give, the aerodynamics per unit mass;
2. the PX4 parameters a user sets (``px4_parameters``: those that differ from PX4's defaults, and
   the airframe geometry);
3. the attitude response (``lodwlib.sim.response.attitude_response``: roll step, ramp lag, the
   issue's flip, rotor lag) of the PX4 plant with PX4's default attitude gain and with
   ``MC_ROLL_P = MC_PITCH_P = 12`` (PX4's maximum), beside the sagittal and RotorPy plants, and the
   rate-mode response (``rate_response``);
4. planned perches flown open loop (``fly_trajectory``): for the sagittal trials ``0..plans-1`` of
   the default scenario in the ruckig family (seed 0), the plan the controller had on entering the last 0.7 s, its last
   0.6 s flown in attitude mode (as is, led by the measured ramp lag, with the gain 12 with and
   without its lag), and in rate mode with PX4's attitude law plus the plan's rate feed-forward;
   roll error at the end, largest tilt error, saturation, collective, peak rate;
5. the drift of a hover commanded through a 10 % high hover-thrust estimate;
6. the cost per step (``step`` + ``state``), of the cascade alone (``Px4Plant.command``) and of one
   evaluation of RotorPy's derivative (four per step);
7. ``trials`` closed-loop trials ``run_trial('ow+tr', Scenario(), 0, i, library, plant='px4')``.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from lodwlib import Library
from lodwlib.constants import GRAVITY
from lodwlib.sim import Scenario, TrialLog, run_trial
from lodwlib.sim.plant import SagittalPlant, roll_heading_quaternion
from lodwlib.sim.px4_plant import Px4Allocator, Px4Params, Px4Plant, Px4Vehicle, px4_attitude_rate, px4_parameters
from lodwlib.sim.response import attitude_response, fly_trajectory, rate_response
from lodwlib.sim.rotorpy_plant import RotorPyPlant, load_vehicle

DT = 1.0 / 600.0
FAST = Px4Params(mc_roll_p=12.0, mc_pitch_p=12.0)


def vehicle() -> None:
    v = Px4Vehicle()
    a = Px4Allocator(v)
    ixx = v.inertia[0]
    w_h = math.sqrt(v.mass * GRAVITY / (4 * v.k_eta))
    print("1. vehicle (Px4Vehicle)")
    print(f"  mass {v.mass} kg, arm {v.arm_length} m, inertia {v.inertia} kg m^2, tau_m {v.rotor_time_constant} s")
    print(f"  max thrust {v.max_thrust:.2f} N (thrust-to-weight {v.thrust_to_weight}), hover thrust "
          f"{v.hover_thrust:.4f}, k_eta {v.k_eta:.4e} N/(rad/s)^2, rotor speed hover {w_h:.0f} / max "
          f"{v.rotor_speed_max:.0f} rad/s")
    ts = a.torque_scale
    print(f"  one unit of normalised torque: roll/pitch {ts[0]:.3f} N m ({ts[0] / ixx:.0f} rad/s^2), yaw {ts[2]:.3f} "
          f"N m ({ts[2] / v.inertia[2]:.0f} rad/s^2); one unit of collective {a.thrust_scale:.2f} N")
    for g in (1.0, 1.5, 2.0, 2.5):
        c = g * v.hover_thrust
        lo, hi = 0.0, 2.0  # the largest roll torque allocated without touching the collective (bisection)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            tau, thrust = a.allocated(a.allocate([mid, 0.0, 0.0], c)[0])
            lo, hi = (mid, hi) if abs(tau[0] - mid) < 1e-9 and abs(thrust - c) < 1e-9 else (lo, mid)
        u, _ = a.allocate([5.0, 0.0, 0.0], c)
        tau, thrust = a.allocated(u)
        print(f"  at {g:.1f} g collective ({c:.3f}): roll acceleration {lo * ts[0] / ixx:.0f} rad/s^2 at that "
              f"collective; {tau[0] * ts[0] / ixx:.0f} rad/s^2 at most (the allocator lowers it to {thrust:.3f})")
    hb = load_vehicle("hummingbird")
    w_hb = math.sqrt(hb["mass"] * GRAVITY / (4 * hb["k_eta"]))
    for name, k, k_hb in (("rotor drag", v.rotor_drag, hb["k_d"]), ("induced inflow", v.induced_inflow, hb["k_z"])):
        print(f"  {name} per unit mass at hover: {4 * k * w_h / v.mass:.3f} 1/s (Hummingbird "
              f"{4 * k_hb * w_hb / hb['mass']:.3f})")
    print(f"  translational lift per unit mass: {4 * v.translational_lift / v.mass:.4f} 1/m (Hummingbird "
          f"{4 * hb['k_h'] / hb['mass']:.4f}); frame drag {v.drag} N/(m/s)^2")


def parameters() -> None:
    print("\n2. PX4 parameters to set (differing from PX4's defaults, and the airframe)")
    defaults = {"MC_ROLLRATE_MAX": 220.0, "MC_PITCHRATE_MAX": 220.0, "THR_MDL_FAC": 0.0, "MPC_THR_HOVER": 0.5}
    params = px4_parameters()
    for k, v in params.items():
        if k in defaults:
            print(f"  {k} = {v:.4g}   (PX4 default {defaults[k]:g})")
    print("  " + ", ".join(f"{k} = {v:.4g}" for k, v in params.items() if k.startswith("CA_")))
    same = [k for k in params if k not in defaults and not k.startswith("CA_")]
    print(f"  at PX4's defaults: {', '.join(f'{k} {params[k]:g}' for k in same)}")


def responses() -> tuple[float, float]:
    print("\n3. attitude response (attitude_response: roll step 0.5 rad, ramp 2 rad/s, flip -30 -> +70 deg in 0.25 s)")
    print(f"  {'plant':<28}{'delay':>7}{'rise':>7}{'settle':>8}{'overshoot':>10}{'ramp lag':>10}{'flip err':>10}"
          f"{'recover':>9}{'peak rate':>10}{'rotor tau':>10}")
    lags = {}
    for name, plant in (("px4 (MC_ROLL_P 6.5)", Px4Plant(hover_thrust_error=0.0)),
                        ("px4 (MC_ROLL_P 12)", Px4Plant(params=FAST, hover_thrust_error=0.0)),
                        ("sagittal", SagittalPlant()), ("rotorpy (hummingbird)", RotorPyPlant())):
        r = attitude_response(plant)
        lags[name] = r.ramp_lag
        print(f"  {name:<28}{r.delay:7.3f}{r.rise_time:7.3f}{r.settling_time:8.3f}{r.overshoot:10.3f}"
              f"{r.ramp_lag:10.3f}{math.degrees(r.flip_error):9.1f}d{r.flip_recovery:9.3f}{r.flip_peak_rate:10.1f}"
              f"{r.thrust_time_constant:10.4f}")
    print("  (s, except overshoot (fraction), flip error (deg, command minus roll when the command reaches 70 deg),"
          " peak rate (rad/s))")
    rr = rate_response(Px4Plant(mode="rate", hover_thrust_error=0.0))
    print(f"  px4 rate mode: roll-rate step {rr.step:g} rad/s: delay {rr.delay:.3f} s, rise {rr.rise_time:.3f} s, "
          f"overshoot {rr.overshoot:.3f}; ramp {rr.ramp_accel:g} rad/s^2: lag {rr.ramp_lag:.3f} s")
    return lags["px4 (MC_ROLL_P 6.5)"], lags["px4 (MC_ROLL_P 12)"]


def perches(n: int, lag: float, lag_fast: float) -> None:
    print(f"\n4. planned perches flown open loop (sagittal trials 0-{n - 1}, seed 0; the plan on entering the last "
          "0.7 s; its last 0.6 s; hover estimate +10 %)")
    lib = Library.open()
    variants = (("attitude, no lead", Px4Params(), "attitude", 0.0),
                (f"attitude, lead {lag:.3f} s", Px4Params(), "attitude", lag),
                ("attitude P 12, no lead", FAST, "attitude", 0.0),
                (f"attitude P 12, lead {lag_fast:.3f} s", FAST, "attitude", lag_fast),
                ("rate: PX4 law + feed-forward", Px4Params(), "rate", 0.0),
                ("rate, airmode 1", Px4Params(mc_airmode=1), "rate", 0.0))
    rows: dict[str, list] = {v[0]: [] for v in variants}
    for i in range(n):
        log = TrialLog()
        # ruckig's plans (the default family until issue 12), whose roll overshoot docs/px4-plant.md shows
        run_trial("ow+tr", Scenario(trajectory_family="ruckig", past_contact="hold"), 0, i, lib, plant="sagittal",
                  log=log)
        traj = next(tr for t, tr, _ in log.plans if tr.end_time - t <= 0.7)
        for name, params, mode, lead in variants:
            plant = Px4Plant(params=params, mode=mode, hover_thrust_bias=0.1)
            law = (lambda q, qd, ff, p=params: px4_attitude_rate(q, qd, p) + ff) if mode == "rate" else None
            rows[name].append(fly_trajectory(plant, traj, traj.end_time - 0.6, traj.end_time, lead=lead,
                                             rate_command=law))
    print(f"  {'variant':<34}{'end roll err (deg)':>20}{'max tilt err':>14}{'saturated':>11}{'collective':>11}"
          f"{'actuators':>14}{'peak rate':>10}")
    for name, trs in rows.items():
        end = np.degrees([t.end_error for t in trs])
        tilt = np.degrees([t.max_tilt_error for t in trs])
        print(f"  {name:<34}{np.mean(end):8.1f} [{end.min():5.1f},{end.max():5.1f}]{np.mean(tilt):9.1f} deg"
              f"{np.mean([t.saturated for t in trs]):11.3f}{max(t.max_collective for t in trs):11.3f}"
              f"{min(t.actuator_range[0] for t in trs):7.2f}-{max(t.actuator_range[1] for t in trs):4.2f}"
              f"{max(t.peak_rate for t in trs):10.1f}")
    print("  (end error: mean [min, max] over the plans; tilt error and saturation (fraction of steps with torque "
          "not allocated): means; collective, actuators, peak rate (rad/s): extremes)")


def drift() -> None:
    print("\n5. hover through a +10 % hover-thrust estimate (commanded m g, level)")
    for aero in (False, True):
        p = Px4Plant(hover_thrust_bias=0.1, aero=aero)
        p.reset(np.array([0.0, 0.0, 10.0]), np.zeros(3), roll_heading_quaternion(0.0), p.mass * GRAVITY)
        out = []
        for k in range(round(3.0 / DT)):
            p.step(p.mass * GRAVITY, roll_heading_quaternion(0.0), DT, np.zeros(3))
            if k + 1 in (round(1.0 / DT), round(3.0 / DT)):
                s = p.state()
                out.append(f"after {(k + 1) * DT:.0f} s: climbed {s.position[2] - 10.0:.3f} m, "
                           f"at {s.velocity[2]:.3f} m/s, {s.acceleration[2]:.3f} m/s^2")
        print(f"  aero {'on ' if aero else 'off'}: " + "; ".join(out))


def cost(n: int = 3000) -> None:
    print(f"\n6. cost per step (600 Hz; best of 3 runs of {n} steps)")
    q = roll_heading_quaternion(0.3)
    z = np.zeros(3)
    p = Px4Plant(hover_thrust_error=0.0)

    def best(body, repeats: int = 3) -> float:
        out = math.inf
        for _ in range(repeats):
            p.reset(np.array([0.0, 0.0, 10.0]), z, roll_heading_quaternion(0.0), p.mass * GRAVITY)
            t0 = time.perf_counter()
            body()
            out = min(out, (time.perf_counter() - t0) / n)
        return out

    def steps() -> None:
        for k in range(n):
            p.step(10.5 + math.sin(k / 50.0), q, DT, z)
            p.state()

    def commands() -> None:
        for k in range(n):
            p.command(10.5 + math.sin(k / 50.0), q, DT)

    s = p.rotorpy_state()
    vec = np.concatenate([s["x"], s["v"], s["q"], s["w"], s["wind"], s["rotor_speeds"]])

    def derivatives() -> None:
        for _ in range(n):
            p.vehicle._s_dot_fn(0.0, vec, p.rotor_command)

    total, cascade, deriv = best(steps), best(commands), best(derivatives)
    ref = RotorPyPlant()
    ref_best = math.inf
    for _ in range(3):
        ref.reset(np.array([0.0, 0.0, 10.0]), z, roll_heading_quaternion(0.0), ref.mass * GRAVITY)
        t0 = time.perf_counter()
        for k in range(n):
            ref.step(5.0 + 0.5 * math.sin(k / 50.0), q, DT, z)
            ref.state()
        ref_best = min(ref_best, (time.perf_counter() - t0) / n)
    print(f"  Px4Plant.step + state: {total * 1e3:.3f} ms per step ({1.0 / total:.0f} steps/s); the cascade "
          f"(Px4Plant.command) {cascade * 1e3:.3f} ms ({cascade / total:.0%}); RotorPy's derivative "
          f"{deriv * 1e3:.3f} ms, evaluated 4 times per step (RK4, its first stage shared with state())")
    print(f"  RotorPyPlant.step + state in the same run: {ref_best * 1e3:.3f} ms (Px4Plant / RotorPyPlant "
          f"{total / ref_best:.2f})")


def trials(n: int) -> None:
    if n <= 0:
        return
    print(f"\n7. closed loop: run_trial('ow+tr', Scenario(), 0, i, library, plant='px4'), i = 0..{n - 1}")
    lib = Library.open()
    reasons: dict[str, int] = {}
    ok = 0
    t0 = time.perf_counter()
    for i in range(n):
        r = run_trial("ow+tr", Scenario(), 0, i, lib, plant="px4")
        ok += r.success
        reasons[r.reason] = reasons.get(r.reason, 0) + 1
    print(f"  {ok}/{n} successes ({time.perf_counter() - t0:.0f} s); " +
          ", ".join(f"{k}: {v}" for k, v in sorted(reasons.items(), key=lambda kv: -kv[1])))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plans", type=int, default=5, help="planned perches to fly open loop")
    ap.add_argument("--trials", type=int, default=10, help="closed-loop px4 trials (0: none)")
    args = ap.parse_args()
    vehicle()
    parameters()
    lag, lag_fast = responses()
    perches(max(1, args.plans), lag, lag_fast)
    drift()
    cost()
    trials(args.trials)


if __name__ == "__main__":
    main()
