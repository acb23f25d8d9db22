"""The resonance inputs (no engine): layers probes and their membership, chirp drives, stage drag, and
one test per kind of bad input, each refused with the field, the value and what is allowed."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from resonance_helpers import GLASS, HEIGHTS, column  # noqa: F401

from demxval.scenarios import ScenarioError, load_scenario, scenario_from_dict
from demxval.scenarios.layers import layer_bounds, resolve


def problems(mutate) -> str:
    """The validation message of the column scene after ``mutate`` (which must make it invalid)."""
    data = copy.deepcopy(column())
    mutate(data)
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(data, "test")
    return "\n".join(err.value.problems)


def layers_probe(data: dict) -> dict:
    return data["probes"][1]


# ----------------------------------------------------------------------------- membership
def test_layers_hold_the_centres_in_their_half_open_bounds():
    sc = scenario_from_dict(column())
    bounds, members = resolve(sc, sc.probes[1])
    # 0.25 * 5 mm +- 0.3 mm = (0.95, 1.55] mm; 2.3 mm +- 0.06 * 5 mm = (2.0, 2.6] mm
    np.testing.assert_allclose(bounds, [[0.95e-3, 1.55e-3], [2.0e-3, 2.6e-3]], rtol=1e-15)
    assert [m.tolist() for m in members] == [[1, 2], [4]]  # 2.0 mm sits on a lower bound: out; 2.6 mm on hi: in
    assert "probe.layers" in sc.features()


def test_slabs_tile_the_sample_and_leave_out_empty_ones():
    data = column()
    data["probes"][1] = {"kind": "layers", "axis": "y", "every": 20, "slabs": {"width": "0.5 mm"}}
    sc = scenario_from_dict(data)
    bounds, members = resolve(sc, sc.probes[1])
    edges = np.arange(11) * 0.5e-3
    held = [[i for i, y in enumerate(HEIGHTS) if edges[k] < y <= edges[k + 1]] for k in range(10)]
    kept = [k for k in range(10) if held[k]]
    assert len(kept) == 6  # (0, 0.5] holds 0.5 mm; (1.0, 1.5] holds 1.2 and 1.5 mm (on its top); 4 slabs empty
    np.testing.assert_allclose(bounds, np.column_stack([edges[kept], edges[np.array(kept) + 1]]), rtol=1e-15)
    assert [m.tolist() for m in members] == [held[k] for k in kept]


def test_slabs_end_at_the_top_wall():
    data = column()
    data["probes"][1] = {"kind": "layers", "axis": "y", "slabs": {"width": "0.7 mm"}}
    sc = scenario_from_dict(data)
    bounds = layer_bounds(sc, sc.probes[1])
    assert len(bounds) == 8 and bounds[0][0] == 0.0 and np.all(bounds[1:, 0] == bounds[:-1, 1])
    assert bounds[-1][1] == 5e-3 and bounds[-1][0] == pytest.approx(4.9e-3, rel=1e-12)  # a short last slab


# ----------------------------------------------------------------------------- bad layers
def test_layer_outside_the_sample():
    msg = problems(lambda d: layers_probe(d)["layers"][0].update(center_fraction=0.99))
    assert "probes[1].layers[0]" in msg and "outside the sample" in msg


def test_layer_holding_no_particle():
    msg = problems(lambda d: layers_probe(d)["layers"][1].update(center="3.7 mm", half_width_fraction=0.01))
    assert "probes[1].layers[1]" in msg and "holds no particle" in msg


def test_layers_on_a_periodic_axis():
    msg = problems(lambda d: layers_probe(d).update(axis="x"))
    assert "probes[1].axis = 'x'" in msg and "periodic" in msg


def test_layers_without_two_walls():
    def one_wall(d):
        d["walls"].pop()
        d["stages"][0]["walls"] = {"bottom": {"motion": {"amplitude": 1e-8, "frequency": 2e4}}}
    msg = problems(one_wall)
    assert "probes[1].axis = 'y'" in msg and "one facing -y" in msg


@pytest.mark.parametrize("width, what", [(0.0, "greater than 0"), (-1e-4, "greater than 0"),
                                         ("6 mm", "larger than the sample height")])
def test_slab_width_not_positive_or_larger_than_the_sample(width, what):
    msg = problems(lambda d: d["probes"].__setitem__(1, {"kind": "layers", "axis": "y", "slabs": {"width": width}}))
    assert "probes[1].slabs.width" in msg and what in msg


def test_layer_needs_one_form_of_each_bound():
    msg = problems(lambda d: layers_probe(d)["layers"][0].update(center="1 mm"))
    assert "probes[1].layers[0]" in msg and "exactly one of center" in msg
    msg = problems(lambda d: layers_probe(d).update(slabs={"width": "1 mm"}))
    assert "probes[1]" in msg and "exactly one of layers" in msg


def test_unknown_probe_kind_lists_every_kind():
    msg = problems(lambda d: layers_probe(d).update(kind="layer"))
    assert "probes[1].kind = 'layer'" in msg and "'layers'" in msg


# ----------------------------------------------------------------------------- chirp and drag
CHIRP = {"start": "3 kHz", "stop": "80 kHz", "velocity_amplitude": "1e-4 m/s"}


def with_motion(motion):
    return lambda d: d["stages"][0]["walls"]["top"].update(motion=motion)


def test_chirp_is_a_drive():
    sc = scenario_from_dict(column(stages=[{"name": "chirp", "kind": "drive", "duration": 1e-4,
                                             "walls": {"top": {"motion": {"chirp": CHIRP}}}}]))
    chirp = sc.stages[0].walls["top"].motion.chirp
    assert (chirp.start, chirp.stop, chirp.velocity_amplitude) == (3e3, 8e4, 1e-4)
    assert chirp.largest_amplitude == pytest.approx(1e-4 / (2 * np.pi * 3e3), rel=1e-15)
    assert {"wall.chirp", "stages"} <= sc.features() and "wall.oscillation" not in sc.features()


def test_chirp_stop_not_above_start():
    msg = problems(with_motion({"chirp": {**CHIRP, "stop": "3 kHz"}}))
    assert "stages[0].walls.top.motion.chirp" in msg and "not above start" in msg


def test_chirp_needs_one_amplitude_and_no_sinusoid():
    msg = problems(with_motion({"chirp": {**CHIRP, "amplitude": "1e-8 m"}}))
    assert "motion.chirp" in msg and "exactly one of velocity_amplitude" in msg
    msg = problems(with_motion({"chirp": CHIRP, "amplitude": 1e-8, "frequency": 2e4}))
    assert "motion" in msg and "either chirp or amplitude" in msg


@pytest.mark.parametrize("motion", [{"amplitude": "5 mm", "frequency": "1 kHz"},
                                    {"chirp": {"start": "3 kHz", "stop": "80 kHz", "amplitude": "5 mm"}},
                                    {"chirp": {**CHIRP, "velocity_amplitude": "100 m/s"}}])
def test_drive_amplitude_reaching_the_gap_it_would_close(motion):
    msg = problems(with_motion(motion))
    assert "stages[0].walls.top.motion" in msg and "not below the gap 0.005 m" in msg and "'bottom'" in msg


@pytest.mark.parametrize("drag", [0.0, -1e-3, "-1e-3 kg/s"])
def test_stage_drag_not_positive(drag):
    msg = problems(lambda d: d["stages"][0].update(drag=drag))
    assert "stages[0].drag" in msg and "greater than 0" in msg


def test_stage_drag_replaces_the_scenes_during_its_stage():
    stages = [{"name": "calm", "kind": "relax", "duration": 1e-5, "drag": "1e-3 kg/s"},
              {"name": "free", "kind": "relax", "duration": 1e-5}]
    sc = scenario_from_dict(column(stages=stages, drag={"coefficient": 1e-7}))
    assert [sc.stage_drag(st) for st in sc.stages] == [1e-3, 1e-7]
    assert {"stage.drag", "drag"} <= sc.features()
    plain = scenario_from_dict(column(stages=stages[1:]))
    assert plain.stage_drag(plain.stages[0]) is None and "stage.drag" not in plain.features()


def test_optional_parts_are_absent_from_the_canonical_json():
    """A scene that uses no chirp and no stage drag keeps the JSON (hence hash and run keys) it had
    before they existed; using one changes the hash."""
    sc = load_scenario("oedo-smoke-55kpa")
    stages = json.loads(sc.canonical_json())["stages"]
    assert all("drag" not in st for st in stages)
    assert all("chirp" not in (c.get("motion") or {}) for st in stages for c in st["walls"].values())
    data = json.loads(sc.canonical_json())
    data["stages"][1]["drag"] = 1e-3
    assert scenario_from_dict(data).content_hash() != sc.content_hash()


# ----------------------------------------------------------------------------- the chirp formula, twice
def _stage_rules():
    import importlib.util

    from demxval.adapters import staged

    spec = importlib.util.spec_from_loader("stage_rules", loader=None)
    module = importlib.util.module_from_spec(spec)
    exec(staged.rules_source(), module.__dict__)  # the file the runners import, as shipped
    return module


def _deck_value(expression: str, tau: float) -> float:
    """A deck formula of ``tau`` evaluated with the same double operations (Python's order is the decks')."""
    import math

    return eval(expression.replace("sin(", "math.sin(").replace("TAU", repr(float(tau))), {"math": math})


@pytest.mark.parametrize("amplitude", [{"velocity_amplitude": 1e-4}, {"amplitude": 5e-8}])
def test_the_decks_chirp_formula_is_the_runners(amplitude):
    """mapping.chirp_expression (LIGGGHTS, LAMMPS) and stage_rules.motion_offset (YADE, pybullet)
    give the same doubles, and both are the chirp of the scenario format."""
    from demxval.adapters import mapping

    rules = _stage_rules()
    args = {"start": 3e3, "stop": 8e4, "duration": 2e-3, "velocity_amplitude": None, "amplitude": None, **amplitude}
    text = mapping.chirp_expression(tau="TAU", **args)
    t = [float(x) for x in np.linspace(0.0, 2e-3, 2001)]
    deck = np.array([_deck_value(text, x) for x in t])
    runner = np.array([rules.motion_offset({"velocity": 0.0, "chirp": args}, x) for x in t])
    assert np.array_equal(deck, runner)
    t = np.array(t)
    f = 3e3 + (8e4 - 3e3) * t / 2e-3
    a = 1e-4 / (2 * np.pi * f) if "velocity_amplitude" in amplitude else 5e-8
    reference = a * np.sin(2 * np.pi * (3e3 * t + (8e4 - 3e3) * t**2 / (2 * 2e-3)))
    np.testing.assert_allclose(deck, reference, rtol=0, atol=1e-12 * np.max(np.abs(reference)))
    assert deck[0] == 0.0


# ----------------------------------------------------------------------------- cells
def test_overlapping_layers_of_several_probes_become_disjoint_cells():
    """Two probes (slabs and two explicit layers) cut the axis into cells; each layer is exactly the
    union of its cells' particles, and each particle lies in at most one cell."""
    from demxval.adapters.layers import cell_plan

    data = column()
    data["probes"].append({"kind": "layers", "axis": "y", "every": 7, "slabs": {"width": "0.8 mm"}})
    sc = scenario_from_dict(data)
    plan = cell_plan(sc)
    assert [pc.index for pc in plan.probes] == [1, 2] and [pc.every for pc in plan.probes] == [20, 7]
    for pc, probe in zip(plan.probes, (sc.probes[1], sc.probes[2])):
        bounds, members = resolve(sc, probe)
        assert np.array_equal(pc.bounds, bounds)
        for cells, m, n in zip(pc.layer_cells, members, pc.count):
            union = np.sort(np.concatenate([plan.members(c) for c in cells]))
            assert np.array_equal(union, m) and n == m.size
    occupied = sorted(set(plan.cell[plan.cell > 0].tolist()))
    assert occupied == list(range(1, plan.n_cells + 1))  # numbered 1..C, no empty cell


def test_layers_probes_share_one_axis():
    def box(d):
        d["domain"]["periodic"] = [False, False, True]
        d["walls"] += [{"name": "left", "point": [0.0, 0.0, 0.0], "normal": [1, 0, 0], "material": "glass"},
                       {"name": "right", "point": [2e-3, 0.0, 0.0], "normal": [-1, 0, 0], "material": "glass"}]
        d["probes"].append({"kind": "layers", "axis": "x", "slabs": {"width": "1 mm"}})
    msg = problems(box)
    assert "probes[2].axis = 'x'" in msg and "one axis" in msg


def test_the_documented_example_is_a_valid_scene(tmp_path):
    """docs/scenario-format.md's example (stages and probes of a reloaded packing) loads, with the
    chirp, the stage drag and both layers probes as documented."""
    import re
    import tomllib
    from pathlib import Path

    from demxval.scenarios import library_path
    from demxval.scenarios.packing import Packing, write_packing

    doc = (Path(__file__).parents[1] / "docs" / "scenario-format.md").read_text()
    block = re.search(r"### Example: probing a reloaded packing\n```toml\n(.*?)```", doc, re.S).group(1)
    example = tomllib.loads(block)
    sc = load_scenario("oedo-ci-55kpa")
    walls = [{"name": w.name, "point": list(w.point), "normal": list(w.normal), "stress": None} for w in sc.walls]
    walls[1]["point"][1] = 1.2e-2  # the packing's top wall, above every bead centre of this stand-in
    keep = sc.positions()[:, 1] < 1.2e-2 - 4e-4
    pk = Packing(np.array(sc.domain.lo), np.array(sc.domain.hi), sc.domain.periodic,
                 [p.material for p, k in zip(sc.particles, keep) if k], sc.radii()[keep], sc.positions()[keep],
                 np.zeros((keep.sum(), 3)), np.zeros((keep.sum(), 3)), walls, {})
    write_packing(tmp_path / example["packing"]["file"], pk)
    data = tomllib.loads(library_path("oedo-ci-55kpa").read_text())
    data.pop("particle_sets")
    data.update(example)
    scene = scenario_from_dict(data, "example", tmp_path)
    assert {"probe.layers", "wall.chirp", "stage.drag", "wall.servo"} <= scene.features()
    assert scene.stage_drag(scene.stages[0]) == 1e-3 and scene.stage_drag(scene.stages[1]) == 1e-7
    assert len(resolve(scene, scene.probes[0])[1]) == 2 and len(resolve(scene, scene.probes[1])[1]) > 50  # of 60


# ----------------------------------------------------------------------------- decks (no engine)
def resonance_scene():
    """The column with everything the engine side adds: stage drag (changing twice), a chirp, two
    overlapping layers probes."""
    stages = [{"name": "calm", "kind": "relax", "duration": 1e-5, "drag": "1e-3 kg/s"},
              {"name": "chirp", "kind": "drive", "duration": 1e-4, "walls": {"top": {"motion": {"chirp": CHIRP}}}},
              {"name": "ring", "kind": "relax", "duration": 1e-5}]
    data = column(stages=stages, drag={"coefficient": 1e-7})
    data["probes"].append({"kind": "layers", "axis": "y", "every": 7, "slabs": {"width": "0.8 mm"}})
    return scenario_from_dict(data, "resonance")


@pytest.mark.parametrize("engine, deck", [("liggghts", "in.liggghts"), ("lammps", "in.lammps")])
def test_decks_create_nothing_after_the_one_set_up(engine, deck):
    """Everything the layers, the chirp and the stage drag need exists before `run 0`: after it only
    variables and group memberships change, and every run skips the set-up (LAMMPS' wall damping,
    LIGGGHTS' mesh stresses must not see a second init)."""
    from demxval.adapters import get_adapter

    job = get_adapter(engine).translate(resonance_scene())
    lines = job.files[deck].splitlines()
    start = lines.index("run 0 post no")
    later = lines[start + 1:]
    assert not [ln for ln in later if ln.split()[0] in ("fix", "unfix", "compute", "dump", "region")]
    assert all(ln.endswith("pre no post no") for ln in later if ln.startswith("run "))
    assert [ln for ln in later if ln.startswith("group")]  # the stage drag moves particles between groups
    assert sum(ln.startswith("dump dx_l") for ln in lines[:start]) == 2
    assert {"layers1.dump", "layers2.dump"} <= set(job.outputs)


def test_lammps_moves_the_particles_to_each_stages_drag():
    from demxval.adapters import get_adapter

    lines = get_adapter("lammps").translate(resonance_scene()).files["in.lammps"].splitlines()
    assert [ln for ln in lines if "viscous" in ln] == ["fix drag0 dx_drag0 viscous 0.001",
                                                         "fix drag1 dx_drag1 viscous 1e-07"]
    assert "group dx_drag0 union all" in lines and "group dx_drag1 empty" in lines
    groups = [ln for ln in lines if ln.startswith("group dx_drag")]
    assert groups[2:] == ["group dx_drag0 clear", "group dx_drag1 clear", "group dx_drag1 union all"]


def test_liggghts_telescopes_the_stage_drag():
    from demxval.adapters import get_adapter

    lines = get_adapter("liggghts").translate(resonance_scene()).files["in.liggghts"].splitlines()
    assert [ln for ln in lines if "viscous" in ln] == ["fix drag all viscous 0.001",
                                                         "fix drag1 dx_drag1 viscous -0.0009999"]  # 1e-7 - 1e-3
    assert lines.index("group dx_drag1 union all") > lines.index("variable dx_k equal 1")
    assert "atom_style hybrid sphere molecular" in lines


def test_runner_settings_carry_the_cells_the_chirp_and_the_drag():
    import json as _json

    from demxval.adapters import get_adapter

    sc = resonance_scene()
    for engine in ("yade", "pybullet"):
        open_box = sc.with_changes(domain={**sc.domain.model_dump(mode="json"), "periodic": [False] * 3},
                                   timestep={"value": 8e-8, "impact_velocity": 0.1})  # pybullet: no periodic axes
        job = get_adapter(engine).translate(open_box if engine == "pybullet" else sc)
        s = _json.loads(job.files["settings.json"])
        assert [st["drag"] for st in s["stages"]] == [1e-3, 1e-7, 1e-7]
        assert s["stages"][1]["walls"][0]["motion"]["chirp"] == {"start": 3e3, "stop": 8e4, "duration": 1e-4,
                                                                 "velocity_amplitude": 1e-4, "amplitude": None}
        cells = s["layers"]["cells"]
        assert sorted(i for c in cells for i in c) == list(range(len(sc.particles)))  # the slabs hold every bead
        assert [p["file"] for p in s["layers"]["probes"]] == ["layers1.csv", "layers2.csv"]
        assert {"layers1.csv", "layers2.csv"} <= set(job.outputs)
