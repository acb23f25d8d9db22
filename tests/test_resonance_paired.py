"""The paired stress path of the resonance study: its scene and its refusals (no engine), the pooled exponent,
then the smallest path end to end on LIGGGHTS."""

from __future__ import annotations

import math

import numpy as np
import pytest

from runs_helpers import strict_json

from demxval.metrics.resonance import FREQUENCY_EXPONENT, pooled_exponent
from demxval.scenarios.packing import write_packing
from demxval.studies.resonance import (CHIRP, ProbeProtocol, broadband_scene, paired_scene, path_labels, ramp_plan,
                                       wave_speed)
from packing_helpers import lattice

#: the lattice scene's servo stress (packing_helpers.lattice) and a path up and back
STRESSES = {"a": 55e3, "b": 110e3}
PATH = ("a", "b", "a")


@pytest.fixture(scope="module")
def lattice_packing(tmp_path_factory):
    sc, pk, _ = lattice(n=(4, 24, 4))
    return sc, write_packing(tmp_path_factory.mktemp("lattice") / "lattice.json", pk)


def test_a_paired_path_is_one_scene_with_every_stage_named_by_its_stress(lattice_packing):
    sc, path = lattice_packing
    p = paired_scene(sc, path, CHIRP, PATH, "paired-test", stresses=STRESSES)
    labels = path_labels(PATH)
    assert labels == ["a", "b", "a-back"]
    want = ["equilibrate-a", "settle-a", "chirp-a", "ringdown-a"]
    for label in labels[1:]:
        want += [f"ramp-{label}", f"equilibrate-{label}", f"settle-{label}", f"chirp-{label}", f"ringdown-{label}"]
    assert [st.name for st in p.stages] == want
    stage = {st.name: st for st in p.stages}
    # the chirp and the equilibration at each stress are the broadband scene's, under the servo at that stress
    bb = broadband_scene(sc, path, CHIRP, "bb")
    for label, sigma in (("a", 55e3), ("b", 110e3), ("a-back", 55e3)):
        servo = stage[f"chirp-{label}"].walls["bottom"].servo
        assert servo.stress == sigma and servo.k == pytest.approx(bb.stages[2].walls["bottom"].servo.k * 55e3 / sigma)
        assert stage[f"chirp-{label}"].walls["top"].motion == bb.stages[2].walls["top"].motion
        assert stage[f"equilibrate-{label}"].duration == bb.stages[0].duration
        assert stage[f"equilibrate-{label}"].drag == bb.stages[0].drag
    # the ramp's speed limit keeps the wave it can launch to ramp_wave of the target
    rho, c, _ = wave_speed(sc, path)
    for label, sigma, start in (("b", 110e3, 55e3), ("a-back", 55e3, 110e3)):
        sv = stage[f"ramp-{label}"].walls["bottom"].servo
        c_max = c * max(start, sigma) ** (1 / 6) / 55e3 ** (1 / 6)
        assert rho * c_max * sv.max_velocity == pytest.approx(ProbeProtocol().ramp_wave * sigma)
        assert sv.stress == sigma and sv.k == pytest.approx(sv.max_velocity / sigma)


def test_a_step_the_servo_cannot_reach_is_refused_before_anything_runs(lattice_packing):
    sc, path = lattice_packing
    (step,) = ramp_plan(sc, path, ("a", "b"), stresses=STRESSES)
    # the wall travel the step needs against what the speed limit allows: l_y d_sigma / M ~ v_max x (time)
    assert step.travel < step.max_velocity * step.needed
    short = ProbeProtocol(ramp=step.needed / 2)
    with pytest.raises(ValueError, match=r"ramp = .* the step to b \(55000 -> 110000 Pa\) needs"):
        paired_scene(sc, path, CHIRP, ("a", "b"), "paired-test", short, stresses=STRESSES)
    ramp_plan(sc, path, ("a", "b"), ProbeProtocol(ramp=step.needed * 1.01), stresses=STRESSES)  # enough: accepted
    with pytest.raises(ValueError, match="starts at 110000 Pa, but the packing"):
        ramp_plan(sc, path, ("b", "a"), stresses=STRESSES)
    with pytest.raises(ValueError, match=r"unknown: \['c'\]"):
        ramp_plan(sc, path, ("a", "c"), stresses=STRESSES)
    with pytest.raises(ValueError, match="ramp_wave = 1.5"):
        ramp_plan(sc, path, ("a", "b"), ProbeProtocol(ramp_wave=1.5), stresses=STRESSES)


def test_the_protocols_conditioning_runs_at_every_stress(lattice_packing):
    """The protocol's Conditioning (a condition stage, then a rest) before each stress's chirp, once each,
    checked against the packing as the probe scene checks it."""
    from demxval.scenarios.probing import Conditioning

    sc, path = lattice_packing
    cond = Conditioning(strain=1e-6, final_strain=1e-10, cycles=2, ramp_cycles=2, rest=1e-5)
    p = paired_scene(sc, path, CHIRP, PATH, "paired-test", ProbeProtocol(condition=cond), stresses=STRESSES)
    names, stage = [st.name for st in p.stages], {st.name: st for st in p.stages}
    own = [st["name"] for st in cond.stages(1e-2, {"stress": 55e3, "max_velocity": 0.2}, "top", "bottom", p.dt)]
    for label in path_labels(PATH):
        at = names.index(f"chirp-{label}")
        assert names[at - len(own):at] == [f"{n}-{label}" for n in own]
        for n in own:
            assert stage[f"{n}-{label}"].walls["bottom"].servo == stage[f"chirp-{label}"].walls["bottom"].servo
    assert len(names) == len(set(names)) and not set(own) & set(names)  # the probe scene's own insertion is not added
    for bad, match in (({"strain": 0.01}, "would open a gap"), ({"final_strain": 1e-7}, "final_strain = 1e-07")):
        with pytest.raises(ValueError, match=match):
            paired_scene(sc, path, CHIRP, PATH, "paired-test", ProbeProtocol(condition=cond.model_copy(update=bad)),
                         stresses=STRESSES)


def test_the_softening_sweep_chirps_louder_at_every_stress_up_the_path(lattice_packing):
    """The sweep's chirps follow each stress's own chirp, up the path only, at the multiples asked, and a sweep
    that is not ascending, not above 1x or large enough to open a gap at the wall is refused."""
    from demxval.metrics.resonance import label_amplitude, label_tag, paired_labels

    sc, path = lattice_packing
    p = paired_scene(sc, path, CHIRP, PATH, "paired-test", stresses=STRESSES, amplitudes=(3.0, 10.0))
    stage = {st.name: st for st in p.stages}
    assert paired_labels(p) == ["a", "a-x3", "a-x10", "b", "b-x3", "b-x10", "a-back"]
    assert [label_amplitude(x) for x in paired_labels(p)] == [1, 3, 10, 1, 3, 10, 1]
    assert [label_tag(x) for x in paired_labels(p)] == ["a", "a", "a", "b", "b", "b", "a"]
    names = [st.name for st in p.stages]
    assert names.index("chirp-a-x10") < names.index("ramp-b")  # the next stress follows the largest chirp
    for label, m in (("a-x3", 3), ("b-x10", 10)):
        own = stage[f"chirp-{label_tag(label)}"]
        louder = stage[f"chirp-{label}"]
        assert louder.walls["top"].motion.chirp.velocity_amplitude == pytest.approx(
            m * own.walls["top"].motion.chirp.velocity_amplitude)
        assert louder.walls["bottom"].servo == own.walls["bottom"].servo
        assert f"ringdown-{label}" in stage
    # scaled by (sigma / sigma_0)^(2/3): the same Hertz-rescaled strain at every stress, the label unchanged
    q = paired_scene(sc, path, CHIRP, PATH, "paired-test", stresses=STRESSES, amplitudes=(3.0,), sweep_exponent=2 / 3)
    qs = {st.name: st for st in q.stages}
    assert qs["chirp-b-x3"].walls["top"].motion.chirp.velocity_amplitude == pytest.approx(
        3 * 2 ** (2 / 3) * qs["chirp-b"].walls["top"].motion.chirp.velocity_amplitude)
    assert qs["chirp-a-x3"].walls["top"].motion.chirp.velocity_amplitude == pytest.approx(
        3 * qs["chirp-a"].walls["top"].motion.chirp.velocity_amplitude)
    for bad, match in (((10.0, 3.0), "ascending"), ((1.0,), "each > 1"), ((3.0, 3.0), "distinct"),
                       ((1e6,), "would open a gap")):
        with pytest.raises(ValueError, match=match):
            paired_scene(sc, path, CHIRP, PATH, "paired-test", stresses=STRESSES, amplitudes=bad)
    for bad in (float("nan"), -2 / 3):  # the sweep's stress scaling: finite, not shrinking up the path
        with pytest.raises(ValueError, match="paired_sweep_exponent"):
            paired_scene(sc, path, CHIRP, PATH, "paired-test", stresses=STRESSES, amplitudes=(3.0,), sweep_exponent=bad)


def test_hertzian_softening_curves_collapse_and_others_do_not():
    """paired_collapse on curves built to follow Hertz (f ~ sigma^(1/6) g(eps / sigma^(2/3)), g a power law: one
    straight line in log-log once rescaled) collapses to the round-off, and the same curves with a wrong stress exponent of the frequency do not."""
    import pandas as pd

    from demxval.metrics.resonance import hertz_collapse, paired_collapse

    y, rows = 65e9, []
    for sigma in (10e3, 22e3, 55e3, 113e3):
        for m, base in ((1.0, 1e-7), (3.0, 3e-7), (10.0, 1e-6)):
            eps = base * (sigma / 10e3) ** (2 / 3)
            for name, exponent in (("hertz", 1 / 6), ("steeper", 0.3)):
                s = (sigma / y)
                f = 2e6 * s ** exponent * (eps / s ** (2 / 3) / 1e-4) ** -0.02  # a softening power law
                c = hertz_collapse([f], [eps], [sigma], y)
                rows.append({"engine": "e", "seed": name, "stress_Pa": sigma, "amplitude": m, "frequency_Hz": f,
                             "local_strain": eps, "f_scaled_Hz": c.frequency[0], "strain_scaled": c.strain[0],
                             "vs_own_chirp": 0.0})
    out = paired_collapse(pd.DataFrame(rows)).set_index("seed")
    assert out.loc["hertz", "spread_scaled"] < 1e-9 < out.loc["hertz", "spread_raw"]
    assert out.loc["hertz", "linear_spread_scaled"] < 1e-9
    assert out.loc["steeper", "spread_scaled"] > 0.05 and out.loc["steeper", "linear_spread_scaled"] > 0.1


def test_the_pooled_exponent_leaves_each_packings_prefactor_out_of_the_slope():
    """Three packings whose prefactors scatter by 5 % and whose points scatter by 0.1 % about sigma^0.2: the
    pooled slope is within its interval of 0.2 and the interval is narrower than a plain fit through every point."""
    from demxval.metrics.resonance import scaling_exponent

    rng = np.random.default_rng(7)
    sigma = np.array([10e3, 22e3, 55e3, 113e3])
    groups = [(sigma, a * sigma ** 0.2 * (1 + 1e-3 * rng.standard_normal(4))) for a in (1.0, 1.05, 0.95)]
    fit = pooled_exponent(groups, FREQUENCY_EXPONENT)
    lo, hi = fit.law.interval
    assert lo < 0.2 < hi and fit.law.n == 12 and not fit.contains_expected
    plain = scaling_exponent(np.concatenate([g[0] for g in groups]), np.concatenate([g[1] for g in groups]),
                             FREQUENCY_EXPONENT)
    assert hi - lo < (plain.law.interval[1] - plain.law.interval[0]) / 5
    with pytest.raises(ValueError, match="more points than packings"):
        pooled_exponent([(sigma[:2], sigma[:2])], FREQUENCY_EXPONENT)


# ----------------------------------------------------------------------------- the smallest path, a real engine
@pytest.mark.slow
def test_the_smallest_paired_path_end_to_end(tmp_path, liggghts):
    """One smoke packing 10 -> 22 -> 10 kPa, a 10x chirp after each stress's own, in one LIGGGHTS run (a short
    chirp, faster ramps: ~140k steps with
    the broadband run, ~40 s of engine time on an idle core), beside the same packing's own broadband run at 10 kPa: every run ok, each stress's 3 lambda/4 named by
    its shape in its own window of the one record, the path's first peak the broadband run's (the same stages),
    the 22 kPa peak above it, the return and its table written."""
    from demxval.matrix import run_matrix
    from demxval.reports.resonance import write_resonance_report
    from demxval.scenarios.probing import Broadband
    from demxval.studies.resonance import ResonancePlan, run_resonance

    chirp = Broadband(start=3e3, stop=60e3, duration=0.8e-3, ringdown=0.25e-3, velocity_amplitude=1e-4,
                      sample_every=20)
    # ramp_wave 0.2: ramps ~7x shorter than the study's (the structure is under test here, not the wave's size)
    protocol = ProbeProtocol(shape_layers=6, equilibrate=0.3e-3, ramp_wave=0.2)
    plan = ResonancePlan("smoke", ("10kpa",), chirp, halve_dt="none", restress=False, moduli=False, stepped=None,
                         continuous_on=(), linearity=(), mode_periods=0, protocol=protocol, paired=(1,),
                         path=("10kpa", "22kpa", "10kpa"), paired_amplitudes=(10.0,))
    store = tmp_path / "store"

    def run_cells(cells, timeout=None, expected=()):
        return run_matrix(cells, store, timeout or 600, yes=True, quiet=True)

    probed = run_resonance(["liggghts"], run_cells, store, plan)
    write_resonance_report(probed, ["liggghts"], tmp_path / "out")
    data = strict_json(tmp_path / "out" / "results.json")
    assert {r["status"] for r in data["runs"]} == {"ok"}, data["runs"]
    assert {r["role"] for r in data["runs"]} >= {"paired:s1", "broadband"}
    three = {r["step"]: r for r in data["paired_peaks"] if r["mode"] == "3 lambda/4"}
    assert set(three) == {"10kpa", "10kpa-x10", "22kpa", "22kpa-x10", "10kpa-back"}
    assert all(math.isfinite(r["frequency_Hz"]) for r in three.values()), three
    own = next(p for p in data["peaks"] if p["role"] == "broadband" and p["mode"] == "3 lambda/4")
    # the path's first stress runs the broadband scene's stages; the servo's gain is the same number written
    # otherwise (k sigma / sigma), so the two records differ by round-off only
    assert three["10kpa"]["frequency_Hz"] == pytest.approx(own["frequency_Hz"], rel=1e-3)
    assert three["22kpa"]["frequency_Hz"] > three["10kpa"]["frequency_Hz"]
    (back,) = [r for r in data["paired_control"] if r["mode"] == "3 lambda/4"]
    assert back["step"] == "10kpa-back" and math.isfinite(back["returned"])
    # the softening sweep (one chirp at 10x after each stress's own, up the path): Fig. 3's points, the louder
    # chirp's local strain several times the path's own (10x the drive, less what the softer peak gives back)
    soft = {(r["stress_Pa"], r["amplitude"]): r for r in data["paired_softening"]}
    assert set(soft) <= {(10e3, 1.0), (10e3, 10.0), (22e3, 1.0), (22e3, 10.0)} and (10e3, 10.0) in soft, soft
    for sigma in (10e3, 22e3):
        if (sigma, 10.0) in soft and (sigma, 1.0) in soft:
            assert soft[(sigma, 10.0)]["local_strain"] > 3 * soft[(sigma, 1.0)]["local_strain"]
            assert soft[(sigma, 10.0)]["drive_strain"] > 9 * soft[(sigma, 1.0)]["drive_strain"]
    assert [r["seed"] for r in data["paired_collapse"]] == ["s1"]
