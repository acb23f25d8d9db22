"""Layers probes, chirp drives and stage drag on the real engines: the layer means are the particles'
means, the chirp wall sits on its formula, a free bead follows the drag law stage by stage, and
LIGGGHTS and LAMMPS give the same layer series as long as their contacts are the same."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from conftest import require_engine
from engine_helpers import from_packing, run
from resonance_helpers import CHIRP, EVERY, drive_probes, drive_stages, dump_means, free_bead, walled_lattice, \
    without_layers

from demxval.adapters import get_adapter
from demxval.adapters.base import ReadError, RunRecord
from demxval.runner import Outcome, validate
from demxval.scenarios import load_scenario, scenario_from_dict
from demxval.scenarios.layers import resolve
from demxval.scenarios.packing import write_packing
from demxval.scenarios.units import to_si

#: the library packing the periodic engines drive (200 beads, built once for the module)
SMOKE = "oedo-smoke-55kpa"
ENGINES = [pytest.param(e, marks=getattr(pytest.mark, e)) for e in ("liggghts", "lammps", "yade", "pybullet")]
EPS = np.finfo(float).eps

# Tolerances, each stated once.
#: a layer mean from the engine against the harness's mean of the dumped centres: the same doubles
#: summed in another order (the engine's memory order, numpy's pairwise sum), each sum within
#: (n - 1) eps of max |x| (n the layer's particles): 2 n eps |x| bounds the two (measured <= 4.4e-16 |x|)
def mean_tolerance(count: np.ndarray, scale: float) -> np.ndarray:
    return 2.0 * count * EPS * scale


#: a wall record against the chirp formula [m]: LIGGGHTS and YADE sum per-step moves onto a ~1e-2 m
#: coordinate (ulp 1.7e-18 m), LAMMPS and pybullet evaluate the formula; 1e-16 m is ~60 ulps
#: accumulated over the 800 steps, 1e-9 of the chirp's 1e-7 m amplitude (measured: <= 4e-18 m)
POSITION_ULPS = 1e-16
#: LIGGGHTS against LAMMPS on identical (frictionless, undamped) contacts: the same doubles up to the
#: wall's position (an accumulated sum on LIGGGHTS, a formula on LAMMPS: a few ulps of 1e-2 m), and a
#: chaotic packing amplifies that difference ~10x every 100 steps; over the first 300 steps it stays
#: within 32 ulps of the coordinates (measured: 1e-17 m at step 300, 3.5e-13 m at step 2000)
EARLY_STEPS, EARLY_ULPS = 300, 32


# ----------------------------------------------------------------------------- scenes and runs
@pytest.fixture(scope="module")
def packing(tmp_path_factory):
    """The library's smoke packing (200 beads at 55 kPa), built once by the first engine found."""
    sc = load_scenario(SMOKE)
    for engine in ("liggghts", "lammps", "yade"):
        adapter = get_adapter(engine)
        info = adapter.discover()
        if info.available:
            work = tmp_path_factory.mktemp(f"packing-{engine}")
            res, _ = run(adapter, info, sc, work / "run")
            return write_packing(work / "packing.json", res.packings[sc.stages[-1].name])
    require_engine("liggghts")  # skips (or fails under CI) with the install hint


def drive_scene(packing, **contact):
    """The smoke packing settled under a stage drag, chirped, rung down; ``contact`` replaces the contact."""
    dt = load_scenario(SMOKE).dt
    sc = from_packing(packing, drive_stages(dt), drive_probes(), name=SMOKE)
    if not contact:
        return sc
    data = json.loads(sc.canonical_json())
    data["contact"] = contact
    return scenario_from_dict(data, SMOKE)


@pytest.fixture(scope="module")
def driven(packing, tmp_path_factory):
    """engine -> (scene, results, run folder) of the driven scene, each run once (pybullet: the walled
    lattice, it has no periodic boundaries)."""
    cache = {}

    def get(engine):
        if engine not in cache:
            info = require_engine(engine)
            sc = walled_lattice() if engine == "pybullet" else drive_scene(packing)
            work = tmp_path_factory.mktemp(f"driven-{engine}")
            res, _ = run(get_adapter(engine), info, sc, work)
            cache[engine] = (sc, res, work)
        return cache[engine]
    return get


# ----------------------------------------------------------------------------- (a) exactness
@pytest.mark.parametrize("engine", ENGINES)
def test_layer_means_are_the_means_of_the_dumped_centres(driven, engine):
    """Every layer mean the engine summed equals the harness's mean of the same particles' centres in
    the particle dump of the same run at the same steps; the samples are every `every` steps from 0."""
    sc, res, _ = driven(engine)
    layer_probes = [k for k, p in enumerate(sc.probes) if p.kind == "layers"]
    assert len(res.layers) == len(layer_probes) == 2
    last = res.meta["stages"][-1]["end_step"]
    for k, ls in zip(layer_probes, res.layers):
        probe = sc.probes[k]
        bounds, members = resolve(sc, probe)
        assert ls.axis == 1 and np.array_equal(ls.bounds, bounds)
        assert ls.count.tolist() == [m.size for m in members] and ls.count.min() >= 1
        assert np.array_equal(ls.step, np.arange(0, last + 1, probe.every)) and np.allclose(ls.time, ls.step * sc.dt)
        steps, means = dump_means(sc, res, k, members)
        assert np.array_equal(steps, ls.step)  # the dump samples every EVERY, the layers every EVERY or 2 EVERY
        tol = mean_tolerance(ls.count, float(np.abs(means).max()))
        assert np.all(np.abs(ls.position - means) <= tol), np.abs(ls.position - means).max()
        moved = np.ptp(ls.position, axis=0)
        assert moved.max() > 1e-11, moved  # the drive moved the layers (so the comparison means something)
    print(f"\n{engine}: {res.layers[0].position.shape[1]} slabs and 2 layers, {len(res.layers[0].step)} samples, "
          f"layer motion up to {np.ptp(res.layers[0].position, axis=0).max():.3g} m")


@pytest.mark.parametrize("engine", ENGINES)
def test_layers_of_a_single_run(engine, tmp_path):
    """The same in a single run ([run], fixed walls): the walled lattice under gravity."""
    sc = walled_lattice(stages=(), run={"duration": 400 * 8e-8}, gravity={"acceleration": [0.0, -9.81, 0.0]})
    res, _ = run(get_adapter(engine), require_engine(engine), sc, tmp_path)
    for k, ls in zip((1, 2), res.layers):
        steps, means = dump_means(sc, res, k, None)
        assert np.array_equal(steps, ls.step) and ls.step[-1] == sc.n_steps
        assert np.all(np.abs(ls.position - means) <= mean_tolerance(ls.count, float(np.abs(means).max())))
    assert np.ptp(res.layers[0].position, axis=0).min() > 0.0  # every slab moved


# ----------------------------------------------------------------------------- (b) the chirp
def chirp_formula(t: np.ndarray, duration: float) -> np.ndarray:
    """The scenario format's chirp, written from its definition: d = V0 / (2 pi f(t)) sin(phi(t))."""
    f0, f1, v0 = (to_si(CHIRP[k], kind) for k, kind in (("start", "frequency"), ("stop", "frequency"),
                                                         ("velocity_amplitude", "velocity")))
    f = f0 + (f1 - f0) * t / duration
    return v0 / (2 * np.pi * f) * np.sin(2 * np.pi * (f0 * t + (f1 - f0) * t**2 / (2 * duration)))


@pytest.mark.parametrize("engine", ENGINES)
def test_chirp_wall_sits_on_its_formula_then_stays(driven, engine):
    sc, res, _ = driven(engine)
    stage = next(st for st in sc.stages if st.name == "chirp")
    meta = next(m for m in res.meta["stages"] if m["name"] == "chirp")
    top = res.walls[res.walls["wall"] == "top"]
    rows = top[top["stage"] == "chirp"]
    t = (rows["step"].to_numpy() - meta["start_step"]) * sc.dt
    d = rows["position"].to_numpy() - rows["position"].iloc[0]
    n = sc.stage_steps(stage)
    assert len(rows) == len(set(range(0, n + 1, 10)) | {n})
    np.testing.assert_allclose(d, chirp_formula(t, stage.duration), rtol=0, atol=POSITION_ULPS)
    ring = top[top["stage"] == "ring"]["position"].to_numpy()
    assert np.all(ring == rows["position"].iloc[-1])  # the next stage holds the wall where the chirp left it
    assert abs(d[-1]) > 1e-11  # ... which is not where it started
    bottom = res.walls[res.walls["wall"] == "bottom"]["position"].to_numpy()
    assert np.all(bottom == 0.0)


# ----------------------------------------------------------------------------- (c) stage drag
@pytest.mark.parametrize("engine", ENGINES)
def test_free_bead_follows_the_drag_law_stage_by_stage(engine, tmp_path):
    """v(t) = v0 exp(-gamma t / m) with the scene's gamma, then the stage's own, then the scene's again.

    Every engine's one-step factor is 1 - x (x = gamma dt / m; velocity Verlet, leapfrog and
    semi-implicit Euler alike for a force linear in v), within x^2 / 2 of exp(-x); a stage's whole
    decay is within n x^2 / 2 of exp(-n x) plus the one step at each boundary whose force belongs to
    the stage before (x of that stage).
    """
    sc = free_bead()
    res, _ = run(get_adapter(engine), require_engine(engine), sc, tmp_path)
    v = res.particle(0)["vx"].to_numpy()
    m = sc.particle_mass(0)
    gammas = [sc.stage_drag(st) for st in sc.stages]
    assert gammas == [1e-4, 1e-3, 1e-4]
    for meta, gamma, before in zip(res.meta["stages"], gammas, [gammas[0], *gammas[:-1]]):
        a, b = meta["start_step"], meta["end_step"]
        x = gamma * sc.dt / m
        q = v[a + 2:b - 1] / v[a + 1:b - 2]  # one-step factors inside the stage
        assert np.all(np.abs(q - np.exp(-x)) <= x**2), (meta["name"], (q - np.exp(-x)).min() / x**2)
        n = b - a
        whole = v[b] / v[a] / np.exp(-n * x) - 1.0
        assert abs(whole) <= n * x**2 / 2 + max(x, before * sc.dt / m), (meta["name"], whole)
    assert v[-1] < 0.9 * v[0] and np.all(res.particle(0)["vy"] == 0.0)


# ----------------------------------------------------------------------------- (d) LIGGGHTS against LAMMPS
@pytest.mark.liggghts
@pytest.mark.lammps
def test_liggghts_and_lammps_give_the_same_early_layer_series(packing, liggghts, lammps, tmp_path):
    """Same packing, same chirp, frictionless and undamped (contacts both codes compute alike: their
    tangential models differ by O(delta / R) in lever arms and sliding dashpots, which with friction
    parts the layers by 5e-12 m within 100 steps). A packing is chaotic: round-off differences grow
    ~10x every 100 steps, so only the first samples agree to round-off."""
    sc = drive_scene(packing, friction=0.0)
    sc = sc.with_changes(stages=[st.model_dump(mode="json") | {"drag": None} for st in sc.stages])
    got = {e: run(get_adapter(e), info, sc, tmp_path / e)[0] for e, info in (("liggghts", liggghts),
                                                                           ("lammps", lammps))}
    a, b = got["liggghts"].layers[0], got["lammps"].layers[0]
    assert np.array_equal(a.step, b.step) and np.array_equal(a.count, b.count)
    scale = float(np.abs(a.position).max())
    gap = np.abs(a.position - b.position).max(axis=1)
    early = a.step <= EARLY_STEPS
    print("\nLIGGGHTS - LAMMPS, largest layer difference [m] by step: " +
          " ".join(f"{s}:{g:.1e}" for s, g in zip(a.step[::5], gap[::5])))
    assert np.all(gap[early] <= EARLY_ULPS * EPS * scale), gap[early]
    assert gap[0] == 0.0  # the same initial centres, summed in the same (id) order


# ----------------------------------------------------------------------------- what the engine side must not change
@pytest.mark.parametrize("engine", [pytest.param("liggghts", marks=pytest.mark.liggghts),
                                    pytest.param("lammps", marks=pytest.mark.lammps)])
def test_a_layers_probe_changes_no_trajectory(driven, engine, tmp_path):
    """LIGGGHTS runs a layers scene with the hybrid molecular atom style, LAMMPS with chunk computes:
    without the layers probes the particle dump is the same, bit for bit."""
    sc, res, _ = driven(engine)
    plain, _ = run(get_adapter(engine), require_engine(engine), without_layers(sc), tmp_path)
    assert plain.layers == ()
    cols = ["step", "id", "x", "y", "z"]
    assert plain.particles[cols].equals(res.particles[cols])


@pytest.mark.parametrize("engine", [pytest.param("liggghts", marks=pytest.mark.liggghts),
                                    pytest.param("lammps", marks=pytest.mark.lammps)])
def test_stage_drag_is_fix_viscous_bit_for_bit(engine, tmp_path):
    """A stage drag equal to the scene's (the stage-drag fixes and groups) gives the velocities of the
    scene's one fix viscous."""
    info = require_engine(engine)
    own_scene, plain_scene = free_bead(stage_drag=1e-4), free_bead(stage_drag=None)
    assert "stage.drag" in own_scene.features() and "stage.drag" not in plain_scene.features()
    own, _ = run(get_adapter(engine), info, own_scene, tmp_path / "own")
    scene, _ = run(get_adapter(engine), info, plain_scene, tmp_path / "scene")
    assert own.particles[["vx", "vy", "vz"]].equals(scene.particles[["vx", "vy", "vz"]])


# ----------------------------------------------------------------------------- broken outputs
def _copy(work, tmp_path):
    target = tmp_path / "copy"
    shutil.copytree(work, target)
    return target


def _damage(path, damage: str) -> None:
    """Break a layer output: remove it, cut it, garble a value, or move a sum by a particle's worth."""
    if damage == "missing":
        path.unlink()
        return
    sep, row = (" ", 9) if path.suffix == ".dump" else (",", 1)  # the first sample's values
    lines = path.read_text().splitlines()
    if damage == "short":
        lines = lines[: len(lines) // 2]
    else:
        fields = lines[row].split(sep)
        fields[1] = "0.00x1" if damage == "garbled" else repr(float(fields[1]) + 1e-4)
        lines[row] = sep.join(fields)
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("engine", ENGINES)
def test_missing_short_or_garbled_layers_output_is_unreadable(driven, engine, tmp_path):
    """... and so are sums of another membership than the one the harness handed over."""
    sc, _, work = driven(engine)
    suffix = "dump" if engine in ("liggghts", "lammps") else "csv"
    for damage in ("missing", "short", "garbled", "other cells"):
        folder = _copy(work, tmp_path / damage.replace(" ", "-"))
        _damage(folder / f"layers1.{suffix}", damage)
        with pytest.raises(ReadError):
            get_adapter(engine).read_results(sc, folder)


@pytest.mark.parametrize("engine", [pytest.param("liggghts", marks=pytest.mark.liggghts),
                                    pytest.param("yade", marks=pytest.mark.yade)])
def test_non_finite_layers_mean_the_run_blew_up(driven, engine, tmp_path):
    sc, _, work = driven(engine)
    folder = _copy(work, tmp_path)
    suffix = "dump" if engine == "liggghts" else "csv"
    path = folder / f"layers2.{suffix}"
    sep = " " if suffix == "dump" else ","
    lines = path.read_text().splitlines()
    fields = lines[-1].split()[:-1] if suffix == "dump" else lines[-1].split(",")[:-1]
    lines[-1] = sep.join([*fields, "nan"])  # the last sample of the last cell
    path.write_text("\n".join(lines) + "\n")
    outcome = validate(get_adapter(engine), sc, Outcome(sc, engine, RunRecord(engine, "ok", str(folder))), folder)
    assert outcome.record.status == "blew up" and "layers" in outcome.record.message
