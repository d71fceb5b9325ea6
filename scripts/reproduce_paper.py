"""Reproduce the paper's Section V comparisons in the closed-loop simulation (issue 5).

Usage::

    python scripts/reproduce_paper.py                  # full study -> docs/results.{md,json}, docs/figures/
    python scripts/reproduce_paper.py --quick          # tens of trials, < 5 min -> $TMPDIR/lodw-reproduce-quick
    python scripts/reproduce_paper.py --smoke --out D  # a few trials (the CI smoke test, tests/test_reproduce.py)
    python scripts/reproduce_paper.py --render-only    # rewrite results.md from results.json (no simulation)

What it runs (the frozen default :class:`~lodwlib.sim.Scenario` unless stated; trial ``i`` has the same car,
noise and wind for every method, so all comparisons are paired):

1. Tables I (OW vs TE) and II (OW+TR vs OW) on the sagittal plant: every method of
   :data:`~lodwlib.sim.METHODS`, ``--trials`` paired trials each, beside the paper's numbers
   (``docs/paper-results.json``), success with a Wilson 95 % interval, exact McNemar tests of the paired
   differences, failures by reason and impact statistics.
2. Figures (PNG): solved trajectory durations per planner (Fig. plannercomp a), min T_f vs min Dis
   (plannercomp b), thrust-to-mass ratio and velocities of one trial with and without TR (Fig. ocpcomp;
   the trial is the first index whose OW+TR and OW+AT outcomes differ, else 0), success-rate maps over
   inclination x car speed for OW+TR and TE+AT.
3. The same tables on RotorPy (``plant="rotorpy"``), without wind and with ``Scenario(wind=2.0)``.
4. The issue's goals, each with the measured number and PASS/MISS.
5. Sensitivity and diagnostics, never mixed into the tables: the same methods with
   ``Scenario(attitude_lead=0)`` (a control timing choice identical for all methods), logged trials
   (where the contact point is when the frozen plan ends), and two plant diagnostics that swap the plant
   inside the worker (sagittal without drag, RotorPy without aerodynamics): they explain shortfalls, they
   are not results.

Everything ``docs/results.md`` shows is stored in ``results.json`` first, so ``--render-only`` can rewrite the
text without re-running the simulation.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.metadata
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from lodwlib.constants import GRAVITY
from lodwlib.dynamics import surface_frame
from lodwlib.sim import (
    METHODS,
    SUCCESS_BOX,
    SagittalParams,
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

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER_JSON = os.path.join(ROOT, "docs", "paper-results.json")

#: Paired differences tested (a, b): "a vs b".
PAIRS = (("ow+tr", "te+at"), ("ow+tr", "ow+at"), ("ow+at", "te+at"), ("te+tr", "te+at"), ("oracle", "ow+tr"))
#: The paper's row labels for our methods.
PAPER_LABEL = {"ow+tr": "OW+TR", "ow+at": "OW", "te+at": "TE", "te+tr": "TE+TR", "oracle": "oracle"}
#: The two methods of the success-rate maps.
MAP_METHODS = ("ow+tr", "te+at")


@dataclasses.dataclass
class StudyConfig:
    """Sizes of one study (``--quick`` / ``--smoke`` presets, or the full study)."""

    label: str = "full"
    trials: int = 500
    seed: int = 0
    jobs: int = 2
    methods: tuple = METHODS
    map_trials: int = 30
    map_inclinations: tuple = (30, 40, 50, 60, 70, 80, 90)
    map_speeds: tuple = (-1, 0, 1, 2, 3, 4)
    low_inclinations: tuple = (0, 10, 20)
    rotorpy_trials: int = 100
    rotorpy_methods: tuple = ("ow+tr", "ow+at", "te+at", "oracle")
    rotorpy_winds: tuple = (0.0, 2.0)
    sensitivity_trials: int = 200
    diag_trials: int = 60
    diag_methods: tuple = ("ow+tr", "ow+at", "te+at", "oracle")
    plant_diag_trials: int = 200
    rotorpy_diag_trials: int = 40
    ablations: bool = True


PRESETS: dict[str, dict[str, Any]] = {
    "full": {},
    "quick": dict(label="quick", trials=40, map_trials=3, map_inclinations=(30, 50, 70, 90),
                  map_speeds=(-1, 0, 1, 2, 3, 4), rotorpy_trials=6,
                  sensitivity_trials=20, diag_trials=10, plant_diag_trials=20, rotorpy_diag_trials=4),
    "smoke": dict(label="smoke", trials=3, jobs=1, map_trials=1, map_inclinations=(50, 70), map_speeds=(0, 3),
                  low_inclinations=(10,), ablations=False,
                  rotorpy_trials=1, rotorpy_methods=("ow+tr",), rotorpy_winds=(0.0,), sensitivity_trials=2,
                  diag_trials=2, diag_methods=("ow+tr", "ow+at"), plant_diag_trials=1, rotorpy_diag_trials=0),
}


# --------------------------------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------------------------------

def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def fmt(x: Any, nd: int = 2) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{nd}f}"


def rotorpy_available() -> bool:
    try:
        import rotorpy  # noqa: F401
    except ImportError:
        return False
    return True


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def machine_info() -> dict[str, Any]:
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
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                                check=True).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "lodwlib", "cli", "data"], cwd=ROOT,
                                    capture_output=True, text=True, check=True).stdout.strip())
    except (OSError, subprocess.CalledProcessError):
        pass
    return {
        "platform": platform.platform(), "cpu": cpu, "cpu_count": os.cpu_count(), "python": platform.python_version(),
        "versions": {d: _version(d)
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
    s = summarize(results)
    s["impact_stats"] = impact_stats(results)
    return s


def pair_tests(res: dict[str, list[TrialResult]]) -> list[dict[str, Any]]:
    out = []
    for a, b in PAIRS:
        if a in res and b in res:
            t = mcnemar(outcomes(res[a]), outcomes(res[b]))
            n = len(res[a])
            ra, rb = sum(outcomes(res[a])) / n, sum(outcomes(res[b])) / n
            out.append({"a": a, "b": b, "rate_a": ra, "rate_b": rb, "difference": ra - rb, **t})
    return out


def run_methods(methods: Sequence[str], scenario: Scenario, trials: int, cfg: StudyConfig, plant: str,
                tag: str) -> dict[str, list[TrialResult]]:
    res = {}
    for m in methods:
        t0 = time.perf_counter()
        res[m] = run_trials(m, scenario, trials=trials, seed=cfg.seed, jobs=cfg.jobs, plant=plant)
        k = sum(outcomes(res[m]))
        log(f"  [{tag}] {m:7s} {k}/{trials} in {time.perf_counter() - t0:.0f} s")
    return res


# --------------------------------------------------------------------------------------------------
# diagnostics (run in the workers; the plant swap is undone after every trial)
# --------------------------------------------------------------------------------------------------

def _library() -> Any:
    """The shipped library, opened once per process (the runner's cache; a plain function pickles by value)."""
    from lodwlib.sim.runner import _library as cached

    return cached(None)


def _with_plant(kind: str, fn: Any) -> Any:
    """Run ``fn()`` with the simulation patched for a diagnostic, then restore it.

    ``sagittal_no_drag`` / ``rotorpy_no_aero`` swap ``lodwlib.sim.trial.make_plant``.
    """
    import lodwlib.sim.trial as trial_mod

    original = trial_mod.make_plant
    if kind == "sagittal_no_drag":
        from lodwlib.sim.plant import SagittalParams, SagittalPlant

        trial_mod.make_plant = lambda name, rng: SagittalPlant(SagittalParams(drag=0.0))  # type: ignore[assignment]
    elif kind == "rotorpy_no_aero":
        from lodwlib.sim.rotorpy_plant import RotorPyPlant

        trial_mod.make_plant = lambda name, rng: RotorPyPlant(aero=False)  # type: ignore[assignment]
    elif kind != "none":
        raise ValueError(kind)
    try:
        return fn()
    finally:
        trial_mod.make_plant = original


def diag_plant_trial(kind: str, method: str, scenario: Scenario, seed: int, index: int, plant: str) -> TrialResult:
    """One trial on a diagnostic plant (``kind``: ``sagittal_no_drag`` or ``rotorpy_no_aero``)."""
    return _with_plant(kind, lambda: run_trial(method, scenario, seed, index, _library(), plant=plant))


def diag_logged_trial(method: str, scenario: Scenario, seed: int, index: int, plant: str) -> dict[str, Any]:
    """Run one trial with a log and return where the contact point was w.r.t. the true surface plane.

    ``d`` is the contact point's distance to the surface plane along ``Z_s`` (positive: outside, not yet
    touching).  ``plan_end`` is the end of the last solved plan (a complementary step keeps that end time).
    """
    lg = TrialLog()
    r = run_trial(method, scenario, seed, index, _library(), plant=plant, log=lg)
    z_s, y_s = surface_frame(scenario.inclination)
    off = _library().spec.scan.contact_offset
    t = np.array(lg.t)
    q = np.array(lg.quad)
    s = np.array(lg.surface)
    roll = np.array(lg.roll)
    b3 = np.stack([np.zeros_like(roll), -np.sin(roll), np.cos(roll)], axis=1)
    rel = q[:, 0:3] - off * b3 - s
    d = rel @ z_s
    v_car = np.vstack([np.diff(s, axis=0) * scenario.rate, np.full((1, 3), np.nan)])  # velocity of each period
    vn = (q[:, 3:6] - v_car) @ z_s
    st = np.array(lg.status)
    att = np.flatnonzero(st == "attitude_stage")
    out: dict[str, Any] = {"index": index, "method": method, "success": r.success, "reason": r.reason,
                           "touched": r.impact is not None}
    if att.size == 0 or not lg.plans:
        out["attitude"] = False
        return out
    ka = int(att[0])
    t_end = float(lg.plans[-1][1].end_time)
    d_end = float(np.interp(t_end, t, d))
    kmin = ka + int(np.argmin(d[ka:]))
    finite = np.isfinite(vn)
    out.update({
        "attitude": True, "t_attitude": float(t[ka]), "t_plan_end": t_end, "d_attitude": float(d[ka]),
        "d_plan_end": d_end, "vn_plan_end": float(np.interp(t_end, t[finite], vn[finite])),
        "closest_d": float(d[kmin]), "closest_after_end": float(t[kmin] - t_end),
        "closest_p_ry": float(rel[kmin] @ y_s),
    })
    return out


def _parallel(fn: Any, tasks: list[tuple], jobs: int) -> list[Any]:
    from lodwlib._parallel import parallel_map

    try:  # functions of this script travel by value (it may be loaded under any module name)
        from joblib.externals import cloudpickle

        cloudpickle.register_pickle_by_value(sys.modules[fn.__module__])
    except (ImportError, AttributeError, KeyError, ValueError):
        pass
    return list(parallel_map(fn, tasks, jobs=jobs))


def summarize_logged(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Aggregate :func:`diag_logged_trial` rows of one method."""
    att = [r for r in rows if r.get("attitude")]

    def stats(key: str, sel: list[dict[str, Any]]) -> dict[str, float] | None:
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
    """
    a = GRAVITY * (1.0 - math.cos(phi_s))
    return {"normal_deceleration": a, "touch_max_d": v_n * v_n / (2 * a),
            "box_min_d": (v_n * v_n - lo * lo) / (2 * a), "box_max_d": (v_n * v_n - hi * hi) / (2 * a)}


# --------------------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------------------

def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fig_plannercomp(res: dict[str, list[TrialResult]], figdir: str) -> list[str]:
    plt = _plt()
    planners = [("OW (ow+at)", res["ow+at"]), ("TE (te+at)", res["te+at"])]
    allv = [v for _, rr in planners for r in rr for v in r.solved_tf]
    top = max([1.0] + allv)
    bins = np.arange(0.0, top + 0.2, 0.2)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), sharey=True)
    for ax, (name, rr) in zip(axes, planners, strict=True):
        v = np.array([x for r in rr for x in r.solved_tf], dtype=float)
        w = np.full(v.size, 100.0 / max(v.size, 1))
        ax.hist(v, bins=bins, weights=w, color="tab:blue" if "OW" in name else "tab:orange", edgecolor="k", lw=0.3)
        ax.set_title(f"{name}: {v.size} solved trajectories, {len(rr)} trials")
        ax.set_xlabel("duration T_f of a solved trajectory (s)")
    axes[0].set_ylabel("share of solved trajectories (%)")
    fig.tight_layout()
    a = os.path.join(figdir, "plannercomp_a_durations.png")
    fig.savefig(a, dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5.2, 4))
    for (name, rr), c in zip(planners, ("tab:blue", "tab:orange"), strict=True):
        tf = np.array([r.min_tf for r in rr], dtype=float)
        dis = np.array([r.min_dis for r in rr], dtype=float)
        ok = np.isfinite(tf) & np.isfinite(dis)
        ax.scatter(tf[ok], dis[ok], s=9, alpha=0.5, color=c, label=f"{name} (n={int(ok.sum())})")
        if ok.any():
            ax.axvline(tf[ok].mean(), color=c, ls="--", lw=1)
            ax.axhline(dis[ok].mean(), color=c, ls="--", lw=1)
    ax.set_xlabel("min T_f (s): time-to-go of the last solved trajectory")
    ax.set_ylabel("min Dis (m): distance then")
    ax.set_title("Last solved trajectory per trial (dashed: means)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    b = os.path.join(figdir, "plannercomp_b_min_tf_dis.png")
    fig.savefig(b, dpi=120)
    plt.close(fig)
    return [a, b]


def ocp_index(res: dict[str, list[TrialResult]]) -> int:
    """The rule: the first trial index whose OW+TR and OW+AT outcomes differ, else 0."""
    for i, (x, y) in enumerate(zip(outcomes(res["ow+tr"]), outcomes(res["ow+at"]), strict=True)):
        if x != y:
            return i
    return 0


def fig_ocpcomp(index: int, cfg: StudyConfig, figdir: str) -> tuple[str, dict[str, Any]]:
    plt = _plt()
    sc = Scenario()
    z_s, y_s = surface_frame(sc.inclination)
    off = _library().spec.scan.contact_offset
    mass = SagittalParams().mass
    runs = {}
    for m in ("ow+tr", "ow+at"):
        lg = TrialLog()
        r = run_trial(m, sc, cfg.seed, index, _library(), log=lg)
        runs[m] = (r, lg)
    st = np.array(runs["ow+tr"][1].status)
    att = np.flatnonzero(st == "attitude_stage")
    t_att = float(np.array(runs["ow+tr"][1].t)[att[0]]) if att.size else float(runs["ow+tr"][1].t[-1])
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), sharex=True)
    info: dict[str, Any] = {"index": index}
    for m, ls in (("ow+tr", "-"), ("ow+at", "--")):
        r, lg = runs[m]
        t = np.array(lg.t) - t_att
        q = np.array(lg.quad)
        s = np.array(lg.surface)
        roll = np.array(lg.roll)
        b3 = np.stack([np.zeros_like(roll), -np.sin(roll), np.cos(roll)], axis=1)
        rel = q[:, 0:3] - off * b3 - s
        v_car = np.vstack([np.diff(s, axis=0) * sc.rate, np.full((1, 3), np.nan)])
        vrel = q[:, 3:6] - v_car
        sel = (t >= -0.3) & (t <= 0.6)
        lab = f"{m.upper()} ({'S' if r.success else 'F'}: {r.reason})"
        axes[0, 0].plot(t[sel], np.array(lg.thrust)[sel] / mass, ls, color="k", label=lab)
        axes[0, 1].plot(t[sel], q[sel, 4], ls, color="tab:blue", label=f"v_y {m}")
        axes[0, 1].plot(t[sel], q[sel, 5], ls, color="tab:red", label=f"v_z {m}")
        axes[1, 0].plot(t[sel], rel[sel] @ y_s, ls, color="tab:green", label=f"p_ry {m}")
        axes[1, 0].plot(t[sel], rel[sel] @ z_s, ls, color="tab:purple", label=f"normal distance {m}")
        axes[1, 1].plot(t[sel], vrel[sel] @ y_s, ls, color="tab:green", label=f"v_r_tau {m}")
        axes[1, 1].plot(t[sel], vrel[sel] @ z_s, ls, color="tab:purple", label=f"v_rn {m}")
        if r.impact is not None:
            t_imp = r.impact["time"] + (float(np.array(lg.t)[np.flatnonzero(np.array(lg.status) != "following")[0]])
                                        - t_att)
            for ax in axes.flat:
                ax.axvline(t_imp, color="k", ls=ls, lw=0.8)
        if lg.plans:
            axes[0, 0].axvline(lg.plans[-1][1].end_time - t_att, color="grey", ls=":", lw=1)
        info[m] = {"success": r.success, "reason": r.reason, "impact": r.impact}
    for lo_hi, color in ((SUCCESS_BOX["v_r_tau"], "green"), (SUCCESS_BOX["v_rn"], "purple")):
        axes[1, 1].axhspan(*lo_hi, color=color, alpha=0.08)
    axes[1, 0].axhspan(*SUCCESS_BOX["p_ry"], color="green", alpha=0.08)
    axes[1, 0].axhline(0.0, color="k", lw=0.5)
    axes[0, 0].set_ylabel("thrust / m (m/s^2)")
    axes[0, 1].set_ylabel("quadrotor velocity (m/s)")
    axes[1, 0].set_ylabel("contact point rel. surface (m)")
    axes[1, 1].set_ylabel("relative velocity (m/s)")
    for ax in axes[1]:
        ax.set_xlabel("time since the attitude stage began (s); black lines: impact")
    for ax in axes.flat:
        ax.legend(fontsize=7)
        ax.axvline(0.0, color="grey", lw=0.5)
    fig.suptitle(f"Sagittal trial {index}: with TR (solid) and without (AT, dashed); dotted: end of the plan")
    fig.tight_layout()
    path = os.path.join(figdir, "ocpcomp_trial.png")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path, info


def fig_maps(maps: dict[str, Any], cfg: StudyConfig, figdir: str) -> str:
    plt = _plt()
    incl, speeds = maps["inclinations"], maps["speeds"]
    fig, axes = plt.subplots(1, len(MAP_METHODS), figsize=(5.2 * len(MAP_METHODS), 4.2), squeeze=False)
    im = None
    for ax, m in zip(axes[0], MAP_METHODS, strict=True):
        rate = np.array(maps[m]["rate"], dtype=float)
        im = ax.imshow(rate, origin="lower", vmin=0.0, vmax=1.0, cmap="viridis", aspect="auto",
                       extent=(-0.5, len(speeds) - 0.5, -0.5, len(incl) - 0.5))
        for i in range(len(incl)):
            for j in range(len(speeds)):
                ax.text(j, i, f"{rate[i, j]:.2f}", ha="center", va="center", fontsize=8,
                        color="w" if rate[i, j] < 0.6 else "k")
        ax.set_xticks(range(len(speeds)), [f"{v:g}" for v in speeds])
        ax.set_yticks(range(len(incl)), [f"{v:g}" for v in incl])
        ax.set_xlabel("car speed (m/s)")
        ax.set_ylabel("inclination (deg)")
        ax.set_title(f"{m.upper()}: success rate, {maps['trials_per_cell']} trials/cell")
        if 70 in incl and 3 in speeds:
            i, j = list(incl).index(70), list(speeds).index(3)
            ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, ec="r", lw=2))
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.9)
    path = os.path.join(figdir, "success_maps.png")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------------------------------
# the study
# --------------------------------------------------------------------------------------------------

def run_maps(cfg: StudyConfig) -> dict[str, Any]:
    out: dict[str, Any] = {"inclinations": list(cfg.map_inclinations), "speeds": list(cfg.map_speeds),
                           "trials_per_cell": cfg.map_trials}
    for m in MAP_METHODS:
        rate, reasons, never, ci = [], [], [], []
        for inc in cfg.map_inclinations:
            row, rrow, nrow, crow = [], [], [], []
            for v in cfg.map_speeds:
                rr = run_trials(m, Scenario(inclination_deg=float(inc), speed=float(v)), trials=cfg.map_trials,
                                seed=cfg.seed, jobs=cfg.jobs)
                k = sum(outcomes(rr))
                row.append(k / len(rr))
                crow.append(list(wilson_interval(k, len(rr))))
                s = summarize(rr)
                rrow.append(s["failures_by_reason"])
                nrow.append(sum(1 for r in rr if not math.isfinite(r.min_tf)))
            rate.append(row)
            reasons.append(rrow)
            never.append(nrow)
            ci.append(crow)
            log(f"  [map] {m} {inc:g} deg: " + " ".join(f"{x:.2f}" for x in row))
        out[m] = {"rate": rate, "ci95": ci, "failures_by_reason": reasons, "never_planned": never}
    # below the map: what happens at small inclinations (frozen speed), the same trials per cell
    out["low_inclination"] = {}
    for m in MAP_METHODS:
        for inc in cfg.low_inclinations:
            rr = run_trials(m, Scenario(inclination_deg=float(inc)), trials=cfg.map_trials, seed=cfg.seed,
                            jobs=cfg.jobs)
            s = summarize(rr)
            out["low_inclination"].setdefault(m, {})[f"{inc:g}"] = {
                "successes": s["successes"], "trials": s["trials"], "failures_by_reason": s["failures_by_reason"],
                "never_planned": sum(1 for r in rr if not math.isfinite(r.min_tf)),
                "statuses": _sum_statuses(rr)}
            log(f"  [low inclination] {m} {inc:g} deg: {s['successes']}/{s['trials']}")
    return out


def _sum_statuses(rr: Sequence[TrialResult]) -> dict[str, int]:
    tot: dict[str, int] = {}
    for r in rr:
        for k, v in r.statuses.items():
            tot[k] = tot.get(k, 0) + v
    return tot


def low_incl_text(mp: dict[str, Any]) -> str:
    low = mp.get("low_inclination") or {}
    if not low:
        return ""
    parts = []
    for m, cells in low.items():
        parts.append(f"{m.upper()} " + ", ".join(
            f"{inc} deg: {c['successes']}/{c['trials']}"
            + (f" ({'; '.join(f'{k} {v}' for k, v in c['failures_by_reason'].items())})" if c["failures_by_reason"]
               else "") + (f", {c['never_planned']} never solved a plan" if c["never_planned"] else "")
            for inc, c in cells.items()))
    return (" Below the map, at the frozen speed (3 m/s), the same number of trials per inclination: "
            + "; ".join(parts) + ".")


def evaluate_goals(summ: dict[str, Any], tests: list[dict[str, Any]], plant: str) -> list[dict[str, Any]]:
    rate = {m: s["success_rate"] for m, s in summ.items()}
    goals = []
    t = next((x for x in tests if x["a"] == "ow+tr" and x["b"] == "te+at"), None)
    if t is not None:
        ok = t["difference"] >= 0.30 and t["p_value"] < 0.01
        goals.append({"goal": "OW+TR beats TE+AT by >= 30 points with McNemar p < 0.01", "plant": plant,
                      "measured": f"{100 * t['difference']:+.1f} points (OW+TR {100 * t['rate_a']:.1f} %, "
                                  f"TE+AT {100 * t['rate_b']:.1f} %), p = {t['p_value']:.2g}",
                      "status": "PASS" if ok else "MISS"})
    if all(m in rate for m in ("ow+tr", "ow+at", "te+at")):
        ok = rate["ow+tr"] >= rate["ow+at"] >= rate["te+at"]
        sig = {f"{x['a']} vs {x['b']}": x["p_value"] for x in tests
               if (x["a"], x["b"]) in (("ow+tr", "ow+at"), ("ow+at", "te+at"))}
        goals.append({"goal": "OW+TR >= OW >= TE (as in the paper)", "plant": plant,
                      "measured": f"{100 * rate['ow+tr']:.1f} % >= {100 * rate['ow+at']:.1f} % >= "
                                  f"{100 * rate['te+at']:.1f} % (McNemar " +
                                  ", ".join(f"{k}: p = {v:.2g}" for k, v in sig.items()) + ")",
                      "status": ("PASS (trivially: all 0 %)" if ok and rate["ow+tr"] == 0.0 else "PASS") if ok
                      else "MISS"})
    if "ow+tr" in summ and plant == "sagittal":
        s = summ["ow+tr"]
        goals.append({"goal": "OW+TR success >= 90 % at the frozen scenario (sagittal plant)", "plant": plant,
                      "measured": f"{100 * s['success_rate']:.1f} % ({s['successes']}/{s['trials']}, Wilson 95 % "
                                  f"{100 * s['ci95'][0]:.1f}-{100 * s['ci95'][1]:.1f} %)",
                      "status": "PASS" if s["success_rate"] >= 0.90 else "MISS"})
    if "oracle" in summ:
        s = summ["oracle"]
        t2 = next((x for x in tests if x["a"] == "oracle" and x["b"] == "ow+tr"), None)
        extra = f"; oracle - OW+TR = {100 * t2['difference']:+.1f} points, p = {t2['p_value']:.2g}" if t2 else ""
        goals.append({"goal": "the oracle's rate (information bound of the planner; reported)", "plant": plant,
                      "measured": f"{100 * s['success_rate']:.1f} % ({s['successes']}/{s['trials']}, Wilson 95 % "
                                  f"{100 * s['ci95'][0]:.1f}-{100 * s['ci95'][1]:.1f} %){extra}",
                      "status": "REPORTED"})
    return goals


def run_study(cfg: StudyConfig, out: str) -> dict[str, Any]:
    figdir = os.path.join(out, "figures")
    os.makedirs(figdir, exist_ok=True)
    wall: dict[str, float] = {}
    t_all = time.perf_counter()
    R: dict[str, Any] = {"config": dataclasses.asdict(cfg), "machine": machine_info(), "wall_time_s": wall,
                         "command": "python scripts/reproduce_paper.py " + " ".join(sys.argv[1:])
                         if os.path.basename(sys.argv[0]) == "reproduce_paper.py" else None}
    with open(PAPER_JSON) as f:
        R["paper"] = json.load(f)
    sc = Scenario()
    R["scenario"] = dataclasses.asdict(sc)

    log(f"Tables I-II, sagittal plant: {len(cfg.methods)} methods x {cfg.trials} paired trials, jobs={cfg.jobs}")
    t0 = time.perf_counter()
    sag = run_methods(cfg.methods, sc, cfg.trials, cfg, "sagittal", "sagittal")
    wall["tables_sagittal"] = time.perf_counter() - t0
    R["sagittal"] = {m: full_summary(r) for m, r in sag.items()}
    R["sagittal_outcomes"] = {m: outcomes(r) for m, r in sag.items()}
    R["sagittal_mcnemar"] = pair_tests(sag)
    R["goals"] = evaluate_goals(R["sagittal"], R["sagittal_mcnemar"], "sagittal")

    t0 = time.perf_counter()
    figs = {}
    if "ow+at" in sag and "te+at" in sag:
        figs["plannercomp_a"], figs["plannercomp_b"] = fig_plannercomp(sag, figdir)
        R["solved_tf"] = {m: {"n": sum(len(r.solved_tf) for r in sag[m]),
                              "mean": float(np.mean([x for r in sag[m] for x in r.solved_tf] or [np.nan])),
                              "min": float(np.min([x for r in sag[m] for x in r.solved_tf] or [np.nan])),
                              "max": float(np.max([x for r in sag[m] for x in r.solved_tf] or [np.nan]))}
                          for m in ("ow+at", "te+at")}
    if "ow+tr" in sag and "ow+at" in sag:
        idx = ocp_index(sag)
        figs["ocpcomp"], R["ocp_trial"] = fig_ocpcomp(idx, cfg, figdir)
    wall["figures"] = time.perf_counter() - t0

    if cfg.map_trials > 0:
        n_cells = len(cfg.map_inclinations) * len(cfg.map_speeds)
        log(f"Success-rate maps: {n_cells} cells x {cfg.map_trials} trials x {len(MAP_METHODS)} methods")
        t0 = time.perf_counter()
        R["maps"] = run_maps(cfg)
        figs["maps"] = fig_maps(R["maps"], cfg, figdir)
        wall["maps"] = time.perf_counter() - t0
    R["figures"] = {k: os.path.relpath(v, out) for k, v in figs.items()}

    R["rotorpy"] = {}
    if cfg.rotorpy_trials > 0 and rotorpy_available():
        t0 = time.perf_counter()
        for w in cfg.rotorpy_winds:
            log(f"RotorPy, wind {w:g} m/s: {len(cfg.rotorpy_methods)} methods x {cfg.rotorpy_trials} trials")
            rp = run_methods(cfg.rotorpy_methods, Scenario(wind=float(w)), cfg.rotorpy_trials, cfg, "rotorpy",
                             f"rotorpy wind {w:g}")
            summ = {m: full_summary(r) for m, r in rp.items()}
            tests = pair_tests(rp)
            R["rotorpy"][f"{w:g}"] = {"wind": w, "summaries": summ, "mcnemar": tests,
                                      "outcomes": {m: outcomes(r) for m, r in rp.items()},
                                      "goals": evaluate_goals(summ, tests, f"rotorpy, wind {w:g} m/s")}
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
        log(f"Sensitivity: attitude_lead = 0, {cfg.sensitivity_trials} trials per method")
        sens = run_methods(cfg.methods, Scenario(attitude_lead=0.0), cfg.sensitivity_trials, cfg, "sagittal",
                           "lead 0")
        R["sensitivity_attitude_lead_0"] = {"summaries": {m: summarize(r) for m, r in sens.items()},
                                            "mcnemar": pair_tests(sens)}
        wall["sensitivity"] = time.perf_counter() - t0

    # diagnostics last (they swap the plant inside the workers, restored after every trial)
    run_diagnostics(cfg, R)
    wall["total"] = time.perf_counter() - t_all
    return R


#: Ablations of the disturbance observer's use in the attitude stage: (method, Scenario changes, label).
ABLATIONS = (
    ("ow+tr", {"regulator_disturbance": False}, "OW+TR, paper model (no disturbance in TR)"),
    ("ow+at", {"at_feedforward": True}, "OW+AT + feedforward f_p - m d.b3"),
)


def run_ablations(cfg: StudyConfig, R: dict[str, Any]) -> dict[str, Any]:
    """:data:`ABLATIONS` on the sagittal plant and on RotorPy (wind 0), paired with the study's trials."""
    out: dict[str, Any] = {}
    blocks = [("sagittal", cfg.trials, R.get("sagittal_outcomes", {}))]
    if rotorpy_available() and "0" in R.get("rotorpy", {}):
        blocks.append(("rotorpy", cfg.rotorpy_trials, R["rotorpy"]["0"]["outcomes"]))
    for plant, n, base in blocks:
        rows = []
        for method, changes, label in ABLATIONS:
            if method not in base or "ow+tr" not in base:
                continue
            r = run_methods([method], Scenario(**changes), n, cfg, plant, f"ablation {plant}: {label}")[method]
            got = outcomes(r)
            rows.append({"method": method, "changes": changes, "label": label, "summary": summarize(r),
                         "vs_" + method: mcnemar(got, base[method]), "vs_ow+tr": mcnemar(got, base["ow+tr"])})
        out[plant] = rows
    return out


def ablation_rows(rows: list[dict[str, Any]], base: dict[str, Any]) -> list[str]:
    """Markdown table of one plant's ablations beside the study's rows."""
    L = ["| variant | success | Wilson 95 % | vs the same method as studied | vs OW+TR |", "|---|---|---|---|---|"]
    for m in ("ow+tr", "ow+at"):
        if m in base:
            b = base[m]
            L.append(f"| {m.upper()} (as studied) | {b['successes']}/{b['trials']} = {100 * b['success_rate']:.1f} % | "
                     f"{100 * b['ci95'][0]:.1f}-{100 * b['ci95'][1]:.1f} | | |")
    for row in rows:
        s, t1, t2 = row["summary"], row["vs_" + row["method"]], row["vs_ow+tr"]
        L.append(f"| {row['label']} | {s['successes']}/{s['trials']} = {100 * s['success_rate']:.1f} % | "
                 f"{100 * s['ci95'][0]:.1f}-{100 * s['ci95'][1]:.1f} | "
                 f"{t1['a_only']} won, {t1['b_only']} lost, p = {t1['p_value']:.2g} | "
                 f"{t2['a_only']} won, {t2['b_only']} lost, p = {t2['p_value']:.2g} |")
    return L


#: The diagnostics that patch the simulation inside the worker: (kind, plant, methods).
PATCH_DIAGNOSTICS = (
    ("sagittal_no_drag", "sagittal", ("ow+tr", "ow+at", "te+at", "oracle")),
    ("rotorpy_no_aero", "rotorpy", ("ow+tr", "ow+at", "te+at")),
)


def run_diagnostics(cfg: StudyConfig, R: dict[str, Any]) -> None:
    """Logged trials and patched-simulation diagnostics; baselines are the stored outcomes of ``R``."""
    t0 = time.perf_counter()
    sc = Scenario()
    D: dict[str, Any] = {"terminal_window": terminal_window(sc.inclination, _library().spec.scan.normal_speed,
                                                            *SUCCESS_BOX["v_rn"])}
    if cfg.diag_trials > 0:
        log(f"Diagnostics: {cfg.diag_trials} logged trials per method")
        for plant, methods, n in (("sagittal", cfg.diag_methods, cfg.diag_trials),
                                  ("rotorpy", ("ow+tr",), cfg.rotorpy_diag_trials)):
            if n <= 0 or (plant == "rotorpy" and not rotorpy_available()):
                continue
            for m in methods:
                rows = _parallel(diag_logged_trial, [(m, sc, cfg.seed, i, plant) for i in range(n)], cfg.jobs)
                D.setdefault(f"logged_{plant}", {})[m] = summarize_logged(sorted(rows, key=lambda r: r["index"]))
    base_out = {"sagittal": R.get("sagittal_outcomes", {}), "rotorpy": R.get("rotorpy", {}).get("0", {}).get(
        "outcomes", {})}
    for kind, plant, methods in PATCH_DIAGNOSTICS:
        n = cfg.plant_diag_trials if plant == "sagittal" else cfg.rotorpy_diag_trials
        if n <= 0 or (plant == "rotorpy" and not rotorpy_available()):
            continue
        log(f"Diagnostic {kind}: {n} trials per method")
        rr = {m: sorted(_parallel(diag_plant_trial, [(kind, m, sc, cfg.seed, i, plant) for i in range(n)],
                                  cfg.jobs), key=lambda r: r.seed) for m in methods}
        D[kind] = {"summaries": {m: summarize(r) for m, r in rr.items()}, "baseline": {}, "mcnemar_vs_plant": {}}
        for m in methods:
            base = base_out[plant].get(m)
            if base is not None and len(base) >= n:
                D[kind]["baseline"][m] = int(sum(base[:n]))
                D[kind]["mcnemar_vs_plant"][m] = mcnemar(outcomes(rr[m]), list(base[:n]))
        log("  " + ", ".join(f"{m} {s['successes']}/{n}" for m, s in D[kind]["summaries"].items()))
    R["diagnostics"] = D
    R["wall_time_s"]["diagnostics"] = time.perf_counter() - t0


# --------------------------------------------------------------------------------------------------
# results.md
# --------------------------------------------------------------------------------------------------

def _rate(s: dict[str, Any]) -> str:
    return f"{s['successes']}/{s['trials']} = {100 * s['success_rate']:.1f} % [{100 * s['ci95'][0]:.1f}, " \
           f"{100 * s['ci95'][1]:.1f}]"


def _paper_row(table: dict[str, Any], label: str) -> dict[str, Any] | None:
    row = table.get(label)
    return dict(zip(table["columns"], row, strict=True)) if row else None


def table_rows(summ: dict[str, Any], paper: dict[str, Any], rows: Sequence[tuple[str, str | None]],
               table_key: str | None) -> list[str]:
    """Markdown rows: ours, then the paper's (when it has that row)."""
    head = ["| method | | success (Wilson 95 %) | avg min T_f (s) | avg min Dis (m) | RMS p_ry (m) | "
            "RMSE v_ry (m/s) | RMSE v_rz (m/s) | touched | failures by reason |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    out = list(head)
    for m, plabel in rows:
        s = summ.get(m)
        if s is None:
            continue
        fails = "; ".join(f"{k}: {v}" for k, v in s["failures_by_reason"].items()) or "-"
        out.append(f"| {m.upper()} | sim | {_rate(s)} | {fmt(s['avg_min_tf'])} | {fmt(s['avg_min_dis'])} | "
                   f"{fmt(s['rms_p_ry'], 3)} | {fmt(s['rmse_v_ry'])} | {fmt(s['rmse_v_rz'])} | {s['touched']} | "
                   f"{fails} |")
        p = _paper_row(paper[table_key], plabel) if (table_key and plabel) else None
        if p is not None:
            lo, hi = wilson_interval(int(p["success"]), int(p["trials"]))
            pk, pn = int(p["success"]), int(p["trials"])
            out.append(f"| {plabel} | paper | {pk}/{pn} = {100 * pk / pn:.0f} % "
                       f"[{100 * lo:.0f}, {100 * hi:.0f}] | {fmt(p.get('avg_min_tf_s'))} | "
                       f"{fmt(p.get('avg_min_dis_m'))} | {fmt(p.get('rms_p_ry_m'), 3)} | "
                       f"{fmt(p.get('rmse_v_ry_mps'))} | "
                       f"{fmt(p.get('rmse_v_rz_mps'))} | | |")
    return out


def mcnemar_rows(tests: list[dict[str, Any]]) -> list[str]:
    out = ["| pair (a vs b) | rate a | rate b | a - b (points) | a only | b only | exact McNemar p |",
           "|---|---|---|---|---|---|---|"]
    for t in tests:
        out.append(f"| {t['a'].upper()} vs {t['b'].upper()} | {100 * t['rate_a']:.1f} % | {100 * t['rate_b']:.1f} % | "
                   f"{100 * t['difference']:+.1f} | {t['a_only']} | {t['b_only']} | {t['p_value']:.2g} |")
    return out


def impact_rows(summ: dict[str, Any]) -> list[str]:
    out = ["| method | touched | p_ry mean +- std (m) | v_r_tau mean +- std (m/s) | v_rn mean +- std (m/s) | "
           "phi error mean +- std (rad) | box violations among touched | never solved a plan |",
           "|---|---|---|---|---|---|---|---|"]
    for m, s in summ.items():
        st = s["impact_stats"]

        def ms(key: str, nd: int = 2, st: dict[str, Any] = st) -> str:
            v = st[key]
            return "-" if v is None else f"{v['mean']:+.{nd}f} +- {v['std']:.{nd}f}"

        viol = "; ".join(f"{k}: {v}" for k, v in st["violations"].items()) or "-"
        out.append(f"| {m.upper()} | {st['touched']} | {ms('p_ry', 3)} | {ms('v_r_tau')} | {ms('v_rn')} | "
                   f"{ms('phi_error', 3)} | {viol} | {st['never_planned']} |")
    return out


def render_markdown(R: dict[str, Any]) -> str:
    cfg = R["config"]
    paper = R["paper"]
    sag = R["sagittal"]
    wall = R["wall_time_s"]
    mach = R["machine"]
    L: list[str] = []
    add = L.append
    add("# Reproduction of the paper's Section V (Tables I-II, Figs. plannercomp and ocpcomp)")
    add("")
    add("Generated by `scripts/reproduce_paper.py` from `results.json` (same directory). The simulation is "
        "`lodwlib.sim` (see `docs/simulation.md`): the frozen default `Scenario()` (70 deg window at 1.2 m on a "
        "car reaching 3 m/s, detection noise U(+-0.1) m, velocity fluctuation U(+-0.3)/U(+-0.1) m/s, 30 Hz), "
        "identical for every method. Trial `i` has the same car, noise and wind for every method (seed "
        f"{cfg['seed']}), so every difference is paired and tested with the exact McNemar test.")
    add("")
    if cfg["label"] != "full":
        add(f"**This is a `{cfg['label']}` run (reduced sizes); the numbers are not the study's.**")
        add("")
    add("## How to reproduce")
    add("")
    add("```bash")
    add("pip install -e '.[rotorpy,plot]'            # or the test extra, which has both")
    add("python scripts/reproduce_paper.py           # full study (this document), --jobs 2 by default")
    add("python scripts/reproduce_paper.py --quick   # reduced sizes, < 5 min on 2 cores, to a temp directory")
    add("python scripts/reproduce_paper.py --render-only   # rewrite results.md from results.json")
    add("python -m pytest tests/test_reproduce.py    # the CI smoke test (a few trials)")
    add("```")
    add("")
    add(f"Sizes of this run: {cfg['trials']} paired trials per method on the sagittal plant "
        f"({', '.join(cfg['methods'])}); maps {len(cfg['map_inclinations'])} inclinations x "
        f"{len(cfg['map_speeds'])} speeds x {cfg['map_trials']} trials per cell per method; RotorPy "
        f"{cfg['rotorpy_trials']} trials per method ({', '.join(cfg['rotorpy_methods'])}) at each wind "
        f"({', '.join(f'{w:g}' for w in cfg['rotorpy_winds'])} m/s); sensitivity {cfg['sensitivity_trials']} "
        f"trials per method; diagnostics {cfg['diag_trials']} logged trials per method, "
        f"{cfg['plant_diag_trials']} (sagittal) and {cfg['rotorpy_diag_trials']} (RotorPy) per method on "
        "the diagnostic plants.")
    add("")
    add(f"Machine: {mach['cpu']} ({mach['cpu_count']} cores), {mach['platform']}, Python {mach['python']}; "
        + ", ".join(f"{k} {v}" for k, v in mach["versions"].items() if v) +
        f"; commit `{mach['git_commit']}`" + (" (lodwlib/cli/data modified)" if mach["lodwlib_tree_modified"] else "")
        + f"; run {mach['date_utc']} UTC.")
    add("")
    add("Wall time (s, 2 worker processes): " + ", ".join(f"{k} {v:.0f}" for k, v in wall.items()) + ".")
    add("")
    for note in R.get("notes", []):
        add(f"Note: {note}.")
        add("")

    add("## Table I: planner, OW vs TE (sagittal plant)")
    add("")
    add("OW is `ow+at`, TE is `te+at` (attitude tracking without thrust regulation in both, as in the paper's "
        "Table I). Success with its Wilson 95 % interval (also for the paper's 10 trials). Avg min T_f / min Dis: "
        "time-to-go and distance to the contact point when the last feasible trajectory was solved. RMS p_ry, "
        "RMSE v_ry / v_rz (about the centres 0.6 and -1.25 m/s of the allowed ranges) over the trials that "
        "touched the surface plane (`touched`).")
    add("")
    L.extend(table_rows(sag, paper, [("ow+at", "OW"), ("te+at", "TE")], "table_I_planner"))
    add("")
    add("## Table II: thrust, OW+TR vs OW (sagittal plant)")
    add("")
    L.extend(table_rows(sag, paper, [("ow+tr", "OW+TR"), ("ow+at", "OW")], "table_II_thrust"))
    add("")
    add("The paper's Table II has no min Dis column. Beyond the paper: TE+TR (TE planner with thrust "
        "regulation) and the oracle (OW+TR told the true current surface position and velocity):")
    add("")
    L.extend(table_rows(sag, paper, [("te+tr", None), ("oracle", None)], None))
    add("")
    add("### McNemar tests of the paired differences (sagittal)")
    add("")
    L.extend(mcnemar_rows(R["sagittal_mcnemar"]))
    add("")
    add("`a only` / `b only`: trials that only a / only b perched; the two-sided exact binomial test on them.")
    add("")
    add("### Impact statistics (sagittal)")
    add("")
    add("Over the trials whose contact point crossed the surface plane; the box is p_ry in [-0.15, 0.15] m, "
        "v_r_tau in [-1, 2.2], v_rn in [-2, -0.5] m/s, phi error in [-0.31, 0.31] rad.")
    add("")
    L.extend(impact_rows(sag))
    add("")

    add("## Goals (issue 5)")
    add("")
    add("| goal | plant | measured | status |")
    add("|---|---|---|---|")
    for g in R["goals"]:
        add(f"| {g['goal']} | {g['plant']} | {g['measured']} | **{g['status']}** |")
    for block in R.get("rotorpy", {}).values():
        for g in block["goals"]:
            if "90" not in g["goal"]:
                add(f"| {g['goal']} | {g['plant']} | {g['measured']} | {g['status']} |")
    add("")
    add("The scenario was not changed for any method; shortfalls are explained under *What limits the numbers*.")
    add("")

    add("## Figures")
    add("")
    figs = R.get("figures", {})
    if "plannercomp_a" in figs:
        st = R.get("solved_tf", {})
        add("**Fig. plannercomp (a)**: the durations T_f of every solved trajectory, as a share of each "
            "planner's solved trajectories (" + ", ".join(
                f"{m}: {v['n']} solved, T_f {v['min']:.2f}-{v['max']:.2f} s" for m, v in st.items()) + ").")
        add("")
        add(f"![solved durations]({figs['plannercomp_a']})")
        add("")
        add("**Fig. plannercomp (b)**: min T_f vs min Dis per trial (dashed: means).")
        add("")
        add(f"![min T_f vs min Dis]({figs['plannercomp_b']})")
        add("")
    if "ocpcomp" in figs:
        o = R["ocp_trial"]
        add(f"**Fig. ocpcomp**: trial {o['index']} with TR (OW+TR, solid) and without (OW+AT, dashed). Rule: the "
            "first trial index whose OW+TR and OW+AT outcomes differ (else 0); both runs are identical until the "
            f"attitude stage (t = 0). OW+TR: {o['ow+tr']['reason']}; OW+AT: {o['ow+at']['reason']}.")
        add("")
        add(f"![thrust and velocities with and without TR]({figs['ocpcomp']})")
        add("")
    if "maps" in R:
        mp = R["maps"]
        lo, hi = wilson_interval(mp["trials_per_cell"] // 2, mp["trials_per_cell"])
        add(f"**Success-rate maps**: inclination {mp['inclinations'][0]}-{mp['inclinations'][-1]} deg x car speed "
            f"{mp['speeds'][0]} to {mp['speeds'][-1]} m/s, {mp['trials_per_cell']} paired trials per cell (the same "
            "seeds in every cell and for both methods), every other parameter the frozen scenario's; the red "
            "box is the frozen scenario (70 deg, 3 m/s). The Wilson half-width of one cell is up to about "
            f"{50 * (hi - lo):.0f} points.")
        add("")
        add(f"![success-rate maps]({figs['maps']})")
        add("")
        add(map_reasons(mp))
        add("")

    if R.get("rotorpy"):
        add("## RotorPy plant (Tables I-II rows)")
        add("")
        add("RotorPy's multirotor model (AscTec Hummingbird, 0.5 kg, rotor dynamics, aerodynamic drag, "
            "`cmd_ctatt`), driven by the same controllers; `Scenario(wind=2.0)` is a 2 m/s mean headwind with "
            "RotorPy gusts. Paper rows as above for reference (the paper used Gazebo).")
        add("")
        for w, block in R["rotorpy"].items():
            add(f"### RotorPy, wind {w} m/s")
            add("")
            rows = [(m, PAPER_LABEL.get(m) if m in ("ow+at", "te+at") else None) for m in block["summaries"]]
            L.extend(table_rows(block["summaries"], paper, rows, "table_I_planner"))
            add("")
            if block["mcnemar"]:
                L.extend(mcnemar_rows(block["mcnemar"]))
                add("")
            L.extend(impact_rows(block["summaries"]))
            add("")
    elif R.get("rotorpy_skipped"):
        add(f"RotorPy: skipped ({R['rotorpy_skipped']}).")
        add("")

    if R.get("ablations"):
        add("## Ablations: the disturbance estimate in the attitude stage")
        add("")
        add("Every method's tracking controller subtracts the disturbance observer's estimate `d` (drag, wind). "
            "In the attitude stage TR's model also holds `d` constant over its horizon, while the paper's AT "
            "(`f = f_p`) cannot use it. Two variants, paired with the study's trials (`Scenario` flags, nothing "
            "else changed): TR without `d` in its model (the paper's model), and AT that cancels `d` along the "
            "body axis. Wins and losses are trials where only the variant, or only the compared row, succeeded.")
        add("")
        bases = {"sagittal": R["sagittal"], "rotorpy": R.get("rotorpy", {}).get("0", {}).get("summaries", {})}
        for plant, rows in R["ablations"].items():
            add(f"### {'Sagittal plant' if plant == 'sagittal' else 'RotorPy, wind 0 m/s'}")
            add("")
            L.extend(ablation_rows(rows, bases[plant]))
            add("")

    add(render_caveats(R))
    return "\n".join(L) + "\n"


def map_reasons(mp: dict[str, Any]) -> str:
    """One paragraph: the dominant failure per method over the map, and the cells where no plan was solved."""
    parts = []
    for m in MAP_METHODS:
        if m not in mp:
            continue
        total: dict[str, int] = {}
        for row in mp[m]["failures_by_reason"]:
            for cell in row:
                for k, v in cell.items():
                    total[k] = total.get(k, 0) + v
        never = sum(sum(r) for r in mp[m]["never_planned"])
        rate = np.array(mp[m]["rate"], dtype=float)
        best = np.unravel_index(int(np.argmax(rate)), rate.shape)
        parts.append(f"{m.upper()}: mean over the map {100 * rate.mean():.1f} %, best cell "
                     f"{100 * rate[best]:.0f} % at {mp['inclinations'][best[0]]} deg / {mp['speeds'][best[1]]} m/s; "
                     "failures " + ", ".join(f"{k} {v}" for k, v in sorted(total.items(), key=lambda kv: -kv[1]))
                     + f"; trials that never solved a plan: {never}.")
    return "Failures over the whole map: " + " ".join(parts)


def render_caveats(R: dict[str, Any]) -> str:
    """What limits the numbers, what the simulation does not model; measured numbers from ``R``."""
    sag = R["sagittal"]
    D = R.get("diagnostics", {})
    L: list[str] = ["## Caveats", ""]
    add = L.append
    tw = D.get("terminal_window")
    add("### What limits the numbers")
    add("")
    if tw:
        add(f"1. **The terminal window along the surface normal is about 10 cm wide on the late side.** Eq. (1) ends "
            f"every plan at thrust `m g` and roll `phi_s`, where the relative acceleration along `Z_s` is "
            f"`g (1 - cos phi_s)` = {tw['normal_deceleration']:.2f} m/s^2 away from the surface (70 deg). In the "
            "attitude stage there is no position feedback: a contact point that is still `d` outside the plane when "
            "the plan ends, arriving at `v_n` = 1.25 m/s, touches only if `d` < "
            f"{100 * tw['touch_max_d']:.1f} cm and lands inside the box (`v_rn` <= -0.5 m/s) only if `d` < "
            f"{100 * tw['box_max_d']:.1f} cm (on the early side `v_rn` >= -2 m/s allows {100 * -tw['box_min_d']:.1f} "
            "cm). The trials that miss this window are the `hit the ground` and `v_rn` failures in the tables.")
    lg = D.get("logged_sagittal", {})
    if lg:
        rows = []
        for m, s in lg.items():
            de = s.get("d_plan_end")
            da = s.get("d_attitude")
            ok, bad = s.get("d_plan_end_success"), s.get("d_plan_end_failed")
            rows.append(f"| {m.upper()} | {s['trials']} | {fmt(100 * da['mean'], 1) if da else '-'} | "
                        f"{fmt(100 * de['mean'], 1) if de else '-'} +- {fmt(100 * de['std'], 1) if de else '-'} | "
                        f"{fmt(100 * ok['mean'], 1) if ok else '-'} | "
                        f"{fmt(100 * bad['mean'], 1) if bad else '-'} | "
                        f"{s['untouched']} | "
                        + (f"{100 * s['untouched_closest_d']['min']:.1f}-"
                           f"{100 * s['untouched_closest_d']['max']:.1f} cm, "
                           f"{s['untouched_closest_after_end']['mean']:.2f} s after the plan's end"
                           if s["untouched_closest_d"] else "-") + " |")
        add("")
        add("   Logged trials (the first trials of the study, re-run with `TrialLog`; `d` is the contact point's "
            "distance to the true surface plane along `Z_s`, positive outside):")
        add("")
        add("   | method | trials | mean d at the attitude-stage entry (cm) | d when the plan ends (cm), mean +- std "
            "| mean d, successes | mean d, failures | never touched | their closest approach |")
        add("   |---|---|---|---|---|---|---|---|")
        L.extend("   " + r for r in rows)
        add("")
        add("   The contact point is on average several cm outside the plane when the plan ends (a systematic "
            "lag) with a spread of the same order as the window: the target (predicted 0.25 s ahead from "
            "+-0.1 m detections of a car whose velocity jumps by up to +-0.3 m/s every 1/30 s) and the tracking "
            "error both enter. The trials that never touched stopped short of the plane (closest approach in the "
            "last column) after their plan had ended, then sank to the ground: see caveat 3.")
    nd = D.get("sagittal_no_drag")
    if nd:
        s0 = nd["summaries"]
        n = next(iter(s0.values()))["trials"]
        base = nd["baseline"]
        add("")
        add("2. **Drag.** The sagittal plant has a linear drag of "
            "0.05 kg/s (about 0.3 m/s^2 at the 6-7 m/s of the approach). Every method's tracking subtracts the "
            "disturbance observer's estimate of it; in the attitude stage (no position feedback) only TR's model "
            "uses the estimate, and AT flies `f_p` open loop. Diagnostic, same trials "
            f"(the first {n}), the same controllers, the plant swapped for `SagittalParams(drag=0)`: "
            + "; ".join(f"{m.upper()} {s0[m]['successes']}/{n} without drag vs {base[m]}/{n} with "
                        f"(McNemar p = {nd['mcnemar_vs_plant'][m]['p_value']:.2g})" if m in base
                        else f"{m.upper()} {s0[m]['successes']}/{n}" for m in s0) + ". This is a diagnostic, "
            "not a result: the frozen plant keeps its drag.")
    add("")
    add("3. **`hit the ground` means *never reached the surface*.** After the frozen plan ends, `run_trial` "
        "stays in the attitude stage and keeps commanding the plan's final roll (`phi_s`) and its final thrust "
        "`f_p = m g` (the trajectory is extrapolated past its end; TR adds no `f_o` once the plan has ended), so "
        "a quadrotor that stopped short of "
        "the plane sinks 1.2 m and the trial ends as `hit the ground`, ~0.6 s after the plan's end (the paper "
        "commands a hover once a failure is detected). It is a failure either way, so the rates are unaffected, "
        "but the reason hides the cause (a miss on the short side of the normal window), and `RMS p_ry`, "
        "`RMSE v_ry/v_rz` only cover the trials that touched.")
    te, ow = sag.get("te+at"), sag.get("ow+at")
    if te and ow:
        pt = R["paper"]["table_I_planner"]
        add("")
        add(f"4. **TE does not stop planning early here.** The paper's TE solved its last trajectory "
            f"{pt['TE'][2]:.2f} s / {pt['TE'][3]:.2f} m before impact against OW's {pt['OW'][2]:.2f} s / "
            f"{pt['OW'][3]:.2f} m. In this simulation TE's last solve is at {fmt(te['avg_min_tf'])} s / "
            f"{fmt(te['avg_min_dis'])} m and OW's at {fmt(ow['avg_min_tf'])} s / {fmt(ow['avg_min_dis'])} m: "
            "both planners keep solving until the last ~0.5 s, where the exact-duration tail of a ruckig "
            "trajectory and `max_delay` stop FindTime for either planner (`docs/planner.md`). The planner mechanism "
            "the paper "
            "credits (OW keeps finding feasible trajectories closer to the target) is therefore not what "
            "separates OW and TE here; their difference in success arises in the final approach and the "
            "attitude stage" + (
                f" (logged trials: contact point {100 * lg['te+at']['d_plan_end']['mean']:.1f} cm outside the plane "
                f"when the plan ends for TE against {100 * lg['ow+at']['d_plan_end']['mean']:.1f} cm for OW)"
                if lg.get("te+at", {}).get("d_plan_end") and lg.get("ow+at", {}).get("d_plan_end") else "") + ".")
    orc, owtr = sag.get("oracle"), sag.get("ow+tr")
    if orc and owtr:
        lgo, lgt = lg.get("oracle"), lg.get("ow+tr")
        spread = ""
        if lgo and lgt and lgo.get("d_plan_end") and lgt.get("d_plan_end"):
            spread = (f" In the logged trials the spread of `d` at the plan's end is "
                      f"{100 * lgo['d_plan_end']['std']:.1f} cm for the oracle against "
                      f"{100 * lgt['d_plan_end']['std']:.1f} cm with the Kalman filter.")
        add("")
        add(f"5. **The oracle is not a strict information bound.** It is told the true *instantaneous* car "
            "velocity, which includes the velocity offset drawn afresh every 1/30 s (std 0.17 m/s in Y), and "
            "extrapolates it at constant velocity over the remaining T_f; the Kalman filter averages that "
            "white offset out, and the car's nominal velocity would be a better prediction than either. By "
            "construction the oracle is therefore not the best possible prediction (its effect was not isolated "
            f"here).{spread} Oracle {100 * orc['success_rate']:.1f} % vs OW+TR {100 * owtr['success_rate']:.1f} % "
            "(McNemar above).")
    rp = R.get("rotorpy", {})
    if rp:
        rates = "; ".join(f"wind {w} m/s: " + ", ".join(f"{m.upper()} {b['summaries'][m]['successes']}/"
                                                         f"{b['summaries'][m]['trials']}" for m in b["summaries"])
                          for w, b in rp.items())
        lr = D.get("logged_rotorpy", {}).get("ow+tr")
        na = D.get("rotorpy_no_aero")
        ev = ""
        if lr and lr.get("d_plan_end") and lr.get("vn_plan_end") and lg.get("ow+tr", {}).get("d_plan_end"):
            sg = lg["ow+tr"]
            ev += (f" Logged OW+TR trials ({lr['trials']}): the attitude stage starts as on the sagittal plant "
                   f"(contact point {100 * lr['d_attitude']['mean']:.0f} cm outside the plane, sagittal "
                   f"{100 * sg['d_attitude']['mean']:.0f} cm); when the plan ends it is "
                   f"{100 * lr['d_plan_end']['mean']:.1f} cm outside (sagittal {100 * sg['d_plan_end']['mean']:.1f}) "
                   f"and approaching at {-lr['vn_plan_end']['mean']:.2f} m/s along the normal (planned "
                   f"1.25; sagittal {-sg['vn_plan_end']['mean']:.2f})")
            if lr.get("untouched_closest_d"):
                ev += (f", and the ones that never touched came no closer than "
                       f"{100 * lr['untouched_closest_d']['min']:.0f}-{100 * lr['untouched_closest_d']['max']:.0f} cm")
            ev += "."
        if na:
            ev += (" Diagnostic: the first trials again with `RotorPyPlant(aero=False)` (no drag, no translational "
                   "lift), no wind: " + ", ".join(
                       f"{m.upper()} {s['successes']}/{s['trials']}"
                       + (f" (with aerodynamics {na['baseline'][m]}/{s['trials']}, McNemar p = "
                          f"{na['mcnemar_vs_plant'][m]['p_value']:.2g})" if m in na["baseline"] else "")
                       for m, s in na["summaries"].items()) + ".")
        add("")
        add(f"6. **RotorPy: drag is the dominant disturbance.** Results: {rates}. "
            "RotorPy's Hummingbird has about 0.46 m/s^2 of horizontal drag per m/s of airspeed (9 times the "
            "sagittal plant's), and the approach flies at 6-7 m/s airspeed even without wind: about 3 m/s^2. "
            "The disturbance observer takes it out of the tracking stage for every method (without the observer "
            "every method failed on RotorPy, 0/50 at both winds, in the study of commit `8d8fbf1`). In the "
            "attitude stage, the last ~0.25 s without position feedback, AT flies the plan's `f_p` open loop and "
            "loses approach speed to the drag, while TR's model includes the estimate: the ablations above "
            "separate the two (TR without the estimate; AT with it fed forward)." + ev)
    sens = R.get("sensitivity_attitude_lead_0")
    if sens:
        ss = sens["summaries"]
        add("")
        add("7. **Sensitivity to a control timing choice.** `attitude_lead` (0.07 s, the attitude loop's ramp lag "
            "`kd/kp`, identical for all methods) was introduced after a 40-trial look at the results "
            "(`docs/simulation.md`). With `Scenario(attitude_lead=0)` for every method ("
            f"{next(iter(ss.values()))['trials']} trials each): "
            + ", ".join(f"{m.upper()} {100 * s['success_rate']:.1f} %" for m, s in ss.items())
            + " (frozen: " + ", ".join(f"{m.upper()} {100 * sag[m]['success_rate']:.1f} %" for m in ss if m in sag)
            + "). The ranking of the methods depends on how the attitude stage is executed; the tables use "
            "the frozen value.")
    if "maps" in R:
        add("")
        w30 = terminal_window(math.radians(30.0), 1.25, *SUCCESS_BOX["v_rn"])
        add("8. **Maps.** The library covers inclinations 0-90 deg and heights 0.5-2.0 m, so every cell of the "
            "maps (height 1.2 m) is inside it. At lower inclinations eq. (1)'s terminal state (roll `phi_s`, "
            f"thrust `m g`) decelerates less along the normal ({w30['normal_deceleration']:.2f} m/s^2 at 30 deg, "
            f"touch window {100 * w30['touch_max_d']:.0f} cm, against {tw['normal_deceleration']:.2f} m/s^2 and "
            f"{100 * tw['touch_max_d']:.0f} cm at 70 deg) and the terminal attitude is closer to hover. The start rule "
            "(manoeuvre at 80 % of the nominal speed, at once below 0.5 m/s) and the 10 m start distance are the "
            "frozen scenario's in every cell." + low_incl_text(R["maps"]))
    tt, ta = sag.get("te+tr"), sag.get("te+at")
    if tt and ta and tt["success_rate"] < ta["success_rate"]:
        ground = tt["failures_by_reason"].get("hit the ground", 0)
        add("")
        add(f"9. **Thrust regulation hurts the TE planner.** TE+TR {100 * tt['success_rate']:.1f} % against TE+AT "
            f"{100 * ta['success_rate']:.1f} % (McNemar above); {ground} of TE+TR's failures are `hit the ground`, "
            "i.e. short of the plane: TR adds thrust along the body axis for most of TE's attitude stage. Its "
            "cause is open. Scratch runs (300 paired trials, `scripts/scratch/`, `docs/simulation.md`) ruled out "
            "three suspects: the "
            "disturbance estimate (TE+TR without it 230/300, with it 231/300), the regulator's linear roll model and "
            "its solver (a variant on the plan's own roll, by bounded least squares: 234/300), and a stale plan (on "
            "40 trials the plan's end differs from eq. (1) for the current prediction alike for OW and TE, std "
            "6-7 cm and 10-11 cm/s, mean at most 1.2 cm and cm/s). The model's timing of `f_p` explains part of it: "
            "delaying the model's `f_p` by the motor lag plus half a period gave TE+TR 248/300.")
    add("")
    add("### What the simulation does not model")
    add("")
    add("* The paper's hardware framework: the master hexacopter, camera detection and its field of view, "
        "RTK, WiFi latency; detection is the true position plus uniform noise at 30 Hz, without delay or dropouts.")
    add("* Contact dynamics and the gripper: success is the paper's impact box, evaluated at the first crossing "
        "of the (infinite) surface plane by the contact point; `missed the surface` is a crossing beyond +-0.15 m.")
    add("* Motion out of the sagittal plane on the sagittal plant (x, pitch, yaw); the car's pitch/roll and any "
        "change of the surface attitude; ground effect and the car's wake (the sagittal `--wind` is an "
        "equivalent drag disturbance).")
    add("* Gazebo's multirotor model, which the paper used: the sagittal plant (1 kg, thrust-to-weight 2.5, "
        "20 ms motor lag, PD attitude loop) and RotorPy's Hummingbird (0.5 kg, thrust-to-weight 10) are "
        "stand-ins, so absolute rates are not comparable with the paper's 10-trial numbers; the paired "
        "comparisons between methods are the point.")
    add("* Onboard compute: planning is deterministic without a time budget (`PlannerSettings(time_budget=None)`).")
    return "\n".join(L)


# --------------------------------------------------------------------------------------------------
# main
# --------------------------------------------------------------------------------------------------

def _json_default(x: Any) -> Any:
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="reduced sizes (tens of trials), < 5 min on 2 cores")
    g.add_argument("--smoke", action="store_true", help="a few trials (CI smoke test), jobs 1")
    p.add_argument("--trials", type=int, help="paired trials per method, sagittal Tables I-II (full: 500)")
    p.add_argument("--map-trials", type=int, help="trials per map cell per method (full: 30; 0 skips the maps)")
    p.add_argument("--map-step", type=int, help="inclination step of the maps, deg (full: 10, from 30 to 90)")
    p.add_argument("--rotorpy-trials", type=int, help="RotorPy trials per method and wind (full: 100; 0 skips)")
    p.add_argument("--sensitivity-trials", type=int, help="attitude_lead=0 trials per method (full: 200; 0 skips)")
    p.add_argument("--diag-trials", type=int, help="logged diagnostic trials per method (full: 60; 0 skips)")
    p.add_argument("--plant-diag-trials", type=int, help="sagittal no-drag diagnostic trials (full: 200; 0 skips)")
    p.add_argument("--rotorpy-diag-trials", type=int, help="RotorPy diagnostic trials (full: 40; 0 skips)")
    p.add_argument("--jobs", type=int, help="worker processes (default 2; smoke 1)")
    p.add_argument("--seed", type=int, default=0, help="study seed (trial i is paired across methods)")
    p.add_argument("--out", help="output directory (default: docs for the full study, "
                                 "$TMPDIR/lodw-reproduce-<quick|smoke> otherwise)")
    p.add_argument("--render-only", action="store_true", help="rewrite OUT/results.md from OUT/results.json")
    p.add_argument("--diagnostics-only", action="store_true",
                   help="re-run only the diagnostics against OUT/results.json (its stored outcomes), then render")
    return p.parse_args(argv)


def config_from_args(a: argparse.Namespace) -> StudyConfig:
    preset = "quick" if a.quick else "smoke" if a.smoke else "full"
    cfg = StudyConfig(**PRESETS[preset])
    for name in ("trials", "map_trials", "rotorpy_trials", "sensitivity_trials", "diag_trials", "plant_diag_trials",
                 "rotorpy_diag_trials", "jobs"):
        v = getattr(a, name)
        if v is not None:
            if v < (1 if name in ("trials", "jobs") else 0):
                raise SystemExit(f"--{name.replace('_', '-')} must be >= {1 if name in ('trials', 'jobs') else 0}")
            setattr(cfg, name, v)
    if a.map_step is not None:
        if a.map_step < 1:
            raise SystemExit("--map-step must be >= 1")
        cfg.map_inclinations = tuple(range(30, 91, a.map_step))
    if a.seed < 0:
        raise SystemExit("--seed must be >= 0")
    cfg.seed = a.seed
    return cfg


def main(argv: Sequence[str] | None = None) -> int:
    a = parse_args(argv)
    label = "quick" if a.quick else "smoke" if a.smoke else "full"
    out = a.out or (os.path.join(ROOT, "docs") if label == "full"
                    else os.path.join(tempfile.gettempdir(), f"lodw-reproduce-{label}"))
    os.makedirs(out, exist_ok=True)
    jpath, mpath = os.path.join(out, "results.json"), os.path.join(out, "results.md")
    if a.render_only or a.diagnostics_only:
        with open(jpath) as f:
            R = json.load(f)
        # the goals are re-evaluated from the stored summaries (their wording may have changed)
        R["goals"] = evaluate_goals(R["sagittal"], R["sagittal_mcnemar"], "sagittal")
        for block in R.get("rotorpy", {}).values():
            block["goals"] = evaluate_goals(block["summaries"], block["mcnemar"],
                                            f"rotorpy, wind {block['wind']:g} m/s")
        if a.diagnostics_only:
            cfg = config_from_args(a)
            if cfg.seed != R["config"]["seed"]:
                raise SystemExit("--diagnostics-only needs the seed of results.json")
            for key in ("diag_trials", "plant_diag_trials", "rotorpy_diag_trials", "diag_methods"):
                R["config"][key] = getattr(cfg, key)
            t0 = time.perf_counter()
            prev = R["wall_time_s"].get("diagnostics", 0.0)
            run_diagnostics(cfg, R)
            R["wall_time_s"]["total"] += R["wall_time_s"]["diagnostics"] - prev
            R.setdefault("notes", []).append(f"diagnostics re-run on {time.strftime('%Y-%m-%d %H:%M', time.gmtime())} "
                                             f"UTC in {time.perf_counter() - t0:.0f} s (--diagnostics-only)")
        with open(jpath, "w") as f:
            json.dump(R, f, indent=1, default=_json_default)
    else:
        cfg = config_from_args(a)
        R = run_study(cfg, out)
        with open(jpath, "w") as f:
            json.dump(R, f, indent=1, default=_json_default)
    md = render_markdown(R)
    with open(mpath, "w") as f:
        f.write(md)
    # the tables and the goals on stdout
    i = md.find("## Table I")
    j = md.find("## Figures")
    print(md[i:j] if i >= 0 and j > i else md)
    log(f"wrote {mpath}, {jpath} and {os.path.join(out, 'figures')}/ in {R['wall_time_s'].get('total', 0):.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
