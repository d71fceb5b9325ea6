"""The study in one command: realistic flight on the px4 plant (issue 12) and the paper's Section V (issue 5).

The px4 part flies the realistic world (``Scenario()``); the sagittal and RotorPy parts are the
idealised references (``Scenario.idealised()``).  The full study runs on fresh seeds (10^6, never
tuned on) in about 75 minutes on 2 cores.

Usage::

    python scripts/reproduce_paper.py                  # full study -> docs/results.{md,json}, docs/figures/
    python scripts/reproduce_paper.py --quick          # a few trials per part, minutes -> $TMPDIR/lodw-reproduce-quick
    python scripts/reproduce_paper.py --smoke --out D  # a few trials
    python scripts/reproduce_paper.py --backend dask --scheduler tcp://HOST:8786   # on a dask cluster
    python scripts/reproduce_paper.py --render-only    # rewrite results.md (and figures) from results.json

A thin command line over :mod:`lodwlib.sim.study` (``run_study``, ``draw_figures``, ``write_results``):
see that package for what the study runs.  Everything ``docs/results.md`` shows is stored in
``results.json`` first, so ``--render-only`` rewrites the text without running a trial.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from typing import Any

from lodwlib.build import BACKENDS
from lodwlib.errors import InvalidInputError
from lodwlib.sim.study import (
    StudyConfig,
    draw_figures,
    read_results,
    run_diagnostics,
    run_study,
    tables_text,
    write_results,
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER_JSON = os.path.join(ROOT, "docs", "paper-results.json")
#: Options that override a preset's size (>= 1 for trials and jobs, >= 0 otherwise: 0 skips the part).
SIZE_OPTIONS = ("trials", "map_trials", "heading_trials", "rotorpy_trials", "sensitivity_trials", "diag_trials",
                "plant_diag_trials", "rotorpy_diag_trials", "px4_trials", "px4_wind_trials", "px4_fast_trials",
                "envelope_trials", "jobs")


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="reduced sizes (a few trials per part), minutes on 2 cores")
    g.add_argument("--smoke", action="store_true", help="a few trials (CI smoke size), jobs 1")
    p.add_argument("--px4-trials", type=int,
                   help="px4 plant, paper's conditions and its ablations: trials per method (full: 100; 0 skips)")
    p.add_argument("--px4-wind-trials", type=int, help="px4 plant, 2 m/s headwind: trials per method (full: 60)")
    p.add_argument("--px4-fast-trials", type=int, help="px4 plant, 3.5 m/s into 60 deg: trials per method (full: 100)")
    p.add_argument("--envelope-trials", type=int, help="px4 plant, envelope: trials per cell (full: 8; 0 skips)")
    p.add_argument("--trials", type=int, help="paired trials per method, sagittal Tables I-II (full: 150)")
    p.add_argument("--map-trials", type=int, help="trials per map cell per method (full: 10; 0 skips the maps)")
    p.add_argument("--map-step", type=int, help="inclination step of the maps, deg (full: 10, from 30 to 90)")
    p.add_argument("--heading-trials", type=int, help="heading check: trials per heading and method (full: 30)")
    p.add_argument("--rotorpy-trials", type=int, help="RotorPy trials per method and wind (full: 25; 0 skips)")
    p.add_argument("--sensitivity-trials", type=int, help="attitude_lead=0 trials per method (full: 100; 0 skips)")
    p.add_argument("--diag-trials", type=int, help="logged diagnostic trials per method (full: 20; 0 skips)")
    p.add_argument("--plant-diag-trials", type=int, help="sagittal no-drag diagnostic trials (full: 60; 0 skips)")
    p.add_argument("--rotorpy-diag-trials", type=int, help="RotorPy diagnostic trials (full: 10; 0 skips)")
    p.add_argument("--jobs", type=int, help="worker processes (default 2; smoke 1), or LocalCluster workers (dask)")
    p.add_argument("--backend", choices=BACKENDS, default="loky",
                   help="loky: processes on this machine; dask: a dask.distributed cluster (default loky)")
    p.add_argument("--scheduler", help="dask scheduler address (default with --backend dask: one LocalCluster)")
    p.add_argument("--seed", type=int, help="study seed (trial i is paired across methods; default 1000000: "
                                            "fresh, never tuned on; below 1000: development seeds)")
    p.add_argument("--out", help="output directory (default: docs for the full study, "
                                 "$TMPDIR/lodw-reproduce-<quick|smoke> otherwise)")
    p.add_argument("--render-only", action="store_true", help="rewrite OUT/results.md from OUT/results.json")
    p.add_argument("--diagnostics-only", action="store_true",
                   help="re-run only the diagnostics against OUT/results.json (its stored outcomes), then render")
    return p.parse_args(argv)


def config_from_args(a: argparse.Namespace) -> StudyConfig:
    """The preset of ``--quick`` / ``--smoke`` (else the full study) with the size options applied."""
    changes: dict[str, Any] = {n: getattr(a, n) for n in SIZE_OPTIONS + ("seed",) if getattr(a, n) is not None}
    changes.update(backend=a.backend, scheduler=a.scheduler)
    if a.map_step is not None:
        if a.map_step < 1:
            raise SystemExit("--map-step must be >= 1")
        changes["map_inclinations"] = tuple(range(30, 91, a.map_step))
    try:
        return StudyConfig.preset("quick" if a.quick else "smoke" if a.smoke else "full", **changes)
    except InvalidInputError as exc:
        raise SystemExit(f"invalid option: {exc}") from exc


def _figures(R: dict[str, Any], out: str) -> None:
    """Draw the figures the data holds and link them (keep the stored links of figures without data)."""
    drawn = draw_figures(R, os.path.join(out, "figures"))
    R["figures"] = {**R.get("figures", {}), **{k: os.path.relpath(v, out) for k, v in drawn.items()}}


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    a = parse_args(argv)
    label = "quick" if a.quick else "smoke" if a.smoke else "full"
    out = a.out or (os.path.join(ROOT, "docs") if label == "full"
                    else os.path.join(tempfile.gettempdir(), f"lodw-reproduce-{label}"))
    os.makedirs(out, exist_ok=True)
    if a.render_only or a.diagnostics_only:
        R = read_results(out)
        if a.diagnostics_only:
            cfg = config_from_args(a)
            if cfg.seed != R["config"]["seed"]:
                raise SystemExit("--diagnostics-only needs the seed of results.json")
            keys = ("diag_trials", "plant_diag_trials", "rotorpy_diag_trials", "diag_methods")
            R["config"].update({k: v for k, v in cfg.to_dict().items() if k in keys})
            t0 = time.perf_counter()
            prev = R["wall_time_s"].get("diagnostics", 0.0)
            run_diagnostics(cfg, R)
            R["wall_time_s"]["total"] += R["wall_time_s"]["diagnostics"] - prev
            R.setdefault("notes", []).append(f"diagnostics re-run on {time.strftime('%Y-%m-%d %H:%M', time.gmtime())} "
                                             f"UTC in {time.perf_counter() - t0:.0f} s (--diagnostics-only)")
    else:
        with open(PAPER_JSON) as f:
            paper = json.load(f)
        R = run_study(config_from_args(a), paper=paper, repo=ROOT,
                      command="python scripts/reproduce_paper.py " + " ".join(sys.argv[1:] if argv is None else argv))
    _figures(R, out)
    md = write_results(R, out)
    print(tables_text(md))
    logging.getLogger("lodwlib.sim.study").info("wrote %s, %s and %s/ in %.0f s", os.path.join(out, "results.md"),
                                                os.path.join(out, "results.json"), os.path.join(out, "figures"),
                                                R["wall_time_s"].get("total", 0))
    return 0


if __name__ == "__main__":
    sys.exit(main())
