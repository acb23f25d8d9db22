"""The moduli protocol on real engines, on a packing whose answer is known: a simple cubic lattice of
80 beads between two walls. Each column is a chain of Hertz contacts in series, so its constrained
modulus follows from the overlaps alone (lateral contacts do not change to first order)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from packing_helpers import Y_STAR, lattice
from scipy.optimize import brentq

from demxval.metrics.moduli import linear_fit, shear_modulus, strain_record
from demxval.metrics.packing import find_contacts, measure_packing
from demxval.studies.packings import moduli_scene
from demxval.reports.tolerances import MODULI_ENGINES
from demxval.runner import run_scenario
from demxval.scenarios.packing import write_packing

#: a ramp over 30 wave transits with contact damping (e = 0.95): the wave's share of the stress
#: increment (1/30) rings down and the least-squares slope over 90 % of the ramp averages it to well
#: under 0.5 % (measured: 0.02 % on LAMMPS); the Hertz chain reference itself is exact
QUASI_STATIC = 5e-3


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lattice")
    spacing = 2 * 2.5e-4 - 9e-8  # the helper's radius, less the pair overlap
    prep, pk, lat = lattice(delta=9e-8, stress=55e3, shift=tuple(f * spacing for f in OFF_EDGE))
    return moduli_scene(prep, write_packing(tmp / "lattice.json", pk)), lat, tmp / "store"


def _run(scene, engine):
    sc, _, store = scene
    out = run_scenario(sc, engine, store, stage="moduli", timeout=300)
    assert out.ok, f"{out.record.status}: {out.record.message}\n{out.record.log_tail}"
    return out


def hertz_chain_secant(sc, lat, results) -> float:
    """Slope of sigma(eps) of the lattice's Hertz chains from the held state, over the measured strains."""
    rec = strain_record(sc, results)
    held = results.packings["hold"]
    c = find_contacts(sc, held)
    column = np.abs(c.normal[:, 1]) > 0.99
    d0, w0 = c.overlap[column].mean(), c.wall_overlap.mean()
    k = 4 / 3 * Y_STAR
    pp = lambda f: (f / (k * math.sqrt(lat.r / 2))) ** (2 / 3)  # noqa: E731  overlap of a pair contact at force f
    pw = lambda f: (f / (k * math.sqrt(lat.r))) ** (2 / 3)  # noqa: E731  ... of a wall contact
    gap = measure_packing(sc, results, "hold")["wall_gap"].value
    f_max = 10 * k * math.sqrt(lat.r / 2) * d0**1.5
    eps = rec.strain[int(rec.skip * len(rec.strain)):]
    sigma = [brentq(lambda f: (lat.n[1] - 1) * (pp(f) - d0) + 2 * (pw(f) - w0) - e * gap, 0.0, f_max) / lat.a**2
             for e in eps]
    return linear_fit(eps, sigma).slope


#: the lattice sits a quarter spacing off the periodic boundaries. LIGGGHTS' moving wall is an STL mesh
#: spanning exactly the periodic cross-section, and a bead whose centre lies within ~1e-5 R of the
#: mesh's boundary edge (measured: 5e-9 m still does, 5e-8 m no longer) gets a smaller wall force: with
#: the lattice's first column on x = 0 and z = 0 the top-wall overlaps spread by 31 % and M came out
#: 0.7 % high. Off the edge LIGGGHTS and LAMMPS agree to 1e-10. In a random packing a wall bead is that
#: close to an edge with a probability of ~4e-5 (docs/capabilities.md)
OFF_EDGE = (0.25, 0.0, 0.25)


@pytest.mark.parametrize("engine", [pytest.param("lammps", marks=pytest.mark.lammps),
                                    pytest.param("liggghts", marks=pytest.mark.liggghts)])
def test_lattice_constrained_modulus_is_the_hertz_chain(scene, engine, request):
    request.getfixturevalue(engine)
    sc, lat, _ = scene
    out = _run(scene, engine)
    measured = strain_record(sc, out.results).modulus
    expected = hertz_chain_secant(sc, lat, out.results)
    assert measured == pytest.approx(expected, rel=QUASI_STATIC), _wall_spread(sc, out.results)


def _wall_spread(sc, results) -> str:
    """Diagnostic: in a lattice every bead of a wall layer carries the same overlap."""
    c = find_contacts(sc, results.packings["hold"])
    parts = [f"{w}: {np.ptp(c.wall_overlap[c.wall_name == w]) / np.mean(c.wall_overlap[c.wall_name == w]):.2%}"
             for w in ("bottom", "top")]
    return "relative spread of the wall overlaps of the held lattice (0 expected): " + ", ".join(parts)


@pytest.mark.liggghts
@pytest.mark.lammps
def test_lattice_moduli_agree_between_engines(scene, liggghts, lammps):
    sc, _, _ = scene
    a, b = _run(scene, "liggghts"), _run(scene, "lammps")
    assert strain_record(sc, a.results).modulus == pytest.approx(strain_record(sc, b.results).modulus,
                                                                 rel=MODULI_ENGINES.rel)
    assert shear_modulus(sc, a.results).value == pytest.approx(shear_modulus(sc, b.results).value,
                                                               rel=MODULI_ENGINES.rel)
