"""Import-time benchmark of the runtime side of lodwlib.

Measures, each in a fresh interpreter (median of ``--runs`` runs, interleaved):

* the baseline: ``import numpy, scipy.special, scipy.optimize, scipy.linalg, h5py, ruckig``
  (the third-party modules the runtime legitimately needs);
* the runtime: ``import lodwlib; lodwlib.Planner(); lodwlib.PerchingController(1.0)`` (the
  planner and the controller with the shipped library).

Each time is taken inside the child with ``time.perf_counter`` around the statement, so the
interpreter start-up itself is excluded. Prints both medians, their difference and ratio, and
the modules of :data:`FORBIDDEN` that the runtime statement left in ``sys.modules`` (the build
and simulation side: they must not be imported by a controller). The budget the runtime is
held to is ``baseline + 0.2 s``; the script says whether it is met but does not fail on it.

Usage: ``python scripts/bench_import.py [--runs 7]``
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys

#: Top-level modules the runtime (``import lodwlib; lodwlib.Planner()``) must not import.
FORBIDDEN = ("joblib", "tqdm", "dask", "distributed", "click", "matplotlib", "rotorpy", "scipy.stats")

#: Allowed import time of the runtime above the baseline (s).
BUDGET_S = 0.2

BASELINE = "import numpy, scipy.special, scipy.optimize, scipy.linalg, h5py, ruckig"
RUNTIME = "import lodwlib; lodwlib.Planner(); lodwlib.PerchingController(1.0)"

_CHILD = """
import json, sys, time
t0 = time.perf_counter()
exec({stmt!r})
dt = time.perf_counter() - t0
forbidden = [m for m in {forbidden!r} if m in sys.modules]
print(json.dumps({{"dt": dt, "forbidden": forbidden}}))
"""


def run_child(stmt: str) -> tuple[float, list[str]]:
    """Run ``stmt`` in a fresh interpreter; return its time (s) and the forbidden modules it loaded."""
    code = _CHILD.format(stmt=stmt, forbidden=FORBIDDEN)
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    res = json.loads(out.strip().splitlines()[-1])
    return float(res["dt"]), list(res["forbidden"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7, help="runs of each statement (>= 5; median reported)")
    args = ap.parse_args(argv)
    runs = max(5, args.runs)
    base, rt, found = [], [], set()
    run_child(BASELINE)  # warm the file-system cache once, not counted
    run_child(RUNTIME)
    for _ in range(runs):
        base.append(run_child(BASELINE)[0])
        dt, forb = run_child(RUNTIME)
        rt.append(dt)
        found.update(forb)
    b, r = statistics.median(base), statistics.median(rt)
    print(f"baseline  ({BASELINE}): {b:.3f} s (median of {runs})")
    print(f"runtime   ({RUNTIME}): {r:.3f} s (median of {runs})")
    print(f"difference: {r - b:+.3f} s (budget {BUDGET_S:.3f} s: {'met' if r - b <= BUDGET_S else 'NOT met'})")
    print(f"ratio: {r / b:.2f}")
    print(f"forbidden modules loaded: {', '.join(sorted(found)) if found else 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
