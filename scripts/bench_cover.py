"""Benchmark and accuracy study of the cover-rate estimators and Algorithm 1.

Prints, in one run:

1. fast vs Monte Carlo expected cover rate on seeded random cases (free,
   velocity-limited, near-ground), max/mean abs error, and how many cases
   needed the oracle fallback;
2. time per call of both estimators at that accuracy and their ratio, with
   the interval-table build shown separately (it is amortised over a link);
3. the sweep of the best expected cover rates against the segment time T for
   the default limits and uncertainty (the basis of the default T and N);
4. the time per ``compute_lodws`` call with the default spec, and the implied
   time of a 150-cell library on 2 cores.

Usage: ``python scripts/bench_cover.py [--cases 120] [--samples 100000] [--quick]``
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))

from cover_cases import make_cases  # noqa: E402

import lodwlib  # noqa: E402
from lodwlib import intervals  # noqa: E402
from lodwlib.cover import batch_probability  # noqa: E402


def accuracy(n_cases: int, samples: int) -> None:
    cases = make_cases(n_cases)
    errs, fast_t, mc_t, build_t, fb = [], [], [], [], 0
    rows = []
    for c in cases:
        intervals.interval_table.cache_clear()
        t0 = time.perf_counter()
        for i in range(3):
            intervals.interval_table(c.T, c.limits.max_jerk[i], c.limits.min_acceleration[i],
                                     c.limits.max_acceleration[i], float(c.target[6 + i]))
        build_t.append(time.perf_counter() - t0)
        exact = batch_probability(c.x0[None], c.target, c.T, c.limits, c.uncertainty, True, lazy=True)[1][0]
        fb += not exact
        t0 = time.perf_counter()
        f = lodwlib.expected_cover_rate(c.x0, c.target, c.T, c.limits, c.uncertainty)
        fast_t.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        m = lodwlib.expected_cover_rate(c.x0, c.target, c.T, c.limits, c.uncertainty,
                                        method="montecarlo", samples=samples, seed=1)
        mc_t.append(time.perf_counter() - t0)
        errs.append(abs(f - m))
        rows.append((c.kind, f, m, not exact))
    errs = np.asarray(errs)
    kinds = np.array([r[0] for r in rows])
    vals = np.array([r[2] for r in rows])
    print(f"== fast vs Monte Carlo ({samples} samples), {len(cases)} cases ==")
    print(f"MC cover rates span [{vals.min():.4f}, {vals.max():.4f}]; "
          f"{np.sum(vals < 0.05)} below 0.05, {np.sum(vals > 0.95)} above 0.95")
    for k in ("free", "velocity", "ground"):
        sel = kinds == k
        nfb = sum(r[3] for r, s in zip(rows, sel, strict=True) if s)
        print(f"  {k:9s} n={sel.sum():3d}  max err {errs[sel].max():.4f}  mean err {errs[sel].mean():.4f}  "
              f"oracle fallback in {nfb}")
    print(f"  all       max abs error {errs.max():.4f} (goal <= 0.01), mean {errs.mean():.4f} (goal <= 0.003)")
    fast_free = np.asarray([t for t, r in zip(fast_t, rows, strict=True) if not r[3]])
    fast_fb = np.asarray([t for t, r in zip(fast_t, rows, strict=True) if r[3]])
    mc = np.median(mc_t)
    print("== time per call (median) ==")
    print(f"  Monte Carlo           {mc * 1e3:9.2f} ms")
    print(f"  fast, certified       {np.median(fast_free) * 1e3:9.2f} ms   ratio {mc / np.median(fast_free):7.1f}x "
          "(tables cached; goal >= 100x)")
    if fast_fb.size:
        print(f"  fast, oracle fallback {np.median(fast_fb) * 1e3:9.2f} ms   ratio {mc / np.median(fast_fb):7.1f}x")
    print(f"  interval tables (3 axes, built once per link and shared by its candidates) "
          f"{np.median(build_t) * 1e3:.1f} ms; fast incl. build: ratio "
          f"{mc / (np.median(fast_free) + np.median(build_t)):.1f}x")


def sweep_T(quick: bool) -> None:
    print("== expected cover rates of the chain vs segment time T (default limits, uncertainty) ==")
    Ts = (0.25, 0.35, 0.5, 0.7) if quick else (0.2, 0.25, 0.3, 0.35, 0.4, 0.5, 0.6, 0.7, 0.85, 1.0)
    print(f"{'T (s)':>7} {'cover[1..N]':>36} {'min':>7} {'time':>6}")
    for T in Ts:
        spec = lodwlib.ScanSpec(segment_time=T, n_waypoints=4)
        t0 = time.perf_counter()
        seq = lodwlib.compute_lodws(1.2, math.radians(70), spec)
        dt = time.perf_counter() - t0
        c = seq.cover[1:]
        print(f"{T:7.2f} {np.array2string(c, precision=3):>36} {c.min():7.3f} {dt:6.2f}")


def lodws_time(quick: bool) -> None:
    print("== compute_lodws with the default spec ==")
    heights = (0.5, 1.2, 2.0) if quick else (0.5, 0.8, 1.2, 1.6, 2.0)
    incl = (0.0, 45.0, 70.0, 90.0)
    times = []
    for h in heights:
        for d in incl:
            t0 = time.perf_counter()
            try:
                seq = lodwlib.compute_lodws(h, math.radians(d))
            except lodwlib.NoFeasibleWaypointError as exc:
                times.append(time.perf_counter() - t0)
                print(f"  height {h:4.2f} m, {d:4.0f} deg: {times[-1]:6.2f} s, invalid cell: {exc}")
                continue
            times.append(time.perf_counter() - t0)
            cov = np.array2string(seq.cover[1:], precision=3)
            print(f"  height {h:4.2f} m, {d:4.0f} deg: {times[-1]:6.2f} s, cover {cov}, "
                  f"fallbacks {seq.fallback.tolist()}")
    mean = float(np.mean(times))
    print(f"  mean {mean:.2f} s, max {max(times):.2f} s per cell; 150 cells on 2 cores ~ {150 * mean / 2 / 60:.1f} min "
          "(goal < 10 min)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=120)
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--quick", action="store_true", help="fewer cases, samples and sweep points")
    a = ap.parse_args()
    if a.quick:
        a.cases, a.samples = min(a.cases, 12), min(a.samples, 20_000)
    accuracy(a.cases, a.samples)
    sweep_T(a.quick)
    lodws_time(a.quick)


if __name__ == "__main__":
    main()
