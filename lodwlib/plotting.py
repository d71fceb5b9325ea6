"""Plots (matplotlib, extra ``lodwlib[plot]``); nothing else in lodwlib draws.

Conventions: every axis is labelled with its unit, one physical quantity per axis (velocity and
thrust never share one), legends outside the data (beside or below the axes), and a simulated
trial is zoomed to the manoeuvre with the plant named in the title.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from . import _ruckig
from .constants import GRAVITY
from .dynamics import rotate_states, surface_frame, yaw_matrix
from .errors import LodwError
from .library import Library
from .libspec import CellStatus

__all__ = ["TRIAL_CLOSEUP_HALF_WIDTH", "TRIAL_VIEW_MARGIN", "plot_library", "plot_plan", "plot_success_map",
           "plot_trial", "trial_view"]

#: Samples per chain segment when drawing the piecewise ruckig trajectory.
_SAMPLES_PER_SEGMENT = 40
#: Half length of the drawn surface line (m).
_SURFACE_HALF_LENGTH = 0.4
#: Margin (m) around the flown path and the surface in :func:`plot_trial`'s path panel.
TRIAL_VIEW_MARGIN = 0.5
#: Half width (m) of :func:`plot_trial`'s close-up of the final approach (to scale), around the last surface point.
TRIAL_CLOSEUP_HALF_WIDTH = 1.0
#: Surface lines drawn over the manoeuvre in :func:`plot_trial`.
_SURFACE_SNAPSHOTS = 12
#: Legend placement beside an axes (upper left corner just right of it).
_BESIDE = {"loc": "upper left", "bbox_to_anchor": (1.02, 1.0), "borderaxespad": 0.0, "fontsize": 7}


def pyplot() -> Any:
    """matplotlib's pyplot on the Agg backend (:class:`~lodwlib.errors.LodwError` naming the extra if missing)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise LodwError("plotting needs matplotlib: pip install 'lodwlib[plot]'") from exc
    return plt


def _save(plt: Any, fig: Any, out: str | os.PathLike[str]) -> None:
    """Write (format from the suffix, legends outside the axes included) and close a figure; a bad path is a
    LodwError.  Figures are created with ``layout="constrained"``."""
    try:
        fig.savefig(os.fspath(out), dpi=110, bbox_inches="tight")
    except (OSError, ValueError) as exc:  # missing folder, unknown image format
        raise LodwError(f"cannot write the plot to {os.fspath(out)!r}: {exc}") from exc
    finally:
        plt.close(fig)


def _nearest(values: np.ndarray, wanted: Sequence[float] | None, count: int) -> list[int]:
    if wanted is None:
        return sorted(set(np.linspace(0, len(values) - 1, min(count, len(values))).round().astype(int).tolist()))
    return sorted({int(np.argmin(np.abs(values - w))) for w in wanted})


def plot_library(
    library: Library,
    out: str | os.PathLike[str],
    *,
    inclinations: Sequence[float] | None = None,
    heights: Sequence[float] | None = None,
) -> None:
    """Draw LODW chains in the Y-Z plane, one panel per inclination, one curve per height.

    Each chain is drawn as the piecewise trajectory the planner would fly
    (ruckig, segments of ``segment_time`` between full-state waypoints), in
    the frame moving with the surface (world position minus the surface's
    displacement), with its waypoints as dots, the surface as a thick line
    through its contact point and the ground.  Cells of the nearest grid
    values are drawn.

    Parameters
    ----------
    library : Library
    out : path
        Image file (format from the suffix).
    inclinations : rad, optional
        Default: four values across the grid.
    heights : m, optional
        Default: three values across the grid.
    """
    plt = pyplot()
    grid = library.grid
    i_phi = _nearest(grid["inclination"], inclinations, 4)
    i_h = _nearest(grid["height"], heights, 3)
    rest = (0,) * (len(library.spec.shape) - 2)
    T = library.segment_time
    lim = library.spec.limits
    fig, axes = plt.subplots(1, len(i_phi), figsize=(4.2 * len(i_phi), 5.2), squeeze=False, layout="constrained")
    colours = plt.get_cmap("viridis")(np.linspace(0.0, 0.85, len(i_h)))
    for ax, ip in zip(axes[0], i_phi, strict=True):
        phi = float(grid["inclination"][ip])
        for colour, ih in zip(colours, i_h, strict=True):
            index = (ih, ip, *rest)
            h = float(grid["height"][ih])
            _, y_s = surface_frame(phi)
            ends = np.array([-1.0, 1.0])[:, None] * _SURFACE_HALF_LENGTH * y_s + np.array([0.0, 0.0, h])
            ax.plot(ends[:, 1], ends[:, 2], color=colour, lw=4, alpha=0.5, solid_capstyle="butt")
            if library.data.status[index] != CellStatus.VALID:
                ax.plot([0.0], [h], "x", color=colour, ms=9, label=f"h={h:g} m: invalid")
                continue
            states = library.data.lodw[index]
            v_s = library.spec.cell_surface(index)[2]
            path = []
            for k in range(states.shape[0] - 1, 0, -1):
                traj = _ruckig.plan(states[k], states[k - 1], lim, T)
                if traj is None:
                    continue
                for t in np.linspace(0.0, traj.duration, _SAMPLES_PER_SEGMENT):
                    path.append(np.asarray(traj.at_time(t)[0]) - v_s * (t - k * T))
            rel = states[:, 0:3] + v_s * (np.arange(states.shape[0]) * T)[:, None]
            if path:
                p = np.asarray(path)
                ax.plot(p[:, 1], p[:, 2], color=colour, lw=1.4, label=f"h={h:g} m, cover[1]="
                        f"{library.data.cover[index][1]:.2f}")
            ax.plot(rel[:, 1], rel[:, 2], "o", color=colour, ms=4)
        ax.axhline(lim.ground_height, color="0.3", lw=1)
        ax.axhspan(lim.ground_height - 1.0, lim.min_height, color="0.85", zorder=0)
        ax.set_title(f"inclination {math.degrees(phi):.0f} deg")
        ax.set_xlabel("y, frame moving with the surface (m)")
        ax.set_ylim(lim.ground_height - 0.2, None)
        ax.set_aspect("equal", adjustable="box")
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.18), borderaxespad=0.0)
    axes[0][0].set_ylabel("z (m)")
    fig.suptitle(f"LODW chains relative to the moving surface (T = {T:g} s, N = {library.spec.scan.n_waypoints}; "
                 "dots: waypoints)")
    _save(plt, fig, out)


def plot_plan(result: Any, surface: Any, out: str | os.PathLike[str], limits: Any = None) -> None:
    """Draw one planning result: the path in the Y-Z plane with its waypoints and the surface (left),
    its velocity and its thrust-to-weight ratio over time (right, two axes).

    At a heading other than the canonical one, everything is drawn in the plan's heading frame
    (``result.frame_yaw``: y along the car's track, z up), where the manoeuvre is planar.

    Parameters
    ----------
    result : PlanResult
        From :meth:`Planner.step` (not ``HOLD``).
    surface : SurfacePrediction
        The surface it was planned for; drawn at the plan's start and at the rendezvous.
    out : path
        Image file (format from the suffix).
    limits : VehicleLimits, optional
        Draws the ground clearance and the thrust-to-weight limit.
    """
    if result.trajectory is None:
        raise LodwError(f"nothing to plot: the planner holds ({result.reason})")
    plt = pyplot()
    traj = result.trajectory
    waypoints = result.waypoints
    frame = "Y-Z plane"
    if result.frame_yaw != 0.0:
        traj = traj.local()
        waypoints = rotate_states(waypoints, yaw_matrix(result.frame_yaw).T)
        surface = surface.rotated(result.frame_yaw)
        frame = "heading frame (y along the track)"
    t = np.linspace(traj.start_time, traj.end_time, max(50, int(traj.duration * 200)))
    p, v, a, _ = traj.sample(t)
    fig = plt.figure(figsize=(12, 4.8), layout="constrained")
    left, right = fig.subfigures(1, 2, width_ratios=(1.15, 1.0))
    ax = left.subplots()
    axv, axt = right.subplots(2, 1, sharex=True)
    ax.plot(p[:, 1], p[:, 2], lw=1.6, label=f"{result.status}: T_f = {result.T_f:.3f} s, k = {result.k}")
    bounds = traj.segment_times
    ends = np.array([traj.state_at(b)[0:3] for b in bounds])
    ax.plot(ends[:, 1], ends[:, 2], "o", ms=4, color="C0", label="segment ends (waypoints)")
    ax.plot(waypoints[:, 1], waypoints[:, 2], "x", ms=6, color="C3",
            label="shifted LODWs used" if waypoints.shape[0] > 1 else "terminal state")
    _, y_s = surface_frame(float(surface.inclination))
    for when, style, label in ((traj.start_time, ":", "surface now"), (traj.end_time, "-", "surface at rendezvous")):
        p_s, _ = surface.state_at(when)
        line = p_s + np.array([-1.0, 1.0])[:, None] * _SURFACE_HALF_LENGTH * y_s
        ax.plot(line[:, 1], line[:, 2], style, color="0.2", lw=3, alpha=0.6, label=label)
    if limits is not None:
        ax.axhspan(limits.ground_height - 0.3, limits.min_height, color="0.85", zorder=0, label="ground clearance")
    ax.set_xlabel("y (m)")
    ax.set_ylabel("z (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), borderaxespad=0.0, ncols=2)
    ax.set_title(f"path in the {frame}")
    axv.plot(t, v[:, 1], label="v_y")
    axv.plot(t, v[:, 2], label="v_z")
    axv.set_ylabel("velocity (m/s)")
    axv.set_title("velocity and thrust (grey: segment boundaries)")
    c = a + np.array([0.0, 0.0, GRAVITY])
    axt.plot(t, np.linalg.norm(c, axis=1) / GRAVITY, color="C2", label="planned")
    if limits is not None:
        axt.axhline(limits.thrust_to_weight, color="C3", ls="--", lw=1, label="limit")
    axt.set_ylabel("thrust / weight (-)")
    axt.set_xlabel("t (s)")
    for axis in (axv, axt):
        for b in bounds[1:-1]:
            axis.axvline(b, color="0.7", lw=0.8)
        axis.legend(**_BESIDE)
    _save(plt, fig, out)


def trial_view(log: Any, inclination: float, margin: float = TRIAL_VIEW_MARGIN) -> tuple[tuple[float, float],
                                                                                         tuple[float, float]]:
    """The y and z limits (m) of :func:`plot_trial`'s path panel: the flown path and the surface during the
    manoeuvre (every sample after the following mode; all samples when the manoeuvre never started) with
    ``margin`` on every side.

    Parameters
    ----------
    log : TrialLog
    inclination : rad
    margin : m

    Returns
    -------
    ((y_min, y_max), (z_min, z_max)) : m
    """
    q = np.asarray(log.quad, dtype=float)
    s = np.asarray(log.surface, dtype=float)
    sel = np.asarray(log.status) != "following"
    if not sel.any():
        sel = np.ones(len(q), dtype=bool)
    _, y_s = surface_frame(inclination)
    ends = s[sel][:, None, :] + np.array([-1.0, 1.0])[None, :, None] * _SURFACE_HALF_LENGTH * y_s
    pts = np.vstack([q[sel, 0:3], ends.reshape(-1, 3)])
    lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
    return (float(lo[1]), float(hi[1])), (float(lo[2]), float(hi[2]))


def _draw_path(ax: Any, log: Any, result: Any, inclination: float, first: int | None, legend: bool) -> None:
    """The surface over the manoeuvre, the planned trajectories with their LODWs and the flown path."""
    t = np.asarray(log.t)
    q = np.asarray(log.quad)
    s = np.asarray(log.surface)
    _, y_s = surface_frame(inclination)
    idx = np.unique(np.linspace(first or 0, len(t) - 1, _SURFACE_SNAPSHOTS).round().astype(int))
    for k, i in enumerate(idx[:-1]):
        line = s[i] + np.array([-1.0, 1.0])[:, None] * _SURFACE_HALF_LENGTH * y_s
        ax.plot(line[:, 1], line[:, 2], color="0.6", lw=2, alpha=0.5,
                label="surface (manoeuvre)" if k == 0 and legend else None)
    line = s[-1] + np.array([-1.0, 1.0])[:, None] * _SURFACE_HALF_LENGTH * y_s
    ax.plot(line[:, 1], line[:, 2], color="0.1", lw=3, label="surface (last)" if legend else None)
    for k, (_, traj, wps) in enumerate(log.plans[:: max(1, len(log.plans) // 8)]):
        tt = np.linspace(traj.start_time, traj.end_time, 80)
        p = traj.sample(tt)[0]
        ax.plot(p[:, 1], p[:, 2], color="C1", lw=0.8, alpha=0.6, label="planned" if k == 0 and legend else None)
        ax.plot(wps[1:, 1], wps[1:, 2], "x", color="C3", ms=4, label="LODWs" if k == 0 and legend else None)
    ax.plot(q[:, 1], q[:, 2], color="C0", lw=1.6, label=f"flown: {result.reason}" if legend else None)
    if first is not None:
        ax.plot(q[first, 1], q[first, 2], "o", color="C0", ms=5, label="manoeuvre starts" if legend else None)


def plot_trial(log: Any, result: Any, inclination: float, out: str | os.PathLike[str],
               plant: str | None = None) -> None:
    """Draw one simulated trial: the path in the car's vertical plane (the log's heading frame:
    y along the track) with the surface over time, the planned trajectories and their LODWs (left:
    the manoeuvre, limits by :func:`trial_view`, and a close-up of the final approach to scale),
    and the distance to the contact point, the roll and the thrust over time (right, one axis
    each).

    Parameters
    ----------
    log : TrialLog
        From :func:`lodwlib.sim.trial.run_trial` with ``log=``.
    result : TrialResult
    inclination : rad
    out : path
    plant : str, optional
        The plant's name (``"sagittal"``, ``"rotorpy"``), shown in the title.
    """
    plt = pyplot()
    t = np.asarray(log.t)
    q = np.asarray(log.quad)
    s = np.asarray(log.surface)
    stages = np.asarray(log.status)
    moving = np.flatnonzero(stages != "following")
    first = int(moving[0]) if moving.size else None
    fig = plt.figure(figsize=(13, 7.5), layout="constrained")
    left, right = fig.subfigures(1, 2, width_ratios=(1.25, 1.0))
    ax, axc = left.subplots(2, 1, height_ratios=(1.0, 1.3))
    axd, axr, axf = right.subplots(3, 1, sharex=True)
    _draw_path(ax, log, result, inclination, first, legend=True)
    (y0, y1), (z0, z1) = trial_view(log, inclination)
    ax.set_xlim(y0, y1)
    ax.set_ylim(z0, z1)
    ax.set_xlabel("y (m)")
    ax.set_ylabel("z (m)")
    ax.set_title("path in the car's vertical plane (y along its track), the manoeuvre (axes not to scale)", fontsize=10)
    ax.legend(**_BESIDE)
    _draw_path(axc, log, result, inclination, first, legend=False)
    c = TRIAL_CLOSEUP_HALF_WIDTH
    axc.set_xlim(s[-1, 1] - c, s[-1, 1] + c)
    axc.set_ylim(s[-1, 2] - c, s[-1, 2] + c)
    axc.set_aspect("equal", adjustable="box")
    axc.set_xlabel("y (m)")
    axc.set_ylabel("z (m)")
    axc.set_title(f"final approach, to scale (+-{c:g} m around the last surface point)", fontsize=10)
    fig.suptitle(f"{result.method.upper()} on the {plant or '(unnamed)'} plant, trial {result.seed}: {result.reason}")
    axd.plot(t, np.linalg.norm(q[:, 0:3] - s, axis=1), color="C0", label="to the contact point")
    axd.set_ylabel("distance (m)")
    axr.plot(t, np.degrees(np.asarray(log.roll)), color="C1", label="roll")
    axr.axhline(math.degrees(inclination), color="0.4", ls="--", lw=1, label="surface inclination")
    axr.set_ylabel("roll (deg)")
    axf.plot(t, np.asarray(log.thrust), color="C2", label="collective thrust")
    axf.set_ylabel("thrust (N)")
    axf.set_xlabel("t (s)")
    att = np.flatnonzero(stages == "attitude_stage")
    for axis in (axd, axr, axf):
        if first is not None:
            axis.axvline(t[first], color="0.5", ls=":", lw=1, label="manoeuvre starts" if axis is axd else None)
        if att.size:
            axis.axvspan(t[att[0]], t[-1], color="C2", alpha=0.15, label="attitude stage" if axis is axd else None)
        axis.legend(**_BESIDE)
    _save(plt, fig, out)


def plot_success_map(rates: np.ndarray, inclinations_deg: Sequence[float], speeds: Sequence[float],
                     headings_deg: Sequence[float], out: str | os.PathLike[str], title: str = "",
                     counts: np.ndarray | None = None) -> None:
    """Success maps over inclination x car speed, one panel per heading.

    Parameters
    ----------
    rates : (H, I, S)
        Success rates in [0, 1] (heading, inclination, speed); NaN cells are left blank.
    inclinations_deg, speeds, headings_deg : (I,), (S,), (H,)
        The axes (deg, m/s, deg).
    out : path
    title : str
    counts : (H, I, S, 2), optional
        ``(successes, trials)`` per cell, written in the cells.
    """
    r = np.asarray(rates, dtype=np.float64)
    if r.shape != (len(headings_deg), len(inclinations_deg), len(speeds)):
        raise LodwError(f"rates must have shape (headings, inclinations, speeds) = "
                        f"{(len(headings_deg), len(inclinations_deg), len(speeds))}, got {r.shape}")
    plt = pyplot()
    fig, axes = plt.subplots(1, len(headings_deg), figsize=(1.5 + 3.2 * len(headings_deg), 3.6),
                             layout="constrained", squeeze=False)
    image = None
    for h, ax in enumerate(axes[0]):
        image = ax.imshow(r[h], origin="lower", vmin=0.0, vmax=1.0, cmap="RdYlGn", aspect="auto")
        ax.set_xticks(range(len(speeds)), [f"{v:g}" for v in speeds])
        ax.set_yticks(range(len(inclinations_deg)), [f"{i:g}" for i in inclinations_deg])
        ax.set_xlabel("car speed (m/s)")
        if h == 0:
            ax.set_ylabel("inclination (deg)")
        ax.set_title(f"heading {headings_deg[h]:g} deg", fontsize=10)
        if counts is not None:
            for i in range(r.shape[1]):
                for s in range(r.shape[2]):
                    k, n = counts[h, i, s]
                    ax.text(s, i, f"{int(k)}/{int(n)}", ha="center", va="center", fontsize=7)
    fig.colorbar(image, ax=axes[0].tolist(), label="success rate")
    if title:
        fig.suptitle(title, fontsize=10)
    _save(plt, fig, out)
