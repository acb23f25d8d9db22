"""Scenario format: load, validate and identify DEM scenes (engine-agnostic, SI units)."""

from .loader import (
    ScenarioError, library_names, library_path, load_scenario, locate, scenario_from_dict, scenario_from_text,
)
from .model import Scenario

__all__ = ["Scenario", "ScenarioError", "load_scenario", "locate", "scenario_from_dict", "scenario_from_text",
           "library_names", "library_path"]
