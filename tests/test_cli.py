"""The ``lodw`` command line: version, compute (table/JSON), one-line errors with exit 2."""

from __future__ import annotations

import json
import math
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


def test_info_query_plot(tiny_library, tmp_path) -> None:
    r = _run("info", tiny_library, "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["cells"] == 6 and info["valid"] == 6 and info["axes"] == ["height", "inclination"]
    assert info["build_seconds"] > 0 and info["file_bytes"] > 0
    r = _run("info", tiny_library)
    assert r.returncode == 0 and "6 valid" in r.stdout
    args = ["query", "--library", tiny_library, "--inclination-deg", "72", "--surface-position", "0.3", "5", "1.2",
            "--surface-velocity", "0", "2.8", "0"]
    r = _run(*args, "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    want = lodwlib.Library.open(tiny_library).query([0.3, 5.0, 1.2], [0.0, 2.8, 0.0], math.radians(72))
    assert out["states"] == want.states.tolist() and out["cover"] == want.cover.tolist()
    assert out["segment_time"] == want.segment_time and out["extrapolated"] is False
    assert out["lookup"] == "interpolated" and len(out["cells"]) == 4
    r = _run(*args)
    assert r.returncode == 0 and "lookup: interpolated" in r.stdout
    png = tmp_path / "lib.png"
    r = _run("plot-library", tiny_library, "--out", str(png), "--inclination-deg", "70", "--height", "1.0")
    assert r.returncode == 0, r.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_query_default_library() -> None:
    r = _run("query", "--inclination-deg", "70", "--surface-position", "0", "4", "1.2", "--surface-velocity",
             "0", "3", "0", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert len(out["states"]) == 5 and out["library"].endswith("default.h5")


@pytest.mark.parametrize(
    "args",
    [
        ["query", "--inclination-deg", "70", "--surface-position", "0", "0", "nan", "--surface-velocity", "0", "3",
         "0"],
        ["query", "--inclination-deg", "100", "--surface-position", "0", "0", "1", "--surface-velocity", "0", "3",
         "0"],
        ["query", "--inclination-deg", "-1", "--surface-position", "0", "0", "1", "--surface-velocity", "0", "3",
         "0"],
        ["query", "--inclination-deg", "70", "--surface-position", "0", "0", "--surface-velocity", "0", "3", "0"],
        ["query", "--inclination-deg", "70", "--surface-position", "0", "0", "1"],
        ["query", "--library", "/nonexistent.h5", "--inclination-deg", "70", "--surface-position", "0", "0", "1",
         "--surface-velocity", "0", "3", "0"],
        ["info", "/nonexistent.h5"],
        ["plot-library", "/nonexistent.h5", "--out", "/tmp/x.png"],
    ],
)
def test_query_info_errors_one_line(args: list[str]) -> None:
    r = _run(*args)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("lodw: error:"), r.stderr


PLAN = ["plan", "--quad-state", "0", "-3", "2", "0", "3", "0", "0", "0", "0", "--inclination-deg", "70",
        "--surface-position", "0", "0", "1.2", "--surface-velocity", "0", "3", "0"]


def test_plan_json_csv_plot(tmp_path) -> None:
    csv, png = tmp_path / "plan.csv", tmp_path / "plan.png"
    r = _run(*PLAN, "--json", "--csv", str(csv), "--plot", str(png))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["status"] == "planned" and out["T_f"] > 0 and 0 <= out["k"] <= 4
    assert len(out["waypoints"]) == out["k"] + 1 and len(out["segments"]) == out["k"] + 1
    assert math.isclose(sum(s["duration"] for s in out["segments"]), out["T_f"], rel_tol=1e-12)
    want = lodwlib.terminal_state([0, 3 * out["T_f"], 1.2], [0, 3, 0], math.radians(70))
    assert max(abs(a - b) for a, b in zip(out["target"], want, strict=True)) < 1e-9
    rows = [line.split(",") for line in csv.read_text().splitlines()]
    assert rows[0] == "t,px,py,pz,vx,vy,vz,ax,ay,az,jx,jy,jz".split(",")
    t = [float(r[0]) for r in rows[1:]]
    assert t[0] == 0.0 and math.isclose(t[-1], out["T_f"], abs_tol=1e-9) and math.isclose(t[1], 0.01)
    assert [float(v) for v in rows[1][1:10]] == [0, -3, 2, 0, 3, 0, 0, 0, 0]
    last = [float(v) for v in rows[-1][1:10]]
    assert max(abs(a - b) for a, b in zip(last, want, strict=True)) < 1e-6
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = _run(*PLAN, "--method", "te")
    assert r.returncode == 0 and "status planned" in r.stdout and "to target" in r.stdout


def test_plan_no_plan_exits_1() -> None:
    args = list(PLAN)
    args[args.index("1.2")] = "-3"  # the surface underground: no perching state
    r = _run(*args)
    assert r.returncode == 1 and "status hold" in r.stdout
    assert r.stderr.strip().startswith("lodw: no plan:") and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("change", [("--quad-state", "nan"), ("--inclination-deg", "91"), ("--method", "xx"),
                                    ("--surface-velocity", "inf"), ("--library", "/nonexistent.h5")])
def test_plan_errors_one_line(change: tuple[str, str], tmp_path) -> None:
    opt, value = change
    args = list(PLAN)
    if opt in args:
        args[args.index(opt) + 1] = value
    else:
        args += [opt, value]
    r = _run(*args)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("lodw: error:"), r.stderr
    r = _run(*PLAN, "--csv", str(tmp_path / "missing" / "p.csv"))
    assert r.returncode == 2 and r.stderr.startswith("lodw: error:")
