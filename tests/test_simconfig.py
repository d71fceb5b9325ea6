"""The simulation configuration file (lodw sim --config) and the sim command's scenario options."""

from __future__ import annotations

import glob
import json
import os
import tomllib

import pytest
from click.testing import CliRunner

from cli.main import cli
from lodwlib.errors import InvalidInputError
from lodwlib.sim import Scenario
from lodwlib.sim.px4_plant import Px4Params, Px4Vehicle
from lodwlib.sim.simconfig import SimConfig, load_sim_config, save_sim_config


def test_round_trip_keeps_every_table(tmp_path) -> None:
    cfg = SimConfig(Scenario(speed=2.0, wind=1.5, wind_dir_deg=30.0, fluct_std=0.1, attitude_lead=0.05,
                             offboard_mode="rate"),
                    vehicle={"mass": 1.2}, px4={"mc_roll_p": 12.0})
    path = tmp_path / "sim.toml"
    save_sim_config(path, cfg)
    back = load_sim_config(path)
    assert back == cfg
    fac = back.px4_factory()
    assert fac.vehicle == Px4Vehicle(mass=1.2) and fac.params == Px4Params(mc_roll_p=12.0) and fac.mode == "rate"


def test_explicit_changes_override_the_file(tmp_path) -> None:
    path = tmp_path / "sim.toml"
    path.write_text("[scenario]\nspeed = 2.0\nwind = 1.0\n")
    cfg = load_sim_config(path, speed=2.5)
    assert (cfg.scenario.speed, cfg.scenario.wind) == (2.5, 1.0)
    assert cfg.scenario.height == Scenario().height


@pytest.mark.parametrize("text, match", [
    ("[scenario]\nbogus = 1\n", "bogus"),
    ("[scenery]\nspeed = 1\n", "scenery"),
    ("[px4]\nmc_roll_p = 'x'\n", "mc_roll_p"),
    ("[vehicle]\nmass = -1.0\n", "mass"),
    ("[scenario]\noffboard_mode = 'acro'\n", "offboard_mode"),
    ("[plant]\nmode = 'rate'\n", "plant"),
    ("speed = [\n", "not valid TOML"),
])
def test_bad_files_name_the_problem(tmp_path, text, match) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InvalidInputError, match=match):
        load_sim_config(path)


def test_cli_bad_config_is_one_line_exit_2(tmp_path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("[scenario]\nbogus = 1\n")
    res = CliRunner().invoke(cli, ["sim", "--config", str(path), "--trials", "1"])
    assert res.exit_code == 2 and "bogus" in res.output and "Traceback" not in res.output


def test_cli_options_reach_the_scenario(tmp_path) -> None:
    """Options override the file; --state-noise and --latency scale the sensor fields."""
    path = tmp_path / "sim.toml"
    path.write_text("[scenario]\nspeed = 2.0\nwind = 1.0\ntimeout = 0.2\nstart_speed_fraction = 0.1\n")
    res = CliRunner().invoke(cli, ["sim", "--config", str(path), "--trials", "1", "--speed", "2.5",
                                   "--fluct-std", "0.1", "--yaw-rate", "0.0", "--state-noise", "0.5",
                                   "--latency", "2", "--json"])
    assert res.exit_code == 0, res.output
    sc = json.loads(res.output.strip().splitlines()[-1])["scenario"]
    ref = Scenario(speed=2.5, wind=1.0, fluct_std=0.1, timeout=0.2, start_speed_fraction=0.1)
    assert (sc["speed"], sc["wind"], sc["fluct_std"]) == (2.5, 1.0, 0.1)
    assert sc["position_noise"] == pytest.approx(0.5 * ref.position_noise)
    assert sc["state_latency"] == pytest.approx(2 * ref.state_latency)
    assert sc["compute_delay"] == pytest.approx(2 * ref.compute_delay)


def test_every_shipped_sim_example_loads_and_changes_what_its_header_says() -> None:
    """Each examples/sim_*.toml is a valid lodw sim --config file whose scenario differs from Scenario() in
    exactly its [scenario] table's fields (nothing else drifts in)."""
    root = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples")
    paths = sorted(glob.glob(os.path.join(root, "sim_*.toml")))
    assert len(paths) >= 4
    base = Scenario().to_dict()
    for path in paths:
        with open(path, "rb") as fh:
            table = tomllib.load(fh)["scenario"]
        got = load_sim_config(path).scenario.to_dict()
        assert {k for k in got if got[k] != base[k]} == set(table), path
        assert all(got[k] == v for k, v in table.items()), path
