"""demxval's fixed YADE runner: builds one scene from scenario.json + settings.json (data, never code).

Run by the YADE adapter as ``python3 yade_runner.py scenario.json settings.json`` under Debian's
python3 (never /usr/bin/yade, which starts a TCP console and an XML-RPC server on 0.0.0.0).
Nothing here needs demxval: the file is copied into the job folder as it is, with
``stage_rules.py`` (the staged-protocol contract, shared with the pybullet runner) beside it.

scenario.json is the scene's canonical JSON (SI units: bodies, materials, walls); settings.json
is what the adapter mapped to YADE's own parameters (see demxval.adapters.yade.adapter and
demxval.adapters.yade.mapping). Optional physics (damping, walls, drag, gravity, a periodic
cell, stages) is built only when settings.json has its entry. A plane of a non-periodic scene is
one fixed facet much larger than the domain, with Ig2_Facet_Sphere_ScGeom(hertzian=True): R* = R,
contact point at mid-overlap. In a periodic cell (where YADE's collider finds no facet contact)
a plane is a thin fixed box spanning many periods, whose material makes its R* = R/2 contact as
stiff as Hertz with R* = R (see mapping.yade_box_wall_material).

Stepping: the NewtonIntegrator is the FIRST engine, so that between two ``O.step()`` calls the
state is positions x(n), the forces F(n) computed from them and the leapfrog velocities
v(n-1/2). The run starts with one pass of the force engines (integrator off) for F(0). Rows of
step n are written there: positions, forces (gravity added: NewtonIntegrator applies it as an
acceleration, outside the force container), torques, velocities ``*_half``. A staged protocol
acts there too: servo and prescribed-motion walls get the velocity of their next position update
from the wall force of step n, stage ends are checked, and each stage's end state is kept. Every
float is written with repr() (17 significant digits). Any failure raises: the traceback goes to
stderr, the exit code is 1.
"""

import json
import math
import os
import sys
import time

import stage_rules  # beside this file in the job folder (engine_scripts/stage_rules.py)

YADE_PY = "/usr/lib/x86_64-linux-gnu/yade-double/py"  # Debian's link in dist-packages dangles
#: Debian's libyade ships the same YADE in other precisions beside yade-double (settings["build"])
YADE_BUILDS = ("double", "longdouble", "float128", "mpfr150")
SETTINGS_FORMAT = "demxval-yade-settings/1"
PARTICLE_HEADER = "step,id,x,y,z,vx_half,vy_half,vz_half,wx_half,wy_half,wz_half,fx,fy,fz,tx,ty,tz"
WALL_HEADER = "step,wall,fx,fy,fz"
STAGED_WALL_HEADER = "step,stage,wall,position,fx,fy,fz"
DAMPING_KEYS = ("betan", "betas", "en", "es")


def forbid_network():
    """Make any Python-level network socket (or bind) in this process raise."""
    import socket

    def hook(event, args):
        if event == "socket.__new__" and args[1] != socket.AF_UNIX:
            raise PermissionError(f"demxval's YADE runner opens no network socket (family {args[1]})")
        if event == "socket.bind":
            raise PermissionError("demxval's YADE runner binds no socket")

    sys.addaudithook(hook)


def import_yade(build="double"):
    """The yade module of a build (its Real type: double, long double, float128 or MPFR 150 digits),
    from Debian's yade-<build> folder when it exists (else from sys.path)."""
    if build not in YADE_BUILDS:
        raise ValueError(f"settings build {build!r} is not one of {YADE_BUILDS}")
    folder = YADE_PY.replace("yade-double", f"yade-{build}")
    if build != "double" and not os.path.isdir(folder):
        raise FileNotFoundError(f"YADE's {build} build is not installed ({folder}; Debian's libyade ships it)")
    if os.path.isdir(folder) and folder not in sys.path:
        sys.path.insert(0, folder)
    import yade
    import yade.config  # noqa: F401  (version)
    import yade.utils  # noqa: F401

    remove_yade_tmp(yade)
    return yade


#: the line of stdout that names yade's temporary folder (which the runner removes at exit)
TMP_MARK = "yade temporary folder (removed at exit):"


def remove_yade_tmp(yade):
    """Remove, when this process exits, the temporary folder ``import yade`` made (``/tmp/yade-XXXXXX``, whatever
    TMPDIR says): yade's own launcher removes it at exit, an import never does (2862 were left in /tmp after two
    days of runs). Only a ``yade-`` folder is removed, and only if it holds nothing but yade's own tmp files."""
    import atexit
    import shutil

    folder = os.path.dirname(yade.O.tmpFilename())

    def clean():
        if os.path.basename(folder).startswith("yade-") and all(n.startswith("tmp") for n in os.listdir(folder)):
            shutil.rmtree(folder, ignore_errors=True)

    atexit.register(clean)
    print(f"{TMP_MARK} {folder}", flush=True)


plain_name = stage_rules.plain_name


def load_inputs(argv):
    """(scenario, settings) from the command line (stage_rules.load_inputs, this runner's settings format)."""
    return stage_rules.load_inputs(argv, SETTINGS_FORMAT)


# ----------------------------------------------------------------------------- building
def add_materials(yade, O, scenario, settings):
    """One FrictMat per scenario material; returns name -> material id."""
    ids = {}
    for m in scenario["materials"]:
        mat = yade.FrictMat(young=m["youngs_modulus"], poisson=m["poisson_ratio"], density=m["density"],
                            frictionAngle=settings["friction_angle"])
        ids[m["name"]] = O.materials.append(mat)
    return ids


def add_particles(yade, O, scenario, settings, materials):
    """Spheres in scenario order, so that body id == particle index; returns their count."""
    from yade.minieigenHP import Vector3

    start = settings.get("initial_velocities")  # v(-1/2), only when body forces act at t = 0
    for i, p in enumerate(scenario["particles"]):
        body = yade.utils.sphere(tuple(p["position"]), p["radius"], material=materials[p["material"]])
        if O.bodies.append(body) != i:
            raise RuntimeError(f"sphere {i} did not get body id {i}")
        body.state.vel = Vector3(*(start[i] if start else p["velocity"]))
        body.state.angVel = Vector3(*p["angular_velocity"])
    return len(scenario["particles"])


def setup_cell(O, settings):
    """Make the scene periodic with the cell of settings["cell"] (no entry: not periodic)."""
    cell = settings.get("cell")
    if cell is None:
        return
    O.periodic = True
    O.cell.setBox(*cell["size"])


def add_walls(yade, O, settings, materials):
    """Fixed planes, each a large facet or (in a periodic cell) a thin box; returns body ids in order.

    A facet's vertices have a zero coordinate along the plane's axis, so that its centre is
    exactly on the axis origin; the body is then moved to the plane's position exactly. A box
    gets its own material (settings' ``wall_material``: the stiffness correction), and so does a
    rigid facet (the stand-in material of a wall that does not deform).
    """
    ids = []
    for w in settings.get("walls", []):
        if "box" in w:
            wm = w["wall_material"]
            mat = O.materials.append(yade.FrictMat(young=wm["young"], poisson=wm["poisson"], density=wm["density"],
                                                   frictionAngle=settings["friction_angle"]))
            body = yade.utils.box(tuple(w["box"]["center"]), tuple(w["box"]["half_extents"]), fixed=True,
                                  material=mat)
        else:
            vertices = [tuple(v) for v in w["vertices"]]
            if "wall_material" in w:  # a rigid wall's stand-in material
                wm = w["wall_material"]
                mat = O.materials.append(yade.FrictMat(young=wm["young"], poisson=wm["poisson"],
                                                       density=wm["density"], frictionAngle=settings["friction_angle"]))
            else:
                mat = materials[w["material"]]
            body = yade.utils.facet(vertices, fixed=True, material=mat)
            pos = body.state.pos
            pos[w["axis"]] = w["position"]
            body.state.pos = pos
        ids.append(O.bodies.append(body))
    return ids


def build_engines(yade, settings):
    """The engine list, NewtonIntegrator first; returns (engines, the NewtonIntegrator)."""
    walls = settings.get("walls", [])
    boxes = any("box" in w for w in walls)
    bounds = [yade.Bo1_Sphere_Aabb()]
    # contact point at mid-overlap for the slip velocity, as LIGGGHTS (no anti-ratcheting branch)
    geoms = [yade.Ig2_Sphere_Sphere_ScGeom(avoidGranularRatcheting=False)]
    if walls and boxes:
        bounds.append(yade.Bo1_Box_Aabb())
        geoms.append(yade.Ig2_Box_Sphere_ScGeom())
    elif walls:
        bounds.append(yade.Bo1_Facet_Aabb())
        geoms.append(yade.Ig2_Facet_Sphere_ScGeom(hertzian=settings["wall_geometry"]["hertzian"]))
    damping = {k: v for k, v in settings.get("damping", {}).items() if k in DAMPING_KEYS}
    collider = yade.InsertionSortCollider(bounds, verletDist=settings["collider"]["verlet_dist"])
    if "cell" in settings:
        collider.allowBiggerThanPeriod = True  # walls span more than one period
        if walls:  # the first full search runs along sortAxis: along a periodic axis it misses the contacts
            collider.sortAxis = walls[0]["axis"]  # of a wall wider than the period, along its normal none
    newton = yade.NewtonIntegrator(damping=0.0)  # YADE's default is 0.2 (Cundall damping)
    newton.warnNoForceReset = False  # it runs first: the forces it uses were reset one step ago
    if "gravity" in settings:
        newton.gravity = tuple(settings["gravity"])
    engines = [
        newton,
        yade.ForceResetter(),
        collider,
        yade.InteractionLoop(geoms, [yade.Ip2_FrictMat_FrictMat_MindlinPhys(**damping)],
                             [yade.Law2_ScGeom_MindlinPhys_Mindlin()]),
    ]
    for group in settings.get("drag", []):
        engines.append(yade.LinearDragEngine(ids=group["ids"], nu=group["nu"]))
    return engines, newton


def first_forces(O, newton):
    """One pass of the force engines with the integrator off: the forces F(0) of x(0)."""
    newton.dead = True
    O.step()
    newton.dead = False


def leapfrog_start(O, n, g, dt):
    """Shift v(0), w(0) to YADE's v(-1/2) = v(0) - a(0) dt / 2 with a(0) from the forces F(0).

    Used for staged scenes, which may start from a packing (contacts at t = 0): with this start
    the leapfrog follows velocity Verlet's trajectory (F(0) itself was computed with v(0)).
    """
    from yade.minieigenHP import Vector3

    for i in range(n):
        s = O.bodies[i].state
        f, t = O.forces.f(i, sync=True), O.forces.t(i, sync=True)
        s.vel = Vector3(*(s.vel[k] - 0.5 * dt * (f[k] / s.mass + g[k]) for k in range(3)))
        s.angVel = Vector3(*(s.angVel[k] - 0.5 * dt * t[k] / s.inertia[k] for k in range(3)))


# ----------------------------------------------------------------------------- recording
class Recorder:
    """Writes particle rows (probes), wall rows (probes, or a staged protocol's records) and layer sums."""

    def __init__(self, O, n_particles, wall_ids, settings):
        out = settings["output"]
        self.O, self.n, self.wall_ids = O, n_particles, wall_ids
        self.layers = None
        if "layers" in settings:  # states kept once: a layer sample reads n positions, nothing else
            states = [O.bodies[i].state for i in range(n_particles)]
            self.layers = (stage_rules.LayerFiles(settings["layers"], lambda name: open(plain_name(name), "w")),
                           lambda i: states[i].pos)
        self.g = settings.get("gravity", (0.0, 0.0, 0.0))
        self.every = settings["record"]["particles"]
        self.wall_every = settings["record"].get("walls", [])
        self.rows = 0
        self.pfile = open(plain_name(out["particles"]), "w")
        self.pfile.write(PARTICLE_HEADER + "\n")
        self.wfile = None
        if "walls" in out:
            self.wfile = open(plain_name(out["walls"]), "w")
            self.wfile.write((STAGED_WALL_HEADER if "stages" in settings else WALL_HEADER) + "\n")

    def __call__(self, step):
        if any(step % e == 0 for e in self.every):
            self.particles(step)
        if self.wall_every and any(step % e == 0 for e in self.wall_every):
            self.walls(step)
        if self.layers is not None:
            self.layers[0].write(step, self.layers[1])

    def particles(self, step):
        forces, bodies, g = self.O.forces, self.O.bodies, self.g
        lines = []
        for i in range(self.n):
            s = bodies[i].state
            f, t = forces.f(i, sync=True), forces.t(i, sync=True)
            total = (f[0] + s.mass * g[0], f[1] + s.mass * g[1], f[2] + s.mass * g[2])
            vals = (*s.pos, *s.vel, *s.angVel, *total, *t)
            lines.append(f"{step},{i}," + ",".join(repr(float(v)) for v in vals))
        self.pfile.write("\n".join(lines) + "\n")
        self.rows += self.n

    def positions(self):
        """Every particle's position now (for the watchdog)."""
        bodies = self.O.bodies
        return [bodies[i].state.pos for i in range(self.n)]

    def walls(self, step):
        for k, wid in enumerate(self.wall_ids):
            f = self.O.forces.f(wid, sync=True)
            self.wfile.write(f"{step},{k}," + ",".join(repr(float(v)) for v in f) + "\n")

    def staged_walls(self, step, stage, positions):
        for k, wid in enumerate(self.wall_ids):
            f = self.O.forces.f(wid, sync=True)
            self.wfile.write(f"{step},{stage},{k},{positions[k]!r}," + ",".join(repr(float(v)) for v in f) + "\n")

    def close(self):
        self.pfile.close()
        if self.wfile:
            self.wfile.close()
        if self.layers is not None:
            self.layers[0].close()


# ----------------------------------------------------------------------------- staged protocol
class Protocol:
    """The stages of settings["stages"]: wall control, stage ends, end states.

    Called once per step n with the state x(n), F(n), v(n-1/2): records, checks whether the
    current stage ends at n (its steps run out, or its until-conditions hold at a check), keeps
    the end state, then sets every wall's velocity for the update x(n) -> x(n+1): a servo wall
    ``v = clamp(k (stress - sigma), +-vmax)`` along its normal with sigma from F(n); a moving wall
    the secant velocity that puts it at its prescribed position of step n+1; any other wall 0.
    """

    def __init__(self, O, n, wall_ids, settings, recorder):
        self.O, self.n, self.wall_ids, self.rec = O, n, wall_ids, recorder
        self.drags = [e for e in O.engines if type(e).__name__ == "LinearDragEngine"]
        self.walls, self.stages, self.dt = settings["walls"], settings["stages"], settings["dt"]
        self.g = settings.get("gravity", (0.0, 0.0, 0.0))
        self.cell = settings.get("cell")
        self.origin = [tuple(O.bodies[w].state.pos) for w in wall_ids]
        self.masses = [O.bodies[i].state.mass for i in range(n)]
        self.index, self.start = 0, 0
        self.done, self.states = [], []
        self.begin(self.stages[0])

    # ---- measurements
    def stress(self, k):
        """Normal stress on wall k: -(F . n) / area, compressive positive."""
        w = self.walls[k]
        return -self.O.forces.f(self.wall_ids[k], sync=True)[w["axis"]] * w["sign"] / w["area"]

    def displacement(self, k):
        """Wall k's displacement vector from the scenario's position."""
        p, o = self.O.bodies[self.wall_ids[k]].state.pos, self.origin[k]
        return [p[i] - o[i] for i in range(3)]

    def full_velocities(self):
        """Full-step v(n), w(n) of every particle: the leapfrog's v(n-1/2) plus half a kick."""
        O, dt, g = self.O, self.dt, self.g
        vel, ang = [], []
        for i in range(self.n):
            s = O.bodies[i].state
            f, t = O.forces.f(i, sync=True), O.forces.t(i, sync=True)
            vel.append([s.vel[k] + 0.5 * dt * (f[k] / s.mass + g[k]) for k in range(3)])
            ang.append([s.angVel[k] + 0.5 * dt * t[k] / s.inertia[k] for k in range(3)])
        return vel, ang

    def mean_speed(self):
        """sqrt(2 KE / M) over the particles, from full-step velocities."""
        vel, _ = self.full_velocities()
        ke2 = sum(m * (v[0] ** 2 + v[1] ** 2 + v[2] ** 2) for m, v in zip(self.masses, vel))
        return math.sqrt(ke2 / sum(self.masses))

    # ---- stage bookkeeping
    def wall_positions(self):
        out = []
        for k, w in enumerate(self.walls):
            d = self.displacement(k)
            out.append(d[w["axis"]] * w["sign"])
        return out

    def record(self, step, local, stage):
        """Wall rows of the stage's every record_every-th step (its start included)."""
        if local % stage["record_every"] == 0:
            self.rec.staged_walls(step, self.index, self.wall_positions())

    def end_stage(self, step, local, stage, how):
        if local % stage["record_every"] != 0:  # the end is always recorded
            self.rec.staged_walls(step, self.index, self.wall_positions())
        self.states.append(self.end_state(step, stage))
        self.done.append({"name": stage["name"], "kind": stage["kind"], "start_step": self.start,
                          "end_step": step, "ended_by": how})
        self.index += 1
        self.start = step

    def end_state(self, step, stage):
        """Full-precision state at a stage's end (positions wrapped into the box on periodic axes)."""
        vel, ang = self.full_velocities()
        pos = [self.wrap(list(self.O.bodies[i].state.pos)) for i in range(self.n)]
        walls = [{"displacement": self.displacement(k), "stress": self.stress(k)} for k in range(len(self.walls))]
        state = {"stage": stage["name"], "step": step, "position": pos, "velocity": vel,
                 "angular_velocity": ang, "walls": walls}
        if stage.get("contacts"):
            state["contacts"] = self.contacts()
        return state

    def contacts(self):
        """Every real interaction as [i, j, |Fn|, |Ft|] (j = -1 - wall index): the normal and shear
        forces YADE's Hertz-Mindlin law stored at the last step (shearForce: elastic part capped at
        the cone when sliding, plus the viscous part otherwise)."""
        wall = {b: k for k, b in enumerate(self.wall_ids)}
        rows = []
        for inter in self.O.interactions:
            if not inter.isReal:
                continue
            a, b = inter.id1, inter.id2
            if a in wall:
                a, b = b, a
            j = -1 - wall[b] if b in wall else b
            if a >= self.n or (j >= 0 and j >= self.n):
                continue  # wall-wall (there is none) or a body that is no particle
            rows.append([a, j, inter.phys.normalForce.norm(), inter.phys.shearForce.norm()])
        return rows

    def wrap(self, x):
        """x moved by whole periods into [lo, hi) on periodic axes (unchanged when already inside)."""
        if self.cell is None:
            return x
        c = self.cell
        return stage_rules.wrap_periodic(x, c["lo"], c["length"], c["periodic"])

    # ---- control
    def begin(self, stage):
        """Start a stage: walls it does not control stop; the controlled ones are listed once."""
        from yade.minieigenHP import Vector3

        self.start_pos = [tuple(self.O.bodies[w].state.pos) for w in self.wall_ids]
        for engine, nu in zip(self.drags, stage.get("drag_nu", ())):  # the stage's own drag (stage.drag)
            engine.nu, engine.dead = nu, nu == 0.0
        ctl = {c["wall"]: c for c in stage["walls"]}
        self.active = []
        for k, wid in enumerate(self.wall_ids):
            state = self.O.bodies[wid].state
            if ctl.get(k, {}).keys() & {"servo", "motion"}:
                self.active.append((k, state, self.walls[k], ctl[k]))
            else:
                state.vel = Vector3(0.0, 0.0, 0.0)

    def control(self, local):
        """Velocity of every controlled wall for the update x(n) -> x(n+1)."""
        from yade.minieigenHP import Vector3

        for k, state, w, c in self.active:
            if "servo" in c:
                v = [0.0, 0.0, 0.0]
                v[w["axis"]] = w["sign"] * stage_rules.servo_velocity(c["servo"], self.stress(k))
            else:
                target = self.target(k, c["motion"], (local + 1) * self.dt)
                pos = state.pos
                v = [(target[i] - pos[i]) / self.dt for i in range(3)]
            state.vel = Vector3(*v)

    def target(self, k, m, t):
        """Prescribed position of wall k at stage time t."""
        w, p0 = self.walls[k], self.start_pos[k]
        d = stage_rules.motion_offset(m, t)
        x = [p0[i] + m["tangential_velocity"][i] * t for i in range(3)]
        x[w["axis"]] = p0[w["axis"]] + w["sign"] * d
        return x

    def __call__(self, step):
        """Act at step n; returns False once the last stage has ended."""
        stage = self.stages[self.index]
        local = step - self.start
        self.record(step, local, stage)
        how = stage_rules.stage_end(local, stage, lambda: stage_rules.until_holds(stage, self.stress,
                                                                                self.mean_speed))
        if how is not None:
            self.end_stage(step, local, stage, how)
            if self.index == len(self.stages):
                return False
            local = 0
            self.begin(self.stages[self.index])
            self.record(step, 0, self.stages[self.index])  # the new stage starts where the last ended
        self.control(local)
        return True


# ----------------------------------------------------------------------------- running
def write_json(name, info):
    """Write a JSON file atomically (the done file is the reader's sign that the run completed)."""
    tmp = plain_name(name) + ".part"
    with open(tmp, "w") as f:
        json.dump(info, f, indent=1, sort_keys=True, default=float)  # extended-precision Reals as doubles
    os.replace(tmp, name)


def run_fixed(O, recorder, steps, watchdog):
    """A fixed-wall run of ``steps`` steps; every step's state goes to the recorder."""
    for step in range(1, steps + 1):  # O.step() runs in this thread; O.run(n, True) adds ~40 ms of polling
        O.step()
        recorder(step)
        watchdog.check(step, recorder.positions)
    return steps


def run_staged(O, recorder, protocol, max_steps, watchdog):
    """The staged protocol; returns the number of steps run."""
    protocol(0)
    for step in range(1, max_steps + 1):
        O.step()
        recorder(step)
        watchdog.check(step, recorder.positions)
        if not protocol(step):
            return step
    raise RuntimeError(f"the protocol did not end within {max_steps} steps")


def main(argv):
    """Build, run, record; returns the exit code."""
    forbid_network()
    scenario, settings = load_inputs(argv)
    yade = import_yade(settings.get("build", "double"))
    O = yade.Omega()
    O.reset()
    setup_cell(O, settings)
    materials = add_materials(yade, O, scenario, settings)
    n = add_particles(yade, O, scenario, settings, materials)
    wall_ids = add_walls(yade, O, settings, materials)
    O.engines, newton = build_engines(yade, settings)
    O.dt = settings["dt"]
    t0, c0 = time.perf_counter(), time.process_time()
    first_forces(O, newton)
    if settings.get("leapfrog_start") == "forces":
        leapfrog_start(O, n, settings.get("gravity", (0.0, 0.0, 0.0)), settings["dt"])
    recorder = Recorder(O, n, wall_ids, settings)
    recorder(0)
    info, code = {"status": "ok"}, 0
    watchdog = stage_rules.Watchdog(scenario)
    try:
        if "stages" in settings:
            protocol = Protocol(O, n, wall_ids, settings, recorder)
            steps = run_staged(O, recorder, protocol, settings["n_steps"], watchdog)
            write_json(settings["output"]["stages"], {"stages": protocol.done, "states": protocol.states})
            info["stages"] = protocol.done
        else:
            steps = run_fixed(O, recorder, settings["n_steps"], watchdog)
    except stage_rules.Stopped as stop:  # a blow-up or an overrun budget: say so, write no results
        info, steps, code = {"status": stop.status, "step": stop.step}, stop.step, stop.exit_code
    wall_time, cpu_time = time.perf_counter() - t0, time.process_time() - c0
    recorder.close()
    write_json(settings["output"]["done"], {
        **info, "steps": steps, "dt": float(O.dt), "wall_time_s": wall_time, "cpu_time_s": cpu_time,
        "particle_rows": recorder.rows,
        "yade_version": yade.config.version, "python": sys.version.split()[0],
        "omp_threads": os.environ.get("OMP_NUM_THREADS", ""), "particles": n, "build": settings.get("build", "double"),
        **({"layer_cpu_time_s": recorder.layers[0].seconds} if recorder.layers is not None else {}),
    })
    if code:
        sys.stderr.write(info["status"] + "\n")
    return code


if __name__ == "__main__":
    sys.exit(main(sys.argv))
