"""Packing metrics on synthetic packings with known answers (a simple cubic lattice, hand-made contacts)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from packing_helpers import Y_STAR, lattice

from demxval.adapters.results import Results
from demxval.metrics.packing import (
    Contacts, find_contacts, measure_packing, measure_state, packing_fraction, rattlers, slab_volume,
)

#: exact arithmetic up to round-off of sums over ~100 contacts
EXACT = 1e-12


def _hertz(k, delta):
    return 4.0 / 3.0 * k * delta**1.5


def test_lattice_contacts_and_coordination():
    sc, pk, lat = lattice()
    nx, ny, nz = lat.n
    m = measure_state(sc, pk, stage="compress")
    n_pp = 2 * lat.count + (ny - 1) * nx * nz  # x and z bonds wrap periodically; y bonds do not
    c = m.contacts
    assert (c.n_pp, c.n_pw) == (n_pp, 2 * nx * nz)
    np.testing.assert_allclose(c.overlap, lat.delta, rtol=1e-6)  # positions ~1e-3 m: overlap digits ~1e-19 m
    assert m["coordination"].value == pytest.approx(2 * n_pp / lat.count, rel=EXACT)
    assert m["coordination_with_walls"].value == pytest.approx(6.0, rel=EXACT)
    assert m["rattler_fraction"].value == 0.0
    assert m["coordination_nonrattler"].value == m["coordination"].value


def test_lattice_energy_and_stress_are_hertz():
    sc, pk, lat = lattice()
    nx, ny, nz = lat.n
    m = measure_state(sc, pk, stage="compress")
    n_pp = 2 * lat.count + (ny - 1) * nx * nz
    k_pp, k_pw = Y_STAR * math.sqrt(lat.r / 2), Y_STAR * math.sqrt(lat.r)
    expected = 8 / 15 * (n_pp * k_pp * lat.delta**2.5 + 2 * nx * nz * k_pw * lat.delta_w**2.5)
    assert m["elastic_energy"].value == pytest.approx(expected, rel=1e-8)
    # the wall overlap carries the pair force, so a column of contacts gives sigma_yy = F / a^2 exactly
    force = _hertz(k_pp, lat.delta)
    assert _hertz(k_pw, lat.delta_w) == pytest.approx(force, rel=1e-12)
    assert m["axial_stress_contacts"].value == pytest.approx(force / lat.a**2, rel=1e-8)
    assert m["lateral_stress_ratio"].value == pytest.approx(ny * lat.a / (lat.hi - lat.lo), rel=1e-8)
    assert m["kinetic_elastic_ratio"].value == 0.0


def test_packing_fraction_whole_cell_and_core():
    sc, pk, lat = lattice()
    nx, ny, nz = lat.n
    v = 4 / 3 * math.pi * lat.r**3
    h = lat.delta_w
    cap = math.pi * h * h * (3 * lat.r - h) / 3  # the part of a wall-layer sphere behind its wall
    phi = (lat.count * v - 2 * nx * nz * cap) / (lat.area * (lat.hi - lat.lo))
    assert packing_fraction(sc, pk).value == pytest.approx(phi, rel=EXACT)
    # slab bounded by mid-planes between layers: each lens cut there is returned by the next sphere
    margin = lat.r - lat.delta_w + 1.5 * lat.a
    core = packing_fraction(sc, pk, margin)
    assert core.name == "packing_fraction_core"
    assert core.value == pytest.approx(v / lat.a**3, rel=1e-9)


def test_periodic_minimum_image_and_positions_outside_the_box():
    sc, pk, lat = lattice()
    ref = find_contacts(sc, pk)
    box = lat.n[0] * lat.a
    shifted = lattice(shift=(-0.37 * lat.a, 0.0, 2.6 * box))[1]  # some x < 0, all z beyond the box
    moved = find_contacts(sc, shifted)
    assert (moved.n_pp, moved.n_pw) == (ref.n_pp, ref.n_pw)
    np.testing.assert_allclose(np.sort(moved.overlap), np.sort(ref.overlap), rtol=1e-6)


def test_slab_volume_caps():
    r = np.array([1.0])
    v = 4 / 3 * math.pi
    assert slab_volume(np.array([0.0]), r, -5, 5)[0] == pytest.approx(v, rel=EXACT)
    assert slab_volume(np.array([0.0]), r, 0, 5)[0] == pytest.approx(v / 2, rel=EXACT)
    h = 0.3
    assert slab_volume(np.array([0.0]), r, 1 - h, 9)[0] == pytest.approx(math.pi * h * h * (3 - h) / 3, rel=EXACT)
    cuts = np.linspace(-1.2, 1.2, 7)
    parts = sum(slab_volume(np.array([0.1]), r, a, b)[0] for a, b in zip(cuts[:-1], cuts[1:]))
    assert parts == pytest.approx(v, rel=EXACT)
    assert slab_volume(np.array([3.0]), r, -1, 1)[0] == 0.0


def _contacts(n, pairs, walls=()):
    i, j = (np.array(x, int) for x in zip(*pairs))
    m = len(i)
    wp = np.array(walls, int)
    return Contacts(n, i, j, np.ones(m), np.tile([0.0, 1.0, 0.0], (m, 1)), np.ones(m), wp,
                    np.array(["bottom"] * len(wp), dtype=object), np.ones(len(wp)))


def test_rattlers_removed_iteratively():
    # 0-4: complete graph (4 contacts each); 5 touches 0, 1, 6 (3: a rattler); 6 touches 5, 0, 1, 2
    # (4 at first, 3 once 5 is gone); 7 touches the wall and 3 particles (4 with the wall: kept)
    core = [(a, b) for a in range(5) for b in range(a + 1, 5)]
    pairs = core + [(0, 5), (1, 5), (0, 6), (1, 6), (2, 6), (5, 6), (1, 7), (2, 7), (3, 7)]
    c = _contacts(8, pairs, walls=[7])
    rat = rattlers(c)
    assert rat.tolist() == [False] * 5 + [True, True, False]
    chain = _contacts(10, pairs + [(7, 8), (8, 9)], walls=[7])  # 9 hangs on 8, which hangs on 7 and 9
    assert np.flatnonzero(rattlers(chain, 2)).tolist() == [8, 9]  # the frictional rule, iterated


def test_rattler_rule_follows_friction():
    from demxval.metrics.packing import min_contacts_for

    sc, _, _ = lattice()
    assert min_contacts_for(sc) == 2
    assert min_contacts_for(sc.with_changes(contact={"friction": 0.0})) == 4


def test_kinetic_energy_ratio_and_unbalanced_force():
    sc, pk, lat = lattice()
    pk.velocity[:] = [0.0, 1e-3, 0.0]
    pk.angular_velocity[:] = [0.0, 0.0, 2.0]
    m_p = 4 / 3 * math.pi * lat.r**3 * 2500.0
    ke = lat.count * (0.5 * m_p * 1e-6 + 0.5 * 0.4 * m_p * lat.r**2 * 4.0)
    net = np.zeros((lat.count, 3))
    net[:, 2] = 1e-4
    m = measure_state(sc, pk, stage="compress", net_forces=net)
    assert m["kinetic_energy"].value == pytest.approx(ke, rel=EXACT)
    assert m["kinetic_elastic_ratio"].value == pytest.approx(ke / m["elastic_energy"].value, rel=EXACT)
    force = _hertz(Y_STAR * math.sqrt(lat.r / 2), lat.delta)
    assert m["unbalanced_force_ratio"].value == pytest.approx(1e-4 / force, rel=1e-8)
    assert math.isnan(measure_state(sc, pk)["unbalanced_force_ratio"].value)
    assert "not available" in measure_state(sc, pk)["unbalanced_force_ratio"].note


def test_wall_stress_error_against_the_servo_target():
    sc, pk, _ = lattice(stress=10e3)
    pk.walls[1]["stress"] = 10.05e3
    m = measure_state(sc, pk, stage="compress")
    assert m["wall_stress_top"].value == 10.05e3
    assert m["wall_stress_error_top"].value == pytest.approx(0.005, rel=1e-12)
    assert "wall_stress_error_bottom" not in m.values()  # never servoed: no target


def test_measure_packing_from_results_uses_recorded_forces():
    sc, pk, lat = lattice()
    rows = pd.DataFrame({"step": 100, "time": 100 * sc.dt, "id": np.arange(lat.count),
                         "fx": 0.0, "fy": 2e-4, "fz": 0.0})
    res = Results("synthetic", rows, meta={}, packings={"approach": pk, "compress": pk})
    m = measure_packing(sc, res)
    force = _hertz(Y_STAR * math.sqrt(lat.r / 2), lat.delta)
    assert m["unbalanced_force_ratio"].value == pytest.approx(2e-4 / force, rel=1e-8)
    with pytest.raises(KeyError, match="no packing for stage 'hold'"):
        measure_packing(sc, res, "hold")


def test_box_volume_is_the_slab_volume_inside_and_converged_at_the_edges():
    """Spheres the lateral planes do not cut: the slab's exact caps; cut ones: the quadrature converged."""
    import demxval.metrics.packing as mp

    rng = np.random.default_rng(0)
    c, r = rng.uniform(-1, 1, (500, 3)), rng.uniform(0.2, 0.8, 500)
    v = 4 / 3 * math.pi * r**3
    wide_lo, wide_hi = np.array([-9.0, -0.3, -9.0]), np.array([9.0, 0.7, 9.0])
    assert np.allclose(mp.box_volume(c, r, wide_lo, wide_hi, 1), slab_volume(c[:, 1], r, -0.3, 0.7), rtol=0,
                       atol=EXACT * v.max())
    lo, hi = np.array([-0.5, -0.3, -0.4]), np.array([0.6, 0.7, 0.5])
    got = mp.box_volume(c, r, lo, hi, 1)
    fine = mp.box_volume(c, r, lo, hi, 1, nodes=2048)
    assert np.any(got < 0.99 * v) and np.all(np.abs(got - fine) < 2e-6 * v)  # BOX_NODES' stated accuracy


def test_affine_strain_of_a_lattice_is_its_vertical_contacts_strain():
    """A simple cubic lattice of spacing a = 2r - delta: the vertical contacts carry delta / a, the horizontal
    ones (n_y = 0) nothing, so the affine fit is delta / a exactly; with no contacts it is 0."""
    from demxval.metrics.packing import affine_strain, find_contacts

    sc, pk, lat = lattice(n=(3, 6, 3), delta=2e-7)
    assert affine_strain(find_contacts(sc, pk)) == pytest.approx(2e-7 / lat.a, rel=1e-9)
    sc, pk, lat = lattice(n=(3, 6, 3), delta=-1e-7)
    assert affine_strain(find_contacts(sc, pk)) == 0.0
