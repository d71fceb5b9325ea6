"""The realistic-flight comparison of issue 12: methods on one plant, paired trials, Holm-corrected tests.

Runs the methods at the paper's conditions in the realistic world (``Scenario()``: the car's slow
speed error and bumps, the flight controller's noisy, late state, late detections and compute
delay) on the px4 plant by default, and prints one markdown table (success with its Wilson 95 %
interval and the failure reasons) and the family of paired tests, Holm-corrected:

* OW+TR not worse than OW+AT by 3 points (one-sided paired non-inferiority, ``stats.noninferiority``);
* OW+TR against TE+AT, and the thrust-stage ablations TR vs tr-paper and at+d vs AT (exact McNemar).

Tune on seeds below 1000 (``--seed 0``), report on fresh ones (``--seed 1000000``)::

    python scripts/px4_study.py --trials 100 --seed 1000000 --jobs 2 [--wind 2] [--json FILE]
        [--offboard-mode rate] [--config FILE.toml]

``--config`` takes a ``lodw sim --config`` file (its scenario, and the px4 plant's vehicle and PX4
parameters: a plant ablation such as a faster attitude loop); ``--wind`` and ``--offboard-mode``
override its scenario.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from lodwlib.sim import Scenario, outcomes, run_trials, summarize
from lodwlib.sim.simconfig import SimConfig, load_sim_config
from lodwlib.sim.stats import holm, mcnemar, noninferiority

METHODS = ("ow+tr", "ow+at", "te+at", "ow+tr-paper", "ow+at+d")
#: (a, b, kind): the family of tests, in the order printed.
TESTS = (("ow+tr", "ow+at", "non-inferiority, margin 3 points"), ("ow+tr", "te+at", "McNemar"),
         ("ow+tr", "ow+tr-paper", "McNemar"), ("ow+at+d", "ow+at", "McNemar"))
MARGIN = 0.03


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1_000_000)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--plant", default="px4", choices=("sagittal", "rotorpy", "px4"))
    ap.add_argument("--wind", type=float, default=0.0, help="mean headwind (m/s) with gusts")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--backend", default="loky", choices=("loky", "dask"))
    ap.add_argument("--scheduler", default=None)
    ap.add_argument("--json", dest="json_out", default=None)
    ap.add_argument("--offboard-mode", default=None, choices=("attitude", "rate"))
    ap.add_argument("--config", default=None, help="a lodw sim --config TOML file")
    args = ap.parse_args(argv)
    changes = {"wind": args.wind, **({"offboard_mode": args.offboard_mode} if args.offboard_mode else {})}
    cfg = load_sim_config(args.config, **changes) if args.config else SimConfig(Scenario(**changes))
    sc = cfg.scenario
    plant = cfg.px4_factory() if args.plant == "px4" else args.plant
    methods = args.methods.split(",")
    t0 = time.perf_counter()
    results = {m: run_trials(m, sc, trials=args.trials, seed=args.seed, jobs=args.jobs, plant=plant,
                             backend=args.backend, scheduler=args.scheduler) for m in methods}
    wall = time.perf_counter() - t0
    kind = "development" if args.seed < 1000 else "fresh (reported)"
    extra = f", offboard {sc.offboard_mode}" + (f", config {args.config}" if args.config else "")
    print(f"## {args.plant} plant, Scenario(wind={args.wind:g}){extra}, {args.trials} paired trials, seed {args.seed} "
          f"({kind}); wall {wall:.0f} s on {args.jobs} jobs\n")
    print("| method | successes | rate | Wilson 95 % | failures |")
    print("|---|---|---|---|---|")
    summaries = {}
    for m in methods:
        s = summarize(results[m])
        summaries[m] = s
        lo, hi = s["ci95"]
        fails = "; ".join(f"{k}: {v}" for k, v in s["failures_by_reason"].items())
        print(f"| {m} | {s['successes']}/{s['trials']} | {s['success_rate']:.1%} | [{lo:.1%}, {hi:.1%}] | {fails} |")
    rows = []
    for a, b, what in TESTS:
        if a not in results or b not in results:
            continue
        oa, ob = outcomes(results[a]), outcomes(results[b])
        r = noninferiority(oa, ob, MARGIN) if what.startswith("non") else mcnemar(oa, ob)
        rows.append({"a": a, "b": b, "test": what, **r})
    for row, adj in zip(rows, holm([r["p_value"] for r in rows]), strict=True):
        row["p_holm"] = adj
    if rows:
        print("\n| test | a only | b only | p | p (Holm) |")
        print("|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['a']} vs {r['b']} ({r['test']}) | {r['a_only']} | {r['b_only']} | {r['p_value']:.3g} | "
                  f"{r['p_holm']:.3g} |")
    if args.json_out:
        with open(args.json_out, "w", encoding="utf-8") as fh:
            json.dump({"plant": args.plant, "config": args.config, "seed": args.seed, "trials": args.trials,
                       "wind": args.wind, "wall_s": wall, "summaries": summaries, "tests": rows,
                       "scenario": sc.to_dict()}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
