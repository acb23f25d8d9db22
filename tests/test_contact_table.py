"""The stage-end contact table (issue 20 item 1): the scene field, the packing file's optional
section, the near-cone metric on a hand-made table, and the real engines' tables of a sliding bead
(on the cone) beside resting ones (off it)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import require_engine
from contact_helpers import G, MU, R, cone_scene
from engine_helpers import run
from demxval.adapters import get_adapter, supporting
from demxval.metrics.cone import near_cone_fraction
from demxval.scenarios import library_names, library_path, scenario_from_dict
from demxval.scenarios.packing import Contacts, read_packing, write_packing

# Tolerances, each stated once.
#: a sliding contact's |Ft| / (mu |Fn|): the engines cap the tangential force by scaling its
#: components to mu |Fn|, so the magnitude recomputed from them is 1 to a few ulp (measured: exactly 1)
ON_CONE = 1e-12
#: |Fn| of one contact in LIGGGHTS and LAMMPS: the same Hertz-Mindlin and velocity Verlet evaluated in
#: another order; three beads in steady contacts (no collision, nothing chaotic) keep the difference at
#: round-off over the 2000 steps (measured 3e-16)
SAME_LINEAGE = 1e-12

CONTACT_ENGINES = supporting("stage.contacts")


def table(rows) -> Contacts:
    i, j, fn, ft = (np.array(c) for c in zip(*rows))
    return Contacts(i.astype(np.int64), j.astype(np.int64), fn.astype(float), ft.astype(float))


# ----------------------------------------------------------------------------- the scene field
def test_no_table_asked_keeps_the_scene():
    """false and absent are the same scene (JSON, hash, features); true adds stage.contacts."""
    plain, off, on = cone_scene(None), cone_scene(False), cone_scene(True)
    assert plain.canonical_json() == off.canonical_json() and "contacts" not in plain.canonical_json()
    assert on.content_hash() != plain.content_hash()
    assert on.features() - plain.features() == {"stage.contacts"}


def test_library_scenes_ask_for_no_table():
    """No library scene names the field (so none of their hashes moved; loading all of them takes a minute)."""
    for name in library_names():
        assert "contacts" not in library_path(name).read_text(), name


@pytest.mark.parametrize("value", [1, "yes", 0.0])
def test_contacts_must_be_a_boolean(value):
    with pytest.raises(ValueError, match=r"stages\[0\]\.contacts.*allowed true or false"):
        cone_scene(value)


def test_engines_without_a_table_refuse_the_scene():
    """An engine that cannot write the table says so before it starts (never a packing without it)."""
    for name in set(("liggghts", "lammps", "yade", "pybullet", "kratos")) - set(CONTACT_ENGINES):
        adapter = get_adapter(name)
        assert not adapter.supports("stage.contacts")
        with pytest.raises(Exception, match="unsupported: .*stage.contacts"):
            adapter.translate(cone_scene())


def test_decks_without_a_table_have_no_contact_commands():
    """No local compute or contact dump in a deck, no contacts entry in a runner's settings, unless asked."""
    for name in CONTACT_ENGINES:
        for asked in (None, True):
            job = get_adapter(name).translate(cone_scene(asked))
            decks = "\n".join(t for f, t in job.files.items() if f.startswith("in."))
            settings = "\n".join(t for f, t in job.files.items() if f.endswith(".json"))
            assert ("local" in decks or '"contacts": true' in settings) == bool(asked), (name, asked)
            assert any("contacts0" in f for f in job.outputs) == (bool(asked) and bool(decks)), (name, asked)


# ----------------------------------------------------------------------------- the packing file
def _packing_file(tmp_path, contacts):
    from packing_helpers import lattice
    _, pk, _ = lattice(n=(2, 2, 2))
    pk.contacts = contacts
    return pk, write_packing(tmp_path / "pk.json", pk)


def test_file_without_a_table_is_unchanged(tmp_path):
    """A packing with no table writes no contacts key and reads back with none (old files too)."""
    pk, path = _packing_file(tmp_path, None)
    assert "contacts" not in json.loads(path.read_text())
    back = read_packing(path)
    assert back.contacts is None and back.meta == pk.meta


def test_table_round_trips(tmp_path):
    c = table([(0, -1, 1e-3, 2e-4), (0, 1, 0.5, 0.1), (3, 7, 0.25, 0.125)])
    pk, path = _packing_file(tmp_path, c)
    back = read_packing(path).contacts
    for f in ("i", "j", "fn", "ft"):
        assert np.array_equal(getattr(back, f), getattr(c, f)), f
    assert back.i.dtype == np.int64 and "contacts" not in read_packing(path).meta


@pytest.mark.parametrize("row, what", [((1, 0, 1.0, 0.1), "i 1, j 0"), ((0, 8, 1.0, 0.1), "i 0, j 8"),
                                       ((0, -3, 1.0, 0.1), "i 0, j -3"), ((0, 1, -1.0, 0.1), "i 0, j 1, fn -1.0")])
def test_bad_table_is_refused(tmp_path, row, what):
    _, path = _packing_file(tmp_path, table([row]))
    with pytest.raises(ValueError, match=f"contacts\\[0\\] = \\({what}"):
        read_packing(path)


# ----------------------------------------------------------------------------- the metric
def test_near_cone_fraction_closed_form():
    """mu = 0.4: on the cone, at 0.99 and at 0.98 exactly of it (not > 0.98), far below, a wall
    contact above 0.98, and one with Fn = 0 (left out): 3 near of 5 counted; 2 of 4 between particles."""
    c = table([(0, 1, 2.0, 0.8), (0, 2, 1.0, 0.99 * 0.4), (1, 2, 1.0, 0.98 * 0.4),
               (1, 3, 5.0, 0.1), (2, -1, 10.0, 3.95), (3, -2, 0.0, 0.0)])
    frac, count = near_cone_fraction(c, 0.4)
    assert (frac.value, count.value) == (3 / 5, 3.0) and "1 with |Fn| = 0 left out" in count.note
    frac, count = near_cone_fraction(c, 0.4, walls=False)
    assert (frac.value, count.value) == (2 / 4, 2.0)
    assert near_cone_fraction(c, 0.4, threshold=1.0)[1].value == 0.0  # none above the cone itself
    assert math.isnan(near_cone_fraction(table([(0, 1, 0.0, 0.0)]), 0.4)[0].value)
    with pytest.raises(ValueError, match="mu = 0"):
        near_cone_fraction(c, 0)


# ----------------------------------------------------------------------------- real engines
@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    """Each engine's contact table of the cone scene (run once for the module)."""
    return {}


def engine_table(tables, name, tmp_path_factory) -> Contacts:
    if name not in tables:
        info = require_engine(name)
        res, _ = run(get_adapter(name), info, cone_scene(), tmp_path_factory.mktemp(name), timeout=60)
        tables[name] = res.packings["slide"].contacts
    return tables[name]


@pytest.mark.parametrize("name", [pytest.param(n, marks=getattr(pytest.mark, n)) for n in CONTACT_ENGINES])
def test_sliding_contact_is_on_the_cone(tables, tmp_path_factory, name):
    c = engine_table(tables, name, tmp_path_factory)
    assert list(zip(c.i.tolist(), c.j.tolist())) == [(0, -1), (1, -1), (1, 2)]  # i, j sorted; -1: the floor
    ratio = c.ft / (MU * c.fn)
    print(name, "fn", c.fn.tolist(), "ft/(mu fn)", ratio.tolist())
    assert abs(ratio[0] - 1) < ON_CONE
    assert ratio[1] < ON_CONE and ratio[2] < ON_CONE
    # the normal forces hold the beads up: about m g on bead 0's and bead 2's contacts, 2 m g under bead 1
    mg = 2500.0 * 4 / 3 * math.pi * R**3 * G
    assert c.fn / mg == pytest.approx([1, 2, 1], rel=0.2)
    frac, count = near_cone_fraction(c, MU)
    assert (frac.value, count.value) == (1 / 3, 1.0)


@pytest.mark.liggghts
@pytest.mark.lammps
def test_liggghts_and_lammps_agree_on_fn(tables, tmp_path_factory):
    if not {"liggghts", "lammps"} <= set(CONTACT_ENGINES):
        pytest.fail("LIGGGHTS and LAMMPS both declare stage.contacts")
    a, b = (engine_table(tables, n, tmp_path_factory) for n in ("liggghts", "lammps"))
    assert np.array_equal(a.i, b.i) and np.array_equal(a.j, b.j)
    print("fn relative difference", (a.fn / b.fn - 1).tolist())
    assert np.abs(a.fn / b.fn - 1).max() < SAME_LINEAGE
    assert abs(a.ft[0] / b.ft[0] - 1) < SAME_LINEAGE
