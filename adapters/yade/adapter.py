"""YADE adapter: a fixed runner script, fed the scenario as JSON, run under Debian's python3.

The adapter never starts ``/usr/bin/yade``: that launcher always opens a TCP Python console and an
XML-RPC server on 0.0.0.0. The engine command is a Python interpreter that can import the yade
module (``$DEMXVAL_YADE_PYTHON``, default ``/usr/bin/python3``); run that way YADE opens no
socket (tests/test_yade.py checks it under strace). The job's files are the runner
(``engine_scripts/yade_runner.py`` beside this module, the same for every scene), ``scenario.json`` (the scene's
canonical JSON) and ``settings.json`` (the YADE parameters mapped here, see
:func:`yade_settings`); no user string ever becomes code.

What the runner builds: spheres (``utils.sphere``, FrictMat with frictionAngle = atan(mu)),
Hertz-Mindlin (Ip2_FrictMat_FrictMat_MindlinPhys + Law2_ScGeom_MindlinPhys_Mindlin), an
InsertionSortCollider with ``verletDist = 0`` (:data:`VERLET_DIST`), a NewtonIntegrator with
``damping = 0`` (YADE's default 0.2 is Cundall's numerical damping) and gravity only when the
scene has it, LinearDragEngine per radius for drag, each plane as one large fixed facet
(:func:`mapping.yade_plane_facet`) with the Hertzian geometry, R* = R and the contact point at
mid-overlap as in LIGGGHTS (see :func:`mapping.yade_plane_effective_radius`; ``utils.wall``
would give R* = R/2 and another torque arm).

Periodic scenes and protocols: ``O.periodic`` with the domain's periods (a non-periodic axis gets
a cell 3 x the domain, :func:`mapping.yade_periodic_cell`); each plane becomes a thin fixed box
spanning many periods (YADE finds no facet contact in a periodic cell, and ``utils.wall``'s
infinite bounds hang its collider), whose material makes its R* = R/2 contact exactly Hertzian
with R* = R (:func:`mapping.yade_box_wall_material`); the collider strides with
:func:`mapping.yade_packing_verlet_dist`. The runner steps a staged protocol itself: at each step
n (state x(n), F(n)) it records, checks the stage's end and sets every controlled wall's velocity
for x(n) -> x(n+1) (the servo law of the contract, or the secant velocity to the prescribed
position); each stage's end state goes to ``yade_stages.json``, read back as
``Results.packings``. A protocol starts YADE's leapfrog from v(-1/2) = v(0) - a(0) dt / 2 with
a(0) from the forces F(0), contacts included (a scene loaded from a packing starts in contact).

Alignment with velocity Verlet (LIGGGHTS, LAMMPS): YADE's integrator is a leapfrog. Started
from v(-1/2) (:func:`mapping.yade_initial_half_step_velocity`) it follows the same trajectory.
Row n of :class:`Results` holds x(n) and the forces computed from x(n); YADE's velocities at that
point are v(n-1/2), and :meth:`YadeAdapter.read_results` returns the full-step v(n) (and w(n))
rebuilt with :func:`mapping.yade_full_step_velocity`; ``meta["velocity_staggering"]`` says so
and the raw half-step values stay in ``yade_particles.csv``.
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
from importlib import resources
from pathlib import Path
from typing import ClassVar

import numpy as np
import pandas as pd

from ...scenarios import Scenario
from .. import staged
from ..mapping import rigid_wall_stand_in
from . import mapping
from ..base import EXACT, Adapter, AdapterError, EngineCost, Job, Limit, ReadError, Support
from ..layers import read_runner_layers, runner_files, runner_settings
from ..results import FIELD_COLUMNS, PARTICLE_COLUMNS, WALL_COLUMNS, Results
from ..text import read_csv

#: where Debian's yade-double package keeps the python module
YADE_PY = "/usr/lib/x86_64-linux-gnu/yade-double/py"
RUNNER = "yade_runner.py"
SETTINGS_FORMAT = "demxval-yade-settings/1"
OUTPUTS = {"particles": "yade_particles.csv", "walls": "yade_walls.csv", "done": "yade_done.json",
           "stages": "yade_stages.json"}
VERSION_MARK = "DEMXVAL-YADE-VERSION"
#: imports yade (no yade.remote, so no server) and prints its version after a marker
PROBE_CODE = (
    "import os, sys\n"
    f"p = {YADE_PY!r}\n"
    "if os.path.isdir(p): sys.path.insert(0, p)\n"
    "import yade, yade.config\n"
    f"print({VERSION_MARK!r}, yade.config.version)\n"
    "import shutil; shutil.rmtree(os.path.dirname(yade.O.tmpFilename()), ignore_errors=True)\n"  # import yade's tmp
)
#: Bounds are not enlarged and the collider runs every step, so a contact is found at the first
#: step with overlap whatever the speeds: YADE's default stride (verletDist = 0.5 R_min) missed
#: contacts of fast particles in packings (ENGINE-NOTES). Free in pair scenes, ~2x in packings.
VERLET_DIST = 0.0
VELOCITY_STAGGERING = (
    "full step: v(n) = v(n-1/2) + F(n) dt / (2 m), w(n) = w(n-1/2) + T(n) dt / (2 I), rebuilt from "
    "YADE's leapfrog half-step velocities (raw v(n-1/2), w(n-1/2) in yade_particles.csv)"
)

VARIANTS = {
    "native_damping": "YADE's own restitution inputs en/es, which 2023.02a turns into betan/betas with the "
                      "fit of Thornton et al. (2013) for a clamped dashpot (5 % more damping at e = 0.95)",
    "default_plane_geometry": "YADE's default facet geometry for planes (plane radius 2R, so R* = 2R/3), "
                              "to show what the Hertzian correction changes",
    "float128": "the same scene on YADE's quadruple-precision build (Debian's libyade ships yade-float128: "
                "113-bit significand, ~1e-34 round-off), a round-off reference for the double build; outputs are "
                "written as doubles",
}
#: adapter variant -> the YADE build (Real type) it runs on (default: double)
BUILDS = {"float128": "float128"}

LIMITS = (
    Limit("periodic_walls", "walls (in a periodic domain)", "one particle material; each wall softer than "
          "Y*(wall box) = sqrt(2) Y*(plane) allows; no rigid wall", "unsupported",
          "in a periodic cell a plane is a box, whose Mindlin contact has R* = R/2; its own material "
          "(mapping.yade_box_wall_material) restores R* = R by a compliance (1 - nu'^2)/E' = 1/(sqrt(2) Y*) - "
          "(1 - nu_p^2)/E_p, which must be positive and is per particle material: a rigid wall (or one much stiffer "
          "than the particles) would need a negative one", lambda sc: _periodic_wall_problem(sc)),
    Limit("plastic", "contact.damping.restitution", "0 <= e <= 1", "note",
          "beta = 1 (critical damping), betan = sqrt(5/6); YADE clamps the damped normal force at zero, so the "
          "bead still leaves: the clamped Hertz model gives e = 0.1353 (measured 0.1292 at T_c/50, glass on glass "
          "at 0.2 m/s); exact for tensile = 'clamped', the approximation of damping.tensile_allowed otherwise",
          lambda sc: _plastic(sc)),
)

CAPABILITIES = {
    "sphere": EXACT,
    "hertz_mindlin": Support(
        "exact", "Ip2_FrictMat_FrictMat_MindlinPhys + Law2_ScGeom_MindlinPhys_Mindlin: k_n = 2 Y* sqrt(R* d), "
                 "k_t = 8 G* sqrt(R* d), Coulomb on the elastic part"),
    "wall.plane": Support(
        "exact", "one large facet, Ig2_Facet_Sphere_ScGeom(hertzian=True): R* = R (1 - 1e-8), k_n 5e-9 below "
                 "Hertz; not utils.wall, whose R* = R/2"),
    "wall.rigid": Support(
        "exact", "a facet of the stand-in material of mapping.rigid_wall_stand_in (compliance below half an ulp "
                 "of the particle's): Y* and G* the particle's alone to 1-2 ulp"),
    "damping.tensile_clamped": Support(
        "exact", "betan = sqrt(5/6) beta(e); YADE clamps the damped normal force at 0"),
    "damping.tensile_allowed": Support(
        "approximated",
        "YADE always clamps the damped normal force at zero (no attraction at the end of a contact): "
        "the pair at e = 0.9501 rebounds at 0.95042 (dt = T_c/50; 0.95059 at T_c/400, clamped reference "
        "0.95061) instead of 0.95010"),
    "rolling.constant_directional_torque": Support(
        "unsupported", "YADE has no constant directional torque model"),
    "drag": Support("exact", "LinearDragEngine per radius, nu = gamma / (6 pi r)"),
    "gravity": EXACT,
    "polydisperse": EXACT,
    "initial_spin": EXACT,
    "probe.walls": EXACT,
    "periodic": Support(
        "exact", "O.periodic with the domain's periods; YADE's cell is periodic on all axes, so a non-periodic axis "
                 "gets a cell 3x the domain (no interaction across it); planes are thin fixed boxes spanning "
                 "+-50 periods "
                 "(allowBiggerThanPeriod: YADE finds no facet contact in a periodic cell) whose material "
                 "(E' = E/(sqrt(2)-1) for the particles' own material) makes the box's R* = R/2 contact exactly "
                 "Hertz-Mindlin with R* = R; one particle material per scene"),
    "stages": Support(
        "exact", "the runner steps the protocol itself (NewtonIntegrator first, control between steps, no PyRunner); "
                 "each stage's end state (x(n), full-step v(n), w(n)) in full precision"),
    "wall.servo": Support(
        "exact", "each step v = clamp(k (stress - sigma_w), +-vmax) from the wall force of that step, set as the "
                 "wall box's velocity for the next position update"),
    "wall.motion": Support("exact", "the wall's position of every step from the formula (secant velocity)"),
    "wall.oscillation": Support("exact", "velocity t + A sin(2 pi f t) from the stage start, position set every step"),
    "wall.shear": Support(
        "exact", "the wall box translates in its plane; its state.vel enters the contacts' relative velocity"),
    "stage.until": Support(
        "exact", "checked every check_every steps of the stage; mean speed from full-step velocities"),
    "stage.drag": Support("exact", "LinearDragEngine per radius, nu = gamma / (6 pi r) set at each stage's start "
                                   "(off in stages without drag)"),
    "wall.chirp": Support("exact", "the chirp formula (stage_rules.motion_offset) from the stage start, position "
                                   "set every step (secant velocity), as for wall.oscillation"),
    "stage.contacts": Support("exact", "every real interaction at the stage's last step: |phys.normalForce|, "
                                       "|phys.shearForce| as Hertz-Mindlin stored them (the forces of that step)"),
    "wall.envelope": Support("exact", "the enveloped sinusoid (stage_rules.motion_offset) from the stage start, "
                                      "position set every step (secant velocity), as for wall.oscillation"),
    "probe.layers": Support("exact", "the runner sums each cell's centre coordinates (adapters/layers.py ids) in "
                                     "Python at the sample steps only, written at 17 digits; " +
                                     "per step at 900 beads sampled every 20 steps: +0.65 % for 2 layers, +3.3 % for 54 slabs (of the loop's CPU time; bench/bench_layers.py)"),
}


def runner_text() -> str:
    """The fixed runner script, as shipped in the package."""
    return (resources.files(__package__) / "engine_scripts" / RUNNER).read_text()


# ------------------------------------------------------------------------------- settings
def _record(sc: Scenario) -> dict:
    out = {"particles": sorted({p.every for p in sc.probes if p.kind == "particles"})}
    walls = sorted({p.every for p in sc.probes if p.kind == "walls"})
    return {**out, "walls": walls} if walls and not sc.stages else out  # stages record their own walls


def _outputs(sc: Scenario) -> dict:
    return runner_files(sc, OUTPUTS)


def _damping(sc: Scenario, damping_input: str) -> dict:
    d = sc.contact.damping
    if d is None:
        return {}
    if damping_input == "native":
        return {"damping": {"en": d.restitution, "es": d.restitution}}
    e = d.restitution
    return {"damping": {"betan": mapping.yade_betan(e), "betas": mapping.yade_betas(e)}}


def _walls(sc: Scenario, hertzian: bool) -> dict:
    if not sc.walls:
        return {}
    if any(sc.domain.periodic):
        return _box_walls(sc)
    walls = [{"axis": w.axis, "position": w.offset, "material": w.material,
              "vertices": mapping.yade_plane_facet(w.axis, sc.domain.lo, sc.domain.hi), **_rigid(sc, w)}
             for w in sc.walls]
    if sc.stages:
        walls = [dict(e, sign=w.sign, area=sc.cross_section(w)) for e, w in zip(walls, sc.walls)]
    return {"walls": walls, "wall_geometry": {"hertzian": hertzian}}


def _plastic(sc: Scenario) -> str | None:
    d = sc.contact.damping
    return "e = 0" if d is not None and d.restitution == 0.0 else None


def _periodic_wall_problem(sc: Scenario) -> str | None:
    """Why the walls of a periodic scene cannot be YADE box walls (None if they can, or the scene is open)."""
    if not (sc.walls and any(sc.domain.periodic)):
        return None
    rigid = [w.name for w in sc.walls if w.rigid]
    if rigid:
        return f"rigid wall(s) {rigid} in a periodic domain"
    materials = sorted({p.material for p in sc.particles})
    if len(materials) != 1:
        return f"walls in a periodic domain with particles of {len(materials)} materials {materials}"
    mp = sc.material(materials[0])
    for w in sc.walls:
        mw = sc.material(w.material)
        try:
            mapping.yade_box_wall_material(mp.youngs_modulus, mp.poisson_ratio, mw.youngs_modulus, mw.poisson_ratio)
        except ValueError:
            return f"wall {w.name!r} of E = {mw.youngs_modulus:.4g} Pa against particles of E = {mp.youngs_modulus:.4g} Pa"
    return None


def _rigid(sc: Scenario, w) -> dict:
    """A rigid facet's own material: the stand-in of :func:`rigid_wall_stand_in` ({} otherwise)."""
    if not w.rigid:
        return {}
    used = {p.material for p in sc.particles}
    young, poisson = rigid_wall_stand_in([(m.youngs_modulus, m.poisson_ratio) for m in sc.materials
                                                  if m.name in used])
    return {"wall_material": {"young": young, "poisson": poisson, "density": 1.0}}


def _box_walls(sc: Scenario) -> dict:
    """Walls of a periodic scene: thin boxes with the material that makes them Hertzian (R* = R)."""
    materials = {p.material for p in sc.particles}
    if len(materials) != 1:
        raise ValueError(f"yade: walls in a periodic cell need one particle material (got {sorted(materials)}): "
                         "the R* = R correction is a per-material wall material")
    mp = sc.material(materials.pop())
    thickness = max(p.radius for p in sc.particles)
    walls = []
    for w in sc.walls:
        if w.rigid:  # refused before translation (the adapter's limits): no box material can do it
            raise ValueError("yade: a rigid wall in a periodic cell has no Hertzian box-wall material")
        mw = sc.material(w.material)
        young, poisson = mapping.yade_box_wall_material(mp.youngs_modulus, mp.poisson_ratio,
                                                        mw.youngs_modulus, mw.poisson_ratio)
        walls.append({"axis": w.axis, "sign": w.sign, "position": w.offset, "area": sc.cross_section(w),
                      "material": w.material,
                      "box": mapping.yade_box_wall(w.axis, w.sign, w.offset, sc.domain.lo, sc.domain.hi, thickness),
                      "wall_material": {"young": young, "poisson": poisson, "density": mw.density}})
    return {"walls": walls, "wall_geometry": {"shape": "box", "stiffness": "wall material for R* = R"}}


def _cell(sc: Scenario) -> dict:
    if not any(sc.domain.periodic):
        return {}
    size = mapping.yade_periodic_cell(sc.domain.lo, sc.domain.hi, sc.domain.periodic)
    length = [h - l for l, h in zip(sc.domain.lo, sc.domain.hi)]
    return {"cell": {"size": size, "lo": list(sc.domain.lo), "length": length, "periodic": list(sc.domain.periodic)}}


def _stages(sc: Scenario) -> dict:
    """The protocol as data (:func:`staged.stages_settings`), leapfrog started from F(0); with stage
    drag, per stage ``drag_nu``: the LinearDragEngine nu of each radius group (0: the engine is off)."""
    if not sc.stages:
        return {}
    stages = staged.stages_settings(sc)
    if "stage.drag" in sc.features():
        radii = sorted({p.radius for p in sc.particles})
        for st in stages:
            st["drag_nu"] = [mapping.yade_drag_nu(st["drag"], r) for r in radii]
    return {"stages": stages, "leapfrog_start": "forces"}


def _drag(sc: Scenario) -> dict:
    """LinearDragEngine per radius group: the scene's drag, or with stage drag the first stage's."""
    gamma = (sc.stage_drag(sc.stages[0]) or 0.0) if "stage.drag" in sc.features() else \
        sc.drag.coefficient if sc.drag is not None else None
    if gamma is None:
        return {}
    radii = sorted({p.radius for p in sc.particles})
    groups = [{"nu": mapping.yade_drag_nu(gamma, r),
               "ids": [i for i, p in enumerate(sc.particles) if p.radius == r]} for r in radii]
    return {"drag": groups}


def _start(sc: Scenario) -> dict:
    """v(-1/2) per particle when gravity or drag act at t = 0 (else YADE starts from v(0))."""
    if sc.stages or (sc.gravity is None and sc.drag is None):  # staged: the runner shifts from F(0)
        return {}
    g = sc.gravity.acceleration if sc.gravity else (0.0, 0.0, 0.0)
    gamma = sc.drag.coefficient if sc.drag else 0.0
    start = []
    for i, p in enumerate(sc.particles):
        m = sc.particle_mass(i)
        a0 = [g[k] - gamma * p.velocity[k] / m for k in range(3)]
        start.append([mapping.yade_initial_half_step_velocity(p.velocity[k], a0[k], sc.dt) for k in range(3)])
    return {"initial_velocities": start}


def _verlet_dist(sc: Scenario) -> float:
    """:data:`VERLET_DIST` (every step) for open scenes; a stride for periodic packings (mapping)."""
    if any(sc.domain.periodic):
        return mapping.yade_packing_verlet_dist(min(p.radius for p in sc.particles))
    return VERLET_DIST


def yade_settings(sc: Scenario, damping_input: str = "mapped", hertzian_walls: bool = True) -> dict:
    """The settings.json content: every YADE parameter of the scene, mapped (pure).

    Entries for damping, walls, drag, gravity and the leapfrog start are present only when the
    scene uses them.
    """
    s = {
        "format": SETTINGS_FORMAT, "dt": sc.dt, "n_steps": sc.n_steps,
        "friction_angle": mapping.yade_friction_angle(sc.contact.friction),
        "collider": {"verlet_dist": _verlet_dist(sc)}, "record": _record(sc), "output": _outputs(sc),
    }
    for part in (_damping(sc, damping_input), _walls(sc, hertzian_walls), _drag(sc), _start(sc), _cell(sc),
                 _stages(sc), runner_settings(sc)):
        s.update(part)
    if sc.gravity is not None:
        s["gravity"] = list(sc.gravity.acceleration)
    return s


# ------------------------------------------------------------------------------- reading
def _read_done(sc: Scenario, workdir: Path) -> dict:
    return staged.read_done(sc, workdir / OUTPUTS["done"], "YADE")


def _read_csv(path: Path, columns: list[str]) -> pd.DataFrame:
    return read_csv(path, columns, engine="yade")


PARTICLE_RAW = ["step", "id", "x", "y", "z", "vx_half", "vy_half", "vz_half", "wx_half", "wy_half", "wz_half",
                "fx", "fy", "fz", "tx", "ty", "tz"]


def _particles(sc: Scenario, raw: pd.DataFrame, n_steps: int | None = None) -> pd.DataFrame:
    """Canonical particle table: time, full-step velocities, the probed fields (all recorded steps)."""
    ids = raw["id"].to_numpy(int)
    mass = np.array([sc.particle_mass(i) for i in range(len(sc.particles))])[ids]
    inertia = 0.4 * mass * sc.radii()[ids] ** 2  # solid sphere, as utils.sphere
    df = raw[["step", "id", "x", "y", "z", "fx", "fy", "fz", "tx", "ty", "tz"]].copy()
    df.insert(1, "time", raw["step"].to_numpy() * sc.dt)
    for k in "xyz":
        force, torque = raw[f"f{k}"].to_numpy(), raw[f"t{k}"].to_numpy()
        df[f"v{k}"] = mapping.yade_full_step_velocity(raw[f"v{k}_half"].to_numpy(), force, mass, sc.dt)
        df[f"w{k}"] = mapping.yade_full_step_velocity(raw[f"w{k}_half"].to_numpy(), torque, inertia, sc.dt)
    recorded = staged.recorded_steps(sc, "particles", n_steps=n_steps)  # probed fields are given at every recorded step
    df = df.drop(columns=[c for f, cols in FIELD_COLUMNS.items() if f not in recorded for c in cols])
    keep = [c for c in PARTICLE_COLUMNS if c in df.columns]
    return df[keep].sort_values(["step", "id"]).reset_index(drop=True)


def _walls_table(sc: Scenario, workdir: Path) -> pd.DataFrame:
    path = workdir / OUTPUTS["walls"]
    raw = _read_csv(path, ["step", "wall", "fx", "fy", "fz"])
    staged.check_rows(raw, path, staged.recorded_steps(sc, "walls", ("force",))["force"], len(sc.walls), "wall")
    names = np.array([w.name for w in sc.walls])
    df = pd.DataFrame({"step": raw["step"], "time": raw["step"] * sc.dt,
                       "wall": names[raw["wall"].to_numpy(int)], "position": 0.0,
                       "fx": raw["fx"], "fy": raw["fy"], "fz": raw["fz"]})
    return df[list(WALL_COLUMNS)].sort_values(["step", "wall"]).reset_index(drop=True)


def _engine_parameters(workdir: Path) -> dict:
    """The mapped YADE parameters the run used (damping, plane geometry), from its settings.json."""
    try:
        settings = json.loads((workdir / "settings.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return {}
    keys = ("friction_angle", "damping", "wall_geometry", "collider", "cell")
    return {k: settings[k] for k in keys if k in settings}


# ------------------------------------------------------------------------------- adapter
class YadeAdapter(Adapter):
    """YADE through its python module (never /usr/bin/yade).

    The harness's translation feeds YADE ``betan``/``betas`` = sqrt(5/6) beta(e), which
    reproduces LIGGGHTS' damping coefficient, and plane contacts with R* = R; the variants show
    what YADE's own inputs would give instead (:data:`VARIANTS`).
    """

    name = "yade"
    capabilities = CAPABILITIES
    limits = LIMITS
    env_var = "DEMXVAL_YADE_PYTHON"
    install_hint = "apt-get install -y yade"
    parallelism: ClassVar[str | None] = "openmp"  # OpenMP threads
    #: measured 2026-12-17 on the 2-core build machine (one core per run; ``python3 -m demxval.cost
    #: --from-store S`` on a quick suite's and a ci packings suite's store, demxval/cost.py says how)
    cost: ClassVar[EngineCost] = EngineCost(1.2, 3.1e6, "shipped")
    plot_style: ClassVar[dict] = dict(color="tab:orange", marker="s")
    adapter_version = "1"
    variants = VARIANTS

    def default_argv(self) -> list[str]:
        """Debian's python3, which imports yade from :data:`YADE_PY`."""
        return ["/usr/bin/python3"]

    def probe_version(self, argv: tuple[str, ...]) -> str:
        """Import yade under the interpreter (in an empty folder) and return its version."""
        with tempfile.TemporaryDirectory(prefix="demxval-yade-probe-") as tmp:
            proc = subprocess.run([*argv, "-c", PROBE_CODE], cwd=tmp, capture_output=True, text=True, timeout=120,
                                  stdin=subprocess.DEVNULL, env={**os.environ, "OMP_NUM_THREADS": "1"})
        for line in proc.stdout.splitlines():
            if line.startswith(VERSION_MARK):
                return line[len(VERSION_MARK):].strip()
        err = " | ".join(proc.stderr.strip().splitlines()[-3:])
        raise AdapterError(f"`import yade` failed under {argv[0]} (exit {proc.returncode}): {err}")

    def write_inputs(self, scenario: Scenario, variant: str | None = None) -> Job:
        """The runner, scenario.json and settings.json (pure: writes nothing); see :data:`VARIANTS`."""
        if variant is not None and variant not in self.variants:
            raise ValueError(f"yade has no variant {variant!r}; it has: {sorted(self.variants)}")
        settings = yade_settings(scenario, "native" if variant == "native_damping" else "mapped",
                                 hertzian_walls=variant != "default_plane_geometry")
        if variant in BUILDS:
            settings["build"] = BUILDS[variant]
        files = {
            RUNNER: runner_text(),
            staged.RULES: staged.rules_source(),
            "scenario.json": scenario.canonical_json(),
            "settings.json": json.dumps(settings, indent=1, sort_keys=True) + "\n",
        }
        return Job(self.name, files, ("{engine}", RUNNER, "scenario.json", "settings.json"),
                   outputs=tuple(settings["output"].values()), env={"OMP_NUM_THREADS": "1"})

    def log_events(self, scenario: Scenario, workdir: Path) -> list:
        """The runner's watchdog verdict (a blow-up, or an overrun budget) from its done file."""
        return staged.runner_events(Path(workdir) / OUTPUTS["done"], self.name)

    def read_results(self, scenario: Scenario, workdir: Path) -> Results:
        """Canonical tables from the runner's CSV files; :class:`ReadError` if missing or garbled.

        For a staged scene also the walls table with its ``stage`` column, ``packings`` (stage name
        -> end state) and ``meta["stages"]``.
        """
        workdir = Path(workdir)
        done = _read_done(scenario, workdir)
        steps_run = done["steps"]
        path = workdir / OUTPUTS["particles"]
        raw = _read_csv(path, PARTICLE_RAW)
        recorded = staged.recorded_steps(scenario, "particles", n_steps=steps_run)
        if recorded:
            steps = np.unique(np.concatenate(list(recorded.values())))
            staged.check_rows(raw, path, steps, len(scenario.particles), "id")
        meta = {
            "version": done.get("yade_version", ""), "dt": float(scenario.dt), "n_steps": steps_run,
            "wall_time": done.get("wall_time_s"), "cpu_time": done.get("cpu_time_s"),
            "loop_time": done.get("wall_time_s"), "build": done.get("build", "double"),
            "velocity_staggering": VELOCITY_STAGGERING,
            "engine_parameters": _engine_parameters(workdir),
        }
        particles = _particles(scenario, raw, n_steps=steps_run)
        layers = read_runner_layers(scenario, workdir, self.name, steps_run)
        if scenario.stages:
            meta["stages"] = done["stages"]
            path = workdir / OUTPUTS["walls"]
            walls = staged.staged_walls_table(scenario, _read_csv(path, staged.STAGED_WALL_RAW), path, done["stages"])
            packings = staged.packings(scenario, workdir / OUTPUTS["stages"], self.name, meta["version"])
            return Results(self.name, particles, walls, meta=meta, packings=packings, layers=layers)
        walls = _walls_table(scenario, workdir) if any(p.kind == "walls" for p in scenario.probes) else None
        if walls is None:
            return Results(self.name, particles, meta=meta, layers=layers)
        return Results(self.name, particles, walls, meta=meta, layers=layers)
