"""LAMMPS GRANULAR adapter: `pair_style granular` Hertz-Mindlin, and staged protocols with moving walls."""

from __future__ import annotations

import os
import re
import subprocess
import tempfile
from pathlib import Path
from typing import ClassVar

import numpy as np
import pandas as pd

from ...scenarios import Scenario, physics
from ...scenarios.model import Material, Wall
from .. import lammps_family as lf
from ..mapping import chirp_arguments, envelope_arguments
from . import mapping
from ..mpi import SESSION_BASE, mpi_env
from ..base import EXACT, Adapter, AdapterError, EngineCost, Job, Limit, ReadError, Support, UnsupportedFeatures
from ..layers import cell_plan
from ..results import WALL_COLUMNS, Results
from ..text import num

DECK = "in.lammps"
LOG = "log.lammps"
#: the `lmp -h` banner, e.g. "Large-scale Atomic/Molecular Massively Parallel Simulator - 29 Sep 2021 - Update 2"
_HELP_BANNER = re.compile(r"Massively Parallel Simulator - ([0-9]{1,2} [A-Z][a-z]{2} [0-9]{4}[^\n]*?)\s*$", re.M)
#: the banner at the top of a run's screen output, e.g. "LAMMPS (29 Sep 2021 - Update 2)"
_RUN_BANNER = re.compile(r"^LAMMPS \(([^)\n]+)\)", re.M)
#: `lmp -h` section -> styles of it the decks use (missing: the GRANULAR package is not built in)
REQUIRED_STYLES = {"Pair styles": ("granular",), "Fix styles": ("wall/gran", "nve/sphere", "viscous", "gravity")}
_NO_CDT = ("rolling sds is a spring-dashpot-slider: it stores a torque in a static contact (and "
           "needs a rolling stiffness) where constant directional torque gives mu_r |F_n| R* against "
           "the relative spin only while it spins; no parameter choice makes one the other")

_DAMPED_SLIP = ("damping tsuji fed mapping.lammps_tsuji_restitution(e) and tangential factor 2 sqrt(G*/Y*) "
                "equal LIGGGHTS' dashpots (forces to 5e-16 head-on, and in gross sliding); but in the "
                "stick-slip transition of a damped contact LAMMPS keeps its tangential dashpot inside the "
                "Coulomb limit where LIGGGHTS drops it while sliding: tangential forces there differ by a "
                "few % (pair at 0.2 m/s, tangential 0.1 m/s, e = 0.9501, mu = 0.22: 2.6e-2 of the peak)")

_SERVO = ("no servo fix in LAMMPS 2022: a region plane moved by a variable; its position is summed by "
          "a fix ave/time that refers to itself, v = clamp(k (sigma - sigma_w), +-v_max) from this "
          "step's wall force (compute reduce over fix wall/gran/region contacts) moving the wall for "
          "the next step; the clamp is exact (comparisons, this version has no min/max/ternary)")


class LammpsAdapter(Adapter):
    """Scenario -> LAMMPS deck + data file; LAMMPS dumps -> :class:`Results`."""

    name = "lammps"
    env_var = "DEMXVAL_LAMMPS"
    install_hint = "apt-get install -y lammps"
    parallelism: ClassVar[str | None] = "mpi"  # MPI ranks under mpirun
    #: measured 2026-12-17 on the 2-core build machine (one core per run; ``python3 -m demxval.cost
    #: --from-store S`` on a quick suite's and a ci packings suite's store, demxval/cost.py says how)
    cost: ClassVar[EngineCost] = EngineCost(0.22, 2.2e7, "shipped")
    plot_style: ClassVar[dict] = dict(color="tab:green", marker="^")
    capabilities: ClassVar[dict[str, Support]] = {
        "sphere": EXACT,
        "hertz_mindlin": Support("exact", "pair_style granular hertz/material, tangential mindlin; a spin's "
                                          "surface velocity, and a wall torque's lever arm, are taken at R "
                                          "where LIGGGHTS takes R - delta/2: O(delta/R) differences in "
                                          "tangential forces and spins (<= 8e-4 in the pair tests)"),
        "wall.plane": Support("exact", "fix wall/gran granular xplane/yplane/zplane: R* = R, infinite "
                                       "mass; explicit hertz 4/3 Y* (this version's wall hertz/material "
                                       "uses Y* = E / (2 (1 - nu)))"),
        "wall.rigid": Support("exact", "the wall fix's explicit 4/3 Y* and 8 G* from the particle's material alone"),
        "periodic": EXACT,
        "damping.tensile_allowed": Support("approximated", _DAMPED_SLIP),
        "damping.tensile_clamped": Support("approximated", _DAMPED_SLIP + "; clamped by limit_damping"),
        "rolling.constant_directional_torque": Support("unsupported", _NO_CDT),
        "drag": Support("exact", "fix viscous"),
        "gravity": EXACT,
        "polydisperse": Support("exact", "per type pair coefficients; mixed materials given explicit "
                                         "4/3 Y*, 8 G* (this version's mixing of hertz/material is wrong)"),
        "initial_spin": EXACT,
        "probe.walls": Support("exact", "fix wall/gran contacts: per-atom wall force, summed over particles"),
        "stages": Support("exact", "one deck: a block of runs per stage; its end state by write_dump at %.17g, "
                                   "wall positions and forces by print/fix print at %.17g"),
        "wall.servo": Support("exact", _SERVO),
        "wall.motion": Support("exact", "region plane moved by d = v t (an equal-style formula of the step)"),
        "wall.oscillation": Support("exact", "region plane moved by d = A sin(2 pi f t) (formula of the step); "
                                             "the wall velocity the contacts see is LAMMPS' backward difference "
                                             "(d(n) - d(n-1)) / dt, O(omega dt) from d'(t) in the wall's damping"),
        "wall.shear": Support("exact", "region plane moved in its own plane: fix wall/gran/region gives the "
                                       "contacts the region's velocity (backward difference, exact for a "
                                       "constant velocity; tangential forces equal fix wall/gran ... shear "
                                       "to 2e-15)"),
        "stage.until": Support("exact", "runs of check_every steps from the stage start, each followed by "
                                        "if/jump on the conditions (fix halt would check multiples of N from "
                                        "step 0, not from the stage start)"),
        "stage.drag": Support("exact", "a fix viscous per distinct gamma on its own group, created before the only "
                                       "init; each stage moves the particles to its gamma's group (group clear / "
                                       "union): bit for bit fix viscous, at no cost beyond it (callgrind)"),
        "wall.chirp": Support("exact", "region plane moved by d = the chirp formula of the step "
                                       "(mapping.chirp_expression); contacts see LAMMPS' backward-difference "
                                       "wall velocity, as for wall.oscillation"),
        "stage.contacts": Support("exact", "pair contacts: compute pair/local force p4 (pair granular's single(): "
                                           "Fn and |Ft| from the stored history at the end-of-step state, capped at "
                                           "mu |Fn|) with property/local patom1 patom2, cutoff radius, made current "
                                           "at each run's last step by the thermo output, write_dump local at 17 "
                                           "digits; wall contacts: each wall fix's per-atom contacts force (one "
                                           "contact per particle and plane; the force of the last step), split "
                                           "into |F.n| and the rest"),
        "wall.envelope": Support("exact", "region plane moved by d = A e(t) sin(2 pi f t) of the step "
                                          "(mapping.envelope_expression); contacts see LAMMPS' backward-difference "
                                          "wall velocity, as for wall.oscillation"),
        "probe.layers": Support("exact", "chunks from an atomfile of each particle's cell (adapters/layers.py), "
                                         "assigned once; compute reduce/chunk sums the coordinate per cell in one "
                                         "pass; a one-atom dump of the sums at 17 digits every `every` steps; " +
                                         "per step at 900 beads sampled every 20 steps: +0.78 % for 2 layers, +2.9 % for 54 slabs (callgrind; bench/bench_layers.py)"),
    }
    limits: ClassVar[tuple[Limit, ...]] = (
        Limit("restitution", "contact.damping.restitution", f"e >= {mapping.lammps_tsuji_min_restitution():.4f}",
              "unsupported", "damping tsuji turns its input d into alpha(d) <= alpha(0) = 1.2728, the damping of "
              f"e = {mapping.lammps_tsuji_min_restitution():.4f} (alpha = sqrt(5) beta(e)): no input damps more, and "
              "this LAMMPS has no other damping of LIGGGHTS' form; e = 0 (perfectly plastic) is out",
              lambda sc: _beyond_tsuji(sc)),
    )
    variants: ClassVar[dict[str, str]] = {
        "native_damping": "LAMMPS' own restitution input: damping tsuji fed the scene's e itself "
                          "(rebound 0.965 for e = 0.95), tangential factor as mapped",
    }

    # ---------------------------------------------------------------- discovery
    def default_argv(self) -> list[str]:
        return ["lmp"]

    def probe_version(self, argv: tuple[str, ...]) -> str:
        """Version from the banner of ``lmp -h`` (scratch folder, no log file); GRANULAR checked.

        Raises :class:`AdapterError` without a banner or when a style the decks use is missing.
        """
        with tempfile.TemporaryDirectory(prefix="demxval-lammps-") as scratch:
            proc = subprocess.run([*argv, "-log", "none", "-h"], cwd=scratch, capture_output=True, text=True,
                                  timeout=60, stdin=subprocess.DEVNULL,
                                  env={**os.environ, **mpi_env(), SESSION_BASE: scratch})
        text = proc.stdout + proc.stderr
        match = _HELP_BANNER.search(text)
        if not match:
            raise AdapterError(f"no 'Large-scale Atomic/Molecular Massively Parallel Simulator - <date>' banner "
                               f"from {' '.join(argv)} -h (exit code {proc.returncode})")
        missing = missing_styles(text)
        if missing:
            raise AdapterError(f"LAMMPS {match.group(1)} lacks {', '.join(missing)}: it was built without the "
                               "GRANULAR package")
        return f"LAMMPS ({match.group(1)})"

    # ---------------------------------------------------------------- translation
    def write_inputs(self, scenario: Scenario, variant: str | None = None) -> Job:
        """The deck ``in.lammps`` and the data file; pure, nothing is written.

        A staged scene gets :func:`staged_deck_lines` (its outputs: ``stages.txt``, one
        ``stage<k>.dump`` per stage, the particle probes; a walls probe's ``every`` is not used:
        wall records follow each stage's ``record_every``). ``variant="native_damping"`` feeds
        ``damping tsuji`` the scene's restitution itself.
        A scene LAMMPS cannot run (rolling resistance) is refused by :meth:`translate`'s check, before this.
        """
        if variant is not None and variant not in self.variants:
            raise ValueError(f"lammps has no variant {variant!r}; it has: {sorted(self.variants)}")
        native = variant == "native_damping"
        plan = cell_plan(scenario)
        extra = {} if plan is None else {CELLS_FILE: cells_file(plan)}
        if scenario.stages:
            deck = "\n".join(staged_deck_lines(scenario, native)) + "\n"
            outputs = (lf.STAGES_FILE, *(lf.stage_dump(k) for k in range(len(scenario.stages))),
                       *lf.contact_outputs(scenario),
                       *(lf.probe_file(k) for k, p in enumerate(scenario.probes) if p.kind == "particles"))
        else:
            deck = "\n".join(deck_lines(scenario, native=native)) + "\n"
            outputs = tuple(lf.probe_file(k) for k, p in enumerate(scenario.probes) if p.kind != "layers")
        outputs += lf.layer_outputs(scenario)
        return Job(self.name, {DECK: deck, lf.DATA_FILE: lf.data_file(scenario), **extra},
                   ("{engine}", "-in", DECK, "-log", LOG, "-echo", "screen", "-nocite"), outputs,
                   mpi_env())

    # ---------------------------------------------------------------- reading
    def log_events(self, scenario: Scenario, workdir: Path) -> list:
        """Lost atoms (with the first step a dump lost them), dangerous builds and warnings of the log."""
        return lf.log_events(scenario, Path(workdir), self.name)

    def read_results(self, scenario: Scenario, workdir: Path) -> Results:
        """Canonical tables from the probe dumps; :class:`ReadError` if any is missing or short.

        Staged scenes: :func:`read_staged` (walls with a stage column, ``packings``, ``meta["stages"]``).
        """
        workdir = Path(workdir)
        if scenario.stages:
            return read_staged(scenario, workdir)
        return lf.probe_results(scenario, workdir, self.name, wall_table, _logged_version(workdir))


def _beyond_tsuji(sc: Scenario) -> str | None:
    d = sc.contact.damping
    return f"e = {d.restitution:g}" if d is not None and d.restitution < mapping.lammps_tsuji_min_restitution() else None


def missing_styles(help_text: str) -> list[str]:
    """Styles of :data:`REQUIRED_STYLES` absent from the style lists of ``lmp -h``."""
    missing = []
    for section, styles in REQUIRED_STYLES.items():  # 2021 writes "* Pair styles:" but "* Fix styles"
        match = re.search(rf"^\* {section}:?[ \t]*\n(.*?)(?=^\* |\Z)", help_text, re.M | re.S)
        words = set(match.group(1).split()) if match else set()
        missing += [f"{section.split()[0].lower()} style {s}" for s in styles if s not in words]
    return missing


# ----------------------------------------------------------------------------- contact model words
def _damping(sc: Scenario, native: bool) -> tuple[float | None, str]:
    """Tsuji restitution input (``None``: undamped) and the `` limit_damping`` suffix."""
    damping = sc.contact.damping
    if damping is None:
        return None, ""
    e = damping.restitution
    if e == 1.0:
        d = None  # beta = 0: no damping model at all, like the undamped scene
    elif native:
        d = e
    else:
        try:
            d = mapping.lammps_tsuji_restitution(e)
        except ValueError as exc:
            raise UnsupportedFeatures("lammps", [f"damping.tensile_{damping.tensile} ({exc})"]) from None
    return d, " limit_damping" if damping.tensile == "clamped" else ""


def contact_words(sc: Scenario, a: Material, b: Material | None, explicit: bool, native: bool = False) -> str:
    """Model keywords of one contact kind (a pair_coeff's or a wall fix's).

    ``explicit=False`` and ``a == b``: ``hertz/material E d nu ... mindlin NULL`` (LAMMPS computes
    Y* and G*); otherwise ``hertz 4/3 Y* d ... mindlin 8 G*`` from our effective moduli (``b=None``:
    a rigid wall, Y* and G* of ``a`` alone). Undamped: d = 0 with the default viscoelastic model
    (no damping at all) and tangential factor 0.
    """
    other = () if b is None else (b.youngs_modulus, b.poisson_ratio)
    y_star = physics.effective_youngs_modulus(a.youngs_modulus, a.poisson_ratio, *other)
    g_star = physics.effective_shear_modulus(a.youngs_modulus, a.poisson_ratio, *other)
    d, limit = _damping(sc, native)
    x = 0.0 if d is None else mapping.lammps_tangential_damping_factor(y_star, g_star)
    d_word = num(0.0 if d is None else d)
    if a == b and not explicit:
        normal, k_t = f"hertz/material {num(a.youngs_modulus)} {d_word} {num(a.poisson_ratio)}", "NULL"
    else:
        normal = f"hertz {num(mapping.lammps_hertz_stiffness(y_star))} {d_word}"
        k_t = num(mapping.lammps_mindlin_stiffness(g_star))
    damping = "" if d is None else " damping tsuji"
    return f"{normal}{damping} tangential mindlin {k_t} {num(x)} {num(sc.contact.friction)}{limit}"


# ----------------------------------------------------------------------------- deck sections
def deck_lines(sc: Scenario, native: bool = False) -> list[str]:
    """The whole deck, section by section; every command is for something the scene has."""
    return [
        lf.title_line(sc),
        *lf.header_lines(sc),
        "comm_modify vel yes",
        *lf.read_data_lines(),
        *lf.neighbor_lines(sc),
        *pair_lines(sc, native),
        *wall_lines(sc, native),
        *lf.body_force_lines(sc),
        *lf.integrate_lines(sc),
        *lf.output_lines(sc, wall_attributes(sc), "format line"),
        *layer_sum_lines(cell_plan(sc)),
        *lf.layer_lines(sc, cell_plan(sc), "format line"),
        *lf.run_lines(sc),
    ]


# ----------------------------------------------------------------------------- layers probes
#: per particle its cell number (adapters/layers.py), an atomfile read by `variable ... atomfile`
CELLS_FILE = "layers.cells"


def cells_file(plan) -> str:
    """The atomfile of the cells: a count line, then ``id cell`` per atom (0: in no cell)."""
    return f"{plan.cell.size}\n" + "".join(f"{i + 1} {int(c)}\n" for i, c in enumerate(plan.cell))


def layer_sum_lines(plan) -> list[str]:
    """LAMMPS' cell sums: chunks from the cells atomfile, assigned once (``ids once``, cell 0 discarded),
    and `compute reduce/chunk` summing the axis coordinate per chunk in one pass into ``c_dx_lsum``.
    The data file stays as it is (no molecule ID, no other atom style)."""
    if plan is None:
        return []
    return [f"variable dx_cell atomfile {CELLS_FILE}",
            "compute dx_lch all chunk/atom v_dx_cell nchunk once ids once compress no discard yes",
            f"compute dx_lx all property/atom {'xyz'[plan.axis]}",
            f"compute {lf.LAYER_SUMS} all reduce/chunk dx_lch sum c_dx_lx"]


def staged_drag_lines(sc: Scenario) -> list[str]:
    """Per-stage drag (feature stage.drag): a `fix viscous` per distinct gamma, each on its own group,
    created before the only init; stage 0's group holds every particle, the others none, and each
    stage that changes gamma moves the particles to its group (:func:`_stage_drag_lines`): bit for bit
    fix viscous in every stage, one masked loop per fix per step. (An atom-style `fix addforce`, the
    other way that needs no new fix, costs 29 % of every step at 900 beads: callgrind.)"""
    if "stage.drag" not in sc.features():
        return []
    gammas = lf.stage_gammas(sc)
    lines = []
    for j, g in enumerate(_drag_values(gammas)):
        lines += [f"group dx_drag{j} {'union all' if g == gammas[0] else 'empty'}", f"fix drag{j} dx_drag{j} viscous {num(g)}"]
    return lines


def _drag_values(gammas: list[float]) -> list[float]:
    """The distinct non-zero drag coefficients of the stages, in order of first use."""
    return list(dict.fromkeys(g for g in gammas if g))


def _stage_drag_lines(sc: Scenario, k: int) -> list[str]:
    """Stage k's drag: every particle into the group of its gamma (none for 0), if it differs from the previous stage's."""
    if "stage.drag" not in sc.features():
        return []
    gammas = lf.stage_gammas(sc)
    if k == 0 or gammas[k] == gammas[k - 1]:
        return []
    values = _drag_values(gammas)
    return [f"group dx_drag{j} clear" for j in range(len(values))] + (
        [f"group dx_drag{values.index(gammas[k])} union all"] if gammas[k] else [])


def pair_lines(sc: Scenario, native: bool = False) -> list[str]:
    """``pair_style granular`` and one ``pair_coeff i j`` per pair of types (i <= j): no mixing."""
    mats = lf.typed_materials(sc)
    lines = ["pair_style granular"]
    for i in range(len(mats)):
        for j in range(i, len(mats)):
            lines.append(f"pair_coeff {i + 1} {j + 1} {contact_words(sc, mats[i], mats[j], False, native)}")
    return lines


def particle_types(sc: Scenario) -> list[int]:
    """Atom types (materials) the particles use, in type order."""
    types = lf.material_types(sc)
    return sorted({types[p.material] for p in sc.particles})


def wall_fix_ids(sc: Scenario, j: int) -> list[tuple[str, int]]:
    """(fix id, atom type) of wall ``j``'s fixes: one per particle type, ``wall<j>`` if one type."""
    used = particle_types(sc)
    if len(used) == 1:
        return [(f"wall{j}", used[0])]
    return [(f"wall{j}_{t}", t) for t in used]


def _plane(w: Wall) -> str:
    """``xplane lo NULL`` (particles above, normal +x) or ``xplane NULL hi`` (normal -x)."""
    pos = num(w.offset)
    return f"{'xyz'[w.axis]}plane {pos} NULL" if w.sign > 0 else f"{'xyz'[w.axis]}plane NULL {pos}"


def wall_lines(sc: Scenario, native: bool = False) -> list[str]:
    """One ``fix wall/gran granular`` plane per wall and particle type (a group per type if several).

    The wall's stiffness is explicit (the bead's and the wall's materials mixed here): this
    version's wall hertz/material ignores the bead's material and gets Y* wrong.
    """
    if not sc.walls:
        return []
    mats = dict(enumerate(lf.typed_materials(sc), start=1))
    used = particle_types(sc)
    lines = [f"group type{t} type {t}" for t in used] if len(used) > 1 else []
    store = " contacts" if any(p.kind == "walls" for p in sc.probes) else ""
    for j, w in enumerate(sc.walls):
        for fix_id, t in wall_fix_ids(sc, j):
            group = "all" if len(used) == 1 else f"type{t}"
            words = contact_words(sc, mats[t], _wall_material(sc, w), True, native)
            lines.append(f"fix {fix_id} {group} wall/gran granular {words} {_plane(w)}{store}")
    return lines


def _wall_material(sc: Scenario, w: Wall) -> Material | None:
    """A wall's material, ``None`` for a rigid wall (its stiffness is then the particle's alone)."""
    return None if w.rigid else sc.material(w.material)


def wall_attributes(sc: Scenario) -> list[str]:
    """Per-atom force of each wall fix on the particles (``contacts`` columns 2-4), in wall order."""
    return ["id"] + [f"f_{fid}[{c}]" for j in range(len(sc.walls)) for fid, _ in wall_fix_ids(sc, j)
                     for c in (2, 3, 4)]


# ----------------------------------------------------------------------------- reading
def wall_table(sc: Scenario, probe, path: Path) -> pd.DataFrame:
    """Force of the particles on each wall: minus the sum of its fixes' per-atom forces."""
    columns = [[tuple(f"f_{fid}[{c}]" for c in (2, 3, 4)) for fid, _ in wall_fix_ids(sc, j)]
               for j in range(len(sc.walls))]
    return lf.wall_force_table(sc, probe, path, "lammps", columns)


def _logged_version(workdir: Path) -> str:
    """Engine version from the banner at the top of the run's screen output ('' if absent)."""
    match = lf.logged_banner(workdir, LOG, _RUN_BANNER)
    return f"LAMMPS ({match.group(1)})" if match else ""


# ============================================================================= staged protocols
# LAMMPS 2022 has no servo fix. A wall that moves in some stage is a `region plane ... move`
# driven by an equal-style variable per moved axis (read by `fix wall/gran/region` in post_force,
# i.e. at the current step's force computation); a servo's position is summed by a
# `fix ave/time 1 1 1` whose value refers to itself (it holds the previous step's sum until it
# is sampled at end_of_step, after that step's wall force is known). Stage bases and start steps
# are `internal` variables (read at full precision) set with `$(...:%.17g)`. `until` is a loop of
# `run check_every` + `if` + `jump` (relative to the stage start; `fix halt` checks multiples of
# its N from step 0 instead).
#
# The deck `init`s LAMMPS exactly once (`run 0`), then runs everything with `pre no`, and creates
# no fix, compute or dump after that: this version's `fix wall/gran` applies Tsuji's polynomial to
# its damping input at every init (measured: 0.929 -> 0.0364 -> 1.13 -> -0.032 over successive
# runs), so a second init would change the walls' damping. Every stage's servo integrator exists
# from the start (its increment 0 until its stage); stage-specific formulas are variables
# redefined between runs, which needs no init; wall records are a dump of one atom with
# `dump_modify every v_...` (re-evaluated at the start of every run, also with `pre no`).

RECORDS_FILE = "records.dump"
#: what `print` writes every value of a stage's start and end line with: 17 significant digits
_G17 = ":%.17g"


def moved_axes(sc: Scenario, j: int) -> list[int]:
    """Axes along which wall ``j`` moves in some stage (its normal first; tangential by index)."""
    w, axes = sc.walls[j], set()
    for st in sc.stages:
        ctl = st.walls.get(w.name)
        if ctl is None:
            continue
        m = ctl.motion
        if ctl.servo is not None or (m is not None and (m.velocity or m.oscillates)):
            axes.add(w.axis)
        if m is not None:
            axes.update(a for a in range(3) if a != w.axis and m.tangential_velocity[a])
    return sorted(axes, key=lambda a: (a != w.axis, a))


def _state(sc: Scenario) -> list[tuple[int, int]]:
    """(wall, axis) pairs of the moving walls' displacements, in wall then :func:`moved_axes` order."""
    return [(j, a) for j in range(len(sc.walls)) for a in moved_axes(sc, j)]


def _tangential_state(sc: Scenario) -> list[tuple[int, int]]:
    return [(j, a) for j, a in _state(sc) if a != sc.walls[j].axis]


def _normal_moving(sc: Scenario) -> list[int]:
    return [j for j, a in _state(sc) if a == sc.walls[j].axis]


def _base(j: int, a: int, k: int) -> str:
    """Internal variable: displacement of wall j along axis a at the start of stage k."""
    return f"v_w{j}{'xyz'[a]}_b{k}"


def _force_sum(sc: Scenario, j: int, a: int) -> str:
    """Formula of the force along axis a that wall j's fixes put on the particles (summed)."""
    n = len(wall_fix_ids(sc, j))
    return "+".join(f"c_fw{j}[{3 * m + a + 1}]" for m in range(n))


def _stress(sc: Scenario, j: int) -> str:
    w = sc.walls[j]
    return mapping.lammps_wall_stress_expression(_force_sum(sc, j, w.axis), w.sign, sc.cross_section(w))


def _servo_walls(sc: Scenario, stage) -> list[int]:
    """Indices of the walls the stage servoes, in wall order."""
    return [j for j, w in enumerate(sc.walls) if (c := stage.walls.get(w.name)) is not None and c.servo is not None]


def _servo_velocity(sc: Scenario, k: int, j: int) -> str:
    ctl = sc.stages[k].walls[sc.walls[j].name].servo
    return mapping.lammps_servo_velocity_expression(_stress(sc, j), ctl.stress, ctl.k, ctl.max_velocity)


def _displacement(sc: Scenario, k: int, j: int, a: int, current: bool) -> str:
    """Formula of wall j's displacement along axis a during stage k (normal: d, into the particles).

    ``current=False``: what the region reads in post_force of step n (servo: the base, which holds
    the stage's first increment, plus the sum of the later ones up to step n - 1);
    ``current=True``: its value after end_of_step (and between runs) at step n. Motions are exact
    functions of the stage time ``(step - start) dt``.
    """
    stage, w = sc.stages[k], sc.walls[j]
    ctl = stage.walls.get(w.name)
    base = _base(j, a, k)
    tau = f"((step-v_s{k}_t0)*{num(sc.dt)})"
    if ctl is not None and ctl.servo is not None and a == w.axis:
        m = _servo_walls(sc, stage).index(j)
        return f"{base}+f_s{k}_int[{2 * m + (2 if current else 1)}]"
    if ctl is not None and ctl.motion is not None:
        mo = ctl.motion
        if a == w.axis and (mo.velocity or mo.oscillates):
            chirp = None if mo.chirp is None else chirp_arguments(mo.chirp, stage.duration)
            env = None if mo.envelope is None else envelope_arguments(mo.envelope, stage.duration)
            return f"{base}+" + mapping.lammps_motion_expression(mo.velocity, mo.amplitude, mo.frequency, tau, chirp,
                                                                 env)
        if a != w.axis and mo.tangential_velocity[a]:
            return f"{base}+{num(mo.tangential_velocity[a])}*{tau}"
    return base


def _start_value(sc: Scenario, k: int, j: int, a: int) -> str:
    """Stage k's base for (wall j, axis a), set when it starts at step s: D(s), and for a servo
    D(s) + dt v(s), its first increment from the force of step s (the integrator's sample at s
    was taken before the stage began)."""
    now = "0.0" if k == 0 else _displacement(sc, k - 1, j, a, True)
    if a == sc.walls[j].axis and j in _servo_walls(sc, sc.stages[k]):
        now = f"{now}+{num(sc.dt)}*{_servo_velocity(sc, k, j)}"
    return "0.0" if now == "0.0" else f"$({now}{_G17})"


def _record(sc: Scenario, k: int | None) -> str:
    """A stage start or end line's values: per wall d and the force its fixes put on the particles.

    ``k=None``: the initial record (every d is 0).
    """
    fields = []
    for j, w in enumerate(sc.walls):
        d = "0" if k is None or j not in _normal_moving(sc) else f"$({_displacement(sc, k, j, w.axis, True)}{_G17})"
        fields += [d] + [f"$({_force_sum(sc, j, a)}{_G17})" for a in range(3)]
    return " ".join(fields)


def _tangential_record(sc: Scenario, k: int) -> str:
    return " ".join(f"$({_displacement(sc, k, j, a, True)}{_G17})" for j, a in _tangential_state(sc))


def staged_wall_lines(sc: Scenario, native: bool = False) -> list[str]:
    """Walls of a staged scene, each with per-atom `contacts` and a `compute reduce` of them.

    A wall that never moves is the pair decks' `fix wall/gran` plane; one that moves is a
    `region plane` (point, normal, `side in`, box units) moved by ``v_w<j><axis>`` and a
    `fix wall/gran/region` with the same explicit 4/3 Y* / 8 G* contact words. ``c_fw<j>`` sums,
    over the particles, the x y z force of each of the wall's fixes (3 columns per fix).
    """
    mats = dict(enumerate(lf.typed_materials(sc), start=1))
    used = particle_types(sc)
    lines = [f"group type{t} type {t}" for t in used] if len(used) > 1 else []
    for j, w in enumerate(sc.walls):
        axes = moved_axes(sc, j)
        if axes:
            lines += [f"variable w{j}{'xyz'[a]} equal 0.0" for a in axes]
            move = " ".join(f"v_w{j}{'xyz'[a]}" if a in axes else "NULL" for a in range(3))
            point = " ".join(num(c) for c in w.point)
            normal = " ".join(num(c) for c in w.normal)
            lines.append(f"region w{j} plane {point} {normal} side in units box move {move}")
        for fix_id, t in wall_fix_ids(sc, j):
            group = "all" if len(used) == 1 else f"type{t}"
            words = contact_words(sc, mats[t], _wall_material(sc, w), True, native)
            where = f"wall/gran/region granular {words} region w{j}" if axes else f"wall/gran granular {words} {_plane(w)}"
            lines.append(f"fix {fix_id} {group} {where} contacts")
        cols = " ".join(f"f_{fid}[{c}]" for fid, _ in wall_fix_ids(sc, j) for c in (2, 3, 4))
        lines.append(f"compute fw{j} all reduce sum {cols}")
    return lines


def _frozen(k: int, m: int) -> list[str]:
    """A servo integrator's two values while its stage is not running: the sum stays as it is."""
    return [f"variable s{k}_n{m} equal f_s{k}_int[{2 * m + 1}]", f"variable s{k}_o{m} equal f_s{k}_int[{2 * m + 1}]"]


def servo_integrator_lines(sc: Scenario) -> list[str]:
    """One `fix ave/time` per servo stage, created before the only init, idle until its stage."""
    lines = []
    for k, stage in enumerate(sc.stages):
        servo = _servo_walls(sc, stage)
        for m in range(len(servo)):
            lines += _frozen(k, m)
        if servo:
            values = " ".join(f"v_s{k}_n{m} v_s{k}_o{m}" for m in range(len(servo)))
            lines.append(f"fix s{k}_int all ave/time 1 1 1 {values}")
    return lines


def record_columns(sc: Scenario) -> list[str]:
    """The record dump's atom-style variables: per wall d (moving walls only) and force x y z."""
    return [v for j in range(len(sc.walls))
            for v in ([f"r{j}d"] if j in _normal_moving(sc) else []) + [f"r{j}f{c}" for c in "xyz"]]


def record_lines(sc: Scenario) -> list[str]:
    """The wall records: a dump of atom 1 whose columns are global values, every v_rnext steps."""
    lines = ["group rec id 1", f"variable rnext equal {sc.n_steps + 1}"]
    for j in range(len(sc.walls)):
        lines += [f"variable r{j}d atom 0.0"] if j in _normal_moving(sc) else []
        lines += [f"variable r{j}f{c} atom {_force_sum(sc, j, a)}" for a, c in enumerate("xyz")]
    cols = record_columns(sc)
    fmt = " ".join(["%d"] + [lf.FULL_PRECISION] * len(cols))
    return lines + [f"dump rec rec custom 1 {RECORDS_FILE} id {' '.join('v_' + c for c in cols)}",
                    f'dump_modify rec every v_rnext format line "{fmt}"']


def monitor_lines(sc: Scenario) -> list[str]:
    """Kinetic energy and thermo output of every quantity a stage check or record reads.

    Thermo (first and last step of each run) makes each of them current at the end of a run,
    where `if` and `print` evaluate them.
    """
    walls = " ".join(f"c_fw{j}[{c}]" for j in range(len(sc.walls)) for c in range(1, 3 * len(wall_fix_ids(sc, j)) + 1))
    if "stage.contacts" in sc.features():
        walls += f" c_{_CONTACT_SUM}[1] c_{_CONTACT_SUM}[2]"
    return ["compute ke all ke", *contact_compute_lines(sc),
            f"thermo_style custom step atoms c_ke {walls}".rstrip(),
            "thermo 0",
            "thermo_modify lost error norm no"]


# ----------------------------------------------------------------------------- contact tables
#: local computes of the pair contacts (|Fn|, the tangential force and its magnitude; the two atom ids)
_PAIR_FORCES, _PAIR_IDS, _CONTACT_SUM = "cpf", "cpi", "cpn"


def contact_compute_lines(sc: Scenario) -> list[str]:
    """The pair contacts' local computes, before the only init, if some stage asks for contacts.

    ``pair/local force p1 p2 p3 p4`` calls pair granular's single(): ``force`` is the normal force
    Fn (elastic + damping, repulsive positive), p1-p3 the tangential force vector and p4 its
    magnitude, from the stored history at the end-of-step state (capped at mu |Fn|); ``cutoff
    radius`` keeps the pairs that touch. A `compute reduce` of both is in the thermo output, which
    makes them current at the last step of every run, where the stage-end `write_dump` reads them.
    """
    if "stage.contacts" not in sc.features():
        return []
    return [f"compute {_PAIR_FORCES} all pair/local force p1 p2 p3 p4 cutoff radius",
            f"compute {_PAIR_IDS} all property/local patom1 patom2 cutoff radius",
            f"compute {_CONTACT_SUM} all reduce sum c_{_PAIR_FORCES}[1] c_{_PAIR_IDS}[1]"]


def wall_force_columns(sc: Scenario) -> list[list[tuple[str, str, str]]]:
    """Per wall, per fix of it (one per particle type), the per-atom force columns (``contacts`` 2-4)."""
    return [[tuple(f"f_{fid}[{c}]" for c in (2, 3, 4)) for fid, _ in wall_fix_ids(sc, j)] for j in range(len(sc.walls))]


def contact_dump_lines(sc: Scenario, k: int) -> list[str]:
    """Stage k's contact table, if it asks for one: the pair contacts and every particle's wall forces."""
    if sc.stages[k].contacts is None:
        return []
    cols = [f"c_{_PAIR_IDS}[1]", f"c_{_PAIR_IDS}[2]", *(f"c_{_PAIR_FORCES}[{c}]" for c in range(1, 6))]
    fmt = " ".join([lf.FULL_PRECISION] * len(cols))
    lines = [f'write_dump all local {lf.contact_pairs_file(k)} {" ".join(cols)} modify format line "{fmt}"']
    if sc.walls:
        walls = [c for groups in wall_force_columns(sc) for g in groups for c in g]
        fmt = " ".join(["%d"] + [lf.FULL_PRECISION] * len(walls))
        lines.append(f'write_dump all custom {lf.contact_walls_file(k)} id {" ".join(walls)} modify sort id '
                     f'format line "{fmt}"')
    return lines


def read_contacts(sc: Scenario, workdir: Path, k: int, step: int):
    """Stage k's contact table (None if it asked for none): pair rows (ids, |Fn|, p4 = |Ft|), wall
    contacts from the per-atom wall forces."""
    if sc.stages[k].contacts is None:
        return None
    rows = lf.read_local_dump(workdir / lf.contact_pairs_file(k), step, "lammps")
    if rows.shape[1] != 7:
        raise ReadError(f"{lf.contact_pairs_file(k)}: {rows.shape[1]} columns, expected 7")
    walls = lf.read_wall_forces(sc, workdir / lf.contact_walls_file(k), step, "lammps", wall_force_columns(sc))
    return lf.contacts_table(sc, rows[:, :2], np.abs(rows[:, 2]), rows[:, 6], walls)


def until_expression(sc: Scenario, stage) -> str:
    """The stage's `until` as one LAMMPS condition (1 when ALL its conditions hold)."""
    u, conds = stage.until, []
    if u.mean_speed is not None:
        conds.append(f"(sqrt(2*c_ke/mass(all))<{num(u.mean_speed)})")
    if u.stress_error is not None:
        for j in _servo_walls(sc, stage):
            s = stage.walls[sc.walls[j].name].servo.stress
            conds.append(f"(abs({_stress(sc, j)}-{num(s)})<{num(u.stress_error)}*{num(s)})")
    if u.min_stress is not None:
        for j, w in enumerate(sc.walls):
            c = stage.walls.get(w.name)
            if c is not None and (c.servo is not None or c.motion is not None):
                conds.append(f"({_stress(sc, j)}>={num(u.min_stress)})")
    return "&&".join(conds) or "1"


def _stage_setup_lines(sc: Scenario, k: int) -> list[str]:
    """Stage k's start, all by (re)defining variables: start step, bases, walls, servo, records."""
    stage = sc.stages[k]
    lines = [f"# stage {k} of {len(sc.stages)}: {stage.kind}, at most {sc.stage_steps(stage)} steps",
             f"variable s{k}_t0 internal $(step)"]
    lines += [f"variable {_base(j, a, k)[2:]} internal {_start_value(sc, k, j, a)}" for j, a in _state(sc)]
    if k > 0:
        lines += [ln for m in range(len(_servo_walls(sc, sc.stages[k - 1]))) for ln in _frozen(k - 1, m)]
    for j, a in _state(sc):
        w = sc.walls[j]
        d = _displacement(sc, k, j, a, False)
        lines.append(f"variable w{j}{'xyz'[a]} equal " +
                     (mapping.lammps_region_offset_expression(d, w.sign) if a == w.axis else d))
    for m, j in enumerate(_servo_walls(sc, stage)):
        lines += [f"variable s{k}_n{m} equal f_s{k}_int[{2 * m + 1}]+{num(sc.dt)}*{_servo_velocity(sc, k, j)}",
                  f"variable s{k}_o{m} equal f_s{k}_int[{2 * m + 1}]"]
    lines += [f"variable r{j}d atom {_displacement(sc, k, j, sc.walls[j].axis, True)}" for j in _normal_moving(sc)]
    lines += _stage_drag_lines(sc, k)
    r = lf.record_every(sc, stage)
    lines.append(f"variable rnext equal v_s{k}_t0+{r}*(floor((step-v_s{k}_t0)/{r})+1)")
    if stage.until is not None:
        lines.append(f"variable s{k}_done equal {until_expression(sc, stage)}")
    return lines


def _end_line(sc: Scenario, k: int, how: str) -> str:
    extra = _tangential_record(sc, k)
    return (f'print "end {k} $(v_s{k}_t0) $(step) {how} {_record(sc, k)}{" " + extra if extra else ""}" '
            f"append {lf.STAGES_FILE} screen no")


def _stage_run_lines(sc: Scenario, k: int) -> list[str]:
    """Stage k's runs (all `pre no`): chunks of check_every steps, each followed by the until
    check, then the rest of the duration."""
    stage = sc.stages[k]
    n = sc.stage_steps(stage)
    if stage.until is None:
        return [f"run {n} pre no post no", _end_line(sc, k, "duration")]
    c = stage.until.check_every
    full, rest = divmod(n, c)
    check = f'if "${{s{k}_done}} > 0" then "jump SELF s{k}_until"'
    lines = []
    if full:
        lines += [f"variable s{k}_loop loop {full}", f"label s{k}_loop", f"run {c} pre no post no", check,
                  f"next s{k}_loop", f"jump SELF s{k}_loop"]
    if rest:
        lines.append(f"run {rest} pre no post no")
    return lines + [_end_line(sc, k, "duration"), f"jump SELF s{k}_after", f"label s{k}_until",
                    _end_line(sc, k, "until"), f"label s{k}_after"]


def stage_lines(sc: Scenario, k: int) -> list[str]:
    """Everything of stage k: setup, runs, and the one-shot dump of its end state (no init)."""
    fmt = " ".join(["%d"] + [lf.FULL_PRECISION] * (len(lf.STATE_ATTRIBUTES) - 1))
    dump = (f'write_dump all custom {lf.stage_dump(k)} {" ".join(lf.STATE_ATTRIBUTES)} '
            f'modify sort id format line "{fmt}"')
    return [*_stage_setup_lines(sc, k), *_stage_run_lines(sc, k), dump, *contact_dump_lines(sc, k)]


def staged_deck_lines(sc: Scenario, native: bool = False) -> list[str]:
    """The deck of a staged scene: the pair decks' set-up, moving walls, servo integrators and
    records, the only init (``run 0``), then stage after stage."""
    return [
        lf.title_line(sc),
        *lf.header_lines(sc),
        "comm_modify vel yes",
        *lf.read_data_lines(),
        *lf.neighbor_lines(sc),
        *pair_lines(sc, native),
        *staged_wall_lines(sc, native),
        *lf.body_force_lines(sc),
        *staged_drag_lines(sc),
        *lf.integrate_lines(sc),
        *servo_integrator_lines(sc),
        *monitor_lines(sc),
        *record_lines(sc),
        *lf.particle_output_lines(sc, "format line"),
        *layer_sum_lines(cell_plan(sc)),
        *lf.layer_lines(sc, cell_plan(sc), "format line"),
        "run 0 post no",
        f'print "start $(step) {_record(sc, None)}" file {lf.STAGES_FILE} screen no',
        *[ln for k in range(len(sc.stages)) for ln in stage_lines(sc, k)],
    ]


# ----------------------------------------------------------------------------- reading staged runs
def _floats(fields: list[str], path: Path, n: int) -> list[float]:
    if len(fields) != n:
        raise ReadError(f"{path}: a record has {len(fields)} values, expected {n} (truncated or garbled)")
    try:
        return [float(x) for x in fields]
    except ValueError:
        raise ReadError(f"{path}: a record is not numbers: {' '.join(fields)[:200]}") from None


def read_stage_log(sc: Scenario, path: Path) -> tuple[list[float], list[dict]]:
    """stages.txt: the step-0 record and one dict per stage end (k, start, end, how, record, tangential).

    Raises :class:`ReadError` if the file is missing or a stage did not end.
    """
    lines = lf.stage_log(path, "lammps")
    nrec, ntan = 4 * len(sc.walls), len(_tangential_state(sc))
    start = [ln for ln in lines if ln[0] == "start"]
    if len(start) != 1:
        raise ReadError(f"{path}: no initial record")
    ends = []
    for ln in (x for x in lines if x[0] == "end"):
        values = _floats(ln[5:], path, nrec + ntan)
        ends.append({**lf.stage_end(ln, path), "record": values[:nrec], "tangential": values[nrec:]})
    lf.check_all_ended(sc, ends, path)
    return _floats(start[0][1:], path, 1 + nrec), ends


def _wall_rows(sc: Scenario, step: int, record: list[float], stage: str) -> list[dict]:
    """Walls-table rows of one record: the force on each wall is minus what it puts on the particles."""
    return [{"step": step, "time": step * sc.dt, "wall": w.name, "position": record[4 * j],
             "fx": -record[4 * j + 1], "fy": -record[4 * j + 2], "fz": -record[4 * j + 3], "stage": stage}
            for j, w in enumerate(sc.walls)]


def _dump_records(sc: Scenario, path: Path) -> list[tuple[int, list[float]]]:
    """The records dump: (step, record) with d = 0 filled in for walls that never move."""
    if not path.exists() or path.stat().st_size == 0:
        return []  # no stage lasted a record interval (the dump file is opened, never written)
    steps, cols, data = lf.read_dump(path, "lammps")
    moving = _normal_moving(sc)
    out = []
    for step, row in zip(steps, data[:, 0, :]):
        rec = []
        for j in range(len(sc.walls)):
            rec += [row[cols.index(f"v_r{j}d")] if j in moving else 0.0]
            rec += [row[cols.index(f"v_r{j}f{c}")] for c in "xyz"]
        out.append((int(step), [float(x) for x in rec]))
    return out


def staged_wall_table(sc: Scenario, workdir: Path, initial: list[float], ends: list[dict]) -> pd.DataFrame:
    """Every stage's rows: its start (the previous end), its records, its end."""
    records = _dump_records(sc, workdir / RECORDS_FILE)
    rows = []
    for k, (stage, end) in enumerate(zip(sc.stages, ends)):
        first = (0, initial[1:]) if k == 0 else (ends[k - 1]["end"], ends[k - 1]["record"])
        inside = [(s, r) for s, r in records if end["start"] < s <= end["end"]]
        for step, rec in [first, *inside, (end["end"], end["record"])]:
            rows += _wall_rows(sc, step, rec, stage.name)
    table = pd.DataFrame(rows, columns=[*WALL_COLUMNS, "stage"]).drop_duplicates(["stage", "step", "wall"])
    order = {w.name: j for j, w in enumerate(sc.walls)}
    table = table.assign(_s=table["stage"].map({s.name: k for k, s in enumerate(sc.stages)}),
                         _w=table["wall"].map(order))
    return table.sort_values(["_s", "step", "_w"], kind="stable").drop(columns=["_s", "_w"]).reset_index(drop=True)


def stage_walls(sc: Scenario, end: dict) -> list[dict]:
    """The packing's walls at a stage end: moved by the recorded d (and tangential drift), with their stress."""
    tangential = dict(zip(_tangential_state(sc), end["tangential"]))
    walls = []
    for j, w in enumerate(sc.walls):
        point = list(w.point)
        point[w.axis] += w.sign * end["record"][4 * j]
        for a in range(3):
            point[a] += tangential.get((j, a), 0.0)
        force_on_particles = end["record"][4 * j + 1: 4 * j + 4]
        stress = w.sign * force_on_particles[w.axis] / sc.cross_section(w)
        walls.append({"name": w.name, "point": point, "normal": list(w.normal), "stress": stress})
    return walls


def read_staged(sc: Scenario, workdir: Path) -> Results:
    """Results of a staged run: wall records (with a stage column), a packing per stage, meta["stages"]."""
    initial, ends = read_stage_log(sc, workdir / lf.STAGES_FILE)
    version = _logged_version(workdir)
    walls = staged_wall_table(sc, workdir, initial, ends)
    packings = {st.name: lf.stage_packing(sc, workdir, k, ends[k]["end"], stage_walls(sc, ends[k]), "lammps", version,
                                          read_contacts(sc, workdir, k, ends[k]["end"]))
                for k, st in enumerate(sc.stages)}
    return lf.staged_results(sc, workdir, "lammps", ends, walls, packings, version)
