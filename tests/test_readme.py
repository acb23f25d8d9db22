"""The README says what the registries hold: its suite list is every registered study that
`demxval report` runs, its engine table every registered engine (so neither drifts by hand)."""

from __future__ import annotations

import re
from pathlib import Path

from demxval.adapters import ENGINES
from demxval.studies import get_study, study_names

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def test_the_readme_lists_every_suite_of_demxval_report():
    listed = re.search(r"demxval report \[--suite ([a-z0-9|-]+)\]", README)
    assert listed, "README: the `demxval report [--suite a|b|...]` line is missing"
    report_suites = [n for n in study_names() if not get_study(n).takes_inputs]
    assert sorted(listed.group(1).split("|")) == sorted(report_suites), \
        "README's --suite list differs from demxval.studies.REGISTRY: write it as " + "|".join(report_suites)


def test_the_readme_engine_table_has_every_engine():
    table = README.split("## Engines", 1)[1]
    missing = [e for e in ENGINES if e.lower() not in table.lower()]
    assert not missing, f"README's engine table lacks {missing}"
