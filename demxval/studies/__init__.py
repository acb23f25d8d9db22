"""Studies: each builds its run matrix, hands it to the execution layer, and writes its report.

A study is one module plus one line of :data:`REGISTRY` (the way an engine is one adapter plus one
line of ``demxval.adapters.REGISTRY``). The execution layer (``demxval.matrix``, runner, store,
backends) knows no study; a study knows the execution layer only through the ``run_cells``
callable it is given, which runs a list of :class:`demxval.matrix.Cell` with the options of the
command line and returns one outcome per cell (a study may run several matrices, each built from
the last one's outcomes: packings, then the moduli of a shared packing); ``run_cells(cells,
timeout=s)`` gives those runs another per-run timeout than the command line's (a study's budget),
``run_cells(cells, expected=("blew up",))`` says a status is the result looked for, not a failure
(a stability map's probes beyond the critical timestep).
A study that takes inputs (``user``: the scenario files of ``demxval run``) is given them as a
fourth argument.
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
    "user": "demxval.studies.user:STUDY",
    "stability": "demxval.studies.stability:STUDY",
    "stability-smoke": "demxval.studies.stability:SMOKE_STUDY",
    "resonance": "demxval.studies.resonance:RESONANCE",
    "resonance-broadband": "demxval.studies.resonance:RESONANCE_BROADBAND",
    "resonance-quick": "demxval.studies.resonance:RESONANCE_QUICK",
    "resonance-ci": "demxval.studies.resonance:RESONANCE_CI",
    "resonance-paper": "demxval.studies.resonance:RESONANCE_PAPER",
    "resonance-paired": "demxval.studies.resonance:RESONANCE_PAIRED",
    "resonance-paired-smoke": "demxval.studies.resonance:RESONANCE_PAIRED_SMOKE",
    "resonance-paired-sweep-smoke": "demxval.studies.resonance:RESONANCE_PAIRED_SWEEP_SMOKE",
    "resonance-condition": "demxval.studies.resonance:RESONANCE_CONDITION",
    "resonance-condition-smoke": "demxval.studies.resonance:RESONANCE_CONDITION_SMOKE",
    "regress": "demxval.studies.regress:STUDY",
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
        ``run(engines, run_cells, store) -> result``, one frozen dataclass: the outcomes and the plan
        values the writer needs; ``run_cells(cells)`` executes a matrix (``run(engines, run_cells,
        store, inputs)`` for a study that takes inputs).
    write : callable
        ``write(result, engines, out) -> Path`` of the report's HTML: it renders ``result``, runs nothing.
    description : str
        One line for ``--help`` and the index.
    takes_inputs : bool
        The study runs what it is given (scenario files, scenes), not a fixed matrix.
    """

    name: str
    run: Callable
    write: Callable
    description: str = ""
    takes_inputs: bool = False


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
    #: (outcome, statuses the study expected of it) of every run: a study that probes a limit
    #: (stability maps) passes ``run_cells(cells, expected=("blew up",))``, since a blow-up is
    #: the result it looks for there
    outcomes: tuple = ()

    @property
    def failures(self) -> list:
        """Outcomes of runs that were attempted and failed (``Outcome.failed``) where the study did
        not expect that status, one per run key."""
        seen, out = set(), []
        for o, expected in self.outcomes:
            if o.failed and o.record.status not in expected and (o.key or id(o)) not in seen:
                seen.add(o.key or id(o))
                out.append(o)
        return out

    @property
    def failing_verdicts(self) -> list[dict]:
        """First-screen rows of the report (its results.json, ``reports.summary.KEY``) whose verdict counts
        as a failure for the exit status (:data:`demxval.metrics.verdict.EXIT_FAILURES`: a run that ended ok
        and measured nothing); [] for a report without them."""
        from ..metrics.verdict import EXIT_FAILURES
        from ..reports.index import first_screen_rows

        results = Path(self.path).with_name("results.json")
        if not results.is_file():
            return []
        rows = first_screen_rows(results)
        return rows[rows["verdict"].isin(EXIT_FAILURES)].to_dict("records")


def run_study(name: str, out: Path, store: Path, engines: list[str] | None = None, timeout: float = 600.0,
              inputs: list | None = None, **options) -> StudyReport:
    """Run a registered study and write its report into ``out``.

    ``inputs`` go to a study that takes them (``user``: scenario files, folders, globs or
    :class:`~demxval.scenarios.Scenario` objects); ``options`` go to
    :func:`demxval.matrix.run_matrix` (backend, scheduler, workers, cores_per_run, max_cost, yes,
    ask, quiet, verbose). The report is written whatever the runs did; :attr:`StudyReport.failures`
    says which failed.
    """
    from .. import derived
    from ..adapters import ENGINES
    from ..backends import SharedBackend
    from ..matrix import run_matrix
    from ..runner import discover_all

    study = get_study(name)
    if study.takes_inputs != (inputs is not None):
        raise ValueError(f"the study {name!r} {'needs inputs (demxval run FILE ...)' if study.takes_inputs else 'takes no inputs'}")
    engines = engines or list(ENGINES)
    unknown = [e for e in engines if e not in ENGINES]
    if unknown:
        raise SystemExit(f"unknown engine(s) {unknown}; known: {', '.join(ENGINES)}")
    for e, info in discover_all(engines).items():
        print(f"{e:9s} {info.version if info.available else info.missing}", file=sys.stderr)
    execution = {k: options.pop(k) for k in ("backend", "scheduler", "workers", "cores_per_run") if k in options}
    name = execution.pop("backend", "pool")
    seen: list = []
    # one backend for every matrix of the study, started when one first has runs to do; references,
    # measurements and figures computed once and kept in the store
    with SharedBackend(name, log_dir=Path(store) / ".logs", **execution) as backend, derived.use(store):
        def run_cells(cells, timeout: float | None = None, expected: tuple[str, ...] = ()):
            outcomes = run_matrix(cells, store, timeout or default_timeout, backend=backend, **options)
            seen.extend((o, expected) for o in outcomes)
            return outcomes

        default_timeout = timeout
        result = (study.run(engines, run_cells, Path(store), inputs) if study.takes_inputs
                  else study.run(engines, run_cells, Path(store)))
        return StudyReport(study.write(result, engines, out), tuple(seen))
