"""scripts/px4_study.py: a --config file's scenario is flown unless an option overrides it."""

from __future__ import annotations

import json
import os

import pytest
from script_module import ROOT, load_script


@pytest.mark.parametrize(("option", "wind"), [([], 2.0), (["--wind", "0.5"], 0.5)])
def test_the_config_files_wind_is_flown_unless_wind_is_given(tmp_path, capsys, option, wind) -> None:
    out = tmp_path / "c.json"
    argv = ["--plant", "sagittal", "--trials", "1", "--jobs", "1", "--methods", "te+at", "--seed", "0",
            "--config", os.path.join(ROOT, "examples", "sim_headwind_2.toml"), "--json", str(out), *option]
    assert load_script("px4_study").main(argv) == 0
    data = json.loads(out.read_text())
    assert data["scenario"]["wind"] == data["wind"] == wind
    assert f"Scenario(wind={wind:g})" in capsys.readouterr().out
