"""LIGGGHTS 3.x adapter: the study's own engine, `pair_style gran model hertz tangential history`."""

from __future__ import annotations

import os
import re
import subprocess
import tempfile
from pathlib import Path
from typing import ClassVar

import numpy as np
import pandas as pd

from ...scenarios import Scenario
from .. import lammps_family as lf
from ..mapping import chirp_arguments, envelope_arguments, rigid_wall_stand_in
from . import mapping
from ..mpi import SESSION_BASE, mpi_env
from ..base import EXACT, Adapter, AdapterError, EngineCost, Job, Limit, ReadError, Support
from ..layers import cell_plan
from ..results import WALL_COLUMNS, Results
from ..text import num

DECK = "in.liggghts"
LOG = "log.liggghts"
#: LIGGGHTS refuses Young's moduli outside [5e6, 1e9] Pa in SI unless told the particles are so
HARD_ABOVE, SOFT_BELOW = 1e9, 5e6
#: LIGGGHTS refuses coefficientRestitution <= this ("0.05 < coefficientRestitution <= 1 required")
RESTITUTION_ABOVE = 0.05
_VERSION = re.compile(r"LIGGGHTS \(Version (LIGGGHTS-\S+ [0-9][\w.]*)")
#: how a wall that a stage moves is driven (see "staged protocols" below)
_MOVING = ("a mesh plane spanning the cross-section (bit for bit the forces of a primitive plane, except on a "
           "bead centred within ~1e-5 R of the mesh's boundary edge, which LIGGGHTS under-loads) moved by fix "
           "move/mesh linear/variable, its velocity a formula per stage; ")


class LiggghtsAdapter(Adapter):
    """Scenario -> LIGGGHTS deck + data file; LIGGGHTS dumps -> :class:`Results`."""

    name = "liggghts"
    env_var = "DEMXVAL_LIGGGHTS"
    install_hint = "apt-get install -y liggghts"
    parallelism: ClassVar[str | None] = "mpi"  # MPI ranks under mpirun
    #: measured 2026-12-17 on the 2-core build machine (one core per run; ``python3 -m demxval.cost
    #: --from-store S`` on a quick suite's and a ci packings suite's store, demxval/cost.py says how)
    cost: ClassVar[EngineCost] = EngineCost(0.17, 1.4e7, "shipped")
    plot_style: ClassVar[dict] = dict(color="tab:blue", marker="o")
    capabilities: ClassVar[dict[str, Support]] = {
        "sphere": EXACT,
        "hertz_mindlin": EXACT,
        "wall.plane": Support("exact", "fix wall/gran primitive: R* = R, infinite mass"),
        "wall.rigid": Support("exact", "the wall's atom type gets the stand-in material of mapping.rigid_wall_stand_in "
                                       "(Y_w = 2^60 Y/(1 - nu^2), nu_w = 0), whose compliance is below half an ulp "
                                       "of the particle's: Y* and G* are the particle's alone to the last bit"),
        "periodic": EXACT,
        "damping.tensile_allowed": EXACT,
        "damping.tensile_clamped": Support("exact", "limitForce on"),
        "rolling.constant_directional_torque": Support("exact", "rolling_friction cdt"),
        "drag": Support("exact", "fix viscous"),
        "gravity": EXACT,
        "polydisperse": EXACT,
        "initial_spin": EXACT,
        "probe.walls": Support("exact", "fix wall/gran store_force, summed over particles"),
        "stages": Support("exact", "successive `run ... pre no` after one `run 0` (no set-up between stages); "
                                   "write_dump of the state at 17 digits at each stage end"),
        "wall.servo": Support("exact", _MOVING + "the contract's servo law as an inlined formula (exact clamp), "
                                       "from the wall force of step n (store_force reduce) for the move to n + 1"),
        "wall.motion": Support("exact", _MOVING + "constant normal velocity"),
        "wall.oscillation": Support("exact", _MOVING + "per-step velocity [d(t_n+1) - d(t_n)] / dt, so the "
                                             "wall sits on d(t) at every step"),
        "wall.shear": Support("exact", _MOVING + "the mesh translates in its plane (periodic images follow): "
                                       "the same forces as fix wall/gran ... shear"),
        "stage.until": Support("exact", "loop of `run check_every` + `if` on an inlined condition + `jump`"),
        "stage.drag": Support("exact", "a telescoping sum of fix viscous: a fix of each change of gamma on a group "
                                       "that takes every particle when its stage starts (groups only grow in "
                                       "LIGGGHTS, no fix is created between stages): bit for bit fix viscous "
                                       "until the first change, within an ulp of the force after it; no cost "
                                       "beyond fix viscous (callgrind)"),
        "wall.chirp": Support("exact", _MOVING + "per-step velocity [d(t_n+1) - d(t_n)] / dt of the chirp "
                                       "formula (mapping.chirp_expression), so the wall sits on d(t) at every step"),
        "stage.contacts": Support("exact", "pair contacts: compute pair/gran/local (force_normal, "
                                           "force_tangential) evaluated at the stage's last step (update_on_run_end: "
                                           "the force recomputed at the end-of-step velocities, history untouched), "
                                           "write_dump local at 17 digits; wall contacts: each wall's per-atom "
                                           "store_force (one contact per particle and plane; the force of the last "
                                           "step), split into |F.n| and the rest"),
        "wall.envelope": Support("exact", _MOVING + "per-step velocity [d(t_n+1) - d(t_n)] / dt of the enveloped "
                                          "sinusoid (mapping.envelope_expression), so the wall sits on d(t) at every step"),
        "probe.layers": Support("exact", "each particle's cell (adapters/layers.py) as its molecule ID (atom_style "
                                         "hybrid sphere molecular: the same forces, bit for bit), summed per "
                                         "molecule by compute atom/molecule in one pass; a one-atom dump of the "
                                         "sums at 17 digits every `every` steps; " +
                                         "per step at 900 beads sampled every 20 steps: +0.75 % for 2 layers, +3.7 % for 54 slabs (callgrind; bench/bench_layers.py)"),
    }
    limits: ClassVar[tuple[Limit, ...]] = (
        Limit("restitution", "contact.damping.restitution", f"{RESTITUTION_ABOVE:g} < e <= 1", "unsupported",
              "LIGGGHTS stops at its first run: '0.05 < coefficientRestitution <= 1 required' (global_properties.cpp); "
              "e = 0 (perfectly plastic) is out", lambda sc: _low_restitution(sc)),
        Limit("poisson_ratio", "materials.poisson_ratio", "0 <= nu < 0.5", "unsupported",
              "LIGGGHTS stops at its first run: '0 <= poissonsRatio <= 0.5 required' (global_properties.cpp); "
              "an auxetic (negative nu) material is out", lambda sc: _negative_poisson(sc)),
        Limit("stiffness_switches", "materials.youngs_modulus", f"{SOFT_BELOW:g} Pa <= Y <= {HARD_ABOVE:g} Pa without "
              "a switch", "note", "LIGGGHTS refuses moduli outside [5e6, 1e9] Pa in SI units unless told: the deck "
              "says hard_particles yes above 1e9 Pa, soft_particles yes below 5e6 Pa (a rigid wall's stand-in "
              "material is above); the contact law is the same", lambda sc: _switched_moduli(sc)),
        Limit("moving_walls", "stages.walls", "at most two moving walls, facing each other along one axis",
              "unsupported", "LIGGGHTS has one mesh wall fix, whose store_force sums all meshes per particle: two "
              "moving walls are told apart by the side of their midplane a particle is on",
              lambda sc: moving_walls_problem(sc)),
    )
    variants: ClassVar[dict[str, str]] = {
        "native_damping": "LIGGGHTS' own coefficientRestitution input: the same number as the "
                          "harness mapping (LIGGGHTS defines the reference damping model), so the "
                          "same deck",
    }

    # ---------------------------------------------------------------- discovery
    def default_argv(self) -> list[str]:
        return ["liggghts"]

    def probe_version(self, argv: tuple[str, ...]) -> str:
        """Version from the banner of ``liggghts -h`` (run in a scratch folder, no log file)."""
        with tempfile.TemporaryDirectory(prefix="demxval-liggghts-") as scratch:
            proc = subprocess.run([*argv, "-log", "none", "-h"], cwd=scratch, capture_output=True, text=True,
                                  timeout=60, stdin=subprocess.DEVNULL,
                                  env={**os.environ, **mpi_env(), SESSION_BASE: scratch})
        match = _VERSION.search(proc.stdout + proc.stderr)
        if not match:
            raise AdapterError(f"no 'LIGGGHTS (Version ...)' banner from {' '.join(argv)} -h "
                               f"(exit code {proc.returncode})")
        return match.group(1)

    # ---------------------------------------------------------------- translation
    def write_inputs(self, scenario: Scenario, variant: str | None = None) -> Job:
        """The deck ``in.liggghts`` and the data file; pure, nothing is written.

        ``variant="native_damping"`` gives the same job: LIGGGHTS' native restitution input is
        the harness mapping (see :func:`mapping.liggghts_restitution`).
        """
        if variant is not None and variant not in self.variants:
            raise ValueError(f"liggghts has no variant {variant!r}; it has: {sorted(self.variants)}")
        plan = cell_plan(scenario)
        files = {lf.DATA_FILE: lf.data_file(scenario, None if plan is None else plan.cell, len(atom_types(scenario)))}
        if scenario.stages:
            deck = "\n".join(staged_deck_lines(scenario)) + "\n"
            files.update({mesh_file(j): stl_text(scenario, scenario.walls[j]) for j in moving_walls(scenario)})
            outputs = (lf.STAGES_FILE, START_RECORD,
                       *(f(k) for k in range(len(scenario.stages)) for f in (lf.stage_dump, stage_walls)),
                       *lf.contact_outputs(scenario),
                       *(lf.probe_file(k) for k, p in enumerate(scenario.probes) if p.kind == "particles"))
        else:
            deck = "\n".join(deck_lines(scenario)) + "\n"
            outputs = tuple(lf.probe_file(k) for k, p in enumerate(scenario.probes) if p.kind != "layers")
        outputs += lf.layer_outputs(scenario)
        return Job(self.name, {DECK: deck, **files},
                   ("{engine}", "-in", DECK, "-log", LOG, "-echo", "screen", "-nocite"), outputs,
                   mpi_env())

    # ---------------------------------------------------------------- reading
    def log_events(self, scenario: Scenario, workdir: Path) -> list:
        """Lost atoms (with the first step a dump lost them), dangerous builds and warnings of the log."""
        return lf.log_events(scenario, Path(workdir), self.name)

    def read_results(self, scenario: Scenario, workdir: Path) -> Results:
        """Canonical tables from the probe dumps; :class:`ReadError` if any is missing or short."""
        workdir = Path(workdir)
        if scenario.stages:
            return read_staged(scenario, workdir)
        return lf.probe_results(scenario, workdir, self.name, wall_table, _logged_version(workdir))


# ----------------------------------------------------------------------------- deck sections
def deck_lines(sc: Scenario) -> list[str]:
    """The whole deck, section by section; every command is for something the scene has."""
    plan = cell_plan(sc)
    return [
        lf.title_line(sc),
        *lf.header_lines(sc, atom_style(plan)),
        "communicate single vel yes",
        *lf.read_data_lines(),
        *lf.neighbor_lines(sc),
        *material_lines(sc),
        *pair_lines(sc),
        *wall_lines(sc),
        *lf.body_force_lines(sc),
        *lf.integrate_lines(sc),
        *lf.output_lines(sc, wall_attributes(sc), "format"),
        *layer_sum_lines(sc, plan),
        *lf.layer_lines(sc, plan, "format"),
        *lf.run_lines(sc),
    ]


# ----------------------------------------------------------------------------- layers probes
def atom_style(plan) -> str:
    """``sphere``, or with layers probes ``hybrid sphere molecular``: the molecule ID carries the cell."""
    return "sphere" if plan is None else "hybrid sphere molecular"


def layer_sum_lines(sc: Scenario, plan) -> list[str]:
    """LIGGGHTS' cell sums (adapters/layers.py): each particle's cell is its molecule ID, read from the
    data file (0: in no cell); `compute atom/molecule` sums the axis coordinate per molecule in one
    pass over the particles, molecules 1..C in order (every one is occupied), into ``c_dx_lsum``.

    LIGGGHTS 3.8 has no chunks, and its groups (at most 32) cannot hold 60 slabs; the molecular
    sub-style changes no force (bit-identical runs). All of it costs +0.75 % per step for 2 layers and
    +3.7 % for 54 slabs sampled every 20 steps at 900 beads (callgrind; bench/bench_layers.py), the
    hybrid atoms' communication included.
    """
    if plan is None:
        return []
    a = "xyz"[plan.axis]
    return [f"group dx_lay molecule <> 1 {plan.n_cells}",
            f"compute dx_lx dx_lay property/atom {a}",
            f"compute {lf.LAYER_SUMS} dx_lay atom/molecule c_dx_lx"]


def _per_pair(n: int, value: float) -> str:
    """A ``peratomtypepair`` matrix with one value for every pair of the n types."""
    return f"peratomtypepair {n} " + " ".join([num(value)] * (n * n))


#: the key of :func:`atom_types` for the stand-in material of rigid walls (not a material name)
RIGID = "(rigid)"


def atom_types(sc: Scenario) -> dict[str, int]:
    """Atom type of each material, and of the rigid walls' stand-in (:data:`RIGID`) after them if any."""
    types = lf.material_types(sc)
    return {**types, RIGID: len(types) + 1} if any(w.rigid for w in sc.walls) else types


def type_moduli(sc: Scenario) -> list[tuple[float, float]]:
    """(Y, nu) of each atom type: the materials (in :func:`lf.typed_materials` order), then :func:`~demxval.adapters.mapping.rigid_wall_stand_in` for rigid walls."""
    moduli = [(m.youngs_modulus, m.poisson_ratio) for m in lf.typed_materials(sc)]
    if RIGID in atom_types(sc):
        used = {p.material for p in sc.particles}
        moduli.append(rigid_wall_stand_in([(m.youngs_modulus, m.poisson_ratio) for m in sc.materials
                                                   if m.name in used]))
    return moduli


def wall_type(sc: Scenario, w) -> int:
    """Atom type a wall's fix gives its contacts: its material's, or the rigid stand-in's."""
    return atom_types(sc)[RIGID if w.rigid else w.material]


def material_lines(sc: Scenario) -> list[str]:
    """Stiffness range switches and the ``fix property/global`` material tables."""
    table = type_moduli(sc)
    n = len(table)
    moduli = [y for y, _ in table]
    damping = sc.contact.damping
    lines = []
    if max(moduli) > HARD_ABOVE:
        lines.append("hard_particles yes")
    if min(moduli) < SOFT_BELOW:
        lines.append("soft_particles yes")
    lines += [
        "fix m_youngs all property/global youngsModulus peratomtype " + " ".join(num(y) for y in moduli),
        "fix m_poisson all property/global poissonsRatio peratomtype " + " ".join(num(nu) for _, nu in table),
        "fix m_restitution all property/global coefficientRestitution "
        + _per_pair(n, mapping.liggghts_restitution(damping.restitution if damping else None)),
        "fix m_friction all property/global coefficientFriction " + _per_pair(n, sc.contact.friction),
    ]
    if sc.contact.rolling is not None:
        mu_r = mapping.liggghts_rolling_friction(sc.contact.rolling.coefficient)
        lines.append("fix m_rolling all property/global coefficientRollingFriction " + _per_pair(n, mu_r))
    return lines


def _models(sc: Scenario) -> str:
    """The model keywords shared by the pair style and the walls."""
    models = "model hertz tangential history"
    if sc.contact.rolling is not None:
        models += " rolling_friction cdt"
    return models


def _limit_force(sc: Scenario) -> str:
    """`` limitForce on`` for a clamped damped contact (after all model keywords), else ''."""
    damping = sc.contact.damping
    return " limitForce on" if damping is not None and damping.tensile == "clamped" else ""


def pair_lines(sc: Scenario) -> list[str]:
    """Hertz-Mindlin between particles."""
    return [f"pair_style gran {_models(sc)}{_limit_force(sc)}", "pair_coeff * *"]


def wall_lines(sc: Scenario) -> list[str]:
    """One primitive plane per wall (fix ids ``wall0``, ``wall1``...: no scenario name in the deck)."""
    store = " store_force yes" if any(p.kind == "walls" for p in sc.probes) else ""
    return [
        f"fix wall{j} all wall/gran {_models(sc)} primitive type {wall_type(sc, w)} "
        f"{'xyz'[w.axis]}plane {num(w.offset)}{store}{_limit_force(sc)}"
        for j, w in enumerate(sc.walls)
    ]


def wall_attributes(sc: Scenario) -> list[str]:
    """Per-atom force of each wall on the particles (``store_force``), in wall order."""
    return ["id"] + [f"f_force_wall{j}[{c}]" for j in range(len(sc.walls)) for c in (1, 2, 3)]


# ----------------------------------------------------------------------------- reading
def wall_table(sc: Scenario, probe, path: Path) -> pd.DataFrame:
    """Force of the particles on each wall: minus the sum of the walls' per-atom forces."""
    steps, columns, data = lf.read_dump(path, "liggghts")
    lf.check_steps(sc, steps, probe.every, path, "liggghts")
    rows = []
    for j, w in enumerate(sc.walls):
        try:
            idx = [columns.index(f"f_force_wall{j}[{c}]") for c in (1, 2, 3)]
        except ValueError:
            raise ReadError(f"{path}: no force columns for wall {j} (has {columns})") from None
        force = -data[:, :, idx].sum(axis=1)
        rows.append(pd.DataFrame({"step": steps, "time": steps * sc.dt, "wall": w.name, "position": 0.0,
                                  "fx": force[:, 0], "fy": force[:, 1], "fz": force[:, 2]}))
    return pd.concat(rows, ignore_index=True) if rows else pd.DataFrame(columns=list(WALL_COLUMNS))


def _logged_version(workdir: Path) -> str:
    """Engine version from the banner at the top of the run's screen output ('' if absent)."""
    match = lf.logged_banner(workdir, LOG, _VERSION)
    return match.group(1) if match else ""


# ============================================================================= staged protocols
# A wall that some stage moves (servo or motion) is a two-triangle mesh over the box cross-section
# (`fix mesh/surface/stress`, the reference point its position) under the one `fix wall/gran ...
# mesh` that LIGGGHTS allows, moved by one `fix move/mesh linear/variable` whose velocity formulas
# hold a term per stage that drives it, selected by the stage index; the walls that never move
# stay the pair decks' primitive planes. (A mesh plane gives bit for bit the forces of a primitive
# plane, across the periodic boundary too; its force is read from `store_force`, not the stress
# module, whose total counts a set-up twice.)
# Everything is defined before a `run 0`; every later run is `pre no`, so the integration never
# passes another set-up (one would recompute forces with the mesh at rest and, in the stress
# module, add a second copy of the wall force). `until` is a loop of `run check_every` + `if` +
# `jump`; wall records are a dump of one atom's atom-style variables (17 digits), written every
# record_every steps of the stage by `dump_modify every v_...`; each stage ends with a line in
# stages.txt and `write_dump`s of the state and of the wall record.

RECORDS_FILE = "walls.dump"
START_RECORD = "walls_start.dump"


def stage_walls(k: int) -> str:
    """End-of-stage wall record of stage ``k`` (a `write_dump` of the record atom)."""
    return f"stage{k}.walls"


def mesh_file(j: int) -> str:
    """STL file of wall ``j``'s mesh."""
    return f"wall{j}.stl"


def moving_walls(sc: Scenario) -> list[int]:
    """Indices of the walls some stage servoes or moves (these become meshes)."""
    return [j for j, w in enumerate(sc.walls) if any(w.name in st.walls and
            (st.walls[w.name].servo is not None or st.walls[w.name].motion is not None) for st in sc.stages)]


def moving_walls_problem(sc: Scenario) -> str | None:
    """The moving walls LIGGGHTS cannot tell apart, in words (None if it can).

    LIGGGHTS allows one mesh wall fix, whose `store_force` sums all meshes per particle: two
    meshes are told apart by which side of their midplane a particle is, so they must be normal to
    the same axis (at most two, facing each other).
    """
    moving = moving_walls(sc)
    if len(moving) > 2 or len({sc.walls[j].axis for j in moving}) > 1 or (
            len(moving) == 2 and sc.walls[moving[0]].sign == sc.walls[moving[1]].sign):
        return f"walls {[sc.walls[j].name for j in moving]} move in some stage"
    return None


def check_moving_walls(sc: Scenario) -> None:
    """Raise :class:`AdapterError` unless the moving walls can have separate forces (:func:`moving_walls_problem`)."""
    problem = moving_walls_problem(sc)
    if problem:
        raise AdapterError(f"liggghts: {problem}; LIGGGHTS has one mesh wall fix, so at most two moving walls facing "
                           "each other along one axis are supported")


def _low_restitution(sc: Scenario) -> str | None:
    d = sc.contact.damping
    return f"e = {d.restitution:g}" if d is not None and not d.restitution > RESTITUTION_ABOVE else None


def _negative_poisson(sc: Scenario) -> str | None:
    bad = [f"{m.name}: nu = {m.poisson_ratio:g}" for m in sc.materials if m.poisson_ratio < 0]
    return "; ".join(bad) or None


def _switched_moduli(sc: Scenario) -> str | None:
    """Which switch the deck emits for this scene's moduli (None: neither)."""
    moduli = [y for y, _ in type_moduli(sc)]
    parts = [f"{word} yes for Y = {y:.4g} Pa" for word, y, on in (
        ("hard_particles", max(moduli), max(moduli) > HARD_ABOVE), ("soft_particles", min(moduli), min(moduli) < SOFT_BELOW))
        if on]
    return "; ".join(parts) or None


def stl_text(sc: Scenario, w) -> str:
    """Two triangles covering the box cross-section in the plane of wall ``w`` (normal into the particles)."""
    a = w.axis
    b, c = [k for k in range(3) if k != a]
    if w.sign < 0:
        b, c = c, b  # keep (e_b x e_c) along the normal
    lo, hi = sc.domain.lo, sc.domain.hi

    def vertex(ub: float, uc: float) -> str:
        p = [0.0, 0.0, 0.0]
        p[a], p[b], p[c] = w.offset, ub, uc
        return "vertex " + " ".join(num(x) for x in p)

    corners = [(lo[b], lo[c]), (hi[b], lo[c]), (hi[b], hi[c]), (lo[b], hi[c])]
    normal = " ".join(num(x) for x in w.normal)
    lines = ["solid wall"]
    for tri in ((0, 1, 2), (0, 2, 3)):
        lines += [f"facet normal {normal}", "outer loop", *(vertex(*corners[i]) for i in tri), "endloop", "endfacet"]
    return "\n".join(lines + ["endsolid wall"]) + "\n"


def _force_compute(j: int) -> str:
    """`compute reduce` id that sums, over the particles, the force wall j puts on them (x y z)."""
    return f"dx_fw{j}"


def _stress(sc: Scenario, j: int) -> str:
    w = sc.walls[j]
    return mapping.liggghts_wall_stress_expression(f"c_{_force_compute(j)}[{w.axis + 1}]", w.sign,
                                                   sc.cross_section(w))


def _mask(sc: Scenario, j: int) -> str:
    """Atom-style factor that keeps the particles on wall j's side of the moving walls' midplane ('' if one)."""
    moving = moving_walls(sc)
    if len(moving) < 2:
        return ""
    w = sc.walls[j]
    ref = "+".join(f"f_mesh{m}[{7 + w.axis}]" for m in moving)
    return f"*({'xyz'[w.axis]}{'<' if w.sign > 0 else '>'}0.5*({ref}))"


def _wall_fix_lines(sc: Scenario) -> list[str]:
    """A primitive plane per fixed wall, a mesh per moving wall, and the one wall fix of the meshes."""
    moving = moving_walls(sc)
    lines = []
    for j, w in enumerate(sc.walls):
        if j in moving:
            point = " ".join(num(x) for x in w.point)
            lines.append(f"fix mesh{j} all mesh/surface/stress file {mesh_file(j)} type {wall_type(sc, w)} "
                         f"reference_point {point}")
        else:
            lines.append(f"fix wall{j} all wall/gran {_models(sc)} primitive type {wall_type(sc, w)} "
                         f"{'xyz'[w.axis]}plane {num(w.offset)} store_force yes{_limit_force(sc)}")
    if moving:
        meshes = " ".join(f"mesh{j}" for j in moving)
        lines.append(f"fix walls all wall/gran {_models(sc)} mesh n_meshes {len(moving)} meshes {meshes} "
                     f"store_force yes{_limit_force(sc)}")
    return lines


def _force_lines(sc: Scenario) -> list[str]:
    """Per wall, the summed force its fix stores on the particles (a mesh's share by :func:`_mask`)."""
    lines, moving = [], moving_walls(sc)
    for j in range(len(sc.walls)):
        if j in moving and _mask(sc, j):
            lines += [f"variable dx_m{j}{a} atom f_force_walls[{c}]{_mask(sc, j)}" for c, a in enumerate("xyz", 1)]
            cols = " ".join(f"v_dx_m{j}{a}" for a in "xyz")
        else:
            fid = "walls" if j in moving else f"wall{j}"
            cols = " ".join(f"f_force_{fid}[{c}]" for c in (1, 2, 3))
        lines.append(f"compute {_force_compute(j)} all reduce sum {cols}")
    return lines


def staged_wall_lines(sc: Scenario) -> list[str]:
    """The walls, their force sums, and a mover with its velocity formulas per moving wall."""
    check_moving_walls(sc)
    lines = [*_wall_fix_lines(sc), *_force_lines(sc)]
    for j in moving_walls(sc):
        lines += [f"variable dx_w{j}v{a} equal {f}" for a, f in zip("xyz", velocity_formulas(sc, j))]
        lines.append(f"fix move{j} all move/mesh mesh mesh{j} linear/variable " +
                     " ".join(f"v_dx_w{j}v{a}" for a in "xyz"))
    return lines


def velocity_formulas(sc: Scenario, j: int) -> list[str]:
    """Mesh j's velocity (x y z) over the whole protocol: each stage's term switched on by ``v_dx_k``.

    `move/mesh` finds its variables once, by index, and redefining a LIGGGHTS variable moves it to
    the end of the list: so these are defined once (before any variable that is ever redefined)
    and select the current stage with ``(v_dx_k==k)``, which is exactly 1 or 0 (the sum is the
    stage's formula exactly). Stages that leave wall j alone have no term.
    """
    terms = [[], [], []]
    for k, stage in enumerate(sc.stages):
        for a, f in enumerate(_velocity(sc, stage, j)):
            if f != "0.0":
                terms[a].append(f"(v_dx_k=={k})*({f})")
    return ["+".join(t) or "0.0" for t in terms]


def _record_columns(sc: Scenario) -> tuple[list[str], list[str]]:
    """Atom-style variables of a wall record: per moving wall its point (x y z), per wall the force
    the particles exert on it (x y z): minus what its fix puts on them. Values are read directly
    from the fixes and computes (full precision)."""
    lines, names = [], []
    for j in range(len(sc.walls)):
        if j in moving_walls(sc):
            for a in "xyz":
                lines.append(f"variable dx_r{j}p{a} atom f_mesh{j}[{7 + 'xyz'.index(a)}]")
                names.append(f"v_dx_r{j}p{a}")
        for c, a in enumerate("xyz", 1):
            lines.append(f"variable dx_r{j}f{a} atom -c_{_force_compute(j)}[{c}]")
            names.append(f"v_dx_r{j}f{a}")
    return lines, names


def record_attributes(sc: Scenario) -> list[str]:
    """Columns of the wall record dumps: ``id`` then :func:`_record_columns`."""
    return ["id", *_record_columns(sc)[1]]


def _format(n: int) -> str:
    return " ".join(["%d"] + [lf.FULL_PRECISION] * (n - 1))


def monitor_lines(sc: Scenario) -> list[str]:
    """Kinetic energy, wall records and thermo output of every quantity a stage check or record reads.

    Thermo (first and last step of each run) makes each compute current at the end of a run,
    where `if`, `print` and `write_dump` evaluate them.
    """
    var_lines, _ = _record_columns(sc)
    attrs = record_attributes(sc)
    forces = " ".join(f"c_{_force_compute(j)}[{c}]" for j in range(len(sc.walls)) for c in (1, 2, 3))
    return [
        "compute dx_ke all ke",
        "variable dx_k equal -1",
        "variable dx_step equal step",
        "variable dx_s0 equal 0",
        "variable dx_next equal step+1",
        *var_lines,
        "group dx_rec id 1",
        f"dump dx_rec dx_rec custom 1 {RECORDS_FILE} {' '.join(attrs)}",
        f'dump_modify dx_rec every v_dx_next format "{_format(len(attrs))}"',
        f"thermo_style custom step atoms c_dx_ke {forces}".rstrip(),
        "thermo 0",
        "thermo_modify lost error norm no",
    ]


def _write_record(sc: Scenario, filename: str) -> str:
    attrs = record_attributes(sc)
    return f'write_dump dx_rec custom {filename} {" ".join(attrs)} modify format "{_format(len(attrs))}"'


def until_expression(sc: Scenario, stage) -> str:
    """The stage's `until` as one LIGGGHTS condition (1 when ALL its conditions hold)."""
    u, conds = stage.until, []
    if u.mean_speed is not None:
        conds.append(f"(sqrt(2*c_dx_ke/mass(all))<{num(u.mean_speed)})")
    for j, w in enumerate(sc.walls):
        ctl = stage.walls.get(w.name)
        if ctl is None:
            continue
        if u.stress_error is not None and ctl.servo is not None:
            s = ctl.servo.stress
            conds.append(f"(abs({_stress(sc, j)}-{num(s)})/{num(s)}<{num(u.stress_error)})")
        if u.min_stress is not None and (ctl.servo is not None or ctl.motion is not None):
            conds.append(f"({_stress(sc, j)}>={num(u.min_stress)})")
    return "&&".join(conds) or "1"


def _velocity(sc: Scenario, stage, j: int) -> list[str]:
    """Formulas of mesh j's velocity (x y z) in a stage: the servo law, a motion, or at rest."""
    w = sc.walls[j]
    ctl = stage.walls.get(w.name)
    out = ["0.0", "0.0", "0.0"]
    if ctl is None:
        return out
    normal = "0.0"
    if ctl.servo is not None:
        s = ctl.servo
        normal = mapping.liggghts_servo_velocity_expression(_stress(sc, j), s.stress, s.k, s.max_velocity)
    elif ctl.motion is not None:
        m = ctl.motion
        chirp = None if m.chirp is None else chirp_arguments(m.chirp, stage.duration)
        env = None if m.envelope is None else envelope_arguments(m.envelope, stage.duration)
        normal = mapping.liggghts_motion_velocity_expression(m.velocity, m.amplitude, m.frequency, sc.dt, "v_dx_s0",
                                                             chirp, env)
        out = [num(v) for v in m.tangential_velocity]
    out[w.axis] = normal if w.sign > 0 or normal == "0.0" else f"(-{normal})"
    return out


def staged_drag_lines(sc: Scenario) -> list[str]:
    """Per-stage drag (feature stage.drag) as a telescoping sum of `fix viscous`: stage 0's gamma on all
    particles, and for each later stage whose gamma changes a fix of the difference (negative when it
    falls) on a group that starts empty and takes every particle when that stage starts (LIGGGHTS'
    groups only grow, and no fix may be created after the set-up). In stage k the fixes add up to
    -gamma_k v: bit for bit fix viscous until the first change, within an ulp of the force after it.
    An atom-style `fix addforce` would be exact but costs 14 % of every step at 900 beads (callgrind)."""
    if "stage.drag" not in sc.features():
        return []
    gammas = lf.stage_gammas(sc)
    lines = [f"fix drag all viscous {num(gammas[0])}"] if gammas[0] else []
    for k in _drag_changes(gammas):
        lines += [f"group dx_drag{k} id 0", f"fix drag{k} dx_drag{k} viscous {num(gammas[k] - gammas[k - 1])}"]
    return lines


def _drag_changes(gammas: list[float]) -> list[int]:
    """The stages after the first whose drag differs from the stage before."""
    return [k for k in range(1, len(gammas)) if gammas[k] != gammas[k - 1]]


def _end_line(k: int, how: str) -> str:
    return f'print "end {k} ${{dx_s0}} ${{dx_step}} {how}" append {lf.STAGES_FILE} screen no'


def _stage_run_lines(sc: Scenario, k: int) -> list[str]:
    """Stage k's runs: chunks of check_every steps, each followed by the until check, then the rest."""
    stage = sc.stages[k]
    n = sc.stage_steps(stage)
    if stage.until is None:
        return [f"run {n} pre no post no", _end_line(k, "duration")]
    c = min(stage.until.check_every, n)
    full, rest = divmod(n, c)
    lines = [f"variable dx_n{k} loop {full}", f"label dx_l{k}", f"run {c} pre no post no",
             f'if "${{dx_done}} > 0.5" then "jump SELF dx_u{k}"', f"next dx_n{k}", f"jump SELF dx_l{k}"]
    if rest:
        lines.append(f"run {rest} pre no post no")
    return lines + [_end_line(k, "duration"), f"jump SELF dx_a{k}", f"label dx_u{k}", _end_line(k, "until"),
                    f"label dx_a{k}"]


def stage_lines(sc: Scenario, k: int) -> list[str]:
    """Stage k: its start step, record clock, wall velocities and check; its runs; its end state."""
    stage = sc.stages[k]
    r = lf.record_every(sc, stage)
    lines = [f"# stage {k} of {len(sc.stages)}: {stage.kind}, at most {sc.stage_steps(stage)} steps",
             "variable dx_s0 equal ${dx_step}",
             f"variable dx_next equal v_dx_s0+{r}*(floor((step-v_dx_s0)/{r})+1)"]
    lines.append(f"variable dx_k equal {k}")
    if "stage.drag" in sc.features() and k in _drag_changes(lf.stage_gammas(sc)):
        lines.append(f"group dx_drag{k} union all")
    if stage.until is not None:
        lines.append(f"variable dx_done equal {until_expression(sc, stage)}")
    fmt = _format(len(lf.STATE_ATTRIBUTES))
    return [*lines, *_stage_run_lines(sc, k),
            f'write_dump all custom {lf.stage_dump(k)} {" ".join(lf.STATE_ATTRIBUTES)} modify sort id format "{fmt}"',
            _write_record(sc, stage_walls(k)), *contact_dump_lines(sc, k)]


# ----------------------------------------------------------------------------- contact tables
#: the local compute of the pair contacts: atom ids (and a periodic flag), normal and tangential force vectors
PAIR_CONTACTS = "dx_cp"
_PAIR_COLUMNS = 9


def contact_compute_lines(sc: Scenario) -> list[str]:
    """The pair contacts' local compute, defined before the one set-up if some stage asks for contacts.

    ``update_on_run_end yes`` evaluates it at the last step of every run (the force recomputed at the
    end-of-step state, history untouched: LIGGGHTS' compute_pgl), so a `write_dump` between runs may
    read it; it costs nothing on the other steps.
    """
    if "stage.contacts" not in sc.features():
        return []
    return [f"compute {PAIR_CONTACTS} all pair/gran/local update_on_run_end yes id force_normal force_tangential"]


def wall_force_columns(sc: Scenario) -> list[list[tuple[str, str, str]]]:
    """Per wall, the per-atom columns of the force it puts on each particle: a primitive plane's
    store_force, a mesh's share of the mesh fix's store_force (masked when two meshes move)."""
    out, moving = [], moving_walls(sc)
    for j in range(len(sc.walls)):
        if j in moving and _mask(sc, j):
            out.append([tuple(f"v_dx_m{j}{a}" for a in "xyz")])
        else:
            fid = "walls" if j in moving else f"wall{j}"
            out.append([tuple(f"f_force_{fid}[{c}]" for c in (1, 2, 3))])
    return out


def contact_dump_lines(sc: Scenario, k: int) -> list[str]:
    """Stage k's contact table, if it asks for one: the pair contacts and every particle's wall forces."""
    if sc.stages[k].contacts is None:
        return []
    cols = " ".join(f"c_{PAIR_CONTACTS}[{c}]" for c in range(1, _PAIR_COLUMNS + 1))
    # every column of a local dump is a double, the ids too (a %d of one prints garbage)
    fmt = " ".join([lf.FULL_PRECISION] * _PAIR_COLUMNS)
    lines = [f'write_dump all local {lf.contact_pairs_file(k)} {cols} modify format "{fmt}"']
    if sc.walls:
        walls = [c for groups in wall_force_columns(sc) for g in groups for c in g]
        lines.append(f'write_dump all custom {lf.contact_walls_file(k)} id {" ".join(walls)} modify sort id '
                     f'format "{_format(1 + len(walls))}"')
    return lines


def read_contacts(sc: Scenario, workdir: Path, k: int, step: int):
    """Stage k's contact table (None if it asked for none): pair rows (ids, |Fn|, |Ft| of the force
    vectors), wall contacts from the per-atom wall forces."""
    if sc.stages[k].contacts is None:
        return None
    rows = lf.read_local_dump(workdir / lf.contact_pairs_file(k), step, "liggghts")
    if rows.shape[1] != _PAIR_COLUMNS:
        raise ReadError(f"{lf.contact_pairs_file(k)}: {rows.shape[1]} columns, expected {_PAIR_COLUMNS}")
    walls = lf.read_wall_forces(sc, workdir / lf.contact_walls_file(k), step, "liggghts", wall_force_columns(sc))
    return lf.contacts_table(sc, rows[:, :2], np.linalg.norm(rows[:, 3:6], axis=1),
                             np.linalg.norm(rows[:, 6:9], axis=1), walls)


def staged_deck_lines(sc: Scenario) -> list[str]:
    """The deck of a staged scene: the pair decks' set-up, the walls, `run 0`, then stage after stage.

    The layer variables come before every variable that a stage redefines (LIGGGHTS moves a
    redefined variable to the end of its list, and computes and dumps keep the index they found at
    the one set-up).
    """
    plan = cell_plan(sc)
    return [
        lf.title_line(sc),
        *lf.header_lines(sc, atom_style(plan)),
        "communicate single vel yes",
        *lf.read_data_lines(),
        *lf.neighbor_lines(sc),
        *material_lines(sc),
        *pair_lines(sc),
        *staged_wall_lines(sc),
        *lf.body_force_lines(sc),
        *staged_drag_lines(sc),
        *lf.integrate_lines(sc),
        *layer_sum_lines(sc, plan),
        *lf.layer_lines(sc, plan, "format"),
        *monitor_lines(sc),
        *lf.particle_output_lines(sc, "format"),
        *contact_compute_lines(sc),
        "run 0 post no",
        _write_record(sc, START_RECORD),
        *[ln for k in range(len(sc.stages)) for ln in stage_lines(sc, k)],
    ]


# ----------------------------------------------------------------------------- reading staged runs
def read_stage_log(sc: Scenario, path: Path) -> list[dict]:
    """stages.txt: one dict per stage end (k, start, end, how); :class:`ReadError` unless all ended."""
    ends = []
    for ln in lf.stage_log(path, "liggghts"):
        if len(ln) != 5 or ln[0] != "end":  # nothing else is printed to it
            raise ReadError(f"{path}: garbled stage end line {' '.join(ln)[:200]!r}")
        ends.append(lf.stage_end(ln, path))
    lf.check_all_ended(sc, ends, path)
    return ends


def _records(sc: Scenario, path: Path, single: bool) -> tuple[np.ndarray, np.ndarray]:
    """Steps and record rows (columns of :func:`record_attributes` after ``id``) of a record dump."""
    if single or (path.exists() and path.stat().st_size > 0):
        steps, cols, data = lf.read_dump(path, "liggghts")
    else:  # no stage was as long as its record interval (the dump file is opened, never written)
        return np.zeros(0, np.int64), np.zeros((0, len(record_attributes(sc)) - 1))
    if cols != record_attributes(sc) or data.shape[1] != 1 or (single and steps.size != 1):
        raise ReadError(f"{path}: not a wall record of this scene (columns {cols}, {data.shape[1]} atoms)")
    return steps, data[:, 0, 1:]


def _parse_record(sc: Scenario, rec: np.ndarray) -> list[tuple[np.ndarray | None, np.ndarray]]:
    """Per wall, in wall order: its point (moving walls; None for fixed ones) and the force on it."""
    out, i, moving = [], 0, moving_walls(sc)
    for j in range(len(sc.walls)):
        point = None
        if j in moving:
            point, i = rec[i:i + 3], i + 3
        out.append((point, rec[i:i + 3]))
        i += 3
    return out


def _wall_rows(sc: Scenario, step: int, rec: np.ndarray, stage: str) -> list[dict]:
    """Walls-table rows of one record: position along the normal from the scenario's point, force."""
    rows = []
    for w, (point, force) in zip(sc.walls, _parse_record(sc, rec)):
        pos = 0.0 if point is None else w.sign * (point[w.axis] - w.offset)
        rows.append({"step": int(step), "time": int(step) * sc.dt, "wall": w.name, "position": float(pos),
                     "fx": float(force[0]), "fy": float(force[1]), "fz": float(force[2]), "stage": stage})
    return rows


def staged_wall_table(sc: Scenario, workdir: Path, ends: list[dict]) -> tuple[pd.DataFrame, list[np.ndarray]]:
    """Every stage's rows (its start, i.e. the previous end; its records; its end) and each stage's end record."""
    _, start = _records(sc, workdir / START_RECORD, True)
    steps, recs = _records(sc, workdir / RECORDS_FILE, False)
    finals = [_records(sc, workdir / stage_walls(k), True)[1][0] for k in range(len(sc.stages))]
    rows = []
    for k, (stage, e) in enumerate(zip(sc.stages, ends)):
        first = start[0] if k == 0 else finals[k - 1]
        rows += _wall_rows(sc, e["start"], first, stage.name)
        for s, rec in zip(steps, recs):
            if e["start"] < s < e["end"]:
                rows += _wall_rows(sc, s, rec, stage.name)
        rows += _wall_rows(sc, e["end"], finals[k], stage.name)
    table = pd.DataFrame(rows, columns=[*WALL_COLUMNS, "stage"]).drop_duplicates(["stage", "step", "wall"])
    return table.reset_index(drop=True), finals


def packing_walls(sc: Scenario, record: np.ndarray) -> list[dict]:
    """The packing's walls at a stage end: where its record puts them, with their stress."""
    return [{"name": w.name, "point": list(w.point) if point is None else [float(x) for x in point],
             "normal": list(w.normal), "stress": float(-w.sign * force[w.axis] / sc.cross_section(w))}
            for w, (point, force) in zip(sc.walls, _parse_record(sc, record))]


def read_staged(sc: Scenario, workdir: Path) -> Results:
    """Results of a staged run: wall records (with a stage column), a packing per stage, meta["stages"]."""
    ends = read_stage_log(sc, workdir / lf.STAGES_FILE)
    version = _logged_version(workdir)
    walls, finals = staged_wall_table(sc, workdir, ends)
    packings = {st.name: lf.stage_packing(sc, workdir, k, ends[k]["end"], packing_walls(sc, finals[k]), "liggghts",
                                          version, read_contacts(sc, workdir, k, ends[k]["end"]))
                for k, st in enumerate(sc.stages)}
    return lf.staged_results(sc, workdir, "liggghts", ends, walls, packings, version)
