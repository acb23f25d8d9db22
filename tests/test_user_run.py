"""`demxval run` on scenes that are not in the library: every scene on every engine, through the store and
the backends, into the same report as the pairs suite; and the cases that used to raise, as verdicts."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from runs_helpers import strict_json

from demxval.adapters import ENGINES
from demxval.adapters.base import RunRecord
from demxval.adapters.results import Results
from demxval.cli import main
from demxval.metrics.contact import compare, measure_contact, reference_for
from demxval.metrics.discrete import stepped_metrics, timestep_errors
from demxval.metrics.evaluation import evaluate
from demxval.reports.pairs import analyse, write_pair_report
from demxval.studies.pairs import result as pairs_result
from demxval.runner import Outcome, run_scenario
from demxval.scenarios import library_names, library_path, scenario_from_dict

SCENES = Path(__file__).parent / "scenes"
FOLDER = SCENES / "run"
REPORTS = Path(__file__).resolve().parents[1] / "reports"


def floor(**changes):
    data = tomllib.loads((SCENES / "rigid-floor.toml").read_text())
    data.update(changes)
    return scenario_from_dict(data, "rigid floor")


def ode_record(sc, ref, until=None) -> Results:
    """The reference's own normal impact as a record of the scene (a bead on a plane along y)."""
    steps = np.arange(sc.n_steps + 1)
    t = steps * sc.dt
    if until is not None:
        steps, t = steps[t <= until], t[t <= until]
    delta, rate, force = ref.history.at(t - ref.approach.time)
    zero = np.zeros_like(t)
    return Results("ode", pd.DataFrame({"step": steps, "time": t, "id": 0, "x": zero, "y": sc.particles[0].radius - delta,
                                        "z": zero, "vx": zero, "vy": -rate, "vz": zero, "fx": zero, "fy": force,
                                        "fz": zero}))


# ----------------------------------------------------------------------------- the whole path, real engines
@pytest.mark.liggghts
@pytest.mark.lammps
@pytest.mark.yade
@pytest.mark.pybullet
def test_run_a_folder_of_user_scenes_on_every_engine(liggghts, lammps, yade, pybullet, tmp_path, capsys):
    """tests/scenes/run: a restitution family down to e = 0 on a rigid floor, an oblique family through the
    sliding transition, a pair of two materials; none in the library."""
    assert not {p.stem for p in FOLDER.glob("*.toml")} & set(library_names())
    out = tmp_path / "report"
    assert main(["run", str(FOLDER), "--store", str(tmp_path / "store"), "--out", str(out), "--quiet", "--yes"]) == 0
    data = strict_json(out / "results.json")
    runs = {(r["scenario"], r["engine"]): r for r in data["runs"]}
    assert len(runs) == 6 * len(ENGINES)  # every registered engine ran (or said why not)
    for engine, e in (("liggghts", "0"), ("lammps", "0"), ("lammps", "0.06")):
        r = runs[(f"floor-e-e{e}", engine)]
        assert r["status"] == "unsupported" and "contact.damping.restitution" in r["message"]
    assert "0.05 < coefficientRestitution <= 1" in runs[("floor-e-e0", "liggghts")]["message"]
    assert "e = 0.1136" in runs[("floor-e-e0.06", "lammps")]["message"]
    assert runs[("floor-e-e0", "yade")]["status"] == runs[("floor-e-e0", "pybullet")]["status"] == "ok"
    metrics = pd.DataFrame(data["metrics"])
    exact = metrics[metrics["engine"].isin(["liggghts", "lammps", "yade"])]
    assert not (exact["verdict"] == "FAIL").any(), exact[exact["verdict"] == "FAIL"]
    stick = metrics[(metrics["scenario"] == "glass-oblique-angle30") & (metrics["metric"] == "tangential_restitution")]
    assert set(stick["verdict"]) == {"no reference"} and stick["why"].str.contains("gross sliding only").all()
    assert stick["rel_error"].isna().all() and stick["reference"].isna().all()
    slide = exact[(exact["scenario"] == "glass-oblique-angle70") & (exact["metric"] == "tangential_restitution")]
    assert set(slide["verdict"]) == {"pass"}
    agree = pd.DataFrame(data["agreement"])
    pair = agree[(agree["scenario"] == "glass-steel-pair") & agree["engine"].isin(["lammps", "yade"])]
    # the engines agree to round-off, but a scene run at one dt cannot show it is converged: not counted
    assert len(pair) and (pair["rel_difference"].abs() <= 1e-6).all()
    assert set(pair["verdict"]) == {"agree, not converged"} and pair["converged_how"].str.contains("unknown").all()
    html = (out / "report.html").read_text()
    assert "floor-e: against e" in html and "glass-oblique: against angle [deg]" in html
    assert len(pd.read_csv(out / "results.csv")) == len(metrics)


def test_the_report_knows_no_study():
    source = (REPORTS / "pairs.py").read_text() + (REPORTS / "plots.py").read_text()
    assert "studies" not in source and "load_scenario" not in source
    assert not any(name in source for name in library_names())


# ----------------------------------------------------------------------------- what used to raise
@pytest.mark.liggghts
def test_a_run_that_ends_in_contact_is_a_verdict_that_says_how_long_to_run(liggghts, tmp_path):
    sc = floor(run={"duration": "5 us"})
    out = run_scenario(sc, "liggghts", tmp_path / "store")
    runs, metrics, _ = analyse([out])
    ref = reference_for(sc)
    end = ref.approach.time + ref.history.duration
    assert runs.loc[0, "status"] == "ok" and end > 5e-6
    assert "ends in contact" in runs.loc[0, "message"]
    assert f"set run.duration >= {1.25 * end:.3g} s" in runs.loc[0, "message"]
    assert set(metrics["metric"]) == {"max_overlap", "max_normal_force"}  # the peaks it holds
    write_pair_report(pairs_result([out], ["liggghts"]), tmp_path / "report")


def test_evaluate_never_raises_for_a_short_record_a_stuck_contact_or_three_bodies():
    sc = floor()
    ref = reference_for(sc)
    short = evaluate(sc, ode_record(sc, ref, until=ref.approach.time + 0.3 * ref.history.duration), ref)
    assert short.measured is None and "run longer" in short.problem  # before the peak: nothing to measure
    late = evaluate(sc, ode_record(sc, ref, until=ref.approach.time + 0.7 * ref.history.duration), ref)
    assert {m.name for m in late.measured.measurements} >= {"max_overlap", "max_normal_force"}
    assert "set run.duration >= " in late.problem
    data = tomllib.loads((SCENES / "rigid-floor.toml").read_text())
    data["particles"].append(dict(data["particles"][0], position=["2 mm", "1.0005 mm", 0.0]))
    three = evaluate(scenario_from_dict(data), ode_record(sc, ref))
    assert three.problem.startswith("not measured") and three.reference is None


def test_a_reference_that_does_not_end_is_no_reference_for_duration_and_rebound_only():
    sc = floor(contact={"friction": 0.3, "damping": {"restitution": 0.0}})
    ref = reference_for(sc)
    assert not ref.history.finished and ref.history.max_force > 0
    assert not ref.validity["normal_restitution"].inside and "does not end" in ref.validity["contact_duration"].detail
    assert ref.validity["max_normal_force"].inside
    clamped = reference_for(floor(contact={"friction": 0.3, "damping": {"restitution": 0.0, "tensile": "clamped"}}))
    assert clamped.history.finished and clamped.history.restitution == pytest.approx(math.exp(-2), rel=1e-9)


def test_oblique_reference_outside_gross_sliding_is_no_reference_not_an_error():
    """The issue's 5 degrees: e_t 0.950 against a "reference" of 0.714; now no error, and why."""
    data = tomllib.loads(library_path("plane-oblique").read_text())
    data["family"] = {"vary": [{"parameter": "incidence_angle", "values": [5]}]}
    from demxval.scenarios import scenarios_from_dict

    sc, = scenarios_from_dict(data)
    ref = reference_for(sc)
    measured = {m.name: m for m in ref.measurements}
    fake = [measured["tangential_restitution"].__class__("tangential_restitution", 0.950, "1")]
    c, = compare(fake, ref)
    assert math.isnan(c.relative_error) and "gross sliding only" in c.outside and "tan(theta) = 0.0875" in c.outside


def test_too_coarse_says_which_timestep_is_not():
    """Low e at T_c/50: an exact engine misses the restitution tolerance; the prediction is velocity Verlet's."""
    sc = floor(contact={"friction": 0.3, "damping": {"restitution": 0.12}})
    ref = reference_for(sc)
    err = timestep_errors(ref, sc.dt)["normal_restitution"]
    assert err == pytest.approx(-0.036, abs=2e-3)
    o = Outcome(sc, "liggghts", RunRecord("liggghts", "ok"), results=ode_record(sc, ref))
    _, metrics, _ = analyse([o])
    row = metrics[metrics["metric"] == "normal_restitution"].iloc[0]
    assert row["verdict"] == "too coarse" and "use dt <= T_c/1600" in row["why"]


def test_stepped_reference_is_second_order_for_elastic_impacts():
    ref = reference_for(floor())
    e1 = stepped_metrics(ref, 50)["max_normal_force"] / ref.history.max_force - 1
    e2 = stepped_metrics(ref, 100)["max_normal_force"] / ref.history.max_force - 1
    assert 3.5 < e1 / e2 < 4.5


@pytest.mark.liggghts
def test_stepped_reference_is_what_liggghts_gives(liggghts, tmp_path):
    """The prediction at the scene's own dt and touch phase against the engine: the same numbers."""
    sc = floor(contact={"friction": 0.3, "damping": {"restitution": 0.1137}}, timestep={"fraction": 1e-3, "of": "hertz"})
    out = run_scenario(sc, "liggghts", tmp_path)
    ref = reference_for(sc)
    got = measure_contact(sc, out.results)["normal_restitution"].value
    want = ref.history.restitution * (1 + timestep_errors(ref, sc.dt)["normal_restitution"])
    assert got == pytest.approx(want, rel=1e-7)


# ----------------------------------------------------------------------------- command line errors
def test_run_names_what_it_cannot_read(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nothing-here")]) == 1
    assert "no such file, folder with *.toml files, matching glob" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    text = (FOLDER / "floor-e.toml").read_text().replace("values = [0.0, 0.06, 0.5]", "values = [0.5, 2.0]")
    bad.write_text(text)
    assert main(["run", str(bad), "--store", str(tmp_path / "s")]) == 1
    assert "member floor-e-e2: contact.damping.restitution = 2.0" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()  # nothing ran
    assert main(["report", "--suite", "user"]) == 2
    assert "demxval run FILE" in capsys.readouterr().err
    assert main(["report", "--suite", str(bad)]) == 2
    assert "unknown suite" in capsys.readouterr().err


def test_stepped_reference_of_a_contact_that_never_ends_gives_its_peaks():
    sc = floor(contact={"friction": 0.3, "damping": {"restitution": 0.0}})
    errors = timestep_errors(reference_for(sc), sc.dt)
    assert set(errors) == {"max_overlap", "max_normal_force"} and all(abs(e) < 0.1 for e in errors.values())


def test_the_benchmark_folder_holds_what_the_acceptance_asks():
    """examples/benchmarks: >= 10 files, none in the library, with a family, a rigid wall, two materials, an
    oblique series through the sliding transition, a damped series down to each engine's smallest e."""
    from demxval.adapters import get_adapter
    from demxval.metrics.theory.oblique import sliding_threshold
    from demxval.scenarios import load_scenarios

    files = sorted((Path(__file__).resolve().parents[1] / "examples" / "benchmarks").glob("*.toml"))
    assert len(files) >= 10 and not {f.stem for f in files} & set(library_names())
    scenes = [sc for f in files for sc in load_scenarios(f)]
    assert any(sc.meta.family for sc in scenes) and any("wall.rigid" in sc.features() for sc in scenes)
    assert any(len({p.material for p in sc.particles}) == 2 for sc in scenes)
    oblique = [sc for sc in scenes if sc.meta.family and sc.meta.family.swept[0].name == "incidence_angle"]
    tans = [math.tan(math.radians(sc.meta.family.swept[0].value)) / sliding_threshold(sc.contact.friction, 0.98)
            for sc in oblique]
    assert min(tans) < 1 < max(tans)
    damped = [sc for sc in scenes if sc.contact.damping and sc.meta.family
              and sc.meta.family.swept[0].name == "contact.damping.restitution"]
    for engine in ("liggghts", "lammps", "yade", "pybullet"):
        runs = [sc.contact.damping.restitution for sc in damped if not get_adapter(engine).assess(sc).unsupported]
        refused = [sc.contact.damping.restitution for sc in damped if get_adapter(engine).assess(sc).unsupported]
        assert runs and (not refused or min(runs) - max(refused) < 0.1), (engine, runs, refused)
    assert min(sc.contact.damping.restitution for sc in damped) == 0.0
