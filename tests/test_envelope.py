"""The amplitude envelope of a wall's sinusoid (``motion.envelope``, feature ``wall.envelope``) and the
``condition`` stage: the model and its errors, the one formula written for the decks and for the
Python runners (the same doubles), the conditioning stages of ``probing.Conditioning``, and on every
engine with a driven wall a wall that sits on the formula."""

from __future__ import annotations

import copy
import json
import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
from conftest import require_engine
from engine_helpers import run
from hypothesis import given, settings
from hypothesis import strategies as st
from resonance_helpers import walled_lattice
from resonance_helpers import column

from demxval.adapters import get_adapter, mapping, staged
from demxval.adapters.lammps.mapping import lammps_motion_expression
from demxval.adapters.liggghts.mapping import liggghts_motion_velocity_expression
from demxval.scenarios import ScenarioError, load_scenario, scenario_from_dict
from demxval.scenarios.model import Stage
from demxval.scenarios.probing import Conditioning, sample_height

ENGINES = [pytest.param(e, marks=getattr(pytest.mark, e)) for e in ("liggghts", "lammps", "yade", "pybullet", "kratos")]
EPS = np.finfo(float).eps
SINE = {"amplitude": 1e-8, "frequency": 2e4}


def reference_envelope(t: float, rise: float, decay: float, final: float | None, duration: float) -> float:
    """The scenario format's e(t), written from its definition (docs/scenario-format.md)."""
    e = min(t / rise, 1.0) if rise > 0.0 else 1.0
    if decay > 0.0 and t > duration - decay:
        e *= final ** ((t - (duration - decay)) / decay)
    return e


def condition_column(envelope: dict, kind: str = "condition", duration: float = 1e-4, **motion) -> dict:
    """The column scene with one stage whose top wall is a sinusoid under ``envelope``."""
    return column(stages=[{"name": "shake", "kind": kind, "duration": duration,
                           "walls": {"top": {"motion": {**SINE, "envelope": envelope, **motion}}}}])


def problems(data: dict) -> str:
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(data, "test")
    return "\n".join(err.value.problems)


def _stage_rules():
    import importlib.util

    spec = importlib.util.spec_from_loader("stage_rules", loader=None)
    module = importlib.util.module_from_spec(spec)
    exec(staged.rules_source(), module.__dict__)  # the file the runners import, as shipped
    return module


RULES = _stage_rules()


def deck_value(expression: str, **values: float) -> float:
    """A deck formula evaluated with the same double operations: LAMMPS' ``^`` is Python's ``**`` (both
    bind tighter than ``*``), a comparison is 0 or 1, names are replaced by the values (repr: exact)."""
    text = expression.replace("^", "**").replace("sin(", "math.sin(")
    for name, v in values.items():
        text = re.sub(rf"\b{name}\b", repr(float(v)), text)
    return float(eval(text, {"math": math}))


# ----------------------------------------------------------------------------- the model
def test_an_envelope_is_a_feature_and_condition_a_stage_kind():
    sc = scenario_from_dict(condition_column({"rise": "1e-5 s", "decay": "5e-5 s", "final": 0.01}))
    env = sc.stages[0].walls["top"].motion.envelope
    assert (env.rise, env.decay, env.final) == (1e-5, 5e-5, 0.01)
    assert {"wall.envelope", "wall.oscillation", "stages"} <= sc.features() and "wall.chirp" not in sc.features()
    assert json.loads(sc.canonical_json())["stages"][0]["walls"]["top"]["motion"]["envelope"] == \
        {"rise": 1e-5, "decay": 5e-5, "final": 0.01}
    rise_only = scenario_from_dict(condition_column({"rise": "1e-5 s"}, kind="drive"))
    assert rise_only.stages[0].walls["top"].motion.envelope.final is None


#: content hashes of scenes measured on main before envelopes existed (d76024d): a scene without an
#: envelope keeps its canonical JSON, hash and run keys
HASHES_BEFORE = {"column": "bd9450336244f48d", "oedo-smoke-55kpa": "d8bbede461f656f1",
                 "oedo-ci-10kpa": "6b6099985ef471be"}


def test_scenes_without_an_envelope_keep_their_content_keys():
    scenes = {"column": scenario_from_dict(column()), **{n: load_scenario(n) for n in HASHES_BEFORE if n != "column"}}
    assert {n: sc.content_hash() for n, sc in scenes.items()} == HASHES_BEFORE
    assert all("envelope" not in sc.canonical_json() for sc in scenes.values())
    data = column()
    data["stages"][0]["walls"]["top"]["motion"]["envelope"] = None  # None is absent
    assert scenario_from_dict(copy.deepcopy(data)).content_hash() == HASHES_BEFORE["column"]
    data["stages"][0]["walls"]["top"]["motion"]["envelope"] = {"rise": 1e-5}
    assert scenario_from_dict(data).content_hash() != HASHES_BEFORE["column"]


@pytest.mark.parametrize("data, words", [
    (condition_column({"rise": 1e-5}, amplitude=0.0, frequency=None, velocity=0.01),
     ["motion.envelope", "amplitude = 0.0", "give amplitude > 0"]),
    (column(stages=[{"name": "s", "kind": "drive", "duration": 1e-4, "walls": {"top": {"motion": {
        "chirp": {"start": "3 kHz", "stop": "80 kHz", "amplitude": 1e-8}, "envelope": {"rise": 1e-5}}}}}]),
     ["motion.envelope with motion.chirp", "sinusoid only"]),
    (condition_column({"rise": "6e-5 s", "decay": "5e-5 s", "final": 0.1}),
     ["stage 'shake'", "walls.top.motion.envelope", "rise = 6e-05 s", "decay = 5e-05 s", "duration = 0.0001 s",
      "rise + decay <= duration"]),
    (condition_column({"decay": "5e-5 s"}), ["envelope.decay = 5e-05 s needs final", "0 < final <= 1"]),
    (condition_column({"rise": "5e-6 s", "final": 0.5}, kind="drive"), ["envelope.final = 0.5 without a decay"]),
    (condition_column({"decay": "5e-5 s", "final": 1.5}), ["envelope.final", "less than or equal to 1"]),
    (condition_column({"decay": "5e-5 s", "final": 0.0}), ["envelope.final", "greater than 0"]),
    (condition_column({"rise": -1e-5}, kind="drive"), ["envelope.rise", "greater than or equal to 0"]),
    (condition_column({"rise": "1e-5 s"}), ["kind 'condition' needs an oscillating wall with an envelope that decays"]),
    (column(stages=[{"name": "s", "kind": "condition", "duration": 1e-4, "walls": {"top": {"motion": SINE}}}]),
     ["kind 'condition' needs", "motion.envelope.decay > 0"]),
])
def test_bad_envelopes_are_refused_naming_field_value_and_what_is_allowed(data, words):
    msg = problems(data)
    assert all(w in msg for w in words), msg


def test_an_envelope_may_fill_the_stage():
    """rise + decay = duration in cycles (1 + 2 periods at 10 kHz) is allowed, though the sum rounds up."""
    rise, decay, duration = 1 / 1e4, 2 / 1e4, 3 / 1e4
    assert rise + decay > duration  # the round-off the check allows
    sc = scenario_from_dict(condition_column({"rise": rise, "decay": decay, "final": 0.5}, duration=duration))
    assert sc.stages[0].walls["top"].motion.envelope.decay == decay


# ----------------------------------------------------------------------------- the formula, twice
ENVELOPES = st.fixed_dictionaries({
    "duration": st.floats(1e-6, 1e-1),
    "rise_part": st.one_of(st.just(0.0), st.floats(1e-3, 1.0)),
    "decay_part": st.one_of(st.just(0.0), st.floats(1e-3, 1.0)),
    "final": st.floats(1e-8, 1.0),
})


def envelope_args(draw: dict) -> dict:
    """Envelope arguments with rise + decay <= duration."""
    total = max(1.0, draw["rise_part"] + draw["decay_part"])
    rise, decay = (draw["duration"] * draw[k] / total for k in ("rise_part", "decay_part"))
    return {"rise": rise, "decay": decay, "final": draw["final"] if decay > 0.0 else None,
            "duration": draw["duration"]}


@settings(max_examples=300, deadline=None)
@given(ENVELOPES, st.floats(0.0, 1.1))
def test_the_decks_envelope_is_the_runners_and_the_formats(draw, fraction):
    """mapping.envelope_expression (LIGGGHTS, LAMMPS) and stage_rules.envelope (YADE, pybullet, Kratos)
    give the same double at every stage time (and after the stage's end), and it is the documented e(t)."""
    args = envelope_args(draw)
    t = fraction * args["duration"]
    deck = deck_value(mapping.envelope_expression(tau="TAU", **args), TAU=t)
    runner = RULES.envelope(args, t)
    assert deck == runner
    assert runner == reference_envelope(t, args["rise"], args["decay"], args["final"], args["duration"])
    assert 0.0 <= runner <= 1.0


def test_the_envelope_rises_linearly_and_falls_geometrically_to_final():
    args = {"rise": 1e-4, "decay": 4e-4, "final": 0.01, "duration": 1e-3}
    e = np.array([RULES.envelope(args, t) for t in (0.0, 5e-5, 1e-4, 6e-4, 8e-4, 1e-3)])
    # the exponent (t - t0) / D carries ~1 ulp, which pow turns into |ln F| ~ 4.6 ulps of e: 16 eps bounds it
    np.testing.assert_allclose(e, [0.0, 0.5, 1.0, 1.0, 0.1, 0.01], rtol=16 * EPS, atol=0)
    assert mapping.envelope_expression(0.0, 0.0, None, 1e-3, "TAU") == "1.0" and RULES.envelope(
        {"rise": 0.0, "decay": 0.0, "duration": 1e-3}, 5e-4) == 1.0
    # LIGGGHTS 3.8 refuses x^0: the exponent is never 0, before the decay or in it
    text = mapping.envelope_expression(tau="TAU", **args)
    exponent = re.search(r"\^(\(.*\))\+\(TAU<=", text).group(1)
    t0 = mapping.envelope_constants(**args)[1]
    assert all(deck_value(exponent, TAU=t) != 0.0 for t in (0.0, t0, float(np.nextafter(t0, 1.0)), 1e-3))


@pytest.mark.parametrize("velocity", [0.0, 1e-3])
def test_the_decks_displacements_are_the_runners(velocity):
    """LAMMPS' displacement formula and the difference LIGGGHTS' velocity formula takes are
    stage_rules.motion_offset's doubles, step by step."""
    env = {"rise": 2e-5, "decay": 5e-5, "final": 0.05, "duration": 1e-4}
    motion = {"velocity": velocity, "amplitude": 2e-8, "frequency": 3e4, "envelope": env}
    dt = 1e-7
    lmp = lammps_motion_expression(velocity, 2e-8, 3e4, "TAU", None, env)
    lig = liggghts_motion_velocity_expression(velocity, 2e-8, 3e4, dt, "START", None, env)
    for m in range(1, 1001):
        t = m * dt
        assert deck_value(lmp, TAU=t) == RULES.motion_offset(motion, t)
        step = deck_value(lig, step=m + 7, START=7)
        expected = velocity + (RULES.motion_offset({**motion, "velocity": 0.0}, m * dt)
                               - RULES.motion_offset({**motion, "velocity": 0.0}, (m - 1) * dt)) / dt
        assert step == expected
        d = 2e-8 * reference_envelope(t, 2e-5, 5e-5, 0.05, 1e-4) * math.sin(2 * math.pi * 3e4 * t)
        assert abs(RULES.motion_offset(motion, t) - velocity * t - d) <= 4 * EPS * (2e-8 + velocity * t)


def test_the_runner_settings_carry_the_envelope_with_the_stage_duration():
    sc = scenario_from_dict(condition_column({"rise": "1e-5 s", "decay": "5e-5 s", "final": 0.01}))
    (stage,) = staged.stages_settings(sc)
    (top,) = [c for c in stage["walls"] if "motion" in c]
    assert top["motion"]["envelope"] == {"rise": 1e-5, "decay": 5e-5, "final": 0.01, "duration": 1e-4}
    assert top["motion"]["amplitude"] == 1e-8 and top["motion"]["frequency"] == 2e4


def test_every_adapter_declares_the_envelope():
    levels = {e: get_adapter(e).capabilities["wall.envelope"].level
              for e in ("liggghts", "lammps", "yade", "pybullet", "kratos")}
    assert levels == {"liggghts": "exact", "lammps": "exact", "yade": "exact", "pybullet": "exact",
                      "kratos": "exact"}


def test_the_documented_conditioning_stage_is_valid():
    doc = (Path(__file__).parents[1] / "docs" / "scenario-format.md").read_text()
    block = re.search(r"feature `wall.envelope`\).*?```toml\n(.*?)```", doc, re.S).group(1)
    (stage,) = tomllib.loads(block)["stages"]
    st_ = Stage.model_validate(stage)
    env = st_.walls["bottom"].motion.envelope
    assert st_.kind == "condition" and env.decay == 2e-3 and env.final == 0.01 and st_.duration == 4e-3


# ----------------------------------------------------------------------------- probing.Conditioning
def test_conditioning_stages_are_a_condition_and_a_rest_with_the_servo_throughout():
    cond = Conditioning(final_strain=1e-6, cycles=3, ramp_cycles=2, rest=2e-5, frequency=5e4)
    servo = {"stress": 1e4, "max_velocity": 0.05}
    stages = cond.stages(5e-3, servo, "top", "bottom", 8e-8, record_every=10)
    sc = scenario_from_dict(column(stages=stages))
    shake, rest = sc.stages
    motion = shake.walls["top"].motion
    assert (shake.kind, rest.kind, shake.name, rest.name) == ("condition", "relax", "condition", "condition-rest")
    assert shake.duration == 5 / 5e4 and rest.duration == 2e-5 and shake.record_every == rest.record_every == 10
    assert motion.amplitude == 5e-5 * 5e-3 and motion.frequency == 5e4
    assert (motion.envelope.rise, motion.envelope.decay, motion.envelope.final) == (2 / 5e4, 2 / 5e4, 1e-6 / 5e-5)
    plain = Conditioning(final_strain=1e-6, cycles=3, ramp_cycles=2, rest=2e-5, frequency=5e4, rise_cycles=0)
    assert "rise" not in plain.stages(5e-3, servo, "top", "bottom", 8e-8)[0]["walls"]["top"]["motion"]["envelope"]
    with pytest.raises(ValueError, match="rise_cycles = 4 is more than cycles = 3"):
        Conditioning(final_strain=1e-6, cycles=3, rise_cycles=4)
    assert shake.walls["bottom"].servo.stress == rest.walls["bottom"].servo.stress == 1e4
    # the amplitude at the stage's end is the final strain's
    env = mapping.envelope_arguments(motion.envelope, shake.duration)
    # (the exponent's ulp times |ln F| ~ 3.9, as above: 1e-14 bounds it)
    assert RULES.envelope(env, shake.duration) * motion.amplitude == pytest.approx(1e-6 * 5e-3, rel=1e-14)
    assert Conditioning(final_strain=1e-6).duration == 40 / 10e3  # the placeholders: N = M = 20 at 10 kHz
    assert cond.describe() == ("3 cycles at 50000 Hz and drive strain 5e-05 (the first 2 ramped up), ramped down geometrically over 2 "
                               "cycles to 1e-06, then 2e-05 s at rest, the servo on throughout")


@pytest.mark.parametrize("kw, call, words", [
    ({"final_strain": 5e-5}, None, ["final_strain = 5e-05 is not below strain = 5e-05"]),
    ({"final_strain": 1e-6, "ramp_cycles": 0}, None, ["ramp_cycles", "greater than or equal to 1"]),
    ({"final_strain": 1e-6}, {"dt": 1e-5}, ["a period holds only 10.0 timesteps", "at least 20"]),
    ({"final_strain": 1e-6}, {"drive_wall": "bottom"}, ["drive_wall = servo_wall = 'bottom'"]),
    ({"final_strain": 1e-6}, {"height": 0.0}, ["height = 0.0 m"]),
])
def test_bad_conditionings_are_refused(kw, call, words):
    with pytest.raises(ValueError) as err:
        cond = Conditioning(**kw)
        args = {"height": 5e-3, "servo": {"stress": 1e4, "max_velocity": 0.05}, "drive_wall": "top",
                "servo_wall": "bottom", "dt": 8e-8, **(call or {})}
        cond.stages(**args)
    assert all(w in str(err.value) for w in words), str(err.value)


def test_the_ramp_down_must_end_below_the_probes_drive():
    cond = Conditioning(final_strain=2e-6)
    cond.check_below(4.13e-6)
    with pytest.raises(ValueError, match=r"final_strain = 2e-06 is not below the probe's drive strain = 1e-06"):
        cond.check_below(1e-6)


# ----------------------------------------------------------------------------- real engines
#: the test's drive: 62.5 kHz (200 steps a period at dt = 8e-8 s), 2e-8 m (a fifth of the lattice's
#: 1e-7 m overlaps: the beads stay pressed), over 1000 steps: a rise of 150 steps, 2 periods at full
#: amplitude, a decay of 450 steps to 0.02; then 100 steps with the wall held
DT, STEPS, AMPLITUDE, FREQUENCY = 8e-8, 1000, 2e-8, 62.5e3
ENVELOPE = {"rise": 150 * DT, "decay": 450 * DT, "final": 0.02}


def conditioned_lattice():
    stages = [{"name": "shake", "kind": "condition", "duration": STEPS * DT, "record_every": 1,
               "walls": {"top": {"motion": {"amplitude": AMPLITUDE, "frequency": FREQUENCY, "envelope": ENVELOPE}}}},
              {"name": "held", "kind": "relax", "duration": 100 * DT, "record_every": 10}]
    return walled_lattice(stages=stages, probes=[{"kind": "walls", "fields": ["force"], "every": 10}])


#: a wall record against the formula [m]: LIGGGHTS and YADE add a per-step move to the wall's ~2.5e-3 m
#: coordinate, each addition rounded to half an ulp of it, so after n steps the record is within
#: n ulp/2 of the formula (the worst case of n roundings); LAMMPS, pybullet and Kratos evaluate the formula
#: (a few ulps of the amplitude, far below). Stated from the record's own coordinate and step count.
def position_tolerance(coordinate: float, steps: int) -> float:
    return steps * 0.5 * float(np.spacing(coordinate)) + 8 * EPS * AMPLITUDE


@pytest.mark.parametrize("engine", ENGINES)
def test_the_conditioned_wall_sits_on_its_envelope(engine, tmp_path):
    sc = conditioned_lattice()
    res, _ = run(get_adapter(engine), require_engine(engine), sc, tmp_path)
    top = res.walls[res.walls["wall"] == "top"]
    meta = next(m for m in res.meta["stages"] if m["name"] == "shake")
    rows = top[top["stage"] == "shake"]
    local = rows["step"].to_numpy() - meta["start_step"]
    assert np.array_equal(local, np.arange(STEPS + 1))
    t = local * DT
    e = np.array([reference_envelope(x, ENVELOPE["rise"], ENVELOPE["decay"], ENVELOPE["final"], STEPS * DT)
                  for x in t])
    expected = AMPLITUDE * e * np.sin(2 * np.pi * FREQUENCY * t)
    d = rows["position"].to_numpy() - rows["position"].iloc[0]
    tol = position_tolerance(sc.wall("top").offset, STEPS)
    gap = np.abs(d - expected)
    assert gap.max() <= tol, (gap.max(), tol)
    assert np.abs(d[:150]).max() < AMPLITUDE and np.abs(d[150:550]).max() > 0.99 * AMPLITUDE  # rise, then full
    assert np.abs(d[-30:]).max() < 0.03 * AMPLITUDE  # the decay reached ~0.02 of the amplitude
    held = top[top["stage"] == "held"]["position"].to_numpy()
    assert np.all(held == rows["position"].iloc[-1])
    print(f"\n{engine}: |record - formula| <= {gap.max():.3g} m (tolerance {tol:.3g} m, amplitude {AMPLITUDE:g} m)")


def test_the_resonance_protocol_conditions_each_probe_with_these_stages(tmp_path):
    """The study's hook (ProbeProtocol.condition) puts the conditioning between the settle and the drive."""
    from packing_helpers import lattice

    from demxval.scenarios.packing import write_packing
    from demxval.studies.resonance import CHIRP, ProbeProtocol, broadband_scene

    sc, pk, _ = lattice(n=(4, 24, 4))
    path = write_packing(tmp_path / "lattice.json", pk)
    bb = broadband_scene(sc, path, CHIRP, "bb-test", ProbeProtocol(condition=Conditioning(final_strain=1e-8)))
    assert [(s.name, s.kind) for s in bb.stages] == [
        ("equilibrate", "relax"), ("settle", "relax"), ("condition", "condition"), ("condition-rest", "relax"),
        ("chirp", "drive"), ("ringdown", "relax")]
    assert all(s.walls["bottom"].servo is not None for s in bb.stages) and "wall.envelope" in bb.features()
    assert bb.stages[2].walls["top"].motion.amplitude == pytest.approx(5e-5 * sample_height(bb), rel=1e-15)
    # the engines' contact tables before and after the conditioning, and nowhere else
    assert [s.name for s in bb.stages if s.contacts] == ["settle", "condition-rest"]
    assert not any(s.contacts for s in broadband_scene(sc, path, CHIRP, "bb-plain").stages)


def test_a_conditioning_that_would_open_a_gap_or_end_above_the_drive_is_refused(tmp_path):
    """The lattice's overlaps carry a static strain of delta / a = 2e-4: a conditioning strain of 3e-4 would
    pull the wall off it; a ramp-down to 1e-7 ends above the chirp's smallest drive strain (2.2e-8)."""
    from packing_helpers import lattice

    from demxval.scenarios.packing import write_packing
    from demxval.studies.resonance import CHIRP, ProbeProtocol, broadband_scene

    sc, pk, _ = lattice(n=(4, 24, 4))
    path = write_packing(tmp_path / "lattice.json", pk)
    with pytest.raises(ValueError, match=r"conditioning strain = 0.0003: not below the packing's static strain 0.0002"):
        broadband_scene(sc, path, CHIRP, "bb", ProbeProtocol(condition=Conditioning(strain=3e-4, final_strain=1e-8)))
    with pytest.raises(ValueError, match="final_strain = 1e-07 is not below the probe's smallest drive strain"):
        broadband_scene(sc, path, CHIRP, "bb", ProbeProtocol(condition=Conditioning(final_strain=1e-7)))
