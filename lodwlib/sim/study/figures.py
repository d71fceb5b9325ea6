"""The study's figures (PNG, matplotlib's Agg backend) from its data; the only module of the study that draws.

Every figure is drawn from the JSON-serialisable data of :func:`~lodwlib.sim.study.run_study`
(``R["figure_data"]``, ``R["maps"]`` and ``R["px4"]["envelope"]``), so a stored ``results.json``
redraws them without a trial.
matplotlib (extra ``lodwlib[plot]``) is imported when a figure is drawn, not with the module.
Conventions: every axis carries its unit, one physical quantity per axis, legends outside the data,
the plant in the title.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from ...plotting import plot_success_map, pyplot
from .. import SUCCESS_BOX
from .px4 import envelope_counts
from .runner import MAP_METHODS

__all__ = ["DPI", "FIGURE_FILES", "draw_envelope", "draw_figures", "fig_maps", "fig_ocpcomp", "fig_plannercomp"]

#: Resolution of the PNGs (dots per inch).
DPI = 120
#: File names of the figures (in the ``figures`` folder), by key of ``R["figures"]``.
FIGURE_FILES = {
    "plannercomp_a": "plannercomp_a_durations.png",
    "plannercomp_b": "plannercomp_b_min_tf_dis.png",
    "ocpcomp": "ocpcomp_trial.png",
    "maps": "success_maps.png",
    "envelope": "envelope.png",
}
#: Map cell marked as the frozen scenario (inclination deg, speed m/s).
FROZEN_CELL = (70, 3)


def _save(plt: Any, fig: Any, path: str) -> str:
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def fig_plannercomp(data: Mapping[str, Any], figdir: str) -> tuple[str, str]:
    """Fig. plannercomp (a) histogram of solved durations, (b) min T_f vs min Dis per trial (sagittal plant).

    Parameters
    ----------
    data : dict
        ``R["figure_data"]["plannercomp"]`` (:func:`~lodwlib.sim.study.runner.plannercomp_data`).
    figdir : path
        Folder of the PNGs.
    """
    plt = pyplot()
    planners = (("OW (ow+at)", "ow+at", "tab:blue"), ("TE (te+at)", "te+at", "tab:orange"))
    edges = np.asarray(data["edges"], dtype=float)
    fig, axes = plt.subplots(1, 2, figsize=(9.5, 3.6), sharey=True, layout="constrained")
    for ax, (name, m, colour) in zip(axes, planners, strict=True):
        counts = np.asarray(data[m]["counts"], dtype=float)
        share = 100.0 * counts / max(counts.sum(), 1.0)
        ax.bar(edges[:-1], share, width=np.diff(edges), align="edge", color=colour, edgecolor="k", lw=0.3)
        ax.set_title(f"{name}: {data[m]['solved']} solved, {data['trials']} trials", fontsize=10)
        ax.set_xlabel("duration T_f of a solved trajectory (s)")
    axes[0].set_ylabel("share of solved trajectories (%)")
    fig.suptitle("Durations of the solved trajectories, sagittal plant (Fig. plannercomp a)")
    a = _save(plt, fig, os.path.join(figdir, FIGURE_FILES["plannercomp_a"]))

    fig, ax = plt.subplots(figsize=(6.8, 4.2), layout="constrained")
    for name, m, colour in planners:
        tf = np.asarray(data[m]["min_tf"], dtype=float)
        dis = np.asarray(data[m]["min_dis"], dtype=float)
        ok = np.isfinite(tf) & np.isfinite(dis)
        ax.scatter(tf[ok], dis[ok], s=9, alpha=0.5, color=colour, label=f"{name}, n = {int(ok.sum())}")
        if ok.any():
            ax.axvline(tf[ok].mean(), color=colour, ls="--", lw=1, label=f"{name} means")
            ax.axhline(dis[ok].mean(), color=colour, ls="--", lw=1)
    ax.set_xlabel("min T_f: time-to-go of the last solved trajectory (s)")
    ax.set_ylabel("min Dis: distance to the contact point then (m)")
    ax.set_title("Last solved trajectory per trial, sagittal plant (Fig. plannercomp b)", fontsize=10)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    b = _save(plt, fig, os.path.join(figdir, FIGURE_FILES["plannercomp_b"]))
    return a, b


def fig_ocpcomp(data: Mapping[str, Any], figdir: str) -> str:
    """Fig. ocpcomp: one trial with TR (OW+TR, solid) and without (OW+AT, dashed) around the attitude stage.

    Four panels, one quantity each: thrust per mass (m/s^2), the quadrotor's velocity (m/s), the contact
    point relative to the surface (m) and the relative velocity (m/s), with the success box shaded.

    Parameters
    ----------
    data : dict
        ``R["figure_data"]["ocpcomp"]`` (:func:`~lodwlib.sim.study.runner.ocpcomp_data`).
    figdir : path
    """
    plt = pyplot()
    fig, axes = plt.subplots(4, 1, figsize=(9.5, 10.0), sharex=True, layout="constrained")
    ax_f, ax_v, ax_p, ax_r = axes
    styles = (("ow+tr", "-"), ("ow+at", "--"))
    for m, ls in styles:
        d = data[m]
        t = np.asarray(d["t"], dtype=float)
        tag = f"{m.upper()} ({'success' if d['success'] else d['reason']})"
        ax_f.plot(t, d["thrust_per_mass"], ls, color="k", label=tag)
        ax_v.plot(t, d["v_y"], ls, color="tab:blue", label=f"v_y, {m.upper()}")
        ax_v.plot(t, d["v_z"], ls, color="tab:red", label=f"v_z, {m.upper()}")
        ax_p.plot(t, d["p_ry"], ls, color="tab:green", label=f"p_ry (along Y_s), {m.upper()}")
        ax_p.plot(t, d["d"], ls, color="tab:purple", label=f"normal distance d, {m.upper()}")
        ax_r.plot(t, d["v_r_tau"], ls, color="tab:green", label=f"v_r_tau, {m.upper()}")
        ax_r.plot(t, d["v_rn"], ls, color="tab:purple", label=f"v_rn, {m.upper()}")
        if d.get("t_impact") is not None:
            for ax in axes:
                ax.axvline(d["t_impact"], color="k", ls=ls, lw=0.8,
                           label=f"impact, {m.upper()}" if ax is ax_f else None)
        if d.get("t_plan_end") is not None and m == "ow+tr":
            ax_f.axvline(d["t_plan_end"], color="0.4", ls=":", lw=1, label="end of the plan")
    ax_p.axhspan(*SUCCESS_BOX["p_ry"], color="green", alpha=0.08, label="p_ry success range")
    ax_p.axhline(0.0, color="k", lw=0.5)
    ax_r.axhspan(*SUCCESS_BOX["v_r_tau"], color="green", alpha=0.08, label="v_r_tau success range")
    ax_r.axhspan(*SUCCESS_BOX["v_rn"], color="purple", alpha=0.08, label="v_rn success range")
    ax_f.set_ylabel("thrust / mass (m/s^2)")
    ax_v.set_ylabel("quadrotor velocity (m/s)")
    ax_p.set_ylabel("contact point rel. surface (m)")
    ax_r.set_ylabel("relative velocity (m/s)")
    ax_r.set_xlabel("time since OW+TR's attitude stage began (s)")
    for ax in axes:
        ax.axvline(0.0, color="0.6", lw=0.5)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.suptitle(f"{data.get('plant', 'sagittal').capitalize()} plant, trial {data['index']}: "
                 "with TR (solid) and without (AT, dashed)")
    return _save(plt, fig, os.path.join(figdir, FIGURE_FILES["ocpcomp"]))


def fig_maps(maps: Mapping[str, Any], figdir: str, plant: str = "sagittal") -> str:
    """Success-rate maps over inclination x car speed for :data:`~lodwlib.sim.study.runner.MAP_METHODS`.

    Parameters
    ----------
    maps : dict
        ``R["maps"]`` (:func:`~lodwlib.sim.study.runner.run_maps`).
    figdir : path
    plant : str
        Named in the title.
    """
    plt = pyplot()
    incl, speeds = list(maps["inclinations"]), list(maps["speeds"])
    fig, axes = plt.subplots(1, len(MAP_METHODS), figsize=(5.2 * len(MAP_METHODS) + 1.0, 4.4), squeeze=False)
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
        ax.set_ylabel("surface inclination (deg)")
        ax.set_title(f"{m.upper()}, {maps['trials_per_cell']} trials per cell", fontsize=10)
        if FROZEN_CELL[0] in incl and FROZEN_CELL[1] in speeds:
            i, j = incl.index(FROZEN_CELL[0]), speeds.index(FROZEN_CELL[1])
            ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, ec="r", lw=2))
    cbar = fig.colorbar(im, ax=axes[0].tolist(), shrink=0.9)
    cbar.set_label("success rate (fraction of trials)")
    fig.suptitle(f"Success rate, {plant} plant (red: the frozen scenario, {FROZEN_CELL[0]} deg, "
                 f"{FROZEN_CELL[1]} m/s)")
    return _save(plt, fig, os.path.join(figdir, FIGURE_FILES["maps"]))


def draw_envelope(env: Mapping[str, Any], path: str | os.PathLike[str], title: str = "") -> str:
    """The success maps of :func:`~lodwlib.sim.study.px4.run_envelope`'s result (one panel per heading).

    Drawn by :func:`lodwlib.plotting.plot_success_map`, with ``successes/trials`` in every cell.

    Parameters
    ----------
    env : dict
        :func:`~lodwlib.sim.study.px4.run_envelope`'s result (or ``R["px4"]["envelope"]``).
    path : path
        The image file.
    title : str
    """
    counts = np.asarray(envelope_counts(env), dtype=int).reshape(
        len(env["headings"]), len(env["inclinations"]), len(env["speeds"]), 2)
    rates = counts[..., 0] / np.maximum(counts[..., 1], 1)
    plot_success_map(rates, env["inclinations"], env["speeds"], env["headings"], path, title=title, counts=counts)
    return os.fspath(path)


def draw_figures(R: Mapping[str, Any], figdir: str | os.PathLike[str]) -> dict[str, str]:
    """Draw every figure whose data ``R`` holds into ``figdir``; returns ``{key: path}`` (keys of ``R["figures"]``).

    Parameters
    ----------
    R : dict
        From :func:`~lodwlib.sim.study.run_study` or a stored ``results.json``.
    figdir : path
        Created when missing.
    """
    figdir = os.fspath(figdir)
    os.makedirs(figdir, exist_ok=True)
    fd = R.get("figure_data", {})
    out: dict[str, str] = {}
    if "plannercomp" in fd:
        out["plannercomp_a"], out["plannercomp_b"] = fig_plannercomp(fd["plannercomp"], figdir)
    if "ocpcomp" in fd:
        out["ocpcomp"] = fig_ocpcomp(fd["ocpcomp"], figdir)
    if "maps" in R:
        out["maps"] = fig_maps(R["maps"], figdir)
    env = R.get("px4", {}).get("envelope")
    if env:
        out["envelope"] = draw_envelope(env, os.path.join(figdir, FIGURE_FILES["envelope"]),
                                        title=f"{env['method'].upper()}, px4 plant, realistic world, {env['trials']} "
                                              f"trials per cell, seed {env['seed']}")
    return out
