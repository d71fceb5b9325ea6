"""How much better than the constant-velocity filter a Kalman filter matched to the simulated car predicts.

Offline (no flight): the realistic world's car (``Scenario()``, or ``--config FILE.toml``'s) is driven
and detected as in a trial (the trial's :class:`~lodwlib.sim.sensors.DetectionQueue`: detections at
``detection_rate``, handed over at the first control period ``detection_latency`` after their
capture), and three filters fed the same detections predict the contact point ``H`` ahead (default
0.265 s: the mean horizon to the planned contact at the attitude stage's entry,
``scripts/prediction_error.py``) at every control period of ``[t_from, t_to]``; the error of that
prediction along the surface normal is collected over ``--seeds`` cars:

* ``cv``: the controller's :class:`~lodwlib.estimator.SurfaceEstimator` with the scenario's
  ``kf_accel_std`` (what lodwlib flies);
* ``matched``: a Kalman filter given the car's own model and its parameters (what a linear filter
  knowing the car can do with these detections): along the direction of travel the position, a cruise speed
  (a slow random walk of ``--cruise-walk`` m/s/sqrt(s), to absorb the start's ramp) and the
  Ornstein-Uhlenbeck speed error (``fluct_std``, ``fluct_tau``); vertically the road height and the
  critically damped bump process (``bump_std``, ``bump_tau``); the frame-to-frame jitter as white
  velocity noise of its variance; discretised exactly (Van Loan).  It knows the direction of travel
  (a straight road: ``yaw_rate = 0``).  Two versions: its cruise speed estimated, and told the
  car's nominal speed profile exactly (the ramp and the cruise speed: a bound no filter reaches, as
  no detector tells it).

The evaluation starts after the car's speed ramp (``t_from``, default 4 s) and the matched filter's
prediction follows its model (the speed error decays over ``H``).  Prints the std, mean and RMS of each
filter's normal error and the ratio of the RMS::

    python scripts/matched_filter.py [--seeds 40] [--config examples/sim_fast_60deg.toml]

Seeds ``i`` of ``[--seed, --seed + --seeds)`` are the cars of :class:`~lodwlib.sim.world.CarWorld` with
``numpy.random.default_rng([seed, 0])`` (not the trials' streams).  The one setting chosen on results,
the default ``--cruise-walk`` (the matched filter's best of 0.05-0.5 m/s/sqrt(s), which favours it), was
chosen on cars 0-9; the default cars (``--seed 1000000``) are fresh.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import deque
from collections.abc import Callable

import numpy as np
from scipy.linalg import expm

from lodwlib.estimator import SurfaceEstimator
from lodwlib.sim import Scenario
from lodwlib.sim.sensors import DetectionQueue
from lodwlib.sim.simconfig import load_sim_config
from lodwlib.sim.world import CarWorld

#: The filters compared, in the order printed.
FILTERS = ("cv (lodwlib's)", "matched, its cruise speed estimated", "matched, told the nominal speed profile")
#: Default prediction horizon (s): the mean horizon at the attitude stage's entry (prediction_error.py).
HORIZON = 0.265


def van_loan(A: np.ndarray, Qc: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The exact discretisation of ``x' = A x + w`` (``w`` white, intensity ``Qc``) over ``h`` s: ``(Phi, Q)``."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -A, Qc, A.T
    E = expm(M * h)
    Phi = E[n:, n:].T
    return Phi, Phi @ E[:n, n:]


class MatchedFilter:
    """The car's model as a Kalman filter: along ``u`` the state ``[p, cruise, speed error]``, vertically
    ``[road height, bump, bump rate]``; measuring the detected position along ``u`` and vertically."""

    def __init__(self, sc: Scenario, direction: np.ndarray, cruise_walk: float, told_nominal: bool = False) -> None:
        self.u = np.asarray(direction, dtype=np.float64)
        # told the nominal speed profile: the state along u is relative to the nominal motion, its cruise 0 exactly
        self.nominal = nominal_distance(sc) if told_nominal else None
        if told_nominal:
            cruise_walk = 0.0
        jit_y = sc.vel_fluct_y ** 2 / 3.0 * sc.period  # white-velocity intensity of a held uniform offset
        jit_z = sc.vel_fluct_z ** 2 / 3.0 * sc.period
        w = 1.0 / sc.bump_tau
        self.A_y = np.array([[0.0, 1.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, -1.0 / sc.fluct_tau]])
        self.Q_y = np.diag([jit_y, cruise_walk ** 2, 2.0 * sc.fluct_std ** 2 / sc.fluct_tau])
        self.A_z = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -w * w, -2.0 * w]])
        self.Q_z = np.diag([jit_z, 0.0, 4.0 * w ** 3 * sc.bump_std ** 2])
        self.r = (sc.detect_noise / math.sqrt(3.0)) ** 2
        self.stationary = (sc.fluct_std ** 2, sc.bump_std ** 2, (sc.bump_std * w) ** 2)
        self.t: float | None = None
        self._cache: dict[float, tuple[np.ndarray, ...]] = {}

    def _step(self, h: float) -> tuple[np.ndarray, ...]:
        key = round(h, 9)
        if key not in self._cache:
            self._cache[key] = (*van_loan(self.A_y, self.Q_y, h), *van_loan(self.A_z, self.Q_z, h))
        return self._cache[key]

    def update(self, t: float, position: np.ndarray) -> None:
        y, z = float(position @ self.u), float(position[2])
        if self.nominal is not None:
            y -= self.nominal(t)
        if self.t is None:
            su2, sb2, sr2 = self.stationary
            self.x_y = np.array([y, 0.0, 0.0])
            self.P_y = np.diag([self.r, 0.0 if self.nominal is not None else 9.0, su2])
            self.x_z, self.P_z = np.array([z, 0.0, 0.0]), np.diag([self.r, sb2, sr2])
            self.t = t
            return
        Fy, Qy, Fz, Qz = self._step(t - self.t)
        self.x_y, self.P_y = self._correct(Fy @ self.x_y, Fy @ self.P_y @ Fy.T + Qy, y, np.array([1.0, 0.0, 0.0]))
        self.x_z, self.P_z = self._correct(Fz @ self.x_z, Fz @ self.P_z @ Fz.T + Qz, z, np.array([1.0, 1.0, 0.0]))
        self.t = t

    def _correct(self, x: np.ndarray, P: np.ndarray, z: float, H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        S = H @ P @ H + self.r
        K = P @ H / S
        return x + K * (z - H @ x), P - np.outer(K, H @ P)

    def predict(self, t: float, horizontal: np.ndarray) -> np.ndarray:
        """The contact point (m) predicted at ``t``: along ``u`` and vertically from the model, ``horizontal``'s
        component across ``u`` kept (a straight road)."""
        assert self.t is not None
        Fy, _, Fz, _ = self._step(t - self.t)
        y, z = (Fy @ self.x_y)[0], (Fz @ self.x_z)[0] + (Fz @ self.x_z)[1]
        if self.nominal is not None:
            y += self.nominal(t)
        across = horizontal - (horizontal @ self.u) * self.u
        return np.array([across[0], across[1], 0.0]) + y * self.u + np.array([0.0, 0.0, z])


def nominal_distance(sc: Scenario) -> Callable[[float], float]:
    """The distance (m) the car's nominal speed covers by ``t``: from rest at ``car_acceleration`` to ``speed``."""
    a, v = sc.car_acceleration, sc.speed
    t_ramp = v / a

    def s(t: float) -> float:
        return 0.5 * a * t * t if t < t_ramp else 0.5 * v * t_ramp + v * (t - t_ramp)

    return s


def run_car(sc: Scenario, seed: int, horizon: float, t_from: float, t_to: float,
            cruise_walk: float) -> list[list[float]]:
    """One car: the normal errors (m) of the predictions ``horizon`` ahead of each of :data:`FILTERS`."""
    car = CarWorld(sc, np.random.default_rng([seed, 0]))
    cv = SurfaceEstimator(accel_std=sc.kf_accel_std, position_std=sc.detect_noise / math.sqrt(3.0))
    matched = [MatchedFilter(sc, car.direction, cruise_walk), MatchedFilter(sc, car.direction, cruise_walk, True)]
    camera = DetectionQueue(sc.detection_rate, sc.dt, sc.steps(sc.detection_latency))  # the trial's camera
    ahead = sc.steps(horizon)
    pending: deque = deque()  # (step of the predicted time, predictions)
    errors: list[list[float]] = [[] for _ in FILTERS]
    t, n = 0.0, 0
    camera.capture(n, t, car.detect)
    while t < t_to + horizon + sc.period:  # one control period per pass, as run_trial
        for det in camera.arrived(n):
            cv.update(det)
            for m in matched:
                m.update(det.time, det.position)
        if t_from <= t <= t_to and cv.initialized:
            p_cv = cv.predict(t).state_at(t + horizon)[0]
            pending.append((n + ahead, [p_cv] + [m.predict(t + horizon, p_cv) for m in matched]))
        car.redraw()
        for _ in range(sc.substeps):
            car.advance(sc.dt)
            t += sc.dt
            n += 1
            camera.capture(n, t, car.detect)
            while pending and pending[0][0] <= n:
                for e, p in zip(errors, pending.popleft()[1], strict=True):
                    e.append(float((p - car.position) @ car.normal))
    return errors


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=40)
    ap.add_argument("--seed", type=int, default=1_000_000)
    ap.add_argument("--config", default=None, help="a lodw sim --config TOML file (its scenario)")
    ap.add_argument("--horizon", type=float, default=HORIZON)
    ap.add_argument("--t-from", type=float, default=4.0)
    ap.add_argument("--t-to", type=float, default=8.0)
    ap.add_argument("--cruise-walk", type=float, default=0.25)
    args = ap.parse_args(argv)
    sc = load_sim_config(args.config).scenario if args.config else Scenario()
    if sc.yaw_rate != 0.0:
        ap.error("the matched filter models a straight road: the scenario's yaw_rate must be 0")
    if not (args.seeds >= 1 and args.horizon > 0.0 and 0.0 <= args.t_from < args.t_to and args.cruise_walk > 0.0):
        ap.error("need --seeds >= 1, --horizon > 0, 0 <= --t-from < --t-to and --cruise-walk > 0")
    errors: list[list[float]] = [[] for _ in FILTERS]
    for s in range(args.seed, args.seed + args.seeds):
        for acc, e in zip(errors, run_car(sc, s, args.horizon, args.t_from, args.t_to, args.cruise_walk),
                          strict=True):
            acc += e
    print(f"## {args.config or 'Scenario()'}: {args.seeds} cars, predictions {args.horizon:g} s ahead at every "
          f"control period of [{args.t_from:g}, {args.t_to:g}] s ({len(errors[0])}); error along the surface "
          "normal\n")
    print("| filter | std (m) | mean (m) | RMS (m) | RMS / cv's |")
    print("|---|---|---|---|---|")
    rms = [float(np.sqrt(np.mean(np.square(e)))) for e in errors]
    for name, e, r in zip(FILTERS, errors, rms, strict=True):
        print(f"| {name} | {np.std(e):.4f} | {np.mean(e):+.4f} | {r:.4f} | {r / rms[0]:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
