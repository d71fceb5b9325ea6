"""The realistic-flight comparison of issue 12: methods on one plant, paired trials, Holm-corrected tests.

Runs the methods at the paper's conditions in the realistic world (``Scenario()``: the car's slow
speed error and bumps, the flight controller's noisy, late state, late detections and compute
delay) on the px4 plant by default, and prints one markdown table (success with its Wilson 95 %
interval and the failure reasons) and the family of paired tests, Holm-corrected
(:func:`lodwlib.sim.study.px4.run_comparison`; the reproduction study runs the same comparisons):

* OW+TR not worse than OW+AT by 3 points (one-sided paired non-inferiority, ``stats.noninferiority``);
* OW+TR against TE+AT, and the thrust-stage ablations TR vs tr-paper and at+d vs AT (exact McNemar).

Tune on seeds below 1000 (``--seed 0``), report on fresh ones (``--seed 1000000``)::

    python scripts/px4_study.py --trials 100 --seed 1000000 --jobs 2 [--wind 2] [--json FILE]
        [--offboard-mode rate] [--trajectory-family polynomial] [--config FILE.toml]

``--config`` takes a ``lodw sim --config`` file (its scenario, and the px4 plant's vehicle and PX4
parameters: a plant ablation such as a faster attitude loop); ``--wind``, ``--offboard-mode`` and
``--trajectory-family`` override its scenario.
"""

from __future__ import annotations

import argparse
import json
import sys

from lodwlib.sim import Scenario
from lodwlib.sim.simconfig import SimConfig, load_sim_config
from lodwlib.sim.study.px4 import PX4_METHODS, run_comparison
from lodwlib.sim.study.report import seed_text

METHODS = PX4_METHODS


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1_000_000)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--plant", default="px4", choices=("sagittal", "rotorpy", "px4"))
    ap.add_argument("--wind", type=float, default=None,
                    help="mean headwind (m/s) with gusts (default: the --config file's, else 0)")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--backend", default="loky", choices=("loky", "dask"))
    ap.add_argument("--scheduler", default=None)
    ap.add_argument("--json", dest="json_out", default=None)
    ap.add_argument("--offboard-mode", default=None, choices=("attitude", "rate"))
    ap.add_argument("--trajectory-family", default=None, choices=("ruckig", "polynomial"))
    ap.add_argument("--config", default=None, help="a lodw sim --config TOML file")
    args = ap.parse_args(argv)
    changes = {**({"wind": args.wind} if args.wind is not None else {}),
               **({"offboard_mode": args.offboard_mode} if args.offboard_mode else {}),
               **({"trajectory_family": args.trajectory_family} if args.trajectory_family else {})}
    cfg = load_sim_config(args.config, **changes) if args.config else SimConfig(Scenario(**changes))
    sc = cfg.scenario
    plant = cfg.px4_factory() if args.plant == "px4" else args.plant
    methods = args.methods.split(",")
    C = run_comparison(methods, sc, args.trials, args.seed, plant, jobs=args.jobs, backend=args.backend,
                       scheduler=args.scheduler)
    wall = C["wall_s"]
    extra = f", offboard {sc.offboard_mode}, {sc.trajectory_family}"
    extra += f", config {args.config}" if args.config else ""
    print(f"## {args.plant} plant, Scenario(wind={sc.wind:g}){extra}, {args.trials} paired trials, "
          f"{seed_text(args.seed)}; wall {wall:.0f} s on {args.jobs} jobs\n")
    print("| method | successes | rate | Wilson 95 % | phi_error (rad, mean +- sd) | failures |")
    print("|---|---|---|---|---|---|")
    for m in methods:
        s, phi = C["summaries"][m], C["phi_error"][m]
        lo, hi = s["ci95"]
        fails = "; ".join(f"{k}: {v}" for k, v in s["failures_by_reason"].items())
        roll = f"{phi['mean']:+.3f} +- {phi['sd']:.3f} ({phi['n']})" if phi else "-"
        print(f"| {m} | {s['successes']}/{s['trials']} | {s['success_rate']:.1%} | [{lo:.1%}, {hi:.1%}] | {roll} | "
              f"{fails} |")
    rows = C["tests"]
    if rows:
        print("\n| test | a only | b only | p | p (Holm) |")
        print("|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['a']} vs {r['b']} ({r['test']}) | {r['a_only']} | {r['b_only']} | {r['p_value']:.3g} | "
                  f"{r['p_holm']:.3g} |")
    if args.json_out:
        with open(args.json_out, "w", encoding="utf-8") as fh:
            json.dump({"plant": args.plant, "config": args.config, "seed": args.seed, "trials": args.trials,
                       "wind": sc.wind, "wall_s": wall, "summaries": C["summaries"], "tests": rows,
                       "scenario": sc.to_dict()}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
