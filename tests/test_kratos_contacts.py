"""Kratos' stage-end contact table (issue 21): the driver's readers of Kratos' serializer dumps (no engine),
the table of beads at rest against LIGGGHTS', a run unchanged by asking for it, and the refusal of a bead
touching two walls."""

from __future__ import annotations

import importlib.util
import math
import struct
from pathlib import Path

import numpy as np
import pytest

from conftest import require_engine
from contact_helpers import cone_scene
from engine_helpers import run
from demxval.adapters import get_adapter
from demxval.adapters.base import execute
from demxval.reports.tolerances import CROSS_ENGINE, CROSS_ENGINE_TANGENTIAL
from demxval.scenarios import scenario_from_dict

ENGINE_SCRIPTS = Path(__file__).resolve().parents[1] / "adapters"

# Tolerances, each stated once.
#: a contact at rest from two engines: the same Hertz force of the same positions (the pair scenes agree
#: to 1e-12; here LIGGGHTS' pairs are recomputed at the end-of-step velocity, Kratos' at v(n - 1/2))
SAME_EQUATIONS = CROSS_ENGINE.rel
#: contacts that stick (the pyramid's): Kratos carries the tangential spring its own way (capabilities'
#: hertz_mindlin), which moves the split of a statically indeterminate load between Fn and Ft
STICKING = CROSS_ENGINE_TANGENTIAL.rel
#: a contact with no tangential load (a vertical column at rest): |Ft| / |Fn| at round-off
NO_SHEAR = 1e-12

R, G, MU = 3e-4, 9.81, 0.5
S3 = math.sqrt(3.0)
#: a column (floor - bead 0 - bead 1) and a pyramid (beads 2, 3 on the floor, bead 4 on both), just apart at t = 0
AT_REST = [[1e-3, R, 1e-3], [1e-3, 3 * R, 1e-3], [2.5e-3, R, 1e-3], [2.5e-3 + 2.001 * R, R, 1e-3],
           [2.5e-3 + 1.0005 * R, R + 1.0001 * S3 * R, 1e-3]]


def driver():
    """The fixed driver as a module (it imports stage_rules, beside it in a job folder)."""
    import sys
    sys.path.insert(0, str(ENGINE_SCRIPTS / "engine_scripts"))
    try:
        spec = importlib.util.spec_from_file_location(
            "kratos_driver", ENGINE_SCRIPTS / "kratos" / "engine_scripts" / "kratos_driver.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    finally:
        sys.path.remove(str(ENGINE_SCRIPTS / "engine_scripts"))


def rest_scene(steps=5000, squeeze=None) -> object:
    """The column and the pyramid settling under gravity (e = 0.1: at rest, 6e-10 m/s, after 5000 steps),
    the table asked at the end; ``squeeze``: bead 0 alone on the floor, a top wall 1e-9 m above it coming
    down at that speed [m/s]."""
    walls = [{"name": "bottom", "point": [0, 0, 0], "normal": [0, 1, 0], "material": "glass"}]
    beads, stage = AT_REST, {}
    if squeeze is not None:
        walls.append({"name": "top", "point": [0, 2 * R + 1e-9, 0], "normal": [0, -1, 0], "material": "glass"})
        beads, stage = AT_REST[:1], {"walls": {"top": {"motion": {"velocity": squeeze}}}}
    return scenario_from_dict({
        "meta": {"name": "kratos-contacts-at-rest"},
        "domain": {"lo": [0, -1e-3, 0], "hi": [4e-3, 4e-3, 2e-3], "periodic": [False, False, False]},
        "materials": [{"name": "glass", "youngs_modulus": 65e9, "poisson_ratio": 0.25, "density": 2500.0}],
        "particles": [{"position": p, "radius": R, "material": "glass"} for p in beads],
        "walls": walls,
        "contact": {"friction": MU, "damping": {"restitution": 0.1}},
        "gravity": {"acceleration": [0, -G, 0]},
        "timestep": {"value": 8e-8},
        "stages": [{"name": "rest", "kind": "relax", "duration": steps * 8e-8, "contacts": True,
                    **stage}],
        "probes": [{"kind": "walls", "fields": ["force"], "every": 100}],
    }, "kratos-contacts-at-rest")


# ----------------------------------------------------------------------------- the trace reader
def _sphere(eid, neighbour_ids, forces, inner=(), name=True):
    """A sphere element as the trace writes it: its class name (or an address: a neighbour's first
    appearance), its head, NEIGHBOUR_IDS in its data, its neighbours (``inner``: elements written inside),
    a rigid face, its per-neighbour elastic forces and its last member."""
    head = ['"SphericParticle3D"' if name else "0x5606849b1a30", '"E"'] + ['"BaseClass"'] * 4 + ['"Id"', str(eid)]
    ids = ['"Data"', '"size"', str(len(neighbour_ids))] + [t for j in neighbour_ids for t in ('"E"', str(j))]
    face = ['"mNeighbourRigidFaces"', '"size"', "1", "2", "0x5585e5bae460", '"RigidFace3D"', '"E"'] + \
           ['"BaseClass"'] * 4 + ['"Id"', "3", '"Triangle3D3"']  # opens like a sphere, after its class name
    f = ['"size"', str(len(forces))] + [t for v in forces for t in ['"E"'] + [u for x in v for u in ('"E"', repr(x))]]
    return (head + ['"Points"', '"size"', "1"] + ['"Variable Name"', '"NEIGHBOUR_IDS"'] + ids +
            ['"mNeighbourElements"', '"size"', str(len(neighbour_ids))] + [t for e in inner for t in e] + face +
            ['"mNeighbourElasticContactForces"'] + f + ['"mFemOldNeighbourIds"', '"size"', "0", '"mClusterId"', "-1"])


def test_trace_reader_follows_nested_neighbours(tmp_path):
    """Sphere 1's neighbour 2 written inside it, a rigid face inside skipped: each element keeps its own
    neighbours and forces, in the order of its NEIGHBOUR_IDS."""
    two = _sphere(2, [1, 3], [[0.0, 2.77371e-06, 0.0], [1e-7, -2e-7, 3e-7]], name=False)
    one = _sphere(1, [2], [[0.0, -2.77371e-06, 0.0]], inner=[two])
    three = _sphere(3, [2], [[-1e-7, 2e-7, -3e-7]])
    path = tmp_path / "trace.rest"
    path.write_text("\n".join(["1", '"Elements"'] + one + three) + "\n")
    assert driver().read_neighbour_forces(str(path)) == {
        (1, 2): [0.0, -2.77371e-06, 0.0], (2, 1): [0.0, 2.77371e-06, 0.0], (2, 3): [1e-7, -2e-7, 3e-7],
        (3, 2): [-1e-7, 2e-7, -3e-7]}


def test_trace_reader_refuses_a_garbled_trace(tmp_path):
    bad = _sphere(1, [2, 3], [[0.0, 1.0, 0.0]])  # two neighbours, one force
    path = tmp_path / "trace.rest"
    path.write_text("\n".join(bad) + "\n")
    with pytest.raises(RuntimeError, match="sphere 1 lists 2 neighbours and 1 forces"):
        driver().read_neighbour_forces(str(path))
    path.write_text("\n".join(bad[:-2]) + "\n")  # cut before its last member
    with pytest.raises(RuntimeError, match="1 sphere element.s. not closed"):
        driver().read_neighbour_forces(str(path))


def test_exact_doubles_are_found_by_their_digits(tmp_path):
    """Each force's doubles in an untagged binary stream, at any byte offset: the exact values whose 6 digits
    the trace printed, the first after the previous force's; zeros stay zeros; a force with none fails."""
    exact = {(1, 2): [0.0, -2.7737121409612105e-06, 1.2345678901234e-23],
             (2, 1): [0.0, 2.7737121409612105e-06, -1.2345678901234e-23], (2, 3): [0.0, 0.0, 0.0]}
    decoy = [0.0, -2.7737129e-06, 1.2345678e-23]  # prints alike before the force: the first after the previous wins
    blob = b"\x07" * 3 + struct.pack("<3d", *decoy) + b"ab" + struct.pack("<3d", *exact[(1, 2)]) + b"\x00" * 5 + \
        struct.pack("<3d", *exact[(2, 1)]) + struct.pack("<q", 12)
    path = tmp_path / "binary.rest"
    path.write_bytes(blob)
    printed = {k: [float(f"{x:.6g}") for x in v] for k, v in exact.items()}
    got = driver().exact_forces(str(path), printed)
    assert got[(2, 1)] == exact[(2, 1)] and got[(2, 3)] == [0.0, 0.0, 0.0]
    assert got[(1, 2)] in (exact[(1, 2)], decoy)  # both print alike: within the digits either way
    with pytest.raises(RuntimeError, match="no doubles print as the force"):
        driver().exact_forces(str(path), {(4, 5): [1.0, 2.0, 3.0]})


# ----------------------------------------------------------------------------- real engines
@pytest.mark.kratos
@pytest.mark.liggghts
def test_table_at_rest_is_liggghts(tmp_path):
    """The same contacts; the column's forces (statically determinate: m g, 2 m g, no shear) to the trace's
    digits (pairs) and to round-off (walls); the pyramid's sticking contacts within the tangential model's
    difference."""
    tables = {}
    for name in ("liggghts", "kratos"):
        res, _ = run(get_adapter(name), require_engine(name), rest_scene(), tmp_path / name, timeout=120)
        tables[name] = res.packings["rest"].contacts
    a, b = tables["liggghts"], tables["kratos"]
    pairs = list(zip(b.i.tolist(), b.j.tolist()))
    assert pairs == list(zip(a.i.tolist(), a.j.tolist())) == [(0, -1), (0, 1), (2, -1), (2, 4), (3, -1), (3, 4)]
    rel = b.fn / a.fn - 1
    print("fn relative", rel.tolist(), "ft - ft_liggghts over fn", ((b.ft - a.ft) / a.fn).tolist())
    assert np.all(np.abs(rel[:2]) < SAME_EQUATIONS)
    assert np.all(b.ft[:2] < NO_SHEAR * b.fn[:2]) and np.all(a.ft[:2] < NO_SHEAR * a.fn[:2])
    mg = 2500.0 * 4 / 3 * math.pi * R**3 * G
    print("column fn / m g", (b.fn[:2] / mg).tolist())
    assert b.fn[:2] / mg == pytest.approx([2, 1], rel=SAME_EQUATIONS)  # at rest it carries its weight
    assert np.all(np.abs(rel[2:]) < STICKING) and np.all(np.abs(b.ft[2:] - a.ft[2:]) < STICKING * a.fn[2:])
    assert np.all(b.ft[2:] < MU * b.fn[2:])  # at rest: inside the cone


@pytest.mark.kratos
def test_asking_for_the_table_leaves_the_run_unchanged(tmp_path):
    """The serializer only reads: the cone scene's end state and wall forces are the same doubles with and
    without the table."""
    adapter, info = get_adapter("kratos"), require_engine("kratos")
    with_table, _ = run(adapter, info, cone_scene(True), tmp_path / "with", timeout=120)
    without, _ = run(adapter, info, cone_scene(None), tmp_path / "without", timeout=120)
    a, b = with_table.packings["slide"], without.packings["slide"]
    assert a.contacts is not None and b.contacts is None
    for field in ("position", "velocity", "angular_velocity"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    assert np.array_equal(with_table.walls[["fx", "fy", "fz"]].to_numpy(), without.walls[["fx", "fy", "fz"]].to_numpy())


@pytest.mark.kratos
def test_a_bead_on_two_walls_fails_the_run(tmp_path):
    """A bead squeezed between the floor and a top wall: its wall force is one sum over both, so the run fails
    with the reason in its log tail (no table that splits it wrongly)."""
    adapter, info = get_adapter("kratos"), require_engine("kratos")
    sc = rest_scene(steps=200, squeeze=0.01)  # 1.6e-7 m down in 200 steps
    rec = execute(adapter.translate(sc), info, tmp_path, timeout=120)
    assert rec.status != "ok"
    assert "particle 0 pushes on the walls" in rec.log_tail and "touches 2 of them" in rec.log_tail
