"""Stiff and extreme families, the stability search, double against float128, and the stability study."""

from __future__ import annotations

import math

import pytest

from runs_helpers import strict_json

from demxval.metrics.convergence import cost_to_reach, richardson
from demxval.runner import run_scenario
from demxval.scenarios import load_scenario, physics
from demxval.scenarios.extremes import (
    FAMILIES, at_rayleigh, dt_fractions, get_family, hertz_time, packing_member,
)
from demxval.studies import get_study, run_study
from demxval.studies.stability import MapPlan, Search, WorkPlan


# ============================================================================ bad input
@pytest.mark.parametrize("kwargs, message", [
    ({"dt_range": (1.0, 0.5)}, "needs 0 < low < high"),
    ({"dt_range": (-0.1, 2.0)}, "needs 0 < low < high"),
    ({"dt_range": (0.5, 0.5)}, "an empty or negative range"),
    ({"budget": 0}, "run budget = 0 s: must be a positive number"),
    ({"max_steps": 0}, "step budget = 0: must be a whole number"),
    ({"factor": 1.0}, "ratio > 1"),
    ({"refinements": -1}, "refinements = -1"),
    ({"start": 20.0}, "must lie in dt_range"),
    ({"families": ()}, "families: none given; known: stiffness"),
    ({"families": ("nope",)}, "unknown family 'nope'; known: stiffness"),
    ({"values": {"high-speed": ()}}, "family 'high-speed' has no members"),
])
def test_bad_stability_plans_are_refused_with_the_field_and_value(kwargs, message):
    with pytest.raises(ValueError, match=message):
        MapPlan(**({"families": ("high-speed",)} | kwargs))


def test_bad_series_and_timesteps_are_refused():
    with pytest.raises(ValueError, match=r"dt range = \[0.1, 0.1\]"):
        dt_fractions(0.1, 0.1, 3)
    with pytest.raises(ValueError, match="at least 2"):
        dt_fractions(0.1, 1.0, 1)
    with pytest.raises(ValueError, match="must be a positive number"):
        at_rayleigh(load_scenario("pair-elastic"), -1.0)
    with pytest.raises(ValueError, match="repetitions = 0"):
        WorkPlan(repetitions=0)
    with pytest.raises(ValueError, match="packing_fractions"):
        WorkPlan(packing_fractions=(-0.25, 0.5))
    with pytest.raises(ValueError, match="has no members"):
        get_family("stiffness", ()).members()


# ============================================================================ families
def test_families_span_the_issue_s_ranges():
    assert (min(FAMILIES["stiffness"].values), max(FAMILIES["stiffness"].values)) == (1e5, 1e12)
    assert max(FAMILIES["size-ratio"].values) == 10 and max(FAMILIES["density-ratio"].values) == 1000
    assert max(FAMILIES["high-speed"].values) == 0.05
    assert (min(FAMILIES["friction"].values), max(FAMILIES["friction"].values)) == (0.0, 1.0)
    assert max(FAMILIES["packing-size-ratio"].values) == 10
    assert dt_fractions(0.05, 1.5, 5)[0] == 0.05 and math.isclose(dt_fractions(0.05, 1.5, 5)[-1], 1.5)


def test_members_have_their_parameter():
    ratio = dict(get_family("size-ratio", [10.0]).members())[10.0]
    assert math.isclose(ratio.particles[0].radius / ratio.particles[1].radius, 10.0)
    dens = dict(get_family("density-ratio", [1000.0]).members())[1000.0]
    assert math.isclose(dens.material("b").density / dens.material("a").density, 1000.0)
    assert abs(sum(dens.particle_mass(i) * dens.particles[i].velocity[0] for i in range(2))) < 1e-18  # CM at rest
    fast = dict(get_family("high-speed", [0.05]).members())[0.05]
    v = fast.particles[0].velocity[0] - fast.particles[1].velocity[0]
    y = physics.effective_youngs_modulus(65e9, 0.25, 65e9, 0.25)
    delta = physics.hertz_max_overlap(y, 2e-4, fast.particle_mass(0) / 2, v)
    assert math.isclose(delta / 4e-4, 0.05, rel_tol=1e-12) and math.isclose(v, 53.0, rel_tol=0.01)
    oblique = dict(get_family("friction", [1.0]).members())[1.0]
    assert oblique.contact.friction == 1.0 and oblique.walls
    soft = dict(get_family("packing-stiffness", [1e12]).members())[1e12]
    assert soft.materials[0].youngs_modulus == 1e12 and soft.stages[1].duration == 1e-3


def test_the_packing_member_reproduces_the_library_approach():
    lib, member = load_scenario("oedo-smoke-55kpa"), packing_member("oedo-smoke-55kpa-s1")
    assert math.isclose(member.stages[0].duration, lib.stages[0].duration, rel_tol=1e-4)  # 0.7173 ms
    assert member.particles == lib.particles
    big = packing_member("p10", size_ratio=10.0)
    assert sorted({p.radius for p in big.particles}) == [4e-5, 4e-4]
    assert big.stages[0].duration > member.stages[0].duration  # less solid: a longer way to phi = 0.58


def test_hertz_time_of_a_packing_is_at_twice_the_approach_speed():
    sc = packing_member("oedo-smoke-55kpa-s1")
    assert 2.5 < hertz_time(sc) / sc.rayleigh_time() < 3.2  # beads meeting at 37.6 m/s
    pair = load_scenario("pair-elastic")
    assert math.isclose(hertz_time(pair), pair.hertz_time())


# ============================================================================ the search
def _search(verdicts: dict[float, str], plan: MapPlan) -> Search:
    s = Search("high-speed", 0.05, "x", None, dict(get_family("high-speed", [0.05]).members())[0.05], "pair")
    while (f := s.next(plan)) is not None:
        s.record(f, status=verdicts(f) if callable(verdicts) else verdicts[f])
    return s


def test_the_search_goes_up_from_a_stable_start_then_bisects():
    plan = MapPlan(("high-speed",), refinements=3)
    s = _search(lambda f: "ok" if f <= 1.3 else "blew up", plan)
    good, bad = s.bracket()
    assert [p["fraction"] for p in s.points][:4] == [0.25, 0.5, 1.0, 2.0]
    assert good <= 1.3 < bad and bad / good == pytest.approx(2 ** (1 / 8))
    assert s.row()["critical"] == pytest.approx(math.sqrt(good * bad))


def test_the_search_goes_down_from_an_unstable_start_and_stops_on_other_statuses():
    plan = MapPlan(("high-speed",), refinements=0)
    s = _search(lambda f: "ok" if f <= 0.07 else "blew up", plan)
    assert s.bracket() == (0.0625, 0.125)
    never = _search(lambda f: "blew up", plan)
    assert never.bracket() == (None, 0.05) and never.row()["note"] == "unstable down to the bottom of the range"
    always = _search(lambda f: "ok", plan)
    assert always.bracket() == (10.0, None) and always.row()["note"] == "stable over the whole range"
    broken = _search(lambda f: "timeout", plan)
    assert broken.note.startswith("search ended at 0.25 T_R: timeout") and len(broken.points) == 1


def test_cost_to_reach_interpolates_along_the_refinement():
    cost, err = [1.0, 2.0, 4.0], [1e-1, 1e-2, 1e-3]
    assert cost_to_reach(cost, err, 1e-2) == (2.0, "interpolated")
    assert cost_to_reach(cost, err, math.sqrt(1e-1 * 1e-2))[0] == pytest.approx(math.sqrt(2.0))
    assert cost_to_reach(cost, err, 1.0) == (1.0, "at most")
    assert math.isnan(cost_to_reach(cost, err, 1e-5)[0])
    assert richardson(1.04, 1.01, 2.0) == pytest.approx((1.0, 0.01))


# ============================================================================ real engines
def test_yade_float128_agrees_with_double_to_the_round_off_of_a_stiff_overlap(yade, tmp_path):
    sc = at_rayleigh(dict(get_family("stiffness", [1e12]).members())[1e12], 0.25)
    double = run_scenario(sc, "yade", tmp_path)
    quad = run_scenario(sc, "yade", tmp_path, variant="float128")
    assert double.ok and quad.ok and quad.results.meta["build"] == "float128" and double.key != quad.key
    a, b = (o.results.particles["fx"].abs().max() for o in (double, quad))
    # the overlap (7.7e-8 m) is a difference of positions (4e-4 m): double keeps ~12 of its digits
    assert 0 < abs(a - b) / b < 1e-10


@pytest.mark.slow
def test_the_stability_smoke_study_brackets_every_engine_and_reruns_nothing(liggghts, lammps, yade, pybullet,
                                                                            tmp_path, capsys):
    # the four engines the map is checked on; Kratos brackets both members too (docs/findings/stability.md), but its
    # stable packing probes take ~85 s of engine time (LIGGGHTS' ~5 s): too slow for this test
    args = dict(out=tmp_path / "report", store=tmp_path / "store", quiet=True,
                engines=["liggghts", "lammps", "yade", "pybullet"])
    done = run_study("stability-smoke", **args)
    # the maps' probes beyond the critical timestep blow up by design: a result, not a failed run
    assert any(o.record.status == "blew up" for o, _ in done.outcomes) and not done.failures
    data = strict_json(tmp_path / "report" / "results.json")
    maps = {(r["family"], r["engine"]): r for r in data["maps"]}
    for engine in ("liggghts", "lammps", "yade", "pybullet"):  # a stable and an unstable run on each
        r = maps[("high-speed", engine)]
        assert r["stable_max"] and r["unstable_min"] and r["stable_max"] < r["unstable_min"], r
    for engine in ("liggghts", "lammps", "yade"):
        r = maps[("packing-stiffness", engine)]
        assert 0.5 <= r["stable_max"] < r["unstable_min"] <= 4.0, r
    assert ("packing-stiffness", "pybullet") not in maps  # periodic: not its scene
    assert {r["level"] for r in data["cost"]} == {0.01, 0.001}
    assert "Stability maps" in (tmp_path / "report" / "report.html").read_text()
    capsys.readouterr()
    study = get_study("stability-smoke")
    seen = []

    def spy(cells, timeout=None, expected=()):
        from demxval.matrix import run_matrix

        outs = run_matrix(cells, tmp_path / "store", timeout or 600, quiet=True)
        seen.extend(outs)
        return outs

    study.run(["liggghts", "lammps", "yade", "pybullet"], spy, tmp_path / "store")
    assert seen and all(o.reused for o in seen if o.record.status not in ("unsupported", "not installed"))


def test_dt_convergence_by_halving_and_by_richardson():
    from demxval.metrics.convergence import dt_convergence

    dts = [0.4, 0.2, 0.1, 0.05]
    vals = [1.0 + 0.5 * d**2 for d in dts]  # second order
    rows = {r["dt"]: r for r in dt_convergence(dts, vals, tolerance=5e-3)}
    assert rows[0.4]["converged"] is False and rows[0.4]["how"] == "dt/2"  # 0.06 / 1.02
    assert rows[0.1]["converged"] is True  # 0.00375 / 1.00125
    fine = rows[0.05]
    assert fine["how"].startswith("richardson (observed order 2.00") and fine["converged"] is True
    assert fine["error_estimate"] == pytest.approx(0.5 * 0.05**2 / 1.00125, rel=1e-9)
    lone = dt_convergence([0.1], [1.0], 1e-3)[0]
    assert lone["converged"] is None and lone["how"] == "unknown"
