"""``demxval regress``: the comparison rules on hand-made rows, then the real suite against the committed
baseline (passes) and against a deliberately changed scenario (fails, with a table)."""

from __future__ import annotations

import math
import re
import tomllib

import pytest

from demxval.cli import main
from demxval.studies.regress import (
    DEFAULT_BASELINE, SCENARIO_DIR_ENV, compare, format_table, make_baseline, read_baseline, reproducibility,
)
from demxval.reports.tolerances import (
    PACKING_FRACTION_ENGINES, REGRESS_BIT, REGRESS_DETERMINISTIC, REGRESS_ENSEMBLE, RESTITUTION,
)
from demxval.scenarios import library_path


def _row(scene, engine, metric, value):
    return {"scenario": scene, "engine": engine, "metric": metric, "value": value, "unit": "1"}


PACK = "oedo-smoke-55kpa-s{}-cap2ms"
VERSIONS = {"liggghts": "3.8.0", "yade": "2023.02a", "lammps": "20220106"}
PAIRS = [_row("pair-damped", e, "normal_restitution", 0.95) for e in ("liggghts", "yade", "lammps")]
PHI = {1: 0.600, 2: 0.604, 3: 0.598, 4: 0.602}
BASE = make_baseline("regress-smoke", PAIRS + [_row(PACK.format(k), "lammps", "packing_fraction", v) for k, v in PHI.items()]
                     + [_row(PACK.format(1), "lammps", "coordination_nonrattler", math.nan)], VERSIONS)


def _verdicts(rows, status=None, versions=None, engines=None):
    table = compare(BASE, rows, status or {}, versions or VERSIONS, engines=engines)
    return {(r["scenario"], r["engine"], r["metric"]): r for r in table}


def _pairs(rel=0.0, engines=("liggghts", "yade", "lammps")):
    return [_row("pair-damped", e, "normal_restitution", 0.95 * (1 + rel) if rel else 0.95) for e in engines]


def test_bit_tier_where_the_pairs_reproduce_catches_a_tiny_packing_change():
    rows = _pairs() + [_row(PACK.format(1), "lammps", "packing_fraction", 0.600 + 0.005),
                       _row(PACK.format(1), "lammps", "coordination_nonrattler", math.nan)]
    repro = reproducibility(BASE, rows, VERSIONS)
    assert repro["lammps"].bit and "bit for bit" in repro["lammps"].basis
    v = _verdicts(rows)
    phi = v[(PACK.format(1), "lammps", "packing_fraction")]
    assert (phi["tier"], phi["tolerance"], phi["verdict"]) == ("bit", REGRESS_BIT.rel, "FAIL")
    assert phi["difference"] == pytest.approx(0.005 / 0.6)  # relative; the old 1.5 % tier let it pass
    assert v[(PACK.format(1), "lammps", "coordination_nonrattler")]["verdict"] == "pass"  # undefined in both
    assert not [k for k in v if "-s2-" in k[0]]  # a reproducible engine is judged on seed 1 alone
    text = format_table(list(v.values()))
    assert text.splitlines()[2].startswith("FAIL") and "1 FAIL" in text.splitlines()[-1]


def test_a_pair_change_fails_in_the_bit_tier_and_round_off_passes_in_the_deterministic_one():
    v = _verdicts(_pairs(1e-7, ("liggghts",)) + _pairs(0.0, ("yade", "lammps")))
    r = v[("pair-damped", "liggghts", "normal_restitution")]
    assert (r["tier"], r["verdict"]) == ("deterministic", "FAIL")  # no longer reproducible: 1e-9
    off = _verdicts(_pairs(1e-15))
    r = off[("pair-damped", "yade", "normal_restitution")]
    assert (r["tier"], r["tolerance"], r["verdict"]) == ("deterministic", REGRESS_DETERMINISTIC.rel, "pass")


def test_ensemble_tier_compares_the_mean_over_seeds_where_the_run_does_not_reproduce():
    rows = _pairs(1e-15) + [_row(PACK.format(k), "lammps", "packing_fraction", PHI[k] + d)
                            for k, d in zip(PHI, (0.006, -0.004, 0.003, -0.001))]  # each seed moves, not the mean
    v = _verdicts(rows)
    key = ("oedo-smoke-55kpa-cap2ms (mean of seeds 1-4)", "lammps", "packing_fraction")
    r = v[key]
    assert (r["tier"], r["verdict"]) == ("ensemble", "pass") and r["difference"] == pytest.approx(0.001)
    assert r["tolerance"] == REGRESS_ENSEMBLE["packing_fraction"].rel
    shifted = _verdicts(_pairs(1e-15) + [_row(PACK.format(k), "lammps", "packing_fraction", PHI[k] + 0.012) for k in PHI])
    assert shifted[key]["verdict"] == "FAIL"
    fewer = _verdicts(_pairs(1e-15) + [_row(PACK.format(k), "lammps", "packing_fraction", PHI[k]) for k in (1, 2)])
    assert fewer[key]["verdict"] == "FAIL" and "seeds [1, 2] now" in fewer[key]["note"]


def test_loose_tier_for_another_engine_version():
    rows = [_row("pair-damped", "liggghts", "normal_restitution", 0.95 * (1 + 1e-3))] + _pairs(0.0, ("yade",)) + \
        [_row(PACK.format(k), "lammps", "packing_fraction", PHI[k] + 0.005) for k in PHI]
    v = _verdicts(rows, versions={"liggghts": "3.9.0", "yade": "2023.02a", "lammps": "20230802"})
    r = v[("pair-damped", "liggghts", "normal_restitution")]
    assert (r["tier"], r["tolerance"], r["verdict"]) == ("loose", RESTITUTION.rel, "pass")
    assert "3.9.0, baseline 3.8.0" in r["note"]
    p = v[("oedo-smoke-55kpa-cap2ms (mean of seeds 1-4)", "lammps", "packing_fraction")]
    assert (p["tolerance"], p["verdict"]) == (PACKING_FRACTION_ENGINES.rel, "pass")
    assert p["difference"] == pytest.approx(0.005)  # absolute, not relative


def test_missing_skipped_and_new_metrics(monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    rows = [_row("pair-elastic", "liggghts", "max_overlap", 1e-7)]
    status = {("pair-damped", "liggghts"): "failed", ("pair-damped", "yade"): "not installed",
              (PACK.format(1), "lammps"): "unsupported"}
    v = _verdicts(rows, status)
    assert v[("pair-damped", "liggghts", "normal_restitution")]["verdict"] == "FAIL"
    assert "failed" in v[("pair-damped", "liggghts", "normal_restitution")]["note"]
    assert v[("pair-damped", "yade", "normal_restitution")]["verdict"] == "skipped"
    pack = [r for k, r in v.items() if k[1] == "lammps" and k[2] == "packing_fraction"]
    assert pack and all(r["verdict"] == "FAIL" for r in pack)  # an engine that lost a feature
    assert v[("pair-elastic", "liggghts", "max_overlap")]["verdict"] == "new"
    monkeypatch.setenv("CI", "true")  # under CI a missing engine fails, as in the tests
    assert _verdicts(rows, status)[("pair-damped", "yade", "normal_restitution")]["verdict"] == "FAIL"
    only = _verdicts(_pairs(0.0, ("liggghts",)), engines=["liggghts"])
    assert only[("pair-damped", "yade", "normal_restitution")]["verdict"] == "skipped"


def test_committed_baseline_is_well_formed():
    data = read_baseline(DEFAULT_BASELINE)
    assert data["suite"] == "regress-smoke" and data["machine"]["cpu"]
    assert {"liggghts", "lammps", "yade", "kratos"} <= set(data["engines"])  # every periodic engine is checked
    keys = {(m["scenario"], m["metric"]) for m in data["metrics"]}
    assert ("pair-damped", "normal_restitution") in keys and ("pair-elastic", "max_normal_force") in keys


# ----------------------------------------------------------------------------- real engines
@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return tmp_path_factory.mktemp("regress-store")


@pytest.mark.liggghts
@pytest.mark.slow
def test_regress_passes_against_the_committed_baseline(liggghts, store, capsys):
    status = main(["regress", "--store", str(store), "--quiet"])
    out = capsys.readouterr().out
    assert status == 0, out
    assert "FAIL" not in out and re.search(r"\d+ pass", out)


@pytest.mark.liggghts
@pytest.mark.slow
def test_regress_fails_on_a_changed_restitution(liggghts, store, tmp_path, monkeypatch, capsys):
    text = library_path("pair-damped").read_text()
    assert tomllib.loads(text)["contact"]["damping"]["restitution"] == 0.9501
    (tmp_path / "pair-damped.toml").write_text(text.replace("restitution = 0.9501", "restitution = 0.9"))
    monkeypatch.setenv(SCENARIO_DIR_ENV, str(tmp_path))
    # a changed pair: the engine no longer reproduces the baseline, so its packing runs over four seeds
    status = main(["regress", "--store", str(store), "--quiet", "--engines", "liggghts"])
    out = capsys.readouterr().out
    assert status == 1
    fails = [line for line in out.splitlines() if line.startswith("FAIL")]
    assert any("pair-damped" in line and "normal_restitution" in line and "liggghts" in line for line in fails)
    assert all("pair-elastic" not in line for line in fails)  # the untouched scenes still pass
    assert "regression check against" in out and "FAILED" in out


@pytest.mark.liggghts
@pytest.mark.slow
def test_regress_fails_on_a_friction_change_that_moves_phi_by_half_a_percent(liggghts, store, tmp_path, monkeypatch,
                                                                             capsys):
    text = library_path("oedo-smoke-55kpa").read_text()
    assert "friction = 0.22" in text
    (tmp_path / "oedo-smoke-55kpa.toml").write_text(text.replace("friction = 0.22", "friction = 0.3"))
    monkeypatch.setenv(SCENARIO_DIR_ENV, str(tmp_path))
    status = main(["regress", "--store", str(store), "--quiet", "--engines", "liggghts"])
    out = capsys.readouterr().out
    assert status == 1, out
    assert re.search(r"liggghts\s+bit\s+packing: seed 1; its 8 pair metrics equal the baseline's bit for bit", out)
    [phi] = [line.split() for line in out.splitlines()
             if line.startswith("FAIL") and " liggghts " in line and " packing_fraction " in line]
    tier, baseline, now = phi[1], float(phi[5]), float(phi[6])
    assert tier == "bit" and 0.003 < baseline - now < 0.007  # measured: 0.6044 -> 0.5997
    assert (baseline - now) / baseline < 0.015  # what the former same-version tier (1.5 %) let pass


@pytest.mark.liggghts
@pytest.mark.slow
def test_regress_compares_a_mean_over_seeds_where_the_pairs_do_not_reproduce(liggghts, store, tmp_path, capsys):
    import json

    import numpy as np

    data = json.loads(DEFAULT_BASELINE.read_text())
    for m in data["metrics"]:  # another machine's round-off on the pairs: one ulp
        if m["engine"] == "liggghts" and m["scenario"].startswith("pair-"):
            m["value"] = float(np.nextafter(m["value"], np.inf))
    (tmp_path / "baseline.json").write_text(json.dumps(data))
    status = main(["regress", "--store", str(store), "--quiet", "--engines", "liggghts",
                   "--baseline", str(tmp_path / "baseline.json")])
    out = capsys.readouterr().out
    assert status == 0, out
    assert re.search(r"liggghts\s+ensemble\s+packing: mean of seeds 1-4; its pair metrics differ", out)
    rows = [line for line in out.splitlines() if " liggghts " in line and line.startswith("pass")]
    assert any("deterministic" in r and "pair-elastic" in r for r in rows)
    assert any("ensemble" in r and "(mean of seeds 1-4)" in r and "packing_fraction" in r for r in rows)


def test_the_regress_report_renders_the_comparison(tmp_path):
    """The registered study's report (reports/regress.py) of a comparison: its first screen counts the
    FAIL, its results.json is strict JSON (the NaN of an undefined metric is null)."""
    from runs_helpers import strict_json

    from demxval.reports.regress import RegressResult, write_regress_report
    from demxval.studies.regress import reproducibility, tier_rows

    rows = _pairs(rel=1e-3) + [_row(PACK.format(k), "lammps", "packing_fraction", v) for k, v in PHI.items()]
    table = compare(BASE, rows, {}, VERSIONS)
    result = RegressResult(tuple(table), tuple(tier_rows(reproducibility(BASE, rows, VERSIONS))), "base.json",
                           ("liggghts", "yade", "lammps"))
    page = write_regress_report(result, tmp_path).read_text()
    data = strict_json(tmp_path / "results.json")
    assert "base.json" in page and "FAIL" in page
    fails = [r for r in data["first_screen"] if r["verdict"] == "FAIL"]
    assert {(r["engine"], r["metric"]) for r in fails} >= {("liggghts", "normal_restitution")}
    assert any(r["value"] is None for r in data["metrics"])  # coordination_nonrattler: undefined now


@pytest.mark.liggghts
@pytest.mark.slow
def test_regress_is_a_registered_study(liggghts, store):
    """``demxval report --suite regress``: the same comparison as the verb, as a report."""
    from runs_helpers import strict_json

    from demxval.studies import run_study, study_names

    assert "regress" in study_names()
    done = run_study("regress", store.parent / "regress-report", store, engines=["liggghts"], quiet=True)
    data = strict_json(done.path.with_name("results.json"))
    mine = [r for r in data["metrics"] if r["engine"] == "liggghts"]
    assert mine and {r["verdict"] for r in mine} == {"pass"} and not done.failures
    assert {r["verdict"] for r in data["metrics"] if r["engine"] != "liggghts"} == {"skipped"}
