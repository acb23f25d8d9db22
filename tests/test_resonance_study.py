"""The resonance study: its scenes (no engine), then the CI variant end to end on the real engines."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from runs_helpers import strict_json

from demxval.scenarios import ScenarioError
from demxval.scenarios.probing import Sweep, check_probe
from demxval.studies.resonance import (CHIRP, ProbeProtocol, at_timestep_fraction, broadband_scene, every_for,
                                       mode_scene, probe_scene, sweep_scenes)
from packing_helpers import lattice
from demxval.scenarios.packing import write_packing


@pytest.fixture(scope="module")
def lattice_packing(tmp_path_factory):
    """A lattice packing and its scene (a servo stage: the probe takes the servo's gain and speed limit)."""
    sc, pk, lat = lattice(n=(4, 24, 4))
    folder = tmp_path_factory.mktemp("lattice")
    path = write_packing(folder / "lattice.json", pk)
    return sc, path


def test_probe_scene_loads_at_rest_equilibrates_then_drives(lattice_packing):
    sc, path = lattice_packing
    bb = broadband_scene(sc, path, CHIRP, "bb-test")
    names = [st.name for st in bb.stages]
    assert names == ["equilibrate", "settle", "chirp", "ringdown"]
    eq = bb.stages[0]
    assert eq.drag == ProbeProtocol().equilibrate_drag and eq.walls["bottom"].servo is not None
    assert bb.stages[2].walls["top"].motion.chirp.velocity_amplitude == CHIRP.velocity_amplitude
    assert all(st.walls["bottom"].servo is not None for st in bb.stages)  # the servo holds the stress throughout
    assert bb.probes[0].kind == "layers" and len(bb.probes[0].layers) == 2
    assert all(p == (0.0, 0.0, 0.0) for p in (q.velocity for q in bb.particles))  # loaded at rest


def test_a_sweep_expands_into_runs_or_one_run(lattice_packing):
    sc, path = lattice_packing
    sw = dict(start="20 kHz", stop="24 kHz", step="1 kHz", periods=10, discard=4, drive_strain=1e-7)
    runs = sweep_scenes(sc, path, Sweep(**sw), "sw")
    assert [r.meta.name for r in runs] == [f"sw-f{f}000hz" for f in range(20, 25)]
    assert all(r.stages[-1].kind == "drive" and r.stages[-1].duration == pytest.approx(10 / f)
               for r, f in zip(runs, (20e3, 21e3, 22e3, 23e3, 24e3)))
    (one,) = sweep_scenes(sc, path, Sweep(**sw, mode="continuous"), "sw")
    assert [st.name for st in one.stages[2:]] == [f"drive-f{f}000hz" for f in range(20, 25)]
    assert one.probes[0].every == every_for(one.dt, 24e3, 50)


def test_bad_sweeps_are_refused_before_anything_runs(lattice_packing):
    sc, path = lattice_packing
    base = dict(start="20 kHz", stop="24 kHz", step="1 kHz", periods=10, discard=4)
    with pytest.raises(ValueError, match="a period holds only"):
        sweep_scenes(sc, path, Sweep(**base, drive_strain=1e-7, samples_per_period=10_000), "sw")
    with pytest.raises((ValueError, ScenarioError), match="would close"):
        sweep_scenes(sc, path, Sweep(**base, amplitude="1 m"), "sw")
    with pytest.raises(ValueError, match="a sweep needs a driven wall"):
        check_probe(sc, "lid", "bottom", 2e4, 50, 1e-9)


def test_dt_halved_keeps_the_sampling_in_time(lattice_packing):
    sc, path = lattice_packing
    bb = broadband_scene(sc, path, CHIRP, "bb-test")
    half = at_timestep_fraction(bb, 0.5)
    assert half.dt == pytest.approx(bb.dt / 2)
    assert half.probes[0].every * half.dt == pytest.approx(bb.probes[0].every * bb.dt)
    assert half.meta.name == "bb-test-dt0.5"


def test_every_probe_records_the_shape_layers_wall_to_wall(lattice_packing):
    """The pair, and 11 equal layers tiling the height (the mode profile's too), one rattler set for both."""
    sc, path = lattice_packing
    for scene in (broadband_scene(sc, path, CHIRP, "bb-test"), mode_scene(sc, path, 23e3, 1e-9, 8, "mode")):
        pair, shape = scene.probes
        assert len(pair.layers) == 2 and len(shape.layers) == ProbeProtocol().shape_layers
        assert [x.center_fraction for x in shape.layers] == pytest.approx((np.arange(11) + 0.5) / 11)
        assert sum(2 * x.half_width_fraction for x in shape.layers) == pytest.approx(1.0)
        assert pair.exclude == shape.exclude == ()  # a pressed lattice has no rattler
        assert shape.every == pair.every
    assert mode_scene(sc, path, 23e3, 1e-9, 8, "mode").stages[-1].walls["top"].motion.frequency == 23e3


def test_rattlers_are_left_out_of_every_layer(lattice_packing, tmp_path):
    """A bead moved off its neighbours (no contact) is a rattler: neither the pair nor a shape layer holds it."""
    from demxval.scenarios.layers import resolve
    from demxval.scenarios.packing import read_packing
    from demxval.studies.resonance import rattler_indices

    sc, path = lattice_packing
    pk = read_packing(path)
    lone = int(np.argmin(np.abs(pk.position[:, 1] - np.median(pk.position[:, 1]))))
    pk.position[lone, 0] += 0.3 * pk.radius[lone]  # into the gap beside it: off its four lateral neighbours ...
    pk.radius[lone] *= 0.5  # ... and small enough to touch nothing
    moved = write_packing(tmp_path / "rattler.json", pk)
    assert lone in rattler_indices(sc, moved)
    bb = broadband_scene(sc, moved, CHIRP, "bb-rattler")
    assert lone in bb.probes[0].exclude and bb.probes[0].exclude == bb.probes[1].exclude
    assert all(lone not in m for p in bb.probes for m in resolve(bb, p)[1])


def test_too_many_shape_layers_are_refused_before_anything_runs(lattice_packing):
    sc, path = lattice_packing
    with pytest.raises(ValueError, match="fewer than min_layer_particles = 20"):
        broadband_scene(sc, path, CHIRP, "bb", ProbeProtocol(shape_layers=24))
    with pytest.raises(ValueError, match="a mode shape needs >= 3 layers"):
        broadband_scene(sc, path, CHIRP, "bb", ProbeProtocol(shape_layers=2))


# ----------------------------------------------------------------------------- the CI variant, real engines
@pytest.mark.slow
def test_resonance_ci_study_end_to_end(tmp_path, liggghts, lammps, yade):
    """Smoke packings at two stresses, broadband (and dt/2) on every engine, the ring-up stepped sine:
    every run ok (pybullet: unsupported, periodic), the report written, peaks named on every engine,
    the dt/2 check converged, LIGGGHTS and LAMMPS (the same contact code family) agreeing on the same
    packing within the engines' tolerance."""
    from demxval.studies import run_study

    out = tmp_path / "report"
    run_study("resonance-ci", out, tmp_path / "store", engines=["liggghts", "lammps", "yade", "pybullet"],
              timeout=900, yes=True, quiet=True)
    data = strict_json(out / "results.json")
    runs = data["runs"]
    assert {r["status"] for r in runs if r["engine"] != "pybullet"} == {"ok"}, [r for r in runs if r["status"] != "ok"]
    assert {r["status"] for r in runs if r["engine"] == "pybullet"} == {"unsupported"}
    named = {(p["engine"], p["tag"]) for p in data["peaks"] if p["role"] == "broadband" and p["frequency_Hz"] == p["frequency_Hz"]}
    assert {e for e, _ in named} == {"liggghts", "lammps", "yade"}
    conv = data["timestep_convergence"]
    assert conv and all(c["verdict"] == "converged" for c in conv), conv
    ll = [r for r in data["engine_agreement"] if r["engine"] == "lammps" and r["tag"] == "10kpa"]
    assert ll and all(r["verdict"] == "agree" for r in ll), ll
    assert data["broadband_ratio"]["ratio_probe"] > 400
    _check_ringup(data)
    assert (out / "report.html").read_text().count("<img") >= 1
    _check_normal_modes(data, out, tmp_path)


def _check_ringup(data: dict) -> None:
    """The ring-up stepped sine (issue 20 item 4) on LIGGGHTS and LAMMPS: a complex fit with a finite f0 and
    uncertainty on each, a row against broadband stating the 0.3 % target and the measured difference, and
    the 40-period window's change beside it (the numbers are the report's, not asserted to agree here)."""
    from demxval.reports.tolerances import BROADBAND_STEPPED, STEPPED_WINDOW

    ru = data["ringup_peaks"]
    assert {r["engine"] for r in ru} == {"liggghts", "lammps"}, ru
    assert all(r["status"] == "ok" and r["frequency_sd_Hz"] > 0 and round(r["periods"]) >= 100 for r in ru), ru
    rows = [r for r in data["broadband_vs_stepped"] if str(r["stepped"]).startswith("ring-up")]
    assert {r["engine"] for r in rows} == {"liggghts", "lammps"}, rows
    for r in rows:
        assert r["tolerance"] == BROADBAND_STEPPED.rel and r["window_tolerance"] == STEPPED_WINDOW.rel
        assert np.isfinite(r["relative_difference"]) and np.isfinite(r["window_change"]), r


def _check_normal_modes(data: dict, out: Path, tmp_path: Path) -> None:
    """The eigen-solve on the engine-made smoke packings (issue 19, item 2): the prediction present and finite
    at every stress, the axial modes ordered, each engine's 3 lambda/4 within NORMAL_MODE_TARGET of it (free
    mode or the damped prediction with the servo's dashpot) or the row naming why, the solve cheaper than one
    broadband run, and a second report reading the kept prediction back instead of solving again."""
    from demxval.metrics.resonance import NORMAL_MODE_TARGET
    from demxval.studies import run_study

    nm = data["normal_modes"]
    assert {r["tag"] for r in nm} == {"10kpa", "55kpa"} and not [r for r in nm if r["verdict"] == "not measured"
                                                                   and "not computed" in str(r.get("note"))], nm
    for tag in ("10kpa", "55kpa"):
        free = {r["mode"]: r["computed_free_Hz"] for r in nm if r["tag"] == tag}
        fixed = {r["mode"]: r["computed_fixed_Hz"] for r in nm if r["tag"] == tag}
        assert all(np.isfinite(list(free.values()))) and len(free) == 3, free
        assert free["lambda/4"] < free["3 lambda/4"] < free["5 lambda/4"], free
        assert all(free[m] < fixed[m] for m in free), (free, fixed)  # holding the servo wall stiffens every mode
    three = [r for r in nm if r["mode"] == "3 lambda/4" and r["engine"]]
    assert {r["engine"] for r in three} == {"liggghts", "lammps", "yade"}
    for r in three:
        near = min(abs(r["relative_difference"]), abs(r["vs_damped"]))
        assert near <= NORMAL_MODE_TARGET or (r["verdict"] != "agree" and r["note"]), r
    for c in data["normal_mode_cost"]:  # reported beside the runs; how it compares is bench/bench_network.py's
        assert c["eigen_total_s"] > 0 and all(v > 0 for k, v in c.items() if k.startswith("broadband_")), c
    assert {r["tag"] for r in data["q"]} == {"10kpa", "55kpa"}
    kept = sorted((tmp_path / "store" / ".derived" / "normal-modes").glob("*.pickle"))
    assert len(kept) == 2
    stamps = [p.stat().st_mtime_ns for p in kept]
    run_study("resonance-ci", tmp_path / "again", tmp_path / "store", engines=["liggghts", "lammps", "yade"],
              timeout=900, yes=True, quiet=True)
    assert [p.stat().st_mtime_ns for p in kept] == stamps  # read back, not solved again
    assert strict_json(tmp_path / "again" / "results.json")["normal_modes"] == nm


def test_a_packing_the_eigen_solve_refuses_is_a_line_of_the_report(lattice_packing, tmp_path, monkeypatch):
    """A packing whose network does not join the walls (the top wall lifted off it): the prediction is the
    solver's error, and the report shows it as a row and a first-screen line, not a traceback; the packing's
    picture (Fig. 1) is still drawn and inlined."""
    import types

    import pandas as pd

    from demxval.metrics.resonance import normal_mode_prediction
    from demxval.reports.resonance import headline, normal_mode_table
    from demxval.scenarios.packing import read_packing

    sc, path = lattice_packing
    bb = broadband_scene(sc, path, CHIRP, "bb-refused")
    pk = read_packing(path)
    pk.walls[1]["point"][1] += 1e-4  # the top wall off the beads: no load path between the walls
    lifted = write_packing(tmp_path / "lifted.json", pk)
    nm = normal_mode_prediction(bb, lifted)
    assert nm["kind"] == "DisconnectedError" and "does not join wall" in nm["error"]
    probed = types.SimpleNamespace(normal_modes={"55kpa": nm}, stresses={"55kpa": 55e3})
    a = {"peaks": pd.DataFrame(columns=["role", "tag", "engine", "mode", "frequency_Hz", "frequency_sd_Hz", "note"])}
    (row,) = normal_mode_table(a, probed, pd.DataFrame()).to_dict("records")
    assert row["verdict"] == "not measured" and "DisconnectedError" in row["note"]
    assert "not computed" in headline({"peaks": a["peaks"]}, probed)
    # a packing larger than the full eigen-solve takes on (the paper's 4100 beads: 24.6k dofs, > 40 min) gets the
    # reduced one: modes up to 3 lambda/4 only, said so in the report
    full = normal_mode_prediction(bb, path)
    monkeypatch.setattr("demxval.metrics.resonance.NORMAL_MODE_MAX_DOF", 6 * len(pk.radius) - 1)
    reduced = normal_mode_prediction(bb, path)
    assert not reduced["error"] and f"{len(pk.radius)} beads" in reduced["reduced"] and not full["reduced"], reduced
    assert reduced["f_max"] < full["f_max"] and "5 lambda/4" in full["free"] and "5 lambda/4" not in reduced["free"]
    for mode in ("lambda/4", "3 lambda/4"):  # the same modes as the full solve's, below its f_max
        assert reduced["free"][mode] == pytest.approx(full["free"][mode], rel=1e-9), mode
    probed.normal_modes = {"55kpa": reduced}
    rows = {r["mode"]: r for r in normal_mode_table(a, probed, pd.DataFrame()).to_dict("records")}
    assert rows["5 lambda/4"]["verdict"] == "not measured" and "reduced solve" in rows["5 lambda/4"]["note"]
    assert "reduced solve" in headline({"peaks": a["peaks"]}, probed)
    # and above the reduced solve's bound it is refused by size, before any solve, with the numbers
    monkeypatch.setattr("demxval.metrics.resonance.NORMAL_MODE_REDUCED_MAX_DOF", 6 * len(pk.radius) - 1)
    big = normal_mode_prediction(bb, path)
    assert big["kind"] == "TooLarge" and f"{len(pk.radius)} beads" in big["error"], big

    # the picture of the probed packing (the paper's Fig. 1) from the study's view of the scene: the PNG is
    # written beside the page and the page inlines those bytes
    import base64

    from demxval.reports import html
    from demxval.reports.resonance import PACKING_PNG, packing_section
    from demxval.studies.resonance import packing_view

    view = packing_view(bb)
    assert len(view.x) == len(bb.particles) and view.walls["servo wall"][1] < view.pair[0][0] < view.pair[1][1]
    assert view.walls["driven wall"][1] == pytest.approx(view.shape_edges[-1])
    probed.views = {"55kpa": view}
    section = packing_section(probed, tmp_path)
    png = (tmp_path / PACKING_PNG).read_bytes()
    assert png.startswith(b"\x89PNG") and base64.b64encode(png).decode() in html.page("t", [section])


def test_an_exponent_row_says_whether_its_interval_holds_hertz():
    """The scaling table's row of a fit over four stresses (the full study's; the ci variant has two)."""
    from demxval.metrics.resonance import FREQUENCY_EXPONENT, scaling_exponent
    from demxval.reports.resonance import _exponent_row

    sigma = np.array([10e3, 22e3, 55e3, 113e3])
    noise = np.array([1.0, -1.0, 1.0, -1.0]) * 2e-3
    hertz = _exponent_row("liggghts", "independent packings", "f(3 lambda/4)", 4,
                          scaling_exponent(sigma, 2e4 * (sigma / 1e4) ** (1 / 6) * (1 + noise), FREQUENCY_EXPONENT))
    steeper = _exponent_row("liggghts", "independent packings", "f(3 lambda/4)", 4,
                            scaling_exponent(sigma, 2e4 * (sigma / 1e4) ** 0.25 * (1 + noise), FREQUENCY_EXPONENT))
    assert hertz["verdict"] == "contains Hertz" and hertz["ci_low"] < 1 / 6 < hertz["ci_high"]
    assert steeper["verdict"] == "misses Hertz" and steeper["ci_low"] > 1 / 6


def test_numbers_are_shown_to_the_digits_their_uncertainty_allows():
    import pandas as pd

    from demxval.reports.resonance import shown, with_uncertainty

    assert with_uncertainty(19539.2, 80.4) == "19540 +- 80"
    assert with_uncertainty(9698.85, 16.2, 1e3) == "9.699 +- 0.016"
    assert with_uncertainty(279.093, 3.4) == "279 +- 3"
    assert with_uncertainty(1.0, float("nan")) == "1" and with_uncertainty(float("nan"), 1.0) == ""
    assert with_uncertainty(-9.1e-6, 9.3e-6) == "(-0.9 +- 0.9)e-5"  # a dt/2 shift: one power of ten
    df = pd.DataFrame({"frequency_Hz": [30421.4], "frequency_sd_Hz": [84.2], "MAC": [0.9712], "Q": [20.31],
                       "Q_sd": [1.7]})
    out = shown(df)
    assert list(out.columns) == ["frequency [kHz]", "MAC", "Q"]
    assert out.iloc[0].tolist() == ["30.42 +- 0.08", "0.97", "20.3 +- 1.7"]


def test_variants_run_the_first_packing_again_on_the_engines_that_can(lattice_packing):
    """The "rolling" variant adds the paper's rolling resistance and runs only where an engine has the constant
    directional torque exactly (LIGGGHTS); "unconditioned" drops the protocol's conditioning; both keep the
    plan's roles under a ``<variant>+`` prefix that the analysis reads as the same kinds."""
    import types

    from demxval.metrics.resonance import _kind, variant
    from demxval.studies.resonance import CI, variant_cells, variant_of

    sc, path = lattice_packing
    plan = replace(CI, variants=("rolling", "unconditioned"), linearity=(0.3,))
    prep, _, on = variant_of(plan, "rolling", sc, ["liggghts", "lammps", "yade", "pybullet"])
    assert on == ["liggghts"] and prep.contact.rolling.coefficient == plan.rolling
    assert variant_of(plan, "unconditioned", sc, ["lammps"])[1].condition is None
    o = types.SimpleNamespace(scenario=sc, key="k")
    cells = variant_cells(plan, ["liggghts", "lammps"], o, path)
    roles = sorted({(r, c.engine) for r, _, c in cells})
    assert roles == sorted([("rolling+broadband", "liggghts"), ("rolling+linearity:0.3", "liggghts"),
                            *((f"unconditioned+{r}", e) for r in ("broadband", "linearity:0.3")
                              for e in ("liggghts", "lammps"))])
    roll = next(c for r, _, c in cells if r == "rolling+broadband")
    assert roll.scenario.contact.rolling is not None and roll.scenario.meta.name.endswith("rolling-bb")
    assert _kind("rolling+linearity:0.3") == ("linearity", "0.3") and variant("rolling+broadband") == "rolling"
    assert _kind("broadband-dt/2") == ("broadband-dt/2", "") and variant("broadband") == ""
    with pytest.raises(ValueError, match="variant = 'wet'"):
        variant_of(plan, "wet", sc, ["liggghts"])


def test_fig1_draws_a_bead_the_periodic_edge_cuts_on_both_sides():
    """A bead across x = 0 is drawn at its place and once more a box length to the right; a centre outside the
    box is drawn inside it first; a bead clear of both edges once."""
    from demxval.reports.resonance_plots import wrapped_beads
    from demxval.studies.resonance import PackingView

    v = PackingView(np.array([0.1, 5.0, 12.0]), np.zeros(3), np.full(3, 0.5), np.arange(3.0), (0.0, 10.0),
                    {}, (), ())
    x, y, z, r = wrapped_beads(v)
    assert sorted(x.tolist()) == pytest.approx([0.1, 2.0, 5.0, 10.1])
    assert len(r) == 4 and z.tolist().count(0.0) == 2


@pytest.mark.slow
def test_a_conditioned_probe_end_to_end(tmp_path, liggghts, lammps):
    """CI's reduced conditioned probe (issue 20): the smoke packing at 10 kPa conditioned 4 + 4 cycles before its
    chirp, and the same packing as loaded beside it, on LIGGGHTS and LAMMPS: every run ok, each conditioned run's
    contact table at the settle's end (before) and the rest's end (after) in the report, the peaks named by shape
    on both engines both ways."""
    from demxval.studies import run_study

    out = tmp_path / "report"
    run_study("resonance-condition-smoke", out, tmp_path / "store", engines=["liggghts", "lammps"], timeout=900,
              yes=True, quiet=True)
    data = strict_json(out / "results.json")
    assert {r["status"] for r in data["runs"]} == {"ok"}, [r for r in data["runs"] if r["status"] != "ok"]
    cone = {(c["role"], c["engine"], c["stage"]): c for c in data["cone"]}
    assert set(cone) == {("broadband", e, s) for e in ("liggghts", "lammps") for s in ("settle", "condition-rest")}
    assert all(0.0 <= c["near_cone_fraction"] <= 1.0 and c["contacts"] > 100 for c in cone.values()), cone
    named = {(p["role"], p["engine"]) for p in data["peaks"]
             if p["mode"] == "3 lambda/4" and p["frequency_Hz"] == p["frequency_Hz"]}
    assert named == {(r, e) for r in ("broadband", "unconditioned+broadband") for e in ("liggghts", "lammps")}, named
    assert "Contacts near the Coulomb cone" in (out / "report.html").read_text()


def test_the_fixed_servo_probe_holds_the_servo_wall_through_chirp_and_ringdown(lattice_packing):
    """The "fixed-servo" variant: the servo runs through the equilibration and settle, then no stage names the
    servo wall (so it stays where the settle left it) while the top wall chirps and is held for the ring-down;
    the analysis reads those stages as held, the plan's own probe's as servoed."""
    import types

    from demxval.metrics.probe import servo_held
    from demxval.studies.resonance import CI, variant_cells, variant_of

    sc, path = lattice_packing
    plan = replace(CI, variants=("fixed-servo",), linearity=())
    prep, protocol, on = variant_of(plan, "fixed-servo", sc, ["liggghts", "lammps"])
    assert protocol.hold_servo and on == ["liggghts", "lammps"] and prep is sc
    (cell, *_), = [[c for r, _, c in variant_cells(plan, ["liggghts"], types.SimpleNamespace(scenario=sc, key="k"),
                                                    path) if r == "fixed-servo+broadband"]]
    held = cell.scenario
    assert [st.name for st in held.stages] == ["equilibrate", "settle", "chirp", "ringdown"]
    assert all(held.stages[i].walls["bottom"].servo is not None for i in (0, 1))
    assert "bottom" not in held.stages[2].walls and held.stages[2].walls["top"].motion.chirp is not None
    assert held.stages[3].kind == "relax" and not held.stages[3].walls
    assert servo_held(held, "chirp") and servo_held(held, "ringdown") and not servo_held(held, "settle")
    own = broadband_scene(sc, path, CHIRP, "bb-test")
    assert not servo_held(own, "chirp") and not servo_held(own, "ringdown")
    assert held.content_hash() != own.content_hash() and held.meta.name.endswith("fixed-servo-bb")
    # the plan's own scenes are what they were: the new protocol field changes no scene unless asked
    same = broadband_scene(sc, path, CHIRP, "bb-test", ProbeProtocol(hold_servo=False))
    assert same.content_hash() == own.content_hash()


def test_the_ringdown_table_shows_each_q_to_its_uncertainty_and_is_left_out_when_empty():
    import pandas as pd

    from demxval.metrics.resonance import RINGDOWN_COLUMNS
    from demxval.reports.resonance import shown

    df = pd.DataFrame([{"mode": "3 lambda/4", "Q": 62.4023, "Q_sd": 3.383, "ringdown_Hz": 22836.0064,
                        "ringdown_sd_Hz": 11.02, "Q_ringdown": 116.3937, "Q_ringdown_sd": 13.13, "bin_Hz": 66.674}])
    out = shown(df)
    assert out.iloc[0].tolist() == ["3 lambda/4", "62 +- 3", "22.836 +- 0.011", "116 +- 13", "0.0667"]
    assert shown(pd.DataFrame(columns=RINGDOWN_COLUMNS)).empty
