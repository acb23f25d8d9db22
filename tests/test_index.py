"""The default suite and its index page (no engine: the index reads the parts' results.json)."""

from __future__ import annotations

import json

from demxval.cli import DEFAULT_SUITE, build_parser
from demxval.reports import summary
from demxval.reports.index import verdict_counts, write_index
from demxval.studies import study_names
from demxval.studies.quick import QUICK_PARTS


def test_default_suite_is_the_quick_look_with_packings():
    assert build_parser().parse_args(["report"]).suite == DEFAULT_SUITE == "quick"
    assert set(QUICK_PARTS) <= set(study_names()) and "packings-smoke" in QUICK_PARTS and "pairs" in QUICK_PARTS
    order = {p: i for i, p in enumerate(QUICK_PARTS)}
    # after the parts whose runs they reuse: invariance the pairs' and the smoke packing's, resonance-quick
    # the smoke packing and its moduli
    assert order["pairs"] < order["invariance-smoke"] and order["packings-smoke"] < order["invariance-smoke"]
    assert order["packings-smoke"] < order["resonance-quick"]


def _part(tmp_path, name, payload):
    d = tmp_path / name
    d.mkdir()
    (d / "results.json").write_text(json.dumps(payload))
    (d / "report.html").write_text("<html></html>")
    return name, d / "report.html"


def test_index_counts_every_verdict_column_and_links_each_part(tmp_path):
    pairs = _part(tmp_path, "pairs", {"runs": [{"engine": "yade", "status": "ok"}, {"engine": "yade", "status": "failed"}],
                                      "metrics": [{"engine": "yade", "verdict": "pass"},
                                                  {"engine": "pybullet", "verdict": "FAIL"},
                                                  {"engine": "yade", "verdict": "pass"}]})
    packs = _part(tmp_path, "packings", {"runs": [{"engine": "lammps", "status": "ok"}],
                                         "packing_summary": [{"engine": "lammps", "wall_stress_verdict": "pass"}],
                                         "references": [{"engine": "", "verdict": "info"}], "machine": {"cpu": "x"}})
    assert verdict_counts(pairs[1].with_name("results.json")) == {"yade": {"pass": 2}, "pybullet": {"FAIL": 1}}
    page = write_index([pairs, packs], tmp_path / "out").read_text()
    assert "href='../pairs/report.html'" in page and "href='../packings/report.html'" in page
    assert "<td class='l'>yade</td><td class='l'>1 failed, 1 ok</td><td class=''>2</td><td class=''>0</td>" in page
    assert "<td class='l'>pybullet</td><td class='l'></td><td class=''>0</td><td class=''>1</td>" in page
    assert "<td class='l'>(all)</td><td class='l'></td><td class=''>0</td><td class=''>0</td><td class='l'>1 info</td>" \
        in page and "FAILs come from" in page


def test_the_index_counts_a_part_from_its_first_screen_rows_and_says_where_fails_come_from(tmp_path):
    rows = [{"engine": "lammps", "group": "pair-damped", "metric": "normal_restitution", "verdict": "FAIL",
             "miss": 0.016, "tolerance": 5e-3, "reason": summary.reason_for("FAIL", variant="native_damping")},
            {"engine": "lammps", "group": "pair-damped", "metric": "max_overlap", "verdict": "pass"}]
    part = _part(tmp_path, "pairs", {"runs": [{"engine": "lammps", "status": "ok"}], summary.KEY: rows,
                                     "metrics": [{"engine": "lammps", "verdict": "pass"}] * 5})
    assert verdict_counts(part[1].with_name("results.json")) == {"lammps": {"pass": 1, "FAIL": 1}}
    page = write_index([part], tmp_path / "out").read_text()
    assert "<td class=''>1</td><td class=''>1</td><td class='l'></td><td class='l'>1 adapter variant native_damping</td>" \
        in page


def test_the_first_look_runs_a_slow_engine_where_its_adapter_says_and_the_index_says_why(tmp_path):
    """Kratos' adapter names the first look's parts it runs (pairs); every other engine runs them all; the index
    names the engine, the parts it was left out of and its adapter's reason."""
    from demxval.adapters import get_adapter
    from demxval.studies.quick import QUICK_PARTS, part_engines

    engines = ["liggghts", "lammps", "yade", "pybullet", "kratos"]
    assert part_engines("pairs", engines) == (engines, [])
    for part in QUICK_PARTS[1:]:
        on, out = part_engines(part, engines)
        assert on == engines[:4] and out == [(part, "kratos", get_adapter("kratos").first_look_reason)]
    left = [x for part in QUICK_PARTS for x in part_engines(part, engines)[1]]
    pairs = _part(tmp_path, "pairs", {"runs": [{"engine": "kratos", "status": "ok"}]})
    page = write_index([pairs], tmp_path / "out", left).read_text()
    assert "<b>kratos</b> is left out of packings-smoke, stability-smoke, invariance-smoke, resonance-quick" in page
