"""Layer rules as a test: no import cycle, and no import against the direction of flow.

Every import of the package counts (module level and inside functions, ``TYPE_CHECKING`` blocks too:
an import placed in a function to dodge a cycle is still the cycle). Modules are found as the
installed package lays them out (pyproject.toml's ``package-dir``: the folder ``reports/`` is
``demxval.reports``), relative imports are resolved, and ``from pkg import name`` counts as an import
of the module ``pkg.name`` where there is one, else of ``pkg``.

The layers, from the bottom (:data:`LAYERS`: each module's layer, :data:`ALLOWED`: what a layer may
import besides itself)::

    vocabulary   demxval.status, demxval.machine    run statuses, the machine; import nothing of demxval
    scenarios    demxval.scenarios.*                the spec
    results      demxval.adapters.results           the standard tables every engine's reader returns
    adapters     demxval.adapters.*                 one engine each: translate, run, read
    metrics      demxval.metrics.*                  pure functions of (scenario, results); verdicts
    cache        demxval.derived                    derived values kept in the store (a leaf)
    execution    runner, matrix, store, backends,   run a matrix: knows no study and no report
                 worker, progress, cost, translate,
                 capabilities
    reports      demxval.reports.*                  render a study's result; may read adapters' declarations,
                                                    never run, discover or translate
    studies      demxval.studies.*                  build a matrix, measure, hand a report one result
    cli          demxval (package), cli, runs_cli, regress_cli, api
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: module (or package prefix, ending in ".") -> layer; the longest match wins
LAYERS = {
    "demxval.status": "vocabulary",
    "demxval.machine": "vocabulary",
    "demxval.scenarios.": "scenarios",
    "demxval.scenarios": "scenarios",
    "demxval.adapters.results": "results",
    "demxval.adapters.": "adapters",
    "demxval.adapters": "adapters",
    "demxval.metrics.": "metrics",
    "demxval.metrics": "metrics",
    "demxval.derived": "cache",
    **{f"demxval.{m}": "execution" for m in ("runner", "matrix", "store", "backends", "worker", "progress",
                                             "cost", "translate", "capabilities")},
    "demxval.reports.": "reports",
    "demxval.reports": "reports",
    "demxval.studies.": "studies",
    "demxval.studies": "studies",
    "demxval": "cli",
    "demxval.cli": "cli",
    "demxval.runs_cli": "cli",
    "demxval.regress_cli": "cli",
    "demxval.api": "cli",
}

#: layer -> the layers it may import (besides its own)
ALLOWED = {
    "vocabulary": set(),
    "scenarios": {"vocabulary"},
    "results": {"vocabulary", "scenarios"},
    "adapters": {"vocabulary", "scenarios", "results"},
    # metrics know of no engine, only of the results every engine's reader returns
    "metrics": {"vocabulary", "scenarios", "results"},
    "cache": {"vocabulary"},
    "execution": {"vocabulary", "scenarios", "results", "adapters", "metrics", "cache"},
    # a report renders: it may cache a figure and read what an adapter *declares* (its plot style, which
    # features it supports exactly), never run, discover or translate (test_reports_run_no_engine)
    "reports": {"vocabulary", "scenarios", "results", "adapters", "metrics", "cache"},
    "studies": {"vocabulary", "scenarios", "results", "adapters", "metrics", "cache", "execution", "reports"},
    "cli": {"vocabulary", "scenarios", "results", "adapters", "metrics", "cache", "execution", "reports",
            "studies"},
}

#: cycles another branch removes, to be dropped when it lands (sorted module names of the cycle);
#: :func:`test_known_exceptions_still_exist` fails once one is gone, so none outlives its fix
KNOWN_CYCLES: set[tuple[str, ...]] = set()
#: imports against the layers another branch removes
KNOWN_AGAINST: set[str] = set()


def modules(root: Path = ROOT) -> dict[str, Path]:
    """Every module of the package: dotted name -> source file, as pyproject.toml's package-dir maps them."""
    setup = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    folders, out = setup["package-dir"], {}
    for package in setup["packages"]:
        parts = package.split(".")
        n = next(n for n in range(len(parts), 0, -1) if ".".join(parts[:n]) in folders)
        folder = root / folders[".".join(parts[:n])] / Path(*parts[n:])
        for path in sorted(folder.glob("*.py")):
            out[package if path.stem == "__init__" else f"{package}.{path.stem}"] = path
    return out


def imports_of(name: str, path: Path, known) -> set[str]:
    """The package's modules that module ``name`` (source ``path``) imports, anywhere in its body."""
    package = name if path.stem == "__init__" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([node.module] if node.module else []))
            subs = [f"{base}.{a.name}" for a in node.names]
            found |= {s for s in subs if s in known}
            if any(s not in known for s in subs):
                found.add(base)
    # "import demxval.a.b" imports demxval.a.b (its parents' __init__ run first, but import nothing from it)
    return {m for m in found if m in known and m != name}


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """module -> the package's modules it imports."""
    mods = modules(root)
    return {name: imports_of(name, path, mods) for name, path in mods.items()}


def layer_of(module: str) -> str:
    """The layer of a module (:data:`LAYERS`, longest match); KeyError for a module not placed."""
    if module in LAYERS:
        return LAYERS[module]
    for prefix in sorted((p for p in LAYERS if p.endswith(".")), key=len, reverse=True):
        if module.startswith(prefix):
            return LAYERS[prefix]
    raise KeyError(f"{module} is in no layer: add it to LAYERS in tests/test_layers.py")


def cycles(graph: dict[str, set[str]]) -> list[tuple[str, ...]]:
    """The strongly connected components of more than one module (Tarjan), each as sorted names."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(tuple(sorted(comp)))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def against_layers(graph: dict[str, set[str]]) -> list[str]:
    """Each import against :data:`ALLOWED`, as "importer (layer) -> imported (layer)"."""
    bad = []
    for a, targets in sorted(graph.items()):
        for b in sorted(targets):
            la, lb = layer_of(a), layer_of(b)
            if la != lb and lb not in ALLOWED[la]:
                bad.append(f"{a} ({la}) -> {b} ({lb})")
    return bad


def test_every_module_has_a_layer():
    graph = import_graph()
    assert len(graph) > 80 and "demxval.reports.summary" in graph and "demxval.scenarios.model" in graph
    for m in graph:
        layer_of(m)


def test_no_import_cycle():
    found = [c for c in cycles(import_graph()) if c not in KNOWN_CYCLES]
    assert not found, "import cycles (imports inside functions count):\n" + "\n".join(" <-> ".join(c) for c in found)


def test_no_import_against_the_layers():
    bad = [b for b in against_layers(import_graph()) if b not in KNOWN_AGAINST]
    assert not bad, "imports against the direction of flow:\n" + "\n".join(bad)


def test_known_exceptions_still_exist():
    """A known exception is dropped once it is gone (so none outlives the branch that fixes it)."""
    graph = import_graph()
    assert KNOWN_CYCLES <= set(cycles(graph)), "a known cycle is gone: drop it from KNOWN_CYCLES"
    assert KNOWN_AGAINST <= set(against_layers(graph)), "a known import is gone: drop it from KNOWN_AGAINST"


# ----------------------------------------------------------------------------- the test of the test
def test_finds_a_planted_cycle_and_a_planted_bad_import():
    graph = {"demxval.scenarios.model": {"demxval.scenarios.checks"},
             "demxval.scenarios.checks": {"demxval.scenarios.layers"},
             "demxval.scenarios.layers": {"demxval.scenarios.model"},
             "demxval.runner": {"demxval.reports.summary", "demxval.adapters.base"},
             "demxval.reports.summary": {"demxval.metrics.verdict"},
             "demxval.metrics.verdict": set(),
             "demxval.adapters.base": {"demxval.scenarios.model"}}
    assert cycles(graph) == [("demxval.scenarios.checks", "demxval.scenarios.layers", "demxval.scenarios.model")]
    assert against_layers(graph) == ["demxval.runner (execution) -> demxval.reports.summary (reports)"]
    graph["demxval.metrics.verdict"] = {"demxval.adapters.base"}  # metrics asking an engine
    assert "demxval.metrics.verdict (metrics) -> demxval.adapters.base (adapters)" in against_layers(graph)


def test_reads_imports_inside_functions_and_relative_ones(tmp_path):
    (tmp_path / "pyproject.toml").write_text(
        '[tool.setuptools]\npackage-dir = {"demxval" = "demxval", "demxval.reports" = "reports"}\n'
        'packages = ["demxval", "demxval.reports", "demxval.studies"]\n')
    for folder in ("demxval", "demxval/studies", "reports"):
        (tmp_path / folder).mkdir(parents=True)
        (tmp_path / folder / "__init__.py").write_text("")
    (tmp_path / "demxval/studies/packings.py").write_text("from ..reports import packings\n")
    (tmp_path / "reports/packings.py").write_text(
        "import math\n\ndef write():\n    from ..studies.packings import STRESSES\n    from .. import runner\n")
    (tmp_path / "demxval/runner.py").write_text("import json\n")
    (tmp_path / "demxval/matrix.py").write_text("from demxval.reports.packings import write\n")
    graph = import_graph(tmp_path)
    assert graph["demxval.reports.packings"] == {"demxval.studies.packings", "demxval.runner"}
    assert graph["demxval.matrix"] == {"demxval.reports.packings"}
    assert cycles(graph) == [("demxval.reports.packings", "demxval.studies.packings")]
    assert set(against_layers(graph)) == {
        "demxval.reports.packings (reports) -> demxval.runner (execution)",
        "demxval.reports.packings (reports) -> demxval.studies.packings (studies)",
        "demxval.matrix (execution) -> demxval.reports.packings (reports)"}


@pytest.mark.parametrize("module,layer", [("demxval.adapters.results", "results"), ("demxval.adapters.yade", "adapters"),
                                          ("demxval", "cli"), ("demxval.metrics.theory.hertz", "metrics")])
def test_layer_table(module, layer):
    assert layer_of(module) == layer


#: what only the execution layer and studies may do with an engine: a report that calls one of these
#: runs, discovers or translates (reading ``get_adapter(e).plot_style`` or ``.support(f)`` is declaration)
ENGINE_ACTIONS = ("discover", "execute", "translate", "write_inputs", "read_results", "run_cells", "run_matrix")


def engine_actions(root: Path = ROOT) -> list[str]:
    """Calls of :data:`ENGINE_ACTIONS` in the modules of the reports layer, as "module:line name"."""
    out = []
    for name, path in modules(root).items():
        if layer_of(name) != "reports":
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Call):
                f = node.func
                called = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
                if called in ENGINE_ACTIONS:
                    out.append(f"{name}:{node.lineno} {called}")
    return out


def test_reports_run_no_engine():
    assert engine_actions() == []


def test_finds_a_planted_engine_call_in_a_report(tmp_path):
    (tmp_path / "pyproject.toml").write_text((ROOT / "pyproject.toml").read_text())
    for folder in ("demxval", "adapters", "scenarios", "metrics", "reports"):
        (tmp_path / folder).mkdir()
    (tmp_path / "reports" / "__init__.py").write_text("")
    (tmp_path / "reports" / "bad.py").write_text("from ..adapters import get_adapter\n"
                                                "def f():\n    return get_adapter('x').discover()\n")
    assert engine_actions(tmp_path) == ["demxval.reports.bad:3 discover"]
