"""Derived values kept in the run store: content keys, computed once, read back, recomputed when
the code or the data changes; references once per physical scene; figures once per data; a run's
parsed results kept at commit and read back instead of re-parsing."""

from __future__ import annotations

import pickle

import numpy as np
import pandas as pd
import pytest
from runs_helpers import pair_cells

from demxval import derived
from demxval.adapters import get_adapter
from demxval.matrix import run_matrix
from demxval.metrics.contact import reference_for, reference_scene
from demxval.reports import html
from demxval.scenarios import load_scenario
from demxval.scenarios.transforms import at_angle, at_fraction
from demxval.store import RunStore


# ----------------------------------------------------------------------------- keys (no engine)
def test_content_key_is_of_the_data_not_of_the_objects():
    a = {"x": np.arange(5.0), "df": pd.DataFrame({"e": ["lammps", "yade"], "v": [1.0, np.nan]}), "n": 3}
    b = {"n": 3, "df": pd.DataFrame({"e": ["lammps", "yade"], "v": [1.0, np.nan]}), "x": np.arange(5.0)}
    assert derived.content_key(a) == derived.content_key(b)  # equal data, other objects, other order
    changed = [{**a, "x": np.arange(5.0) + 1e-15 * np.arange(5)},  # one ulp-sized change in an array
               {**a, "df": a["df"].rename(columns={"v": "w"})},  # a column name
               {**a, "df": a["df"].assign(v=[1.0, 2.0])},  # a value
               {**a, "n": 3.0},  # 3 and 3.0 are other data
               {**a, "n": "3"}]
    keys = {derived.content_key(c) for c in changed} | {derived.content_key(a)}
    assert len(keys) == len(changed) + 1


def test_a_value_is_computed_once_kept_in_the_store_and_read_back_by_another_process(tmp_path):
    calls = []

    def compute():
        calls.append(1)
        return {"value": np.linspace(0, 1, 3)}

    first = derived.Derived(tmp_path).get("k", "content", compute, derived.REFERENCE_CODE)
    again = derived.Derived(tmp_path).get("k", "content", compute, derived.REFERENCE_CODE)  # a new process
    assert len(calls) == 1 and np.array_equal(first["value"], again["value"])
    assert len(list((tmp_path / derived.DERIVED / "k").glob("*.pickle"))) == 1
    # other content, or other code computing it, is another value
    derived.Derived(tmp_path).get("k", "other content", compute, derived.REFERENCE_CODE)
    derived.Derived(tmp_path).get("k", "content", compute, derived.FIGURE_CODE)
    assert len(calls) == 3


def test_a_garbled_kept_value_is_recomputed(tmp_path):
    d = derived.Derived(tmp_path, memory=False)
    d.get("k", "c", lambda: 1, derived.REFERENCE_CODE)
    (path,) = (tmp_path / derived.DERIVED / "k").glob("*.pickle")
    path.write_bytes(b"not a pickle")
    assert d.get("k", "c", lambda: 2, derived.REFERENCE_CODE) == 2
    assert derived.Derived(tmp_path).get("k", "c", lambda: 3, derived.REFERENCE_CODE) == 2


def test_the_code_fingerprint_follows_the_sources_and_the_library_versions(tmp_path, monkeypatch):
    import sys
    import types

    pkg = tmp_path / "fakepkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("X = 1\n")
    module = types.ModuleType("demxval.fakepkg")
    module.__path__ = [str(pkg)]
    monkeypatch.setitem(sys.modules, "demxval.fakepkg", module)
    before = derived.code_fingerprint(("demxval.fakepkg", "numpy"))
    derived._FINGERPRINTS.clear()  # a new process after an edit
    (pkg / "__init__.py").write_text("X = 2\n")
    edited = derived.code_fingerprint(("demxval.fakepkg", "numpy"))
    derived._FINGERPRINTS.clear()  # ... and after an upgrade
    monkeypatch.setattr(np, "__version__", np.__version__ + ".post1")
    upgraded = derived.code_fingerprint(("demxval.fakepkg", "numpy"))
    derived._FINGERPRINTS.clear()
    assert len({before, edited, upgraded}) == 3


# ----------------------------------------------------------------------------- references
def test_a_reference_is_one_per_physical_scene_whatever_the_timestep():
    base = load_scenario("pair-damped")
    at = [at_fraction(base, f) for f in (1 / 25, 1 / 400)]
    assert at[0].content_hash() != at[1].content_hash()
    assert reference_scene(at[0]) == reference_scene(at[1]) == reference_scene(base)
    others = [base.with_changes(contact={**base.contact.model_dump(mode="json"), "friction": 0.3}),
              at_angle(load_scenario("plane-oblique"), 30.0), at_angle(load_scenario("plane-oblique"), 45.0)]
    assert len({reference_scene(s) for s in [base, *others]}) == 4


def test_a_kept_reference_is_the_computed_one(tmp_path):
    from demxval.reports.pairs import reference

    sc = load_scenario("plane-oblique")
    with derived.use(tmp_path):
        kept, why = reference(sc)
        assert kept is not None and not why
    with derived.use(tmp_path) as d:  # another report: read from the store
        again, _ = reference(at_fraction(sc, 1 / 50))
        assert d.stats == {"memory": 0, "stored": 1, "computed": 0}
    fresh = reference_for(sc)
    assert again.measurements == fresh.measurements == kept.measurements
    t = np.linspace(-1e-7, 1.2 * fresh.history.duration, 50)
    for a, b in zip(again.history.at(t), fresh.history.at(t), strict=True):
        np.testing.assert_array_equal(a, b)


# ----------------------------------------------------------------------------- figures
def test_a_figure_is_rendered_once_per_data(tmp_path):
    drawn = []

    @html.cached_figure
    def plot(df, label):
        plt = html.pyplot()
        drawn.append(label)
        fig, ax = plt.subplots(figsize=(2, 2))
        ax.plot(df["x"], df["y"])
        return fig

    df = pd.DataFrame({"x": [0.0, 1.0], "y": [1.0, 2.0], "reused": [False, False]})
    with derived.use(tmp_path):
        first = plot(df, "a")
    with derived.use(tmp_path):
        again = plot(df.assign(reused=True), "a")  # equal data in the next report (its runs reused)
        changed = plot(df.assign(y=[1.0, 3.0]), "a")
    assert isinstance(first, html.Png) and first.data.startswith(b"\x89PNG")
    assert again == first and changed != first and drawn == ["a", "a"]
    assert html.figure(again).startswith("<img src='data:image/png;base64,")


# ----------------------------------------------------------------------------- parsed results
@pytest.mark.liggghts
def test_a_runs_parsed_results_are_kept_at_commit_and_read_back_instead_of_parsing(liggghts, tmp_path):
    store = tmp_path / "store"
    cells = pair_cells(1)
    first = run_matrix(cells, store, 60, backend="serial", quiet=True)
    kept = list((store / derived.DERIVED / "results").glob("*.pickle"))
    assert len(kept) == len(cells) and all(o.ok for o in first)
    for o in first:
        fresh = get_adapter(o.engine).read_results(o.scenario, o.folder)
        stored = derived.stored_results(store, o.key)
        pd.testing.assert_frame_equal(stored.particles, fresh.particles)
        # what the harness adds when it reads a run (demxval.runner.validate), judged once at commit
        assert stored.meta.pop("health")["blew_up"] is False and stored.meta.pop("startup_time") >= 0
        assert stored.meta == fresh.meta
        assert str(tmp_path).encode() not in pickle.dumps(stored)  # no folder in it: a store can move
    for path in kept:
        path.write_bytes(b"garbled")
    again = run_matrix(cells, store, 60, backend="serial", quiet=True)  # re-parsed, then kept again
    assert all(o.ok and o.reused for o in again)
    for a, b in zip(first, again, strict=True):
        pd.testing.assert_frame_equal(a.results.particles, b.results.particles)
    assert all(derived.stored_results(store, o.key) is not None for o in again)
    assert {r.state for r in RunStore(store).entries()} == {"complete"}  # .derived is not a run


def test_prune_derived_deletes_the_kept_values_only(tmp_path, capsys):
    from demxval.cli import main

    store = RunStore(tmp_path / "store")
    store.ensure_writable()
    derived.Derived(store.root).get("k", "c", lambda: 1, derived.REFERENCE_CODE)
    assert main(["runs", "--store", str(store.root), "prune", "--derived", "-n"]) == 0
    assert (store.root / derived.DERIVED).is_dir() and "would delete 1 derived value" in capsys.readouterr().err
    assert main(["runs", "--store", str(store.root), "prune", "--derived"]) == 0
    assert not (store.root / derived.DERIVED).exists() and store.root.is_dir()
