"""Scenario format: load, validate and identify DEM scenes (engine-agnostic, SI units)."""

from .loader import (
    ScenarioError, library_names, library_path, load_scenario, locate, scenario_files, scenario_from_dict,
    scenario_from_text,
)
from .model import Scenario
from .families import load_scenarios, scenarios_from_dict  # noqa: E402 - families builds on the loader

__all__ = ["Scenario", "ScenarioError", "load_scenario", "load_scenarios", "locate", "scenario_files",
           "scenario_from_dict",
           "scenario_from_text", "scenarios_from_dict",
           "library_names", "library_path"]
