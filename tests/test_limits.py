"""Engine limits known before a run: declared once per adapter, applied by check (translation and the run
matrix alike), printed by `demxval validate --engines`, tabulated in docs/capabilities.md, and each
declared bound checked against the real engine where it is the engine's own."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from demxval.adapters import ENGINES, get_adapter
from demxval.adapters.lammps import mapping as lammps_mapping
from demxval.adapters.base import UnsupportedFeatures, execute
from demxval.cli import main
from demxval.metrics.contact import measure_contact
from demxval.runner import prepare, run_scenario
from demxval.scenarios import load_scenario, physics, scenario_from_dict

SCENES = Path(__file__).parent / "scenes"
DOC = Path(__file__).resolve().parents[1] / "docs" / "capabilities.md"


def floor(e: float | None, tensile: str = "allowed", **changes):
    """The rigid-floor test scene (not a library scene) with restitution e."""
    data = tomllib.loads((SCENES / "rigid-floor.toml").read_text())
    if e is not None:
        data["contact"]["damping"] = {"restitution": e, "tensile": tensile}
    data.update(changes)
    return scenario_from_dict(data, f"rigid floor at e = {e}")


@pytest.mark.parametrize("engine", ENGINES)
def test_limits_are_declared_with_level_numbers_and_reason(engine):
    for lim in get_adapter(engine).limits:
        assert lim.level in ("unsupported", "approximated", "note") and lim.reason and lim.allowed and lim.field
        assert lim.applies(load_scenario("pair-elastic")) is None or lim.level != "unsupported"


def test_perfectly_plastic_is_in_the_format():
    sc = floor(0.0)
    assert sc.contact.damping.restitution == 0.0
    assert physics.beta_from_restitution(0.0) == 1.0 and physics.restitution_from_beta(1.0) == 0.0


@pytest.mark.parametrize("e, refused", [(0.0, {"liggghts", "lammps"}), (0.05, {"liggghts", "lammps"}),
                                        (0.0500001, {"lammps"}), (0.1136, {"lammps"}), (0.1137, set()),
                                        (1e-6, {"liggghts", "lammps"})])
def test_restitution_limits_refuse_before_translation_and_in_the_matrix_alike(e, refused):
    sc = floor(e)
    for engine in ENGINES:
        adapter = get_adapter(engine)
        if engine in refused:
            with pytest.raises(UnsupportedFeatures) as err:
                adapter.translate(sc)
            assert "contact.damping.restitution" in str(err.value) and f"e = {e:g}" in str(err.value)
            early = prepare(sc, engine).early
            if early is not None and early.status == "unsupported":  # engine installed: same status, same why
                assert early.message == str(err.value)
        else:
            adapter.translate(sc)


def test_liggghts_bound_and_lammps_reach_have_their_numbers():
    assert get_adapter("liggghts").limits[0].allowed == "0.05 < e <= 1"
    assert get_adapter("lammps").limits[0].allowed == "e >= 0.1136"
    lowest = lammps_mapping.lammps_tsuji_min_restitution()
    assert lammps_mapping.lammps_tsuji_alpha(0.0) == pytest.approx(lammps_mapping.lammps_tsuji_target_alpha(lowest), rel=1e-12)
    text = DOC.read_text()
    assert "0.05 < e <= 1" in text and "e >= 0.1136" in text and "1e+09 Pa" in text and "5e+06 Pa" in text


def test_liggghts_stiffness_switch_is_a_note_with_the_modulus():
    found = get_adapter("liggghts").assess(floor(None))
    assert not found.unsupported
    assert "hard_particles yes for Y = " in found.notes["limit.stiffness_switches"]


def test_pybullet_says_what_its_contact_law_gives_at_this_dt():
    found = get_adapter("pybullet").assess(floor(None))
    text = found.approximated["limit.linear_contact"].reason
    assert text.startswith("dt = T_c/50: an elastic contact rebounds at e = 0.906")


def test_a_rigid_wall_in_a_periodic_cell_is_unsupported_on_yade_with_the_reason():
    data = tomllib.loads((SCENES / "rigid-floor.toml").read_text())
    data["domain"]["periodic"] = [True, False, False]
    sc = scenario_from_dict(data, "periodic rigid floor")
    with pytest.raises(UnsupportedFeatures) as err:
        get_adapter("yade").check(sc)
    assert "rigid wall(s) ['floor'] in a periodic domain" in str(err.value)


def test_validate_with_engines_says_who_refuses_and_why(capsys, tmp_path):
    path = tmp_path / "plastic.toml"
    text = (SCENES / "rigid-floor.toml").read_text().replace('[timestep]', '[contact.damping]\nrestitution = 0.0\n\n[timestep]')
    path.write_text(text)
    assert main(["validate", str(path), "--engines", "all"]) == 0
    out = capsys.readouterr().out
    assert "liggghts  unsupported" in out and "0.05 < coefficientRestitution <= 1" in out
    assert "lammps    unsupported" in out and "e = 0.1136" in out
    assert "yade      runs, approximated" in out and "e = 0.1353" in out
    assert "pybullet  runs, approximated" in out
    with pytest.raises(SystemExit):
        main(["validate", str(path), "--engines", "nope"])


@pytest.mark.liggghts
def test_liggghts_own_bound_is_the_declared_one(liggghts, tmp_path):
    """The deck written anyway (write_inputs skips the check) fails at e = 0.05 and runs just above."""
    adapter = get_adapter("liggghts")
    at = execute(adapter.write_inputs(floor(0.05)), liggghts, tmp_path / "at", timeout=120)
    assert at.status == "failed" and "0.05 < coefficientRestitution <= 1 required" in at.log_tail
    above = execute(adapter.write_inputs(floor(0.0500001)), liggghts, tmp_path / "above", timeout=120)
    assert above.status == "ok"


def auxetic(nu: float):
    """The rigid-floor scene with Poisson's ratio nu for its beads."""
    sc = floor(None)
    return sc.with_changes(materials=[m.model_dump() | {"poisson_ratio": nu} for m in sc.materials])


def test_liggghts_refuses_an_auxetic_material_before_translation():
    with pytest.raises(UnsupportedFeatures) as err:
        get_adapter("liggghts").translate(auxetic(-0.2))
    assert "materials.poisson_ratio" in str(err.value) and "nu = -0.2" in str(err.value)
    get_adapter("liggghts").translate(auxetic(0.0))
    for engine in ("yade", "lammps", "pybullet"):
        get_adapter(engine).translate(auxetic(-0.2))


@pytest.mark.liggghts
def test_liggghts_own_poisson_bound_is_the_declared_one(liggghts, tmp_path):
    adapter = get_adapter("liggghts")
    below = execute(adapter.write_inputs(auxetic(-1e-6)), liggghts, tmp_path / "below", timeout=120)
    assert below.status == "failed" and "0 <= poissonsRatio <= 0.5 required" in below.log_tail
    assert execute(adapter.write_inputs(auxetic(0.0)), liggghts, tmp_path / "at", timeout=120).status == "ok"


@pytest.mark.lammps
@pytest.mark.liggghts
def test_lammps_runs_at_its_reach_as_liggghts_does(lammps, liggghts, tmp_path):
    """Just above 0.1136 the mapped tsuji input exists: LAMMPS damps as LIGGGHTS does (same dt, same rebound)."""
    from demxval.reports.tolerances import CROSS_ENGINE

    sc = floor(0.1137).with_changes(timestep={"fraction": 1e-3, "of": "hertz"})
    got = {}
    for engine in ("lammps", "liggghts"):
        out = run_scenario(sc, engine, tmp_path)
        assert out.ok, out.record.message
        got[engine] = measure_contact(sc, out.results)["normal_restitution"].value
    assert abs(got["lammps"] / got["liggghts"] - 1) <= CROSS_ENGINE.rel, got


@pytest.mark.yade
@pytest.mark.pybullet
def test_perfectly_plastic_runs_where_declared_and_gives_the_noted_rebound(yade, pybullet, tmp_path):
    """e = 0: YADE and pybullet run it (both clamp the damped force: the bead leaves, at ~0.13)."""
    sc = floor(0.0, "clamped")
    for engine in ("yade", "pybullet"):
        out = run_scenario(sc, engine, tmp_path)
        assert out.ok, out.record.message
        assert 0.1 < measure_contact(sc, out.results)["normal_restitution"].value < 0.14
