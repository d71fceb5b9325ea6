"""How wrong the surface prediction is when the attitude stage starts, and which part of it the estimator owns.

The attitude stage (the last ``T_eps`` of the approach) flies a frozen plan whose end is the perching
state at the surface *predicted* at the stage's entry for the plan's end time ``T_F``.  This script
runs trials (the realistic world, the px4 plant by default) with a recorder around the method's
controller and, at the entry cycle of each trial, splits the error of that prediction of the
contact point at ``T_F`` into three parts, each along the surface normal ``n`` (late/early) and
the tangent ``Y_s`` (high/low), in metres::

    total = (p_hat - p) + (v_hat - v) H + (p + v H - p(T_F))
            position      velocity x H     the car's own deviation from constant velocity

with ``p_hat, v_hat`` the estimator's state at the world's time of the entry cycle, ``p, v`` the
car's true position and predictable velocity (the frame-to-frame jitter left out) then, ``H``
the horizon to ``T_F`` and ``p(T_F)`` the true contact point (extrapolated with the last
predictable velocity when the trial ended before ``T_F``).  The last part is what a perfect
estimator (the ``oracle``) still gets wrong; the first two are the estimator's.  Positive along
``n``: the surface is further than predicted (a late contact).  Prints the standard deviation and
mean of each part over all trials and the mean magnitude over the failures::

    python scripts/prediction_error.py --trials 48 --seed 0 [--method ow+tr] [--config FILE.toml] [--json F]

Which of the estimate's errors cost trials: ``--truth before`` tells the controller the car's true
state (the oracle's :class:`~lodwlib.sim.world.TruthEstimator`) until the attitude stage and its
Kalman filter's estimate in it, ``--truth during`` the reverse (detections always reach the filter);
the success count then says how much the prediction at the stage's entry decides, against what the
stage could still correct with later detections.  With ``--truth`` the table is not the error of the
prediction the entry plan used: it is the error of what the controller is told at the entry cycle,
already in the stage (``before``: the filter's, which that plan did not use; ``during``: the true
state's, so its position and velocity parts vanish).

How accurate an estimate must be: ``--scale K`` tells the controller, throughout, the car's true state
plus ``K`` times its filter's error (the same errors, ``K`` times as large: 0 is the oracle, 1 the
filter; :class:`ScaledEstimator`); the success count against ``K`` says how much better than the
filter an estimator would have to be for a given rate.

Tune on seeds below 1000, report on fresh ones (``--seed 1000000``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from lodwlib import _parallel
from lodwlib.controller import Stage
from lodwlib.planner import SurfacePrediction
from lodwlib.sim import Scenario, cached_library, make_controller, run_trial
from lodwlib.sim.simconfig import SimConfig, load_sim_config
from lodwlib.sim.study.report import seed_text
from lodwlib.sim.trial import make_estimator
from lodwlib.sim.world import TruthEstimator

#: The parts of the error, in the order printed.
PARTS = ("position", "velocity x H", "car vs constant velocity", "total")


class Recorder:
    """The method's controller, unchanged, with the entry cycle's prediction and the car's true path recorded."""

    def __init__(self, inner: Any, world: Any) -> None:
        self.inner, self.world = inner, world
        self.entry: dict[str, Any] | None = None
        self.path: list[tuple[float, np.ndarray, np.ndarray]] = []  # (world time, position, predictable velocity)

    @property
    def estimator(self) -> Any:
        return self.inner.estimator

    def engage(self, t: float) -> None:
        self.inner.engage(t)

    def update(self, t: float, *args: Any, **kwargs: Any) -> Any:
        sp = self.inner.update(t, *args, **kwargs)
        w = self.world
        self.path.append((w.time, w.position.copy(), w.predictable_velocity.copy()))
        if self.entry is None and sp.stage == Stage.ATTITUDE and sp.plan is not None and sp.plan.trajectory is not None:
            p_hat, v_hat = self.inner.estimator.predict(w.time).state_at(w.time)
            self.entry = {"path_index": len(self.path) - 1, "end_time": sp.plan.trajectory.end_time, "p_hat": p_hat,
                          "v_hat": v_hat, "normal": w.normal.copy(), "tangent": w.tangent.copy()}
        return sp


#: ``--truth``: when the controller is told the car's true state instead of its filter's estimate.
TRUTH = ("before", "during")


class SwitchedEstimator:
    """The method's estimator, with the car's true state in its place before the attitude stage
    (``when="before"``) or in it (``"during"``), its health too; every detection still reaches the estimator.

    ``stage()`` is the controller's stage (the controller is made after its estimator)."""

    def __init__(self, estimator: Any, truth: TruthEstimator, when: str, stage: Callable[[], Stage]) -> None:
        self.estimator, self.truth, self.when, self.stage = estimator, truth, when, stage

    def _source(self) -> Any:
        during = self.stage() in (Stage.ATTITUDE, Stage.DONE)
        return self.truth if during == (self.when == "during") else self.estimator

    def update(self, detection: Any) -> bool:
        return bool(self.estimator.update(detection))

    def healthy(self, t: float) -> bool:
        return bool(self._source().healthy(t))

    def predict(self, t: float) -> Any:
        return self._source().predict(t)


class ScaledEstimator:
    """The car's true state plus ``scale`` times the method's estimator's error: what an estimator with the same
    errors, ``scale`` times as large, would tell the controller (``scale = 0``: the oracle; 1: the filter).

    Position, velocity and yaw rate are ``truth + scale (filter - truth)`` at the asked time, the normal the
    same blend renormalised; healthy when the filter is.  Every detection reaches the filter."""

    def __init__(self, estimator: Any, truth: TruthEstimator, scale: float) -> None:
        self.estimator, self.truth, self.scale = estimator, truth, scale

    def update(self, detection: Any) -> bool:
        return bool(self.estimator.update(detection))

    def healthy(self, t: float) -> bool:
        return bool(self.estimator.healthy(t))

    def predict(self, t: float) -> SurfacePrediction:
        est, true, k = self.estimator.predict(t), self.truth.predict(t), self.scale
        if not np.all(np.isfinite(est.position)):
            return est  # nothing known yet: the filter's own answer (the planner holds)
        n = true.normal + k * (est.normal - true.normal)
        return SurfacePrediction(t, true.position + k * (est.position - true.position),
                                 true.velocity + k * (est.velocity - true.velocity), normal=n / np.linalg.norm(n),
                                 yaw_rate=true.yaw_rate + k * (est.yaw_rate - true.yaw_rate))


def truth_at(path: list[tuple[float, np.ndarray, np.ndarray]], t: float) -> np.ndarray:
    """The car's true position (m) at ``t``: interpolated on the recorded path, extrapolated past its end."""
    times = np.array([r[0] for r in path])
    if t >= times[-1]:
        return path[-1][1] + path[-1][2] * (t - times[-1])
    pos = np.array([r[1] for r in path])
    return np.array([np.interp(t, times, pos[:, a]) for a in range(3)])


def one_trial(method: str, scenario: Scenario, seed: int, index: int, plant: Any,
              truth: str | None = None, scale: float | None = None) -> dict[str, Any]:
    box: dict[str, Any] = {}

    def factory(sc: Scenario, library: Any, quad: Any, world: Any) -> Recorder:
        estimator = None
        if truth is not None:
            estimator = SwitchedEstimator(make_estimator(method, sc, world), TruthEstimator(world), truth,
                                          lambda: box["c"].stage)
        elif scale is not None:
            estimator = ScaledEstimator(make_estimator(method, sc, world), TruthEstimator(world), scale)
        box["c"] = make_controller(method, sc, library, quad, world, estimator=estimator)
        box["r"] = Recorder(box["c"], world)
        return box["r"]

    res = run_trial(method, scenario, seed, index, cached_library(None), plant=plant, controller=factory)
    rec = box["r"]
    out: dict[str, Any] = {"index": index, "success": res.success, "reason": res.reason}
    e = rec.entry
    if e is None:
        return out
    world_time, p, v = rec.path[e["path_index"]]
    H = e["end_time"] - world_time
    parts = (e["p_hat"] - p, (e["v_hat"] - v) * H, p + v * H - truth_at(rec.path, e["end_time"]))
    vectors = (*parts, sum(parts))
    out["horizon"] = H
    out["normal"] = [float(x @ e["normal"]) for x in vectors]
    out["tangent"] = [float(x @ e["tangent"]) for x in vectors]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=48)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--method", default="ow+tr")
    ap.add_argument("--plant", default="px4", choices=("sagittal", "rotorpy", "px4"))
    ap.add_argument("--config", default=None, help="a lodw sim --config TOML file (scenario and plant)")
    ap.add_argument("--backend", default="loky", choices=_parallel.BACKENDS)
    ap.add_argument("--scheduler", default=None)
    ap.add_argument("--truth", default=None, choices=TRUTH,
                    help="the car's true state before the attitude stage or during it (a diagnostic)")
    ap.add_argument("--scale", type=float, default=None,
                    help="the car's true state plus SCALE times the filter's error, throughout (a diagnostic)")
    ap.add_argument("--json", dest="json_out", default=None)
    args = ap.parse_args(argv)
    if args.scale is not None and (args.truth is not None or not 0.0 <= args.scale <= 10.0):
        ap.error("--scale takes a number in [0, 10] and excludes --truth")
    cfg = load_sim_config(args.config) if args.config else SimConfig(Scenario())
    plant = cfg.px4_factory() if args.plant == "px4" else args.plant
    t0 = time.perf_counter()
    tasks = [(args.method, cfg.scenario, args.seed, i, plant, args.truth, args.scale) for i in range(args.trials)]
    rows = sorted(_parallel.parallel_map(one_trial, tasks, jobs=args.jobs, backend=args.backend,
                                         scheduler=args.scheduler), key=lambda r: r["index"])
    wall = time.perf_counter() - t0
    got = [r for r in rows if "normal" in r]
    told = f", the car's true state {args.truth} the attitude stage" if args.truth else (
        f", told the car's true state plus {args.scale:g} x the filter's error" if args.scale is not None else "")
    print(f"## {args.method}{told}, {args.plant} plant, {args.trials} trials, {seed_text(args.seed)}; "
          f"{sum(r['success'] for r in rows)} succeeded, {len(got)} reached the attitude stage, "
          f"{sum(r['success'] for r in got)} of them succeeded; "
          f"mean horizon {np.mean([r['horizon'] for r in got]):.3f} s; wall {wall:.0f} s\n")
    print("| part | along | std (m) | mean (m) | mean magnitude, failures (m) |")
    print("|---|---|---|---|---|")
    fail = np.array([not r["success"] for r in got])
    for axis in ("normal", "tangent"):
        A = np.array([r[axis] for r in got])
        for j, name in enumerate(PARTS):
            mag = f"{np.abs(A[fail, j]).mean():.3f}" if fail.any() else "-"
            print(f"| {name} | {axis} | {A[:, j].std():.3f} | {A[:, j].mean():+.3f} | {mag} |")
    if args.json_out:
        with open(args.json_out, "w", encoding="utf-8") as fh:
            json.dump({"method": args.method, "truth": args.truth, "scale": args.scale, "seed": args.seed,
                       "trials": args.trials, "config": args.config,
                       "parts": PARTS, "rows": rows, "wall_s": wall}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
