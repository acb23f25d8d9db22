"""Kratos job files from a scene (pure): model parts, materials, project parameters, driver settings.

No scenario string ever reaches a Kratos file: materials are ``m1, m2, ...`` in scenario order,
sphere groups ``P<k>`` (the particles of material k), walls ``W<j>`` (the j-th wall), and every
number is written with repr() (17 significant digits, exact round trip).
"""

from __future__ import annotations

import json

from ...scenarios import Scenario
from .. import mapping as shared
from .. import staged
from ..layers import runner_files, runner_settings
from . import mapping

SETTINGS_FORMAT = "demxval-kratos-settings/1"
DRIVER = "kratos_driver.py"
PROBLEM = "demxval"
MODEL_PART = f"{PROBLEM}DEM.mdpa"
WALLS_PART = f"{PROBLEM}DEM_FEM_boundary.mdpa"
#: Kratos reads these two as well; demxval gives no inlet and no clusters
EMPTY_PARTS = (f"{PROBLEM}DEM_Inlet.mdpa", f"{PROBLEM}DEM_Clusters.mdpa")
MATERIALS = "MaterialsDEM.json"
PARAMETERS = "ProjectParametersDEM.json"
OUTPUTS = {"particles": "kratos_particles.csv", "walls": "kratos_walls.csv", "done": "kratos_done.json",
           "stages": "kratos_stages.json"}
LAW = "DEM_D_Hertz_viscous_Coulomb"
#: the rigid-wall stand-in's material index after the scene's own materials
RIGID = "rigid"

_HEAD = "Begin ModelPartData\nEnd ModelPartData\n\nBegin Properties 0\nEnd Properties\n\n"


def _r(x: float) -> str:
    return repr(float(x))


def _materials(sc: Scenario) -> list[dict]:
    """One entry per material used (the scene's, then a rigid wall's stand-in): name, id, constants."""
    out = [{"name": f"m{k + 1}", "id": k + 1, "young": m.youngs_modulus, "poisson": m.poisson_ratio,
            "density": m.density, "key": m.name} for k, m in enumerate(sc.materials)]
    if any(w.rigid for w in sc.walls):
        used = {p.material for p in sc.particles}
        young, poisson = shared.rigid_wall_stand_in([(m.youngs_modulus, m.poisson_ratio) for m in sc.materials
                                                     if m.name in used])
        out.append({"name": f"m{len(out) + 1}", "id": len(out) + 1, "young": young, "poisson": poisson,
                    "density": 1.0, "key": RIGID})
    return out


def _index(sc: Scenario) -> dict[str, dict]:
    return {m["key"]: m for m in _materials(sc)}


def model_part(sc: Scenario) -> str:
    """``demxvalDEM.mdpa``: node i + 1 at particle i's centre, its radius, grouped by material."""
    index = _index(sc)
    nodes = "\n".join(f"  {i + 1} {_r(p.position[0])} {_r(p.position[1])} {_r(p.position[2])}"
                      for i, p in enumerate(sc.particles))
    elems = "\n".join(f"  {i + 1} 0 {i + 1}" for i in range(len(sc.particles)))
    radii = "\n".join(f"  {i + 1} 0 {_r(p.radius)}" for i, p in enumerate(sc.particles))
    text = (_HEAD + f"Begin Nodes\n{nodes}\nEnd Nodes\n\nBegin Elements SphericParticle3D\n{elems}\nEnd Elements\n\n"
            f"Begin NodalData RADIUS\n{radii}\nEnd NodalData\n\n")
    for key, m in index.items():
        ids = [i + 1 for i, p in enumerate(sc.particles) if p.material == key]
        if ids:
            text += _sub_model_part(f"P{m['id']}", ids, ids, [])
    return text


def _sub_model_part(name: str, nodes, elements, conditions) -> str:
    block = lambda kind, ids: (f"  Begin SubModelPart{kind}\n" + "".join(f"    {i}\n" for i in ids) +
                               f"  End SubModelPart{kind}\n")
    return (f"Begin SubModelPart {name}\n" + block("Nodes", nodes) + block("Elements", elements) +
            block("Conditions", conditions) + "End SubModelPart\n\n")


def walls_part(sc: Scenario) -> str:
    """``demxvalDEM_FEM_boundary.mdpa``: each wall a RigidFace3D3N triangle (:func:`mapping.kratos_plane_triangles`)."""
    if not sc.walls:
        return _HEAD
    nodes, conds, subs = [], [], []
    for j, w in enumerate(sc.walls):
        ids_n, ids_c = [], []
        for tri in mapping.kratos_plane_triangles(w.axis, w.offset, sc.domain.lo, sc.domain.hi):
            corner = []
            for x in tri:
                key = tuple(x)
                found = next((n for n, (c, jj) in enumerate(nodes) if c == key and jj == j), None)
                if found is None:
                    nodes.append((key, j))
                    found = len(nodes) - 1
                corner.append(found + 1)
                if found + 1 not in ids_n:
                    ids_n.append(found + 1)
            conds.append(corner)
            ids_c.append(len(conds))
        subs.append(_sub_model_part(f"W{j + 1}", ids_n, [], ids_c))
    text = _HEAD + "Begin Nodes\n" + "".join(f"  {n + 1} {_r(c[0])} {_r(c[1])} {_r(c[2])}\n" for n, (c, _) in enumerate(nodes))
    text += "End Nodes\n\nBegin Conditions RigidFace3D3N\n"
    text += "".join(f"  {k + 1} 0 {a} {b} {c}\n" for k, (a, b, c) in enumerate(conds)) + "End Conditions\n\n"
    return text + "".join(subs)


def _rolling(sc: Scenario) -> dict:
    """The rolling entries of a relation: none (0, 0), or the constant torque of :func:`mapping.kratos_rolling_friction`
    (one radius: the adapter's limits refuse rolling with several)."""
    if sc.contact.rolling is None:
        return {"ROLLING_FRICTION": 0.0, "ROLLING_FRICTION_WITH_WALLS": 0.0}
    beads, walls = mapping.kratos_rolling_friction(sc.contact.rolling.coefficient)
    return {"ROLLING_FRICTION": beads, "ROLLING_FRICTION_WITH_WALLS": walls,
            "DEM_ROLLING_FRICTION_MODEL_NAME": mapping.ROLLING_MODEL}


def _relation(a: dict, b: dict, sc: Scenario, restitution: float) -> dict:
    return {"material_names_list": [a["name"], b["name"]], "material_ids_list": [a["id"], b["id"]],
            "Variables": {"DEM_DISCONTINUUM_CONSTITUTIVE_LAW_NAME": LAW,
                          "COEFFICIENT_OF_RESTITUTION": restitution,
                          "STATIC_FRICTION": mapping.kratos_friction(sc.contact.friction),
                          "DYNAMIC_FRICTION": mapping.kratos_friction(sc.contact.friction),
                          "FRICTION_DECAY": 500.0, **_rolling(sc)}}


def materials(sc: Scenario) -> dict:
    """``MaterialsDEM.json``: materials, one Hertz relation per pair that can touch, the assignation."""
    index = _index(sc)
    d = sc.contact.damping
    restitution = mapping.kratos_native_restitution(d.restitution if d is not None else None)
    mats = [{"material_name": m["name"], "material_id": m["id"],
             "Variables": {"PARTICLE_DENSITY": m["density"], "YOUNG_MODULUS": m["young"],
                           "POISSON_RATIO": m["poisson"]}} for m in index.values()]
    used = sorted({p.material for p in sc.particles}, key=lambda k: index[k]["id"])
    pairs = [(a, b) for i, a in enumerate(used) for b in used[i:]]
    walls = sorted({RIGID if w.rigid else w.material for w in sc.walls}, key=lambda k: index[k]["id"])
    pairs += [(a, w) for a in used for w in walls if (a, w) not in pairs and (w, a) not in pairs]
    table = [[f"SpheresPart.P{index[k]['id']}", index[k]["name"]] for k in used]
    table += [[f"RigidFacePart.W{j + 1}", index[RIGID if w.rigid else w.material]["name"]] for j, w in enumerate(sc.walls)]
    return {"materials": mats, "material_relations": [_relation(index[a], index[b], sc, restitution) for a, b in pairs],
            "material_assignation_table": table}


def _periodic(sc: Scenario) -> dict:
    """The bounding-box entries: none (no box), or Kratos' periodic box (:func:`mapping.kratos_periodic_box`),
    which also moves a particle that leaves it back in by one period (the bounding box option on, not enlarged)."""
    if not any(sc.domain.periodic):
        return {"BoundingBoxOption": False, "PeriodicDomainOption": False}
    lo, hi = mapping.kratos_periodic_box(sc.domain.lo, sc.domain.hi, sc.domain.periodic)
    box = {f"BoundingBox{side}{'XYZ'[k]}": v[k] for side, v in (("Min", lo), ("Max", hi)) for k in range(3)}
    return {"BoundingBoxOption": True, "PeriodicDomainOption": True, "AutomaticBoundingBoxOption": False,
            "BoundingBoxEnlargementFactor": 1.0, **box}


def project_parameters(sc: Scenario) -> dict:
    """``ProjectParametersDEM.json``: Symplectic Euler at the scene's dt, search every step, no output."""
    g = sc.gravity.acceleration if sc.gravity is not None else (0.0, 0.0, 0.0)
    return {
        "problem_name": PROBLEM, "Dimension": 3, "ElementType": "SphericPartDEMElement3D",
        "GravityX": g[0], "GravityY": g[1], "GravityZ": g[2], "RotationOption": True,
        "RollingFrictionOption": sc.contact.rolling is not None, "GlobalDamping": 0.0, "dem_inlet_option": False,
        "do_print_results_option": False, **_periodic(sc),
        "TranslationalIntegrationScheme": "Symplectic_Euler", "RotationalIntegrationScheme": "Direct_Integration",
        "AutomaticTimestep": False, "MaxTimeStep": sc.dt, "FinalTime": (sc.n_steps + 1) * sc.dt,
        # contacts found at the first step with overlap: search every step, no enlarged radius
        "NeighbourSearchFrequency": 1, "SearchTolerance": 0.0, "search_tolerance_against_walls": 0.0,
        "GraphExportFreq": 1.0, "OutputTimeStep": 1.0, "EnergyCalculationOption": False,
        "solver_settings": {"strategy": "sphere_strategy", "RemoveBallsInitiallyTouchingWalls": False,
                            "material_import_settings": {"materials_filename": MATERIALS}},
    }


def _record(sc: Scenario) -> dict:
    out = {"particles": sorted({p.every for p in sc.probes if p.kind == "particles"})}
    walls = sorted({p.every for p in sc.probes if p.kind == "walls"})
    return {**out, "walls": walls} if walls and not sc.stages else out  # stages record their own walls


def _start(sc: Scenario) -> tuple[list, list]:
    """v(-1/2) per particle from the body forces at t = 0 (gravity, drag; contacts: see the adapter's limits), w(0).

    A protocol starts from v(0) itself: the driver shifts to v(-1/2) after the first step, from the total
    force F(0), contacts included (a scene loaded from a packing starts in contact).
    """
    if sc.stages:
        return [list(p.velocity) for p in sc.particles], [list(p.angular_velocity) for p in sc.particles]
    g = sc.gravity.acceleration if sc.gravity is not None else (0.0, 0.0, 0.0)
    gamma = sc.drag.coefficient if sc.drag is not None else 0.0
    vel = [[mapping.kratos_initial_half_step_velocity(p.velocity[k], g[k] - gamma * p.velocity[k] / sc.particle_mass(i),
                                                      sc.dt) for k in range(3)]
           for i, p in enumerate(sc.particles)]
    return vel, [list(p.angular_velocity) for p in sc.particles]


def _outputs(sc: Scenario) -> dict:
    return runner_files(sc, OUTPUTS)


def _drag(sc: Scenario) -> float | None:
    """The drag coefficient the driver starts with: the scene's, or with stage drag the first stage's (0: none)."""
    if "stage.drag" in sc.features():
        return float(sc.stage_drag(sc.stages[0]) or 0.0)
    return float(sc.drag.coefficient) if sc.drag is not None else None


def _protocol(sc: Scenario) -> dict:
    """A protocol's settings: the stages as data (:func:`staged.stages_settings`), each wall's axis, sign,
    area and point, the masses and moments of inertia (solid spheres) for full-step velocities."""
    if not sc.stages:
        return {}
    masses = [sc.particle_mass(i) for i in range(len(sc.particles))]
    specs = [{"axis": w.axis, "sign": w.sign, "area": sc.cross_section(w), "point": list(w.point)} for w in sc.walls]
    return {"stages": staged.stages_settings(sc), "wall_specs": specs, "masses": masses,
            "inertias": [0.4 * m * p.radius ** 2 for m, p in zip(masses, sc.particles)]}


def settings(sc: Scenario, damping_input: str = "mapped") -> dict:
    """settings.json for the driver: what the engine files cannot carry (pure)."""
    vel, ang = _start(sc)
    s = {"format": SETTINGS_FORMAT, "dt": sc.dt, "n_steps": sc.n_steps, "project_parameters": PARAMETERS,
         "velocities": vel, "angular_velocities": ang, "record": _record(sc),
         "output": _outputs(sc), "walls": [f"W{j + 1}" for j in range(len(sc.walls))]}
    drag = _drag(sc)
    if drag is not None:
        s["drag"] = drag
    d = sc.contact.damping
    if damping_input == "mapped":
        s["damping_gamma"] = mapping.kratos_damping_gamma(d.restitution if d is not None else None)
    s.update(_protocol(sc))
    s.update(runner_settings(sc))
    return s


def job_files(sc: Scenario, driver: str, damping_input: str = "mapped") -> tuple[dict[str, str], dict]:
    """Every file of the job (name -> text) and the settings dictionary."""
    s = settings(sc, damping_input)
    files = {
        DRIVER: driver, staged.RULES: staged.rules_source(), "scenario.json": sc.canonical_json(),
        "settings.json": json.dumps(s, indent=1, sort_keys=True) + "\n",
        MODEL_PART: model_part(sc), WALLS_PART: walls_part(sc),
        MATERIALS: json.dumps(materials(sc), indent=1) + "\n",
        PARAMETERS: json.dumps(project_parameters(sc), indent=1) + "\n",
    }
    files.update({name: _HEAD for name in EMPTY_PARTS})
    return files, s
