"""Run store: content keys, atomic completion, reuse with zero engine launches, reruns of exactly
what changed, stage chains, provenance, and the `demxval runs` verb."""

from __future__ import annotations

import json
import os
import time

import pytest
from runs_helpers import counting_engine, failing_scene, launches, pair_cells

from demxval.cli import main
from demxval.runner import prepare, run_scenario
from demxval.scenarios import load_scenario
from demxval.store import COMPLETE, IDENTITY, PARTIAL, RECORD, RunIdentity, RunStore, StoreError, parse_age
from demxval.matrix import Cell, cell_key, run_matrix
from demxval.scenarios.transforms import at_fraction


def ident(**changes) -> RunIdentity:
    base = dict(scenario_json=load_scenario("pair-elastic").canonical_json(), engine="liggghts",
                engine_version="LIGGGHTS-PUBLIC 3.8.0", adapter_version="1")
    return RunIdentity(**{**base, **changes})


# ----------------------------------------------------------------------------- keys (no engine)
def test_key_covers_every_part_of_the_identity():
    sc = load_scenario("pair-elastic")
    other = sc.with_changes(contact={"friction": 0.3})
    keys = {ident().key, ident(scenario_json=other.canonical_json()).key, ident(engine="lammps").key,
            ident(engine_version="LIGGGHTS-PUBLIC 3.8.1").key, ident(adapter_version="2").key,
            ident(variant="native_damping").key, ident(stage="sweep").key, ident(upstream=("ab" * 10,)).key}
    assert len(keys) == 8
    assert ident().key == ident().key and len(ident().key) == 20
    # the key is of the canonical scene: a round trip through its JSON changes nothing
    assert ident(scenario_json=sc.canonical_json()).key == ident().key


def test_key_is_the_hash_of_the_identity_json_and_the_identity_file_holds_it():
    """The key splices the scene's canonical JSON into the identity instead of parsing it: the same
    bytes as dumping the whole identity, for every library scene (and a generated 900-bead one)."""
    import hashlib

    from demxval.scenarios import library_names
    from demxval.studies.packings import packing_scene

    for sc in [*(load_scenario(n) for n in library_names()), packing_scene("ci", "55kpa", 1)]:
        i = ident(scenario_json=sc.canonical_json(), stage="packing", upstream=("ab" * 10,), variant="v")
        blob = json.dumps(i.to_json(), sort_keys=True, separators=(",", ":")).encode()
        assert i.key == hashlib.sha256(blob).hexdigest()[:20]
        assert json.loads(i.json_text()) == {"key": i.key, **i.to_json()}
        assert i.name == sc.meta.name and ident(scene_name="x") == ident()


def test_commit_is_atomic_and_partial_folders_never_look_complete(tmp_path):
    store, rid = RunStore(tmp_path / "s"), ident()
    store.ensure_writable()
    partial = store.begin(rid)
    assert PARTIAL in partial.name and not store.is_complete(store.folder(rid))
    (partial / "out.txt").write_text("half")  # a crash now leaves only the partial folder
    assert [r.state for r in store.entries()] == ["running"]  # our own live pid
    (partial / RECORD).write_text(json.dumps({"engine": "liggghts", "status": "failed"}))
    failed = store.commit(rid, partial, ok=False)
    assert failed == store.folder(rid) and not store.is_complete(failed)
    assert [r.state for r in store.entries()] == ["failed"]
    second = store.begin(rid)
    final = store.commit(rid, second, ok=True)
    assert store.is_complete(final, rid.key) and not second.exists()
    third = store.begin(rid)  # a concurrent attempt finishing after a complete one is dropped
    assert store.commit(rid, third, ok=True) == final and not third.exists()
    assert [r.state for r in store.entries()] == ["complete"]


def test_store_that_is_not_writable_is_refused_before_any_run(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    with pytest.raises(StoreError, match="not a writable folder"):
        RunStore(blocker / "store").ensure_writable()
    with pytest.raises(StoreError, match="not a writable folder"):
        run_matrix(pair_cells(1, scenes=("pair-elastic",)), blocker / "store", 60, backend="serial")
    if os.geteuid() != 0:  # root writes through permissions
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        with pytest.raises(StoreError):
            RunStore(ro / "store").ensure_writable()


def test_parse_age():
    assert parse_age("90") == 90 and parse_age("30m") == 1800 and parse_age("7d") == 7 * 86400
    with pytest.raises(ValueError, match="not an age"):
        parse_age("soon")


# ----------------------------------------------------------------------------- real engine runs
@pytest.mark.liggghts
def test_rerun_unchanged_launches_nothing_and_a_change_reruns_exactly_its_runs(liggghts, tmp_path, monkeypatch):
    counter = counting_engine(tmp_path, liggghts.argv, monkeypatch)
    store = tmp_path / "store"
    cells = pair_cells(3)  # 3 timesteps x 2 scenes
    first = run_matrix(cells, store, 60, backend="serial", quiet=True)
    assert launches(counter) == 6 and all(o.ok and not o.reused for o in first)
    again = run_matrix(cells, store, 60, backend="serial", quiet=True)
    assert launches(counter) == 6, "an unchanged matrix must start no engine"
    assert all(o.ok and o.reused for o in again) and [o.key for o in again] == [o.key for o in first]
    for a, b in zip(first, again, strict=True):
        assert a.results.particles.equals(b.results.particles)
    # one parameter of one scene (the friction of pair-elastic): its 3 runs, and only they
    changed = [c if c.scenario.meta.name != "pair-elastic" else
               Cell(c.scenario.with_changes(contact={"friction": 0.3}), c.engine) for c in cells]
    third = run_matrix(changed, store, 60, backend="serial", quiet=True)
    assert launches(counter) == 9
    assert [o.reused for o in third] == [c.scenario.meta.name != "pair-elastic" for c in cells]


@pytest.mark.liggghts
def test_an_interrupted_attempt_is_rerun_from_scratch_in_a_fresh_folder(liggghts, tmp_path, monkeypatch):
    counter = counting_engine(tmp_path, liggghts.argv, monkeypatch)
    store = RunStore(tmp_path / "store")
    store.ensure_writable()
    sc = at_fraction(load_scenario("pair-elastic"), 1 / 25)
    prep = prepare(sc, "liggghts")
    final = store.folder(prep.identity)
    dead = final.with_name(final.name + f"{PARTIAL}{os.uname().nodename}-999999999-1")  # a pid that is not alive
    dead.mkdir(parents=True)
    (dead / IDENTITY).write_text(json.dumps({"key": prep.key}))  # begin() writes it first
    (dead / "probe0.dump").write_text("ITEM: TIMESTEP\n0\n")  # what a kill -9 leaves
    out = run_scenario(sc, "liggghts", store)
    assert out.ok and not out.reused and launches(counter) == 1
    assert out.folder == store.folder(prep.identity) and (out.folder / COMPLETE).exists()
    assert {r.state for r in store.entries()} == {"complete", "interrupted"}
    assert run_scenario(sc, "liggghts", store).reused and launches(counter) == 1


@pytest.mark.liggghts
def test_stages_chain_by_key(liggghts, tmp_path, monkeypatch):
    """A second stage names its upstream's key: changing the upstream reruns it and everything
    downstream of it, and nothing else."""
    counter = counting_engine(tmp_path, liggghts.argv, monkeypatch)
    store = tmp_path / "store"
    packing = at_fraction(load_scenario("pair-elastic"), 1 / 25)
    other = at_fraction(load_scenario("plane-elastic"), 1 / 25)
    sweep = at_fraction(load_scenario("pair-elastic"), 1 / 50)

    def study(pack):
        up = run_scenario(pack, "liggghts", store, stage="packing")
        down = run_scenario(sweep, "liggghts", store, stage="sweep", upstream=(up.key,))
        side = run_scenario(other, "liggghts", store)
        return up, down, side

    up, down, side = study(packing)
    assert all(o.ok for o in (up, down, side)) and launches(counter) == 3
    assert json.loads((down.folder / "identity.json").read_text())["upstream"] == [up.key]
    assert [o.reused for o in study(packing)] == [True, True, True] and launches(counter) == 3
    up2, down2, side2 = study(packing.with_changes(contact={"friction": 0.5}))
    assert (up2.reused, down2.reused, side2.reused) == (False, False, True) and launches(counter) == 5
    assert down2.key != down.key
    orphan = run_scenario(sweep, "liggghts", store, stage="sweep", upstream=("0123456789abcdef0123",))
    assert orphan.record.status == "failed" and "upstream" in orphan.record.message and launches(counter) == 5


@pytest.mark.liggghts
def test_a_matrix_holds_a_stage_until_its_upstream_has_finished(liggghts, tmp_path, monkeypatch):
    counter = counting_engine(tmp_path, liggghts.argv, monkeypatch)
    packing = Cell(at_fraction(load_scenario("pair-elastic"), 1 / 25), "liggghts", stage="packing")
    broken = Cell(failing_scene(), "liggghts", stage="packing")
    sweep = at_fraction(load_scenario("pair-elastic"), 1 / 50)
    cells = [Cell(sweep, "liggghts", stage="sweep", upstream=(cell_key(packing),)),  # listed first
             Cell(sweep, "liggghts", stage="sweep", upstream=(cell_key(broken),)), packing, broken]
    down, orphan, up, bad = run_matrix(cells, tmp_path / "store", 60, backend="serial", quiet=True)
    assert up.ok and down.ok and bad.record.status == "failed" and "exit code 1" in bad.record.message
    assert down.provenance["start_unix"] >= up.provenance["end_unix"]
    assert orphan.record.status == "failed" and "upstream" in orphan.record.message and not orphan.reused
    assert launches(counter) == 3  # the orphan never started
    again = run_matrix(cells, tmp_path / "store", 60, backend="serial", quiet=True)
    assert [o.reused for o in again] == [True, False, True, False] and launches(counter) == 4  # the broken one


@pytest.mark.liggghts
def test_provenance_and_runs_verb(liggghts, tmp_path, capsys):
    store = tmp_path / "store"
    out = run_scenario(at_fraction(load_scenario("pair-elastic"), 1 / 25), "liggghts", store)
    p = out.provenance
    assert p["key"] == out.key and p["engine_version"] == liggghts.version and p["adapter_version"] == "1"
    assert p["scenario_hash"] == out.scenario.content_hash() and p["engine_argv"][0] == liggghts.argv[0]
    assert p["machine"]["cores"] >= 1 and p["machine"]["cpu"] and p["harness_argv"]
    assert p["start_unix"] <= p["end_unix"] and p["wall_time"] >= p["engine_wall_time"] > 0
    assert p["cpu_time"]["total"] > 0 and p["exit_status"] == {"status": "ok", "returncode": 0, "message": ""}
    assert "committed" in (out.folder / "harness.log").read_text()
    # an interrupted attempt beside it, and a failed run
    (out.folder.parent / f"x-{'f' * 20}{PARTIAL}{os.uname().nodename}-999999999-1").mkdir()
    bad = load_scenario("pair-elastic").with_changes(meta={"name": "too-short"}, run={"duration": 1e-12})
    run_scenario(bad, "liggghts", store, timeout=0.0001)
    capsys.readouterr()
    assert main(["runs", "--store", str(store), "list"]) == 0
    listed = capsys.readouterr()
    assert out.key in listed.out and "complete" in listed.out and "1 interrupted" in listed.err
    assert main(["runs", "--store", str(store), "show", out.key[:8]]) == 0
    shown = capsys.readouterr().out
    assert out.key in shown and liggghts.version in shown and "harness.log" in shown
    assert main(["runs", "--store", str(store), "show", "beef"]) == 2
    assert main(["runs", "--store", str(store), "prune"]) == 2  # no filter: nothing pruned
    assert main(["runs", "--store", str(store), "prune", "--incomplete"]) == 0
    assert [r.key for r in RunStore(store).entries()] == [out.key]
    time.sleep(0.05)
    assert main(["runs", "--store", str(store), "prune", "--older-than", "1h"]) == 0
    assert [r.key for r in RunStore(store).entries()] == [out.key]
    assert main(["runs", "--store", str(store), "prune", "--older-than", "0.01s", "--dry-run"]) == 0
    assert main(["runs", "--store", str(store), "prune", "--older-than", "0.01s"]) == 0
    assert RunStore(store).entries() == []
    assert main(["runs", "--store", str(tmp_path / "nowhere"), "list"]) == 2


@pytest.mark.liggghts
def test_an_engine_over_its_timeout_is_killed_and_reported(liggghts, tmp_path):
    """The engine is waited for without polling; a timer kills its process group at the timeout."""
    import psutil

    from demxval.studies.packings import packing_scene

    out = run_scenario(packing_scene("smoke", "55kpa", 1), "liggghts", tmp_path / "store", timeout=0.3, stage="packing")
    assert out.record.status == "timeout" and out.record.message == "killed after 0.3 s" and not out.ok
    assert 0.3 <= out.record.wall_time
    left = [p for p in psutil.process_iter(["cwd"]) if str(p.info.get("cwd") or "").startswith(str(tmp_path))]
    _, alive = psutil.wait_procs(left, timeout=10)  # OpenMPI's orted notices its singleton died, and exits
    assert not alive, alive
