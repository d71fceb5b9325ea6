"""Does the MAVLink bridge lose anything?  ``lodw fly`` against ``lodw sitl`` beside the same trials in-process.

Usage::

    python scripts/mavlink_agreement.py --runs 20 --seed 0 --plant px4 [--method ow+tr] [--first 0]
        [--drop P] [--delay S] [--out trials.json]

For each trial ``i`` of ``--first .. --first + runs - 1`` it runs ``lodw sitl --seed S --index i`` and
``lodw fly`` as two processes on the loopback (the vehicle ``udpout:127.0.0.1:PORT``, the bridge
``udpin:127.0.0.1:PORT``; lockstep), the bridge given ``lodw sim``'s controller settings for that trial
(:func:`lodwlib.sim.sitl.fly_arguments`: the controller, estimator and planner settings, the delays, and the
trial's hover-thrust estimate as ``--hover-thrust``, so the scenario's +-10 % hover-thrust error is carried by
the bridge exactly as ``lodw sim``'s px4 plant draws it), and the same trial in-process
(:func:`lodwlib.sim.run_trial`, the paper's scenario, :class:`~lodwlib.sim.simconfig.SimConfig`'s px4 plant).
It prints every trial's two outcomes, both success rates with Wilson 95 % intervals
(:func:`lodwlib.sim.wilson_interval`) and the paired discordance (exact McNemar, :func:`lodwlib.sim.mcnemar`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

from lodwlib.library import Library
from lodwlib.sim import mcnemar, run_trial, wilson_interval
from lodwlib.sim.simconfig import SimConfig
from lodwlib.sim.sitl import SitlSettings, fly_against_sitl

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--first", type=int, default=0, help="first trial index")
    ap.add_argument("--plant", choices=["px4", "rotorpy", "sagittal"], default="px4")
    ap.add_argument("--method", default="ow+tr")
    ap.add_argument("--drop", type=float, default=0.0)
    ap.add_argument("--delay", type=float, default=0.0)
    ap.add_argument("--out", default=None, help="write every trial's two outcomes to this JSON file")
    args = ap.parse_args(argv)
    cfg = SimConfig()
    lib = Library.open()
    plant = cfg.px4_factory() if args.plant == "px4" else args.plant
    link = SitlSettings(drop=args.drop, delay=args.delay)
    print(f"# python scripts/mavlink_agreement.py --runs {args.runs} --seed {args.seed} --first {args.first} "
          f"--plant {args.plant} --method {args.method} --drop {args.drop:g} --delay {args.delay:g}", flush=True)
    rows = []
    start = time.monotonic()
    env = {**os.environ, "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}  # this checkout's cli
    with tempfile.TemporaryDirectory() as folder:
        for index in range(args.first, args.first + args.runs):
            ref = run_trial(args.method, cfg.scenario, args.seed, index, lib, plant=plant)
            pair = fly_against_sitl(cfg, args.seed, index, folder, plant=args.plant, method=args.method,
                                    settings=link, env=env, command=(sys.executable, "-m", "cli"))
            out, code = pair.vehicle, pair.fly_exit
            last = pair.fly_stderr.strip().splitlines()[-1] if pair.fly_stderr.strip() else ""
            rows.append({"index": index, "sim": {"success": ref.success, "reason": ref.reason, "impact": ref.impact},
                         "mavlink": out, "fly_exit": code, "fly_last_line": last})
            print(f"trial {index:3d}: lodw sim {'success' if ref.success else ref.reason:<40} "
                  f"lodw fly+sitl {out['reason']:<40} (fly exit {code}, missed {out['missed']})", flush=True)
    sim = [r["sim"]["success"] for r in rows]
    mav = [bool(r["mavlink"]["success"]) for r in rows]
    n = len(rows)
    for name, xs in (("lodw fly + lodw sitl", mav), ("lodw sim (in-process)", sim)):
        lo, hi = wilson_interval(sum(xs), n)
        print(f"{name:<22} {sum(xs):3d}/{n} = {sum(xs) / n:.2f}  Wilson 95% [{lo:.2f}, {hi:.2f}]")
    test = mcnemar(mav, sim)
    print(f"paired: {test['a_only']} trials perched only over MAVLink, {test['b_only']} only in lodw sim "
          f"({n - test['a_only'] - test['b_only']} agree); exact McNemar p = {test['p_value']:.3f}")
    print(f"# {time.monotonic() - start:.0f} s")
    if args.out is not None:
        with open(args.out, "w") as f:
            json.dump({"seed": args.seed, "plant": args.plant, "method": args.method, "drop": args.drop,
                       "delay": args.delay, "trials": rows}, f, indent=1)


if __name__ == "__main__":
    main()
