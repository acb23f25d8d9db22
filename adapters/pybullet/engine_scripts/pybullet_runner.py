"""demxval's fixed pybullet runner: one scene (scenario.json) with mapped settings (settings.json).

Usage: ``python pybullet_runner.py scenario.json settings.json`` in the job folder. Both files are
data: geometry, initial state and body forces come from the scenario, every engine parameter
from the settings that demxval's pybullet adapter computed (nothing here converts physics). It
needs only the standard library, pybullet and ``stage_rules.py`` (beside it in the job folder),
runs pybullet in DIRECT mode (no GUI, no server, no socket) and writes one CSV per probe (17
significant digits) and, last, ``done.json``.

Staggering: at step s the state x(s), v(s), w(s) is read before ``stepSimulation``; the forces
of row s are the impulses of that step (s -> s+1) divided by dt, read after it. A record that
needs forces at the last step therefore runs one engine step more than the scene.

Staged protocols (settings["stages"]): every step n is taken first, so that the row of step n
is complete (x(n), v(n) and the force of n -> n+1, the wall forces included); then the protocol
acts at n: wall records, the stage's end (its steps run out, or its until-conditions hold at a
check) with its end state, and the wall positions for step n+1: a servo wall moves by
dt clamp(k (stress - sigma(n)), +-vmax) along its normal, a prescribed wall goes to its formula's
position at the stage time of n+1. A wall is a static plane (mass 0) moved with
resetBasePositionAndOrientation: Bullet's solver gives a static body no velocity (a velocity set
with resetBaseVelocity does not enter its contacts), so the plane acts from where it stands during
the step. Outputs: ``walls.csv`` (step, stage, wall, position, force) and ``stages.json``.
"""

import json
import math
import os
import sys
import time

import pybullet as pb
import stage_rules  # beside this file in the job folder (engine_scripts/stage_rules.py)

FIELDS = {"position": ("x", "y", "z"), "velocity": ("vx", "vy", "vz"),
          "angular_velocity": ("wx", "wy", "wz"), "force": ("fx", "fy", "fz"),
          "torque": ("tx", "ty", "tz")}
EXIT_BLEW_UP = stage_rules.EXIT_BLEW_UP


def num(x):
    """Shortest text that reads back as the same double."""
    return repr(float(x))


def load(path):
    with open(path) as fh:
        return json.load(fh)


def connect(settings, scenario):
    """A DIRECT-mode client with the engine parameters and, if the scene has it, gravity."""
    cid = pb.connect(pb.DIRECT)
    if cid < 0:
        raise RuntimeError("pybullet.connect(DIRECT) failed")
    pb.setPhysicsEngineParameter(physicsClientId=cid, **settings["engine_parameters"])
    if scenario.get("gravity") is not None:
        pb.setGravity(*scenario["gravity"]["acceleration"], physicsClientId=cid)
    return cid


def set_dynamics(cid, body, entry):
    """Per-body contact and damping parameters; sleeping off so no body ever freezes."""
    pb.changeDynamics(body, -1, physicsClientId=cid, **entry["dynamics"])
    if entry.get("disable_sleeping"):
        pb.changeDynamics(body, -1, activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=cid)


def create_walls(cid, scenario, settings):
    """Static infinite planes (mass 0) through the wall point, normal into the particles."""
    ids = []
    for wall, entry in zip(scenario["walls"], settings["walls"]):
        shape = pb.createCollisionShape(pb.GEOM_PLANE, planeNormal=wall["normal"], physicsClientId=cid)
        body = pb.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape, basePosition=wall["point"],
                                  useMaximalCoordinates=True, physicsClientId=cid)
        set_dynamics(cid, body, entry)
        ids.append(body)
    return ids


def create_particles(cid, scenario, settings):
    """One rigid sphere per particle (shapes shared per kind); returns body ids and inertias."""
    kinds, shapes, ids, inertia = settings["particle_kinds"], {}, [], []
    for part, k in zip(scenario["particles"], settings["particle_kind"]):
        kind = kinds[k]
        if k not in shapes:
            shapes[k] = pb.createCollisionShape(pb.GEOM_SPHERE, radius=kind["radius"], physicsClientId=cid)
        body = pb.createMultiBody(baseMass=kind["mass"], baseCollisionShapeIndex=shapes[k],
                                  basePosition=part["position"], useMaximalCoordinates=True, physicsClientId=cid)
        set_dynamics(cid, body, kind)
        pb.resetBaseVelocity(body, part["velocity"], part["angular_velocity"], physicsClientId=cid)
        ids.append(body)
        inertia.append(pb.getDynamicsInfo(body, -1, physicsClientId=cid)[2])
    return ids, inertia


def read_state(cid, ids):
    """Positions, velocities and angular velocities of the particles, as lists of 3-tuples."""
    x = [pb.getBasePositionAndOrientation(b, physicsClientId=cid)[0] for b in ids]
    vw = [pb.getBaseVelocity(b, physicsClientId=cid) for b in ids]
    return x, [v for v, _ in vw], [w for _, w in vw]


def check_single_points(points, s):
    """Raise unless every touching pair has one active contact point (Bullet can stack up to four).

    Two spheres, or a sphere and a plane, touch at one point; more active points for one pair
    would multiply its stiffness (see mapping.pybullet_contact_breaking_threshold).
    """
    seen = set()
    for pt in points:
        if pt[9] > 0.0:
            key = (min(pt[1], pt[2]), max(pt[1], pt[2]))
            if key in seen:
                raise RuntimeError(f"bodies {key} have more than one active contact point at step {s}: "
                                   "Bullet kept stale points; the contact stiffness would be multiplied")
            seen.add(key)


def contact_forces(points, slot, n_slots):
    """Contact force on every body over the last step, from the impulses of getContactPoints.

    pybullet reports each point's impulses divided by the step (``normalForce`` along the normal
    on B, pointing into A, and two lateral friction forces along their directions): the force on
    A is their sum, the force on B its opposite.
    """
    out = [[0.0, 0.0, 0.0] for _ in range(n_slots)]
    for pt in points:
        a, b = slot.get(pt[1]), slot.get(pt[2])
        if a is None and b is None:
            continue
        f = [pt[7][k] * pt[9] + pt[11][k] * pt[10] + pt[13][k] * pt[12] for k in range(3)]
        for k in range(3):
            if a is not None:
                out[a][k] += f[k]
            if b is not None:
                out[b][k] -= f[k]
    return out


def apply_drag(cid, ids, gamma, vel, pos):
    """F = -gamma v(s) at each centre of mass for this step; returns the forces applied."""
    forces = []
    for b, v, x in zip(ids, vel, pos):
        f = [-gamma * c for c in v]
        pb.applyExternalForce(b, -1, f, x, pb.WORLD_FRAME, physicsClientId=cid)
        forces.append(f)
    return forces


class Recorder:
    """Writes the probes' CSV files row by row (step, time, id or wall, then the fields), and the layer
    sums (stage_rules.LayerFiles) of the positions it is given."""

    def __init__(self, settings, dt):
        self.dt, self.probes, self.files = dt, settings["probes"], []
        self.layers = stage_rules.LayerFiles(settings["layers"], lambda name: open(name, "w")) \
            if "layers" in settings else None
        for pr in self.probes:
            fh = open(pr["file"], "w")
            if pr["kind"] == "particles":
                cols = ["step", "time", "id"] + [c for f in pr["fields"] for c in FIELDS[f]]
            else:
                cols = ["step", "time", "wall", "position", "fx", "fy", "fz"]
            fh.write(",".join(cols) + "\n")
            self.files.append(fh)

    def due(self, s, what):
        """Probes due at step s that need ``what`` ("state" or "forces")."""
        out = []
        for pr, fh in zip(self.probes, self.files):
            if s % pr["every"]:
                continue
            needs_forces = pr["kind"] == "walls" or any(f in ("force", "torque") for f in pr["fields"])
            if what == "forces" and needs_forces or what == "state":
                out.append((pr, fh))
        return out

    def write(self, s, values):
        """Rows of every probe due at step s; ``values`` maps field -> per-particle 3-tuples."""
        head = f"{s},{num(s * self.dt)},"
        for pr, fh in self.due(s, "state"):
            if pr["kind"] == "particles":
                for i in range(len(values["position"])):
                    row = [num(c) for f in pr["fields"] for c in values[f][i]]
                    fh.write(head + f"{i}," + ",".join(row) + "\n")
            else:
                for j, f in enumerate(values["wall_force"]):
                    fh.write(head + f"{j},0.0," + ",".join(num(c) for c in f) + "\n")

    def layers_due(self, s):
        return self.layers is not None and self.layers.due(s)

    def write_layers(self, s, x):
        """The layer sums of step s from the particles' positions x(s)."""
        if self.layers is not None:
            self.layers.write(s, lambda i: x[i])

    def close(self):
        for fh in self.files:
            fh.close()
        if self.layers is not None:
            self.layers.close()


def finite(*arrays):
    return all(math.isfinite(c) for arr in arrays for row in arr for c in row)


def step_forces(cid, points, ids, walls, masses, inertia, gravity, drag, w_before, dt):
    """Total particle forces and torques of the step just taken, and the particles' force on each wall.

    Force: contact forces (getContactPoints) + m g + the drag applied. Torque: I (w(s+1) - w(s)) / dt,
    exact for spheres (isotropic inertia, no gyroscopic term) and inclusive of rolling friction,
    whose impulses getContactPoints does not report.
    """
    slot = {b: i for i, b in enumerate(ids)}
    slot.update({b: len(ids) + j for j, b in enumerate(walls)})
    fc = contact_forces(points, slot, len(ids) + len(walls))
    force = []
    for i, m in enumerate(masses):
        f = [fc[i][k] + m * gravity[k] + (drag[i][k] if drag else 0.0) for k in range(3)]
        force.append(f)
    w_after = [pb.getBaseVelocity(b, physicsClientId=cid)[1] for b in ids]
    torque = [[inertia[i][k] * (w_after[i][k] - w_before[i][k]) / dt for k in range(3)] for i in range(len(ids))]
    wall_force = fc[len(ids):]  # the contact force on a wall body is what the particles exert on it
    return force, torque, wall_force


# ----------------------------------------------------------------------------- staged protocol
class Protocol:
    """The stages of settings["stages"] acting on the wall planes between steps (module docstring)."""

    def __init__(self, cid, scenario, settings, walls, masses, wfile, particle_ids=()):
        self.cid, self.walls, self.masses, self.wfile = cid, walls, masses, wfile
        self.particle_ids = particle_ids
        self.stages, self.dt = settings["stages"], settings["dt"]
        self.geom = [{"axis": next(k for k in range(3) if w["normal"][k]), "sign": e["sign"], "area": e["area"]}
                     for w, e in zip(scenario["walls"], settings["walls"])]
        self.origin = [list(w["point"]) for w in scenario["walls"]]
        self.point = [list(p) for p in self.origin]
        self.index, self.start, self.done, self.states = 0, 0, [], []
        self.force, self.points = [[0.0, 0.0, 0.0] for _ in walls], ()
        self.begin()

    def stress(self, k):
        """Normal stress on wall k from the force of the last step: -(F . n) / area, compressive positive."""
        g = self.geom[k]
        return -self.force[k][g["axis"]] * g["sign"] / g["area"]

    def position(self, k):
        """Wall k's offset along its normal from the scenario's plane (positive: into the particles)."""
        g = self.geom[k]
        return (self.point[k][g["axis"]] - self.origin[k][g["axis"]]) * g["sign"]

    def mean_speed(self, vel):
        """sqrt(2 KE / M) over the particles."""
        ke2 = sum(m * (v[0] ** 2 + v[1] ** 2 + v[2] ** 2) for m, v in zip(self.masses, vel))
        return math.sqrt(ke2 / sum(self.masses))

    def record(self, step):
        """One wall row per wall at step n: its position and the particles' force on it over n -> n+1."""
        for k, f in enumerate(self.force):
            self.wfile.write(f"{step},{self.index},{k},{num(self.position(k))}," + ",".join(num(c) for c in f) + "\n")

    def end_stage(self, step, local, stage, how, state):
        """Keep the stage's end state (x(n), v(n), w(n), wall displacements and stresses) and move on."""
        if local % stage["record_every"]:  # the end is always recorded
            self.record(step)
        pos, vel, ang = state
        walls = [{"displacement": [p - o for p, o in zip(self.point[k], self.origin[k])], "stress": self.stress(k)}
                 for k in range(len(self.walls))]
        self.states.append({"stage": stage["name"], "step": step, "position": [list(x) for x in pos],
                            "velocity": [list(v) for v in vel], "angular_velocity": [list(w) for w in ang],
                            "walls": walls})
        if stage.get("contacts"):
            self.states[-1]["contacts"] = self.contacts()
        self.done.append({"name": stage["name"], "kind": stage["kind"], "start_step": self.start,
                          "end_step": step, "ended_by": how})
        self.index += 1
        self.start = step

    def contacts(self):
        """The active contact points of n -> n+1 as [i, j, |Fn|, |Ft|] (j = -1 - wall index): Bullet's
        normalForce and the two lateral friction forces (impulses / dt along orthogonal directions),
        |Ft| = sqrt(f1^2 + f2^2); a point with no normal impulse is no contact."""
        index = {b: i for i, b in enumerate(self.particle_ids)}
        index.update({b: -1 - k for k, b in enumerate(self.walls)})
        rows = []
        for pt in self.points:
            a, b = index.get(pt[1]), index.get(pt[2])
            if a is None or b is None or pt[9] <= 0.0:
                continue
            if a < 0:
                a, b = b, a
            rows.append([a, b, abs(pt[9]), math.hypot(pt[10], pt[12])])
        return rows

    def drag(self, scene_gamma):
        """The drag coefficient of the step about to be taken (None: no drag): the current stage's own
        (settings "drag", stage.drag; 0.0: none), else the scene's."""
        stage = self.stages[self.index]
        if "drag" not in stage:
            return scene_gamma
        return stage["drag"] or None

    def begin(self):
        """Start the current stage: where its walls start, which it controls."""
        stage = self.stages[self.index]
        self.start_point = [list(p) for p in self.point]
        self.active = [c for c in stage["walls"] if "servo" in c or "motion" in c]

    def control(self, local):
        """Every controlled wall's plane for step n+1 (local: the stage step of n)."""
        for c in self.active:
            k, g = c["wall"], self.geom[c["wall"]]
            if "servo" in c:
                v = stage_rules.servo_velocity(c["servo"], self.stress(k))
                self.point[k][g["axis"]] += g["sign"] * v * self.dt
            else:
                d = stage_rules.motion_offset(c["motion"], (local + 1) * self.dt)
                self.point[k][g["axis"]] = self.start_point[k][g["axis"]] + g["sign"] * d
            pb.resetBasePositionAndOrientation(self.walls[k], self.point[k], (0.0, 0.0, 0.0, 1.0),
                                               physicsClientId=self.cid)

    def __call__(self, step, wall_force, state, points=()):
        """Act at step n with the wall forces (and contact points) of n -> n+1; returns False once the
        last stage has ended."""
        self.force, self.points = wall_force, points
        stage = self.stages[self.index]
        local = step - self.start
        if local % stage["record_every"] == 0:
            self.record(step)
        how = stage_rules.stage_end(local, stage, lambda: stage_rules.until_holds(
            stage, self.stress, lambda: self.mean_speed(state[1])))
        if how is not None:
            self.end_stage(step, local, stage, how, state)
            if self.index == len(self.stages):
                return False
            local = 0
            self.begin()
            self.record(step)  # the new stage starts where the last ended
        self.control(local)
        return True


class Scene:
    """The built scene: client, bodies, and what the force bookkeeping needs."""

    def __init__(self, scenario, settings):
        self.cid = connect(settings, scenario)
        self.walls = create_walls(self.cid, scenario, settings)
        self.ids, self.inertia = create_particles(self.cid, scenario, settings)
        self.masses = [settings["particle_kinds"][k]["mass"] for k in settings["particle_kind"]]
        self.gravity = scenario["gravity"]["acceleration"] if scenario.get("gravity") else [0.0, 0.0, 0.0]
        self.gamma = scenario["drag"]["coefficient"] if scenario.get("drag") else None
        self.scene_gamma = self.gamma
        self.dt = settings["dt"]

    def step(self, s, x, v):
        """Drag for this step, one Bullet step; returns the drag applied and the step's contact points."""
        drag = apply_drag(self.cid, self.ids, self.gamma, v, x) if self.gamma is not None else None
        pb.stepSimulation(physicsClientId=self.cid)
        points = pb.getContactPoints(physicsClientId=self.cid) or ()
        check_single_points(points, s)
        return drag, points

    def forces(self, points, drag, w_before):
        return step_forces(self.cid, points, self.ids, self.walls, self.masses, self.inertia, self.gravity, drag,
                           w_before, self.dt)

    def wall_forces(self, points):
        """Force of the particles on each wall over the last step (contact impulses / dt)."""
        slot = {b: j for j, b in enumerate(self.walls)}
        return contact_forces(points, slot, len(self.walls))


def run_fixed(sc, rec, n_steps, watchdog):
    """A run of n_steps with fixed walls; returns (status, engine steps)."""
    engine_steps = 0
    for s in range(n_steps + 1):
        due_state, due_forces = bool(rec.due(s, "state")), bool(rec.due(s, "forces"))
        watchdog.check(s, lambda: read_state(sc.cid, sc.ids)[0])
        x = v = w = None
        if due_state or sc.gamma is not None or s == n_steps or rec.layers_due(s):
            x, v, w = read_state(sc.cid, sc.ids)
            if not finite(x, v, w):
                return f"blew up: non-finite state at step {s}", engine_steps
            rec.write_layers(s, x)
        if s == n_steps and not due_forces:
            if due_state:
                rec.write(s, {"position": x, "velocity": v, "angular_velocity": w})
            break
        drag, points = sc.step(s, x, v)
        engine_steps += 1
        if due_state:
            values = {"position": x, "velocity": v, "angular_velocity": w}
            if due_forces:
                f, t, wf = sc.forces(points, drag, w)
                values.update(force=f, torque=t, wall_force=wf)
            rec.write(s, values)
    return "ok", engine_steps


class BreakingThreshold:
    """contactBreakingThreshold kept above the beads' surface speeds as a protocol runs.

    Target ``max(floor, per_speed * max(stage wall speed, max |v| + |w| r))`` (the adapter's
    mapping); raised at once, lowered only when it has halved (a manifold keeps the value it was
    created with, so a lower one matters only for contacts made later, and the setting is a call).
    """

    def __init__(self, cid, settings):
        self.cid, self.entry = cid, settings["breaking_threshold"]
        self.radius = [settings["particle_kinds"][k]["radius"] for k in settings["particle_kind"]]
        self.value = settings["engine_parameters"]["contactBreakingThreshold"]

    def update(self, stage, v, w):
        e = self.entry
        speed = max(math.sqrt(sum(c * c for c in vi)) + math.sqrt(sum(c * c for c in wi)) * r
                    for vi, wi, r in zip(v, w, self.radius))
        target = max(e["floor"], e["per_speed"] * max(e["stage_speed"][stage], speed))
        if target > self.value or target < 0.5 * self.value:
            self.value = target
            pb.setPhysicsEngineParameter(contactBreakingThreshold=target, physicsClientId=self.cid)


def run_staged(sc, rec, protocol, max_steps, threshold, watchdog):
    """The staged protocol (module docstring); returns (status, engine steps, steps run)."""
    for s in range(max_steps + 1):
        x, v, w = read_state(sc.cid, sc.ids)
        if not finite(x, v, w):
            return f"blew up: non-finite state at step {s}", s, s
        watchdog.check(s, lambda: x)
        threshold.update(protocol.index, v, w)
        rec.write_layers(s, x)
        sc.gamma = protocol.drag(sc.scene_gamma)
        drag, points = sc.step(s, x, v)
        if rec.due(s, "state"):
            values = {"position": x, "velocity": v, "angular_velocity": w}
            if rec.due(s, "forces"):
                f, t, _ = sc.forces(points, drag, w)
                values.update(force=f, torque=t)
            rec.write(s, values)
        if not protocol(s, sc.wall_forces(points), (x, v, w), points):
            return "ok", s + 1, s
    return f"the protocol did not end within {max_steps} steps", max_steps + 1, max_steps


def run(scenario, settings):
    """Build the scene, step it, record the probes; returns the done.json record."""
    sc = Scene(scenario, settings)
    rec, t0, c0, info = Recorder(settings, sc.dt), time.perf_counter(), time.process_time(), {}
    watchdog = stage_rules.Watchdog(scenario)
    try:
        if "stages" in settings:
            with open(settings["stage_output"]["walls"], "w") as wfile:
                wfile.write("step,stage,wall,position,fx,fy,fz\n")
                protocol = Protocol(sc.cid, scenario, settings, sc.walls, sc.masses, wfile, sc.ids)
                threshold = BreakingThreshold(sc.cid, settings)
                status, engine_steps, steps = run_staged(sc, rec, protocol, settings["n_steps"], threshold, watchdog)
            write_json(settings["stage_output"]["stages"], {"stages": protocol.done, "states": protocol.states})
            info = {"stages": protocol.done, "steps": steps}
        else:
            status, engine_steps = run_fixed(sc, rec, settings["n_steps"], watchdog)
    except stage_rules.Stopped as stop:  # a blow-up or an overrun budget: said in done.json
        status, engine_steps, info = stop.status, stop.step, {"step": stop.step}
    finally:
        rec.close()
    wall_time, info["cpu_time"] = time.perf_counter() - t0, time.process_time() - c0
    if rec.layers is not None:
        info["layer_cpu_time"] = rec.layers.seconds
    params = pb.getPhysicsEngineParameters(physicsClientId=sc.cid)
    pb.disconnect(physicsClientId=sc.cid)
    return {"status": status, "scene_steps": settings["n_steps"], "engine_steps": engine_steps,
            "wall_time": wall_time, "pybullet_api_version": pb.getAPIVersion(),
            "pybullet_version": pybullet_version(), "engine_parameters_read_back": params, **info}


def write_json(name, info):
    """Write a JSON file atomically (readers take its presence as the sign it is complete)."""
    tmp = name + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(info, fh, indent=1, sort_keys=True)
    os.replace(tmp, name)


def pybullet_version():
    try:
        from importlib.metadata import version
        return version("pybullet")
    except Exception:  # noqa: BLE001 - a metadata-less build still runs
        return "unknown"


def main(argv):
    if len(argv) != 3:
        sys.stderr.write("usage: pybullet_runner.py scenario.json settings.json\n")
        return 2
    scenario, settings = load(argv[1]), load(argv[2])
    if len(settings["particle_kind"]) != len(scenario["particles"]) or \
            len(settings["walls"]) != len(scenario.get("walls", [])):
        sys.stderr.write("settings.json does not match scenario.json (particle or wall count)\n")
        return 2
    done = run(scenario, settings)
    write_json(settings["done_file"], done)
    if done["status"] != "ok":
        sys.stderr.write(done["status"] + "\n")
        return stage_rules.EXIT_STALLED if done["status"].startswith("stalled") else EXIT_BLEW_UP
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
