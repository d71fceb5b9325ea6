"""Success maps beyond the paper's conditions: inclination x car speed x heading (issue 12's envelope).

Every cell is ``Scenario()`` (the realistic world: the px4 plant's defaults, the sensors, the
car's speed error and bumps) with the cell's ``inclination_deg``, ``speed`` and ``heading_deg``
and nothing else changed, flown by one method on ``--trials`` paired trials (the same seeds in
every cell; :func:`lodwlib.sim.study.px4.run_envelope`, which the reproduction study also runs).
Prints one markdown table per heading (successes, Wilson 95 % interval) and, with ``--plot``, draws
the maps (:func:`lodwlib.sim.study.figures.draw_envelope`, through
:func:`lodwlib.plotting.plot_success_map`).  The cells run one after another, each on ``--jobs``
workers (loky) or on a dask cluster (``--backend dask --scheduler ADDRESS``; without a scheduler,
a LocalCluster of ``--jobs`` workers)::

    python scripts/envelope.py --trials 20 --seed 1000000 --inclinations 40,55,70,85 --speeds 1,3,5
        --headings 90 [--method ow+tr] [--plot envelope.png] [--json FILE]

Tune on seeds below 1000, report on fresh ones (``--seed 1000000``).
"""

from __future__ import annotations

import argparse
import json
import sys

from lodwlib.sim import Scenario
from lodwlib.sim.simconfig import SimConfig, load_sim_config
from lodwlib.sim.study.figures import draw_envelope
from lodwlib.sim.study.px4 import run_envelope
from lodwlib.sim.study.report import envelope_table, seed_text


def floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",") if v.strip()]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1_000_000)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--method", default="ow+tr")
    ap.add_argument("--plant", default="px4", choices=("sagittal", "rotorpy", "px4"))
    ap.add_argument("--inclinations", type=floats, default=floats("40,55,70,85"), help="deg, comma-separated")
    ap.add_argument("--speeds", type=floats, default=floats("1,3,5"), help="m/s, comma-separated")
    ap.add_argument("--headings", type=floats, default=floats("90"), help="deg, comma-separated")
    ap.add_argument("--backend", default="loky", choices=("loky", "dask"))
    ap.add_argument("--scheduler", default=None)
    ap.add_argument("--config", default=None, help="a lodw sim --config TOML file (the base scenario and plant)")
    ap.add_argument("--plot", default=None, help="write the maps to this image")
    ap.add_argument("--json", dest="json_out", default=None)
    args = ap.parse_args(argv)
    cfg = load_sim_config(args.config) if args.config else SimConfig(Scenario())
    plant = cfg.px4_factory() if args.plant == "px4" else args.plant
    env = run_envelope(args.method, cfg.scenario, args.inclinations, args.speeds, args.headings, args.trials,
                       args.seed, plant, jobs=args.jobs, backend=args.backend, scheduler=args.scheduler)
    wall = env["wall_s"]
    print(f"## {args.method.upper()} on the {args.plant} plant, {args.trials} paired trials per cell, "
          f"{seed_text(args.seed)}; wall {wall:.0f} s on {args.jobs} jobs ({args.backend})\n")
    for h, heading in enumerate(args.headings):
        print(f"### heading {heading:g} deg (successes, Wilson 95 %)\n")
        print("\n".join(envelope_table(env, h)))
        print()
    if args.plot:
        draw_envelope(env, args.plot, title=f"{args.method.upper()}, {args.plant} plant, {args.trials} trials per "
                                            f"cell, {seed_text(args.seed)}")
    if args.json_out:
        with open(args.json_out, "w", encoding="utf-8") as fh:
            json.dump({"method": args.method, "plant": args.plant, "trials": args.trials, "seed": args.seed,
                       "wall_s": wall, "cells": env["cells"]}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
