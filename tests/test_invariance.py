"""Invariance checks (issue 13): a translated, permuted, relabelled or axis-turned scene gives every
engine the same metrics within the stated tolerances; a check that fails names itself and the metric.

The transforms are checked without an engine (what they move, and that each check maps the twin
back); the checks themselves run on the real engines, on two small pair scenes per engine (seconds).
The study's packings (minutes) run in `demxval report --suite invariance`, not here.
"""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest

from runs_helpers import strict_json

from demxval.adapters import get_adapter
from demxval.matrix import run_matrix
from demxval.scenarios import load_scenario
from demxval.scenarios.transforms import (
    DECOY, SHIFT, at_fraction, axes_cycled, cycle, permutation, permuted, relabelled, translated,
)
from demxval.studies.invariance import CHECKS, Twin, pair_scenes, result, run_invariance
from demxval.studies.packings import packing_scene

CI_SCENES = ("pair-elastic", "plane-elastic")


# ----------------------------------------------------------------------------- the transforms (no engine)
def test_translation_moves_every_position_and_nothing_else():
    sc = load_scenario("plane-elastic")
    t = translated(sc)
    assert np.allclose(t.positions() - sc.positions(), SHIFT, rtol=0, atol=1e-17)
    assert np.allclose(np.array(t.domain.lo) - sc.domain.lo, SHIFT, atol=1e-17)
    assert np.allclose(np.array(t.walls[0].point) - sc.walls[0].point, SHIFT, atol=1e-17)
    assert t.walls[0].normal == sc.walls[0].normal and t.particles[0].velocity == sc.particles[0].velocity
    assert not any(lo <= 0.0 <= hi for lo, hi in zip(t.domain.lo, t.domain.hi))  # the origin is left behind
    assert t.dt == sc.dt and t.n_steps == sc.n_steps and t.meta.name == "plane-elastic-translated"


def test_permutation_reverses_a_pair_and_shuffles_a_packing():
    pair = load_scenario("pair-bidisperse")
    assert [p.radius for p in permuted(pair).particles] == [p.radius for p in pair.particles][::-1]
    pack = packing_scene("smoke", "55kpa", 1)
    order = permutation(len(pack.particles))
    assert sorted(order) == list(range(len(pack.particles))) and order != sorted(order)
    assert np.array_equal(permuted(pack).positions(), pack.positions()[order])
    with pytest.raises(ValueError, match="permutation of 0..1"):
        permuted(pair, [0, 0])


def test_relabelling_renames_and_renumbers_every_material_and_keeps_the_physics():
    sc = load_scenario("plane-elastic")
    t = relabelled(sc)
    assert [m.name for m in t.materials] == [DECOY["name"], "relabelled0"]
    assert {p.material for p in t.particles} == {w.material for w in t.walls} == {"relabelled0"}
    assert t.material("relabelled0").model_dump(exclude={"name"}) == sc.material("glass").model_dump(exclude={"name"})
    assert t.dt == sc.dt and t.hertz_time() == sc.hertz_time() and t.features() - sc.features() == {"polydisperse"}


def test_relabelled_decks_number_the_used_materials_from_one():
    """LIGGGHTS stops a run whose smallest used atom type is not 1 (the invariance check found it):
    the decks give used materials the first types, whatever the scenario's order."""
    from demxval.adapters import lammps_family as lf

    t = relabelled(load_scenario("plane-elastic"))
    assert lf.material_types(t) == {"relabelled0": 1, DECOY["name"]: 2}
    deck = get_adapter("liggghts").translate(t).files["in.liggghts"]
    assert "youngsModulus peratomtype 65000000000.0 210000000000.0" in deck
    assert "primitive type 1 yplane" in deck


def test_turning_the_axes_is_a_rotation_of_the_whole_scene():
    assert cycle([1, 2, 3]) == [3, 1, 2] and cycle(cycle(cycle([1, 2, 3]))) == [1, 2, 3]
    sc = load_scenario("pair-spin")
    t = axes_cycled(sc)
    assert t.particles[0].position == tuple(cycle(sc.particles[0].position))
    assert t.particles[0].angular_velocity == tuple(cycle(sc.particles[0].angular_velocity))
    assert t.particles[0].velocity[1] == sc.particles[0].velocity[0]  # the pair along x lies along y
    pack = packing_scene("smoke", "55kpa", 1)
    turned = axes_cycled(pack)
    assert turned.domain.periodic == (True, True, False)  # periodic x, z -> y, x; the vertical y is z
    assert {w.name: w.normal for w in turned.walls} == {"bottom": (0.0, 0.0, 1.0), "top": (0.0, 0.0, -1.0)}
    back = axes_cycled(axes_cycled(turned))
    assert back.positions().tolist() == pack.positions().tolist() and back.domain == pack.domain


@pytest.mark.parametrize("check", CHECKS, ids=lambda c: c.name)
@pytest.mark.parametrize("scene", ["pair-bidisperse", "packing"])
def test_each_check_maps_its_twin_back_onto_the_base_scene(check, scene):
    sc = packing_scene("smoke", "55kpa", 1) if scene == "packing" else load_scenario(scene)
    twin = check.transform(sc)
    back = check.back(twin.positions(), sc)
    assert np.allclose(back, sc.positions(), rtol=0, atol=1e-16)
    assert np.array_equal(np.sort(twin.radii()), np.sort(sc.radii()))


# ----------------------------------------------------------------------------- the checks on the engines
def _run(engines, store, scenes=CI_SCENES, spins=()):
    contacts = partial(pair_scenes, names=scenes, angles=(), spins=spins)
    return run_invariance(engines, lambda cells: run_matrix(cells, store, 120, quiet=True), store,
                          contacts=contacts, packings=())


def _analysed(twins):
    from demxval.reports.invariance import analyse

    return analyse(twins)


@pytest.mark.parametrize("engine", ["liggghts", "lammps", "yade", "pybullet"])
def test_pair_scenes_are_invariant_on_every_engine(engine, request, tmp_path):
    """pair-elastic and plane-elastic with every twin on the real engine: every judged metric passes
    (translation within its round-off bound, the others bit for bit in practice); plane-elastic has
    one particle, so no permutation."""
    request.getfixturevalue(engine)
    spins = ("pair-spin",) if engine == "liggghts" else ()  # per-particle metrics renamed back
    a = _analysed(_run([engine], tmp_path / "store", spins=spins))
    checks = a["checks"]
    assert set(checks["verdict"]) == {"pass"}, checks[checks["verdict"] != "pass"].to_string()
    judged = set(zip(checks["scenario"], checks["check"]))
    expected = {(s, c.name) for s in CI_SCENES + spins for c in CHECKS} - {("plane-elastic", "permutation")}
    assert judged == expected
    assert list(a["not_applicable"]["check"]) == ["permutation"]
    assert {"contact_duration", "max_normal_force", "normal_restitution", "force history (max over steps)"} \
        <= set(checks["metric"])
    if spins:
        swapped = checks[(checks["scenario"] == "pair-spin") & (checks["check"] == "permutation")]
        assert {"rebound_angular_velocity", "rebound_angular_velocity_1"} <= set(swapped["metric"])


@pytest.mark.liggghts
def test_a_check_that_fails_names_the_check_and_the_metric(liggghts, tmp_path, monkeypatch):
    """The negative control: a damped pair offered as the elastic pair's translated twin, and a twin
    whose run fails (LIGGGHTS started out of memory: runs_helpers.failing_scene), both real LIGGGHTS
    runs; the report names the check, the metric, and the failed run."""
    from runs_helpers import counting_engine, failing_scene

    from demxval.reports.invariance import write_invariance_report
    from demxval.runner import run_scenario

    counting_engine(tmp_path, liggghts.argv, monkeypatch)
    store = tmp_path / "store"
    base = run_scenario(at_fraction(load_scenario("pair-elastic"), 1 / 50), "liggghts", store)
    damped = run_scenario(at_fraction(load_scenario("pair-damped"), 1 / 50), "liggghts", store)
    lost = run_scenario(failing_scene(), "liggghts", store)
    assert base.ok and damped.ok and lost.record.status == "failed"
    translation, axes = CHECKS[0], CHECKS[3]
    twins = [Twin(translation, "contact", base, damped), Twin(axes, "contact", base, lost)]
    a = _analysed(twins)
    fails = a["checks"][a["checks"]["verdict"] == "FAIL"]
    assert ("translation", "normal_restitution") in set(zip(fails["check"], fails["metric"]))
    assert ("axes", "run") in set(zip(fails["check"], fails["metric"]))
    assert "the twin run failed where the base ran" in " ".join(fails["message"].dropna())
    row = a["summary"].set_index("check").loc["translation"]
    assert row["result"] == "FAIL" and "pair-elastic: normal_restitution" in row["failed"]
    page = write_invariance_report(result(twins, ["liggghts"]), tmp_path / "out").read_text()
    line = next(x for x in page.split("<li>") if x.startswith("<b>liggghts</b> &middot; pair-elastic:"))
    assert "Failed checks" in page and "<code>translation: " in line and "not invariant under translation" in line
    data = strict_json(tmp_path / "out" / "results.json")
    assert {"checks", "summary", "runs", "tolerances"} <= set(data)
