"""A user's own perching loop: RotorPy's quadrotor flown through lodwlib's PerchingController alone.

Nothing of ``lodwlib.sim`` is used: this file is what a lab writes around the controller.  Per
trial: a car drives at a random heading and speed (1.5-3 m/s) with a rear window of random
inclination (55-75 deg) whose contact point is 1.2 m up; a detector reports the contact point
(Gaussian, 3 cm) and the window's normal (Gaussian, 1 deg) at 30 Hz; RotorPy's Hummingbird
(``Multirotor``, ``cmd_ctatt``: collective thrust + attitude quaternion, its own attitude loop,
aerodynamics on) is integrated at 500 Hz; the controller runs at 30 Hz on the true vehicle state
(no acceleration given: it differences the velocity).  The quadrotor follows the car 3 m behind
and 1 m above, engages after 2 s, and the perch is judged with the paper's success box at the
first crossing of the window plane by the contact point (0.1 m below the centroid along the
thrust axis).

Usage::

    pip install "lodwlib[rotorpy]"
    python examples/own_loop.py --trials 30 --seed 0
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from rotorpy.vehicles.hummingbird_params import quad_params
from rotorpy.vehicles.multirotor import Multirotor

from lodwlib import Detection, PerchingController

G = 9.81
SIM_RATE = 500.0  # Hz, RotorPy integration
CONTROL_RATE = 30.0  # Hz
IMU = True
CONTACT_OFFSET = 0.1  # m, contact point below the centroid along the thrust axis
# the paper's success box: contact along the window (m), tangential and normal relative speed (m/s), attitude (rad)
BOX = {"p_ry": (-0.15, 0.15), "v_r_tau": (-1.0, 2.2), "v_rn": (-2.0, -0.5), "phi_error": (-0.31, 0.31)}


def thrust_axis(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array([2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)])


def yaw_quaternion(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])


def trial(rng: np.random.Generator, controller: PerchingController) -> tuple[bool, str]:
    heading = rng.uniform(-math.pi, math.pi)
    speed = rng.uniform(1.5, 3.0)
    phi = math.radians(rng.uniform(55.0, 75.0))
    u = np.array([math.cos(heading), math.sin(heading), 0.0])  # direction of travel
    normal = -math.sin(phi) * u + math.cos(phi) * np.array([0.0, 0.0, 1.0])  # the window faces backwards, up
    tangent = math.cos(phi) * u + math.sin(phi) * np.array([0.0, 0.0, 1.0])
    car0 = np.array([0.0, 0.0, 1.2])
    vehicle = Multirotor(quad_params, control_abstraction="cmd_ctatt", aero=True)
    hover = math.sqrt(quad_params["mass"] * G / (4 * quad_params["k_eta"]))
    state = {"x": car0 - 3.0 * u + [0.0, 0.0, 1.0], "v": speed * u, "q": yaw_quaternion(heading - math.pi / 2),
             "w": np.zeros(3), "wind": np.zeros(3), "rotor_speeds": np.full(4, hover)}
    controller.reset()
    dt = 1.0 / SIM_RATE
    t, next_control, engaged = 0.0, 0.0, False
    control = {"cmd_thrust": quad_params["mass"] * G, "cmd_q": state["q"]}

    def contact_distance(s: dict) -> tuple[float, np.ndarray]:
        rel = s["x"] - CONTACT_OFFSET * thrust_axis(s["q"]) - (car0 + speed * u * t)
        return float(rel @ normal), rel

    prev, _ = contact_distance(state)
    while t < 12.0:
        if t >= next_control:
            next_control += 1.0 / CONTROL_RATE
            det = Detection(t, car0 + speed * u * t + rng.normal(scale=0.03, size=3),
                            _tilted(normal, rng, math.radians(1.0)))
            if not engaged and t >= 2.0:
                controller.engage(t)
                engaged = True
            accel = vehicle.statedot(state, control, dt)["vdot"] if IMU else None  # what an IMU-based estimate gives
            sp = controller.update(t, state["x"], state["v"], state["q"], det, body_rate=state["w"], acceleration=accel)
            if sp.stage == "abort":
                return False, sp.reason
            control = {"cmd_thrust": sp.thrust, "cmd_q": sp.attitude}
        state = vehicle.step(state, control, dt)
        t += dt
        if state["x"][2] <= 0.0:
            return False, "hit the ground"
        d, rel = contact_distance(state)
        if d <= 0.0 < prev:
            v_rel = state["v"] - speed * u
            b3 = thrust_axis(state["q"])
            impact = {"p_ry": float(rel @ tangent), "v_r_tau": float(v_rel @ tangent), "v_rn": float(v_rel @ normal),
                      "phi_error": math.atan2(-float(b3 @ u), float(b3[2])) - phi}
            bad = [k for k, (lo, hi) in BOX.items() if not lo <= impact[k] <= hi]
            return not bad, "success" if not bad else "outside the box: " + ", ".join(bad)
        prev = d
    return False, "timeout"


def _tilted(n: np.ndarray, rng: np.random.Generator, std: float) -> np.ndarray:
    m = n + rng.normal(scale=std, size=3)
    m /= np.linalg.norm(m)
    return m if m[2] >= 0.0 else n


def run(trials: int = 30, seed: int = 0) -> list[tuple[bool, str]]:
    """Run ``trials`` perches; returns ``(success, reason)`` per trial."""
    rng = np.random.default_rng(seed)
    controller = PerchingController(quad_params["mass"])
    return [trial(rng, controller) for _ in range(trials)]


def main() -> None:
    ap = argparse.ArgumentParser(description="lodwlib's PerchingController in a user's own RotorPy loop")
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    results = run(args.trials, args.seed)
    for i, (_, why) in enumerate(results):
        print(f"trial {i:3d}: {why}")
    n_ok = sum(ok for ok, _ in results)
    print(f"perched {n_ok}/{len(results)} ({100.0 * n_ok / len(results):.0f} %)")


if __name__ == "__main__":
    main()
