"""The default suite and its index page (no engine: the index reads the parts' results.json)."""

from __future__ import annotations

import json

from demxval.cli import DEFAULT_SUITE, build_parser
from demxval.reports.index import verdict_counts, write_index
from demxval.studies import study_names
from demxval.studies.quick import QUICK_PARTS


def test_default_suite_is_the_quick_look_with_packings():
    assert build_parser().parse_args(["report"]).suite == DEFAULT_SUITE == "quick"
    assert set(QUICK_PARTS) <= set(study_names()) and "packings-smoke" in QUICK_PARTS and "pairs" in QUICK_PARTS
    assert QUICK_PARTS[-1] == "invariance-smoke"  # last: its base runs are the pairs' and the smoke packing's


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
    assert "<td class='l'>yade</td><td class='l'>1 failed, 1 ok</td><td class='l'>2 pass</td>" in page
    assert "<td class='l'>pybullet</td><td class='l'></td><td class='l'>1 FAIL</td>" in page
    assert "<td class='l'>(all)</td><td class='l'></td><td class='l'>1 info</td>" in page
