"""``demxval regress``: the comparison rules on hand-made rows, then the real suite against the committed
baseline (passes) and against a deliberately changed scenario (fails, with a table)."""

from __future__ import annotations

import math
import re
import tomllib

import pytest

from demxval.cli import main
from demxval.studies.regress import DEFAULT_BASELINE, SCENARIO_DIR_ENV, compare, format_table, make_baseline, read_baseline
from demxval.reports.tolerances import PACKING_FRACTION_ENGINES, REGRESS_DETERMINISTIC, RESTITUTION
from demxval.scenarios import library_path


def _row(scene, engine, metric, value):
    return {"scenario": scene, "engine": engine, "metric": metric, "value": value, "unit": "1"}


BASE = make_baseline("regress-smoke", [_row("pair-damped", "liggghts", "normal_restitution", 0.95),
                                       _row("pair-damped", "yade", "normal_restitution", 0.95),
                                       _row("oedo", "lammps", "packing_fraction", 0.60),
                                       _row("oedo", "lammps", "coordination_nonrattler", math.nan)],
                     {"liggghts": "3.8.0", "yade": "2023.02a", "lammps": "20220106"})


def _verdicts(rows, status=None, versions=None):
    status = status or {}
    versions = versions or {"liggghts": "3.8.0", "yade": "2023.02a", "lammps": "20220106"}
    table = compare(BASE, rows, status, versions)
    return {(r["scenario"], r["engine"], r["metric"]): r for r in table}


def test_tight_tier_catches_a_tiny_change_and_collects_every_failure():
    rows = [_row("pair-damped", "liggghts", "normal_restitution", 0.95 * (1 + 1e-7)),
            _row("pair-damped", "yade", "normal_restitution", 0.95 * (1 + 1e-12)),
            _row("oedo", "lammps", "packing_fraction", 0.62), _row("oedo", "lammps", "coordination_nonrattler", math.nan)]
    v = _verdicts(rows)
    assert v[("pair-damped", "liggghts", "normal_restitution")]["verdict"] == "FAIL"
    assert v[("pair-damped", "liggghts", "normal_restitution")]["tolerance"] == REGRESS_DETERMINISTIC.rel
    assert v[("pair-damped", "yade", "normal_restitution")]["verdict"] == "pass"
    assert v[("oedo", "lammps", "packing_fraction")]["verdict"] == "FAIL"  # 3.3 % > the seed spread bound
    assert v[("oedo", "lammps", "coordination_nonrattler")]["verdict"] == "pass"  # undefined in both
    text = format_table(list(v.values()))
    assert text.splitlines()[2].startswith("FAIL") and "2 FAIL" in text.splitlines()[-1]


def test_loose_tier_for_another_engine_version():
    rows = [_row("pair-damped", "liggghts", "normal_restitution", 0.95 * (1 + 1e-3)),
            _row("oedo", "lammps", "packing_fraction", 0.605)]
    v = _verdicts(rows, versions={"liggghts": "3.9.0", "yade": "2023.02a", "lammps": "20230802"})
    r = v[("pair-damped", "liggghts", "normal_restitution")]
    assert (r["tier"], r["tolerance"], r["verdict"]) == ("loose", RESTITUTION.rel, "pass")
    assert "3.9.0 vs baseline 3.8.0" in r["note"]
    p = v[("oedo", "lammps", "packing_fraction")]
    assert (p["tolerance"], p["verdict"]) == (PACKING_FRACTION_ENGINES.rel, "pass")
    assert p["difference"] == pytest.approx(0.005)  # absolute, not relative


def test_missing_skipped_and_new_metrics(monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    rows = [_row("pair-elastic", "liggghts", "max_overlap", 1e-7)]
    status = {("pair-damped", "liggghts"): "failed", ("pair-damped", "yade"): "not installed",
              ("oedo", "lammps"): "unsupported"}
    v = _verdicts(rows, status)
    assert v[("pair-damped", "liggghts", "normal_restitution")]["verdict"] == "FAIL"
    assert "failed" in v[("pair-damped", "liggghts", "normal_restitution")]["note"]
    assert v[("pair-damped", "yade", "normal_restitution")]["verdict"] == "skipped"
    assert v[("oedo", "lammps", "packing_fraction")]["verdict"] == "FAIL"  # an engine that lost a feature
    assert v[("pair-elastic", "liggghts", "max_overlap")]["verdict"] == "new"
    monkeypatch.setenv("CI", "true")  # under CI a missing engine fails, as in the tests
    assert _verdicts(rows, status)[("pair-damped", "yade", "normal_restitution")]["verdict"] == "FAIL"


def test_committed_baseline_is_well_formed():
    data = read_baseline(DEFAULT_BASELINE)
    assert data["suite"] == "regress-smoke" and data["machine"]["cpu"]
    assert {"liggghts", "lammps", "yade"} <= set(data["engines"])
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
    status = main(["regress", "--store", str(store), "--quiet"])
    out = capsys.readouterr().out
    assert status == 1
    fails = [line for line in out.splitlines() if line.startswith("FAIL")]
    assert any("pair-damped" in line and "normal_restitution" in line and "liggghts" in line for line in fails)
    assert all("pair-elastic" not in line for line in fails)  # the untouched scenes still pass
    assert "regression check against" in out and "FAILED" in out
