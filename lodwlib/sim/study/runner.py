"""The reproduction study's trial sets, run through :mod:`lodwlib.sim`; every function returns plain data.

The study calls the simulation only through :func:`lodwlib.sim.run_trials` (and the public
statistics of :mod:`lodwlib.sim`), except for :func:`logged_trial`, the one place that runs a trial
with a :class:`~lodwlib.sim.TrialLog` (for the ocpcomp figure and the logged diagnostics).  Trial
``i`` has the same car, noise and wind for every method and every variant of the scenario, so every
comparison is paired.  The dictionaries returned here are JSON-serialisable (lists, floats, ints,
strings, bools); :func:`run_study` collects them in the layout of ``docs/results.json``.

Progress goes to the ``lodwlib.sim.study`` logger (INFO), never to stdout.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import importlib.metadata
import itertools
import logging
import math
import os
import platform
import subprocess
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.stats import chi2

from ..._parallel import check_options, local_cluster, parallel_map
from ...constants import GRAVITY
from ...controller import Stage
from ...dynamics import surface_frame
from ...errors import InvalidInputError
from ...library import Library
from .. import (
    METHODS,
    SUCCESS_BOX,
    SagittalParams,
    SagittalPlant,
    Scenario,
    TrialLog,
    TrialResult,
    mcnemar,
    outcomes,
    run_trial,
    run_trials,
    summarize,
    wilson_interval,
)
from ..simconfig import SimConfig
from .px4 import FRESH_SEED, run_comparison, run_envelope, run_methods, thrust_never_hurts

__all__ = [
    "ABLATIONS",
    "ATTITUDE_STATUS",
    "DURATION_BIN",
    "FIGURE_DIGITS",
    "HEADINGS",
    "MAP_METHODS",
    "OCP_WINDOW",
    "PAIRS",
    "PLANT_VARIANTS",
    "PRESETS",
    "PX4_BLOCKS",
    "StudyConfig",
    "TABLE_METHODS",
    "cochran_q",
    "contact_kinematics",
    "diag_logged_trial",
    "full_summary",
    "heading_check",
    "impact_stats",
    "logged_trial",
    "machine_info",
    "ocp_index",
    "ocpcomp_data",
    "pair_tests",
    "plannercomp_data",
    "px4_plant_factory",
    "rotorpy_available",
    "rotorpy_no_aero",
    "run_ablations",
    "run_diagnostics",
    "run_headings",
    "run_maps",
    "run_plant_variant",
    "run_px4",
    "run_study",
    "sagittal_no_drag",
    "shipped_library",
    "solved_tf_stats",
    "summarize_logged",
    "terminal_window",
    "wilson_consistent",
]

logger = logging.getLogger("lodwlib.sim.study")

#: Paired differences tested (a, b): "a vs b".
PAIRS = (("ow+tr", "te+at"), ("ow+tr", "ow+at"), ("ow+at", "te+at"), ("te+tr", "te+at"), ("oracle", "ow+tr"))
#: The two methods of the success-rate maps (and of the heading check).
MAP_METHODS = ("ow+tr", "te+at")
#: Headings of the heading check (deg, yaw of the car's direction of travel from +x; 90 is the
#: canonical heading of the maps and tables).  Four quadrants and one off-axis direction.
HEADINGS = (0.0, 45.0, 90.0, 180.0, 270.0)
#: The methods of the tables (the paper's four and the oracle; the other methods are ablations).
TABLE_METHODS = ("ow+tr", "ow+at", "te+at", "te+tr", "oracle")
#: Ablations: (method, :class:`~lodwlib.sim.Scenario` changes, the studied method it is paired
#: with, label).  The attitude-stage thrust is part of the method (``tr-paper``: TR with the paper's
#: model; ``at+d``: AT with the disturbance estimate fed forward); the trajectory family is a
#: Scenario field.
ABLATIONS: tuple[tuple[str, dict[str, Any], str, str], ...] = (
    ("ow+tr-paper", {}, "ow+tr", "OW+TR-PAPER: TR with the paper's model (no disturbance term)"),
    ("te+tr-paper", {}, "te+tr", "TE+TR-PAPER: TR with the paper's model (no disturbance term)"),
    ("ow+at+d", {}, "ow+at", "OW+AT+D: AT with the estimate fed forward, f = f_p - m d.b3"),
    ("te+at", {"trajectory_family": "ruckig"}, "te+at", "TE+AT, ruckig family (jerk-limited segments)"),
    ("ow+tr", {"trajectory_family": "ruckig"}, "ow+tr", "OW+TR, ruckig family (jerk-limited segments)"),
)
#: The px4 part's comparisons (issue 12), all in the realistic world ``Scenario()`` on the px4 plant:
#: (key, title, :class:`~lodwlib.sim.Scenario` changes, the :class:`StudyConfig` fields of its
#: methods and of its trials).  The ablations fly the headline's trials (``px4_trials``, the same
#: seeds).
PX4_BLOCKS: tuple[tuple[str, str, dict[str, Any], str, str], ...] = (
    ("headline", "the paper's conditions (70 deg, 3 m/s)", {}, "px4_methods", "px4_trials"),
    ("hold", "ablation: the end thrust held past the planned contact (`past_contact = \"hold\"`)",
     {"past_contact": "hold"}, "px4_hold_methods", "px4_trials"),
    ("ruckig", "ablation: ruckig's jerk-limited segments (`trajectory_family = \"ruckig\"`)",
     {"trajectory_family": "ruckig"}, "px4_ruckig_methods", "px4_trials"),
    ("open", "ablation: the attitude stage open loop in position, as the paper's (`stage_kp = stage_kd = 0`)",
     {"stage_kp": 0.0, "stage_kd": 0.0}, "px4_open_methods", "px4_trials"),
    ("headwind", "2 m/s headwind with gusts (`Scenario(wind=2.0)`)", {"wind": 2.0}, "px4_wind_methods",
     "px4_wind_trials"),
    ("fast", "3.5 m/s into 60 deg (`Scenario(speed=3.5, inclination_deg=60.0)`, examples/sim_fast_60deg.toml)",
     {"speed": 3.5, "inclination_deg": 60.0}, "px4_fast_methods", "px4_fast_trials"),
)
#: The status a :class:`~lodwlib.sim.TrialLog` records in the controller's attitude stage.
ATTITUDE_STATUS = str(Stage.ATTITUDE)
#: Time window (s) of the ocpcomp figure, relative to the start of OW+TR's attitude stage.
OCP_WINDOW = (-0.3, 0.6)
#: Digits kept for the per-trial figure data stored in results.json.
FIGURE_DIGITS = 4
#: Bin width (s) of the solved-duration histogram (Fig. plannercomp a).
DURATION_BIN = 0.2


@dataclass(frozen=True)
class StudyConfig:
    """Sizes of one study run (presets: :meth:`preset`); 0 trials skip a part.

    Parameters
    ----------
    label : str
        ``"full"``, ``"quick"``, ``"smoke"`` or any name (shown in results.md).
    trials : int
        Paired trials per method on the sagittal plant (Tables I-II), >= 1.
    seed : int
        Study seed (trial ``i`` is paired across methods and variants).
    jobs : int
        Worker processes (loky), or workers of the LocalCluster (dask without ``scheduler``), >= 1.
    backend : {"loky", "dask"}
        Where the trials run (:func:`~lodwlib.sim.run_trials`); results are bitwise the same.
    scheduler : str, optional
        Address of a dask scheduler (backend ``"dask"``); without one, the study starts one
        LocalCluster of ``jobs`` workers for all its parts.
    methods : tuple of str
        Methods of the tables.
    map_trials : int
        Trials per cell and method of the success-rate maps.
    map_inclinations, map_speeds : tuple of float
        Map axes (deg, m/s).
    low_inclinations : tuple of float
        Inclinations (deg) below the map, run at the frozen speed with ``map_trials`` each.
    heading_trials : int
        Trials per heading and method of the heading check.
    headings : tuple of float
        Headings of the check (deg); at least two.
    heading_methods : tuple of str
    rotorpy_trials : int
        Trials per method and wind on RotorPy.
    rotorpy_methods : tuple of str
    rotorpy_winds : tuple of float
        Mean wind speeds (m/s).
    sensitivity_trials : int
        Trials per method with ``Scenario(attitude_lead=0)``.
    diag_trials : int
        Logged diagnostic trials per method (sagittal).
    diag_methods : tuple of str
    plant_diag_trials, rotorpy_diag_trials : int
        Trials per method on the diagnostic plants (:data:`PLANT_VARIANTS`); ``rotorpy_diag_trials``
        also sizes the logged RotorPy trials.
    ablations : bool
        Run :data:`ABLATIONS` (with ``trials`` and ``rotorpy_trials``).
    px4_trials : int
        Paired trials per method of the px4 headline (``Scenario()``, the realistic world, on the
        px4 plant) and of its ablations (:data:`PX4_BLOCKS`).
    px4_methods, px4_hold_methods, px4_ruckig_methods, px4_open_methods : tuple of str
        Methods of the headline and of its ablations (an empty tuple skips an ablation).  The
        headline, headwind and fast blocks fly the ``oracle`` too (OW+TR told the car's true
        state): the rate a perfect surface estimate would reach, beside each goal.
    px4_wind_trials : int
        Trials per method in the 2 m/s headwind.
    px4_wind_methods : tuple of str
    px4_fast_trials : int
        Trials per method at 3.5 m/s into 60 deg.
    px4_fast_methods : tuple of str
    envelope_trials : int
        Trials per cell of the envelope (px4 plant, realistic world).
    envelope_method : str
    envelope_inclinations, envelope_speeds, envelope_headings : tuple of float
        The envelope's axes (deg, m/s, deg).

    The sagittal and RotorPy parts fly the idealised reference world (``Scenario.idealised()``),
    the px4 parts the realistic one (``Scenario()``).  ``seed`` >= 10^6 is fresh (never tuned on),
    below 1000 a development seed (all tuning was done on seeds 0-999).
    """

    label: str = "full"
    trials: int = 150
    seed: int = FRESH_SEED
    jobs: int = 2
    backend: str = "loky"
    scheduler: str | None = None
    methods: tuple = TABLE_METHODS
    map_trials: int = 10
    map_inclinations: tuple = (30, 40, 50, 60, 70, 80, 90)
    map_speeds: tuple = (-1, 0, 1, 2, 3, 4)
    low_inclinations: tuple = (0, 10, 20)
    heading_trials: int = 30
    headings: tuple = HEADINGS
    heading_methods: tuple = MAP_METHODS
    rotorpy_trials: int = 25
    rotorpy_methods: tuple = ("ow+tr", "ow+at", "te+at", "oracle")
    rotorpy_winds: tuple = (0.0, 2.0)
    sensitivity_trials: int = 100
    diag_trials: int = 20
    diag_methods: tuple = ("ow+tr", "ow+at", "te+at", "oracle")
    plant_diag_trials: int = 60
    rotorpy_diag_trials: int = 10
    ablations: bool = True
    px4_trials: int = 100
    px4_methods: tuple = ("ow+tr", "ow+at", "te+at", "ow+at+d", "ow+tr-paper", "oracle")
    px4_hold_methods: tuple = ("ow+tr", "ow+at", "te+at")
    px4_ruckig_methods: tuple = ("ow+tr", "te+at")
    px4_open_methods: tuple = ("ow+tr", "ow+at", "te+at")
    px4_wind_trials: int = 60
    px4_wind_methods: tuple = ("ow+tr", "ow+at+d", "te+at", "oracle")
    px4_fast_trials: int = 100
    px4_fast_methods: tuple = ("ow+tr", "ow+at", "te+at", "oracle")
    envelope_trials: int = 8
    envelope_method: str = "ow+tr"
    envelope_inclinations: tuple = (40.0, 55.0, 70.0, 85.0)
    envelope_speeds: tuple = (1.0, 3.0, 5.0)
    envelope_headings: tuple = (90.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("trials", "jobs", "seed", "map_trials", "heading_trials", "rotorpy_trials", "sensitivity_trials",
                     "diag_trials", "plant_diag_trials", "rotorpy_diag_trials", "px4_trials", "px4_wind_trials",
                     "px4_fast_trials", "envelope_trials"):
            v = getattr(self, name)
            lo = 1 if name in ("trials", "jobs") else 0
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise InvalidInputError(f"{name} must be an integer >= {lo}, got {v!r}")
        for name in ("methods", "rotorpy_methods", "diag_methods", "heading_methods", "px4_methods",
                     "px4_hold_methods", "px4_ruckig_methods", "px4_open_methods", "px4_wind_methods",
                     "px4_fast_methods"):
            if isinstance(getattr(self, name), str):
                raise InvalidInputError(f"{name} must be a sequence of methods, got {getattr(self, name)!r}")
            object.__setattr__(self, name, tuple(getattr(self, name)))
            bad = [m for m in getattr(self, name) if m not in METHODS]
            if bad:
                raise InvalidInputError(f"{name} must be methods of {list(METHODS)}, got {bad}")
        if self.envelope_method not in METHODS:
            raise InvalidInputError(f"envelope_method must be one of {list(METHODS)}, got {self.envelope_method!r}")
        for name in ("map_inclinations", "map_speeds", "low_inclinations", "headings", "rotorpy_winds"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        for name in ("envelope_inclinations", "envelope_speeds", "envelope_headings"):
            axis = getattr(self, name)
            try:
                axis = tuple(float(v) for v in axis)
            except (TypeError, ValueError) as exc:
                raise InvalidInputError(f"{name} must be a sequence of numbers, got {axis!r}") from exc
            if not all(math.isfinite(v) for v in axis) or (self.envelope_trials > 0 and not axis):
                raise InvalidInputError(f"{name} must hold finite numbers (at least one), got {axis!r}")
            object.__setattr__(self, name, axis)
        if any(not 0.0 <= v <= 90.0 for v in self.envelope_inclinations):
            raise InvalidInputError(f"envelope_inclinations must lie in [0, 90] deg, "
                                    f"got {self.envelope_inclinations!r}")
        check_options(self.jobs, self.backend, self.scheduler)
        if self.heading_trials > 0 and len(set(self.headings)) < 2:
            raise InvalidInputError(f"headings must hold at least two distinct values, got {self.headings!r}")

    @classmethod
    def preset(cls, name: str, **changes: Any) -> StudyConfig:
        """The ``"full"``, ``"quick"`` (tens of trials) or ``"smoke"`` (a few trials) sizes, with ``changes``."""
        if name not in PRESETS:
            raise InvalidInputError(f"preset must be one of {sorted(PRESETS)}, got {name!r}")
        return cls(**{**PRESETS[name], **changes})

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (tuples become lists), as stored in results.json."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}


#: Field changes of the presets (``"full"`` is the dataclass default: about 75 minutes on 2 cores, most
#: of it the px4 part, so the idealised references are smaller than in the study's first runs).
PRESETS: dict[str, dict[str, Any]] = {
    "full": {},
    "quick": dict(label="quick", trials=40, map_trials=3, map_inclinations=(30, 50, 70, 90),
                  map_speeds=(-1, 0, 1, 2, 3, 4), heading_trials=6, rotorpy_trials=6,
                  sensitivity_trials=20, diag_trials=10, plant_diag_trials=20, rotorpy_diag_trials=4,
                  px4_trials=4, px4_wind_trials=2, px4_fast_trials=2, envelope_trials=1, envelope_headings=(90.0,)),
    "smoke": dict(label="smoke", trials=3, jobs=1, map_trials=1, map_inclinations=(50, 70), map_speeds=(0, 3),
                  low_inclinations=(10,), heading_trials=1, heading_methods=("ow+tr",), ablations=False,
                  rotorpy_trials=1, rotorpy_methods=("ow+tr",), rotorpy_winds=(0.0,), sensitivity_trials=2,
                  diag_trials=2, diag_methods=("ow+tr", "ow+at"), plant_diag_trials=1, rotorpy_diag_trials=0,
                  px4_trials=1, px4_methods=("ow+tr", "ow+at", "te+at"), px4_hold_methods=(),
                  px4_ruckig_methods=("ow+tr",), px4_open_methods=(), px4_wind_trials=0, px4_fast_trials=0,
                  envelope_trials=1, envelope_inclinations=(55.0, 70.0),
                  envelope_speeds=(3.0,), envelope_headings=(90.0,)),
}


# --------------------------------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=1)
def shipped_library() -> Library:
    """The shipped library (what :func:`~lodwlib.sim.run_trials` uses by default), opened once per process."""
    return Library.open()


def rotorpy_available() -> bool:
    """Whether the RotorPy plant can run (extra ``lodwlib[rotorpy]``)."""
    try:
        import rotorpy  # noqa: F401
    except ImportError:
        return False
    return True


def _dist_version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def machine_info(repo: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Platform, CPU, package versions, date; the git commit of ``repo`` (a checkout) when given."""
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    commit = dirty = None
    if repo is not None:
        try:
            commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True,
                                    check=True).stdout.strip()
            dirty = bool(subprocess.run(["git", "status", "--porcelain", "lodwlib", "cli", "data"], cwd=repo,
                                        capture_output=True, text=True, check=True).stdout.strip())
        except (OSError, subprocess.CalledProcessError):
            pass
    return {
        "platform": platform.platform(), "cpu": cpu, "cpu_count": os.cpu_count(), "python": platform.python_version(),
        "versions": {d: _dist_version(d)
                     for d in ("lodwlib", "numpy", "scipy", "ruckig", "joblib", "rotorpy", "matplotlib")},
        "git_commit": commit, "lodwlib_tree_modified": dirty,
        "date_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime()),
    }


def impact_stats(results: Sequence[TrialResult]) -> dict[str, Any]:
    """Mean and std of every impact quantity over the trials that touched the plane, and box violations."""
    touched = [r.impact for r in results if r.impact is not None]
    out: dict[str, Any] = {"touched": len(touched)}
    for key in ("p_ry", "v_r_tau", "v_rn", "phi_error", "time"):
        vals = np.array([i[key] for i in touched], dtype=float)
        out[key] = {"mean": float(vals.mean()), "std": float(vals.std())} if vals.size else None
    viol: dict[str, int] = {}
    for i in touched:
        for key, (lo, hi) in SUCCESS_BOX.items():
            if not lo <= i[key] <= hi:
                side = "low" if i[key] < lo else "high"
                viol[f"{key} {side}"] = viol.get(f"{key} {side}", 0) + 1
    out["violations"] = viol
    out["never_planned"] = sum(1 for r in results if not math.isfinite(r.min_tf))
    return out


def full_summary(results: Sequence[TrialResult]) -> dict[str, Any]:
    """:func:`~lodwlib.sim.summarize` plus :func:`impact_stats` (key ``impact_stats``)."""
    s = summarize(results)
    s["impact_stats"] = impact_stats(results)
    return s


def pair_tests(res: Mapping[str, Sequence[TrialResult]],
               pairs: Sequence[tuple[str, str]] = PAIRS) -> list[dict[str, Any]]:
    """Exact McNemar test of every pair of :data:`PAIRS` whose methods are both in ``res``."""
    out = []
    for a, b in pairs:
        if a in res and b in res:
            oa, ob = outcomes(res[a]), outcomes(res[b])
            t = mcnemar(oa, ob)
            ra, rb = sum(oa) / len(oa), sum(ob) / len(ob)
            out.append({"a": a, "b": b, "rate_a": ra, "rate_b": rb, "difference": ra - rb, **t})
    return out


def _where(cfg: StudyConfig) -> dict[str, Any]:
    """The ``jobs``, ``backend`` and ``scheduler`` keywords of :func:`~lodwlib.sim.run_trials` in ``cfg``."""
    return {"jobs": cfg.jobs, "backend": cfg.backend, "scheduler": cfg.scheduler}


@contextlib.contextmanager
def _on_one_cluster(cfg: StudyConfig) -> Iterator[StudyConfig]:
    """``cfg``, or (backend dask without a scheduler) ``cfg`` pointed at one LocalCluster for the whole run.

    Without it every :func:`~lodwlib.sim.run_trials` call would start its own cluster (seconds each,
    hundreds of calls in the full study).
    """
    if cfg.backend != "dask" or cfg.scheduler is not None:
        yield cfg
        return
    with local_cluster(cfg.jobs) as address:
        logger.info("dask LocalCluster of %d workers at %s", cfg.jobs, address)
        yield dataclasses.replace(cfg, scheduler=address)


def _sum_statuses(rr: Sequence[TrialResult]) -> dict[str, int]:
    tot: dict[str, int] = {}
    for r in rr:
        for k, v in r.statuses.items():
            tot[k] = tot.get(k, 0) + v
    return tot


def _never_planned(rr: Sequence[TrialResult]) -> int:
    return sum(1 for r in rr if not math.isfinite(r.min_tf))


# --------------------------------------------------------------------------------------------------
# heading check
# --------------------------------------------------------------------------------------------------

def cochran_q(samples: Sequence[Sequence[bool]]) -> dict[str, Any]:
    """Cochran's Q test that ``k`` paired binary samples share one success probability.

    Parameters
    ----------
    samples : (k, n) bools
        ``samples[j][i]``: outcome of treatment ``j`` (here a heading) in block ``i`` (a trial index,
        the same car, noise and wind for every treatment).

    Returns
    -------
    dict
        ``q`` (the statistic), ``df`` (``k - 1``) and ``p_value`` (chi-square with ``k - 1`` degrees
        of freedom).  When every block has the same outcome under all treatments the statistic is
        undefined (0 / 0: no block carries information); then ``q = 0`` and ``p_value = 1``.  For
        ``k = 2`` ``q`` is McNemar's ``(b - c)^2 / (b + c)`` without continuity correction.
    """
    try:
        x = np.asarray(samples, dtype=float)
    except ValueError as exc:  # ragged
        raise InvalidInputError(f"samples must be (k, n) outcomes of equal lengths: {exc}") from exc
    if x.ndim != 2 or x.shape[0] < 2 or x.shape[1] < 1:
        raise InvalidInputError(f"samples must be (k >= 2, n >= 1) outcomes, got shape {x.shape}")
    k = x.shape[0]
    col = x.sum(axis=1)  # successes per treatment
    row = x.sum(axis=0)  # successes per block
    total = float(col.sum())
    den = k * total - float(np.sum(row * row))
    if den <= 0.0:
        return {"q": 0.0, "df": k - 1, "p_value": 1.0}
    q = (k - 1) * (k * float(np.sum(col * col)) - total * total) / den
    return {"q": float(q), "df": k - 1, "p_value": float(chi2.sf(q, k - 1))}


def wilson_consistent(successes: Sequence[int], trials: Sequence[int]) -> bool:
    """Whether every rate ``successes[j] / trials[j]`` lies inside every other one's Wilson 95 % interval."""
    cis = [wilson_interval(k, n) for k, n in zip(successes, trials, strict=True)]
    rates = [k / n for k, n in zip(successes, trials, strict=True)]
    return all(cis[j][0] <= rates[i] <= cis[j][1] for i, j in itertools.permutations(range(len(rates)), 2))


def heading_check(method: str, scenario: Scenario | None = None, headings: Sequence[float] = HEADINGS,
                  trials: int = 100, seed: int = 0, jobs: int = 1, plant: str = "sagittal", *,
                  backend: str = "loky", scheduler: str | None = None) -> dict[str, Any]:
    """Run one scenario at several car headings and test that the success rate does not depend on it.

    Every heading is ``dataclasses.replace(scenario, heading_deg=h)`` with the same trial seeds, so the
    samples are paired.  The verdict ``consistent`` is the Wilson rule: each heading's rate lies inside
    the Wilson 95 % interval of every other heading (:func:`wilson_consistent`).  Cochran's Q test
    (:func:`cochran_q`, paired, ``k - 1`` degrees of freedom) is reported beside it.

    Parameters
    ----------
    method : str
    scenario : Scenario, optional
        Default ``Scenario()``; its own ``heading_deg`` is replaced.
    headings : sequence of float
        Car headings (deg), at least two distinct.
    trials, seed, jobs : int
    plant : {"sagittal", "rotorpy"}
    backend, scheduler
        Where the trials run (:func:`~lodwlib.sim.run_trials`).

    Returns
    -------
    dict
        ``method``, ``plant``, ``trials``, ``rows`` (per heading: ``heading_deg``, ``successes``,
        ``trials``, ``success_rate``, ``ci95``, ``failures_by_reason``), ``consistent`` (bool),
        ``cochran_q`` (dict), ``outcomes`` (per heading, by trial index).
    """
    sc = Scenario() if scenario is None else scenario
    if not isinstance(sc, Scenario):
        raise InvalidInputError(f"scenario must be a Scenario, got {type(sc).__name__}")
    hs = [float(h) for h in headings]
    if len(set(hs)) < 2 or not all(math.isfinite(h) for h in hs):
        raise InvalidInputError(f"headings must hold at least two distinct finite values (deg), got {headings!r}")
    rows, outs = [], []
    for h in hs:
        rr = run_trials(method, dataclasses.replace(sc, heading_deg=h), trials=trials, seed=seed, jobs=jobs,
                        plant=plant, backend=backend, scheduler=scheduler)
        s = summarize(rr)
        rows.append({"heading_deg": h, "successes": s["successes"], "trials": s["trials"],
                     "success_rate": s["success_rate"], "ci95": s["ci95"],
                     "failures_by_reason": s["failures_by_reason"]})
        outs.append(outcomes(rr))
        logger.info("  [heading] %s %g deg: %d/%d", method, h, s["successes"], s["trials"])
    return {"method": method, "plant": plant, "trials": trials, "inclination_deg": sc.inclination_deg,
            "speed": sc.speed, "rows": rows,
            "consistent": wilson_consistent([r["successes"] for r in rows], [r["trials"] for r in rows]),
            "cochran_q": cochran_q(outs), "outcomes": {f"{h:g}": o for h, o in zip(hs, outs, strict=True)}}


# --------------------------------------------------------------------------------------------------
# logged trials (the one call of run_trial with a TrialLog)
# --------------------------------------------------------------------------------------------------

def logged_trial(method: str, scenario: Scenario, seed: int, index: int, plant: str = "sagittal") -> dict[str, Any]:
    """Trial ``index`` of the study seeded ``seed`` with a log, as plain arrays.

    Returns
    -------
    dict
        ``result`` (the :class:`~lodwlib.sim.TrialResult`); ``t`` (N,) s; ``quad`` (N, 9) states;
        ``roll`` (N,) rad; ``thrust`` (N,) N; ``surface`` (N, 3) m, the true contact point;
        ``status`` (N,) str; ``plan_end`` (s, end of the last solved plan, ``nan`` if none);
        ``t_manoeuvre`` (s, first sample after the following mode, ``nan`` if none).
    """
    lg = TrialLog()
    r = run_trial(method, scenario, seed, index, shipped_library(), plant=plant, log=lg)
    status = np.array(lg.status, dtype=str)
    t = np.array(lg.t, dtype=float)
    moving = np.flatnonzero(status != "following")
    return {"result": r, "t": t, "quad": np.array(lg.quad, dtype=float), "roll": np.array(lg.roll, dtype=float),
            "thrust": np.array(lg.thrust, dtype=float), "surface": np.array(lg.surface, dtype=float),
            "status": status, "plan_end": float(lg.plans[-1][1].end_time) if lg.plans else math.nan,
            "t_manoeuvre": float(t[moving[0]]) if moving.size else math.nan}


def contact_kinematics(log: Mapping[str, Any], inclination: float, rate: float) -> dict[str, np.ndarray]:
    """The contact point relative to the true surface, from a :func:`logged_trial` (sagittal geometry).

    Parameters
    ----------
    log : dict
        From :func:`logged_trial`.
    inclination : rad
    rate : Hz
        Control rate (the log's sample rate), for the car's velocity by differences.

    Returns
    -------
    dict
        ``rel`` (N, 3) m, contact point minus surface point; ``p_ry`` (N,) m along ``Y_s``; ``d`` (N,) m
        along ``Z_s`` (positive: outside the plane); ``v_r_tau``, ``v_rn`` (N,) m/s, the relative velocity
        along ``Y_s`` and ``Z_s`` (the car's velocity of each period; ``nan`` at the last sample).
    """
    z_s, y_s = surface_frame(inclination)
    off = shipped_library().spec.scan.contact_offset
    q, s, roll = log["quad"], log["surface"], log["roll"]
    b3 = np.stack([np.zeros_like(roll), -np.sin(roll), np.cos(roll)], axis=1)
    rel = q[:, 0:3] - off * b3 - s
    v_car = np.vstack([np.diff(s, axis=0) * rate, np.full((1, 3), np.nan)])
    vrel = q[:, 3:6] - v_car
    return {"rel": rel, "p_ry": rel @ y_s, "d": rel @ z_s, "v_r_tau": vrel @ y_s, "v_rn": vrel @ z_s}


def diag_logged_trial(method: str, scenario: Scenario, seed: int, index: int, plant: str) -> dict[str, Any]:
    """Where the contact point was w.r.t. the true surface plane in one logged trial.

    ``d`` is the contact point's distance to the surface plane along ``Z_s`` (positive: outside, not yet
    touching).  ``plan_end`` is the end of the last solved plan (a complementary step keeps that end time).
    """
    lg = logged_trial(method, scenario, seed, index, plant)
    r = lg["result"]
    kin = contact_kinematics(lg, scenario.inclination, scenario.rate)
    t, d, vn = lg["t"], kin["d"], kin["v_rn"]
    att = np.flatnonzero(lg["status"] == ATTITUDE_STATUS)
    out: dict[str, Any] = {"index": index, "method": method, "success": r.success, "reason": r.reason,
                           "touched": r.impact is not None}
    if att.size == 0 or not math.isfinite(lg["plan_end"]):
        out["attitude"] = False
        return out
    ka = int(att[0])
    t_end = lg["plan_end"]
    kmin = ka + int(np.argmin(d[ka:]))
    finite = np.isfinite(vn)
    out.update({
        "attitude": True, "t_attitude": float(t[ka]), "t_plan_end": t_end, "d_attitude": float(d[ka]),
        "d_plan_end": float(np.interp(t_end, t, d)), "vn_plan_end": float(np.interp(t_end, t[finite], vn[finite])),
        "closest_d": float(d[kmin]), "closest_after_end": float(t[kmin] - t_end),
        "closest_p_ry": float(kin["p_ry"][kmin]),
    })
    return out


def summarize_logged(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Aggregate the :func:`diag_logged_trial` rows of one method."""
    att = [r for r in rows if r.get("attitude")]

    def stats(key: str, sel: Sequence[Mapping[str, Any]]) -> dict[str, float] | None:
        v = np.array([r[key] for r in sel], dtype=float)
        v = v[np.isfinite(v)]
        if not v.size:
            return None
        return {"mean": float(v.mean()), "std": float(v.std()), "min": float(v.min()), "max": float(v.max()),
                "n": int(v.size)}

    missed = [r for r in att if not r["touched"]]
    return {
        "trials": len(rows), "reached_attitude_stage": len(att),
        "d_attitude": stats("d_attitude", att), "d_plan_end": stats("d_plan_end", att),
        "vn_plan_end": stats("vn_plan_end", att),
        "d_plan_end_success": stats("d_plan_end", [r for r in att if r["success"]]),
        "d_plan_end_failed": stats("d_plan_end", [r for r in att if not r["success"]]),
        "untouched": len(missed), "untouched_closest_d": stats("closest_d", missed),
        "untouched_closest_after_end": stats("closest_after_end", missed),
        "untouched_reasons": sorted({r["reason"] for r in missed}),
    }


def terminal_window(phi_s: float, v_n: float, lo: float, hi: float) -> dict[str, float]:
    """Normal-distance window at the planned impact time implied by eq. (1)'s ``a_T = g Z_s - g e3``.

    At thrust ``m g`` and roll ``phi_s`` the relative acceleration along ``Z_s`` is ``g (1 - cos phi_s)``
    (away from the surface).  Arriving ``d`` outside the plane at ``-v_n``, the contact happens at
    ``v^2 = v_n^2 - 2 a d``: no contact for ``d > v_n^2 / (2 a)``; ``v_rn`` in ``[lo, hi]`` needs
    ``d`` in ``[(v_n^2 - lo^2) / (2 a), (v_n^2 - hi^2) / (2 a)]``.

    Parameters
    ----------
    phi_s : rad, in (0, pi/2]
    v_n : m/s
        Planned normal approach speed.
    lo, hi : m/s
        The success range of ``v_rn``.
    """
    a = GRAVITY * (1.0 - math.cos(phi_s))
    return {"normal_deceleration": a, "touch_max_d": v_n * v_n / (2 * a),
            "box_min_d": (v_n * v_n - lo * lo) / (2 * a), "box_max_d": (v_n * v_n - hi * hi) / (2 * a)}


# --------------------------------------------------------------------------------------------------
# diagnostic plants (need run_trials to accept a plant factory)
# --------------------------------------------------------------------------------------------------

def sagittal_no_drag(scenario: Scenario, rng: np.random.Generator) -> Any:
    """Plant factory: the sagittal plant without drag (``SagittalParams(drag=0)``)."""
    return SagittalPlant(SagittalParams(drag=0.0), heading=scenario.heading)


def rotorpy_no_aero(scenario: Scenario, rng: np.random.Generator) -> Any:
    """Plant factory: RotorPy's Hummingbird without aerodynamics (no drag, no translational lift)."""
    from ..rotorpy_plant import RotorPyPlant

    return RotorPyPlant(aero=False, seed=rng.spawn(1)[0])


#: Diagnostic plants: kind -> (plant factory, the plant it varies, methods).  Diagnostics explain
#: shortfalls; they are not results.
PLANT_VARIANTS: dict[str, tuple[Callable[[Scenario, np.random.Generator], Any], str, tuple[str, ...]]] = {
    "sagittal_no_drag": (sagittal_no_drag, "sagittal", ("ow+tr", "ow+at", "te+at", "oracle")),
    "rotorpy_no_aero": (rotorpy_no_aero, "rotorpy", ("ow+tr", "ow+at", "te+at")),
}


def run_plant_variant(kind: str, method: str, scenario: Scenario, trials: int, seed: int = 0,
                      jobs: int = 1, *, backend: str = "loky", scheduler: str | None = None) -> list[TrialResult]:
    """``trials`` paired trials on the diagnostic plant ``kind`` of :data:`PLANT_VARIANTS`.

    The plant is a factory ``(scenario, rng) -> Plant`` passed to :func:`~lodwlib.sim.run_trials`.
    """
    if kind not in PLANT_VARIANTS:
        raise InvalidInputError(f"kind must be one of {sorted(PLANT_VARIANTS)}, got {kind!r}")
    factory = PLANT_VARIANTS[kind][0]
    return run_trials(method, scenario, trials=trials, seed=seed, jobs=jobs, plant=factory, backend=backend,
                      scheduler=scheduler)


# --------------------------------------------------------------------------------------------------
# the study's parts
# --------------------------------------------------------------------------------------------------

def run_maps(cfg: StudyConfig) -> dict[str, Any]:
    """Success-rate maps over inclination x car speed for :data:`MAP_METHODS`, and the low inclinations."""
    out: dict[str, Any] = {"inclinations": list(cfg.map_inclinations), "speeds": list(cfg.map_speeds),
                           "trials_per_cell": cfg.map_trials}
    for m in MAP_METHODS:
        rate, reasons, never, ci = [], [], [], []
        for inc in cfg.map_inclinations:
            row, rrow, nrow, crow = [], [], [], []
            for v in cfg.map_speeds:
                rr = run_trials(m, Scenario.idealised(inclination_deg=float(inc), speed=float(v)),
                                trials=cfg.map_trials, seed=cfg.seed, **_where(cfg))
                k = sum(outcomes(rr))
                row.append(k / len(rr))
                crow.append(list(wilson_interval(k, len(rr))))
                rrow.append(summarize(rr)["failures_by_reason"])
                nrow.append(_never_planned(rr))
            rate.append(row)
            reasons.append(rrow)
            never.append(nrow)
            ci.append(crow)
            logger.info("  [map] %s %g deg: %s", m, inc, " ".join(f"{x:.2f}" for x in row))
        out[m] = {"rate": rate, "ci95": ci, "failures_by_reason": reasons, "never_planned": never}
    # below the map: what happens at small inclinations (frozen speed), the same trials per cell
    out["low_inclination"] = {}
    for m in MAP_METHODS:
        for inc in cfg.low_inclinations:
            rr = run_trials(m, Scenario.idealised(inclination_deg=float(inc)), trials=cfg.map_trials, seed=cfg.seed,
                            **_where(cfg))
            s = summarize(rr)
            out["low_inclination"].setdefault(m, {})[f"{inc:g}"] = {
                "successes": s["successes"], "trials": s["trials"], "failures_by_reason": s["failures_by_reason"],
                "never_planned": _never_planned(rr), "statuses": _sum_statuses(rr)}
            logger.info("  [low inclination] %s %g deg: %d/%d", m, inc, s["successes"], s["trials"])
    return out


def run_headings(cfg: StudyConfig) -> dict[str, Any]:
    """:func:`heading_check` of the frozen scenario for every method of ``cfg.heading_methods``."""
    return {m: heading_check(m, Scenario.idealised(), cfg.headings, cfg.heading_trials, cfg.seed, cfg.jobs,
                             backend=cfg.backend, scheduler=cfg.scheduler)
            for m in cfg.heading_methods}


def px4_plant_factory() -> Any:
    """The px4 plant of the study: ``SimConfig(Scenario()).px4_factory()`` (attitude mode, PX4's defaults)."""
    return SimConfig(Scenario()).px4_factory()


def run_px4(cfg: StudyConfig) -> dict[str, Any]:
    """The px4 part (issue 12): :data:`PX4_BLOCKS` and the envelope, in ``Scenario()`` on the px4 plant.

    Every block is :func:`~lodwlib.sim.study.px4.run_comparison` of its methods (``Scenario()``
    with the block's changes; the test family :data:`~lodwlib.sim.study.px4.PX4_TESTS` where both
    methods ran, Holm-corrected within the block); ``thrust_never_hurts`` holds, for every block with
    both OW+TR and OW+AT, the one-sided McNemar test "is TR significantly worse than AT"
    (:func:`~lodwlib.sim.study.px4.thrust_never_hurts`).  Blocks without methods or trials are absent.

    Returns
    -------
    dict
        ``plant``, ``offboard_mode``, ``scenario`` (the base ``Scenario()``), ``blocks`` (key ->
        ``title``, ``changes`` and the comparison), ``thrust_never_hurts`` (list)
        and, with ``envelope_trials`` > 0, ``envelope`` (:func:`~lodwlib.sim.study.px4.run_envelope`).
    """
    base = Scenario()
    plant = px4_plant_factory()
    out: dict[str, Any] = {"plant": "px4", "offboard_mode": base.offboard_mode, "scenario": base.to_dict(),
                           "blocks": {}, "thrust_never_hurts": []}
    for key, title, changes, methods_field, trials_field in PX4_BLOCKS:
        methods, n = getattr(cfg, methods_field), getattr(cfg, trials_field)
        if not methods or n <= 0:
            continue
        logger.info("px4 plant, %s: %d methods x %d trials", title, len(methods), n)
        block = run_comparison(methods, base.replace(**changes), n, cfg.seed, plant, jobs=cfg.jobs,
                               backend=cfg.backend, scheduler=cfg.scheduler, tag=f"px4 {key}")
        out["blocks"][key] = {"title": title, "changes": dict(changes), **block}
        check = thrust_never_hurts(block["outcomes"])
        if check is not None:
            out["thrust_never_hurts"].append({"block": key, **check})
    if cfg.envelope_trials > 0:
        logger.info("px4 envelope: %d cells x %d trials (%s)", len(cfg.envelope_inclinations)
                    * len(cfg.envelope_speeds) * len(cfg.envelope_headings), cfg.envelope_trials, cfg.envelope_method)
        out["envelope"] = run_envelope(cfg.envelope_method, base, cfg.envelope_inclinations, cfg.envelope_speeds,
                                       cfg.envelope_headings, cfg.envelope_trials, cfg.seed, plant, jobs=cfg.jobs,
                                       backend=cfg.backend, scheduler=cfg.scheduler)
    return out


def run_ablations(cfg: StudyConfig, R: Mapping[str, Any]) -> dict[str, Any]:
    """:data:`ABLATIONS` on the sagittal plant and on RotorPy (wind 0), paired with the study's trials."""
    out: dict[str, Any] = {}
    blocks = [("sagittal", cfg.trials, R.get("sagittal_outcomes", {}))]
    if rotorpy_available() and "0" in R.get("rotorpy", {}):
        blocks.append(("rotorpy", cfg.rotorpy_trials, R["rotorpy"]["0"]["outcomes"]))
    for plant, n, base in blocks:
        rows = []
        for method, changes, paired, label in ABLATIONS:
            if paired not in base or "ow+tr" not in base:
                continue
            r = run_methods([method], Scenario.idealised(**changes), n, cfg.seed, cfg.jobs, plant,
                            f"ablation {plant}: {label}", backend=cfg.backend, scheduler=cfg.scheduler)[method]
            got = outcomes(r)
            rows.append({"method": method, "base": paired, "changes": changes, "label": label, "summary": summarize(r),
                         "vs_base": mcnemar(got, base[paired]), "vs_ow+tr": mcnemar(got, base["ow+tr"])})
        out[plant] = rows
    return out


def run_diagnostics(cfg: StudyConfig, R: dict[str, Any]) -> None:
    """Logged trials and diagnostic plants into ``R["diagnostics"]``; baselines are the stored outcomes of ``R``."""
    with _on_one_cluster(cfg) as run_cfg:
        _run_diagnostics(run_cfg, R)


def _run_diagnostics(cfg: StudyConfig, R: dict[str, Any]) -> None:
    t0 = time.perf_counter()
    sc = Scenario.idealised()
    D: dict[str, Any] = {"terminal_window": terminal_window(sc.inclination,
                                                            shipped_library().spec.scan.normal_speed,
                                                            *SUCCESS_BOX["v_rn"])}
    if cfg.diag_trials > 0:
        logger.info("Diagnostics: %d logged trials per method", cfg.diag_trials)
        for plant, methods, n in (("sagittal", cfg.diag_methods, cfg.diag_trials),
                                  ("rotorpy", ("ow+tr",), cfg.rotorpy_diag_trials)):
            if n <= 0 or (plant == "rotorpy" and not rotorpy_available()):
                continue
            for m in methods:
                rows = list(parallel_map(diag_logged_trial, [(m, sc, cfg.seed, i, plant) for i in range(n)],
                                         **_where(cfg)))
                D.setdefault(f"logged_{plant}", {})[m] = summarize_logged(sorted(rows, key=lambda r: r["index"]))
    base_out = {"sagittal": R.get("sagittal_outcomes", {}),
                "rotorpy": R.get("rotorpy", {}).get("0", {}).get("outcomes", {})}
    for kind, (_, plant, methods) in PLANT_VARIANTS.items():
        n = cfg.plant_diag_trials if plant == "sagittal" else cfg.rotorpy_diag_trials
        if n <= 0 or (plant == "rotorpy" and not rotorpy_available()):
            continue
        logger.info("Diagnostic %s: %d trials per method", kind, n)
        try:
            rr = {m: run_plant_variant(kind, m, sc, n, cfg.seed, cfg.jobs, backend=cfg.backend,
                                       scheduler=cfg.scheduler) for m in methods}
        except InvalidInputError as exc:
            old = R.get("diagnostics", {}).get(kind, {})  # a stored result (--diagnostics-only) is kept
            D[kind] = old if "summaries" in old else {
                "skipped": f"run_trials does not take a plant factory yet ({exc})"}
            logger.info("  skipped (%s): %s", "stored result kept" if "summaries" in old else "no result", exc)
            continue
        D[kind] = {"summaries": {m: summarize(r) for m, r in rr.items()}, "baseline": {}, "mcnemar_vs_plant": {}}
        for m in methods:
            base = base_out[plant].get(m)
            if base is not None and len(base) >= n:
                D[kind]["baseline"][m] = int(sum(base[:n]))
                D[kind]["mcnemar_vs_plant"][m] = mcnemar(outcomes(rr[m]), list(base[:n]))
        logger.info("  %s", ", ".join(f"{m} {s['successes']}/{n}" for m, s in D[kind]["summaries"].items()))
    R["diagnostics"] = D
    R.setdefault("wall_time_s", {})["diagnostics"] = time.perf_counter() - t0


# --------------------------------------------------------------------------------------------------
# figure data (plain lists in results.json; lodwlib.sim.study.figures draws them)
# --------------------------------------------------------------------------------------------------

def _rounded(x: Any) -> list:
    return np.round(np.asarray(x, dtype=float), FIGURE_DIGITS).tolist()


def plannercomp_data(res: Mapping[str, Sequence[TrialResult]]) -> dict[str, Any]:
    """Histogram of solved durations and per-trial (min T_f, min Dis) of OW (``ow+at``) and TE (``te+at``)."""
    methods = ("ow+at", "te+at")
    allv = [v for m in methods for r in res[m] for v in r.solved_tf]
    edges = np.arange(0.0, max([1.0, *allv]) + DURATION_BIN, DURATION_BIN)
    out: dict[str, Any] = {"edges": _rounded(edges), "trials": len(res[methods[0]])}
    for m in methods:
        v = np.array([x for r in res[m] for x in r.solved_tf], dtype=float)
        out[m] = {"counts": np.histogram(v, bins=edges)[0].tolist(), "solved": int(v.size),
                  "min_tf": _rounded([r.min_tf for r in res[m]]), "min_dis": _rounded([r.min_dis for r in res[m]])}
    return out


def solved_tf_stats(res: Mapping[str, Sequence[TrialResult]]) -> dict[str, Any]:
    """Count, mean, min and max of every solved ``T_f`` of OW and TE."""
    out = {}
    for m in ("ow+at", "te+at"):
        v = [x for r in res[m] for x in r.solved_tf] or [math.nan]
        out[m] = {"n": sum(len(r.solved_tf) for r in res[m]), "mean": float(np.mean(v)), "min": float(np.min(v)),
                  "max": float(np.max(v))}
    return out


def ocp_index(res: Mapping[str, Sequence[TrialResult]]) -> int:
    """The rule: the first trial index whose OW+TR and OW+AT outcomes differ, else 0."""
    for i, (x, y) in enumerate(zip(outcomes(res["ow+tr"]), outcomes(res["ow+at"]), strict=True)):
        if x != y:
            return i
    return 0


def ocpcomp_data(index: int, seed: int) -> dict[str, Any]:
    """Thrust, velocities and contact-point kinematics of trial ``index`` with OW+TR and OW+AT (sagittal).

    Times are relative to the start of OW+TR's attitude stage, within :data:`OCP_WINDOW`.
    """
    sc = Scenario.idealised()
    mass = SagittalParams().mass
    logs = {m: logged_trial(m, sc, seed, index) for m in ("ow+tr", "ow+at")}
    ref = logs["ow+tr"]
    att = np.flatnonzero(ref["status"] == ATTITUDE_STATUS)
    t_att = float(ref["t"][att[0]]) if att.size else float(ref["t"][-1])
    out: dict[str, Any] = {"index": index, "plant": "sagittal", "window": list(OCP_WINDOW)}
    for m, lg in logs.items():
        r = lg["result"]
        t = lg["t"] - t_att
        kin = contact_kinematics(lg, sc.inclination, sc.rate)
        sel = (t >= OCP_WINDOW[0]) & (t <= OCP_WINDOW[1])
        t_imp = (r.impact["time"] + lg["t_manoeuvre"] - t_att) if r.impact is not None else None
        out[m] = {"success": r.success, "reason": r.reason, "impact": r.impact,
                  "t": _rounded(t[sel]), "thrust_per_mass": _rounded(lg["thrust"][sel] / mass),
                  "v_y": _rounded(lg["quad"][sel, 4]), "v_z": _rounded(lg["quad"][sel, 5]),
                  "p_ry": _rounded(kin["p_ry"][sel]), "d": _rounded(kin["d"][sel]),
                  "v_r_tau": _rounded(kin["v_r_tau"][sel]), "v_rn": _rounded(kin["v_rn"][sel]),
                  "t_impact": t_imp,
                  "t_plan_end": lg["plan_end"] - t_att if math.isfinite(lg["plan_end"]) else None}
    return out


# --------------------------------------------------------------------------------------------------
# the whole study
# --------------------------------------------------------------------------------------------------

def run_study(cfg: StudyConfig, *, paper: Mapping[str, Any] | None = None, repo: str | os.PathLike[str] | None = None,
              command: str | None = None) -> dict[str, Any]:
    """Run every part of the study of ``cfg``; returns the data of ``results.json`` (no file is written).

    Parameters
    ----------
    cfg : StudyConfig
    paper : dict, optional
        The paper's numbers (``docs/paper-results.json``), stored under ``"paper"`` for the report.
    repo : path, optional
        A git checkout, for the commit in ``machine``.
    command : str, optional
        The command line that ran the study (stored).

    Returns
    -------
    dict
        ``config``, ``machine``, ``wall_time_s``, ``command``, ``paper``, ``px4`` (:func:`run_px4`,
        the realistic world), ``scenario`` (the idealised reference world of the other parts),
        ``sagittal`` (summaries), ``sagittal_outcomes``, ``sagittal_mcnemar``, ``solved_tf``,
        ``figure_data``, ``maps``, ``headings``, ``rotorpy``, ``ablations``,
        ``sensitivity_attitude_lead_0``, ``diagnostics``; parts with 0 trials are absent.
    """
    if not isinstance(cfg, StudyConfig):
        raise InvalidInputError(f"cfg must be a StudyConfig, got {type(cfg).__name__}")
    with _on_one_cluster(cfg) as run_cfg:
        return _run_study(run_cfg, cfg.to_dict(), paper, repo, command)


def _run_study(cfg: StudyConfig, config: dict[str, Any], paper: Mapping[str, Any] | None,
               repo: str | os.PathLike[str] | None, command: str | None) -> dict[str, Any]:
    wall: dict[str, float] = {}
    t_all = time.perf_counter()
    sc = Scenario.idealised()
    R: dict[str, Any] = {"config": config, "machine": machine_info(repo), "wall_time_s": wall,
                         "command": command, "paper": dict(paper or {}), "scenario": sc.to_dict()}

    if max(cfg.px4_trials, cfg.px4_wind_trials, cfg.px4_fast_trials, cfg.envelope_trials) > 0:
        if rotorpy_available():
            t0 = time.perf_counter()
            R["px4"] = run_px4(cfg)
            wall["px4"] = time.perf_counter() - t0
        else:
            R["px4_skipped"] = "the px4 plant needs rotorpy (pip install 'lodwlib[rotorpy]')"

    logger.info("Tables I-II, sagittal plant (idealised): %d methods x %d paired trials, jobs=%d", len(cfg.methods),
                cfg.trials, cfg.jobs)
    t0 = time.perf_counter()
    sag = run_methods(cfg.methods, sc, cfg.trials, cfg.seed, cfg.jobs, "sagittal", backend=cfg.backend,
                      scheduler=cfg.scheduler)
    wall["tables_sagittal"] = time.perf_counter() - t0
    R["sagittal"] = {m: full_summary(r) for m, r in sag.items()}
    R["sagittal_outcomes"] = {m: outcomes(r) for m, r in sag.items()}
    R["sagittal_mcnemar"] = pair_tests(sag)

    t0 = time.perf_counter()
    fd: dict[str, Any] = {}
    if "ow+at" in sag and "te+at" in sag:
        fd["plannercomp"] = plannercomp_data(sag)
        R["solved_tf"] = solved_tf_stats(sag)
    if "ow+tr" in sag and "ow+at" in sag:
        fd["ocpcomp"] = ocpcomp_data(ocp_index(sag), cfg.seed)
        oc = fd["ocpcomp"]
        R["ocp_trial"] = {"index": oc["index"], **{m: {k: oc[m][k] for k in ("success", "reason", "impact")}
                                                   for m in ("ow+tr", "ow+at")}}
    wall["figure_trials"] = time.perf_counter() - t0

    if cfg.map_trials > 0:
        logger.info("Success-rate maps: %d cells x %d trials x %d methods",
                    len(cfg.map_inclinations) * len(cfg.map_speeds), cfg.map_trials, len(MAP_METHODS))
        t0 = time.perf_counter()
        R["maps"] = run_maps(cfg)
        wall["maps"] = time.perf_counter() - t0

    if cfg.heading_trials > 0:
        logger.info("Heading check: %d headings x %d trials x %d methods", len(cfg.headings), cfg.heading_trials,
                    len(cfg.heading_methods))
        t0 = time.perf_counter()
        R["headings"] = run_headings(cfg)
        wall["headings"] = time.perf_counter() - t0
    R["figure_data"] = fd

    R["rotorpy"] = {}
    if cfg.rotorpy_trials > 0 and rotorpy_available():
        t0 = time.perf_counter()
        for w in cfg.rotorpy_winds:
            logger.info("RotorPy, wind %g m/s: %d methods x %d trials", w, len(cfg.rotorpy_methods),
                        cfg.rotorpy_trials)
            rp = run_methods(cfg.rotorpy_methods, Scenario.idealised(wind=float(w)), cfg.rotorpy_trials, cfg.seed,
                             cfg.jobs, "rotorpy", f"rotorpy wind {w:g}", backend=cfg.backend, scheduler=cfg.scheduler)
            R["rotorpy"][f"{w:g}"] = {"wind": w, "summaries": {m: full_summary(r) for m, r in rp.items()},
                                      "mcnemar": pair_tests(rp), "outcomes": {m: outcomes(r) for m, r in rp.items()}}
        wall["tables_rotorpy"] = time.perf_counter() - t0
    elif cfg.rotorpy_trials > 0:
        R["rotorpy_skipped"] = "rotorpy is not installed (pip install 'lodwlib[rotorpy]')"

    if cfg.ablations:
        t0 = time.perf_counter()
        R["ablations"] = run_ablations(cfg, R)
        wall["ablations"] = time.perf_counter() - t0

    # sensitivity: a control timing choice, identical for every method (not the frozen scenario)
    if cfg.sensitivity_trials > 0:
        t0 = time.perf_counter()
        logger.info("Sensitivity: attitude_lead = 0, %d trials per method", cfg.sensitivity_trials)
        sens = run_methods(cfg.methods, Scenario.idealised(attitude_lead=0.0), cfg.sensitivity_trials, cfg.seed,
                           cfg.jobs, "sagittal", "lead 0", backend=cfg.backend, scheduler=cfg.scheduler)
        R["sensitivity_attitude_lead_0"] = {"summaries": {m: summarize(r) for m, r in sens.items()},
                                            "mcnemar": pair_tests(sens)}
        wall["sensitivity"] = time.perf_counter() - t0

    _run_diagnostics(cfg, R)
    wall["total"] = time.perf_counter() - t_all
    return R

