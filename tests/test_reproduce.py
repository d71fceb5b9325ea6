"""Smoke test of scripts/reproduce_paper.py: a few trials of every part into a temporary directory.

The full study (``python scripts/reproduce_paper.py``) is not run here; see docs/results.md.
"""

from __future__ import annotations

import importlib.util
import json
import os
import sys

import pytest

pytest.importorskip("matplotlib")

SCRIPT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scripts", "reproduce_paper.py")


def _load():
    spec = importlib.util.spec_from_file_location("reproduce_paper", SCRIPT)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up while the class is created
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory: pytest.TempPathFactory):
    mod = _load()
    out = tmp_path_factory.mktemp("reproduce")
    assert mod.main(["--smoke", "--out", str(out)]) == 0
    return mod, out


def test_outputs_exist(smoke_run) -> None:
    _, out = smoke_run
    for name in ("results.md", "results.json"):
        assert (out / name).stat().st_size > 0
    for fig in ("plannercomp_a_durations.png", "plannercomp_b_min_tf_dis.png", "ocpcomp_trial.png",
                "success_maps.png"):
        data = (out / "figures" / fig).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", fig


def test_tables_have_the_methods(smoke_run) -> None:
    mod, out = smoke_run
    md = (out / "results.md").read_text()
    R = json.loads((out / "results.json").read_text())
    assert set(R["sagittal"]) == set(mod.METHODS)
    for m in mod.METHODS:
        assert f"| {m.upper()} | sim |" in md
        s = R["sagittal"][m]
        assert s["trials"] == 3 and 0 <= s["successes"] <= 3
        lo, hi = s["ci95"]
        assert lo - 1e-12 <= s["success_rate"] <= hi + 1e-12  # the Wilson bound at 0 successes is ~1e-17
    for label in ("| OW | paper |", "| TE | paper |", "| OW+TR | paper |"):
        assert label in md
    assert "## Table I" in md and "## Table II" in md and "## Goals" in md and "## Caveats" in md
    pairs = {(t["a"], t["b"]) for t in R["sagittal_mcnemar"]}
    assert pairs == set(mod.PAIRS)
    assert all(0.0 <= t["p_value"] <= 1.0 for t in R["sagittal_mcnemar"])
    statuses = {g["status"] for g in R["goals"]}
    assert all(st.split()[0] in ("PASS", "MISS", "REPORTED") for st in statuses) and len(R["goals"]) == 4


def test_maps_and_figures_are_linked(smoke_run) -> None:
    _, out = smoke_run
    md = (out / "results.md").read_text()
    R = json.loads((out / "results.json").read_text())
    mp = R["maps"]
    assert mp["inclinations"] == [50, 70] and mp["speeds"] == [0, 3] and mp["trials_per_cell"] == 1
    for m in ("ow+tr", "te+at"):
        assert len(mp[m]["rate"]) == 2 and all(len(row) == 2 for row in mp[m]["rate"])
    for rel in R["figures"].values():
        assert f"]({rel})" in md


def test_rotorpy_rows_when_installed(smoke_run) -> None:
    _, out = smoke_run
    R = json.loads((out / "results.json").read_text())
    try:
        import rotorpy  # noqa: F401
    except ImportError:
        assert "rotorpy_skipped" in R
        return
    assert R["rotorpy"]["0"]["summaries"]["ow+tr"]["trials"] == 1


def test_render_only_reproduces_the_markdown(smoke_run) -> None:
    mod, out = smoke_run
    before = (out / "results.md").read_text()
    assert mod.main(["--render-only", "--out", str(out)]) == 0
    assert (out / "results.md").read_text() == before
