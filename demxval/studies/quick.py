"""The default study, the first look: pairs, packings-smoke, stability-smoke, invariance-smoke (whose
base runs are the first two parts' own), then resonance-quick (the smoke packing's broadband response,
from the packings-smoke part's own packing), each reported in its sub-folder, ``report.html`` their
index."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from . import Study, get_study

#: the parts of the first look, each a study of its own
QUICK_PARTS = ("pairs", "packings-smoke", "stability-smoke", "invariance-smoke", "resonance-quick")


@dataclass(frozen=True)
class QuickResult:
    """What the first look hands its writer: each part's own typed result, in :data:`QUICK_PARTS` order.

    Defined here, not in ``reports/``: its writer is the parts' own writers (a study's, each rendering
    its part's result), then :func:`demxval.reports.index.write_index`, which needs only each part's page.

    Attributes
    ----------
    parts : tuple of (str, object)
        (part's study name, the result its ``run`` returned).
    engines : tuple of str
        The engines asked for.
    """

    parts: tuple[tuple[str, object], ...]
    engines: tuple[str, ...]


def run(engines: list[str], run_cells, store: Path) -> QuickResult:
    """Every part's result, part by part."""
    return QuickResult(tuple((part, get_study(part).run(engines, run_cells, store)) for part in QUICK_PARTS),
                       tuple(engines))


def write(result: QuickResult, engines: list[str], out: Path) -> Path:
    """Each part's report in ``out/<part>/`` and the index (:func:`demxval.reports.index.write_index`)."""
    from ..reports.index import write_index

    return write_index([(part, get_study(part).write(typed, list(result.engines), Path(out) / part))
                        for part, typed in result.parts], out)


STUDY = Study("quick", run, write, "the first look: pairs + packings-smoke + stability-smoke + invariance-smoke + resonance-quick")
