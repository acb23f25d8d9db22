"""demxval's fixed Kratos DEMApplication driver: runs one scene from the job's data files (never code).

Run by the Kratos adapter as ``python kratos_driver.py scenario.json settings.json`` under the
interpreter of Kratos' own virtual environment. Nothing here needs demxval: the file is copied
into the job folder as it is, with ``stage_rules.py`` (its watchdog) beside it.

The adapter wrote the engine's own inputs beside it: the model part ``demxvalDEM.mdpa`` (one
``SphericParticle3D`` per scenario particle, node id = index + 1), ``demxvalDEM_FEM_boundary.mdpa``
(each plane as two rigid ``RigidFace3D3N`` triangles), ``MaterialsDEM.json`` and
``ProjectParametersDEM.json``; settings.json holds what Kratos cannot read from them (the start
velocities, the mapped ``DAMPING_GAMMA`` written over the one Kratos fits from its restitution
input, the drag coefficient, what to record).

Stepping: Kratos' sphere strategy computes the forces F(x_n) from the positions of the last step,
then updates v and x (Symplectic Euler: a leapfrog). So after step n+1 the force variables hold
F(n) of the positions x(n) recorded after step n: rows of step n are written after step n+1
(positions, stored velocities ``*_half`` = v(n - 1/2), forces and moments F(n), T(n)), and the run
takes one step more than the scene's to get the forces of its last row. Every float is written
with repr() (17 significant digits). Any failure raises: the traceback goes to stderr, exit code 1.
"""

import json
import os
import sys
import time

import stage_rules  # beside this file in the job folder

SETTINGS_FORMAT = "demxval-kratos-settings/1"
PARTICLE_HEADER = "step,id,x,y,z,vx_half,vy_half,vz_half,wx_half,wy_half,wz_half,fx,fy,fz,tx,ty,tz"
WALL_HEADER = "step,wall,fx,fy,fz"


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
        if "walls" in out:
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
    F(0) from v(0) itself (the scene's velocities), as velocity Verlet computes it at set-up."""

    def __init__(self, KM, nodes, gamma, v0):
        self.KM, self.nodes, self.gamma, self.v0 = KM, nodes, float(gamma), v0

    def __call__(self, step):
        KM, g = self.KM, self.gamma
        for i, node in enumerate(self.nodes):
            v = self.v0[i] if step == 0 else node.GetSolutionStepValue(KM.VELOCITY)
            node.SetSolutionStepValue(KM.EXTERNAL_APPLIED_FORCE, v_array(KM, (-g * v[0], -g * v[1], -g * v[2])))


def run(stage, recorder, n_steps, watchdog, drag=None):
    """Steps 1..n+1; the state of step n is written after step n+1. Returns the steps recorded."""
    for step in range(n_steps + 1):
        recorder.before(step)
        if drag is not None:
            drag(step)
        step_once(stage)
        recorder.after()
        if step:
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
    watchdog = stage_rules.Watchdog(scenario)
    info, code = {"status": "ok"}, 0
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        v0 = [p["velocity"] for p in scenario["particles"]]
        drag = Drag(KM, nodes, settings["drag"], v0) if "drag" in settings else None
        steps = run(stage, recorder, settings["n_steps"], watchdog, drag)
    except stage_rules.Stopped as stop:  # a blow-up or an overrun budget: say so
        info, steps, code = {"status": stop.status, "step": stop.step}, stop.step, stop.exit_code
    wall_time, cpu_time = time.perf_counter() - t0, time.process_time() - c0
    recorder.close()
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
