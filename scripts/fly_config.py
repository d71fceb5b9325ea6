"""The ``lodw fly`` configuration of the controller ``lodw sim`` flies for one trial: a ``--config`` TOML and the flags.

``lodw sim`` builds its controller with :func:`lodwlib.sim.trial.make_controller` from the scenario and the
trial's plant (follow offsets, gains, the plant's measured attitude lead and rotor lag, the estimator's noise,
the planner's family, no FindTime budget).  :func:`lodwlib.sim.sitl.fly_arguments` turns that into ``lodw fly``
options (it is what ``scripts/mavlink_agreement.py`` and the end-to-end tests use); this prints them::

    lodw fly --connect udpin:127.0.0.1:14540 $(python scripts/fly_config.py --plant px4 --out fly.toml)

``--seed``/``--index`` pick the trial (its drawn hover-thrust error is the ``--hover-thrust`` given; against a
real vehicle, pass its MPC_THR_HOVER instead); ``--config`` is ``lodw sim``'s TOML.
"""

from __future__ import annotations

import argparse
import sys

from lodwlib.sim.simconfig import SimConfig, load_sim_config
from lodwlib.sim.sitl import fly_arguments


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="px4", choices=("sagittal", "rotorpy", "px4"))
    ap.add_argument("--method", default="ow+tr")
    ap.add_argument("--config", default=None, help="lodw sim's --config TOML (default: Scenario())")
    ap.add_argument("--library", default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--index", type=int, default=0)
    ap.add_argument("--out", required=True, help="the lodw fly --config TOML to write")
    args = ap.parse_args(argv)
    cfg = load_sim_config(args.config) if args.config is not None else SimConfig()
    print(" ".join(fly_arguments(cfg, args.seed, args.index, args.out, plant=args.plant, method=args.method,
                                 library=args.library)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
