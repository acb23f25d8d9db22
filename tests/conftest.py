"""Shared test fixtures: engine discovery, skip-or-fail markers, the engine table header."""

from __future__ import annotations

import os

import pytest

from demxval.adapters import ENGINES, get_adapter
from demxval.scenarios import library_names

_INFO: dict = {}

#: library scenes with golden files: all but the paper-size packings, whose 4100-bead data files
#: would only repeat what the ci and smoke sizes already pin down (same deck code, more lines)
GOLDEN_SCENES = [n for n in library_names() if "-paper-" not in n]


def engine_info(name: str):
    """Discovery result for an engine, cached for the session."""
    if name not in _INFO:
        try:
            _INFO[name] = get_adapter(name).discover()
        except ImportError as exc:  # adapter module not written yet
            from demxval.adapters.base import EngineInfo

            _INFO[name] = EngineInfo(name, missing=f"adapter not importable: {exc}")
    return _INFO[name]


def require_engine(name: str):
    """Skip (or, under CI=true, fail) when an engine is missing, with how to install it."""
    info = engine_info(name)
    if not info.available:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"{name} is required under CI but {info.missing}")
        pytest.skip(f"{name} {info.missing}")
    return info


def _engine_fixture(name: str):
    """A fixture named after the engine: its discovery result, or a skip (a failure under CI)."""
    @pytest.fixture(name=name)
    def fixture():
        return require_engine(name)

    fixture.__doc__ = f"{name}'s discovery result; skips (fails under CI=true) when it is missing."
    return fixture


# one fixture per registered engine (``def test_x(lammps): ...``), so a new adapter gets its own
for _name in ENGINES:
    globals()[f"_{_name}_fixture"] = _engine_fixture(_name)


@pytest.fixture
def kratos():
    return require_engine("kratos")


def pytest_report_header(config):
    lines = ["demxval engines:"]
    for name in ENGINES:
        info = engine_info(name)
        lines.append(f"  {name:9s} {info.version if info.available else info.missing}")
    return lines
