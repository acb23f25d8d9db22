"""The pair report's verdicts on user scenes (issue 18): timestep series from whatever produces them,
cross-engine agreement on every measured quantity, misses beyond any timestep error as FAIL, and the
tolerances a scenario states."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pandas as pd
import pytest

from demxval.cli import main
from demxval.metrics.contact import timestep_series
from demxval.scenarios import scenario_from_dict, scenarios_from_dict
from demxval.scenarios.transforms import at_fraction

SCENES = Path(__file__).parent / "scenes"


def _floor(**changes) -> dict:
    data = tomllib.loads((SCENES / "rigid-floor.toml").read_text())
    data.update(changes)
    return data


def _family(name: str, vary: list[dict], **changes) -> list:
    return scenarios_from_dict(_floor(family={"name": name, "vary": vary}, **changes), name)


def _family_file(tmp_path, name: str, vary: str) -> Path:
    """rigid-floor.toml with a [family] block in front, as a user writes one."""
    path = tmp_path / f"{name}.toml"
    path.write_text(f'[family]\nname = "{name}"\n[[family.vary]]\n{vary}\n\n' + (SCENES / "rigid-floor.toml").read_text())
    return path


def test_a_timestep_series_is_one_physical_scene_however_its_runs_came_to_be():
    by_fraction = _family("f", [{"field": "timestep.fraction", "values": [0.02, 0.01]}])
    by_value = _family("v", [{"field": "timestep.value", "values": ["2 ns", "1 ns"]}],
                       timestep={"value": "2 ns"})
    by_parameter = _family("h", [{"parameter": "hertz_fraction", "values": [0.02, 0.01]}])
    one = scenario_from_dict(_floor(), "floor")
    other_file = scenario_from_dict(_floor(meta={"name": "my-copy"}, timestep={"value": 1e-9}, run={"duration": 3e-5}),
                                    "copy")
    twins = [at_fraction(one, f) for f in (0.01, 0.005)]
    scenes = by_fraction + by_value + by_parameter + [one, other_file] + twins
    assert len({sc.dt for sc in scenes}) >= 4
    assert {timestep_series(sc) for sc in scenes} == {timestep_series(one)}
    # another physical scene is another series: a family over the restitution is not a dt series
    damped = _family("e", [{"field": "contact.damping.restitution", "values": [0.5, 0.9]}],
                     contact={"friction": 0.3, "damping": {"restitution": 0.5}})
    assert len({timestep_series(sc) for sc in damped} | {timestep_series(one)}) == 3


@pytest.mark.liggghts
@pytest.mark.lammps
def test_a_family_over_the_timestep_backs_converged_with_its_finer_run(liggghts, lammps, tmp_path):
    """The issue's T1/T2/T4 case: a family over timestep.fraction whose half-step runs exist is a dt series;
    every "converged" names the finer run (or the Richardson triple) it rests on."""
    path = _family_file(tmp_path, "floor-dt", 'field = "timestep.fraction"\nvalues = [0.02, 0.01, 0.005]')
    out = tmp_path / "report"
    code = main(["run", str(path), "--engines", "liggghts,lammps", "--store",
                 str(tmp_path / "store"), "--out", str(out), "--quiet", "--yes"])
    assert code == 0
    agree = pd.DataFrame(json.loads((out / "results.json").read_text())["agreement"])
    peaks = agree[agree["quantity"] == "max_normal_force"].set_index("scenario")
    assert set(peaks["verdict"]) == {"agree"}, peaks[["verdict", "converged_how"]]
    assert peaks.loc["floor-dt-fraction0.02", "converged_how"].count("against floor-dt-fraction0.01") == 2
    assert peaks.loc["floor-dt-fraction0.005", "converged_how"].count("richardson") == 2
    for how in agree.loc[agree["converged"], "converged_how"]:
        assert how.count(" against ") == 2, how


@pytest.mark.liggghts
@pytest.mark.lammps
@pytest.mark.yade
def test_engines_that_disagree_where_there_is_no_reference_fail_on_the_first_screen(liggghts, lammps, yade, tmp_path):
    """The issue's T4 stick regime (5 deg, no closed form): the engines' tangential springs give different
    rebounds; the agreement table has the tangential quantities, and the first screen a failing line."""
    from demxval.reports import summary
    from demxval.reports.pairs import agreement, analyse, summary_rows
    from demxval.runner import run_scenario
    from demxval.scenarios import load_scenarios

    t4 = Path(__file__).resolve().parents[1] / "examples" / "benchmarks" / "t4-oblique-al-oxide.toml"
    scene = next(sc for sc in load_scenarios(t4) if sc.meta.family.swept[0].value == 5.0)
    outcomes = [run_scenario(scene, e, tmp_path / "store") for e in ("liggghts", "lammps", "yade")]
    assert all(o.ok for o in outcomes), [(o.engine, o.record.message) for o in outcomes]
    runs, metrics, extra = analyse(outcomes)
    agree = agreement(outcomes, metrics, extra["curves"])
    assert {"tangential_restitution", "rebound_angle", "rebound_angular_velocity",
            "overlap history (max over steps)"} <= set(agree["quantity"])
    e_t = metrics[metrics["metric"] == "tangential_restitution"].set_index("engine")
    assert set(e_t["verdict"]) == {"no reference"}
    yade_et = agree[(agree["quantity"] == "tangential_restitution") & (agree["engine"] == "yade")].iloc[0]
    # the engines' own numbers decide: YADE's spring gives a rebound more than the tolerance away from LIGGGHTS'
    spread = abs(e_t.loc["yade", "value"] - e_t.loc["liggghts", "value"]) / e_t.loc["liggghts", "value"]
    assert (yade_et["verdict"] == "disagree") == (spread > yade_et["tolerance"]) and spread > yade_et["tolerance"]
    first = summary_rows(metrics, agree, runs)
    lines = summary.failing_lines(first)
    mine = lines[(lines["engine"] == "") & lines["reason"].str.startswith("engines disagree, no reference")]
    assert len(mine) == 1 and mine["group"].iloc[0] == "t4-al-oxide", lines
    assert "e_t" in " ".join(first.loc[first["engine"] == "", "reason"])


def _t3(e: float, fraction: float):
    from demxval.scenarios import load_scenarios

    t3 = Path(__file__).resolve().parents[1] / "examples" / "benchmarks" / "t3-restitution-al-oxide.toml"
    base = next(sc for sc in load_scenarios(t3) if sc.contact.damping.restitution == 1.0)
    damping = {"restitution": e, "tensile": "allowed"}
    return at_fraction(base.with_changes(contact={**base.contact.model_dump(mode="json"), "damping": damping}), fraction)


@pytest.mark.liggghts
@pytest.mark.yade
@pytest.mark.pybullet
def test_a_miss_beyond_any_timestep_error_fails_whatever_the_dt(liggghts, yade, pybullet, tmp_path):
    """Chung & Ooi Test 3 at e = 0.2 and dt = T_c/6 (0.74 T_R): LIGGGHTS' F_max is off by what velocity Verlet
    itself makes at that dt (+54 %): too coarse, with the dt that is not; YADE's restitution (+70 %) and, at
    T_c/2000, pybullet's F_max at e = 0 (+60 %) are beyond any timestep error there: FAIL."""
    from demxval.reports.pairs import analyse
    from demxval.runner import run_scenario

    cells = [(_t3(0.2, 1 / 6), "liggghts"), (_t3(0.2, 1 / 6), "yade"), (_t3(0.0, 1 / 2000), "pybullet")]
    outcomes = [run_scenario(sc, e, tmp_path / "store") for sc, e in cells]
    assert all(o.ok for o in outcomes), [(o.engine, o.record.message) for o in outcomes]
    _, metrics, _ = analyse(outcomes)
    row = metrics.set_index(["engine", "metric"])
    coarse = row.loc[("liggghts", "max_normal_force")]
    assert coarse["rel_error"] > 0.3 and coarse["verdict"] == "too coarse" and "use dt <=" in coarse["why"]
    assert abs(coarse["rel_error"] - coarse["predicted_error"]) < 1e-3  # the timestep's own error, to the digit
    yade_e = row.loc[("yade", "normal_restitution")]
    assert yade_e["verdict"] == "FAIL" and "beyond any timestep error at dt = T_c/6" in yade_e["why"], yade_e
    plastic = row.loc[("pybullet", "max_normal_force")]
    assert plastic["rel_error"] > 0.3 and plastic["verdict"] == "FAIL", plastic


def test_validate_warns_of_a_coarse_timestep(tmp_path, capsys):
    path = _family_file(tmp_path, "floor-coarse", 'field = "timestep.fraction"\nvalues = [0.16666666666666666, 0.02]')
    assert main(["validate", str(path)]) == 0
    out = capsys.readouterr().out
    assert out.count("warning: dt =") == 1 and "is T_c/6 " in out and "coarser than T_c/20" in out


# ----------------------------------------------------------------------------- [[tolerances]]
STATED = {"metric": "normal_restitution", "absolute": 1e-3, "source": "a published benchmark"}


def test_stated_tolerances_are_validated_naming_the_field():
    from demxval.scenarios import ScenarioError

    bad = {"metric": [{"metric": "e_n", "absolute": 1e-3, "source": "x"}],
           "absolute": [{"metric": "normal_restitution", "absolute": -1e-3, "source": "x"}],
           "exactly one of": [{"metric": "normal_restitution", "absolute": 1e-3, "relative": 0.1, "source": "x"}],
           "source": [{"metric": "normal_restitution", "relative": 0.1}],
           "stated twice: normal_restitution": [STATED, STATED]}
    for field, tolerances in bad.items():
        with pytest.raises(ScenarioError) as err:
            scenario_from_dict(_floor(tolerances=tolerances), "floor")
        assert "tolerances" in str(err.value) and field in str(err.value), str(err.value)


def test_stated_tolerances_change_no_hash_and_name_the_metrics_the_report_judges():
    from demxval.reports.pairs import JUDGED
    from demxval.scenarios.model import TOLERANCE_METRICS

    plain = scenario_from_dict(_floor(), "floor")
    stated = scenario_from_dict(_floor(tolerances=[STATED]), "floor")
    assert stated.tolerances[0].absolute == 1e-3
    assert stated.content_hash() == plain.content_hash() and timestep_series(stated) == timestep_series(plain)
    assert at_fraction(stated, 0.01).tolerances == stated.tolerances
    assert set(TOLERANCE_METRICS) == set(JUDGED)


@pytest.mark.pybullet
def test_a_scene_is_judged_by_its_stated_tolerance_beside_the_harness(pybullet, tmp_path):
    """pybullet's elastic rebound on the rigid floor against e = 1: the harness's 0.5 % relative and a stated
    1e-3 absolute, each verdict from the same number (the issue: e = 0.9951 passes the one, not the other)."""
    from demxval.reports.pairs import analyse, summary_rows
    from demxval.runner import run_scenario

    sc = scenario_from_dict(_floor(tolerances=[STATED]), "floor")
    outcome = run_scenario(sc, "pybullet", tmp_path / "store")
    assert outcome.ok, outcome.record.message
    runs, metrics, _ = analyse([outcome])
    row = metrics.set_index("metric").loc["normal_restitution"]
    miss = row["value"] - row["reference"]
    assert row["stated_miss"] == pytest.approx(miss) and row["stated_kind"] == "absolute"
    assert row["stated_verdict"] == ("pass" if abs(miss) <= 1e-3 else "FAIL")
    assert row["verdict"] in {"pass", "FAIL"} and (row["verdict"] == "pass") == (abs(row["rel_error"]) <= 5e-3)
    first = summary_rows(metrics, pd.DataFrame(), runs)
    mine = first[first["metric"] == "normal_restitution (stated tolerance)"].iloc[0]
    assert mine["verdict"] == row["stated_verdict"] and "a published benchmark" in mine["reason"]
    assert f"gives {row['verdict']}" in mine["reason"]


@pytest.mark.liggghts
def test_a_run_that_gives_no_metric_still_has_its_row_in_results_csv(liggghts, tmp_path):
    """A bead moving away from the floor never touches it: the run is ok, the scene unmeasurable; results.csv
    holds its row with that status and why (issue 18: a scene whose every run failed wrote no row at all)."""
    from demxval.reports.pairs import write_pair_report
    from demxval.runner import run_scenario
    from demxval.studies.pairs import result

    away = _floor()
    away["particles"][0]["velocity"] = [0.0, "0.5 m/s", 0.0]
    away["timestep"] = {"fraction": 0.02, "of": "hertz", "impact_velocity": "0.5 m/s"}
    outcome = run_scenario(scenario_from_dict(away, "away"), "liggghts", tmp_path / "store")
    assert outcome.ok, outcome.record.message
    write_pair_report(result([outcome], ["liggghts"]), tmp_path / "report")
    rows = pd.read_csv(tmp_path / "report" / "results.csv")
    assert len(rows) == 1 and rows["verdict"].iloc[0] == "unmeasurable" and rows["engine"].iloc[0] == "liggghts"
    assert isinstance(rows["why"].iloc[0], str) and rows["why"].iloc[0]


def test_a_fail_is_too_coarse_only_where_refining_would_close_it():
    """The engine's own run at dt/2: a miss whose Richardson limit (orders 1 to 2) reaches the tolerance is the
    timestep's; one that converges elsewhere stays a FAIL (the judging on a metric table, as analyse builds it)."""
    from demxval.reports.pairs import _explained_by_own_series

    def rows(values):
        return pd.DataFrame([{"series": "s", "engine": "x", "metric": "max_normal_force", "dt": dt, "variant": "",
                              "scenario": f"m{dt:g}", "value": v, "reference": 1.0, "rel_error": v - 1.0,
                              "tolerance": 1e-3, "verdict": "FAIL" if abs(v - 1.0) > 1e-3 else "pass", "why": ""}
                             for dt, v in zip((2e-9, 1e-9), values)])

    closing = _explained_by_own_series(rows([1.004, 1.001]))  # second order: the limit is 1.0000
    assert list(closing["verdict"]) == ["too coarse", "pass"] and "m1e-09" in closing["why"].iloc[0]
    elsewhere = _explained_by_own_series(rows([1.06, 1.05]))  # converging to ~1.04: a model error
    assert list(elsewhere["verdict"]) == ["FAIL", "FAIL"]


def test_unmeasurable_is_a_failing_word_of_the_first_screen():
    from demxval.metrics.verdict import Kind, kind_of

    assert kind_of("unmeasurable") is Kind.FAIL and kind_of("not measured") is Kind.NOT_JUDGED


@pytest.mark.liggghts
def test_a_pair_whose_bodies_never_touch_makes_the_exit_status_1(liggghts, tmp_path, capsys):
    """tests/scenes/run/glass-steel.toml with its velocities reversed: the beads fly apart, the LIGGGHTS run
    ends ok and measures nothing; `demxval run` writes the report and exits 1 naming "unmeasurable"
    (issue 18: it exited 0)."""
    text = (SCENES / "run" / "glass-steel.toml").read_text()
    text = text.replace('"0.2 m/s"', '"-0.2 m/s"', 1).replace('"-0.2 m/s", 0.0, 0.0]\nmaterial = "steel"',
                                                               '"0.2 m/s", 0.0, 0.0]\nmaterial = "steel"')
    text = text.replace('of = "hertz"', 'of = "hertz"\nimpact_velocity = "0.4 m/s"').replace("glass-steel-pair", "apart")
    scene = tmp_path / "apart.toml"
    scene.write_text(text)
    data = tomllib.loads(text)
    assert [p["velocity"][0] for p in data["particles"]] == ["-0.2 m/s", "0.2 m/s"]  # moving apart
    code = main(["run", str(scene), "--engines", "liggghts", "--out", str(tmp_path / "report"),
                 "--store", str(tmp_path / "store"), "--backend", "serial"])
    err = capsys.readouterr().err
    runs = pd.read_csv(tmp_path / "report" / "results.csv")
    assert list(runs["verdict"]) == ["unmeasurable"]
    assert code == 1 and "1 of 1 run(s) failed (1 unmeasurable)" in err
