"""scripts/envelope.py: each cell is Scenario() with the cell's inclination, speed and heading (smoke size).

The maps of issue 12 are thousands of trials (``python scripts/envelope.py --trials 12 --seed 1000000``,
minutes on 2 cores); CI runs one trial per cell on the sagittal plant and checks the cells against
``run_trials`` called directly.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

from lodwlib.sim import Scenario, run_trials

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_envelope_cells_are_the_scenarios_trials(tmp_path) -> None:
    out = tmp_path / "env.json"
    r = subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "envelope.py"), "--plant", "sagittal",
                        "--trials", "2", "--seed", "0", "--jobs", "1", "--inclinations", "55,70", "--speeds", "2",
                        "--headings", "90", "--json", str(out)], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    cells = json.loads(out.read_text())["cells"]
    cell_axes = [(c["inclination_deg"], c["speed"], c["heading_deg"]) for c in cells]
    assert cell_axes == [(55.0, 2.0, 90.0), (70.0, 2.0, 90.0)]
    for c in cells:
        sc = Scenario(inclination_deg=c["inclination_deg"], speed=c["speed"], heading_deg=c["heading_deg"])
        direct = run_trials("ow+tr", sc, trials=2, seed=0, plant="sagittal")
        assert c["successes"] == sum(t.success for t in direct) and c["trials"] == 2
        assert f"| {c['inclination_deg']:g} deg | {c['successes']}/2 (" in r.stdout
