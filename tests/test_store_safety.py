"""The run store never deletes what it did not make, and never reuses a stored run that changed or
cannot be read back (issue 13, items 3 and 9)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from runs_helpers import counting_engine, launches

from demxval.cli import main
from demxval.derived import DERIVED
from demxval.runner import prepare, run_scenario
from demxval.scenarios import load_scenario
from demxval.store import COMPLETE, IDENTITY, MARKER, PARTIAL, RECORD, UNREADABLE, RunStore, StoreError
from demxval.scenarios.transforms import at_fraction


def foreign_home(root):
    """A folder with things in it that no store made (the issue's reproduction)."""
    for d in ("projects/thesis", ".ssh/keys", "liggghts/.hidden", f"liggghts/notes-{'a' * 20}", "yade/x-y",
              f".git/objects/{'b' * 20}"):
        (root / d).mkdir(parents=True, exist_ok=True)
        (root / d / "precious.txt").write_text("keep me")
    (root / "liggghts" / f"pair-elastic-{'c' * 20}.partial-host-1-1").mkdir()  # key-shaped, not empty, no identity
    (root / "liggghts" / f"pair-elastic-{'c' * 20}.partial-host-1-1" / "thesis.tex").write_text("keep me")
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def test_the_issue_reproduction_report_then_prune_keeps_everything(tmp_path):
    home = tmp_path / "H"
    before = foreign_home(home)
    run = lambda *a: subprocess.run([sys.executable, "-m", "demxval.cli", *a], capture_output=True, text=True,
                                    timeout=300, cwd=tmp_path)
    rep = run("report", "--suite", "pairs", "--engines", "pybullet", "--store", str(home), "--max-cost", "-1")
    assert rep.returncode == 2 and "is not a demxval run store" in rep.stderr and "not empty" in rep.stderr
    assert not (home / MARKER).exists()  # refused before writing anything
    pr = run("runs", "--store", str(home), "prune", "--incomplete")
    assert pr.returncode == 2 and "not a demxval run store" in pr.stderr
    assert sorted(str(p.relative_to(home)) for p in home.rglob("*")) == before


def test_even_with_a_planted_marker_prune_removes_only_the_stores_own_entries(tmp_path):
    home = tmp_path / "H"
    before = foreign_home(home)
    (home / MARKER).write_text(json.dumps({"format": 1}))
    store = RunStore(home)
    assert store.entries() == []
    assert store.prune(incomplete=True) == [] and store.prune(older_than=0.0) == []
    assert sorted(str(p.relative_to(home)) for p in home.rglob("*")) == sorted(before + [MARKER])
    # an entry the store made (a failed attempt) is listed and pruned; a link to a run is not followed
    sc = load_scenario("pair-elastic")
    ident = prepare(sc, "pybullet").identity or prepare(sc, "liggghts").identity
    partial = store.begin(ident)
    (partial / RECORD).write_text(json.dumps({"engine": ident.engine, "status": "failed"}))
    failed = store.commit(ident, partial, ok=False)
    (home / ident.engine / f"link-{'d' * 20}").symlink_to(home / "projects")
    assert [r.path for r in store.entries()] == [failed]
    assert [r.path for r in store.prune(incomplete=True)] == [failed] and not failed.exists()
    assert (home / "projects" / "thesis" / "precious.txt").exists()


@pytest.mark.parametrize("store_arg", [".", "H"])
def test_a_non_empty_folder_without_the_marker_is_refused(tmp_path, monkeypatch, store_arg):
    monkeypatch.chdir(tmp_path)
    foreign_home(tmp_path / "H")
    (tmp_path / "README.md").write_text("a checkout")
    with pytest.raises(StoreError, match="not a demxval run store .* not empty"):
        RunStore(store_arg).ensure_writable()
    empty = tmp_path / "empty"
    empty.mkdir()
    RunStore(empty).ensure_writable()  # a new or empty folder becomes a store
    assert (empty / MARKER).is_file()
    RunStore(tmp_path / "new" / "store").ensure_writable()


# ----------------------------------------------------------------------------- issue item 9
@pytest.fixture
def stored(liggghts, tmp_path, monkeypatch):
    """A complete real LIGGGHTS pair run in a fresh store, and the engine launch counter."""
    counter = counting_engine(tmp_path, liggghts.argv, monkeypatch)
    sc = at_fraction(load_scenario("pair-elastic"), 1 / 25)
    store = RunStore(tmp_path / "store")
    out = run_scenario(sc, "liggghts", store)
    assert out.ok and launches(counter) == 1
    return sc, store, out, counter


def corrupt(folder, how):
    if how == "truncate dump":
        dump = folder / "probe0.dump"
        dump.write_text(dump.read_text()[: dump.stat().st_size // 2])
    elif how == "empty record":
        (folder / RECORD).write_text("")
    elif how == "edit a number":
        dump = folder / "probe0.dump"
        text = dump.read_text()
        i = text.rindex("0.0004") + 6  # one digit of the last position: a plausible number, wrong
        dump.write_text(text[:i] + ("1" if text[i] != "1" else "2") + text[i + 1:])
    elif how == "extra file":
        (folder / "injected.dump").write_text("x")


@pytest.mark.liggghts
@pytest.mark.parametrize("how", ["truncate dump", "empty record", "edit a number", "extra file"])
def test_a_changed_stored_run_is_seen_and_rerun(stored, how, capsys):
    sc, store, out, counter = stored
    marker = json.loads((out.folder / COMPLETE).read_text())
    assert set(marker["checksums"]) >= {"probe0.dump", RECORD, IDENTITY, "in.liggghts"}
    corrupt(out.folder, how)
    assert not store.is_complete(out.folder, out.key)
    assert [r.state for r in store.entries()] == ["corrupt"]
    assert main(["runs", "--store", str(store.root), "list"]) == 0 and "corrupt" in capsys.readouterr().out
    assert [r.path for r in store.prune(incomplete=True, dry_run=True)] == [out.folder]
    again = run_scenario(sc, "liggghts", store)
    assert again.ok and not again.reused and launches(counter) == 2
    assert store.is_complete(again.folder, again.key) and [r.state for r in store.entries()] == ["complete"]
    assert run_scenario(sc, "liggghts", store).reused and launches(counter) == 2


@pytest.mark.liggghts
def test_a_run_that_fails_to_read_back_is_never_reused_as_ok(stored, monkeypatch):
    sc, store, out, counter = stored
    from demxval.adapters.liggghts.adapter import LiggghtsAdapter
    from demxval.runner import load_outcome

    real = LiggghtsAdapter.read_results
    monkeypatch.setattr(LiggghtsAdapter, "read_results", lambda self, s, w: (_ for _ in ()).throw(OSError("gone")))
    # the results parsed at commit are kept in the store's derived values (demxval.derived): without
    # them (a store from before, or after `runs prune --derived`) the run is read back from its files
    shutil.rmtree(store.root / DERIVED, ignore_errors=True)
    back = load_outcome(prepare(sc, "liggghts"), store, reused=True)
    assert back.record.status == "unreadable" and not back.ok
    assert not (out.folder / COMPLETE).exists() and (out.folder / UNREADABLE).exists()
    assert [r.state for r in store.entries()] == ["failed"]
    monkeypatch.setattr(LiggghtsAdapter, "read_results", real)
    again = run_scenario(sc, "liggghts", store)
    assert again.ok and not again.reused and launches(counter) == 2


@pytest.mark.liggghts
def test_an_older_marker_without_checksums_is_rerun(stored):
    sc, store, out, counter = stored
    (out.folder / COMPLETE).write_text(json.dumps({"key": out.key, "finished": 0.0}))
    assert not store.is_complete(out.folder, out.key)
    assert run_scenario(sc, "liggghts", store).ok and launches(counter) == 2


def test_an_empty_partial_left_by_a_kill_is_the_stores_own(tmp_path):
    store = RunStore(tmp_path / "s")
    store.ensure_writable()
    sc = load_scenario("pair-elastic")
    ident = prepare(sc, "liggghts").identity
    if ident is None:
        pytest.skip("liggghts not installed")
    empty = store.folder(ident).with_name(store.folder(ident).name + f"{PARTIAL}{os.uname().nodename}-999999999-1")
    empty.mkdir(parents=True)
    assert [r.state for r in store.entries()] == ["interrupted"]
    store.prune(incomplete=True)
    assert not empty.exists()


# ----------------------------------------------------------------------------- a matrix reads back before it counts
@pytest.mark.liggghts
@pytest.mark.parametrize("reader", ["fails once", "always fails"])
def test_a_matrix_counts_a_reused_run_only_once_it_has_read_back(liggghts, tmp_path, monkeypatch, reader):
    """The issue's "72 ok (72 reused)" beside a results.json saying unreadable: a stored run that does
    not read back is reported as such and run again (the store's rule), and the counts say what the
    read-back found."""
    import io

    from runs_helpers import pair_cells

    from demxval.adapters.liggghts.adapter import LiggghtsAdapter
    from demxval.matrix import run_matrix

    counter = counting_engine(tmp_path, liggghts.argv, monkeypatch)
    cells, store = pair_cells(2, scenes=("pair-elastic",)), tmp_path / "store"
    first = run_matrix(cells, store, 60, backend="serial", quiet=True)
    assert all(o.ok for o in first) and launches(counter) == 2
    bad = first[0].folder
    real, calls = LiggghtsAdapter.read_results, []

    def read(self, sc, workdir):  # "always": also where the new attempt ran (a partial folder of that run)
        mine = workdir == bad or (reader == "always fails" and Path(workdir).name.startswith(bad.name))
        if mine and (reader == "always fails" or not calls):
            calls.append(workdir)
            raise OSError("probe0.dump: simulated unreadable record")
        return real(self, sc, workdir)

    monkeypatch.setattr(LiggghtsAdapter, "read_results", read)
    shutil.rmtree(store / DERIVED)  # else the results parsed at commit are taken, not the files read
    log = io.StringIO()
    again = run_matrix(cells, store, 60, backend="serial", stream=log)
    text = log.getvalue()
    assert "stored run did not read back (unreadable: OSError: probe0.dump: simulated" in text
    assert launches(counter) == 3  # the unreadable run, and only it, ran again
    assert again[1].ok and again[1].reused
    summary = text.strip().splitlines()[-1]
    if reader == "fails once":
        assert again[0].ok and not again[0].reused
        assert summary.startswith("2/2 runs: 2 ok (1 reused from the store, 1 new), 0 failed"), summary
        assert store and RunStore(store).is_complete(bad, first[0].key)
    else:
        assert again[0].record.status == "unreadable" and not again[0].ok
        assert summary.startswith("2/2 runs: 1 ok (1 reused from the store, 0 new), 1 failed"), summary
        assert [r.state for r in RunStore(store).entries() if r.path == bad] == ["failed"]
