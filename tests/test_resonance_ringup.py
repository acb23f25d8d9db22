"""The ring-up stepped sine (issue 20 item 4): its complex single-mode fit on a closed form, its windows, its
scenes (no engine; the CI variant runs it end to end in tests/test_resonance_study.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from demxval.metrics.peaks import fit_single_mode
from demxval.studies.resonance import RingUp, ringup_scenes


def single_mode(f, f0, q, a, b):
    """The closed form the fit models: ``A / (f0^2 - f^2 + i f f0 / Q) + B``."""
    return a / (f0 ** 2 - f ** 2 + 1j * f * f0 / q) + b


@pytest.mark.parametrize("q", [20.0, 54.0, 120.0])
def test_the_complex_fit_returns_f0_within_its_stated_uncertainty(q):
    """Noisy points of a known mode at f0 (1 +- 2 / Q): over many noise draws, f0 within 2 of its stated 1 sigma
    in >= 90 % of them (a Gaussian 95 % with a 4-dof t-correction), Q too, and the sigma itself honest (the
    spread of f0 over the draws within a factor 2 of the mean stated sigma)."""
    f0, a, b = 22739.0, 3e9 * np.exp(0.7j), 0.4 - 0.2j
    f = np.array(RingUp().frequencies(f0, q))
    exact = single_mode(f, f0, q, a, b)
    sd = 0.01 * np.abs(exact).max()
    rng = np.random.default_rng(20)
    got, stated, inside = [], [], 0
    for _ in range(200):
        y = exact + sd * (rng.normal(size=f.size) + 1j * rng.normal(size=f.size))
        p = fit_single_mode(f, y, np.full(f.size, sd))
        assert p.status == "ok", p.note
        got.append(p.frequency.value)
        stated.append(p.frequency.uncertainty)
        inside += abs(p.frequency.value - f0) <= 2.0 * p.frequency.uncertainty
    assert inside >= 180, inside
    assert 0.5 < np.std(got) / np.mean(stated) < 2.0, (np.std(got), np.mean(stated))
    assert abs(np.mean(got) / f0 - 1) < 1e-3  # unbiased to well inside the 0.3 % the study compares at


def test_the_complex_fit_is_exact_on_noiseless_points_and_refuses_too_few():
    f0, q = 19500.0, 40.0
    f = np.array(RingUp(points=7).frequencies(f0, q))
    p = fit_single_mode(f, single_mode(f, f0, q, 2e9j, 0.1))
    assert p.frequency.value == pytest.approx(f0, rel=1e-9) and p.quality.value == pytest.approx(q, rel=1e-7)
    with pytest.raises(ValueError, match=">= 5 points"):
        fit_single_mode(f[:4], single_mode(f[:4], f0, q, 2e9j, 0.1))
    with pytest.raises(ValueError, match="complex"):
        fit_single_mode(f, np.abs(single_mode(f, f0, q, 2e9j, 0.1)))


def test_ringup_windows_scale_with_q():
    r = RingUp()
    for q in (10.0, 54.0, 200.0, 500.0):
        discard, analysed = r.periods(q)
        assert discard >= 5 * q / math.pi and analysed >= max(100, 3 * q / math.pi)
        # the analysis recovers the analysed part from the stage's length (rise included), to one period
        assert analysed - 1 <= r.analysed_of(r.rise + discard + analysed) <= analysed
    f = r.frequencies(20e3, 50.0)
    assert f[0] == pytest.approx(20e3 * (1 - 2 / 50)) and f[-1] == pytest.approx(20e3 * (1 + 2 / 50)) and len(f) == 5


@pytest.mark.parametrize("bad, match", [(dict(factor=1.5), "at most the chirp"), (dict(points=4), ">= 5"),
                                        (dict(discard=3.0), ">= 5 discarded"), (dict(check_periods=200), "check_periods")])
def test_bad_ringup_protocols_are_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        RingUp(**bad)


def test_ringup_scenes_drive_one_point_each_for_the_whole_window(tmp_path):
    from demxval.scenarios.packing import write_packing
    from packing_helpers import lattice

    sc, pk, _ = lattice(n=(4, 24, 4))
    path = write_packing(tmp_path / "lattice.json", pk)
    r, q, f0 = RingUp(), 54.0, 22e3
    scenes = ringup_scenes(sc, path, f0, q, 1e-10, "ru", r)
    discard, analysed = r.periods(q)
    assert len(scenes) == r.points
    for s, f in zip(scenes, r.frequencies(f0, q)):
        drive = s.stages[-1]
        assert [st.name for st in s.stages] == ["equilibrate", "settle", "drive"]
        assert drive.walls["top"].motion.frequency == pytest.approx(f) and drive.walls["top"].motion.amplitude == 1e-10
        assert drive.duration == pytest.approx((r.rise + discard + analysed) / f)
        assert drive.walls["top"].motion.envelope.rise == pytest.approx(r.rise / f)  # the ramped onset
        assert s.probes[0].every * s.dt <= 1 / (f * r.samples_per_period)
    with pytest.raises(ValueError, match="would close"):
        ringup_scenes(sc, path, f0, q, 1.0, "ru", r)
