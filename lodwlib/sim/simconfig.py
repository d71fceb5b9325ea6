"""A simulation configuration file: the scenario, the vehicle and its PX4 parameters in one TOML file.

``lodw sim --config FILE.toml`` and :func:`load_sim_config` read the tables

* ``[scenario]``: every :class:`~lodwlib.sim.scenario.Scenario` field (the car, the sensors,
  the controller's gains and timing, the hover-thrust error, the trajectory family, the px4
  plant's offboard mode ``offboard_mode = "attitude" | "rate"``);
* ``[vehicle]``: :class:`~lodwlib.sim.px4_plant.Px4Vehicle` fields (the px4 plant's airframe);
* ``[px4]``: :class:`~lodwlib.sim.px4_plant.Px4Params` fields (PX4's parameters, lower case).

Every table and field is optional (missing ones keep their defaults); an unknown table or field
is an :class:`~lodwlib.errors.InvalidInputError` naming it.  :func:`save_sim_config` writes the
same tables (a run's full configuration, for its log).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

from ..config import read_toml, write_toml
from ..errors import InvalidInputError
from .scenario import Scenario

__all__ = ["SIM_TABLES", "SimConfig", "load_sim_config", "save_sim_config"]

#: The tables a simulation configuration file may hold.
SIM_TABLES = ("scenario", "vehicle", "px4")


@dataclass(frozen=True)
class SimConfig:
    """What :func:`load_sim_config` reads.

    Attributes
    ----------
    scenario : Scenario
    vehicle, px4 : dict
        The ``[vehicle]`` and ``[px4]`` fields given (validated against
        :class:`~lodwlib.sim.px4_plant.Px4Vehicle` / ``Px4Params``; plain dicts so that reading a
        file needs no RotorPy).
    """

    scenario: Scenario = field(default_factory=Scenario)
    vehicle: dict[str, Any] = field(default_factory=dict)
    px4: dict[str, Any] = field(default_factory=dict)

    def px4_factory(self) -> Any:
        """The px4 plant factory of this configuration (:class:`~lodwlib.sim.px4_plant.Px4PlantFactory`), in the
        scenario's offboard mode."""
        from .px4_plant import Px4Params, Px4PlantFactory, Px4Vehicle

        return Px4PlantFactory(Px4Vehicle.from_dict(self.vehicle), Px4Params.from_dict(self.px4),
                               mode=self.scenario.offboard_mode)


def _table(raw: dict[str, Any], name: str, path: str) -> dict[str, Any]:
    body = raw.get(name, {})
    if not isinstance(body, dict):
        raise InvalidInputError(f"config file {path!r}: [{name}] must be a table")
    return dict(body)


def load_sim_config(path: str | os.PathLike[str], **scenario_changes: Any) -> SimConfig:
    """Read a simulation configuration file (see the module docstring).

    Parameters
    ----------
    path : path
    **scenario_changes
        Scenario fields that override the file's (the command line's explicit options).

    Raises
    ------
    InvalidInputError
        Unreadable or invalid TOML, an unknown table or field, or an invalid value.
    """
    where = os.fspath(path)
    raw = read_toml(where)
    unknown = sorted(set(raw) - set(SIM_TABLES))
    if unknown:
        raise InvalidInputError(f"config file {where!r}: unknown table(s) {unknown}; accepted: {list(SIM_TABLES)}")
    scenario = Scenario.from_dict({**_table(raw, "scenario", where), **scenario_changes})
    cfg = SimConfig(scenario=scenario, vehicle=_table(raw, "vehicle", where), px4=_table(raw, "px4", where))
    _check_px4_tables(cfg)
    return cfg


def _check_px4_tables(cfg: SimConfig) -> None:
    """Validate ``[vehicle]`` and ``[px4]`` (InvalidInputError naming a bad field)."""
    from .px4_plant import Px4Params, Px4Vehicle  # imports without RotorPy (only the plant needs it)

    Px4Vehicle.from_dict(cfg.vehicle)
    Px4Params.from_dict(cfg.px4)


def save_sim_config(path: str | os.PathLike[str], config: SimConfig) -> None:
    """Write ``config`` as a simulation configuration file (atomically)."""
    write_toml(path, {"scenario": config.scenario.to_dict(), "vehicle": dict(config.vehicle),
                      "px4": dict(config.px4)},
               header="lodwlib simulation configuration (lodw sim --config)")
