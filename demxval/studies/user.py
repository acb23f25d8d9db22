"""The user study: your own scenario files (files, folders, globs; families expanded), every scene on
every engine, into the same report as the library's pair scenes (``demxval run``).

Nothing here knows a library scene: a file of the library and a file of yours take the same path
(:func:`scenes` loads them, :func:`user_matrix` crosses them with the engines, the run matrix runs
what each engine supports and says why it will not run the rest, and
the pair report renders the same typed result as the pairs study's, :class:`demxval.reports.pairs.PairsResult`,
reading everything from the outcomes).
"""

from __future__ import annotations

from pathlib import Path

from ..matrix import Cell
from ..scenarios import Scenario, ScenarioError, load_scenarios, scenario_files
from . import Study
from .pairs import result, write


def scenes(inputs: list) -> list[Scenario]:
    """Every scene of the inputs (Scenario objects as they are; files loaded, families expanded), each file
    validated before any engine starts: one ``ScenarioError`` naming every bad file and field."""
    out, problems = [], []
    paths = [x for x in inputs if not isinstance(x, Scenario)]
    files = scenario_files([str(x) for x in paths]) if paths else []
    for x in inputs:
        if isinstance(x, Scenario):
            out.append(x)
    for f in files:
        try:
            out += load_scenarios(f)
        except ScenarioError as err:
            problems += [f"{err.source}: {p}" for p in err.problems]
    if problems:
        raise ScenarioError("demxval run", problems)
    return list({sc.content_hash(): sc for sc in out}.values())  # a scene given twice runs once


def user_matrix(scenarios: list[Scenario], engines: list[str]) -> list[Cell]:
    """Every scene on every engine (an engine that cannot run one says why, in its outcome)."""
    return [Cell(sc, e) for sc in scenarios for e in engines]


#: the page's title of the report of your scenes
TITLE = "demxval: your scenes on every engine"


def run(engines: list[str], run_cells, store: Path, inputs: list):
    """The inputs' scenes, run, as the pair report's typed result (:func:`demxval.studies.pairs.result`)."""
    return result(run_cells(user_matrix(scenes(inputs), engines)), engines, TITLE)


STUDY = Study("user", run, write, "your own scenario files (demxval run FILE|DIR|GLOB ...)", takes_inputs=True)
