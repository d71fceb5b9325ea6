"""The examples run as a user runs them (examples/own_loop.py: RotorPy flown through PerchingController)."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytest.importorskip("rotorpy")


def test_own_loop_example_perches() -> None:
    """Two seeded trials of the user's own RotorPy loop: it runs as a script and perches at least once.

    The full check (>= 80 % of 30 trials) is ``python examples/own_loop.py --trials 30``; it takes
    minutes, so CI runs this smoke size.
    """
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "own_loop.py"), "--trials", "2", "--seed", "0"],
                       capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    last = r.stdout.strip().splitlines()[-1]
    assert last.startswith("perched ")
    assert int(last.split()[1].split("/")[0]) >= 1, r.stdout
    imports = [ln for ln in (ROOT / "examples" / "own_loop.py").read_text().splitlines()
               if ln.startswith(("import ", "from "))]
    assert not [ln for ln in imports if "lodwlib.sim" in ln]
    assert [ln for ln in imports if "lodwlib" in ln] == ["from lodwlib import Detection, PerchingController"]


def test_example_library_specs_are_the_default_grid_with_one_change() -> None:
    """The library specs of docs/simulation.md's development experiments: the shipped grid (the default
    preset) with a terminal tangential speed of 0.9 m/s, or with a car-speed axis."""
    from lodwlib.libspec import LibrarySpec

    default = LibrarySpec.preset("default")
    v_tau = LibrarySpec.load(ROOT / "examples" / "library_v_tau_0.9.toml")
    assert (v_tau.height, v_tau.inclination, v_tau.surface_speed) == (default.height, default.inclination, None)
    assert v_tau.scan.tangential_speed == 0.9 and default.scan.tangential_speed == 0.6
    speed = LibrarySpec.load(ROOT / "examples" / "library_speed_axis.toml")
    assert (speed.height, speed.inclination, speed.scan) == (default.height, default.inclination, default.scan)
    assert speed.surface_speed == (1.0, 2.0, 3.0, 4.0, 5.0)
