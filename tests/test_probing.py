"""Sweep and chirp descriptions: bad input is refused with the field, the value and what is allowed."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from demxval.scenarios import load_scenario
from demxval.scenarios.probing import Broadband, Sweep, check_probe, sample_height


def _sweep(**kw):
    return Sweep(**({"start": "1 kHz", "stop": "103 kHz", "step": "300 Hz", "drive_strain": 4.13e-6} | kw))


def test_the_papers_sweep_has_341_frequencies():
    sw = _sweep()
    assert sw.count == 341 and sw.frequencies()[0] == 1e3 and sw.frequencies()[-1] == pytest.approx(103e3)


@pytest.mark.parametrize("kw, words", [
    ({"step": 0.0}, "step must be > 0"),
    ({"step": "-300 Hz"}, "step must be > 0"),
    ({"stop": "500 Hz"}, "is below start"),
    ({"discard": 100}, "leaves nothing"),
    ({"amplitude": "5e-8 m"}, "exactly one of amplitude"),
    ({"drive_strain": None}, "exactly one of amplitude"),
])
def test_bad_sweeps_are_refused(kw, words):
    with pytest.raises(ValidationError, match=words):
        _sweep(**kw)


@pytest.mark.parametrize("kw, words", [
    ({"stop": "3 kHz"}, "must be above start"),
    ({"amplitude": "1e-9 m"}, "exactly one of"),
    ({"velocity_amplitude": None}, "exactly one of"),
])
def test_bad_chirps_are_refused(kw, words):
    base = {"start": "3 kHz", "stop": "80 kHz", "duration": "2 ms", "velocity_amplitude": "3e-5 m/s"}
    with pytest.raises(ValidationError, match=words):
        Broadband(**(base | kw))


def test_probe_checks_name_what_is_wrong():
    sc = load_scenario("oedo-smoke-55kpa")
    h = sample_height(sc)
    assert h == pytest.approx(24e-3)
    with pytest.raises(ValueError, match="has no such wall"):
        check_probe(sc, "lid", "bottom", 1e4, 50, 1e-9)
    with pytest.raises(ValueError, match="a period holds only"):
        check_probe(sc, "top", "bottom", 2e5, 100, 1e-9)
    with pytest.raises(ValueError, match="that it would close"):
        check_probe(sc, "top", "bottom", 1e4, 50, 0.03)
    check_probe(sc, "top", "bottom", 1e4, 50, 1e-9)


def test_a_scene_without_walls_cannot_be_probed():
    with pytest.raises(ValueError, match="no pair of facing walls"):
        sample_height(load_scenario("pair-elastic"))
