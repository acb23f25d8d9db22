"""The pairs study: the library's pair impacts at five timesteps on every engine, adapter variants
beside the harness's mapping, and the oblique sweep (``demxval report --suite pairs``).
"""

from __future__ import annotations

from pathlib import Path

from ..adapters import get_adapter
from ..matrix import Cell
from ..scenarios import load_scenario, scenarios_from_dict
from ..scenarios.transforms import at_fraction
from . import Study

#: timesteps of the convergence study, as fractions of the Hertz contact time
DT_FRACTIONS = (1 / 25, 1 / 50, 1 / 100, 1 / 200, 1 / 400)
#: the library's pair scenes the study runs (the report knows none of them: it reads the outcomes)
PAIR_SCENES = ("pair-elastic", "plane-elastic", "pair-bidisperse", "pair-damped", "pair-damped-clamped")
#: incidence angles [deg] of the oblique sweep on plane-oblique (gross sliding above ~56 deg)
OBLIQUE_ANGLES = (5.0, 15.0, 30.0, 45.0, 52.0, 60.0, 65.0, 70.0, 80.0)
OBLIQUE_SCENES = ("pair-spin",)
#: adapter variants shown beside the harness's mapping ("what the mapping is worth"), and the
#: scene each is run on (at T_c/50)
VARIANT_SCENES = {"native_damping": "pair-damped", "default_plane_geometry": "plane-elastic"}
OBLIQUE_DT_FRACTION = 1 / 100
#: the report's page title
TITLE = "demxval: pair-impact verification"


def oblique_family() -> list:
    """plane-oblique as a family over the incidence angle (the format's own expansion, as a user's file would)."""
    base = load_scenario("plane-oblique").model_dump(mode="json")
    family = {"vary": [{"parameter": "incidence_angle", "values": list(OBLIQUE_ANGLES)}]}
    return scenarios_from_dict({**base, "family": family}, "pairs study: plane-oblique over incidence_angle")


def oblique_cells(engines: list[str]) -> list[Cell]:
    """The oblique sweep of plane-oblique and the spinning pair, at OBLIQUE_DT_FRACTION."""
    scenes = [at_fraction(sc, OBLIQUE_DT_FRACTION) for sc in oblique_family()]
    scenes += [at_fraction(load_scenario(n), OBLIQUE_DT_FRACTION) for n in OBLIQUE_SCENES]
    return [Cell(sc, e) for sc in scenes for e in engines]


def pair_matrix(engines: list[str]) -> list[Cell]:
    """The pairs suite: every pair scene at every DT_FRACTIONS, native-damping variants, oblique."""
    cells = []
    for name in PAIR_SCENES:
        base = load_scenario(name)
        for f in DT_FRACTIONS:
            cells += [Cell(at_fraction(base, f), e) for e in engines]
        for variant, scene in VARIANT_SCENES.items():
            if scene == name:
                cells += [Cell(at_fraction(base, 1 / 50), e, variant) for e in engines if variant in _variants(e)]
    return cells + oblique_cells(engines)


def _variants(engine: str) -> dict:
    try:
        return get_adapter(engine).variants
    except ImportError:
        return {}



def engine_facts(engines: list[str]) -> dict:
    """What the pair report shows of the engines, gathered here (a report discovers nothing): each one's
    discovery (version, or why it is missing), and the adapters' declared capabilities and limits."""
    from ..capabilities import capability_rows, limit_rows  # declarations only: no engine is started
    from ..runner import discover_all

    return {"engine_infos": discover_all(engines), "capabilities": capability_rows(), "limits": tuple(limit_rows())}


def result(outcomes, engines: list[str], title: str = TITLE):
    """The one typed result the pair report renders (:class:`demxval.reports.pairs.PairsResult`): the
    outcomes, the engines asked for and their facts (:func:`engine_facts`), the page's title."""
    from ..reports.pairs import PairsResult

    return PairsResult(tuple(outcomes), tuple(engines), title, **engine_facts(engines))


def run(engines: list[str], run_cells, store: Path):
    """The pairs matrix, run, as the report's typed result (:func:`result`)."""
    return result(run_cells(pair_matrix(engines)), engines)


def write(pairs, engines: list[str], out: Path) -> Path:
    """The pair report of the study's result (:func:`demxval.reports.pairs.write_pair_report`)."""
    from ..reports.pairs import write_pair_report as render

    return render(pairs, out)


def write_pair_report(outcomes, engines: list[str], out: Path, title: str = TITLE) -> Path:
    """The pair report of any outcomes (the API's one step: :func:`result`, then :func:`write`)."""
    return write(result(outcomes, engines, title), engines, out)


STUDY = Study("pairs", run, write, "pair impacts at five timesteps, adapter variants, the oblique sweep")
