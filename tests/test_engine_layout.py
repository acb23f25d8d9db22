"""One engine = one folder: every adapter declares what the harness needs to know of its engine, and
no code outside adapters/ names an engine (it asks the registry and the adapters instead)."""

from __future__ import annotations

import io
import tokenize
from pathlib import Path

import pytest

from demxval.adapters import ENGINES, PREFERENCE, REFERENCE, by_preference, get_adapter, supporting
from demxval.adapters.base import EngineCost
from demxval.cost import shipped_figures
from demxval.reports.plots import style
from demxval.runner import parallel_job, run_cores

ROOT = Path(__file__).resolve().parents[1]
#: the layers above the adapters: their code may name no engine
LAYERS = ("demxval", "reports", "metrics", "scenarios")


@pytest.mark.parametrize("engine", ENGINES)
def test_every_adapter_declares_parallelism_cost_style_and_install_hint(engine):
    a = get_adapter(engine)
    assert a.parallelism in ("mpi", "openmp", None)
    assert isinstance(a.cost, EngineCost) and a.cost.startup > 0 and a.cost.rate > 0
    assert set(a.plot_style) >= {"color", "marker"}
    assert isinstance(a.install_hint, str) and a.install_hint.strip()
    # each engine in its own package: adapters/<engine>/ with its mappings beside the adapter
    assert type(a).__module__ == f"demxval.adapters.{engine}.adapter"
    assert (ROOT / "adapters" / engine / "mapping.py").is_file()


def test_the_harness_reads_what_the_adapters_declare():
    assert shipped_figures() == {e: get_adapter(e).cost for e in ENGINES}
    styles = {e: style(e) for e in ENGINES}
    assert all(styles[e] == get_adapter(e).plot_style for e in ENGINES)
    assert len({(s["color"], s["marker"]) for s in styles.values()}) == len(ENGINES)  # told apart in a plot
    assert style("no-such-engine") == {"color": "k", "marker": "x"}
    for e in ENGINES:
        par = get_adapter(e).parallelism
        assert run_cores(e, 4) == (4 if par else 1)


def test_an_mpi_engine_runs_under_mpirun_and_an_openmp_one_gets_its_threads():
    from demxval.adapters.base import Job

    for e in ENGINES:
        job = parallel_job(Job(e, {}, ("{engine}", "in")), e, 2)
        par = get_adapter(e).parallelism
        assert (job.argv[0] != "{engine}") == (par == "mpi")
        assert job.env["OMP_NUM_THREADS"] == ("2" if par else "1")


def test_supporting_and_preference_come_from_the_capabilities():
    assert supporting("periodic") == [e for e in ENGINES if get_adapter(e).supports("periodic")]
    assert all(get_adapter(e).support("hertz_mindlin").level == "exact"
               for e in supporting("hertz_mindlin", exact=True))
    assert supporting("periodic", ["no-such-engine"]) == []
    assert by_preference(reversed(ENGINES))[: len(PREFERENCE)] == [e for e in PREFERENCE if e in ENGINES]
    assert REFERENCE == PREFERENCE[0]


def _named_engines(path: Path, root: Path = ROOT) -> list[str]:
    """Engine names used in ``path``'s code: identifiers and whole string literals (comments and
    prose in docstrings may name engines; code must ask the registry)."""
    found = []
    for tok in tokenize.generate_tokens(io.StringIO(path.read_text()).readline):
        text = tok.string.lower()
        if tok.type == tokenize.NAME and text in ENGINES:
            found.append(f"{path.relative_to(root)}:{tok.start[0]}: name {tok.string}")
        elif tok.type == tokenize.STRING and text.strip("'\"rbfu") in ENGINES:
            found.append(f"{path.relative_to(root)}:{tok.start[0]}: string {tok.string}")
    return found


def test_no_code_outside_the_adapters_names_an_engine():
    found = [hit for layer in LAYERS for path in sorted((ROOT / layer).rglob("*.py")) for hit in _named_engines(path)]
    assert not found, "ask demxval.adapters (supporting, REFERENCE, get_adapter(...).<attribute>) instead:\n" + "\n".join(found)


def test_the_layout_check_finds_a_planted_engine_name(tmp_path):
    planted = tmp_path / "planted.py"
    planted.write_text('"""A docstring may say LAMMPS."""\nENGINES = ("lammps",)  # so may a comment: yade\nyade = 1\n')
    assert _named_engines(planted, tmp_path) == ['planted.py:2: string "lammps"', "planted.py:3: name yade"]
