"""The default study, the first look: pairs, packings-smoke, stability-smoke, invariance-smoke (whose
base runs are the first two parts' own), then resonance-quick (the smoke packing's broadband response,
from the packings-smoke part's own packing), each reported in its sub-folder, ``report.html`` their
index."""

from __future__ import annotations

from pathlib import Path

from . import Study, get_study

#: the parts of the first look, each a study of its own
QUICK_PARTS = ("pairs", "packings-smoke", "stability-smoke", "invariance-smoke", "resonance-quick")


def run(engines: list[str], run_cells, store: Path) -> list[tuple[str, list]]:
    """Every part's outcomes, part by part."""
    return [(part, get_study(part).run(engines, run_cells, store)) for part in QUICK_PARTS]


def write(parts, engines: list[str], out: Path) -> Path:
    """Each part's report in ``out/<part>/`` and the index (:func:`demxval.reports.index.write_index`)."""
    from ..reports.index import write_index

    return write_index([(part, get_study(part).write(outcomes, engines, Path(out) / part))
                        for part, outcomes in parts], out)


STUDY = Study("quick", run, write, "the first look: pairs + packings-smoke + stability-smoke + invariance-smoke + resonance-quick")
