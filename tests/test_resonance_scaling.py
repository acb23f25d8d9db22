"""Hertzian scaling, the collapse, f(lambda/4) from M, softening and linearity, the dt against dt/2 check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from demxval.metrics.base import Measurement
from demxval.metrics.convergence import timestep_check
from demxval.metrics.resonance import (
    FREQUENCY_EXPONENT, STRAIN_EXPONENT, hertz_collapse, linearity_threshold, scaling_exponent, softening,
)
from demxval.metrics.theory.column import column_strain, quarter_wave_prediction
from demxval.reports.tolerances import LINEARITY_FREQUENCY, TIMESTEP_PEAK

STRESSES = np.array([10e3, 22e3, 55e3, 113e3])  # the paper's
Y = 65e9


def test_exact_power_laws_give_the_hertz_exponents():
    f = 20e3 * (STRESSES / 10e3) ** (1 / 6)
    e = 3e-6 * (STRESSES / 10e3) ** (2 / 3)
    fe, ee = scaling_exponent(STRESSES, f, FREQUENCY_EXPONENT), scaling_exponent(STRESSES, e, STRAIN_EXPONENT)
    assert fe.law.exponent == pytest.approx(1 / 6, abs=1e-12) and abs(fe.deviation) < 1e-12
    assert ee.law.exponent == pytest.approx(2 / 3, abs=1e-12) and ee.law.n == 4


def test_exponent_interval_covers_the_truth_at_its_confidence():
    """Four stresses with 1 % packing-to-packing scatter: the t-interval (2 dof) covers 1/6 ~95 % of the time."""
    rng = np.random.default_rng(8)
    hits = sum(scaling_exponent(STRESSES, 20e3 * (STRESSES / 1e4) ** (1 / 6) * (1 + 0.01 * rng.standard_normal(4)),
                                FREQUENCY_EXPONENT).contains_expected for _ in range(400))
    assert 0.92 * 400 <= hits <= 0.98 * 400
    wide = scaling_exponent(STRESSES, [20e3, 21e3, 30e3, 25e3], FREQUENCY_EXPONENT)
    assert wide.law.half_width > 0.1  # scatter shows as a wide interval, not as a precise wrong exponent
    with pytest.raises(ValueError, match="positive"):
        scaling_exponent(STRESSES, [1.0, -1.0, 1.0, 1.0], FREQUENCY_EXPONENT)


def test_hertzian_data_collapse():
    drive = np.array([1e-6, 1e-5, 1e-4])
    s, d = np.meshgrid(STRESSES, drive, indexing="ij")
    r = s / Y
    f = 1.7e4 * (r / r[0, 0]) ** (1 / 6) * (1 - 0.3 * np.log10(d / 1e-6) / 10)  # softening, same at each stress
    eps = 4.0 * d * (r / r[0, 0]) ** (2 / 3)
    c = hertz_collapse(f.ravel(), eps.ravel(), s.ravel(), Y, height=12e-3, density=1500.0)
    cf, ce = c.frequency.reshape(s.shape), c.strain.reshape(s.shape)
    assert np.allclose(cf, cf[0], rtol=1e-12) and np.allclose(ce, ce[0], rtol=1e-12)
    assert c.dimensionless.ravel()[0] == pytest.approx(cf[0, 0] * 12e-3 * math.sqrt(1500.0 / Y))
    with pytest.raises(ValueError, match="one shape"):
        hertz_collapse([1.0, 2.0], [1.0], [1.0, 2.0], Y)


def test_quarter_wave_prediction_from_the_modulus():
    m, phi, rho_s, ly = 0.27e9, 0.6, 2500.0, 12e-3  # NOTES.md's order of magnitude at 55 kPa
    p = quarter_wave_prediction(m, phi, rho_s, ly, d_modulus=0.01 * m, d_packing_fraction=0.003, d_height=1e-5)
    c = math.sqrt(m / (phi * rho_s))
    assert p.value == pytest.approx(c / (4 * ly), rel=1e-14) and p.unit == "Hz"
    assert p.value == pytest.approx(8839, rel=1e-3)  # NOTES.md: ~9 kHz
    assert p.uncertainty / p.value == pytest.approx(math.sqrt(0.005**2 + 0.0025**2 + (1e-5 / ly) ** 2), rel=1e-12)
    assert abs(column_strain(ly, p.value * (1 + 1e-7), c, ly)) > 1e6  # the ideal column resonates there
    three = quarter_wave_prediction(m, phi, rho_s, ly, n=2)
    assert three.value == pytest.approx(3 * p.value, rel=1e-14)
    with pytest.raises(ValueError, match="packing_fraction must be in"):
        quarter_wave_prediction(m, 1.2, rho_s, ly)


def test_linearity_threshold_brackets_the_onset():
    drive = np.array([4e-6, 1e-5, 4e-5, 1e-4, 4e-4, 1e-3])
    f = 23e3 * (1 - 30.0 * drive)  # 0.012 %, 0.03 %, 0.12 %, 0.3 %, ... below the reference
    u = np.full(6, 2.0)  # Hz, 1 sigma
    th = linearity_threshold(drive, f, u, LINEARITY_FREQUENCY.rel)
    assert th.threshold == 4e-5 and th.bracket == (1e-5, 4e-5)  # first shift above 0.1 % (and 2 sigma)
    assert th.departures[-1] == pytest.approx(-30.0 * (1e-3 - 4e-6) / (1 - 30.0 * 4e-6), rel=1e-12)
    noisy = linearity_threshold(drive, f, np.full(6, 100.0), LINEARITY_FREQUENCY.rel)
    assert noisy.threshold == 1e-3  # 66 Hz (0.3 %) and 273 Hz (1.2 %) are inside 1.96 sqrt(2) 100 Hz = 277 Hz
    assert noisy.bracket == (4e-4, 1e-3)
    flat = linearity_threshold(drive, np.full(6, 23e3), u, LINEARITY_FREQUENCY.rel)
    assert flat.threshold is None and flat.bracket == (1e-3, math.inf)
    shuffled = linearity_threshold(drive[::-1], f[::-1], u, LINEARITY_FREQUENCY.rel)
    assert shuffled.threshold == th.threshold
    with pytest.raises(ValueError, match="distinct drive strains"):
        linearity_threshold([1e-6, 1e-6], [1.0, 1.0], [0.1, 0.1], 1e-3)


def test_softening_summary():
    drive = np.array([4e-6, 4e-5, 4e-4, 4e-3])
    f = 23e3 * (1 - 0.01 * np.log10(drive / 4e-6))
    s = softening(drive, f)
    assert s.slope == pytest.approx(-0.01, rel=1e-9) and s.shift == pytest.approx(-0.03, rel=1e-12)


def test_timestep_check_verdicts():
    fine = Measurement("resonance_frequency", 23000.0, "Hz", 1.0)
    ok = timestep_check(Measurement("resonance_frequency", 23005.0, "Hz", 1.0), fine, TIMESTEP_PEAK.rel)
    assert ok.verdict == "converged" and ok.converged and ok.difference == pytest.approx(5 / 23000)
    assert ok.uncertainty == pytest.approx(math.sqrt(2) / 23000)
    bad = timestep_check(Measurement("resonance_frequency", 23050.0, "Hz", 1.0), fine, TIMESTEP_PEAK.rel)
    assert bad.verdict == "not converged"
    vague = timestep_check(Measurement("resonance_frequency", 23005.0, "Hz", 20.0), fine, TIMESTEP_PEAK.rel)
    assert vague.verdict == "inconclusive"  # 0.02 % +- 0.12 %: the fits cannot resolve 0.1 %
    with pytest.raises(ValueError, match="compare like with like"):
        timestep_check(Measurement("quality_factor", 6.0, "1", 0.1), fine, TIMESTEP_PEAK.rel)
    assert TIMESTEP_PEAK.rel == 1e-3  # the bound
