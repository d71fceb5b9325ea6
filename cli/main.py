"""``lodw``: a thin click app over lodwlib.

Each command parses options and calls one library function.  Every error
(bad option, invalid value, library error) is one line on stderr and exit
code 2, never a traceback.
"""

from __future__ import annotations

import json
import math
import sys
import warnings
from typing import Any

import click
import numpy as np

import lodwlib
from lodwlib import Library, LibrarySpec, LodwError, ScanSpec, Uncertainty, VehicleLimits
from lodwlib._atomic import atomic_path
from lodwlib._parallel import BACKENDS
from lodwlib._validation import as_normal
from lodwlib.dynamics import surface_normal
from lodwlib.libspec import PRESETS
from lodwlib.planner import Planner, PlannerSettings, SurfacePrediction

__all__ = ["cli"]


class _Group(click.Group):
    """Click group whose errors are one line on stderr with exit code 2."""

    def main(self, *args: Any, **kwargs: Any) -> Any:  # noqa: D102
        kwargs["standalone_mode"] = False
        try:
            rv = super().main(*args, **kwargs)
        except click.exceptions.Exit as exc:
            sys.exit(exc.exit_code)
        except click.UsageError as exc:
            click.echo(f"lodw: error: {exc.format_message()}", err=True)
            sys.exit(2)
        except click.ClickException as exc:
            click.echo(f"lodw: error: {exc.format_message()}", err=True)
            sys.exit(2)
        except LodwError as exc:
            click.echo(f"lodw: error: {exc}", err=True)
            sys.exit(2)
        except OSError as exc:  # safety net: a file the library did not expect to fail
            click.echo(f"lodw: error: {exc}", err=True)
            sys.exit(2)
        except click.exceptions.Abort:
            click.echo("lodw: aborted", err=True)
            sys.exit(1)
        if isinstance(rv, int) and rv:
            sys.exit(rv)
        return rv


def _inclination(value: float) -> float:
    """Degrees from an ``--inclination-deg`` option to radians, checked."""
    if not math.isfinite(value) or not 0.0 <= value <= 90.0:
        raise click.BadParameter(f"must be in [0, 90], got {value:g}", param_hint="--inclination-deg")
    return math.radians(value)


def _surface_options(f: Any) -> Any:
    """``--inclination-deg`` [``--heading-deg``] or ``--normal``: the surface orientation of ``query`` and ``plan``."""
    f = click.option("--normal", type=float, nargs=3, default=None, metavar="NX NY NZ",
                     help="Unit outward surface normal (any heading; n_z >= 0). Instead of --inclination-deg.")(f)
    f = click.option("--heading-deg", type=float, default=None,
                     help="Car's direction of travel, degrees from +x (with --inclination-deg; default 90 = +Y).")(f)
    f = click.option("--inclination-deg", type=float, default=None,
                     help="Surface inclination (degrees, 0-90); or give --normal.")(f)
    return f


def _surface_orientation(inclination_deg: float | None, heading_deg: float | None,
                         normal: tuple[float, float, float] | None) -> tuple[float | None, np.ndarray | None]:
    """``(inclination rad, None)`` for the canonical heading, else ``(None, unit normal)``; exactly one way."""
    if normal is not None:
        if inclination_deg is not None or heading_deg is not None:
            raise click.UsageError("give either --normal or --inclination-deg (with --heading-deg), not both")
        try:
            return None, as_normal(normal, "--normal")
        except LodwError as exc:
            raise click.BadParameter(str(exc).removeprefix("--normal "), param_hint="--normal") from exc
    if inclination_deg is None:
        raise click.UsageError("give the surface's orientation: --inclination-deg [--heading-deg] or --normal")
    phi = _inclination(inclination_deg)
    if heading_deg is None or heading_deg == 90.0:
        return phi, None
    if not math.isfinite(heading_deg):
        raise click.BadParameter(f"must be finite, got {heading_deg:g}", param_hint="--heading-deg")
    return None, surface_normal(phi, math.radians(heading_deg))


def _chain_json(seq: lodwlib.LodwSequence) -> dict[str, Any]:
    return {
        "states": seq.states.tolist(),
        "cover": seq.cover.tolist(),
        "segment_time": seq.segment_time,
        "inclination": seq.inclination,
        "surface_position": seq.surface_position.tolist(),
        "surface_velocity": seq.surface_velocity.tolist(),
        "candidates": seq.candidates.tolist(),
        "feasible": seq.feasible.tolist(),
        "extrapolated": seq.extrapolated,
        "lookup": str(seq.lookup),
        "cells": [{"index": list(ix), "weight": w} for ix, w in seq.cells],
    }


def _print_chain(seq: lodwlib.LodwSequence, title: str) -> None:
    click.echo(f"{title}, T = {seq.segment_time:g} s, N = {seq.n_waypoints}")
    cols = ["k", "t (s)", "px", "py", "pz", "vx", "vy", "vz", "ax", "ay", "az", "cover"]
    click.echo("".join(f"{c:>9}" for c in cols))
    for k, (x, c) in enumerate(zip(seq.states, seq.cover, strict=True)):
        row = [f"{k:>9d}", f"{-k * seq.segment_time:>9.2f}"] + [f"{v:>9.3f}" for v in x] + [f"{c:>9.4f}"]
        click.echo("".join(row))
    click.echo("(t is relative to impact; cover[k] is the expected cover rate of waypoint k towards k-1)")


def _settings(config: str | None) -> tuple[ScanSpec, VehicleLimits, Uncertainty]:
    if config is None:
        return ScanSpec(), VehicleLimits(), Uncertainty()
    cfg = lodwlib.load_config(config)
    return cfg.get("scan", ScanSpec()), cfg.get("limits", VehicleLimits()), cfg.get("uncertainty", Uncertainty())


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(lodwlib.__version__, prog_name="lodw")
def cli() -> None:
    """Local optimal dexterous waypoints for perching on moving inclined surfaces."""


@cli.command()
@click.option("--height", type=float, required=True, help="World z of the surface contact point (m).")
@click.option("--inclination-deg", type=float, required=True, help="Surface inclination (degrees, 0-90).")
@click.option("--config", type=click.Path(dir_okay=False), default=None,
              help="TOML file with [limits], [uncertainty], [scan] tables.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def compute(height: float, inclination_deg: float, config: str | None, as_json: bool) -> None:
    """Run Algorithm 1 for one surface and print its LODW chain."""
    phi = _inclination(inclination_deg)
    spec, limits, unc = _settings(config)
    seq = lodwlib.compute_lodws(height, phi, spec, limits=limits, uncertainty=unc)
    if as_json:
        click.echo(json.dumps({"height": height, **_chain_json(seq)}))
        return
    _print_chain(seq, f"LODW chain: height {height:g} m, inclination {inclination_deg:g} deg")


@cli.command()
@click.option("--config", type=click.Path(dir_okay=False), default=None,
              help="Library spec TOML ([grid] with height, inclination in rad[, surface_speed]; [scan], "
                   "[limits], [uncertainty]).")
@click.option("--preset", type=str, default=None, help="Named spec: " + ", ".join(PRESETS) + ".")
@click.option("--out", type=click.Path(dir_okay=False), required=True, help="Library file to write (HDF5).")
@click.option("--jobs", type=click.IntRange(min=1), default=1, show_default=True, help="Worker processes.")
@click.option("--backend", type=click.Choice(BACKENDS), default="loky", show_default=True,
              help="loky: processes on this machine; dask: a dask.distributed cluster.")
@click.option("--scheduler", type=str, default=None, help="dask scheduler address (default: a LocalCluster).")
@click.option("--resume", is_flag=True, help="Continue a killed build from its checkpoints.")
@click.option("--force", is_flag=True, help="Overwrite an existing output and discard a partial build.")
@click.option("--progress/--no-progress", default=None, help="Progress bar (default: when stderr is a terminal).")
def build(config: str | None, preset: str | None, out: str, jobs: int, backend: str, scheduler: str | None,
          resume: bool, force: bool, progress: bool | None) -> None:
    """Build a LODW library: Algorithm 1 for every grid cell, in parallel, resumable."""
    if (config is None) == (preset is None):
        raise click.UsageError("give exactly one of --config FILE.toml and --preset NAME")
    if resume and force:
        raise click.UsageError("--resume and --force exclude each other")
    spec = LibrarySpec.load(config) if config is not None else LibrarySpec.preset(str(preset))
    rep = lodwlib.build_library(spec, out, jobs=jobs, backend=backend, scheduler=scheduler, resume=resume,
                                force=force, progress=progress)
    click.echo(f"built {rep.path}: {rep.cells} cells ({rep.cells - rep.invalid} valid, {rep.invalid} invalid); "
               f"computed {rep.computed}, reused {rep.reused}, corrupt checkpoints recomputed {rep.corrupt}; "
               f"{rep.wall_seconds:.1f} s wall, {rep.cell_seconds:.1f} s of cell time")


@cli.command()
@click.argument("file", required=False, type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def info(file: str | None, as_json: bool) -> None:
    """Describe a library file (default: the shipped library)."""
    s = Library.open(file).summary()
    if as_json:
        click.echo(json.dumps(s))
        return
    click.echo(f"library     {s['path']} ({s['file_bytes'] / 1024:.1f} KiB)")
    click.echo(f"built       {s['created_utc']} by lodwlib {s['lodwlib_version']}, "
               f"{s['build_seconds']:.1f} s of cell time")
    for axis, values in s["grid"].items():
        shown = [math.degrees(v) for v in values] if axis == "inclination" else values
        unit = {"height": "m", "inclination": "deg", "surface_speed": "m/s"}[axis]
        click.echo(f"{axis:<12}{len(values)} values, {shown[0]:g} .. {shown[-1]:g} {unit}: "
                   + ", ".join(f"{v:g}" for v in shown))
    invalid = ", ".join(f"{n} {k}" for k, n in s["status_counts"].items() if n and k != "VALID") or "none"
    click.echo(f"cells       {s['cells']}: {s['valid']} valid, {s['invalid']} invalid ({invalid})")
    click.echo("blendable   " + ", ".join(f"{a} edges {ok}/{n}" for a, (ok, n) in s["compatible_edges"].items()))
    click.echo(f"chains      N = {s['n_waypoints']} waypoints, T = {s['segment_time']:g} s")
    scan = s["spec"]["scan"]
    click.echo(f"surface     canonical velocity {scan['surface_velocity']} m/s, v_n {scan['normal_speed']:g}, "
               f"v_tau {scan['tangential_speed']:g} m/s, l {scan['contact_offset']:g} m")


@cli.command()
@click.option("--library", "library", type=click.Path(dir_okay=False), default=None,
              help="Library file (default: the shipped library).")
@_surface_options
@click.option("--surface-position", type=float, nargs=3, required=True, metavar="X Y Z",
              help="Detected contact point (m).")
@click.option("--surface-velocity", type=float, nargs=3, required=True, metavar="VX VY VZ",
              help="Detected surface velocity (m/s).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def query(library: str | None, inclination_deg: float | None, heading_deg: float | None,
          normal: tuple[float, float, float] | None, surface_position: tuple[float, float, float],
          surface_velocity: tuple[float, float, float], as_json: bool) -> None:
    """Look up the LODW chain for a detected surface (interpolated, moved by Property 2; world frame)."""
    phi, n = _surface_orientation(inclination_deg, heading_deg, normal)
    lib = Library.open(library)
    with warnings.catch_warnings():  # the result's "extrapolated" line says it; no Python warning on stderr
        warnings.simplefilter("ignore", lodwlib.errors.LodwWarning)
        seq = lib.query(surface_position, surface_velocity, phi, normal=n)
    if as_json:
        click.echo(json.dumps({**_chain_json(seq), "library": lib.path,
                               "normal": None if n is None else n.tolist()}))
        return
    where = " ".join(f"{x:g}" for x in surface_position)
    how = (f"inclination {inclination_deg:g} deg" if n is None else
           f"normal ({' '.join(f'{c:.4g}' for c in n)}), inclination {math.degrees(seq.inclination):.4g} deg")
    _print_chain(seq, f"LODW chain from {lib.path}: surface at ({where}) m, {how}")
    cells = "; ".join(f"{list(ix)} w={w:.3f}" for ix, w in seq.cells)
    note = ", EXTRAPOLATED (clamped to the grid)" if seq.extrapolated else ""
    click.echo(f"lookup: {seq.lookup}{note}; cells {cells}")


@cli.command("plot-library")
@click.argument("file", required=False, type=click.Path(dir_okay=False))
@click.option("--out", type=click.Path(dir_okay=False), required=True, help="Image to write (PNG, PDF, SVG).")
@click.option("--inclination-deg", "inclinations", type=float, multiple=True,
              help="Inclinations to draw (repeatable; default: four across the grid).")
@click.option("--height", "heights", type=float, multiple=True,
              help="Heights to draw (repeatable; default: three across the grid).")
def plot_library(file: str | None, out: str, inclinations: tuple[float, ...], heights: tuple[float, ...]) -> None:
    """Draw LODW chains in the Y-Z plane with the surface, for several inclinations and heights."""
    from lodwlib.plotting import plot_library as plot

    phis = [_inclination(d) for d in inclinations] or None
    for h in heights:
        if not math.isfinite(h):
            raise click.BadParameter(f"must be finite, got {h:g}", param_hint="--height")
    plot(Library.open(file), out, inclinations=phis, heights=list(heights) or None)
    click.echo(f"wrote {out}")


#: Sample rate of ``lodw plan --csv`` (Hz).
CSV_RATE = 100.0
_CSV_HEADER = "t,px,py,pz,vx,vy,vz,ax,ay,az,jx,jy,jz"


def _finite(values: tuple[float, ...], hint: str) -> tuple[float, ...]:
    if not all(math.isfinite(v) for v in values):
        raise click.BadParameter(f"must be finite numbers, got {' '.join(f'{v:g}' for v in values)}",
                                 param_hint=hint)
    return values


@cli.command()
@click.option("--library", "library", type=click.Path(dir_okay=False), default=None,
              help="Library file (default: the shipped library).")
@click.option("--method", type=click.Choice(["ow", "te"]), default="ow", show_default=True,
              help="ow: through the library's LODWs; te: two-end baseline, straight to the target.")
@click.option("--quad-state", type=float, nargs=9, required=True, metavar="PX PY PZ VX VY VZ AX AY AZ",
              help="Current quadrotor state (m, m/s, m/s^2).")
@_surface_options
@click.option("--surface-position", type=float, nargs=3, required=True, metavar="X Y Z",
              help="Detected contact point at t = 0 (m).")
@click.option("--surface-velocity", type=float, nargs=3, required=True, metavar="VX VY VZ",
              help="Detected surface velocity (m/s), constant.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--csv", "csv_out", type=click.Path(dir_okay=False), default=None,
              help=f"Write samples t, p, v, a, j at {CSV_RATE:g} Hz.")
@click.option("--plot", "plot_out", type=click.Path(dir_okay=False), default=None,
              help="Draw the trajectory, waypoints and surface in the Y-Z plane (PNG, PDF, SVG).")
def plan(library: str | None, method: str, quad_state: tuple[float, ...], inclination_deg: float | None,
         heading_deg: float | None, normal: tuple[float, float, float] | None,
         surface_position: tuple[float, float, float], surface_velocity: tuple[float, float, float], as_json: bool,
         csv_out: str | None, plot_out: str | None) -> int:
    """One planning step (Algorithm 2) at t = 0: rendezvous time, waypoints and segments.

    Exits 1 (with the reason on stderr) when the planner finds no plan (status hold).
    """
    phi, n = _surface_orientation(inclination_deg, heading_deg, normal)
    x = np.array(_finite(quad_state, "--quad-state"))
    surf = SurfacePrediction(0.0, _finite(surface_position, "--surface-position"),
                             _finite(surface_velocity, "--surface-velocity"), phi, normal=n)
    lib = Library.open(library)
    planner = Planner(lib, method=method, settings=PlannerSettings(time_budget=None))
    res = planner.step(0.0, x, surf)
    traj = res.trajectory
    segments = []
    if traj is not None:
        b = traj.segment_times
        segments = [{"start": float(s), "end": float(e), "duration": float(e - s),
                     "to": f"waypoint {res.k - i}" if res.k - i > 0 else "target"}
                    for i, (s, e) in enumerate(zip(b[:-1], b[1:], strict=True))]
    if as_json:
        click.echo(json.dumps({
            "status": str(res.status), "reason": res.reason, "method": method, "library": lib.path,
            "T_f": res.T_f if traj is not None else None, "end_time": res.end_time if traj is not None else None,
            "k": res.k, "ruckig_calls": res.ruckig_calls, "state_outside_limits": res.state_outside_limits,
            "frame_yaw": res.frame_yaw,
            "target": res.target.tolist() if res.target is not None else None,
            "waypoints": res.waypoints.tolist(), "segments": segments,
        }))
    else:
        click.echo(f"plan ({method}) from {lib.path}: status {res.status}"
                   + (f" ({res.reason})" if res.reason else ""))
        if traj is not None:
            click.echo(f"T_f = {res.T_f:.4f} s (rendezvous at t = {res.end_time:.4f} s), forward-nearest "
                       f"LODW k = {res.k}, {res.ruckig_calls} ruckig calculations")
            cols = ["i", "t (s)", "px", "py", "pz", "vx", "vy", "vz", "ax", "ay", "az"]
            click.echo("waypoints (i segments before the rendezvous; 0 is the terminal state):")
            click.echo("".join(f"{c:>9}" for c in cols))
            for i, w in enumerate(res.waypoints):
                when = res.end_time - i * lib.segment_time
                click.echo(f"{i:>9d}{when:>9.3f}" + "".join(f"{v:>9.3f}" for v in w))
            click.echo("segments:")
            for s in segments:
                click.echo(f"  {s['start']:8.4f} -> {s['end']:8.4f} s ({s['duration']:.4f} s) to {s['to']}")
    if traj is None:
        click.echo(f"lodw: no plan: {res.reason}", err=True)
        return 1
    if csv_out is not None:
        try:
            with atomic_path(csv_out) as tmp:
                np.savetxt(tmp, traj.tabulate(CSV_RATE), delimiter=",", header=_CSV_HEADER, comments="",
                           fmt="%.9g")
        except OSError as exc:
            raise LodwError(f"cannot write {csv_out!r}: {exc}") from exc
        if not as_json:
            click.echo(f"wrote {csv_out}")
    if plot_out is not None:
        from lodwlib.plotting import plot_plan

        plot_plan(res, surf, plot_out, planner.limits)
        if not as_json:
            click.echo(f"wrote {plot_out}")
    return 0


@cli.command()
@click.option("--method", type=str, default="ow+tr", show_default=True,
              help="ow+tr, ow+at, te+at, te+tr, oracle (ow = ow+at, te = te+at).")
@click.option("--trials", type=click.IntRange(min=1), default=100, show_default=True)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Study seed: trial i uses the same randomness for every method.")
@click.option("--jobs", type=click.IntRange(min=1), default=1, show_default=True, help="Worker processes.")
@click.option("--plant", type=click.Choice(["sagittal", "rotorpy"]), default="sagittal", show_default=True,
              help="rotorpy needs the extra lodwlib[rotorpy].")
@click.option("--inclination-deg", type=float, default=70.0, show_default=True)
@click.option("--speed", type=float, default=3.0, show_default=True, help="Nominal car speed along +Y (m/s).")
@click.option("--height", type=float, default=1.2, show_default=True, help="Contact point above the ground (m).")
@click.option("--detect-noise", type=float, default=0.1, show_default=True,
              help="Half-width of the uniform detection noise in Y and Z (m).")
@click.option("--vel-fluct-y", type=float, default=0.3, show_default=True,
              help="Half-width of the car's velocity fluctuation in Y (m/s).")
@click.option("--vel-fluct-z", type=float, default=0.1, show_default=True,
              help="Half-width of the car's velocity fluctuation in Z (m/s).")
@click.option("--wind", type=float, default=0.0, show_default=True, help="Mean headwind with gusts (m/s).")
@click.option("--library", "library", type=click.Path(dir_okay=False), default=None,
              help="Library file (default: the shipped library).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--plot", "plot_out", type=click.Path(dir_okay=False), default=None,
              help="Draw trial 0 (path, surface over time, planned trajectories, LODWs).")
@click.option("--log", "log_out", type=click.Path(dir_okay=False), default=None,
              help="Write every trial's outcome and impact state to an HDF5 file.")
@click.option("--progress/--no-progress", default=None, help="Progress bar (default: when stderr is a terminal).")
def sim(method: str, trials: int, seed: int, jobs: int, plant: str, inclination_deg: float, speed: float,
        height: float, detect_noise: float, vel_fluct_y: float, vel_fluct_z: float, wind: float,
        library: str | None, as_json: bool, plot_out: str | None, log_out: str | None,
        progress: bool | None) -> None:
    """Closed-loop perching trials (the paper's Section V scenario by default) and their statistics."""
    from lodwlib import sim as S

    m = S.resolve_method(method)
    sc = S.Scenario(inclination_deg=inclination_deg, speed=speed,
                    height=height, detect_noise=detect_noise, vel_fluct_y=vel_fluct_y, vel_fluct_z=vel_fluct_z,
                    wind=wind)
    if plant == "rotorpy":
        try:
            import rotorpy  # noqa: F401
        except ImportError as exc:
            raise LodwError("plant 'rotorpy' needs RotorPy: pip install 'lodwlib[rotorpy]'") from exc
    show = sys.stderr.isatty() if progress is None else progress
    results = S.run_trials(m, sc, trials=trials, seed=seed, jobs=jobs, library=library, plant=plant, progress=show)
    summary = S.summarize(results)
    summary.update({"seed": seed, "plant": plant, "scenario": sc.to_dict()})
    if log_out is not None:
        from lodwlib.storage import write_table

        imp = [r.impact or {} for r in results]
        nan = float("nan")
        write_table(log_out, {
            "trial": np.array([r.seed for r in results]),
            "success": np.array([r.success for r in results]),
            "reason": np.array([r.reason for r in results], dtype=object),
            "min_tf": np.array([r.min_tf for r in results]),
            "min_dis": np.array([r.min_dis for r in results]),
            **{k: np.array([i.get(k, nan) for i in imp]) for k in ("p_ry", "v_r_tau", "v_rn", "phi_error", "time")},
        }, {"method": m, "seed": seed, "plant": plant, "lodwlib_version": lodwlib.__version__,
            "scenario_json": json.dumps(sc.to_dict()), "summary_json": json.dumps(summary)})
    if plot_out is not None:
        from lodwlib.plotting import plot_trial

        log = S.TrialLog()
        lib = Library.open(library)
        res0 = S.run_trial(m, sc, seed, 0, lib, plant=plant, log=log)
        plot_trial(log, res0, sc.inclination, plot_out)
    if as_json:
        click.echo(json.dumps(summary))
        return
    lo, hi = summary["ci95"]

    def f(v: float | None, fmt: str) -> str:
        return "n/a" if v is None else format(v, fmt)

    click.echo(f"sim {m} on {plant}: {summary['successes']}/{summary['trials']} successes "
               f"({summary['success_rate']:.1%}, Wilson 95% [{lo:.2f}, {hi:.2f}])")
    click.echo(f"avg min T_f {f(summary['avg_min_tf'], '.3f')} s, avg min Dis {f(summary['avg_min_dis'], '.3f')} m; "
               f"at impact ({summary['touched']} trials): RMS p_ry {f(summary['rms_p_ry'], '.3f')} m, "
               f"RMSE v_ry {f(summary['rmse_v_ry'], '.3f')} m/s, v_rz {f(summary['rmse_v_rz'], '.3f')} m/s")
    for reason, n in summary["failures_by_reason"].items():
        click.echo(f"  failed: {reason}: {n}")
    for out in (log_out, plot_out):
        if out is not None:
            click.echo(f"wrote {out}")
