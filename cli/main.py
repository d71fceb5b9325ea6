"""``lodw``: a thin click app over lodwlib.

Each command parses options and calls one library function.  Every error
(bad option, invalid value, library error) is one line on stderr and exit
code 2, never a traceback.  Warnings (a query clamped to the library grid,
waypoints below the ground, and any Python warning the library emits) are
one line each on stderr, ``lodw: warning: ...``; the exit code is unchanged.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import os
import re
import sys
import warnings
from collections.abc import Iterator, Sequence
from typing import Any

import click
import numpy as np

import lodwlib
from lodwlib import Library, LibrarySpec, LodwError, ScanSpec, Uncertainty, VehicleLimits
from lodwlib.build import BACKENDS
from lodwlib.dynamics import surface_normal
from lodwlib.library import MAX_QUERY_POSITION, MAX_QUERY_SPEED
from lodwlib.libspec import PRESETS
from lodwlib.planner import Planner, PlannerSettings, SurfacePrediction
from lodwlib.storage import atomic_path

__all__ = ["MAX_QUAD_ACCELERATION", "cli"]

#: Bound on each acceleration component of ``--quad-state`` (m/s^2); its positions and velocities are
#: bounded by the library's :data:`~lodwlib.library.MAX_QUERY_POSITION` and
#: :data:`~lodwlib.library.MAX_QUERY_SPEED`, as a queried surface is.
MAX_QUAD_ACCELERATION = 1e3


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _check_counts(command: click.Command, args: Sequence[str], help_names: Sequence[str]) -> None:
    """Check the number count of every multi-number option before click parses ``args``.

    click gives an option with ``nargs=9`` the next nine tokens whatever they are, so eight
    numbers followed by ``--inclination-deg`` end in "'--inclination-deg' is not a valid float".
    The values of an option are the tokens up to the next option (a token that starts with ``-``
    and is not a number, so ``-3`` and ``-inf`` are values).
    """
    multi = {name: p for p in command.params if isinstance(p, click.Option) and p.nargs > 1 for name in p.opts}
    if not multi or any(a in help_names for a in args):
        return
    takes_arguments = any(isinstance(p, click.Argument) for p in command.params)
    for i, token in enumerate(args):
        if token == "--":
            return
        opt = multi.get(token)
        if opt is None:
            continue
        j = i + 1
        while j < len(args) and args[j] != "--" and not (args[j].startswith("-") and len(args[j]) > 1
                                                          and not _is_number(args[j])):
            j += 1
        given = j - i - 1
        if given < opt.nargs or (given > opt.nargs and not takes_arguments):
            noun = "numbers" if isinstance(opt.type, (click.types.FloatParamType, click.types.IntParamType)) \
                else "values"
            what = f" ({opt.metavar})" if opt.metavar else ""
            raise click.BadParameter(f"needs {opt.nargs} {noun}{what}, got {given}", param_hint=f"'{token}'")


class _Command(click.Command):
    """Click command that checks the count of its multi-number options first (see :func:`_check_counts`)."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:  # noqa: D102
        _check_counts(self, args, ctx.help_option_names)
        return super().parse_args(ctx, args)


class _OneLineFormatter(logging.Formatter):
    """A log record as one line: no traceback (a logged ``exc_info`` is left out), newlines joined."""

    def format(self, record: logging.LogRecord) -> str:  # noqa: D102
        return " ".join((self._fmt or "%(message)s").replace("%(message)s", record.getMessage()).split())


def _log_warnings_to_stderr() -> None:
    """The library's logged warnings (e.g. a dask cluster without workers) as ``lodw: warning: ...`` lines."""
    log = logging.getLogger("lodwlib")
    if not any(getattr(h, "name", None) == "lodw-cli" for h in log.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.set_name("lodw-cli")
        handler.setLevel(logging.WARNING)
        handler.setFormatter(_OneLineFormatter("lodw: warning: %(message)s"))
        log.addHandler(handler)


class _Group(click.Group):
    """Click group whose errors are one line on stderr with exit code 2."""

    command_class = _Command

    def main(self, *args: Any, **kwargs: Any) -> Any:  # noqa: D102
        kwargs["standalone_mode"] = False
        _log_warnings_to_stderr()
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
        raise click.BadParameter(f"must be in [0, 90], got {value:g}", param_hint="'--inclination-deg'")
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
            lodwlib.inclination_of(normal)  # checks it: unit, n_z >= 0
            return None, np.array(normal, dtype=float)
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


def _bounded(values: tuple[float, ...], hint: str, bounds: Sequence[tuple[float, str, str]]) -> np.ndarray:
    """``values`` as an array, checked finite and within ``bounds``.

    ``bounds`` splits ``values`` into equal groups, one ``(bound, unit, name of the bound)`` each:
    every component of a group must be within ``+-bound``.
    """
    arr = np.array(values, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise click.BadParameter(f"must be finite numbers, got {' '.join(f'{v:g}' for v in values)}",
                                 param_hint=f"'{hint}'")
    size = len(values) // len(bounds)
    for g, (bound, unit, name) in enumerate(bounds):
        part = arr[g * size:(g + 1) * size]
        if np.any(np.abs(part) > bound):
            what = "" if len(bounds) == 1 else f"{('positions', 'velocities', 'accelerations')[g]} "
            raise click.BadParameter(
                f"{what}must be within +-{bound:g} {unit} ({name}), got {' '.join(f'{v:g}' for v in part)}",
                param_hint=f"'{hint}'")
    return arr


_POSITION_BOUND = (MAX_QUERY_POSITION, "m", "MAX_QUERY_POSITION")
_SPEED_BOUND = (MAX_QUERY_SPEED, "m/s", "MAX_QUERY_SPEED")
_ACCELERATION_BOUND = (MAX_QUAD_ACCELERATION, "m/s^2", "MAX_QUAD_ACCELERATION")


def _check_output(path: str | None, hint: str) -> None:
    """Refuse an output file that cannot be written, before any work is done (the message names ``path``)."""
    if path is None:
        return
    full = os.path.abspath(path)
    folder = os.path.dirname(full)
    if os.path.isdir(full):
        raise click.BadParameter(f"{path!r} is a directory", param_hint=f"'{hint}'")
    if not os.path.exists(folder):
        raise click.BadParameter(f"cannot write {path!r}: folder {folder!r} does not exist", param_hint=f"'{hint}'")
    if not os.path.isdir(folder):
        raise click.BadParameter(f"cannot write {path!r}: {folder!r} is not a folder", param_hint=f"'{hint}'")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise click.BadParameter(f"cannot write {path!r}: folder {folder!r} is not writable", param_hint=f"'{hint}'")


def _os_reason(exc: BaseException) -> str:
    """The operating system's reason of a failed write, without the temporary file's name."""
    errno = getattr(exc, "errno", None)
    if errno:
        return os.strerror(errno)
    found = re.search(r"error message = '([^']*)'", str(exc))  # h5py's wording
    return found.group(1) if found else type(exc).__name__


@contextlib.contextmanager
def _writing(path: str, hint: str) -> Iterator[None]:
    """Turn a failed write of ``path`` into one error line naming ``path`` (not a temporary file)."""
    try:
        yield
    except OSError as exc:
        raise LodwError(f"{hint}: cannot write {path!r}: {_os_reason(exc)}") from exc
    except LodwError as exc:
        if isinstance(exc.__cause__, OSError):
            raise LodwError(f"{hint}: cannot write {path!r}: {_os_reason(exc.__cause__)}") from exc
        raise


@contextlib.contextmanager
def _recorded_warnings() -> Iterator[list[warnings.WarningMessage]]:
    """Record every Python warning raised inside (printed later by :func:`_warn`, one line each)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield caught


#: Topics of the CLI's own warnings: a recorded Python warning matching one already printed is dropped.
_WARNING_TOPICS = {
    "extrapolated": re.compile(r"clamp|extrapolat|outside the (library )?grid", re.IGNORECASE),
    "below_ground": re.compile(r"below (the )?ground", re.IGNORECASE),
}


def _warn(own: dict[str, str], recorded: Sequence[warnings.WarningMessage]) -> list[str]:
    """Print ``own`` warnings (by topic) and the recorded ones, one line each on stderr; return the lines.

    A recorded warning is dropped when it repeats a line already printed or one of ``own``'s topics.
    """
    lines = list(own.values())
    for w in recorded:
        text = " ".join(str(w.message).split())
        if text in lines or any(_WARNING_TOPICS[t].search(text) for t in own):
            continue
        lines.append(text)
    for line in lines:
        click.echo(f"lodw: warning: {line}", err=True)
    return lines


def _track_velocity(velocity: np.ndarray, normal: np.ndarray | None) -> np.ndarray:
    """The surface velocity in the heading frame of ``normal`` (the library's speed axis reads it there)."""
    if normal is None:
        return velocity
    heading = lodwlib.surface_heading(normal, velocity)
    return lodwlib.dynamics.heading_rotation(heading).T @ velocity


def _clamped(lib: Library, height: float, inclination: float, velocity: np.ndarray) -> str:
    """A warning for a surface outside the library grid (the lookup clamps it), or ``""``."""
    coords = {"height": (height, "m", 1.0), "inclination": (inclination, "deg", 180.0 / math.pi)}
    if lib.spec.surface_speed is not None:
        coords["surface_speed"] = (float(lib.spec.speed_direction @ velocity), "m/s", 1.0)
    out = []
    for axis, grid in lib.grid.items():
        x, unit, scale = coords[axis]
        if x < grid[0] or x > grid[-1]:
            out.append(f"{axis} {x * scale:g} {unit} outside [{grid[0] * scale:g}, {grid[-1] * scale:g}]")
    if not out:
        return ""
    return "surface outside the library grid (" + "; ".join(out) + "): the lookup was clamped to the grid " \
           "(extrapolated)"


def _below_ground(states: np.ndarray, ground: float, what: str, index: str) -> str:
    """A warning when any state's z is below ``ground`` (m), or ``""``.

    ``what`` names the states (plural), ``index`` their index in the printed table.
    """
    low = np.nonzero(states[:, 2] < ground)[0]
    if low.size == 0:
        return ""
    k = int(low[np.argmin(states[low, 2])])
    return (f"{low.size} of {states.shape[0]} {what} below the ground (z < ground_height {ground:g} m; "
            f"lowest z {states[k, 2]:.3f} m at {index} = {k})")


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
    """Look up the LODW chain for a detected surface (interpolated, moved by Property 2; world frame).

    Warns (stderr) when the surface is outside the library grid (the lookup is clamped to it)
    or when states of the chain are below the ground.
    """
    phi, n = _surface_orientation(inclination_deg, heading_deg, normal)
    p = _bounded(surface_position, "--surface-position", [_POSITION_BOUND])
    v = _bounded(surface_velocity, "--surface-velocity", [_SPEED_BOUND])
    with _recorded_warnings() as recorded:
        lib = Library.open(library)
        seq = lib.query(p, v, phi, normal=n)
    ground = lib.spec.limits.ground_height
    own = {}
    if seq.extrapolated:
        own["extrapolated"] = (_clamped(lib, float(p[2]), seq.inclination, _track_velocity(v, n))
                               or "the lookup was clamped to the library grid (extrapolated)")
    below = _below_ground(np.asarray(seq.states), ground, "chain states", "k")
    if below:
        own["below_ground"] = below
    lines = _warn(own, recorded)
    if as_json:
        click.echo(json.dumps({**_chain_json(seq), "below_ground": bool(below), "warnings": lines,
                               "library": lib.path, "normal": None if n is None else n.tolist()}))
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
            raise click.BadParameter(f"must be finite, got {h:g}", param_hint="'--height'")
    plot(Library.open(file), out, inclinations=phis, heights=list(heights) or None)
    click.echo(f"wrote {out}")


#: Sample rate of ``lodw plan --csv`` (Hz).
CSV_RATE = 100.0
_CSV_HEADER = "t,px,py,pz,vx,vy,vz,ax,ay,az,jx,jy,jz"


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
    Warns (stderr) when the surface at the rendezvous is outside the library grid (OW: the
    lookup is clamped to it) or when waypoints or the trajectory go below the ground.
    """
    phi, n = _surface_orientation(inclination_deg, heading_deg, normal)
    x = _bounded(quad_state, "--quad-state", [_POSITION_BOUND, _SPEED_BOUND, _ACCELERATION_BOUND])
    p_s = _bounded(surface_position, "--surface-position", [_POSITION_BOUND])
    v_s = _bounded(surface_velocity, "--surface-velocity", [_SPEED_BOUND])
    _check_output(csv_out, "--csv")
    if n is None:
        assert phi is not None  # _surface_orientation gives exactly one of the two
        surf = SurfacePrediction(0.0, p_s, v_s, phi)
    else:
        surf = SurfacePrediction(0.0, p_s, v_s, normal=n)
    with _recorded_warnings() as recorded:
        lib = Library.open(library)
        planner = Planner(lib, method=method, settings=PlannerSettings(time_budget=None))
        res = planner.step(0.0, x, surf)
    traj = res.trajectory
    ow = method == "ow"
    segments = []
    own = {}
    table = None
    if traj is not None:
        b = traj.segment_times
        segments = [{"start": float(s), "end": float(e), "duration": float(e - s),
                     "to": f"waypoint {res.k - i}" if res.k - i > 0 else "target"}
                    for i, (s, e) in enumerate(zip(b[:-1], b[1:], strict=True))]
        if ow:
            clamped = _clamped(lib, float(surf.state_at(res.end_time)[0][2]), surf.inclination, _track_velocity(v_s, n))
            if clamped:
                own["extrapolated"] = clamped
        ground = lib.spec.limits.ground_height
        below = _below_ground(res.waypoints, ground, "waypoints" if ow else "terminal states", "i")
        table = traj.tabulate(CSV_RATE)
        if not below and np.min(table[:, 3]) < ground:
            j = int(np.argmin(table[:, 3]))
            below = (f"the trajectory goes below the ground (z < ground_height {ground:g} m; lowest z "
                     f"{table[j, 3]:.3f} m at t = {table[j, 0]:.2f} s)")
        if below:
            own["below_ground"] = below
    lines = _warn(own, recorded)
    if as_json:
        click.echo(json.dumps({
            "status": str(res.status), "reason": res.reason, "method": method, "library": lib.path,
            "T_f": res.T_f if traj is not None else None, "end_time": res.end_time if traj is not None else None,
            "k": res.k, "ruckig_calls": res.ruckig_calls, "state_outside_limits": res.state_outside_limits,
            "frame_yaw": res.frame_yaw,
            "target": res.target.tolist() if res.target is not None else None,
            "waypoints": res.waypoints.tolist(), "segments": segments,
            "extrapolated": "extrapolated" in own, "below_ground": "below_ground" in own, "warnings": lines,
        }))
    else:
        source = f" from {lib.path}" if ow else ""
        click.echo(f"plan ({method}){source}: status {res.status}" + (f" ({res.reason})" if res.reason else ""))
        if traj is not None:
            via = f"forward-nearest LODW k = {res.k}, " if ow else ""
            click.echo(f"T_f = {res.T_f:.4f} s (rendezvous at t = {res.end_time:.4f} s), {via}"
                       f"{res.ruckig_calls} ruckig calculations")
            cols = ["i", "t (s)", "px", "py", "pz", "vx", "vy", "vz", "ax", "ay", "az"]
            if ow:
                click.echo("waypoints (i segments before the rendezvous; 0 is the terminal state):")
            else:
                click.echo("TE: straight to the target, no waypoints; terminal state:")
            click.echo("".join(f"{c:>9}" for c in cols))
            for i, w in enumerate(res.waypoints):
                when = res.end_time - i * lib.segment_time
                click.echo(f"{i:>9d}{when:>9.3f}" + "".join(f"{v:>9.3f}" for v in w))
            click.echo("segments:")
            for seg in segments:
                click.echo(f"  {seg['start']:8.4f} -> {seg['end']:8.4f} s ({seg['duration']:.4f} s) to {seg['to']}")
    if traj is None:
        click.echo(f"lodw: no plan: {res.reason}", err=True)
        return 1
    if csv_out is not None:
        assert table is not None  # a plan exists here (no plan returned above)
        with _writing(csv_out, "--csv"), atomic_path(csv_out) as tmp:
            np.savetxt(tmp, table, delimiter=",", header=_CSV_HEADER, comments="", fmt="%.9g")
        if not as_json:
            click.echo(f"wrote {csv_out}")
    if plot_out is not None:
        from lodwlib.plotting import plot_plan

        plot_plan(res, surf, plot_out, planner.limits)
        if not as_json:
            click.echo(f"wrote {plot_out}")
    return 0


def _sim_option(name: str, help_text: str, **kw: Any) -> Any:
    """An option of ``lodw sim`` setting the Scenario field ``name`` (its default the Scenario's; only
    a value given on the command line overrides a ``--config`` file)."""
    from lodwlib.sim.scenario import Scenario

    default = getattr(Scenario(), name)
    return click.option("--" + name.replace("_", "-"), name, type=kw.pop("type", float), default=default,
                        show_default=default is not None, help=help_text, **kw)


def _scenario_options(f: Any) -> Any:
    """The scenario options of ``lodw sim`` and ``lodw sitl`` (Scenario fields, ``--state-noise``, ``--latency``)."""
    decorators = [
        _sim_option("inclination_deg", "Surface inclination (degrees)."),
        _sim_option("speed", "Nominal car speed along its heading (m/s, >= 0: the car drives away from the "
                    "quadrotor)."),
        _sim_option("heading_deg", "The car's direction of travel, yaw from +x (degrees; 90 = along +Y)."),
        _sim_option("yaw_rate", "The car's turn rate on a curve (rad/s; 0: straight; not on the sagittal plant)."),
        _sim_option("height", "Contact point above the ground (m)."),
        _sim_option("detect_noise", "Half-width of the uniform detection noise along the track and vertically (m)."),
        _sim_option("vel_fluct_y", "Half-width of the car's frame-to-frame velocity jitter along the track (m/s)."),
        _sim_option("vel_fluct_z", "Half-width of the car's frame-to-frame vertical velocity jitter (m/s)."),
        _sim_option("fluct_std", "Std of the car's slowly varying speed error (Ornstein-Uhlenbeck, m/s)."),
        _sim_option("fluct_tau", "Time constant of the car's speed error (s)."),
        _sim_option("wind", "Mean wind with gusts (m/s), against the car's direction of travel unless "
                    "--wind-dir-deg."),
        _sim_option("wind_dir_deg", "Direction the wind blows towards, yaw from +x (degrees)."),
        _sim_option("hover_thrust_error", "Half-width of the px4 plant's relative hover-thrust estimate error."),
        _sim_option("trajectory_family", "Planner trajectories: ruckig or polynomial (minimum-jerk quintics).",
                    type=click.Choice(["ruckig", "polynomial"])),
        _sim_option("offboard_mode", "The px4 plant's offboard mode: attitude (quaternion + thrust) or rate (body "
                    "rates + thrust, the controller closing the attitude loop).",
                    type=click.Choice(["attitude", "rate"])),
        click.option("--state-noise", type=click.FloatRange(min=0.0), default=None, show_default="1",
                     help="Scale of the state estimate's noise (1: 2 cm, 5 cm/s, 1 deg, 0.2 m/s^2; 0: exact)."),
        click.option("--latency", type=click.FloatRange(min=0.0), default=None, show_default="1",
                     help="Scale of the state and detection latencies and the compute delay (1: 20 ms, 50 ms, "
                          "one period; 0: none)."),
    ]
    for decorator in reversed(decorators):
        f = decorator(f)
    return f


def _scenario_config(config: str | None, state_noise: float | None, latency: float | None,
                     scenario_options: dict[str, Any]) -> Any:
    """The :class:`~lodwlib.sim.simconfig.SimConfig` of :func:`_scenario_options` (explicit options override
    ``--config``'s; the sensor scales applied to its scenario); ``--speed`` must be >= 0."""
    from lodwlib import sim as S
    from lodwlib.sim.simconfig import SimConfig, load_sim_config

    speed = scenario_options["speed"]
    if not speed >= 0.0:  # NaN too
        raise click.BadParameter(
            f"must be >= 0 m/s, got {speed:g}: a negative speed is the car reversing towards the quadrotor's "
            "start, and the scenario (following from behind, the success box) assumes it drives away",
            param_hint="'--speed'")
    ctx = click.get_current_context()
    given = {k: v for k, v in scenario_options.items()
             if ctx.get_parameter_source(k) not in (click.core.ParameterSource.DEFAULT, None)}
    cfg = load_sim_config(config, **given) if config is not None else SimConfig(S.Scenario(**given))
    if state_noise is not None or latency is not None:
        sc = cfg.scenario.scale_sensors(1.0 if state_noise is None else state_noise,
                                        1.0 if latency is None else latency)
        cfg = dataclasses.replace(cfg, scenario=sc)
    return cfg


@cli.command()
@click.option("--method", type=str, default="ow+tr", show_default=True,
              help="<ow|te>+<tr|tr-paper|at|at+d>, or oracle (ow = ow+at, te = te+at).")
@click.option("--trials", type=click.IntRange(min=1), default=100, show_default=True)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Study seed: trial i uses the same randomness for every method.")
@click.option("--jobs", type=click.IntRange(min=1), default=1, show_default=True, help="Worker processes.")
@click.option("--backend", type=click.Choice(BACKENDS), default="loky", show_default=True,
              help="loky: processes on this machine; dask: a dask.distributed cluster.")
@click.option("--scheduler", type=str, default=None, help="dask scheduler address (default: a LocalCluster).")
@click.option("--plant", type=click.Choice(["sagittal", "rotorpy", "px4"]), default="sagittal", show_default=True,
              help="rotorpy and px4 (PX4's cascade on RotorPy at the rotor level) need lodwlib[rotorpy].")
@click.option("--config", "config", type=click.Path(dir_okay=False), default=None,
              help="TOML file: [scenario], [vehicle], [px4] tables (explicit options override it).")
@_scenario_options
@click.option("--library", "library", type=click.Path(dir_okay=False), default=None,
              help="Library file (default: the shipped library).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--plot", "plot_out", type=click.Path(dir_okay=False), default=None,
              help="Draw trial 0 (path, surface over time, planned trajectories, LODWs).")
@click.option("--log", "log_out", type=click.Path(dir_okay=False), default=None,
              help="Write every trial's outcome and impact state to an HDF5 file.")
@click.option("--progress/--no-progress", default=None, help="Progress bar (default: when stderr is a terminal).")
def sim(method: str, trials: int, seed: int, jobs: int, backend: str, scheduler: str | None, plant: str,
        config: str | None, state_noise: float | None,
        latency: float | None, library: str | None, as_json: bool, plot_out: str | None, log_out: str | None,
        progress: bool | None, **scenario_options: Any) -> None:
    """Closed-loop perching trials (the paper's Section V scenario by default) and their statistics.

    The car drives like a car and the controller is told what a flight controller knows (noisy,
    late state; late detections; a compute delay); see docs/simulation.md.
    """
    from lodwlib import sim as S

    m = S.resolve_method(method)
    cfg = _scenario_config(config, state_noise, latency, scenario_options)
    _check_output(log_out, "--log")
    sc = cfg.scenario
    if plant in ("rotorpy", "px4"):
        try:
            import rotorpy  # noqa: F401
        except ImportError as exc:
            raise LodwError(f"plant {plant!r} needs RotorPy: pip install 'lodwlib[rotorpy]'") from exc
    plant_arg: Any = cfg.px4_factory() if plant == "px4" else plant
    show = sys.stderr.isatty() if progress is None else progress
    results = S.run_trials(m, sc, trials=trials, seed=seed, jobs=jobs, library=library, plant=plant_arg,
                           progress=show, backend=backend,
                           scheduler=scheduler)
    summary = S.summarize(results)
    summary.update({"seed": seed, "plant": plant, "scenario": sc.to_dict()})
    if log_out is not None:
        from lodwlib.storage import write_table

        imp = [r.impact or {} for r in results]
        nan = float("nan")
        with _writing(log_out, "--log"):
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
        res0 = S.run_trial(m, sc, seed, 0, lib, plant=plant_arg, log=log)
        plot_trial(log, res0, sc.inclination, plot_out, plant=plant)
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


@cli.command()
@click.option("--listen", "url", type=str, required=True,
              help="MAVLink URL as pymavlink takes it: udpout:127.0.0.1:14540 sends to a bridge listening with "
                   "udpin:127.0.0.1:14540 (as PX4 SITL does); udpin:HOST:PORT waits for the bridge's first packet.")
@click.option("--plant", type=click.Choice(["px4", "rotorpy", "sagittal"]), default="px4", show_default=True,
              help="px4 and rotorpy need lodwlib[rotorpy]; the px4 plant flies the normalised thrust it receives.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="The trial's study seed.")
@click.option("--index", type=click.IntRange(min=0), default=0, show_default=True,
              help="The trial's index (lodw sim's trial i of --seed).")
@click.option("--config", "config", type=click.Path(dir_okay=False), default=None,
              help="TOML file: [scenario], [vehicle], [px4] tables (explicit options override it).")
@_scenario_options
@click.option("--library", "library", type=click.Path(dir_okay=False), default=None,
              help="Library whose contact offset and ground height judge the impact (default: the shipped one).")
@click.option("--realtime", is_flag=True, help="Step the world with the wall clock (default: lockstep).")
@click.option("--drop", type=click.FloatRange(min=0.0, max=0.99), default=0.0, show_default=True,
              help="Probability of losing each packet, both directions (seeded by the trial).")
@click.option("--delay", type=click.FloatRange(min=0.0, max=10.0), default=0.0, show_default=True,
              help="Hold each packet this long (s, the vehicle's clock), both directions.")
@click.option("--step-timeout", type=click.FloatRange(min=0.0, min_open=True), default=0.1, show_default=True,
              help="Lockstep: longest wait for a setpoint per control period (s, wall clock).")
@click.option("--link-timeout", type=click.FloatRange(min=0.0, min_open=True), default=2.0, show_default=True,
              help="End when no setpoint has arrived for this long (s, wall clock).")
@click.option("--offboard-loss", type=click.FloatRange(min=0.0, min_open=True), default=1.0, show_default=True,
              help="End when no setpoint has arrived for this long of the vehicle's clock (s; PX4's COM_OF_LOSS_T: "
                   "the last setpoint is held until then).")
@click.option("--start-timeout", type=click.FloatRange(min=0.0, min_open=True), default=60.0, show_default=True,
              help="End when no first setpoint arrives within this long (s, wall clock).")
def sitl(url: str, plant: str, seed: int, index: int, config: str | None, state_noise: float | None,
         latency: float | None, library: str | None, realtime: bool, drop: float, delay: float, step_timeout: float,
         link_timeout: float, offboard_loss: float, start_timeout: float, **scenario_options: Any) -> None:
    """A MAVLink test vehicle: lodw sim's trial (--seed, --index) behind MAVLink, as PX4 presents it.

    Armed from the start, OFFBOARD once it has had setpoints for 1 s and the car has reached the speed at
    which lodw sim starts the perch (so lodw fly --engage-after 0 starts where lodw sim does).  Prints one
    JSON line (success, reason, impact, ...) when the trial ends; a failed perch exits 0.  See docs/mavlink.md.
    """
    from lodwlib.sim.sitl import SitlSettings, serve

    cfg = _scenario_config(config, state_noise, latency, scenario_options)
    settings = SitlSettings(realtime=realtime, drop=drop, delay=delay, step_timeout=step_timeout,
                            link_timeout=link_timeout, offboard_loss=offboard_loss, start_timeout=start_timeout)
    if plant in ("rotorpy", "px4"):
        try:
            import rotorpy  # noqa: F401
        except ImportError as exc:
            raise LodwError(f"plant {plant!r} needs RotorPy: pip install 'lodwlib[rotorpy]'") from exc
    try:
        result = serve(url, cfg.scenario, seed, index, library=library, plant=plant, settings=settings, config=cfg)
    except KeyboardInterrupt:
        click.echo("lodw: interrupted", err=True)
        sys.exit(130)
    click.echo(json.dumps(result.to_dict()))


#: Tables of ``lodw fly --config``: the controller's, the planner's, the estimator's and the clock filter's settings.
_FLY_TABLES = ("controller", "planner", "estimator", "clock")


def _fly_config(path: str | None) -> tuple[dict[str, Any], dict[str, Any]]:
    """``lodw fly --config``'s settings objects by table (absent tables: not in the dict), and the raw tables."""
    if path is None:
        return {}, {}
    from lodwlib.config import read_toml
    from lodwlib.estimator import EstimatorSettings
    from lodwlib.mavlink.clock import ClockSettings

    classes: dict[str, Any] = {"controller": lodwlib.ControllerSettings, "planner": PlannerSettings,
               "estimator": EstimatorSettings, "clock": ClockSettings}
    raw = read_toml(path)
    unknown = sorted(set(raw) - set(_FLY_TABLES))
    if unknown:
        raise click.BadParameter(f"unknown table(s) {unknown} in {path!r}; accepted: {list(_FLY_TABLES)}",
                                 param_hint="'--config'")
    out = {}
    for key, body in raw.items():
        if not isinstance(body, dict):
            raise click.BadParameter(f"[{key}] in {path!r} must be a table", param_hint="'--config'")
        if key == "controller" and {"state_latency", "actuation_delay"} & set(body):
            raise click.BadParameter("give the delays as --state-latency / --actuation-delay, not in [controller]",
                                     param_hint="'--config'")
        out[key] = classes[key].from_dict(body)
    return out, raw


@cli.command()
@click.option("--connect", "url", type=str, required=True,
              help="Link to the vehicle, as pymavlink takes it: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
                   "tcpin:HOST:PORT, or a serial device /dev/ttyUSB0,921600.")
@click.option("--mass", type=float, required=True, help="Vehicle mass (kg).")
@click.option("--hover-thrust", type=float, default=0.5, show_default=True,
              help="PX4's MPC_THR_HOVER: normalised thrust that holds the weight.")
@click.option("--library", "library", type=click.Path(dir_okay=False), default=None,
              help="Library file (default: the shipped library).")
@click.option("--method", type=str, default="ow+tr", show_default=True,
              help="<ow|te>+<tr|tr-paper|at|at+d> (ow = ow+at, te = te+at).")
@click.option("--engage-after", type=float, default=2.0, show_default=True,
              help="Start the perch this long after the vehicle reports armed and OFFBOARD (s).")
@click.option("--connect-timeout", type=float, default=10.0, show_default=True,
              help="Longest wait for the vehicle's first HEARTBEAT and state, and its first LANDING_TARGET (s).")
@click.option("--duration", type=float, default=120.0, show_default=True, help="Longest run in all (s).")
@click.option("--target-system", type=int, default=1, show_default=True,
              help="The vehicle's MAVLink system id (other systems are ignored).")
@click.option("--rate-mode", is_flag=True, help="Send body rates and thrust (attitude ignored).")
@click.option("--log", "log_out", type=click.Path(dir_okay=False), default=None,
              help="Write the bridge's samples (times, states, setpoints, stage) to an HDF5 file.")
@click.option("--arm", is_flag=True, help="Arm the vehicle (MAV_CMD_COMPONENT_ARM_DISARM).")
@click.option("--offboard", is_flag=True, help="Switch the vehicle to OFFBOARD (MAV_CMD_DO_SET_MODE 1, 6).")
@click.option("--rate", type=float, default=30.0, show_default=True, help="Control rate (Hz, >= 30).")
@click.option("--stale-timeout", type=float, default=0.3, show_default=True,
              help="Failsafe when no new state or detection arrived for this long (s).")
@click.option("--state-latency", type=float, default=None, show_default="measured",
              help="State latency the controller is told (s; default: measured while connecting).")
@click.option("--actuation-delay", type=float, default=None, show_default="measured",
              help="Actuation delay the controller is told (s; default: compute allowance + link delay).")
@click.option("--time-budget", type=float, default=0.02, show_default=True,
              help="The planner's FindTime budget (s; 0: unbounded and deterministic, as lodw sim).")
@click.option("--source-system", type=int, default=1, show_default=True, help="The bridge's own system id.")
@click.option("--source-component", type=int, default=191, show_default=True,
              help="The bridge's own component id (191: MAV_COMP_ID_ONBOARD_COMPUTER).")
@click.option("--config", "config", type=click.Path(dir_okay=False), default=None,
              help="TOML file: [controller], [planner], [estimator], [clock] tables (scripts/fly_config.py writes "
                   "those of the controller lodw sim flies).")
def fly(url: str, mass: float, hover_thrust: float, library: str | None, method: str, engage_after: float,
        connect_timeout: float, duration: float, target_system: int, rate_mode: bool, log_out: str | None, arm: bool,
        offboard: bool, rate: float, stale_timeout: float, state_latency: float | None,
        actuation_delay: float | None, time_budget: float, source_system: int, source_component: int,
        config: str | None) -> int:
    """Fly the perch on a PX4 vehicle over MAVLink (SET_ATTITUDE_TARGET at the control rate).

    Exit codes: 0 the perch is done; 3 a failsafe (level climb for 1 s, then the stream stops and
    PX4's offboard-loss failsafe takes over) or a vehicle that never answered or is not PX4;
    130 Ctrl-C (the same failsafe); 2 bad input.  See docs/mavlink.md.
    """
    try:
        import pymavlink  # noqa: F401
    except ImportError as exc:
        raise LodwError("lodw fly needs pymavlink: pip install 'lodwlib[mavlink]'") from exc
    from lodwlib.controller import resolve_controller_method
    from lodwlib.mavlink import bridge as B

    resolve_controller_method(method)
    _check_output(log_out, "--log")
    tables, raw = _fly_config(config)
    settings = B.FlySettings(
        connect=url, mass=mass, hover_thrust=hover_thrust, library=library, method=method, engage_after=engage_after,
        connect_timeout=connect_timeout, duration=duration, target_system=target_system, rate_mode=rate_mode,
        rate=rate, stale_timeout=stale_timeout, arm=arm, offboard=offboard, source_system=source_system,
        source_component=source_component, state_latency=state_latency, actuation_delay=actuation_delay,
        time_budget=None if time_budget == 0.0 else time_budget)
    if "planner" in tables and "time_budget" not in raw["planner"]:  # --time-budget, unless the table sets it
        tables["planner"] = tables["planner"].replace(time_budget=settings.time_budget)
    try:
        bridge = B.Bridge(settings, controller_settings=tables.get("controller"),
                          planner_settings=tables.get("planner"), estimator_settings=tables.get("estimator"),
                          clock_settings=tables.get("clock"))
        res = bridge.run()
    except KeyboardInterrupt:
        click.echo("lodw: interrupted (Ctrl-C) before the vehicle was connected", err=True)
        return B.EXIT_INTERRUPTED
    if log_out is not None:
        with _writing(log_out, "--log"):
            B.write_fly_log(log_out, res, settings)
    climb = f"level climb for {settings.climb_time:g} s, stream stopped"
    if res.exit_code == B.EXIT_OK:
        click.echo(f"fly: done: {res.reason}")
    elif res.exit_code == B.EXIT_INTERRUPTED:
        click.echo(f"lodw: interrupted (Ctrl-C): {climb if res.counts.get('climb_setpoints') else 'nothing sent'}",
                   err=True)
    elif res.counts.get("climb_setpoints"):
        click.echo(f"lodw: failsafe: {res.reason}; {climb}", err=True)
    else:
        click.echo(f"lodw: error: {res.reason}", err=True)
    if log_out is not None and res.exit_code == B.EXIT_OK:
        click.echo(f"wrote {log_out}")
    return res.exit_code
