"""The ``lodw`` command line: version, compute (table/JSON), one-line errors with exit 2."""

from __future__ import annotations

import json
import math
import os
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


# ----------------------------------------------------------------- what a new user found (in-process: fast)
def _invoke(*args: str) -> tuple[int, str, list[str]]:
    """Exit code, stdout and the non-empty stderr lines of ``lodw args`` run in this process."""
    r = CliRunner().invoke(cli, list(args))
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    return r.exit_code, r.stdout, [ln for ln in r.stderr.splitlines() if ln.strip()]


def _one_error(code: int, err: list[str], *words: str) -> None:
    assert code == 2 and len(err) == 1 and err[0].startswith("lodw: error:"), err
    assert "Traceback" not in err[0] and "internal error" not in err[0]
    for w in words:
        assert w in err[0], (w, err[0])


SURF = ["--inclination-deg", "70", "--surface-velocity", "0", "3", "0"]
QUAD = ["--quad-state", "0", "-3", "2", "0", "3", "0", "0", "0", "0"]


def _with(args: list[str], opt: str, *values: str) -> list[str]:
    """``args`` with the values of ``opt`` (however many it had) replaced by ``values``."""
    i = args.index(opt)
    j = i + 1
    while j < len(args) and not args[j].startswith("--"):
        j += 1
    return args[:i + 1] + list(values) + args[j:]


@pytest.mark.parametrize("opt, values, words", [
    ("--surface-position", ("0", "0", "1e308"), ("MAX_QUERY_POSITION", "1e+06 m", "1e+308")),
    ("--surface-position", ("-2e6", "0", "1.2"), ("MAX_QUERY_POSITION",)),
    ("--surface-velocity", ("0", "3e3", "0"), ("MAX_QUERY_SPEED", "1000 m/s")),
    ("--quad-state", ("0", "-3", "1e7", "0", "3", "0", "0", "0", "0"), ("positions", "MAX_QUERY_POSITION")),
    ("--quad-state", ("0", "-3", "2", "0", "-5e3", "0", "0", "0", "0"), ("velocities", "MAX_QUERY_SPEED")),
    ("--quad-state", ("0", "-3", "2", "0", "3", "0", "0", "0", "1e300"), ("accelerations", "MAX_QUAD_ACCELERATION")),
])
def test_plan_and_query_bounds_are_input_errors(opt: str, values: tuple[str, ...], words: tuple[str, ...]) -> None:
    args = ["plan", *QUAD, *SURF, "--surface-position", "0", "0", "1.2"]
    code, _, err = _invoke(*_with(args, opt, *values))
    _one_error(code, err, f"'{opt}'", *words)
    if opt != "--quad-state":
        args = ["query", *SURF, "--surface-position", "0", "0", "1.2"]
        code, _, err = _invoke(*_with(args, opt, *values))
        _one_error(code, err, f"'{opt}'", *words)


def test_bound_itself_is_accepted() -> None:
    # |x| = MAX_QUERY_POSITION is inside (the library's check is |x| > bound)
    code, out, err = _invoke("query", *SURF, "--surface-position", "1e6", "0", "1.2", "--json")
    assert code == 0 and err == [] and json.loads(out)["extrapolated"] is False


@pytest.mark.parametrize("cmd, opt, values, want, got", [
    ("plan", "--quad-state", ("0", "-3", "2", "0", "3", "0", "0", "0"), 9, 8),
    ("plan", "--quad-state", ("0", "-3", "2", "0", "3", "0", "0", "0", "0", "1"), 9, 10),
    ("plan", "--surface-position", ("0", "-1"), 3, 2),
    ("query", "--surface-velocity", ("0", "3"), 3, 2),
    ("query", "--surface-position", (), 3, 0),
    ("query", "--surface-position", ("1", "2", "3", "4"), 3, 4),
])
def test_number_counts_named(cmd: str, opt: str, values: tuple[str, ...], want: int, got: int) -> None:
    args = [cmd, *SURF, "--surface-position", "0", "0", "1.2"] + (QUAD if cmd == "plan" else [])
    args = _with(args, opt, *values)
    if opt == "--surface-velocity":  # also when it is the last option
        args = args[:args.index(opt)] + args[args.index(opt) + 1 + len(values):] + [opt, *values]
    code, _, err = _invoke(*args)
    _one_error(code, err, f"'{opt}'", f"needs {want} numbers", f"got {got}")
    assert "not a valid float" not in err[0]


def test_number_counts_negative_and_non_numbers() -> None:
    # negative numbers and -inf are values, not options; a word is a value that is not a float
    code, _, err = _invoke("query", *SURF, "--surface-position", "-1", "-2", "-inf")
    _one_error(code, err, "'--surface-position'", "finite")
    code, _, err = _invoke("query", *SURF, "--surface-position", "0", "0", "abc")
    _one_error(code, err, "'--surface-position'", "'abc' is not a valid float")
    code, out, _ = _invoke("query", "--surface-position", "0", "1", "1.2", "-h")
    assert code == 0 and "Usage" in out  # help wins over a short count


def test_query_warns_clamped_and_below_ground() -> None:
    code, out, err = _invoke("query", *SURF, "--surface-position", "0", "0", "-50", "--json")
    assert code == 0 and len(err) == 2 and all(ln.startswith("lodw: warning: ") for ln in err), err
    assert "outside the library grid" in err[0] and "height -50 m outside [0.5, 2]" in err[0]
    assert "5 of 5 chain states below the ground" in err[1] and "ground_height 0 m" in err[1]
    res = json.loads(out)
    assert res["extrapolated"] is True and res["below_ground"] is True and len(res["warnings"]) == 2
    assert min(s[2] for s in res["states"]) < 0
    code, out, err = _invoke("query", *SURF, "--surface-position", "0", "0", "2.5")  # above the grid
    assert code == 0 and len(err) == 1 and "height 2.5 m outside" in err[0] and "EXTRAPOLATED" in out
    code, _, err = _invoke("query", "--inclination-deg", "70", "--surface-position", "0", "0", "1.2",
                           "--surface-velocity", "0", "3", "0")
    assert code == 0 and err == []


def test_plan_warns_clamped() -> None:
    code, out, err = _invoke("plan", *QUAD, *SURF, "--surface-position", "0", "0", "0.3", "--json")
    res = json.loads(out)
    assert code == 0 and res["status"] == "planned"
    assert len(err) == 1 and err[0].startswith("lodw: warning: ") and "height 0.3 m outside [0.5, 2]" in err[0]
    assert res["extrapolated"] is True and res["below_ground"] is False and res["warnings"] == [err[0][15:]]
    assert min(w[2] for w in res["waypoints"]) >= 0.0
    code, out, err = _invoke("plan", *QUAD, *SURF, "--surface-position", "0", "0", "1.2", "--json")
    assert code == 0 and err == [] and json.loads(out)["extrapolated"] is False
    # TE uses no library chain: nothing is clamped
    code, out, err = _invoke("plan", "--method", "te", *QUAD, *SURF, "--surface-position", "0", "0", "0.3")
    assert code == 0 and err == []


def test_plan_te_prints_no_waypoints_or_library() -> None:
    code, out, err = _invoke("plan", "--method", "te", *QUAD, *SURF, "--surface-position", "0", "0", "1.2")
    assert code == 0 and err == []
    assert "TE: straight to the target, no waypoints" in out
    assert "LODW" not in out and "k =" not in out and ".h5" not in out and "waypoint" not in out.replace(
        "no waypoints", "")
    code, out, _ = _invoke("plan", *QUAD, *SURF, "--surface-position", "0", "0", "1.2")
    assert code == 0 and "forward-nearest LODW k = " in out and "default.h5" in out and "TE:" not in out


@pytest.mark.parametrize("where", ["missing folder", "a directory", "folder is a file"])
def test_output_errors_name_the_path(tmp_path, where: str) -> None:
    (tmp_path / "file").write_text("x")
    path = {"missing folder": tmp_path / "missing" / "out", "a directory": tmp_path,
            "folder is a file": tmp_path / "file" / "out"}[where]
    want = {"missing folder": "does not exist", "a directory": "is a directory",
            "folder is a file": "is not a folder"}[where]
    for args, opt in (
        (["plan", *QUAD, *SURF, "--surface-position", "0", "0", "1.2", "--csv"], "--csv"),
        (["sim", "--trials", "1", "--log"], "--log"),
    ):
        code, _, err = _invoke(*args, str(path))
        _one_error(code, err, f"'{opt}'", str(path), want)
        assert ".tmp-" not in err[0] and "h5py" not in err[0] and "synchronously" not in err[0]


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root writes into read-only folders")
def test_output_read_only_folder(tmp_path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        code, _, err = _invoke("plan", *QUAD, *SURF, "--surface-position", "0", "0", "1.2", "--csv",
                               str(ro / "p.csv"))
        _one_error(code, err, "'--csv'", str(ro / "p.csv"), "not writable")
    finally:
        ro.chmod(0o755)


@pytest.mark.skipif(not sys.platform.startswith("linux") or not os.path.isdir("/proc/self"),
                    reason="needs Linux /proc (a folder that passes the checks but refuses new files)")
def test_output_error_at_write_time_names_the_path() -> None:
    # /proc passes the up-front checks but refuses the file: the OS reason, the user's path, no temp name
    code, _, err = _invoke("plan", *QUAD, *SURF, "--surface-position", "0", "0", "1.2", "--csv", "/proc/lodw.csv")
    _one_error(code, err, "--csv", "'/proc/lodw.csv'")
    assert ".tmp-" not in err[0]


def test_sim_refuses_negative_speed_and_takes_heading() -> None:
    code, _, err = _invoke("sim", "--trials", "1", "--speed", "-3")
    _one_error(code, err, "'--speed'", "-3", "reversing")
    code, _, err = _invoke("sim", "--trials", "1", "--speed", "nan")
    _one_error(code, err, "'--speed'")
    code, _, err = _invoke("sim", "--trials", "1", "--heading-deg", "400")
    _one_error(code, err, "heading_deg")
    code, out, err = _invoke("sim", "--trials", "1", "--heading-deg", "45", "--speed", "0", "--json",
                             "--no-progress")
    assert code == 0, err
    assert json.loads(out)["scenario"]["heading_deg"] == 45.0 and json.loads(out)["scenario"]["speed"] == 0.0
    code, out, _ = _invoke("sim", "--help")
    assert "--heading-deg" in out and "[default: 90.0]" in out


def test_one_subprocess_has_no_traceback() -> None:
    # the exact report: 1e308 ended in "internal error: OverflowError" with exit 1
    r = _run("plan", *QUAD, *SURF, "--surface-position", "0", "0", "1e308")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "MAX_QUERY_POSITION" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and "Overflow" not in r.stderr + r.stdout
