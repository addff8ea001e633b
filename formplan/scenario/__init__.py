"""Scenarios: the YAML a mission is described in, validated once, with its map files.

:mod:`~formplan.scenario.spec` declares every setting (pydantic models, one per section);
:mod:`~formplan.scenario.loader` reads a file or a built-in name and builds the world and the formation;
:mod:`~formplan.scenario.maps` reads occupancy-grid maps (ROS ``map_server``, MovingAI).
"""

from formplan.scenario.loader import (Scenario, builtin_names, builtin_path, load_formation, load_scenario, read_yaml,
                                      resolve, scenario_from_dict)
from formplan.scenario.spec import (ControlSpec, FaultsSpec, FormationSpec, MapSpec, MissionSpec, MPCSpec, PlannerSpec,
                                    PoseSpec, RadiationSpec, RobotLossSpec, ScenarioSpec, SearchSpec, SourceSpec)

__all__ = [
    "ControlSpec",
    "FaultsSpec",
    "FormationSpec",
    "MapSpec",
    "MissionSpec",
    "MPCSpec",
    "PlannerSpec",
    "PoseSpec",
    "RadiationSpec",
    "RobotLossSpec",
    "Scenario",
    "ScenarioSpec",
    "SearchSpec",
    "SourceSpec",
    "builtin_names",
    "builtin_path",
    "load_formation",
    "load_scenario",
    "read_yaml",
    "resolve",
    "scenario_from_dict",
]
