"""Plots (matplotlib, extra ``lodwlib[plot]``); nothing else in lodwlib draws."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from . import _ruckig
from .constants import GRAVITY
from .dynamics import surface_frame
from .errors import LodwError
from .library import Library
from .libspec import CellStatus

__all__ = ["plot_library", "plot_plan", "plot_trial"]

#: Samples per chain segment when drawing the piecewise ruckig trajectory.
_SAMPLES_PER_SEGMENT = 40
#: Half length of the drawn surface line (m).
_SURFACE_HALF_LENGTH = 0.4


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise LodwError("plotting needs matplotlib: pip install 'lodwlib[plot]'") from exc
    return plt


def _save(plt: Any, fig: Any, out: str | os.PathLike[str]) -> None:
    """Lay out, write (format from the suffix) and close a figure; a bad path is a LodwError."""
    fig.tight_layout()
    try:
        fig.savefig(os.fspath(out), dpi=110)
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
    plt = _pyplot()
    grid = library.grid
    i_phi = _nearest(grid["inclination"], inclinations, 4)
    i_h = _nearest(grid["height"], heights, 3)
    rest = (0,) * (len(library.spec.shape) - 2)
    T = library.segment_time
    lim = library.spec.limits
    fig, axes = plt.subplots(1, len(i_phi), figsize=(4.2 * len(i_phi), 4.4), squeeze=False)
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
        ax.set_xlabel("y in the frame moving with the surface (m)")
        ax.set_ylim(lim.ground_height - 0.2, None)
        ax.set_aspect("equal", adjustable="box")
        ax.legend(fontsize=7, loc="upper left")
    axes[0][0].set_ylabel("z (m)")
    fig.suptitle(f"LODW chains relative to the moving surface (T = {T:g} s, N = {library.spec.scan.n_waypoints}; "
                 "dots: waypoints)")
    _save(plt, fig, out)


def plot_plan(result: Any, surface: Any, out: str | os.PathLike[str], limits: Any = None) -> None:
    """Draw one planning result: the path in the Y-Z plane with its waypoints and the surface,
    and its velocity and thrust over time.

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
    plt = _pyplot()
    traj = result.trajectory
    t = np.linspace(traj.start_time, traj.end_time, max(50, int(traj.duration * 200)))
    p, v, a, _ = traj.sample(t)
    fig, (ax, axt) = plt.subplots(1, 2, figsize=(11, 4.4))
    ax.plot(p[:, 1], p[:, 2], lw=1.6, label=f"{result.status}: T_f = {result.T_f:.3f} s, k = {result.k}")
    bounds = traj.segment_times
    ends = np.array([traj.state_at(b)[0:3] for b in bounds])
    ax.plot(ends[:, 1], ends[:, 2], "o", ms=4, color="C0", label="segment ends (waypoints)")
    ax.plot(result.waypoints[:, 1], result.waypoints[:, 2], "x", ms=6, color="C3",
            label="shifted LODWs used" if result.waypoints.shape[0] > 1 else "terminal state")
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
    ax.legend(fontsize=7, loc="best")
    ax.set_title("path in the Y-Z plane")
    axt.plot(t, v[:, 1], label="v_y (m/s)")
    axt.plot(t, v[:, 2], label="v_z (m/s)")
    c = a + np.array([0.0, 0.0, GRAVITY])
    axt.plot(t, np.linalg.norm(c, axis=1) / GRAVITY, label="thrust / weight")
    if limits is not None:
        axt.axhline(limits.thrust_to_weight, color="C2", ls="--", lw=1, label="thrust / weight limit")
    for b in bounds[1:-1]:
        axt.axvline(b, color="0.7", lw=0.8)
    axt.set_xlabel("t (s)")
    axt.legend(fontsize=7, loc="best")
    axt.set_title("velocity and thrust (grey: segment boundaries)")
    _save(plt, fig, out)


def plot_trial(log: Any, result: Any, inclination: float, out: str | os.PathLike[str]) -> None:
    """Draw one simulated trial: the path in the Y-Z plane with the surface over time, the planned
    trajectories and their LODWs (left), and the relative distance, roll and thrust over time (right).

    Parameters
    ----------
    log : TrialLog
        From :func:`lodwlib.sim.trial.run_trial` with ``log=``.
    result : TrialResult
    inclination : rad
    out : path
    """
    plt = _pyplot()
    t = np.asarray(log.t)
    q = np.asarray(log.quad)
    s = np.asarray(log.surface)
    fig, (ax, axt) = plt.subplots(1, 2, figsize=(12, 4.6))
    _, y_s = surface_frame(inclination)
    for i in range(0, len(t), max(1, len(t) // 12)):
        line = s[i] + np.array([-1.0, 1.0])[:, None] * _SURFACE_HALF_LENGTH * y_s
        ax.plot(line[:, 1], line[:, 2], color="0.6", lw=2, alpha=0.5)
    line = s[-1] + np.array([-1.0, 1.0])[:, None] * _SURFACE_HALF_LENGTH * y_s
    ax.plot(line[:, 1], line[:, 2], color="0.1", lw=3, label="surface (last)")
    for k, (_, traj, wps) in enumerate(log.plans[:: max(1, len(log.plans) // 8)]):
        tt = np.linspace(traj.start_time, traj.end_time, 80)
        p = traj.sample(tt)[0]
        ax.plot(p[:, 1], p[:, 2], color="C1", lw=0.8, alpha=0.6, label="planned" if k == 0 else None)
        ax.plot(wps[1:, 1], wps[1:, 2], "x", color="C3", ms=4, label="LODWs" if k == 0 else None)
    ax.plot(q[:, 1], q[:, 2], color="C0", lw=1.6, label=f"flown: {result.reason}")
    ax.set_xlabel("y (m)")
    ax.set_ylabel("z (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=7, loc="best")
    ax.set_title(f"{result.method}, trial {result.seed}")
    axt.plot(t, np.linalg.norm(q[:, 0:3] - s, axis=1), label="distance to contact point (m)")
    axt.plot(t, np.degrees(np.asarray(log.roll)) / 10.0, label="roll / 10 (deg)")
    axt.plot(t, np.asarray(log.thrust) / GRAVITY, label="thrust / g (kg)")
    stages = np.asarray(log.status)
    att = np.nonzero(stages == "attitude_stage")[0]
    if att.size:
        axt.axvspan(t[att[0]], t[-1], color="C2", alpha=0.15, label="attitude stage")
    axt.set_xlabel("t (s)")
    axt.legend(fontsize=7, loc="best")
    _save(plt, fig, out)
