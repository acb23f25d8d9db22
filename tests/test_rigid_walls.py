"""Rigid walls (`rigid = true`): the format, the shared physics, each engine's mapping, and the real engines.

A rigid wall adds no compliance: Y* = Y / (1 - nu^2) and G* = Y / (2 (2 - nu)(1 + nu)) of the
particle alone. The scene is tests/scenes/rigid-floor.toml, not a library scene.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import pytest

from demxval.adapters import get_adapter, mapping
from demxval.adapters.lammps import mapping as lammps_mapping
from demxval.metrics.contact import compare, measure_contact, reference_for
from demxval.reports.tolerances import CROSS_ENGINE, HERTZ_PEAKS
from demxval.scenarios import ScenarioError, load_scenario, physics, scenario_from_dict
from conftest import GOLDEN_SCENES
from engine_helpers import run

SCENE = Path(__file__).parent / "scenes" / "rigid-floor.toml"
STEEL = (200e9, 0.3)


def _data() -> dict:
    return tomllib.loads(SCENE.read_text())


def test_rigid_wall_validates_and_is_a_feature():
    sc = load_scenario(SCENE)
    assert sc.walls[0].rigid and sc.walls[0].material is None
    assert "wall.rigid" in sc.features() and sc.wall_moduli(sc.walls[0]) == (None, None)


def test_rigid_wall_with_a_material_or_neither_is_refused_naming_the_wall():
    data = _data()
    data["walls"][0]["material"] = "steel"
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(data, "both")
    assert "walls[0]" in str(err.value) and "rigid = true and has material = 'steel'" in str(err.value)
    data = _data()
    del data["walls"][0]["rigid"]
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(data, "neither")
    assert "walls[0]" in str(err.value) and "needs a material" in str(err.value)


def test_library_walls_dump_as_before_rigid_walls_existed():
    """The absent choice is left out of the canonical JSON: no library scene's hash changed (the golden
    scenes: the paper-size packings only add generation time, 90 s, with the same walls)."""
    for name in GOLDEN_SCENES:
        for w in json.loads(load_scenario(name).canonical_json())["walls"]:
            assert "rigid" not in w and "material" in w


def test_rigid_effective_moduli_are_the_particles_alone():
    y, nu = STEEL
    assert physics.effective_youngs_modulus(y, nu) == y / (1 - nu**2)
    assert physics.effective_shear_modulus(y, nu) == y / (2 * (2 - nu) * (1 + nu))
    sc = load_scenario(SCENE)
    assert reference_for(sc).contact.y_star == y / (1 - nu**2)


@pytest.mark.parametrize("moduli", [[STEEL], [(65e9, 0.25)], [(1e6, 0.49), (65e9, 0.25)], [(5e11, -0.5)]])
def test_rigid_stand_in_changes_no_bit_of_the_effective_moduli(moduli):
    """The stand-in material LIGGGHTS and YADE get: two-material Y* and G* equal the rigid ones exactly."""
    y_w, nu_w = mapping.rigid_wall_stand_in(moduli)
    for y, nu in moduli:
        assert physics.effective_youngs_modulus(y, nu, y_w, nu_w) == physics.effective_youngs_modulus(y, nu)
        assert physics.effective_shear_modulus(y, nu, y_w, nu_w) == physics.effective_shear_modulus(y, nu)
        yade_form = y * y_w / ((1 - nu**2) * y_w + (1 - nu_w**2) * y)  # Ip2_FrictMat_FrictMat_MindlinPhys
        assert yade_form == pytest.approx(y / (1 - nu**2), rel=4e-16)


def test_liggghts_deck_gives_rigid_walls_a_stand_in_type():
    sc = load_scenario(SCENE)
    job = get_adapter("liggghts").translate(sc)
    deck = job.files["in.liggghts"]
    y_w, _ = mapping.rigid_wall_stand_in([STEEL])
    assert f"youngsModulus peratomtype {200e9!r} {y_w!r}" in deck
    assert "primitive type 2 yplane" in deck and "2 atom types" in job.files["particles.data"]


def test_lammps_deck_gives_rigid_walls_the_particles_stiffness():
    sc = load_scenario(SCENE)
    deck = get_adapter("lammps").translate(sc).files["in.lammps"]
    y_star = physics.effective_youngs_modulus(*STEEL)
    g_star = physics.effective_shear_modulus(*STEEL)
    assert f"hertz {lammps_mapping.lammps_hertz_stiffness(y_star)!r} 0.0" in deck
    assert f"mindlin {lammps_mapping.lammps_mindlin_stiffness(g_star)!r}" in deck


def test_yade_and_pybullet_settings_of_a_rigid_wall():
    sc = load_scenario(SCENE)
    yade = json.loads(get_adapter("yade").translate(sc).files["settings.json"])
    assert yade["walls"][0]["wall_material"]["young"] == mapping.rigid_wall_stand_in([STEEL])[0]
    bullet = json.loads(get_adapter("pybullet").translate(sc).files["settings.json"])
    wall_kind = next(k for k in bullet["contact_kinds"] if k["label"] == "p0-w0")
    assert wall_kind["y_star"] == physics.effective_youngs_modulus(*STEEL)


def _hertz_errors(engine_info_fixture, name, tmp_path):
    sc = load_scenario(SCENE)
    res, _ = run(get_adapter(name), engine_info_fixture, sc, tmp_path / name)
    return {c.name: c for c in compare(measure_contact(sc, res), reference_for(sc))}


@pytest.mark.liggghts
@pytest.mark.lammps
@pytest.mark.yade
def test_rigid_floor_is_hertz_on_a_rigid_plane_on_the_exact_engines(liggghts, lammps, yade, tmp_path):
    """LIGGGHTS, LAMMPS and YADE against Hertz with the particle's Y* alone, and against each other."""
    got = {"liggghts": _hertz_errors(liggghts, "liggghts", tmp_path), "lammps": _hertz_errors(lammps, "lammps", tmp_path),
           "yade": _hertz_errors(yade, "yade", tmp_path)}
    for engine, comps in got.items():
        for metric in ("contact_duration", "max_overlap", "max_normal_force"):
            assert abs(comps[metric].relative_error) <= HERTZ_PEAKS.rel, (engine, metric, comps[metric])
    for engine in ("lammps", "yade"):
        for metric in ("contact_duration", "max_overlap", "max_normal_force", "normal_restitution"):
            a, b = got[engine][metric].measured.value, got["liggghts"][metric].measured.value
            assert abs(a - b) <= CROSS_ENGINE.rel * abs(b), (engine, metric, a, b)


@pytest.mark.pybullet
def test_rigid_floor_on_pybullet_follows_its_mapping_of_the_rigid_contact(pybullet, tmp_path):
    """pybullet's linear contact, matched to the rigid contact's Hertz time, as its backward Euler predicts
    (the contact law stays approximated; peaks x sqrt(e_num), PEAK_TOL as in tests/test_pybullet.py)."""
    sc = load_scenario(SCENE)
    res, _ = run(get_adapter("pybullet"), pybullet, sc, tmp_path)
    kind = next(c for c in res.meta["contact_kinds"] if c["present"])
    assert kind["y_star"] == physics.effective_youngs_modulus(*STEEL)
    m = measure_contact(sc, res)
    assert m["normal_restitution"].value == pytest.approx(kind["numerical_restitution"], rel=1e-3)
    e_num = math.sqrt(kind["numerical_restitution"])
    assert m["max_overlap"].value == pytest.approx(kind["linear_delta_max"] * e_num, rel=1e-2)
    assert abs(m["contact_duration"].value - kind["hertz_time"]) <= 2 * sc.dt
