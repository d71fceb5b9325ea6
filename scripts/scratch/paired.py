"""Scratch: paired trials of several method variants on one plant, with McNemar tests.

    python scripts/scratch/paired.py PLANT N WIND METHOD[:flag=value,...] ...

e.g. ``python scripts/scratch/paired.py sagittal 300 0 te+tr te+tr:regulator_disturbance=False te+at``.
``flag=value`` are :class:`~lodwlib.sim.Scenario` fields (``True``/``False`` or numbers).  ``JOBS``
(environment, default 2) is the worker count; the monkeypatching experiments next to this file need
``JOBS=1`` (loky workers would not see the patch).  Not maintained or tested: it backs claims in
``docs/simulation.md`` and ``docs/thrust-notes.md``.
"""

from __future__ import annotations

import os
import sys
import time
from collections import Counter

from lodwlib.sim import Scenario, mcnemar, outcomes, run_trials


def _value(v: str) -> object:
    return {"True": True, "False": False}[v] if v in ("True", "False") else float(v)


def main(argv: list[str]) -> None:
    plant, n, wind = argv[0], int(argv[1]), float(argv[2])
    jobs = int(os.environ.get("JOBS", "2"))
    res = {}
    for spec in argv[3:]:
        method, _, flags = spec.partition(":")
        changes = {k: _value(v) for k, v in (item.split("=") for item in flags.split(",") if item)}
        t0 = time.time()
        r = run_trials(method, Scenario(wind=wind, **changes), trials=n, seed=0, jobs=jobs, plant=plant)
        res[spec] = outcomes(r)
        reasons = Counter(x.reason for x in r if not x.success)
        print(f"{plant} wind={wind} {spec}: {sum(res[spec])}/{n} ({time.time() - t0:.0f} s) "
              f"{dict(reasons.most_common(4))}", flush=True)
    names = list(res)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            t = mcnemar(res[a], res[b])
            print(f"  {a} vs {b}: {t['a_only']}-{t['b_only']} p={t['p_value']:.3g}")


if __name__ == "__main__":
    main(sys.argv[1:])
