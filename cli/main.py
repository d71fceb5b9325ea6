"""``lodw``: a thin click app over lodwlib.

Each command parses options and calls one library function.  Every error
(bad option, invalid value, library error) is one line on stderr and exit
code 2, never a traceback.
"""

from __future__ import annotations

import json
import math
import sys
from typing import Any

import click

import lodwlib
from lodwlib import LodwError, ScanSpec, Uncertainty, VehicleLimits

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
        except click.exceptions.Abort:
            click.echo("lodw: aborted", err=True)
            sys.exit(1)
        if isinstance(rv, int) and rv:
            sys.exit(rv)
        return rv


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
    if not math.isfinite(inclination_deg) or not 0.0 <= inclination_deg <= 90.0:
        raise click.BadParameter(f"must be in [0, 90], got {inclination_deg:g}", param_hint="--inclination-deg")
    spec, limits, unc = _settings(config)
    seq = lodwlib.compute_lodws(height, math.radians(inclination_deg), spec, limits=limits, uncertainty=unc)
    if as_json:
        out = {
            "height": height,
            "inclination": math.radians(inclination_deg),
            "segment_time": seq.segment_time,
            "states": seq.states.tolist(),
            "cover": seq.cover.tolist(),
            "surface_position": seq.surface_position.tolist(),
            "surface_velocity": seq.surface_velocity.tolist(),
            "candidates": seq.candidates.tolist(),
            "feasible": seq.feasible.tolist(),
        }
        click.echo(json.dumps(out))
        return
    click.echo(f"LODW chain: height {height:g} m, inclination {inclination_deg:g} deg, "
               f"T = {seq.segment_time:g} s, N = {seq.n_waypoints}")
    cols = ["k", "t (s)", "px", "py", "pz", "vx", "vy", "vz", "ax", "ay", "az", "cover"]
    click.echo("".join(f"{c:>9}" for c in cols))
    for k, (x, c) in enumerate(zip(seq.states, seq.cover, strict=True)):
        row = [f"{k:>9d}", f"{-k * seq.segment_time:>9.2f}"] + [f"{v:>9.3f}" for v in x] + [f"{c:>9.4f}"]
        click.echo("".join(row))
    click.echo("(t is relative to impact; cover[k] is the expected cover rate of waypoint k towards k-1)")


