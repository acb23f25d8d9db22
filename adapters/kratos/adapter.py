"""The Kratos adapter class: capabilities, limits, discovery, translation and reading."""

from __future__ import annotations

import os
import subprocess
import tempfile
from importlib import resources
from pathlib import Path

from ...scenarios import Scenario
from .. import base, staged
from ..base import EXACT, Adapter, AdapterError, Job, Limit, Support
from ..results import Results
from . import inputs, reader

#: Kratos' own virtual environment (scripts/setup.sh creates it), kept out of the harness's interpreter
DEFAULT_PYTHON = "/opt/demxval-kratos/bin/python"
VERSION_MARK = "DEMXVAL-KRATOS-VERSION"
#: imports the DEM application and prints both distributions' versions after a marker
PROBE_CODE = (
    "import importlib.metadata as m\n"
    "import KratosMultiphysics, KratosMultiphysics.DEMApplication\n"
    f"print({VERSION_MARK!r}, m.version('KratosMultiphysics'), m.version('KratosDEMApplication'))\n"
)
VARIANTS = {
    "native_damping": "Kratos' own COEFFICIENT_OF_RESTITUTION, which 10.4.4 turns into DAMPING_GAMMA with the fit of "
                      "Thornton et al. (2013) for a clamped dashpot (gamma 0.015632 at e = 0.9501, 5 % more damping "
                      "than the harness's 0.014872): the pair at e = 0.95 rebounds at 0.948",
}

CAPABILITIES = {
    "sphere": EXACT,
    "hertz_mindlin": Support(
        "approximated", "DEM_D_Hertz_viscous_Coulomb: k_n = 2 Y* sqrt(R* d), k_t = 8 G* sqrt(R* d), Coulomb on the "
                        "total tangential force; while the overlap decreases it rescales the stored tangential force "
                        "by sqrt(d/d_prev), LIGGGHTS keeps it: sliding contacts agree with LIGGGHTS to 1e-12 (pair-spin, "
                        "plane-oblique, clamped), sticking ones do not (mu = 10: pair-spin's tangential rebound "
                        "0.0563 against 0.0128 m/s, plane-oblique's 0.149 against 0.167 m/s)"),
    "wall.plane": Support(
        "approximated", "one rigid RigidFace3D3N triangle, its edges 100x the domain away, face contact R* = R as LIGGGHTS, but "
                        "torque arm R - d (contact point on the plane) where LIGGGHTS and YADE use R - d/2: "
                        "plane-oblique's spin after the bounce is 1.5e-4 off LIGGGHTS' (-268.114 against -268.155 "
                        "rad/s, clamped, dt = T_c/50); forces and positions agree to 1e-12"),
    "wall.rigid": Support("exact", "a face of the stand-in material of mapping.rigid_wall_stand_in (compliance below "
                                   "half an ulp of the particle's)"),
    "damping.tensile_clamped": Support("exact", "DAMPING_GAMMA = sqrt(5/6) beta(e) written by the driver; Kratos "
                                                "clamps the damped normal force at 0"),
    "damping.tensile_allowed": Support(
        "approximated", "Kratos always clamps the damped normal force at zero (no attraction at the end of a "
                        "contact): pair-damped (e = 0.9501, dt = T_c/50) rebounds at 0.950420 against LIGGGHTS' 0.950219; "
                        "equal to LIGGGHTS' clamped run to 1e-12"),
    "gravity": Support("exact", "GravityX/Y/Z (in TOTAL_FORCES); the leapfrog starts from v(-1/2) = v(0) - g dt / 2, "
                                "so positions follow velocity Verlet"),
    "polydisperse": EXACT,
    "initial_spin": EXACT,
    "periodic": Support("exact", "PeriodicDomainOption on a box that is the domain on the periodic axes and reaches one "
                                 "domain extent beyond each side on the others (mapping.kratos_periodic_box: Kratos' "
                                 "box is periodic on all three axes)"),
    "probe.walls": Support("exact", "CONTACT_FORCES summed over each wall's face nodes: minus the particles' contact "
                                    "force to round-off"),
    "rolling.constant_directional_torque": Support(
        "approximated", "DEMRollingFrictionModelConstantTorque with mapping.kratos_rolling_friction (mu_r/2 between "
                        "equal beads, mu_r on walls): a constant torque along the relative spin as LIGGGHTS' cdt, but "
                        "from the total normal force (elastic + viscous) where cdt takes the elastic k_n delta: elastic "
                        "impacts agree with LIGGGHTS to 3e-4 in the torque (pair with opposite spins, plane-oblique), a "
                        "damped one (e = 0.9501) differs from 6x at first touch to 0.5x at separation, its spin change "
                        "over the contact within 1.2e-3 of LIGGGHTS'; beads of one radius only (see limits)"),
    "drag": Support("exact", "EXTERNAL_APPLIED_FORCE = -gamma v(n-1/2) set by the driver before every step (the "
                             "velocity LIGGGHTS' fix viscous sees); v(-1/2) from the drag at t = 0; from step 1 on set on "
                             "all beads at once (VariableUtils)"),
    "stages": Support("exact", "the driver steps the protocol itself (stage_rules: stage ends, until, the servo law, the "
                               "motion formula), placing every wall's rigid face before each step; each stage's end "
                               "state (x(n), full-step v(n), w(n)) in full precision; the leapfrog starts from "
                               "v(-1/2) = v(0) - F(0) dt / 2m, contacts included"),
    "wall.servo": Support("exact", "every step v = clamp(k (stress - sigma_w), +-vmax) from the wall's contact force of that "
                                   "step (CONTACT_FORCES on its face nodes), the face moved by v dt before the next step "
                                   "(placing a face costs three nodes: no controller period)"),
    "wall.motion": Support("exact", "the face at the formula's position every step (stage_rules.motion_offset), its nodes' "
                                    "VELOCITY the secant velocity of the step"),
    "wall.oscillation": Support("exact", "as wall.motion: v t + A sin(2 pi f t) from the stage start"),
    "wall.chirp": Support("exact", "as wall.motion: the chirp of stage_rules.motion_offset from the stage start"),
    "wall.envelope": Support("exact", "as wall.oscillation, the amplitude times stage_rules.envelope (rise, decay) from "
                                      "the stage start"),
    "wall.shear": Support("exact", "the face translated in its plane every step, its nodes' VELOCITY the secant velocity, "
                                   "which Kratos takes into the contact's relative velocity: on an 8-bead protocol the "
                                   "sheared wall's tangential force is LIGGGHTS' to 2.6e-4 (the sticking spring of "
                                   "hertz_mindlin), its normal force to 4e-8"),
    "stage.until": Support("exact", "checked every check_every steps of the stage (stage_rules.until_holds); mean speed "
                                    "from full-step velocities"),
    "stage.drag": Support("exact", "the driver's EXTERNAL_APPLIED_FORCE = -gamma v(n-1/2) with each stage's gamma"),
    "probe.layers": Support("exact", "the driver sums each cell's centre coordinates (adapters/layers.py ids) at the "
                                     "sample steps only, from the positions kept before the step (stage_rules.LayerFiles), "
                                     "written at 17 digits"),
    "stage.contacts": Support(
        "approximated", "pair contacts: each neighbour's elastic force as the sphere element stores it (no Python "
                        "binding: which neighbour from the serializer's tagged trace, the doubles from its binary dump; "
                        "the dashpot part is stored nowhere), split along the branch vector; wall contacts: each "
                        "particle's RIGID_ELEMENT_FORCE (total) on the one wall it touches (a bead on two walls fails "
                        "the run). At rest (a column and a pyramid, e = 0.1) the contacts are LIGGGHTS', the column's "
                        "Fn to 1.2e-9 (pair) and 2.5e-9 (wall), the pyramid's sticking contacts to 1.2e-4 (Fn) and "
                        "1.7e-5 of Fn (|Ft|: hertz_mindlin); in motion the pairs lack their dashpot (a bouncing pair "
                        "1 % under LIGGGHTS' total)"),
}


def _rolling_radii(sc: Scenario) -> str | None:
    radii = sorted({p.radius for p in sc.particles})
    return f"rolling with {len(radii)} radii" if sc.contact.rolling is not None and len(radii) > 1 else None


def _touching_at_start(sc: Scenario) -> str | None:
    """The contacts at t = 0 (bead pairs and bead-wall), in words; None when every body starts apart, or in a
    protocol (whose leapfrog starts from the total force F(0), contacts included)."""
    if sc.stages:
        return None
    import numpy as np
    from scipy.spatial import cKDTree  # here: scipy is slow to import and only this check needs it

    x, r = np.array([p.position for p in sc.particles]), sc.radii()
    pairs = cKDTree(x).query_pairs(2.0 * r.max(), output_type="ndarray")
    n = int(np.sum(np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1) < r[pairs[:, 0]] + r[pairs[:, 1]])) \
        if len(pairs) else 0
    n += sum(int(np.sum(w.sign * (x[:, w.axis] - w.offset) < r)) for w in sc.walls)
    return f"{n} contact(s) at t = 0" if n else None


LIMITS = (
    Limit("contact_at_start", "particles", "no contact at t = 0", "approximated",
          "outside a protocol the driver starts Kratos' leapfrog from v(-1/2) = v(0) - g dt/2 (body forces only): a "
          "contact force F(0) shifts every later position by F(0) dt^2 / 2m against velocity Verlet (a protocol "
          "starts from the total F(0))",
          _touching_at_start),
    Limit("rolling_one_radius", "contact.rolling", "beads of one radius", "unsupported",
          "Kratos' constant rolling torque takes the bead's own radius where LIGGGHTS takes R* of the pair: one "
          "coefficient per material pair maps it for one radius only", _rolling_radii),
)


#: measured on the 2-core build machine, one thread (docs/findings/kratos.md): startup [s], the median wall time of
#: 52 pair runs (bench store); particle-steps/s, of 4 staged smoke packings (200 beads, periodic x/z, servo every
#: step: the studies' runs). The first figures (0.8 s, 1.5e5 from a 512-bead settling scene under gravity)
#: estimated the staged runs ~3x short.
COST = base.EngineCost(1.5, 5.3e4, "measured 2026-12-25 on the 2-core build machine, one thread (CostModel.from_store): "
                          "startup the median of 52 pair runs, rate 4 staged 200-bead periodic packings")


def driver_text() -> str:
    """The fixed driver script, as shipped in the package."""
    return (resources.files(__package__) / "engine_scripts" / inputs.DRIVER).read_text()


class KratosAdapter(Adapter):
    """Kratos Multiphysics' DEMApplication 10.4.4, run by a fixed driver in its own virtual environment.

    The harness's translation writes DAMPING_GAMMA = sqrt(5/6) beta(e) over Kratos' own fit, which
    reproduces LIGGGHTS' damping coefficient; the ``native_damping`` variant keeps Kratos' fit.
    """

    name = "kratos"
    capabilities = CAPABILITIES
    limits = LIMITS
    env_var = "DEMXVAL_KRATOS_PYTHON"
    install_hint = ("bash scripts/setup.sh (pip install kratosmultiphysics==10.4.4 kratosdemapplication==10.4.4 "
                    "into its own venv)")
    adapter_version = "1"
    variants = VARIANTS
    #: Kratos' DEM loops are OpenMP-parallel (OMP_NUM_THREADS; one thread per core given)
    parallelism = "openmp"
    cost = COST
    plot_style = dict(color="tab:purple", marker="v")
    first_look = ("pairs",)
    first_look_reason = ("its periodic packings run ~30x slower than LIGGGHTS' (4.5-5.2e4 particle-steps/s against "
                         "1.5-1.7e6, docs/findings/kratos.md): packings-smoke, stability-smoke, invariance-smoke and "
                         "resonance-quick would take the first look from ~3 to over 45 minutes; run them with "
                         "demxval report --suite packings-smoke --engines liggghts,kratos (and the others)")

    def default_argv(self) -> list[str]:
        """The interpreter of Kratos' own virtual environment."""
        return [DEFAULT_PYTHON]

    def probe_version(self, argv: tuple[str, ...]) -> str:
        """Import KratosMultiphysics.DEMApplication (in an empty folder) and return its version."""
        with tempfile.TemporaryDirectory(prefix="demxval-kratos-probe-") as tmp:
            proc = subprocess.run([*argv, "-c", PROBE_CODE], cwd=tmp, capture_output=True, text=True, timeout=120,
                                  stdin=subprocess.DEVNULL, env={**os.environ, "OMP_NUM_THREADS": "1"})
        for line in proc.stdout.splitlines():
            if line.startswith(VERSION_MARK):
                core, dem = line[len(VERSION_MARK):].split()
                return dem if core == dem else f"{dem} (KratosMultiphysics {core})"
        err = " | ".join(proc.stderr.strip().splitlines()[-3:])
        raise AdapterError(f"`import KratosMultiphysics.DEMApplication` failed under {argv[0]} "
                           f"(exit {proc.returncode}): {err}")

    def write_inputs(self, scenario: Scenario, variant: str | None = None) -> Job:
        """The driver, its settings and Kratos' own files (pure: writes nothing); see :data:`VARIANTS`."""
        if variant is not None and variant not in self.variants:
            raise ValueError(f"kratos has no variant {variant!r}; it has: {sorted(self.variants)}")
        files, settings = inputs.job_files(scenario, driver_text(),
                                           "native" if variant == "native_damping" else "mapped")
        return Job(self.name, files, ("{engine}", inputs.DRIVER, "scenario.json", "settings.json"),
                   outputs=tuple(settings["output"].values()), env={"OMP_NUM_THREADS": "1"})

    def log_events(self, scenario: Scenario, workdir: Path) -> list:
        """The driver's watchdog verdict (a blow-up, or an overrun budget) from its done file."""
        return staged.runner_events(Path(workdir) / inputs.OUTPUTS["done"], self.name)

    def read_results(self, scenario: Scenario, workdir: Path) -> Results:
        """Canonical tables from the driver's CSV files (:func:`reader.read_results`)."""
        return reader.read_results(scenario, workdir, self.name)
