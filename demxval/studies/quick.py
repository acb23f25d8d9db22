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
    #: (part, engine, why) of each engine left out of a part (its adapter's ``first_look``)
    left_out: tuple[tuple[str, str, str], ...] = ()


def part_engines(part: str, engines: list[str]) -> tuple[list[str], list[tuple[str, str, str]]]:
    """The engines that run ``part`` of the first look, and (part, engine, why) of those left out: an adapter
    whose ``first_look`` names the parts it runs (an engine too slow for the rest)."""
    from ..adapters import get_adapter

    keep, out = [], []
    for e in engines:
        a = get_adapter(e)
        if a.first_look is None or part in a.first_look:
            keep.append(e)
        else:
            out.append((part, e, a.first_look_reason))
    return keep, out


def run(engines: list[str], run_cells, store: Path) -> QuickResult:
    """Every part's result, part by part, each on the engines that run it in a first look."""
    parts, left_out = [], []
    for part in QUICK_PARTS:
        on, out = part_engines(part, engines)
        parts.append((part, get_study(part).run(on, run_cells, store)))
        left_out += out
    return QuickResult(tuple(parts), tuple(engines), tuple(left_out))


def write(result: QuickResult, engines: list[str], out: Path) -> Path:
    """Each part's report in ``out/<part>/`` and the index (:func:`demxval.reports.index.write_index`)."""
    from ..reports.index import write_index

    return write_index([(part, get_study(part).write(typed, part_engines(part, list(result.engines))[0],
                                                     Path(out) / part))
                        for part, typed in result.parts], out, result.left_out)


STUDY = Study("quick", run, write, "the first look: pairs + packings-smoke + stability-smoke + invariance-smoke + resonance-quick")
