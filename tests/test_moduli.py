"""Moduli from synthetic stage records, effective medium theory, the power-law fit, the moduli scenes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from packing_helpers import lattice, moduli_results

from demxval.metrics.moduli import (
    EMT_EXPONENT, constrained_modulus, from_youngs_poisson, isotropic_moduli, linear_fit, measure_moduli,
    paper_reference, power_law, shear_modulus, strain_record,
)
from demxval.metrics.theory.emt import bulk_modulus, digby, walton
from demxval.studies.packings import ModuliProtocol, moduli_scene, plan_moduli, servo_of
from demxval.scenarios.packing import write_packing

M_TRUE, G_TRUE = 2.7e8, 5.0e7


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    sc, pk, _ = lattice()
    path = write_packing(tmp_path_factory.mktemp("pk") / "lattice-compress.json", pk)
    return sc, pk, moduli_scene(sc, path)


def test_moduli_scene_stages_follow_the_protocol(scene):
    prep, pk, sc = scene
    assert [st.kind for st in sc.stages] == ["relax", "strain", "relax", "shear"]
    plan = plan_moduli(prep, pk)
    strain = sc.stages[1].walls["top"].motion
    assert strain.velocity * sc.stages[1].duration / plan.gap == pytest.approx(plan.strain, rel=1e-12)
    assert plan.strain == pytest.approx(ModuliProtocol().strain_fraction * plan.overlap_ratio)
    # quasi-static: the wave amplitude rho c v is 1/transits of the stress increment M eps
    assert sc.stages[3].walls["top"].motion.tangential_velocity[0] > 0
    assert sc.stages[0].walls["top"].servo == servo_of(prep)[1]
    assert sc.sources[-1]["file"] == "lattice-compress.json" and sc.sources[-1]["velocities"] == "zero"
    assert len(sc.particles) == len(pk.radius) and sc.wall("top").offset == pk.walls[1]["point"][1]
    assert {"stages", "wall.servo", "wall.motion", "wall.shear", "stage.until"} <= sc.features()


def test_packing_scene_seeds_are_deterministic():
    from demxval.studies.packings import packing_scene

    prep = packing_scene("smoke", "55kpa", 7)
    assert prep.meta.name == "oedo-smoke-55kpa-s7" and prep.sources[0]["seed"] == 7
    assert packing_scene("smoke", "55kpa", 7).content_hash() == prep.content_hash()  # deterministic
    assert packing_scene("smoke", "55kpa", 8).content_hash() != prep.content_hash()


def test_constrained_and_shear_modulus_exact_on_a_linear_record(scene):
    _, _, sc = scene
    res = moduli_results(sc, M_TRUE, G_TRUE, 55e3)
    m, g = constrained_modulus(sc, res), shear_modulus(sc, res)
    assert m.value == pytest.approx(M_TRUE, rel=1e-7)  # strain from positions: h0 rounding only
    assert g.value == pytest.approx(G_TRUE, rel=1e-9)
    assert m.uncertainty < 1e-6 * M_TRUE and g.uncertainty < 1e-6 * G_TRUE


def test_moduli_with_noise_within_their_uncertainty(scene):
    _, _, sc = scene
    hits = 0
    for seed in range(20):
        res = moduli_results(sc, M_TRUE, G_TRUE, 55e3, noise=30.0, seed=seed)
        m, g = constrained_modulus(sc, res), shear_modulus(sc, res)
        hits += abs(m.value - M_TRUE) <= m.uncertainty
        hits += abs(g.value - G_TRUE) <= g.uncertainty
    assert hits >= 34  # a 95 % interval (or wider) covers the truth in >= 34 of 40 trials


def test_curved_record_widens_the_uncertainty(scene):
    _, _, sc = scene
    eps = plan_moduli(scene[0], scene[1]).strain
    straight = strain_record(sc, moduli_results(sc, M_TRUE, G_TRUE, 55e3))
    curved = strain_record(sc, moduli_results(sc, M_TRUE, G_TRUE, 55e3, curvature=-0.2 / eps))
    assert curved.uncertainty > 1e3 * straight.uncertainty
    assert curved.halves[0] > curved.halves[1]  # softening: the second half is flatter


def test_isotropic_moduli_round_trip():
    e, nu = 1.36e8, 0.39
    m, g = from_youngs_poisson(e, nu)
    e2, nu2 = isotropic_moduli(m, g, 0.01 * m, 0.01 * g)
    assert e2.value == pytest.approx(e, rel=1e-12) and nu2.value == pytest.approx(nu, rel=1e-12)
    assert 0 < e2.uncertainty < 0.02 * e and 0 < nu2.uncertainty < 0.05
    assert math.isnan(isotropic_moduli(1.0, 2.0)[0].value)


def test_paper_references():
    ref = paper_reference(55e3)
    assert ref["youngs_modulus"] == 1.36e8 and ref["poisson_ratio"] == 0.39
    assert ref["constrained_modulus"] == pytest.approx(1.36e8 * 0.61 / (1.39 * 0.22))
    assert paper_reference(113e3)["youngs_modulus"] == 1.66e8
    assert paper_reference(10e3) is None


def test_measure_moduli_gives_e_and_nu(scene):
    _, _, sc = scene
    e, nu = 1.36e8, 0.39
    m, g = from_youngs_poisson(e, nu)
    out = {x.name: x for x in measure_moduli(sc, moduli_results(sc, m, g, 55e3))}
    assert out["youngs_modulus"].value == pytest.approx(e, rel=1e-6)
    assert out["poisson_ratio"].value == pytest.approx(nu, rel=1e-6)


def test_walton_matches_the_rock_physics_handbook_form():
    phi, z, p, y, nu = 0.6, 6.0, 55e3, 65e9, 0.25
    mu, lam = y / (2 * (1 + nu)), y * nu / ((1 + nu) * (1 - 2 * nu))
    a = (1 / mu - 1 / (mu + lam)) / (4 * math.pi)
    b = (1 / mu + 1 / (mu + lam)) / (4 * math.pi)
    k = (3 * phi**2 * z**2 * p / (math.pi**4 * b**2)) ** (1 / 3) / 6  # Mavko et al. 5.4, porosity 1 - phi
    rough, smooth = walton(phi, z, p, y, nu, "rough"), walton(phi, z, p, y, nu, "smooth")
    assert rough.bulk == pytest.approx(k, rel=1e-12) and smooth.bulk == rough.bulk
    assert rough.shear == pytest.approx(0.6 * k * (5 * b + a) / (2 * b + a), rel=1e-12)
    assert smooth.shear == pytest.approx(0.6 * k, rel=1e-12) and smooth.poisson == pytest.approx(0.25)
    y_star = y / (2 * (1 - nu**2))
    assert k == pytest.approx((z**2 * phi**2 * y_star**2 * p / (18 * math.pi**2)) ** (1 / 3), rel=1e-12)


def test_digby_brackets_walton_and_scales_as_cube_root():
    args = (0.6, 6.0, 55e3, 65e9, 0.25)
    assert digby(*args, bonded=0.0).shear == pytest.approx(walton(*args, contact="smooth").shear, rel=1e-12)
    assert digby(*args, bonded=1.0).shear == pytest.approx(walton(*args, contact="rough").shear, rel=1e-12)
    assert digby(*args).bulk == pytest.approx(walton(*args).bulk, rel=1e-12)
    ratio = bulk_modulus(0.6, 6.0, 8 * 55e3, 65e9, 0.25) / bulk_modulus(*args)
    assert ratio == pytest.approx(2.0, rel=1e-12)
    with pytest.raises(ValueError, match="pressure"):
        walton(0.6, 6.0, -1.0, 65e9, 0.25)


def test_power_law_exponent_and_interval():
    s = np.array([10e3, 22e3, 55e3, 113e3])
    exact = power_law(s, 3e6 * s ** EMT_EXPONENT)
    assert exact.exponent == pytest.approx(1 / 3, rel=1e-12) and exact.half_width < 1e-12
    rng = np.random.default_rng(3)
    noisy = power_law(s, 3e6 * s ** (1 / 3) * (1 + 0.03 * rng.standard_normal(4)))
    assert noisy.contains(1 / 3) and 0 < noisy.half_width < 0.2
    # with 4 points the interval uses t(0.975, 2) = 4.30, not 1.96
    fit = linear_fit(np.log(s), np.log(3e6 * s ** (1 / 3) * (1 + 0.03 * np.random.default_rng(3).standard_normal(4))))
    assert noisy.half_width == pytest.approx(4.302652729911275 * fit.stderr, rel=1e-9)
