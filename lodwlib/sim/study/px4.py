"""Paired comparisons of methods on one scenario and plant, and success maps (issue 12's realistic flight).

The reusable parts of the px4 comparisons: :func:`run_comparison` runs a set of methods on one
scenario and plant (paired trials through :func:`lodwlib.sim.run_trials`) and returns their
summaries, outcomes and the Holm-corrected family of paired tests (:func:`holm_family`);
:func:`run_envelope` runs one method on every cell of an inclination x car speed x heading grid.
``scripts/px4_study.py``, ``scripts/envelope.py`` and the study's px4 part
(:func:`lodwlib.sim.study.runner.run_px4`) call them.  Every dictionary returned is
JSON-serialisable.  Progress goes to the ``lodwlib.sim.study`` logger (INFO).
"""

from __future__ import annotations

import logging
import statistics
import time
from collections.abc import Mapping, Sequence
from typing import Any

from ...errors import InvalidInputError
from .. import Scenario, TrialResult, outcomes, run_trials, summarize
from ..stats import holm, mcnemar, noninferiority

__all__ = [
    "DEVELOPMENT_SEEDS",
    "FRESH_SEED",
    "MARGIN",
    "PX4_METHODS",
    "PX4_TESTS",
    "TEST_KINDS",
    "envelope_counts",
    "holm_across",
    "holm_family",
    "phi_error_stats",
    "run_comparison",
    "run_envelope",
    "run_methods",
    "seed_kind",
    "thrust_never_hurts",
]

logger = logging.getLogger("lodwlib.sim.study")

#: The methods of the px4 comparison (``scripts/px4_study.py``'s default), in the order shown.
PX4_METHODS = ("ow+tr", "ow+at", "te+at", "ow+tr-paper", "ow+at+d")
#: Non-inferiority margin of OW+TR against OW+AT (fraction of trials: 3 points).
MARGIN = 0.03
#: The kinds of paired test of :func:`holm_family`.
TEST_KINDS = ("noninferiority", "mcnemar")
#: The family of paired tests (a, b, kind), in the order shown; a test runs when both methods ran.
PX4_TESTS: tuple[tuple[str, str, str], ...] = (
    ("ow+tr", "ow+at", "noninferiority"), ("ow+tr", "te+at", "mcnemar"),
    ("ow+tr", "ow+tr-paper", "mcnemar"), ("ow+at+d", "ow+at", "mcnemar"))
#: All tuning was done on seeds below this (``seed < DEVELOPMENT_SEEDS``: development seeds).
DEVELOPMENT_SEEDS = 1000
#: The first seed never tuned on (``seed >= FRESH_SEED``: fresh seeds).
FRESH_SEED = 1_000_000


def seed_kind(seed: int) -> str:
    """``"fresh"`` (``seed >= 10^6``, never tuned on), ``"development"`` (``seed < 1000``, tuned on) or ``"other"``."""
    return "fresh" if seed >= FRESH_SEED else "development" if seed < DEVELOPMENT_SEEDS else "other"


def run_methods(methods: Sequence[str], scenario: Scenario, trials: int, seed: int = 0, jobs: int = 1,
                plant: Any = "sagittal", tag: str = "", *, backend: str = "loky",
                scheduler: str | None = None) -> dict[str, list[TrialResult]]:
    """``trials`` paired trials of every method (one :func:`~lodwlib.sim.run_trials` each), logged with timing.

    ``plant`` is a plant name or factory; ``jobs``, ``backend`` and ``scheduler`` are
    :func:`~lodwlib.sim.run_trials`'s.
    """
    res = {}
    for m in methods:
        t0 = time.perf_counter()
        res[m] = run_trials(m, scenario, trials=trials, seed=seed, jobs=jobs, plant=plant, backend=backend,
                            scheduler=scheduler)
        logger.info("  [%s] %-7s %d/%d in %.0f s", tag or plant, m, sum(outcomes(res[m])), trials,
                    time.perf_counter() - t0)
    return res


def phi_error_stats(results: Sequence[TrialResult]) -> dict[str, Any] | None:
    """Mean and population std (rad) of the roll error at the plane over the trials that reached it, and their count."""
    phi = [r.impact["phi_error"] for r in results if r.impact]
    if not phi:
        return None
    return {"mean": statistics.fmean(phi), "sd": statistics.pstdev(phi), "n": len(phi)}


def holm_family(outs: Mapping[str, Sequence[bool]], tests: Sequence[tuple[str, str, str]] = PX4_TESTS,
                margin: float = MARGIN) -> list[dict[str, Any]]:
    """The paired tests of ``tests`` whose two methods are in ``outs``, Holm-corrected as one family.

    Parameters
    ----------
    outs : dict
        Method -> paired outcomes (trial ``i`` shares its seed across methods).
    tests : sequence of (a, b, kind)
        ``kind`` ``"noninferiority"`` (one-sided: ``a`` not worse than ``b`` by ``margin``,
        :func:`~lodwlib.sim.stats.noninferiority`) or ``"mcnemar"`` (two-sided exact).
    margin : float
        Non-inferiority margin (fraction).

    Returns
    -------
    list of dict
        Per test: ``a``, ``b``, ``kind``, ``test`` (its label), the test's fields (``a_only``,
        ``b_only``, ``p_value``, ...) and ``p_holm`` (Holm over the tests returned).
    """
    rows = []
    for a, b, kind in tests:
        if kind not in TEST_KINDS:
            raise InvalidInputError(f"test kind must be one of {list(TEST_KINDS)}, got {kind!r}")
        if a not in outs or b not in outs:
            continue
        if kind == "noninferiority":
            r, label = noninferiority(outs[a], outs[b], margin), f"non-inferiority, margin {100 * margin:g} points"
        else:
            r, label = mcnemar(outs[a], outs[b]), "McNemar"
        rows.append({"a": a, "b": b, "kind": kind, "test": label, **r})
    for row, adj in zip(rows, holm([r["p_value"] for r in rows]), strict=True):
        row["p_holm"] = adj
    return rows


def holm_across(blocks: Mapping[str, Mapping[str, Any]]) -> dict[str, list[float]]:
    """Holm over the tests of every block as one family (the report's px4 tests, not one configuration's).

    Parameters
    ----------
    blocks : dict
        Block key -> a block with ``tests`` (:func:`holm_family`'s rows, each with ``p_value``).

    Returns
    -------
    dict
        Block key -> the Holm-adjusted p of its tests over all blocks' tests, in the order of its ``tests``.
    """
    where = [(key, row["p_value"]) for key, b in blocks.items() for row in b["tests"]]
    out: dict[str, list[float]] = {key: [] for key in blocks}
    for (key, _), adj in zip(where, holm([p for _, p in where]), strict=True):
        out[key].append(adj)
    return out


def thrust_never_hurts(outs: Mapping[str, Sequence[bool]], tr: str = "ow+tr",
                       at: str = "ow+at") -> dict[str, Any] | None:
    """Is TR significantly worse than AT?  One-sided exact McNemar (H1: ``tr``'s rate below ``at``'s).

    Returns ``{"a", "b", "a_only", "b_only", "p_value"}`` (``a_only``: trials only TR perched), or
    None when either method is missing.
    """
    if tr not in outs or at not in outs:
        return None
    return {"a": tr, "b": at, **mcnemar(outs[tr], outs[at], alternative="less")}


def run_comparison(methods: Sequence[str], scenario: Scenario, trials: int, seed: int, plant: Any = "px4", *,
                   jobs: int = 1, backend: str = "loky", scheduler: str | None = None,
                   tests: Sequence[tuple[str, str, str]] = PX4_TESTS, margin: float = MARGIN,
                   tag: str = "") -> dict[str, Any]:
    """Paired trials of ``methods`` on one scenario and plant, their summaries and the test family.

    Parameters
    ----------
    methods : sequence of str
    scenario : Scenario
    trials, seed : int
    plant : str or plant factory
        As :func:`~lodwlib.sim.run_trials` takes it (e.g. ``SimConfig(...).px4_factory()``).
    jobs, backend, scheduler
        Where the trials run (:func:`~lodwlib.sim.run_trials`).
    tests, margin
        The family (:func:`holm_family`).
    tag : str
        Label of the log lines.

    Returns
    -------
    dict
        ``methods``, ``trials``, ``seed``, ``scenario`` (its dict), ``summaries``
        (:func:`~lodwlib.sim.summarize` per method), ``phi_error`` (:func:`phi_error_stats` per
        method), ``outcomes`` (per method, by trial index), ``tests`` (:func:`holm_family`) and
        ``wall_s``.
    """
    t0 = time.perf_counter()
    res = run_methods(methods, scenario, trials, seed, jobs, plant, tag, backend=backend, scheduler=scheduler)
    outs = {m: outcomes(r) for m, r in res.items()}
    return {"methods": list(methods), "trials": trials, "seed": seed, "scenario": scenario.to_dict(),
            "summaries": {m: summarize(r) for m, r in res.items()},
            "phi_error": {m: phi_error_stats(r) for m, r in res.items()}, "outcomes": outs,
            "tests": holm_family(outs, tests, margin), "wall_s": time.perf_counter() - t0}


def run_envelope(method: str, scenario: Scenario, inclinations: Sequence[float], speeds: Sequence[float],
                 headings: Sequence[float], trials: int, seed: int, plant: Any = "px4", *, jobs: int = 1,
                 backend: str = "loky", scheduler: str | None = None) -> dict[str, Any]:
    """Success of one method on every cell of an inclination x car speed x heading grid.

    Every cell is ``scenario.replace(inclination_deg=, speed=, heading_deg=)`` and nothing else
    changed, flown on ``trials`` paired trials (the same seeds in every cell); the cells run one after
    another, each on ``jobs`` workers.

    Parameters
    ----------
    method : str
    scenario : Scenario
        The base of every cell.
    inclinations, speeds, headings : sequence of float
        The axes (deg, m/s, deg).
    trials, seed : int
    plant : str or plant factory
    jobs, backend, scheduler
        Where the trials run (:func:`~lodwlib.sim.run_trials`).

    Returns
    -------
    dict
        ``method``, ``trials``, ``seed``, ``inclinations``, ``speeds``, ``headings``, ``cells``
        (heading-major, then inclination, then speed: ``heading_deg``, ``inclination_deg``,
        ``speed``, ``index`` (its grid index ``[h, i, s]``) and the cell's
        :func:`~lodwlib.sim.summarize`) and ``wall_s``.
    """
    t0 = time.perf_counter()
    cells = []
    for h, heading in enumerate(headings):
        for i, incl in enumerate(inclinations):
            for s, speed in enumerate(speeds):
                sc = scenario.replace(inclination_deg=float(incl), speed=float(speed), heading_deg=float(heading))
                res = run_trials(method, sc, trials=trials, seed=seed, jobs=jobs, plant=plant, backend=backend,
                                 scheduler=scheduler)
                summary = summarize(res)
                cells.append({"heading_deg": heading, "inclination_deg": incl, "speed": speed, "index": [h, i, s],
                              **summary})
                logger.info("  [envelope] %s %g deg, %g m/s, heading %g: %d/%d", method, incl, speed, heading,
                            summary["successes"], summary["trials"])
    return {"method": method, "trials": trials, "seed": seed, "inclinations": list(inclinations),
            "speeds": list(speeds), "headings": list(headings), "cells": cells, "wall_s": time.perf_counter() - t0}


def envelope_counts(env: Mapping[str, Any]) -> list[list[list[list[int]]]]:
    """``(successes, trials)`` per cell of :func:`run_envelope`'s result, shaped (headings, inclinations, speeds, 2)."""
    counts = [[[[0, 0] for _ in env["speeds"]] for _ in env["inclinations"]] for _ in env["headings"]]
    for c in env["cells"]:
        h, i, s = c["index"]
        counts[h][i][s] = [c["successes"], c["trials"]]
    return counts
