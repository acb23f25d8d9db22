"""demxval's fixed Kratos DEMApplication driver: runs one scene from the job's data files (never code).

Run by the Kratos adapter as ``python kratos_driver.py scenario.json settings.json`` under the
interpreter of Kratos' own virtual environment. Nothing here needs demxval: the file is copied
into the job folder as it is, with ``stage_rules.py`` (the staged-protocol contract and the watchdog)
beside it.

The adapter wrote the engine's own inputs beside it: the model part ``demxvalDEM.mdpa`` (one
``SphericParticle3D`` per scenario particle, node id = index + 1), ``demxvalDEM_FEM_boundary.mdpa``
(each plane as one rigid ``RigidFace3D3N`` triangle), ``MaterialsDEM.json`` and
``ProjectParametersDEM.json`` (a periodic scene's box there); settings.json holds what Kratos cannot read
from them (the start velocities, the mapped ``DAMPING_GAMMA`` written over the one Kratos fits from its
restitution input, the drag coefficient, what to record, a protocol's stages and walls, the layer cells).

Stepping: Kratos' sphere strategy computes the forces F(x_n) from the positions of the last step,
then updates v and x (Symplectic Euler: a leapfrog). So after step n+1 the force variables hold
F(n) of the positions x(n) recorded after step n: rows of step n are written after step n+1
(positions, stored velocities ``*_half`` = v(n - 1/2), forces and moments F(n), T(n)), and the run
takes one step more than the scene's to get the forces of its last row. A protocol (settings' ``stages``)
is stepped by :class:`Protocol` with the shared contract (stage_rules): after the step that computed F(n)
it records the walls, ends a stage, and places every wall's face for step n+1 (:class:`WallMover`); a stage
with ``contacts`` adds the contact table of its end (:func:`contact_rows`) to its end state.
Every float is written with repr() (17 significant digits). Any failure raises: the traceback goes to
stderr, exit code 1. A blow-up is caught after every step (:class:`StepGuard`: a bead that moved more than the
smallest radius, or a non-finite velocity) before Kratos' search meets it (a bead several periods outside the
periodic box crashes the search with SIGSEGV); it and the shared watchdog end the run with "blew up: ..." and
the step in the done file (exit code stage_rules.EXIT_BLEW_UP), which the adapter reports as the run's event.
"""

import json
import math
import os
import sys
import time

import stage_rules  # beside this file in the job folder

SETTINGS_FORMAT = "demxval-kratos-settings/1"
PARTICLE_HEADER = "step,id,x,y,z,vx_half,vy_half,vz_half,wx_half,wy_half,wz_half,fx,fy,fz,tx,ty,tz"
WALL_HEADER = "step,wall,fx,fy,fz"
STAGED_WALL_HEADER = "step,stage,wall,position,fx,fy,fz"


def forbid_network():
    """Make any Python-level network socket (or bind) in this process raise."""
    import socket

    def hook(event, args):
        if event == "socket.__new__" and args[1] != socket.AF_UNIX:
            raise PermissionError(f"demxval's Kratos driver opens no network socket (family {args[1]})")
        if event == "socket.bind":
            raise PermissionError("demxval's Kratos driver binds no socket")

    sys.addaudithook(hook)


plain_name = stage_rules.plain_name


def load_inputs(argv):
    """(scenario, settings) from the command line (stage_rules.load_inputs, this runner's settings format)."""
    return stage_rules.load_inputs(argv, SETTINGS_FORMAT)


def make_stage(KM, settings):
    """The analysis stage of ProjectParametersDEM.json, stepped by this driver."""
    from KratosMultiphysics.analysis_stage import AnalysisStage
    from KratosMultiphysics.DEMApplication.DEM_analysis_stage import DEMAnalysisStage

    class Stage(DEMAnalysisStage):
        def InitializeSolutionStep(self):
            # the DEM stage's own version scans the parameters' keys for bounding-box, inlet and 2D
            # options twice per step (1.2 ms of the 1.3 ms of a pair step); none applies here
            AnalysisStage.InitializeSolutionStep(self)

    with open(plain_name(settings["project_parameters"])) as f:
        params = KM.Parameters(f.read())
    return Stage(KM.Model(), params)


def set_damping(DEM, stage, gamma):
    """Write the mapped DAMPING_GAMMA over Kratos' fit on every contact (sub)property (None: keep)."""
    if gamma is None:
        return 0
    n = 0
    for props in stage.spheres_model_part.Properties:
        for sub in props.GetSubProperties():
            sub[DEM.DAMPING_GAMMA] = float(gamma)
            n += 1
    for props in stage.rigid_face_model_part.Properties:
        for sub in props.GetSubProperties():
            sub[DEM.DAMPING_GAMMA] = float(gamma)
            n += 1
    if n == 0:
        raise RuntimeError("no contact properties found to set DAMPING_GAMMA on")
    return n


def set_start(KM, nodes, settings):
    """Velocities v(-1/2) and angular velocities of settings onto the nodes, in scenario order."""
    for node, v, w in zip(nodes, settings["velocities"], settings["angular_velocities"]):
        node.SetSolutionStepValue(KM.VELOCITY, v_array(KM, v))
        node.SetSolutionStepValue(KM.ANGULAR_VELOCITY, v_array(KM, w))


def v_array(KM, v):
    a = KM.Array3()
    a[0], a[1], a[2] = float(v[0]), float(v[1]), float(v[2])
    return a


class Recorder:
    """Particle rows (and wall rows) of the recorded steps, written one step late (see the module)."""

    def __init__(self, KM, DEM, nodes, walls, settings):
        self.KM, self.DEM, self.nodes, self.walls = KM, DEM, nodes, walls
        self.every = settings["record"]["particles"]
        self.wall_every = settings["record"].get("walls", [])
        out = settings["output"]
        self.pfile = open(plain_name(out["particles"]), "w")
        self.pfile.write(PARTICLE_HEADER + "\n")
        self.wfile = None
        if "walls" in out and "stages" not in settings:  # a protocol writes its own wall records
            self.wfile = open(plain_name(out["walls"]), "w")
            self.wfile.write(WALL_HEADER + "\n")
        self.pending = None
        self.rows = 0

    def wanted(self, step):
        return any(step % e == 0 for e in self.every), any(step % e == 0 for e in self.wall_every)

    def before(self, step):
        """Keep the state of ``step`` (x(n), v(n - 1/2), w(n - 1/2)) if it is recorded."""
        parts, walls = self.wanted(step)
        if not (parts or walls):
            self.pending = None
            return
        KM = self.KM
        state = [(n.X, n.Y, n.Z, *n.GetSolutionStepValue(KM.VELOCITY), *n.GetSolutionStepValue(KM.ANGULAR_VELOCITY))
                 for n in self.nodes] if parts else None
        self.pending = (step, state, walls)

    def shift_start(self, i, dv, dw):
        """Row 0's kept velocities of particle i moved to the leapfrog start v(-1/2) (:func:`leapfrog_start`)."""
        if self.pending is None or self.pending[1] is None or self.pending[0] != 0:
            return
        s = self.pending[1][i]
        self.pending[1][i] = (*s[:3], *(s[3 + k] - dv[k] for k in range(3)), *(s[6 + k] - dw[k] for k in range(3)))

    def after(self):
        """Write the kept step with the forces now held: F(n), T(n) of its positions."""
        if self.pending is None:
            return
        step, state, walls = self.pending
        KM, DEM = self.KM, self.DEM
        if state is not None:
            lines = []
            for i, (node, s) in enumerate(zip(self.nodes, state)):
                f = node.GetSolutionStepValue(KM.TOTAL_FORCES)
                t = node.GetSolutionStepValue(DEM.PARTICLE_MOMENT)
                vals = (*s, f[0], f[1], f[2], t[0], t[1], t[2])
                lines.append(f"{step},{i}," + ",".join(repr(float(v)) for v in vals))
            self.pfile.write("\n".join(lines) + "\n")
            self.rows += len(lines)
        if walls and self.wfile is not None:
            for k, wall_nodes in enumerate(self.walls):
                total = [0.0, 0.0, 0.0]
                for node in wall_nodes:
                    f = node.GetSolutionStepValue(DEM.CONTACT_FORCES)
                    total = [total[j] + f[j] for j in range(3)]
                self.wfile.write(f"{step},{k}," + ",".join(repr(float(v)) for v in total) + "\n")
        self.pending = None

    def positions(self):
        return [(n.X, n.Y, n.Z) for n in self.nodes]

    def close(self):
        self.pfile.close()
        if self.wfile:
            self.wfile.close()


def write_json(name, info):
    """Write a JSON file atomically (the done file is the reader's sign that the run completed)."""
    tmp = plain_name(name) + ".part"
    with open(tmp, "w") as f:
        json.dump(info, f, indent=1, sort_keys=True)
    os.replace(tmp, name)


def step_once(stage):
    """One Kratos time step (the analysis stage's loop body, without its output)."""
    stage.time = stage._AdvanceTime()
    stage.InitializeSolutionStep()
    stage._GetSolver().SolveSolutionStep()
    stage.FinalizeSolutionStep()


class Drag:
    """Global viscous drag F = -gamma v: EXTERNAL_APPLIED_FORCE (Kratos adds it to TOTAL_FORCES) set before each
    step from the stored velocity, v(n - 1/2) when the step computes F(n): the velocity LIGGGHTS' fix viscous sees;
    F(0) from v(0) itself (the scene's velocities), as velocity Verlet computes it at set-up. From step 1 on the
    whole model part at once (VariableUtils: one C++ pass, ~20 us for 200 beads against ~5 ms node by node)."""

    def __init__(self, KM, nodes, gamma, v0, model_part):
        self.KM, self.nodes, self.gamma, self.v0 = KM, nodes, float(gamma), v0
        self.all, self.utils = model_part.Nodes, KM.VariableUtils()
        if [n.Id for n in self.all] != [n.Id for n in nodes]:
            raise RuntimeError("the spheres' model part holds other nodes than the scene's particles, in another order")
        self.zero = False  # the forces were last set with gamma = 0 (a stage without drag): nothing to do

    def __call__(self, step):
        KM, g = self.KM, self.gamma
        if g == 0.0 and self.zero:
            return
        self.zero = g == 0.0
        if step == 0:
            for i, node in enumerate(self.nodes):
                v = self.v0[i]
                node.SetSolutionStepValue(KM.EXTERNAL_APPLIED_FORCE, v_array(KM, (-g * v[0], -g * v[1], -g * v[2])))
            return
        v = self.utils.GetSolutionStepValuesVector(self.all, KM.VELOCITY, 0, 3)
        self.utils.SetSolutionStepValuesVector(self.all, KM.EXTERNAL_APPLIED_FORCE, v * (-g), 0)


def run(stage, recorder, n_steps, watchdog, drag=None):
    """Steps 1..n+1; the state of step n is written after step n+1. Returns the steps recorded."""
    for step in range(n_steps + 1):
        recorder.before(step)
        if drag is not None:
            drag(step)
        step_once(stage)
        recorder.after()
        watchdog.check(step, recorder.positions)
    return n_steps


# ----------------------------------------------------------------------------- blow-up detection
#: the farthest a bead may move in one step, in radii of the smallest bead, before the driver calls the run blown
#: up. Beyond it a bead enters any contact it meets by more than the harness's blow-up overlap (health_overlap,
#: half the smaller radius) within one step; and a bead that moves farther than a period in one step is more than
#: Kratos' periodic box can take (it moves a bead that left the box back by one period: a bead still outside then
#: crashes its search, SIGSEGV; a period is at least a diameter). Healthy runs stay far below: the library's
#: scenes start at up to 7e-3 radii per step (oedo-smoke-113kpa's approach wall); the packing-stiffness probe at
#: dt = 2 T_R (6.4e-7 s) went from 0.35 to 1.4 then 23 radii per step at steps 6-8, and Kratos crashed in step 14.
STEP_LIMIT = 1.0


class StepGuard:
    """Stops a run (stage_rules.Stopped, "blew up: ...") after the Kratos step in which some bead moved more than
    STEP_LIMIT smallest radii, or got a non-finite velocity: before the next step's search meets it.

    A symplectic Euler step moves a bead by v(n + 1/2) dt, the VELOCITY Kratos holds after it: one C++ pass reads
    them all (VariableUtils, ~5 us for 200 beads), and their 2-norm over all beads bounds every bead's speed, so
    only a norm above the limit (or NaN) is looked at bead by bead. ``check(step, positions)`` also runs the shared
    stage_rules.Watchdog (domain, wall-clock budget) from step 1 on, when due.
    """

    def __init__(self, KM, model_part, nodes, dt, radius, watchdog):
        self.KM, self.all, self.utils, self.watchdog = KM, model_part.Nodes, KM.VariableUtils(), watchdog
        if [n.Id for n in self.all] != [n.Id for n in nodes]:
            raise RuntimeError("the spheres' model part holds other nodes than the scene's particles, in another order")
        self.dt, self.radius = float(dt), float(radius)
        self.speed = STEP_LIMIT * self.radius / self.dt

    def check(self, step, positions):
        """After the step that made x(step + 1): raise stage_rules.Stopped if a bead ran away in it."""
        v = self.utils.GetSolutionStepValuesVector(self.all, self.KM.VELOCITY, 0, 3)
        if not v.norm_2() <= self.speed:  # also NaN
            self.look(step, v)
        if step:
            self.watchdog.check(step, positions)

    def look(self, step, v):
        """Find the fastest bead (a non-finite one first); raise Stopped if it moved beyond the limit."""
        worst, at = -1.0, None
        for i in range(len(v) // 3):
            s = math.sqrt(v[3 * i] ** 2 + v[3 * i + 1] ** 2 + v[3 * i + 2] ** 2)
            if not math.isfinite(s):
                raise stage_rules.Stopped(f"blew up: non-finite velocity of particle {i} at step {step} "
                                          f"(checked every step)", step)
            if s > worst:
                worst, at = s, i
        if worst > self.speed:
            d = worst * self.dt
            raise stage_rules.Stopped(
                f"blew up: particle {at} moved {d:.3g} m ({d / self.radius:.3g} smallest radii) in step {step} at "
                f"{worst:.3g} m/s, beyond the driver's limit of {STEP_LIMIT:g} smallest radius per step "
                f"({self.radius:g} m; checked every step)", step)


# ----------------------------------------------------------------------------- staged protocol
class WallMover:
    """The rigid faces of every wall, placed by this driver before each step (Kratos' own mesh motion,
    the solver's Predict, is never called, so the faces stay where they are put).

    A wall is its point p (the scenario's point, moved): its nodes sit at their model-part coordinates
    shifted in the plane by p - p0 and at p[axis] along the normal (so a wall's coordinate along its
    axis is p[axis] exactly). Each placement sets the nodes' coordinates, DISPLACEMENT (from the initial
    coordinates), DELTA_DISPLACEMENT and VELOCITY = DELTA_DISPLACEMENT / dt: the secant velocity of the
    step just made, the wall's v(n - 1/2) when the forces F(n) are computed (as YADE's wall bodies).
    """

    def __init__(self, KM, DEM, wall_nodes, specs, dt):
        self.KM, self.DEM, self.nodes, self.specs, self.dt = KM, DEM, wall_nodes, specs, dt
        self.base = [[(n.X, n.Y, n.Z) for n in nodes] for nodes in wall_nodes]
        self.origin = [list(s["point"]) for s in specs]
        self.point = [list(s["point"]) for s in specs]

    def force(self, k):
        """The particles' total contact force on wall k (summed over its face nodes)."""
        total = [0.0, 0.0, 0.0]
        for node in self.nodes[k]:
            f = node.GetSolutionStepValue(self.DEM.CONTACT_FORCES)
            total = [total[j] + f[j] for j in range(3)]
        return total

    def stress(self, k):
        """Normal stress on wall k: -(F . n) / area, compressive positive."""
        s = self.specs[k]
        return -self.force(k)[s["axis"]] * s["sign"] / s["area"]

    def displacement(self, k):
        """Wall k's displacement vector from the scenario's position."""
        return [self.point[k][i] - self.origin[k][i] for i in range(3)]

    def position(self, k):
        """Wall k's displacement along its normal, positive into the particles."""
        s = self.specs[k]
        return self.displacement(k)[s["axis"]] * s["sign"]

    def place(self, k, point):
        """Put wall k at ``point`` for the next step (its nodes, their displacement and velocity)."""
        KM, DEM, axis, dt = self.KM, self.DEM, self.specs[k]["axis"], self.dt
        for node, base in zip(self.nodes[k], self.base[k]):
            new = [base[i] + (point[i] - self.origin[k][i]) for i in range(3)]
            new[axis] = point[axis]
            old = (node.X, node.Y, node.Z)
            delta = [new[i] - old[i] for i in range(3)]
            node.X, node.Y, node.Z = new
            node.SetSolutionStepValue(KM.DISPLACEMENT, v_array(KM, [new[i] - b for i, b in
                                                                     enumerate((node.X0, node.Y0, node.Z0))]))
            node.SetSolutionStepValue(DEM.DELTA_DISPLACEMENT, v_array(KM, delta))
            node.SetSolutionStepValue(KM.VELOCITY, v_array(KM, [d / dt for d in delta]))
        self.point[k] = list(point)


class Snapshots:
    """The state (x(n), v(n - 1/2), w(n - 1/2)) of the steps someone needs (a stage end, a layer sample),
    kept before the step that computes F(n) moves the particles on."""

    def __init__(self, KM, nodes):
        self.KM, self.nodes, self.step, self.state = KM, nodes, None, None

    def take(self, step):
        KM = self.KM
        self.step = step
        self.state = [(n.X, n.Y, n.Z, *n.GetSolutionStepValue(KM.VELOCITY), *n.GetSolutionStepValue(KM.ANGULAR_VELOCITY))
                      for n in self.nodes]

    def position(self, i):
        return self.state[i]


# ----------------------------------------------------------------------------- contact table
#: the serializer's file (FileSerializer adds ".rest"), written in the job folder and removed once read
CONTACT_DUMP = "kratos_contacts_trace"
#: the tags after the "E" that opens an element in the trace: its four base classes, then its Id
SPHERE_HEAD = ['"BaseClass"'] * 4 + ['"Id"']


def read_neighbour_forces(path):
    """{(id, neighbour id): elastic force on id} from a trace-mode dump of the spheres' model part.

    Kratos 10.4.4 keeps each contact's force only inside the sphere element (the elastic force per
    neighbour, in the order of its NEIGHBOUR_IDS); no Python binding reaches it, but the serializer's
    trace mode writes both, tagged, as text (6 significant digits: the stream's default precision).
    A sphere's members are written in one order, and a neighbour met for the first time is written
    inside the element that points to it, so a stack follows whose members a tag belongs to: an
    element starts with "E", its four base classes and its "Id", after its class name (in the model
    part's list) or after its address (a neighbour, whose class the pointer's type gives: no name; a
    rigid face starts alike after the name RigidFace3D, and is skipped), and ends with its last member,
    mClusterId.
    """
    with open(path) as f:
        tok = f.read().split("\n")
    out, stack, k = {}, [], 0

    def vector(k, width):
        # "size" n, then per entry: "E" and its value, or "E" and `width` ("E", value) for an array_1d
        if tok[k] != '"size"':
            raise RuntimeError(f"{path}: expected a vector size at token {k}, found {tok[k]!r}")
        n, k, rows = int(tok[k + 1]), k + 2, []
        for _ in range(n):
            if width == 0:
                rows.append(int(tok[k + 1]))
                k += 2
            else:
                rows.append([float(tok[k + 2 + 2 * c]) for c in range(width)])
                k += 1 + 2 * width
        return rows, k

    while k < len(tok):
        t = tok[k]
        if t == '"E"' and tok[k + 1:k + 6] == SPHERE_HEAD and (tok[k - 1] == '"SphericParticle3D"'
                                                              or tok[k - 1].startswith("0x")):
            stack.append({"id": int(tok[k + 6])})
            k += 7
            continue
        elif stack and t == '"NEIGHBOUR_IDS"' and "ids" not in stack[-1]:
            stack[-1]["ids"], k = vector(k + 2, 0)  # after its "Data" tag
            continue
        elif stack and t == '"mNeighbourElasticContactForces"':
            stack[-1]["forces"], k = vector(k + 1, 3)
            continue
        elif stack and t == '"mClusterId"':
            e = stack.pop()
            ids, forces = e.get("ids", []), e.get("forces", [])
            if len(ids) != len(forces):
                raise RuntimeError(f"{path}: sphere {e['id']} lists {len(ids)} neighbours and {len(forces)} forces")
            out.update({(e["id"], j): f for j, f in zip(ids, forces) if j != -1})
        k += 1
    if stack:
        raise RuntimeError(f"{path}: {len(stack)} sphere element(s) not closed")
    return out


def exact_forces(path, forces):
    """The forces read at 6 digits (:func:`read_neighbour_forces`), each replaced by the three doubles of a
    binary dump of the same model part (``path``: untagged, in the same order) that print as it does.

    The binary stream holds every double as its 8 bytes, at offsets no tag tells: each force's doubles are
    found by value (per byte shift, the stream's doubles sorted; the first component that is not 0 looked up
    within its printed digits, the triple then checked digit for digit), the first match after the previous
    force's. A value printed as 0 is 0 exactly; another double that prints alike (the particle's own
    ELASTIC_FORCES when it has one contact: the same doubles) differs from the force by less than its digits.
    """
    import numpy as np

    buf = open(path, "rb").read()
    views = []
    with np.errstate(invalid="ignore"):
        for shift in range(8):
            a = np.frombuffer(buf, "<f8", count=(len(buf) - shift) // 8, offset=shift)
            key = np.where(np.isfinite(a), a, np.inf)
            order = np.argsort(key, kind="stable")
            views.append((shift, a, order, key[order]))
    out, last = {}, -1
    for pair, v in forces.items():
        nonzero = [c for c in range(3) if v[c] != 0.0]
        if not nonzero:
            out[pair] = v
            continue
        c0 = nonzero[0]
        lo, hi = sorted((v[c0] * (1 - 1e-5), v[c0] * (1 + 1e-5)))
        hits = []
        for shift, a, order, values in views:
            for p in order[np.searchsorted(values, lo):np.searchsorted(values, hi, side="right")]:
                q = int(p) - c0
                if 0 <= q and q + 3 <= len(a) and all(float(f"{a[q + c]:.6g}") == v[c] for c in range(3)):
                    hits.append((shift + 8 * q, [float(a[q + c]) for c in range(3)]))
        hits.sort()
        after = [h for h in hits if h[0] > last] or hits
        if not after:
            raise RuntimeError(f"{path}: no doubles print as the force {v} of contact {pair}")
        last, out[pair] = after[0]
    return out


def contact_rows(KM, DEM, stage, nodes, state, scenario, walls):
    """The contact table at the end of the step that computed F(n): rows [i, j, |Fn|, |Ft|] (j = -1 - wall index).

    Pair contacts: each overlapping pair's elastic force from Kratos' own per-neighbour store
    (:func:`read_neighbour_forces` for which neighbour, :func:`exact_forces` for its doubles; the dashpot part
    is not stored there), split along the branch vector of
    the positions x(n) the force was computed at (``state``; the nearest image on periodic axes). Wall
    contacts: each particle's RIGID_ELEMENT_FORCE (the total force it puts on the rigid faces in that step,
    in full precision), split along the normal of the one wall it touches (``walls``: the WallMover, its
    points those of that step); a particle touching two walls at once is refused: its force is one sum.
    """
    paths = []
    for suffix, trace in (("", KM.SerializerTraceType.SERIALIZER_TRACE_ALL),
                          ("_binary", KM.SerializerTraceType.SERIALIZER_NO_TRACE)):
        ser = KM.FileSerializer(CONTACT_DUMP + suffix, trace)
        ser.Save("spheres", stage.spheres_model_part)
        del ser  # closes the file
        paths.append(CONTACT_DUMP + suffix + ".rest")
    try:
        forces = exact_forces(paths[1], read_neighbour_forces(paths[0]))
    finally:
        for path in paths:
            os.remove(path)
    check_pair_sums(DEM, nodes, forces)
    dom, parts = scenario["domain"], scenario["particles"]
    length = [dom["hi"][a] - dom["lo"][a] for a in range(3)]
    rows = []
    for (a, b), f in sorted(forces.items()):
        i, j = a - 1, b - 1
        if i >= j:
            continue  # each pair once, from its lower index (the other holds minus the same force)
        d = [state[j][c] - state[i][c] for c in range(3)]
        for c in range(3):
            if dom["periodic"][c]:
                d[c] -= length[c] * round(d[c] / length[c])
        dist = math.sqrt(sum(x * x for x in d))
        if dist >= parts[i]["radius"] + parts[j]["radius"]:
            continue  # a neighbour of the search, not touching
        rows.append(split_force(i, j, f, [x / dist for x in d]))
    for i, node in enumerate(nodes):
        g = node.GetSolutionStepValue(DEM.RIGID_ELEMENT_FORCE)
        if g[0] == 0.0 and g[1] == 0.0 and g[2] == 0.0:
            continue
        touching = [k for k, s in enumerate(walls.specs)
                    if s["sign"] * (state[i][s["axis"]] - walls.point[k][s["axis"]]) < parts[i]["radius"]]
        if len(touching) != 1:
            raise RuntimeError(f"particle {i} pushes on the walls with {list(g)} N but touches {len(touching)} of them "
                               "at a stage end with contacts = true: Kratos gives one sum per particle")
        k = touching[0]
        normal = [0.0, 0.0, 0.0]
        normal[walls.specs[k]["axis"]] = float(walls.specs[k]["sign"])
        rows.append(split_force(i, -1 - k, [-g[0], -g[1], -g[2]], normal))
    return rows


#: a sum of per-neighbour forces read at 6 significant digits (each off by at most 5e-6 of itself) against the
#: full-precision sum Kratos keeps per particle: a misread trace is off by whole forces, rounding by less than this
TRACE_SUM = 1e-5


def check_pair_sums(DEM, nodes, forces):
    """Each particle off the walls: its neighbours' elastic forces, as read, sum to its ELASTIC_FORCES (the
    sum Kratos keeps in full precision) within the trace's rounding; RuntimeError if not (a misread trace)."""
    total = {}
    for (a, _), f in forces.items():
        t = total.setdefault(a, [0.0, 0.0, 0.0, 0.0])
        for c in range(3):
            t[c] += f[c]
        t[3] += math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
    for i, node in enumerate(nodes):
        if any(node.GetSolutionStepValue(DEM.RIGID_ELEMENT_FORCE)):
            continue  # its elastic sum holds the walls' too, which the trace part read here leaves out
        t = total.get(i + 1, [0.0, 0.0, 0.0, 0.0])
        e = node.GetSolutionStepValue(DEM.ELASTIC_FORCES)
        off = math.sqrt(sum((t[c] - e[c]) ** 2 for c in range(3)))
        if off > TRACE_SUM * t[3] + 1e-300:
            raise RuntimeError(f"particle {i}: its contacts read from the serializer's trace sum to {t[:3]} N, Kratos' "
                               f"ELASTIC_FORCES is {list(e)} N: the trace was misread")


def split_force(i, j, f, n):
    """[i, j, |F . n|, |F - (F . n) n|] for a force F and a unit normal n."""
    fn = f[0] * n[0] + f[1] * n[1] + f[2] * n[2]
    t = [f[c] - fn * n[c] for c in range(3)]
    return [i, j, abs(fn), math.sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2])]


class Protocol:
    """The stages of settings["stages"]: wall control, stage ends, end states (the YADE runner's contract).

    Called after the Kratos step that computed F(n) (the state of step n in a :class:`Snapshots` when a
    stage may end there): records the walls, checks whether the current stage ends at n (its steps run
    out, or its until-conditions hold at a check, stage_rules), keeps the end state, then places every
    wall for step n+1: a servo wall moves ``v dt`` along its normal with v = stage_rules.servo_velocity of
    the stress of F(n); a moving wall goes to its prescribed position (stage_rules.motion_offset) at the
    stage time of step n+1; any other wall stays. ``table`` turns a kept state into the contact table
    (:func:`contact_rows`) for a stage that asks for it.
    """

    def __init__(self, walls, settings, masses, inertias, wfile, drag, snaps, table):
        self.walls, self.stages, self.dt = walls, settings["stages"], settings["dt"]
        self.masses, self.inertias, self.wfile, self.drag, self.snaps = masses, inertias, wfile, drag, snaps
        self.table = table  # the contact table of the kept state (:func:`contact_rows`), for contacts = true
        self.periodic = settings.get("periodic")
        self.index, self.start = 0, 0
        self.done, self.states = [], []
        self.begin(self.stages[0])

    def may_end(self, step):
        """Whether the current stage can end at ``step`` (then its state must be kept before the step)."""
        st, local = self.stages[self.index], step - self.start
        u = st.get("until")
        return local >= st["steps"] or (u is not None and local > 0 and local % u["check_every"] == 0)

    def full_velocities(self, nodes):
        """Full-step v(n), w(n) from the kept v(n - 1/2), w(n - 1/2) and the forces F(n), T(n) now held."""
        KM, DEM, dt = self.walls.KM, self.walls.DEM, self.dt
        vel, ang = [], []
        for i, node in enumerate(nodes):
            s, f, t = self.snaps.state[i], node.GetSolutionStepValue(KM.TOTAL_FORCES), \
                node.GetSolutionStepValue(DEM.PARTICLE_MOMENT)
            vel.append([s[3 + k] + 0.5 * dt * f[k] / self.masses[i] for k in range(3)])
            ang.append([s[6 + k] + 0.5 * dt * t[k] / self.inertias[i] for k in range(3)])
        return vel, ang

    def mean_speed(self, nodes):
        vel, _ = self.full_velocities(nodes)
        ke2 = sum(m * (v[0] ** 2 + v[1] ** 2 + v[2] ** 2) for m, v in zip(self.masses, vel))
        return math.sqrt(ke2 / sum(self.masses))

    def record(self, step, local, stage):
        if local % stage["record_every"] == 0:
            self.write_walls(step)

    def write_walls(self, step):
        for k in range(len(self.walls.specs)):
            f = self.walls.force(k)
            self.wfile.write(f"{step},{self.index},{k},{self.walls.position(k)!r}," +
                             ",".join(repr(float(v)) for v in f) + "\n")

    def end_stage(self, step, local, stage, how, nodes):
        if local % stage["record_every"] != 0:  # the end is always recorded
            self.write_walls(step)
        vel, ang = self.full_velocities(nodes)
        pos = [self.wrap(list(s[:3])) for s in self.snaps.state]
        walls = [{"displacement": self.walls.displacement(k), "stress": self.walls.stress(k)}
                 for k in range(len(self.walls.specs))]
        end = {"stage": stage["name"], "step": step, "position": pos, "velocity": vel, "angular_velocity": ang,
               "walls": walls}
        if stage.get("contacts"):
            end["contacts"] = self.table(self.snaps.state)
        self.states.append(end)
        self.done.append({"name": stage["name"], "kind": stage["kind"], "start_step": self.start,
                          "end_step": step, "ended_by": how})
        self.index += 1
        self.start = step

    def wrap(self, x):
        """x moved by whole periods into [lo, hi) on periodic axes (unchanged when already inside)."""
        if self.periodic is None:
            return x
        c = self.periodic
        return stage_rules.wrap_periodic(x, c["lo"], c["length"], c["axes"])

    def begin(self, stage):
        """Start a stage: its wall controls, its drag; the wall points it starts from."""
        self.start_point = [list(p) for p in self.walls.point]
        self.controls = {c["wall"]: c for c in stage["walls"]}
        if self.drag is not None and "drag" in stage:
            self.drag.gamma = float(stage["drag"])

    def place_walls(self, local):
        """Every wall's point for the step after ``local`` (stage-local steps)."""
        for k, spec in enumerate(self.walls.specs):
            c, axis, sign = self.controls.get(k, {}), spec["axis"], spec["sign"]
            point = list(self.walls.point[k])
            if "servo" in c:
                point[axis] += sign * stage_rules.servo_velocity(c["servo"], self.walls.stress(k)) * self.dt
            elif "motion" in c:
                m, t, p0 = c["motion"], (local + 1) * self.dt, self.start_point[k]
                point = [p0[i] + m["tangential_velocity"][i] * t for i in range(3)]
                point[axis] = p0[axis] + sign * stage_rules.motion_offset(m, t)
            self.walls.place(k, point)

    def __call__(self, step, nodes):
        """Act after the step that computed F(step); returns False once the last stage has ended."""
        stage = self.stages[self.index]
        local = step - self.start
        self.record(step, local, stage)
        how = stage_rules.stage_end(local, stage, lambda: stage_rules.until_holds(
            stage, self.walls.stress, lambda: self.mean_speed(nodes)))
        if how is not None:
            self.end_stage(step, local, stage, how, nodes)
            if self.index == len(self.stages):
                return False
            local = 0
            self.begin(self.stages[self.index])
            self.record(step, 0, self.stages[self.index])  # the new stage starts where the last ended
        self.place_walls(local)
        return True


def leapfrog_start(KM, DEM, nodes, masses, inertias, dt, recorder):
    """After the first step (made from v(0)): shift to the leapfrog started at v(-1/2) = v(0) - a(0) dt / 2.

    a(0) = F(0) / m with F(0) the total force of x(0), contacts included (a packing starts in contact):
    the step gave v' = v(0) + a(0) dt and x' = x(0) + v' dt; velocity Verlet's v(1/2) = v' - a(0) dt / 2,
    x(1) = x' - a(0) dt^2 / 2 (the displacement and its increment likewise), and row 0's kept v(-1/2).
    """
    for i, node in enumerate(nodes):
        f, t = node.GetSolutionStepValue(KM.TOTAL_FORCES), node.GetSolutionStepValue(DEM.PARTICLE_MOMENT)
        dv = [0.5 * dt * f[k] / masses[i] for k in range(3)]
        dw = [0.5 * dt * t[k] / inertias[i] for k in range(3)]
        v, w = node.GetSolutionStepValue(KM.VELOCITY), node.GetSolutionStepValue(KM.ANGULAR_VELOCITY)
        d, dd = node.GetSolutionStepValue(KM.DISPLACEMENT), node.GetSolutionStepValue(DEM.DELTA_DISPLACEMENT)
        node.SetSolutionStepValue(KM.VELOCITY, v_array(KM, [v[k] - dv[k] for k in range(3)]))
        node.SetSolutionStepValue(KM.ANGULAR_VELOCITY, v_array(KM, [w[k] - dw[k] for k in range(3)]))
        node.SetSolutionStepValue(KM.DISPLACEMENT, v_array(KM, [d[k] - dv[k] * dt for k in range(3)]))
        node.SetSolutionStepValue(DEM.DELTA_DISPLACEMENT, v_array(KM, [dd[k] - dv[k] * dt for k in range(3)]))
        node.X, node.Y, node.Z = node.X0 + (d[0] - dv[0] * dt), node.Y0 + (d[1] - dv[1] * dt), node.Z0 + (d[2] - dv[2] * dt)
        recorder.shift_start(i, dv, dw)


def run_staged(stage, recorder, protocol, snaps, layers, max_steps, watchdog, drag, start):
    """The staged protocol; returns the number of steps run (the step the last stage ended at)."""
    nodes = recorder.nodes
    for step in range(max_steps + 1):
        recorder.before(step)
        if protocol.may_end(step) or (layers is not None and layers.due(step)):
            snaps.take(step)
        if drag is not None:
            drag(step)
        step_once(stage)
        if step == 0:
            start()
        recorder.after()
        if layers is not None and snaps.step == step:
            layers.write(step, snaps.position)
        watchdog.check(step, recorder.positions)
        if not protocol(step, nodes):
            return step
    raise RuntimeError(f"the protocol did not end within {max_steps} steps")


def run_layers(stage, recorder, snaps, layers, n_steps, watchdog, drag):
    """A run without stages that samples layers: as :func:`run`, keeping the sampled steps' positions."""
    for step in range(n_steps + 1):
        recorder.before(step)
        if layers.due(step):
            snaps.take(step)
        if drag is not None:
            drag(step)
        step_once(stage)
        recorder.after()
        if snaps.step == step:
            layers.write(step, snaps.position)
        watchdog.check(step, recorder.positions)
    return n_steps


def main(argv):
    """Build, run, record; returns the exit code."""
    forbid_network()
    scenario, settings = load_inputs(argv)
    import importlib.metadata

    import KratosMultiphysics as KM

    KM.Logger.GetDefaultOutput().SetSeverity(KM.Logger.Severity.WARNING)
    import KratosMultiphysics.DEMApplication as DEM

    stage = make_stage(KM, settings)
    t_setup = time.perf_counter()
    stage.Initialize()
    dt = stage._GetSolver().dt
    if dt != settings["dt"]:
        raise RuntimeError(f"Kratos runs at dt = {dt!r} s, the scene has {settings['dt']!r} s")
    nodes = [stage.spheres_model_part.GetNode(i + 1) for i in range(len(scenario["particles"]))]
    walls = [[n for n in stage.rigid_face_model_part.GetSubModelPart(name).Nodes] for name in settings.get("walls", [])]
    gammas = set_damping(DEM, stage, settings.get("damping_gamma"))
    set_start(KM, nodes, settings)
    recorder = Recorder(KM, DEM, nodes, walls, settings)
    watchdog = StepGuard(KM, stage.spheres_model_part, nodes, dt, min(p["radius"] for p in scenario["particles"]),
                         stage_rules.Watchdog(scenario))
    out = settings["output"]
    snaps = Snapshots(KM, nodes)
    layers = stage_rules.LayerFiles(settings["layers"], lambda name: open(plain_name(name), "w")) \
        if "layers" in settings else None
    info, code = {"status": "ok"}, 0
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        v0 = [p["velocity"] for p in scenario["particles"]]
        drag = Drag(KM, nodes, settings["drag"], v0, stage.spheres_model_part) if "drag" in settings else None
        if "stages" in settings:
            masses, inertias = settings["masses"], settings["inertias"]
            mover = WallMover(KM, DEM, walls, settings["wall_specs"], dt)
            with open(plain_name(out["walls"]), "w") as wfile:
                wfile.write(STAGED_WALL_HEADER + "\n")
                table = lambda state: contact_rows(KM, DEM, stage, nodes, state, scenario, mover)
                protocol = Protocol(mover, settings, masses, inertias, wfile, drag, snaps, table)
                start = lambda: leapfrog_start(KM, DEM, nodes, masses, inertias, dt, recorder)
                steps = run_staged(stage, recorder, protocol, snaps, layers, settings["n_steps"], watchdog, drag, start)
            write_json(out["stages"], {"stages": protocol.done, "states": protocol.states})
            info["stages"] = protocol.done
        elif layers is not None:
            steps = run_layers(stage, recorder, snaps, layers, settings["n_steps"], watchdog, drag)
        else:
            steps = run(stage, recorder, settings["n_steps"], watchdog, drag)
    except stage_rules.Stopped as stop:  # a blow-up or an overrun budget: say so
        info, steps, code = {"status": stop.status, "step": stop.step}, stop.step, stop.exit_code
    wall_time, cpu_time = time.perf_counter() - t0, time.process_time() - c0
    recorder.close()
    if layers is not None:
        layers.close()
        info["layer_cpu_time_s"] = layers.seconds
    write_json(settings["output"]["done"], {
        **info, "steps": steps, "dt": float(dt), "wall_time_s": wall_time, "cpu_time_s": cpu_time,
        "setup_time_s": t0 - t_setup, "particle_rows": recorder.rows, "damping_gamma_set_on": gammas,
        "kratos_version": importlib.metadata.version("KratosMultiphysics"),
        "dem_version": importlib.metadata.version("KratosDEMApplication"),
        "python": sys.version.split()[0], "omp_threads": os.environ.get("OMP_NUM_THREADS", ""),
        "particles": len(nodes),
    })
    if code:
        sys.stderr.write(info["status"] + "\n")
    return code


if __name__ == "__main__":
    sys.exit(main(sys.argv))
