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
