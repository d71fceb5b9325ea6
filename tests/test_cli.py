"""The ``lodw`` command line: version, compute (table/JSON), one-line errors with exit 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from click.testing import CliRunner
from lodw_cli.main import cli

import lodwlib


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "lodw_cli", *args], capture_output=True, text=True, timeout=300)


def test_version_and_help() -> None:
    r = CliRunner().invoke(cli, ["--version"])
    assert r.exit_code == 0 and lodwlib.__version__ in r.output
    r = CliRunner().invoke(cli, ["--help"])
    assert r.exit_code == 0 and "compute" in r.output


def test_compute_json(tmp_path) -> None:
    cfg = tmp_path / "c.toml"
    lodwlib.save_config(cfg, lodwlib.ScanSpec(n_waypoints=2, hover_dy=(-2.0, -1.0), hover_dz=(0.0, 0.5),
                                              duration_factors=(1.0, 1.5)))
    r = _run("compute", "--height", "1.2", "--inclination-deg", "70", "--config", str(cfg), "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert {"states", "cover", "segment_time"} <= set(out)
    assert len(out["states"]) == 3 and len(out["states"][0]) == 9 and out["cover"][0] == 1.0
    r = _run("compute", "--height", "1.2", "--inclination-deg", "70", "--config", str(cfg))
    assert r.returncode == 0 and "cover" in r.stdout


@pytest.mark.parametrize(
    "args",
    [
        ["compute", "--height", "1.2", "--inclination-deg", "100"],
        ["compute", "--height", "nan", "--inclination-deg", "70"],
        ["compute", "--height", "0", "--inclination-deg", "70"],
        ["compute", "--height", "abc", "--inclination-deg", "70"],
        ["compute", "--inclination-deg", "70"],
        ["compute", "--height", "1", "--inclination-deg", "70", "--config", "/nonexistent.toml"],
        ["nosuchcommand"],
    ],
)
def test_bad_input_one_line_exit_2(args: list[str]) -> None:
    r = _run(*args)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("lodw: error:"), r.stderr
    assert "Traceback" not in r.stderr
