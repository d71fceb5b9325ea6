"""Library benchmark: interpolation quality, query latency, build time and parallel efficiency.

Usage::

    python scripts/bench_library.py                 # all three, on the shipped library
    python scripts/bench_library.py --quick         # smaller sizes, no build timing
    python scripts/bench_library.py --library F.h5 --points 200 --queries 100000 --no-build

Prints, from one run on this machine:

* interpolation quality at ``--points`` random off-grid (height, inclination):
  regret = expected cover rate of the directly computed LODW[1] minus that of
  the interpolated one (both with the fast estimator of Algorithm 1), and the
  share of interpolated chains reachable segment by segment (ruckig oracle);
* query latency over ``--queries`` in-process queries (p50, p99) beside the
  time of one 3-DoF ruckig calculation measured in the same run;
* build time of the default preset with ``--jobs 1`` and ``--jobs 2`` and the
  parallel efficiency ``t1 / (2 t2)``.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time

import numpy as np

import lodwlib
from lodwlib import _parallel, _ruckig

T_GOALS = {"regret_median": 0.01, "regret_p95": 0.05, "reachable": 0.99, "p99_us": 100.0, "efficiency": 0.85}


def _direct(h: float, phi: float, spec: lodwlib.LibrarySpec) -> tuple[float, float, np.ndarray | None, str]:
    try:
        seq = lodwlib.compute_lodws(h, phi, spec.scan, limits=spec.limits, uncertainty=spec.uncertainty)
    except lodwlib.NoFeasibleWaypointError as exc:
        return h, phi, None, f"no feasible waypoint (link {exc.link})"
    return h, phi, np.array(seq.cover), ""


def interpolation_quality(lib: lodwlib.Library, n: int, seed: int, jobs: int) -> None:
    spec = lib.spec
    rng = np.random.default_rng(seed)
    g = lib.grid
    hs = rng.uniform(g["height"][0], g["height"][-1], n)
    phis = rng.uniform(g["inclination"][0], g["inclination"][-1], n)
    t0 = time.perf_counter()
    direct = list(_parallel.parallel_map(_direct, ((float(h), float(p), spec) for h, p in zip(hs, phis, strict=True)),
                                         jobs=jobs))
    t_direct = time.perf_counter() - t0
    T = lib.segment_time
    v_s = spec.canonical_velocity(None)
    regrets, reach, kinds, skipped, details = [], [], {}, [], []
    for h, phi, cover, why in direct:
        if cover is None:
            skipped.append((h, math.degrees(phi), why))
            continue
        try:
            q = lib.query([0.0, 0.0, h], v_s, phi)
        except lodwlib.NoLibraryEntryError as exc:
            skipped.append((h, math.degrees(phi), str(exc)))
            continue
        kinds[str(q.lookup)] = kinds.get(str(q.lookup), 0) + 1
        ok = all(lodwlib.reachable(q.states[k], q.states[k - 1], T, spec.limits) for k in range(1, q.states.shape[0]))
        reach.append(ok)
        c1 = lodwlib.expected_cover_rate(q.states[1], q.states[0], T, spec.limits, spec.uncertainty)
        regrets.append(cover[1] - c1)
        details.append((cover[1] - c1, h, math.degrees(phi), str(q.lookup), ok))
    r = np.asarray(regrets)
    print(f"\n## Interpolation quality: {n} random off-grid (height, inclination), seed {seed}")
    print(f"direct compute_lodws: {t_direct:.1f} s wall for {n} points ({jobs} jobs)")
    print(f"compared {r.size}; skipped {len(skipped)} (no chain directly or in the library)")
    for s in skipped:
        print(f"  skipped h={s[0]:.3f} m, phi={s[1]:.1f} deg: {s[2]}")
    print(f"lookup kinds: {kinds}")
    print(f"regret of LODW[1] expected cover rate: median {np.median(r):.4f} (goal <= {T_GOALS['regret_median']}), "
          f"p95 {np.percentile(r, 95):.4f} (goal <= {T_GOALS['regret_p95']}), max {r.max():.4f}, "
          f"min {r.min():.4f}, mean {r.mean():.4f}")
    print(f"interpolated chains reachable segment by segment: {np.mean(reach) * 100:.1f}% "
          f"({int(np.sum(reach))}/{len(reach)}; goal >= {T_GOALS['reachable'] * 100:.0f}%)")
    # the same chains at random positions and velocities (Property 2 moves them; the ground is not part of the rule)
    for label, vz_std in (("horizontal surface velocity 1-3 m/s", 0.0), ("and vertical velocity ~ N(0, 0.1) m/s", 0.1)):
        ok, total = 0, 0
        for h, phi, cover, _ in direct:
            if cover is None:
                continue
            p = np.array([rng.uniform(-1, 1), rng.uniform(-10, 10), h])
            v = np.array([rng.normal(0, 0.1), rng.uniform(1.0, 3.0), rng.normal(0, vz_std) if vz_std else 0.0])
            try:
                q = lib.query(p, v, phi)
            except lodwlib.NoLibraryEntryError:
                continue
            total += 1
            ok += all(lodwlib.reachable(q.states[k], q.states[k - 1], T, spec.limits)
                      for k in range(1, q.states.shape[0]))
        print(f"  same points, random position, {label}: {ok / total * 100:.1f}% reachable ({ok}/{total})")
    worst = sorted(details, reverse=True)[:5]
    print("worst regrets: " + "; ".join(f"{d[0]:.3f} at h={d[1]:.2f} m phi={d[2]:.1f} deg ({d[3]}, "
                                        f"reachable={d[4]})" for d in worst))


def query_latency(lib: lodwlib.Library, n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    g = lib.grid
    pos = np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-10, 10, n),
                           rng.uniform(g["height"][0], g["height"][-1], n)])
    vel = np.column_stack([rng.normal(0, 0.1, n), rng.uniform(1.0, 3.0, n), rng.normal(0, 0.1, n)])
    phi = rng.uniform(g["inclination"][0], g["inclination"][-1], n)
    args = [(pos[i], vel[i], float(phi[i])) for i in range(n)]
    for a in args[:200]:  # warm-up
        lib.query(*a)
    times = np.empty(n)
    clock = time.perf_counter_ns
    for i, a in enumerate(args):
        t = clock()
        lib.query(*a)
        times[i] = clock() - t
    times /= 1e3
    # one 3-DoF ruckig calculation on a typical chain segment
    seq = lib.query([0.0, 0.0, 1.2], [0.0, 3.0, 0.0], math.radians(70))
    rt = np.empty(2000)
    for i in range(rt.size):
        t = clock()
        _ruckig.plan(seq.states[1], seq.states[0], lib.spec.limits, lib.segment_time)
        rt[i] = clock() - t
    rt /= 1e3
    p50, p99 = np.percentile(times, [50, 99])
    r50 = np.median(rt)
    print(f"\n## Query latency ({n} queries in-process, random surfaces in the grid)")
    print(f"query: p50 {p50:.1f} us, p99 {p99:.1f} us (goal p99 <= {T_GOALS['p99_us']:.0f} us), "
          f"max {times.max():.1f} us")
    print(f"one 3-DoF ruckig calculation (same run): median {r50:.1f} us; query p50 / ruckig = {p50 / r50:.2f}")


def build_timing(jobs_list: tuple[int, ...]) -> None:
    spec = lodwlib.LibrarySpec.preset("default")
    walls = {}
    with tempfile.TemporaryDirectory() as tmp:
        for jobs in jobs_list:
            out = os.path.join(tmp, f"default-j{jobs}.h5")
            rep = lodwlib.build_library(spec, out, jobs=jobs, progress=False)
            walls[jobs] = rep.wall_seconds
            print(f"build default preset ({spec.n_cells} cells), --jobs {jobs}: {rep.wall_seconds:.1f} s wall, "
                  f"{rep.cell_seconds:.1f} s of cell time, {rep.invalid} invalid cells")
        if 1 in walls and 2 in walls:
            eff = walls[1] / (2 * walls[2])
            print(f"parallel efficiency t1 / (2 t2) = {eff:.3f} (goal >= {T_GOALS['efficiency']}); "
                  f"speed-up {walls[1] / walls[2]:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--library", default=None, help="library file (default: the shipped one)")
    ap.add_argument("--points", type=int, default=120)
    ap.add_argument("--queries", type=int, default=20000)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--no-build", action="store_true", help="skip the build timing")
    ap.add_argument("--quick", action="store_true", help="30 points, 2000 queries, no build timing")
    a = ap.parse_args()
    if a.quick:
        a.points, a.queries, a.no_build = 30, 2000, True
    lib = lodwlib.Library.open(a.library)
    print(f"# bench_library: {lib}, lodwlib {lodwlib.__version__}, {os.cpu_count()} CPUs")
    interpolation_quality(lib, a.points, a.seed, a.jobs)
    query_latency(lib, a.queries, a.seed + 1)
    if not a.no_build:
        print("\n## Build")
        build_timing((1, 2))


if __name__ == "__main__":
    main()
