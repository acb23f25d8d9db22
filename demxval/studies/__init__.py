"""Studies: each builds its run matrix, hands it to the execution layer, and writes its report.

A study is one module plus one line of :data:`REGISTRY` (the way an engine is one adapter plus one
line of ``demxval.adapters.REGISTRY``). The execution layer (``demxval.matrix``, runner, store,
backends) knows no study; a study knows the execution layer only through the ``run_cells``
callable it is given, which runs a list of :class:`demxval.matrix.Cell` with the options of the
command line and returns one outcome per cell (a study may run several matrices, each built from
the last one's outcomes: packings, then the moduli of a shared packing).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from importlib import import_module
from pathlib import Path
from typing import Callable

#: study name -> "module:attribute" of its :class:`Study`; imported only when the study runs
REGISTRY = {
    "quick": "demxval.studies.quick:STUDY",
    "pairs": "demxval.studies.pairs:STUDY",
    "packings": "demxval.studies.packings:PACKINGS",
    "packings-smoke": "demxval.studies.packings:SMOKE",
    "packings-paper": "demxval.studies.packings:PAPER",
    "invariance": "demxval.studies.invariance:STUDY",
    "invariance-smoke": "demxval.studies.invariance:SMOKE",
}
#: `demxval report` without --suite: the first look
DEFAULT = "quick"


@dataclass(frozen=True)
class Study:
    """A named study.

    Attributes
    ----------
    name : str
    run : callable
        ``run(engines, run_cells, store) -> outcomes``; ``run_cells(cells)`` executes a matrix.
    write : callable
        ``write(outcomes, engines, out) -> Path`` of the report's HTML.
    description : str
        One line for ``--help`` and the index.
    """

    name: str
    run: Callable
    write: Callable
    description: str = ""


def study_names() -> list[str]:
    """Names of the registered studies."""
    return list(REGISTRY)


def get_study(name: str) -> Study:
    """The registered study called ``name``; ``ValueError`` naming the known ones otherwise."""
    try:
        module, attr = REGISTRY[name].split(":")
    except KeyError:
        raise ValueError(f"unknown suite {name!r}; known: {', '.join(REGISTRY)}") from None
    return getattr(import_module(module), attr)


@dataclass(frozen=True)
class StudyReport:
    """What :func:`run_study` did: the report's HTML and every outcome of every matrix the study ran."""

    path: Path
    outcomes: tuple = ()

    @property
    def failures(self) -> list:
        """Outcomes of runs that were attempted and failed (``Outcome.failed``), one per run key."""
        seen, out = set(), []
        for o in self.outcomes:
            if o.failed and (o.key or id(o)) not in seen:
                seen.add(o.key or id(o))
                out.append(o)
        return out


def run_study(name: str, out: Path, store: Path, engines: list[str] | None = None, timeout: float = 600.0,
              **options) -> StudyReport:
    """Run a registered study and write its report into ``out``.

    ``options`` go to :func:`demxval.matrix.run_matrix` (backend, scheduler, workers,
    cores_per_run, max_cost, yes, ask, quiet, verbose). The report is written whatever the runs
    did; :attr:`StudyReport.failures` says which failed.
    """
    from ..adapters import ENGINES
    from ..matrix import run_matrix
    from ..runner import discover

    study = get_study(name)
    engines = engines or list(ENGINES)
    unknown = [e for e in engines if e not in ENGINES]
    if unknown:
        raise SystemExit(f"unknown engine(s) {unknown}; known: {', '.join(ENGINES)}")
    for e in engines:
        info = discover(e)
        print(f"{e:9s} {info.version if info.available else info.missing}", file=sys.stderr)
    seen: list = []

    def run_cells(cells):
        outcomes = run_matrix(cells, store, timeout, **options)
        seen.extend(outcomes)
        return outcomes

    outcomes = study.run(engines, run_cells, Path(store))
    return StudyReport(study.write(outcomes, engines, out), tuple(seen))
