"""The ``lodw fly`` configuration of the controller ``lodw sim`` flies: a ``--config`` TOML and the flags.

``lodw sim`` builds its controller with :func:`lodwlib.sim.trial.make_controller` from the scenario and the
plant (follow offsets, gains, the plant's measured attitude lead and rotor lag, the estimator's noise, the
planner's family, no FindTime budget).  To fly the same controller through the bridge (the closing note of
issue 13: ``lodw fly`` against ``lodw sitl`` beside ``lodw sim``), give ``lodw fly`` these settings::

    python scripts/fly_config.py --plant px4 --out fly.toml
    lodw fly --connect ... --config fly.toml $(python scripts/fly_config.py --plant px4 --flags)

The ``[controller]`` table leaves out the delays (the bridge's own options); ``--flags`` prints ``--mass``,
``--method``, ``--rate``, ``--time-budget 0`` (deterministic, as ``lodw sim``), the delays the scenario's
controller is told (``--state-latency``, ``--actuation-delay``) and, for the px4 plant, ``--hover-thrust``
(the vehicle's MPC_THR_HOVER).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from lodwlib import Library
from lodwlib._toml import dumps
from lodwlib.sim.scenario import Scenario
from lodwlib.sim.simconfig import load_sim_config
from lodwlib.sim.trial import make_controller, make_plant
from lodwlib.sim.world import CarWorld


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="px4", choices=("sagittal", "rotorpy", "px4"))
    ap.add_argument("--method", default="ow+tr")
    ap.add_argument("--config", default=None, help="lodw sim's --config TOML (default: Scenario())")
    ap.add_argument("--library", default=None)
    ap.add_argument("--out", default=None, help="write the TOML here (default: print it)")
    ap.add_argument("--flags", action="store_true", help="print the lodw fly flags instead of the TOML")
    args = ap.parse_args(argv)
    cfg = load_sim_config(args.config) if args.config is not None else None
    sc = cfg.scenario if cfg is not None else Scenario()
    lib = Library.open(args.library)
    rng = np.random.default_rng([0, 0])
    world = CarWorld(sc, rng)
    plant = cfg.px4_factory()(sc, rng) if (cfg is not None and args.plant == "px4") else \
        make_plant(args.plant, rng, sc.heading, sc)
    ctrl = make_controller(args.method, sc, lib, plant, world)
    controller = {k: v for k, v in ctrl.settings.to_dict().items() if k not in ("state_latency", "actuation_delay")}
    estimator = getattr(ctrl.estimator, "settings", None)
    tables = {"controller": controller, "planner": ctrl.planner.settings.to_dict()}
    if estimator is not None:
        tables["estimator"] = estimator.to_dict()
    tables["planner"].pop("time_budget", None)  # None: --time-budget 0
    if args.flags:
        flags = ["--mass", f"{plant.mass:.9g}", "--method", ctrl.method, "--rate", f"{sc.rate:g}",
                 "--time-budget", "0", "--state-latency", f"{ctrl.settings.state_latency:.9g}",
                 "--actuation-delay", f"{ctrl.settings.actuation_delay:.9g}"]
        if args.plant == "px4":
            from lodwlib.sim.px4_plant import px4_parameters

            flags += ["--hover-thrust", f"{px4_parameters(plant.airframe, plant.px4)['MPC_THR_HOVER']:.9g}"]
        print(" ".join(flags))
        return 0
    text = dumps(tables, header=f"lodw fly --config for the controller lodw sim flies ({args.plant}, {ctrl.method})")
    if args.out is None:
        sys.stdout.write(text)
    else:
        with open(args.out, "w", encoding="utf-8") as fh:
            fh.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
