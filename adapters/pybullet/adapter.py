"""pybullet adapter: Bullet's soft-constraint contacts as an approximated, linear and implicit DEM.

The run is a fixed script (``engine_scripts/pybullet_runner.py`` beside this module) started in its own Python
process, so a crash in Bullet cannot take the harness down. It reads the scene as data
(``scenario.json``, the canonical JSON) and the engine parameters this module maps
(``settings.json``); no user string ever reaches code. Every formula is in
:mod:`demxval.adapters.pybullet.mapping`.

Staged protocols (non-periodic scenes only): the runner steps the protocol between Bullet steps
with the rules every Python runner shares (``engine_scripts/stage_rules.py``; the settings' and
outputs' format in :mod:`demxval.adapters.staged`). A wall is a static plane moved with
``resetBasePositionAndOrientation``; Bullet ignores a static body's velocity in its contacts
(checked: resetBaseVelocity on the plane leaves a resting sphere's impulses bit-identical), so a
moving wall acts through its position only and an in-plane translation (shear) is refused.
``contactBreakingThreshold`` follows the beads' surface speeds during a protocol
(:func:`mapping.pybullet_contact_breaking_threshold`).
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from importlib import resources
from pathlib import Path
from typing import ClassVar

import numpy as np
import pandas as pd

from ...scenarios import Scenario, physics
from ...scenarios.checks import closing_speed
from .. import staged
from . import mapping
from ..base import EXACT, Adapter, AdapterError, EngineCost, Job, Limit, ReadError, Support, UnsupportedFeatures
from ..layers import read_runner_layers, runner_outputs, runner_settings
from ..results import FIELD_COLUMNS, PARTICLE_COLUMNS, WALL_COLUMNS, Results
from ..text import read_csv

RUNNER = "pybullet_runner.py"
SCENE_FILE, SETTINGS_FILE, DONE_FILE = "scenario.json", "settings.json", "done.json"
#: a staged run's wall records and stage end states (see adapters/staged.py)
STAGE_OUTPUT = {"walls": "walls.csv", "stages": "stages.json"}
SETTINGS_FORMAT = "demxval-pybullet-settings/1"
#: Bullet's constraint solver sweeps per step (pybullet's default, stated explicitly). The soft
#: contact rows are diagonally dominant by ~1 / (omega dt)^2 (~250 at dt = T_c / 50), so a
#: projected Gauss-Seidel sweep contracts the error by about that factor: a 64-bead cluster gave
#: bit-identical results with 5, 50 and 200 sweeps (1 sweep: 1e-8 m apart after 3000 steps).
SOLVER_ITERATIONS = 50
#: weight of contact kinds that cannot occur in a scene (see mapping.pybullet_per_body_values)
PHANTOM_WEIGHT = 1e-6
#: per-body stiffness standing for "rigid" (a compliance of 0 in the fit); Bullet's own default
RIGID_STIFFNESS = 1e30
#: pandas 3 parses floats exactly by default (and deprecates the option); pandas 2 needs it asked
_VERSION = re.compile(r"^DEMXVAL-PYBULLET (\S+) (\S+)$", re.M)
_VERSION_SNIPPET = ("import importlib.metadata as m, pybullet as p; "
                    "print('DEMXVAL-PYBULLET', m.version('pybullet'), p.getAPIVersion(), flush=True)")

#: What a row holds (Results.meta["staggering"]).
STAGGERING = (
    "Row n holds x(n), v(n), w(n) (read before step n) and the force of step n -> n+1: the contact "
    "impulses of that step (getContactPoints normalForce and lateral friction forces, which pybullet "
    "reports as impulse / dt) plus m g plus the drag -gamma v(n) applied for that step. Bullet's "
    "contact is implicit: that force is k d(n+1) + c u(n+1), from the overlap and approach speed at "
    "the END of the step. A sphere pair gets a contact point only once it overlaps at the start of "
    "a step, so its force first acts one step after the overlap begins; a sphere-plane point exists "
    "within the breaking distance, so its force acts from the step into overlap. Integration is semi-implicit Euler: "
    "v(n+1) = v(n) + dt F(n) / m, x(n+1) = x(n) + dt v(n+1). Torque of row n is I (w(n+1) - w(n)) / dt "
    "(exact for spheres, and the only way to see rolling friction). The force of the last row "
    "needs one engine step beyond the scene."
)


class PybulletAdapter(Adapter):
    """Scenario -> runner script + settings; the runner's CSV files -> :class:`Results`."""

    name = "pybullet"
    env_var = "DEMXVAL_PYBULLET_PYTHON"
    install_hint = "pip install pybullet==3.2.7"
    parallelism: ClassVar[str | None] = None  # one core
    #: measured 2026-12-17 on the 2-core build machine (one core per run; ``python3 -m demxval.cost
    #: --from-store S`` on a quick suite's and a ci packings suite's store, demxval/cost.py says how)
    cost: ClassVar[EngineCost] = EngineCost(0.17, 4.6e4, "shipped")
    plot_style: ClassVar[dict] = dict(color="tab:red", marker="D")
    limits: ClassVar[tuple[Limit, ...]] = (
        Limit("impact_velocity", "timestep.impact_velocity", "a closing speed: two bodies approaching at t = 0, "
              "or timestep.impact_velocity", "unsupported", "the linear stiffness is matched to the Hertz contact "
              "time at an impact velocity", lambda sc: _no_impact_velocity(sc)),
        Limit("rolling_friction", "contact.friction", "friction > 0 with rolling resistance", "unsupported",
              "Bullet multiplies rolling friction by the sliding friction: with friction 0 the rolling torque vanishes",
              lambda sc: "friction 0 with rolling" if sc.contact.rolling and sc.contact.friction <= 0.0 else None),
        Limit("linear_contact", "timestep", "any dt (a linear, implicit contact law)", "approximated",
              "Hertz becomes a linear spring-dashpot matched to the contact time (delta_max x 0.937, F_max x 0.854 at "
              "the matched speed) and backward Euler dissipates an elastic contact: e ~ exp(-pi omega dt / 2)",
              lambda sc: _backward_euler(sc)),
        Limit("plastic", "contact.damping.restitution", "0 <= e <= 1", "note",
              "a critically damped linear dashpot (zeta = 1) whose force Bullet clamps at zero: the bead still "
              "leaves, at e = 0.127 (measured at T_c/50, glass bead on a glass plane at 0.2 m/s)",
              lambda sc: "e = 0" if sc.contact.damping and sc.contact.damping.restitution == 0.0 else None),
    )
    capabilities: ClassVar[dict[str, Support]] = {
        "sphere": Support("exact", "GEOM_SPHERE rigid bodies (maximal coordinates), I = 2/5 m R^2, double precision"),
        "hertz_mindlin": Support(
            "approximated",
            "Bullet's contact is a linear spring-dashpot integrated by backward Euler, with a rigid "
            "Coulomb friction constraint (no Mindlin tangential spring); k matches the Hertz contact "
            "time at the impact velocity, giving 0.937 of Hertz's delta_max and 0.854 of F_max, and "
            "backward Euler dissipates: restitution ~ exp(-pi omega dt / 2) (0.91 at dt = T_c / 50)"),
        "wall.plane": Support("exact", "static GEOM_PLANE body of mass 0 (infinite mass and radius)"),
        "wall.rigid": Support("exact", "the wall contact's Hertz target (the linear stiffness matched to its contact "
                                       "time) from the particle's Y* alone; the contact law stays approximated"),
        "periodic": Support("unsupported", "pybullet has no periodic boundaries"),
        "damping.tensile_allowed": Support(
            "approximated",
            "Bullet's contact impulse is unilateral, so the damped force is clamped at zero; for the "
            "linear dashpot at e = 0.9501 that raises the rebound to 0.9506"),
        "damping.tensile_clamped": Support(
            "approximated", "constant linear dashpot c = 2 zeta sqrt(k m*) instead of Hertz's "
                            "overlap-dependent one; the clamp at zero is Bullet's own"),
        "rolling.constant_directional_torque": Support(
            "approximated",
            "Bullet's rolling friction is an implicit velocity constraint driving the relative angular "
            "velocity normal to the contact to zero, each of two fixed axes bounded by mu_r R* |F_n| "
            "(a square limit, not a torque along dw/|dw|), and it stops rather than reverses a rotation"),
        "drag": Support("exact", "applyExternalForce -gamma v(n) at the centre of mass every step"),
        "gravity": EXACT,
        "polydisperse": Support(
            "approximated",
            "per-body stiffness, damping and rolling values combine per contact (series, sum, sum), "
            "so per-kind targets are fitted by least squares; settings.json lists each kind's error"),
        "initial_spin": EXACT,
        "probe.walls": Support("exact", "sum of the contact impulses / dt on each plane body"),
        "stages": Support(
            "exact", "the runner steps the protocol itself (control between Bullet steps); each stage's end state "
                     "(x(n), v(n), w(n)) and wall stresses in full precision; the contact law stays approximated"),
        "wall.servo": Support(
            "exact", "each step v = clamp(k (stress - sigma_w), +-vmax) from the wall's contact impulses / dt of "
                     "that step moves the static plane (resetBasePositionAndOrientation) for the next step; the "
                     "contacts see no wall velocity (as for wall.motion)"),
        "wall.motion": Support(
            "exact", "the plane is put at the formula's position every step; Bullet gives a static body no "
                     "velocity in its contacts, so they see the wall's displacement but not its speed (no "
                     "dashpot term c v_wall: part of the approximated contact law)"),
        "wall.oscillation": Support(
            "exact", "v t + A sin(2 pi f t) from the stage start, set as the plane's position every step "
                     "(contacts see no wall velocity, as for wall.motion)"),
        "wall.shear": Support(
            "unsupported", "a plane's in-plane translation changes nothing Bullet sees: a static body has no "
                           "velocity in its contacts (resetBaseVelocity is ignored by the solver), so no drag "
                           "of the beads"),
        "stage.until": Support("exact", "checked every check_every steps of the stage, with the state and "
                                        "wall forces of that step"),
        "stage.drag": Support("exact", "applyExternalForce -gamma_k v(n) with the drag of the stage the step's "
                                       "row belongs to (the force of the step from a stage's end belongs to that "
                                       "stage, as in every engine's staggering)"),
        "wall.chirp": Support("exact", "the chirp formula (stage_rules.motion_offset) from the stage start, set as the "
                                       "plane's position every step (contacts see no wall velocity, as for "
                                       "wall.motion)"),
        "stage.contacts": Support("exact", "the active points of getContactPoints of the step from the stage's end "
                                           "(the forces acting at that state, as for the wall stress): normalForce, "
                                           "and |Ft| from the two lateral friction forces (Bullet's friction cone "
                                           "is its own: per-body frictions multiplied, a pyramid or cone by its "
                                           "solver settings)"),
        "wall.envelope": Support("exact", "the enveloped sinusoid (stage_rules.motion_offset) from the stage start, set "
                                          "as the plane's position every step (contacts see no wall velocity, as "
                                          "for wall.motion)"),
        "probe.layers": Support("exact", "the runner sums each cell's centre coordinates (adapters/layers.py ids) "
                                         "from the positions it reads anyway, at the sample steps only, 17 digits; " +
                                         "per step at 900 beads sampled every 20 steps: +0.004 % for 2 layers, +0.015 % for 54 slabs (of the loop's CPU time; bench/bench_layers.py)"),
    }

    # ---------------------------------------------------------------- discovery
    def default_argv(self) -> list[str]:
        return [sys.executable]

    def probe_version(self, argv: tuple[str, ...]) -> str:
        """``pybullet <version> (API <n>)`` from the interpreter that will run the runner."""
        proc = subprocess.run([*argv, "-c", _VERSION_SNIPPET], capture_output=True, text=True, timeout=60,
                              stdin=subprocess.DEVNULL)
        match = _VERSION.search(proc.stdout)
        if proc.returncode != 0 or not match:
            last = (proc.stderr.strip().splitlines() or [""])[-1]
            raise AdapterError(f"{' '.join(argv)} cannot import pybullet (exit code {proc.returncode}): {last}")
        return f"pybullet {match.group(1)} (API {match.group(2)})"

    # ---------------------------------------------------------------- translation
    def write_inputs(self, scenario: Scenario, variant: str | None = None) -> Job:
        """The runner, the canonical scene and the mapped settings; pure, nothing is written (no
        variants: :meth:`translate` refuses any ``variant`` but None before this, and checks the scene's
        features: a scene pybullet cannot run never gets here)."""
        settings = build_settings(scenario)
        files = {
            RUNNER: runner_source(),
            staged.RULES: staged.rules_source(),
            SCENE_FILE: scenario.canonical_json(),
            SETTINGS_FILE: json.dumps(settings, indent=1, sort_keys=True) + "\n",
        }
        outputs = tuple(p["file"] for p in settings["probes"]) + tuple(settings.get("stage_output", {}).values())
        outputs += runner_outputs(scenario) + (DONE_FILE,)
        return Job(self.name, files, ("{engine}", RUNNER, SCENE_FILE, SETTINGS_FILE), outputs)

    # ---------------------------------------------------------------- reading
    def log_events(self, scenario: Scenario, workdir: Path) -> list:
        """The runner's verdict on a run it stopped (non-finite state, watchdog) from done.json."""
        return staged.runner_events(Path(workdir) / DONE_FILE, self.name)

    def read_results(self, scenario: Scenario, workdir: Path) -> Results:
        """Canonical tables from the probe CSV files; :class:`ReadError` unless the run completed."""
        workdir = Path(workdir)
        done = _read_json(workdir / DONE_FILE, "the run did not finish (see stderr.log)")
        if done.get("status") != "ok":
            raise ReadError(f"pybullet run in {workdir}: {done.get('status')}")
        settings = _read_json(workdir / SETTINGS_FILE, "the job folder is incomplete")
        if _read_json(workdir / SCENE_FILE, "the job folder is incomplete") != json.loads(scenario.canonical_json()):
            raise ReadError(f"{workdir / SCENE_FILE} is another scene than {scenario.meta.name!r}")
        if scenario.stages:
            staged.check_stages(scenario, done, workdir / DONE_FILE)
        particles, walls = [], []
        n_steps = done["steps"] if scenario.stages else scenario.n_steps
        for probe, entry in zip(recorded_probes(scenario), settings["probes"]):
            path = workdir / entry["file"]
            if probe.kind == "particles":
                particles.append(particle_table(scenario, probe, path, n_steps))
            else:
                walls.append(wall_table(scenario, probe, path))
        table = merge_particle_tables(particles) if particles else pd.DataFrame(columns=["step", "time", "id"])
        meta = self._meta(scenario, done, settings)
        layers = read_runner_layers(scenario, workdir, self.name, n_steps)
        if scenario.stages:
            path = workdir / STAGE_OUTPUT["walls"]
            wall_df = staged.staged_walls_table(scenario, _read_csv(path, staged.STAGED_WALL_RAW), path,
                                                done["stages"])
            meta.update(stages=done["stages"], n_steps=n_steps)
            packings = staged.packings(scenario, workdir / STAGE_OUTPUT["stages"], self.name, meta["version"])
            return Results(self.name, table, wall_df, meta, packings, layers)
        wall_df = (pd.concat(walls, ignore_index=True).drop_duplicates(["step", "wall"])
                   if walls else pd.DataFrame(columns=list(WALL_COLUMNS)))
        return Results(self.name, table, wall_df, meta, layers=layers)

    def _meta(self, scenario: Scenario, done: dict, settings: dict) -> dict:
        return {
            "version": f"pybullet {done.get('pybullet_version')} (API {done.get('pybullet_api_version')})",
            "dt": float(scenario.dt), "n_steps": scenario.n_steps, "engine_steps": done["engine_steps"],
            "wall_time": done["wall_time"], "loop_time": done["wall_time"], "staggering": STAGGERING,
            "contact_kinds": settings["contact_kinds"],
            "engine_parameters": done.get("engine_parameters_read_back", {}),
        }


# ----------------------------------------------------------------------------- settings
def runner_source() -> str:
    """Text of the fixed runner script shipped with the package."""
    return (resources.files(__package__) / "engine_scripts" / RUNNER).read_text()


def impact_velocity(sc: Scenario) -> float:
    """Closing speed the Hertz mapping is taken at: ``timestep.impact_velocity``, else the scene's largest."""
    v = sc.timestep.impact_velocity or closing_speed(sc)
    if not v > 0.0:
        raise AdapterError("pybullet's linear contact is matched to the Hertz contact at an impact velocity, "
                           "and no two bodies approach at t = 0: set timestep.impact_velocity")
    return float(v)


def _no_impact_velocity(sc: Scenario) -> str | None:
    return None if (sc.timestep.impact_velocity or closing_speed(sc)) > 0.0 else "no closing speed at t = 0"


def _backward_euler(sc: Scenario) -> str | None:
    """This scene's steps per contact and the restitution backward Euler alone gives it (None: no speed to map)."""
    if _no_impact_velocity(sc) or sc.stages:
        return None  # the impact_velocity limit says why; a protocol has no single contact to speak of
    kinds, _, counts = particle_kinds(sc)
    ck = [c for c in contact_kinds(sc, kinds, counts) if c["present"]]
    omega_dt = max(math.sqrt(mapping.pybullet_linear_stiffness(c["m_star"], c["hertz_time"]) / c["m_star"]) * sc.dt
                   for c in ck)
    return (f"dt = T_c/{math.pi / omega_dt:.3g}: an elastic contact rebounds at "
            f"e = {mapping.pybullet_numerical_restitution(omega_dt):.4f}")


def particle_kinds(sc: Scenario) -> tuple[list[tuple[float, str]], list[int], list[int]]:
    """Distinct (radius, material) kinds, sorted; each particle's kind; how many of each."""
    kinds = sorted({(p.radius, p.material) for p in sc.particles})
    index = [kinds.index((p.radius, p.material)) for p in sc.particles]
    return kinds, index, [index.count(k) for k in range(len(kinds))]


def contact_kinds(sc: Scenario, kinds, counts) -> list[dict]:
    """Every particle-particle and particle-wall contact kind with its Hertz quantities.

    Bodies are numbered particle kinds first (0..K-1), then walls (K..K+W-1). A kind pairing a
    lone particle with its own kind cannot occur: it is kept (``present`` false) as a weak
    regulariser of the per-body fit.
    """
    v, out = impact_velocity(sc), []
    props = [(r, sc.material(m), physics.sphere_mass(r, sc.material(m).density)) for r, m in kinds]
    for a, (ra, ma, mass_a) in enumerate(props):
        for b in range(a, len(props)):
            rb, mb, mass_b = props[b]
            out.append(_kind(f"p{a}-p{b}", a, b, a != b or counts[a] > 1, _y_star(ma, mb),
                             physics.effective_radius(ra, rb), physics.effective_mass(mass_a, mass_b), v))
        for j, w in enumerate(sc.walls):
            y_wall = physics.effective_youngs_modulus(ma.youngs_modulus, ma.poisson_ratio, *sc.wall_moduli(w))
            out.append(_kind(f"p{a}-w{j}", a, len(props) + j, True, y_wall, ra, mass_a, v))
    return out


def _y_star(m1, m2) -> float:
    return physics.effective_youngs_modulus(m1.youngs_modulus, m1.poisson_ratio, m2.youngs_modulus, m2.poisson_ratio)


def _kind(label, a, b, present, y_star, r_star, m_star, v) -> dict:
    t_c = physics.hertz_contact_time(y_star, r_star, m_star, v)
    d_h = physics.hertz_max_overlap(y_star, r_star, m_star, v)
    return {"label": label, "bodies": [a, b], "present": present, "y_star": y_star, "r_star": r_star,
            "m_star": m_star, "impact_velocity": v, "hertz_time": t_c, "hertz_delta_max": d_h,
            "hertz_f_max": physics.hertz_force(y_star, r_star, d_h),
            "stiffness_target": mapping.pybullet_linear_stiffness(m_star, t_c)}


def _fit(n_bodies: int, ck: list[dict], targets: list[float]) -> tuple[list[float], list[float]]:
    """Per-body values for per-kind pair-sum targets, and the pair sums they achieve."""
    pairs = [tuple(c["bodies"]) for c in ck]
    weights = [1.0 if c["present"] else PHANTOM_WEIGHT for c in ck]
    values = mapping.pybullet_per_body_values(n_bodies, pairs, targets, weights)
    return values, [values[a] + values[b] for a, b in pairs]


def fit_contacts(sc: Scenario, ck: list[dict], n_bodies: int) -> dict[str, list[float]]:
    """Per-body stiffness, damping and rolling friction; fills each kind's achieved values."""
    compliance, achieved = _fit(n_bodies, ck, [1.0 / c["stiffness_target"] for c in ck])
    for c, s in zip(ck, achieved):
        c["stiffness"] = 1.0 / s
    out = {"contactStiffness": [1.0 / s if s > 0 else RIGID_STIFFNESS for s in compliance]}
    zeta = mapping.pybullet_damping_ratio(sc.contact.damping.restitution) if sc.contact.damping else 0.0
    targets = [mapping.pybullet_contact_damping(c["stiffness"], c["m_star"], zeta) for c in ck]
    out["contactDamping"], achieved = _fit(n_bodies, ck, targets)
    for c, t, got in zip(ck, targets, achieved):
        c.update(damping_target=t, damping=got)
    if sc.contact.rolling is not None:
        mu, mu_r = sc.contact.friction, sc.contact.rolling.coefficient
        if mu <= 0.0:
            raise UnsupportedFeatures("pybullet", ["rolling.constant_directional_torque (with friction 0: "
                                                   "Bullet multiplies rolling by sliding friction)"])
        targets = [mapping.pybullet_rolling_length(mu_r, c["r_star"]) for c in ck]
        out["rollingFriction"], achieved = _fit(n_bodies, ck, [mapping.pybullet_body_rolling(t, mu) for t in targets])
        for c, t, got in zip(ck, targets, achieved):
            c.update(rolling_target=t, rolling=got * mapping.pybullet_body_friction(mu))
    return out


def _predictions(sc: Scenario, ck: list[dict]) -> None:
    """What the mapped linear contact should give at dt (elastic peaks, backward-Euler restitution)."""
    for c in ck:
        k, m, v = c["stiffness"], c["m_star"], c["impact_velocity"]
        omega = (k / m) ** 0.5
        c["linear_delta_max"], c["linear_f_max"] = mapping.pybullet_linear_peaks(k, m, v)
        c["steps_per_contact"] = np.pi / omega / sc.dt
        c["numerical_restitution"] = mapping.pybullet_numerical_restitution(omega * sc.dt)
        c["numerical_duration"] = mapping.pybullet_numerical_duration(omega, sc.dt)


def engine_parameters(sc: Scenario) -> dict:
    """``setPhysicsEngineParameter`` keywords, each chosen (see :mod:`.mapping`).

    contactSlop 0 (the default 1e-5 m exceeds the overlaps, ~2e-7 m, and would hide the force);
    numSubSteps 0 and fixedTimeStep dt (one Bullet step per scene step, so impulse / dt is the
    step's force); useSplitImpulse 0 (the spring term must act on the real velocity);
    solverResidualThreshold 0 (every sweep runs; the default 1e-7 m^2/s^2 stops once no contact
    row's velocity changes by more than 3e-4 m/s in a sweep, 0.15 % of the impact speeds here);
    warmStartingFactor 0 (a step's impulses depend on
    that step only); contactBreakingThreshold from :func:`mapping.pybullet_contact_breaking_threshold`;
    deterministicOverlappingPairs 1 (solver order independent of memory layout). erp, contactERP
    and globalCFM are not set: Bullet derives a contact's erp and cfm from its stiffness and
    damping. restitutionVelocityThreshold is not set: the bodies' restitution is 0, so no
    restitution impulse exists at any speed.
    """
    return {"fixedTimeStep": float(sc.dt), "numSubSteps": 0, "numSolverIterations": SOLVER_ITERATIONS,
            "solverResidualThreshold": 0.0, "warmStartingFactor": 0.0, "useSplitImpulse": 0,
            "contactSlop": 0.0, "deterministicOverlappingPairs": 1,
            "contactBreakingThreshold": mapping.pybullet_contact_breaking_threshold(
                float(sc.radii().max()), float(sc.radii().min()), _wall_speed(sc.stages[0]) if sc.stages else 0.0,
                float(sc.dt))}


def _wall_speed(stage) -> float:
    """A stage's fastest wall speed [m/s] (normal velocity, oscillation peak, tangential velocity or servo
    limit): the surface speed of the beads it strikes (the threshold's factor 2 covers their rebound)."""
    speeds = [0.0]
    for c in stage.walls.values():
        if c.servo is not None:
            speeds.append(c.servo.max_velocity)
        if c.motion is not None:
            m = c.motion
            chirp = 0.0 if m.chirp is None else m.chirp.velocity_amplitude or 2.0 * math.pi * m.chirp.stop * m.chirp.amplitude
            speeds.append(math.hypot(abs(m.velocity) + 2.0 * math.pi * m.amplitude * (m.frequency or 0.0) + chirp
                                     + _envelope_speed(m), *m.tangential_velocity))
    return max(speeds)


def _envelope_speed(m) -> float:
    """Bound on the speed an envelope adds to a sinusoid, ``A |e'|``: ``A / rise`` during the rise,
    ``A |ln final| / decay`` during the decay (e <= 1); 0 without an envelope."""
    env = m.envelope
    if env is None:
        return 0.0
    rise = m.amplitude / env.rise if env.rise > 0.0 else 0.0
    decay = m.amplitude * abs(math.log(env.final)) / env.decay if env.decay > 0.0 else 0.0
    return rise + decay


def breaking_threshold(sc: Scenario) -> dict:
    """What the runner recomputes contactBreakingThreshold from during a protocol
    (:func:`mapping.pybullet_contact_breaking_threshold`): floor, per-speed factor, per stage its
    walls' top speed."""
    r = sc.radii()
    return {"floor": mapping.pybullet_contact_breaking_threshold(float(r.max())),
            "per_speed": mapping.pybullet_breaking_per_speed(float(r.min()), float(sc.dt)),
            "stage_speed": [_wall_speed(st) for st in sc.stages]}


def _dynamics(values: dict[str, list[float]], i: int, friction: float, particle: bool) -> dict:
    d = {name: vals[i] for name, vals in values.items()}
    d.update(lateralFriction=friction, restitution=0.0)
    if particle:  # Bullet's default damping (0.04) would slow every body down
        d.update(linearDamping=0.0, angularDamping=0.0)
    return d


def build_settings(sc: Scenario) -> dict:
    """Everything the runner needs beyond the scene itself, as plain JSON data."""
    kinds, index, counts = particle_kinds(sc)
    ck = contact_kinds(sc, kinds, counts)
    values = fit_contacts(sc, ck, len(kinds) + len(sc.walls))
    _predictions(sc, ck)
    mu = mapping.pybullet_body_friction(sc.contact.friction)
    return {
        "format": SETTINGS_FORMAT, "dt": float(sc.dt), "n_steps": sc.n_steps, "done_file": DONE_FILE,
        "engine_parameters": engine_parameters(sc),
        "particle_kinds": [{"radius": r, "material": m, "count": counts[k],
                            "mass": physics.sphere_mass(r, sc.material(m).density),
                            "dynamics": _dynamics(values, k, mu, True), "disable_sleeping": True}
                           for k, (r, m) in enumerate(kinds)],
        "particle_kind": index,
        "walls": [_wall_entry(sc, w, _dynamics(values, len(kinds) + j, mu, False)) for j, w in enumerate(sc.walls)],
        "probes": [{"kind": p.kind, "fields": list(p.fields), "every": p.every, "file": f"probe{k}.csv"}
                   for k, p in enumerate(recorded_probes(sc))],
        "contact_kinds": ck,
        **runner_settings(sc),
        **({"stages": staged.stages_settings(sc), "stage_output": STAGE_OUTPUT,
            "breaking_threshold": breaking_threshold(sc)} if sc.stages else {}),
    }


def recorded_probes(sc: Scenario) -> list:
    """The particle and walls probes the runner records row by row: all, but for a staged scene, whose
    protocol records its walls per stage (as YADE's), only the particle probes (layers probes: the
    runner's ``layers`` settings)."""
    return [p for p in sc.probes if p.kind != "layers" and not (sc.stages and p.kind == "walls")]


def _wall_entry(sc: Scenario, wall, dynamics: dict) -> dict:
    """A wall's body parameters, and for a protocol its normal's sign and the area its stress is over."""
    entry = {"dynamics": dynamics}
    return {**entry, "sign": wall.sign, "area": sc.cross_section(wall)} if sc.stages else entry


# ----------------------------------------------------------------------------- reading
def _read_json(path: Path, why: str) -> dict:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise ReadError(f"no {path.name} in {path.parent}: {why}") from None
    except json.JSONDecodeError as exc:
        raise ReadError(f"{path} is not valid JSON ({exc})") from None


def _read_csv(path: Path, columns: list[str]) -> pd.DataFrame:
    return read_csv(path, columns, engine="pybullet", finite=True)


def _check_steps(sc: Scenario, steps: np.ndarray, every: int, per_step: int, path: Path,
                 n_steps: int | None = None) -> None:
    """The rows cover steps 0, every, ... up to ``n_steps`` (the steps run; default the scene's)."""
    n_steps = sc.n_steps if n_steps is None else n_steps
    want = np.repeat(np.arange(0, n_steps + 1, every, dtype=np.int64), per_step)
    if steps.shape != want.shape or not np.array_equal(steps, want):
        raise ReadError(f"{path}: {steps.size} rows up to step {int(steps[-1]) if steps.size else -1}, expected "
                        f"{want.size} ({per_step} per step, every {every} up to {n_steps}): incomplete run")


def particle_table(sc: Scenario, probe, path: Path, n_steps: int | None = None) -> pd.DataFrame:
    """A particle probe's CSV as a canonical table, checked for completeness (up to ``n_steps``)."""
    cols = [c for f in probe.fields for c in FIELD_COLUMNS[f]]
    df = _read_csv(path, ["step", "time", "id", *cols])
    n = len(sc.particles)
    _check_steps(sc, df["step"].to_numpy(dtype=np.int64), probe.every, n, path, n_steps)
    if not np.array_equal(df["id"].to_numpy().reshape(-1, n), np.tile(np.arange(n), (len(df) // n, 1))):
        raise ReadError(f"{path}: particle ids are not 0..{n - 1} at every step")
    df["time"] = df["step"] * sc.dt
    return df


def wall_table(sc: Scenario, probe, path: Path) -> pd.DataFrame:
    """A wall probe's CSV (wall index) as the canonical wall table (wall name)."""
    df = _read_csv(path, list(WALL_COLUMNS))
    nw = len(sc.walls)
    _check_steps(sc, df["step"].to_numpy(dtype=np.int64), probe.every, nw, path)
    idx = df["wall"].to_numpy(dtype=np.int64)
    if not np.array_equal(idx.reshape(-1, nw), np.tile(np.arange(nw), (len(df) // nw, 1))):
        raise ReadError(f"{path}: wall indices are not 0..{nw - 1} at every step")
    df["wall"] = [sc.walls[i].name for i in idx]
    df["time"] = df["step"] * sc.dt
    return df


def merge_particle_tables(tables: list[pd.DataFrame]) -> pd.DataFrame:
    """Several particle probes as one table sorted by (step, id), first value kept."""
    merged = tables[0] if len(tables) == 1 else pd.concat(tables, ignore_index=True).groupby(
        ["step", "id"], as_index=False, sort=True).first()
    merged = merged[[c for c in PARTICLE_COLUMNS if c in merged.columns]]
    return merged.sort_values(["step", "id"], kind="stable").reset_index(drop=True)
