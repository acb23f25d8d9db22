"""The contract shared by demxval's Python runners (YADE, pybullet): staged protocols, layer sums
and their watchdog.

Copied into a job's folder beside the runner, which imports it: standard library only, no demxval.
The runners own their engines' state; these functions only decide (and write the layer sums).
"""

import json
import math
import os
import time

#: the runners' watchdog looks at the particles every WATCH_EVERY steps, and at least every
#: WATCH_SECONDS of wall-clock time (a blown-up YADE packing takes ~50 ms a step)
WATCH_EVERY, WATCH_SECONDS = 100, 1.0
#: wall-clock budget of a run [s], from the harness (not part of the run's identity: it changes
#: whether a run finishes, never its numbers)
BUDGET_ENV = "DEMXVAL_BUDGET_SECONDS"
#: exit codes of a run the watchdog stopped
EXIT_BLEW_UP, EXIT_STALLED = 3, 4
#: when the runner started (it imports this module first): the budget counts its start-up too
STARTED = time.perf_counter()


class Stopped(Exception):
    """The watchdog stopped the run: ``status`` ("blew up: ..." or "stalled: ...") at ``step``."""

    def __init__(self, status, step):
        super().__init__(status)
        self.status, self.step = status, step

    @property
    def exit_code(self):
        return EXIT_BLEW_UP if self.status.startswith("blew up") else EXIT_STALLED


class Watchdog:
    """Stops a run that blew up (a non-finite coordinate, or a particle centre outside the domain on
    a non-periodic axis: it went through a wall or flew off) or that overran its wall-clock budget.

    ``check(step, positions)`` is cheap to call every step: it looks only when due.
    """

    def __init__(self, scenario):
        dom = scenario["domain"]
        self.lo, self.hi, self.periodic = dom["lo"], dom["hi"], dom.get("periodic", [False, False, False])
        budget = os.environ.get(BUDGET_ENV)
        self.budget = float(budget) if budget else None
        self.last_time = time.perf_counter()
        self.last_step = 0

    def due(self, step):
        return step - self.last_step >= WATCH_EVERY or time.perf_counter() - self.last_time >= WATCH_SECONDS

    def check(self, step, positions):
        """Raise :class:`Stopped` if the state at ``step`` is not sane (when a check is due)."""
        if not self.due(step):
            return
        now = time.perf_counter()
        self.last_step, self.last_time = step, now
        where = f"at step {step} (checked every {WATCH_EVERY} steps)"
        for i, x in enumerate(positions()):
            for k in range(3):
                if not math.isfinite(x[k]):
                    raise Stopped(f"blew up: non-finite position of particle {i} {where}", step)
                if not self.periodic[k] and not self.lo[k] <= x[k] <= self.hi[k]:
                    raise Stopped(f"blew up: particle {i} left the domain along {'xyz'[k]} ({x[k]:.6g} m outside "
                                  f"[{self.lo[k]:g}, {self.hi[k]:g}]) {where}", step)
        if self.budget is not None and now - STARTED > self.budget:
            raise Stopped(f"stalled: over the wall-clock budget of {self.budget:g} s at step {step}", step)


def clamp(v, limit):
    """v limited to [-limit, limit]."""
    return max(-limit, min(limit, v))


def servo_velocity(servo, stress):
    """Normal wall velocity of the servo law, v = clamp(k (target - stress), +-vmax) (positive: into the particles)."""
    return clamp(servo["k"] * (servo["stress"] - stress), servo["max_velocity"])


def chirp_constants(chirp):
    """(c, f0, k, w0, q) of the chirp d(t) = c / (f0 + k t) sin(w0 t + q t^2) (velocity amplitude V0,
    c = V0 / (2 pi)) or c sin(w0 t + q t^2) (amplitude A, c = A): k = (f1 - f0) / T, w0 = 2 pi f0,
    q = pi k; computed as demxval's adapters/mapping.py chirp_constants computes them for the decks."""
    k = (float(chirp["stop"]) - float(chirp["start"])) / float(chirp["duration"])
    w0, q = 2.0 * math.pi * float(chirp["start"]), math.pi * k
    v0 = chirp.get("velocity_amplitude")
    c = float(v0) / (2.0 * math.pi) if v0 is not None else float(chirp["amplitude"])
    return c, float(chirp["start"]), k, w0, q


def chirp_offset(chirp, t):
    """A chirp's displacement at stage time t, evaluated in the order of the decks' formula."""
    c, f0, k, w0, q = chirp_constants(chirp)
    wave = math.sin(w0 * t + q * t * t)
    return c / (f0 + k * t) * wave if chirp.get("velocity_amplitude") is not None else c * wave


def envelope_constants(env):
    """(r, t0, D, F) of e(t) = min(t / r, 1) * (F ** ((t - t0) / D) if t > t0 else 1): t0 = max(T - D, 0),
    F = 1.0 without a decay; computed as demxval's adapters/mapping.py envelope_constants computes them."""
    t0 = max(float(env["duration"]) - float(env["decay"]), 0.0)
    final = env.get("final")
    return float(env["rise"]), t0, float(env["decay"]), 1.0 if final is None else float(final)


def envelope(env, t):
    """The amplitude envelope e(t) at stage time t: a linear rise over r, a geometric decay to F over the
    last D of the stage; the same doubles as the decks' formula (mapping.envelope_expression)."""
    r, t0, d, f = envelope_constants(env)
    e = None
    if r > 0.0:
        e = t / r if t < r else 1.0
    if d > 0.0:
        fall = f ** ((t - t0) / d) if t > t0 else 1.0
        e = fall if e is None else e * fall
    return 1.0 if e is None else e


def wrap_periodic(x, lo, length, periodic):
    """Position x (a list, changed in place and returned) moved by whole periods into [lo, lo + length) on the
    axes where ``periodic`` is true; unchanged where it is already inside (the neutral packing file's frame)."""
    for k in range(3):
        if periodic[k] and not lo[k] <= x[k] < lo[k] + length[k]:
            x[k] -= length[k] * math.floor((x[k] - lo[k]) / length[k])
            if not lo[k] <= x[k] < lo[k] + length[k]:  # rounding put it on the upper edge
                x[k] = lo[k]
    return x


def motion_offset(motion, t):
    """Prescribed displacement along the normal at stage time t: v t + A e(t) sin(2 pi f t) (e = 1 without
    an envelope), or v t + a chirp."""
    d = motion["velocity"] * t
    if motion.get("amplitude"):
        wave = math.sin(2.0 * math.pi * motion["frequency"] * t)
        if motion.get("envelope"):
            d += motion["amplitude"] * envelope(motion["envelope"], t) * wave
        else:
            d += motion["amplitude"] * wave
    if motion.get("chirp"):
        d += chirp_offset(motion["chirp"], t)
    return d


def until_holds(stage, stress, mean_speed):
    """All of the stage's until-conditions hold now; ``stress(k)`` is wall k's normal stress and
    ``mean_speed()`` sqrt(2 KE / M) of the particles (called only when needed)."""
    u, controlled = stage["until"], stage["walls"]
    if "stress_error" in u:
        for c in controlled:
            s = c.get("servo")
            if s and abs(stress(c["wall"]) - s["stress"]) >= u["stress_error"] * s["stress"]:
                return False
    if "min_stress" in u and any(stress(c["wall"]) < u["min_stress"] for c in controlled
                                 if "servo" in c or "motion" in c):
        return False
    return "mean_speed" not in u or mean_speed() < u["mean_speed"]


def stage_end(local, stage, holds):
    """None, or how a stage ends at its local step ("duration" or "until", checked every check_every)."""
    if local >= stage["steps"]:
        return "duration"
    u = stage.get("until")
    if u and local > 0 and local % u["check_every"] == 0 and holds():
        return "until"
    return None


class LayerFiles:
    """The layers probes' outputs (settings["layers"], see demxval's adapters/layers.py): per probe a
    CSV ``step,c<cell>,...`` with, every ``every`` steps from step 0, the sum of the centre
    coordinate along the axis of each cell's particles, added in the order the cell lists them."""

    def __init__(self, spec, open_file):
        self.axis, self.cells = spec["axis"], spec["cells"]
        self.seconds = 0.0  # CPU time spent in write (the runners report it: what the layers cost)
        self.probes = []
        for probe in spec["probes"]:
            fh = open_file(probe["file"])
            fh.write(",".join(["step"] + ["c%d" % c for c in probe["cells"]]) + "\n")
            self.probes.append((probe["every"], probe["cells"], fh))

    def due(self, step):
        """Whether some probe samples at this step."""
        return any(step % every == 0 for every, _, _ in self.probes)

    def write(self, step, position):
        """The rows of the probes due at ``step``; ``position(i)`` is particle i's centre (x, y, z)."""
        due = [(cells, fh) for every, cells, fh in self.probes if step % every == 0]
        if not due:
            return
        t0 = time.process_time()
        sums = {}
        for c in sorted({c for cells, _ in due for c in cells}):
            total = 0.0
            for i in self.cells[c - 1]:
                total += position(i)[self.axis]
            sums[c] = total
        for cells, fh in due:
            fh.write(str(step) + "," + ",".join(repr(float(sums[c])) for c in cells) + "\n")
        self.seconds += time.process_time() - t0

    def close(self):
        for _, _, fh in self.probes:
            fh.close()


def plain_name(name):
    """An output file name without any folder part (a runner writes only in its job folder)."""
    if not isinstance(name, str) or not name or os.path.basename(name) != name or name.startswith("."):
        raise ValueError(f"output file name {name!r} must be a plain file name")
    return name


def load_inputs(argv, settings_format):
    """(scenario, settings) dictionaries from the two JSON files named on a runner's command line
    (``python RUNNER scenario.json settings.json``), the settings checked against the runner's format."""
    if len(argv) != 3:
        raise SystemExit(f"usage: python {os.path.basename(argv[0]) if argv else 'RUNNER'} scenario.json settings.json")
    with open(argv[1]) as f:
        scenario = json.load(f)
    with open(argv[2]) as f:
        settings = json.load(f)
    if settings.get("format") != settings_format:
        raise ValueError(f"settings format {settings.get('format')!r}, expected {settings_format!r}")
    if not (isinstance(settings["n_steps"], int) and settings["n_steps"] >= 1 and settings["dt"] > 0):
        raise ValueError(f"bad dt {settings['dt']!r} or n_steps {settings['n_steps']!r}")
    return scenario, settings
