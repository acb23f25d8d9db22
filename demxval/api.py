"""The Python API of ``demxval run``: load scenes, say what each engine will do, run them, read the report.

Everything here is the command line's own path (docs/api.md): :func:`load` is what ``demxval
validate`` reads, :func:`assess` what ``validate --engines`` prints, :func:`run` what ``demxval run``
does (the ``user`` study through :func:`demxval.studies.run_study`: the run store, a backend, the
report), and :class:`Report` the tables of the report it writes. The pieces underneath are
re-exported for scripts that need one step: a matrix (:func:`run_matrix`, :class:`Cell`), one run
(:func:`run_scenario`), one record against its theory (:func:`evaluate`, :func:`reference_for`,
:func:`measure_contact`, :func:`compare`), a report from outcomes (:func:`write_pair_report`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from .adapters import ENGINES, get_adapter
from .adapters.base import Assessment
from .matrix import Cell, run_matrix
from .metrics.contact import compare, measure_contact, reference_for
from .metrics.evaluation import ContactEvaluation, evaluate
from .runner import Outcome, run_scenario
from .scenarios import Scenario, ScenarioError, load_scenarios
from .studies.pairs import write_pair_report

__all__ = ["load", "assess", "run", "Report", "read_report", "Scenario", "ScenarioError", "Outcome", "Cell",
           "run_matrix", "run_scenario", "evaluate", "ContactEvaluation", "reference_for", "measure_contact",
           "compare", "write_pair_report", "load_scenarios"]


def load(*inputs) -> list[Scenario]:
    """Every scene of scenario files, folders (their ``*.toml``), globs or library names; families expanded.

    Raises
    ------
    ScenarioError
        Naming every file, family member and field that is wrong, before anything runs.
    """
    from .studies.user import scenes

    return scenes(list(inputs))


def assess(scenario: Scenario, engines: list[str] | None = None) -> dict[str, Assessment]:
    """Per engine, from its declared capabilities and limits: what it lacks or refuses, what it
    approximates, what it notes (``Assessment.unsupported``, ``.approximated``, ``.notes``). Nothing runs."""
    return {e: get_adapter(e).assess(scenario) for e in engines or ENGINES}


@dataclass(frozen=True)
class Report:
    """A written report: its HTML page and its tables (as in ``results.json``)."""

    html: Path
    runs: pd.DataFrame
    metrics: pd.DataFrame
    agreement: pd.DataFrame
    references: pd.DataFrame

    def verdicts(self) -> pd.Series:
        """How many metric rows have each verdict (pass, FAIL, info, no reference, too coarse)."""
        return self.metrics["verdict"].value_counts() if not self.metrics.empty else pd.Series(dtype=int)


def read_report(html: str | Path) -> Report:
    """The tables of a report folder's ``results.json``, beside its ``report.html``."""
    html = Path(html)
    data = json.loads(html.with_name("results.json").read_text())
    return Report(html, *(pd.DataFrame(data.get(k, [])) for k in ("runs", "metrics", "agreement", "references")))


def run(*inputs, engines: list[str] | None = None, out: str | Path = "demxval-report",
        store: str | Path = "demxval-runs", timeout: float = 600.0, **options) -> Report:
    """``demxval run``: every scene of ``inputs`` on every engine that supports it, and the report.

    Parameters
    ----------
    *inputs
        Scenario files, folders, globs, library names, or :class:`Scenario` objects.
    engines : list of str, optional
        A subset of the engines (default: all; one that is not installed says so in its runs).
    out, store : path
        The report folder and the run store (complete runs there are reused, not rerun).
    timeout : float
        Per-run timeout [s].
    **options
        As the command line's execution options: ``backend`` ("serial", "pool", "dask"),
        ``scheduler``, ``workers``, ``cores_per_run``, ``max_cost``, ``yes``, ``quiet``, ``verbose``.

    Returns
    -------
    Report
    """
    from .studies import run_study

    scenes = load(*inputs)
    done = run_study("user", Path(out), Path(store), engines=engines, timeout=timeout, inputs=scenes, **options)
    return read_report(done.path)
